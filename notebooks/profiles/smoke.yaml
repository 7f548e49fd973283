description: CI smoke run, every notebook in minutes on 2 cores (tiny models, few images)
notebooks:
  01_datasets:
    rendered_dataset: smoke
    n_grasp_panels: 2
    n_sr_panels: 1
    sr_crop_px: 96
  02_calibration:
    n_runs: 1
    n_train: 12
    n_test: 6
    n_orderings: 2
    mlp_sample_counts: [12]
    mlp_orderings: 1
  03_cornell_grasp_detection:
    rendered_dataset: smoke
    k_folds: 3
    claim_folds: 2
    other_folds: 1
    image_folds: 1
    epochs: 1
    transfer_epochs: 1
    batch_size: 4
    width_darknet19: 0.125
    width_resnet50: 0.125
    width_alexnet: 0.125
    real_finetune_folds: 2
    finetune_epochs: 1
    latency_repeats: 2
    min_val_images: 0
  04_div2k_sr:
    n_train_images: 3
    n_eval_images: 2
    sr_blocks: 1
    sr_width: 8
    dn_blocks: 1
    dn_width: 8
    batch_size: 4
    patch: 16
    iterations: 20
    fine_tune_iterations: 5
    dn_iterations: 20
    dn_draws: 2
    threads: 1
    dncnn_depth: 3
    dncnn_width: 8
    vdsr_depth: 3
    vdsr_width: 8
    srcnn_channels: [16, 8]
    single_networks_at_x8: true
  05_ntire2018_tracks:
    n_train_images: 3
    n_eval_images: 2
    sr_blocks: 1
    sr_width: 8
    dn_blocks: 1
    dn_width: 8
    batch_size: 4
    patch: 16
    iterations: 20
    fine_tune_iterations: 5
    dn_iterations: 20
    dn_draws: 2
    threads: 1
  06_robot_trials:
    repetitions: 1
    calibration_placements: 12
    lenz_epochs: 1
    multigrasp_epochs: 1
    clutter_heaps: 1
    clutter_objects: 2
  07_sr_for_grasping:
    max_test_images: 6
    ensemble_images: 3
    rendered_sr_iterations: 20
    rendered_validation_images: 1
    cost_repeats: 1
    robot_repetitions: 1
    robot_calibration_placements: 12
