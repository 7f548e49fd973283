description: the thesis's full settings (full model sizes and schedules; real datasets and a GPU)
notebooks:
  01_datasets:
    rendered_dataset: paper
    n_grasp_panels: 9
    n_sr_panels: 3
    sr_crop_px: 256
  02_calibration:
    n_runs: 5
    n_train: 100
    n_test: 50
    n_orderings: 20
    mlp_sample_counts: [10, 20, 30, 40, 50, 60, 70, 80, 90, 100]
    mlp_orderings: 5
  03_cornell_grasp_detection:
    rendered_dataset: paper
    k_folds: 5
    claim_folds: 5
    other_folds: 5
    image_folds: 5
    epochs: 500
    transfer_epochs: 500
    batch_size: 16
    learning_rate: 0.001
    width_darknet19: 1.0
    width_resnet50: 1.0
    width_alexnet: 1.0
    bf16: false
    real_finetune_folds: 3
    finetune_epochs: 100
    latency_repeats: 50
    device: auto
  04_div2k_sr:
    n_eval_images: 10
    precision: fp32
    validate_every: 1000
    x8_patch: 48
    srcnn_lr: 0.0001
    sr_blocks: 32
    sr_width: 256
    sr_res_scale: 0.1
    bicubic_residual: false
    dn_blocks: 16
    dn_width: 128
    batch_size: 16
    patch: 48
    iterations: 300000
    lr: 0.0001
    lr_step_fraction: 0.3333333333333333
    fine_tune_iterations: 100000
    fine_tune_lr: 0.00001
    dn_iterations: 0  # every module alike, as the thesis
    dn_draws: 1  # one degraded input per HR image, as NTIRE 2018
    edsr_budget: chain
    recycle_pyramid: false
    dncnn_depth: 17
    dncnn_width: 64
    vdsr_depth: 20
    vdsr_width: 64
    single_networks_at_x8: false
  05_ntire2018_tracks:
    n_eval_images: 10
    precision: fp32
    validate_every: 1000
    x8_patch: 48
    srcnn_lr: 0.0001
    sr_blocks: 32
    sr_width: 256
    sr_res_scale: 0.1
    bicubic_residual: false
    dn_blocks: 16
    dn_width: 128
    batch_size: 16
    patch: 48
    iterations: 300000
    lr: 0.0001
    lr_step_fraction: 0.3333333333333333
    fine_tune_iterations: 100000
    fine_tune_lr: 0.00001
    dn_iterations: 0  # every module alike, as the thesis
    dn_draws: 1  # one degraded input per HR image, as NTIRE 2018
    edsr_budget: chain
    recycle_pyramid: false
  06_robot_trials:
    repetitions: 20
    calibration_placements: 100
    lenz_epochs: 100
    multigrasp_epochs: 100
    multigrasp_width: 1.0
    clutter_heaps: 10
    clutter_objects: 5
  07_sr_for_grasping:
    max_test_images: 0
    ensemble_images: 0
    rendered_sr_iterations: 300000
    rendered_validation_images: 10
    cost_repeats: 10
    robot_repetitions: 20
    robot_calibration_placements: 100
