description: the main job on a 2-core CPU without a GPU (narrow models, short training)
notebooks:
  01_datasets:
    rendered_dataset: default
    n_grasp_panels: 6
    n_sr_panels: 3
    sr_crop_px: 192
  02_calibration:
    n_runs: 2
    n_train: 100
    n_test: 30
    n_orderings: 10
    mlp_sample_counts: [10, 20, 40, 70, 100]
    mlp_orderings: 3
  03_cornell_grasp_detection:
    rendered_dataset: default
    k_folds: 3
    claim_folds: 3
    other_folds: 1
    image_folds: 1
    epochs: 20  # issue 11: at least 20 epochs, converged by the stated rule (was 4)
    transfer_epochs: 20
    batch_size: 8
    learning_rate: 0.002
    width_darknet19: 0.25
    width_resnet50: 0.125
    width_alexnet: 0.25
    bf16: auto
    real_finetune_folds: 3
    finetune_epochs: 10
    latency_repeats: 10
  04_div2k_sr: {}  # the notebook's defaults: 3000 iterations per module, all cores, precision by the CPU
  05_ntire2018_tracks: {}
  06_robot_trials:
    repetitions: 10  # 60 trials per method and protocol (issue 13)
    calibration_placements: 50
    lenz_epochs: 8
    multigrasp_epochs: 6
    variant: matched_scale
    clutter_heaps: 5
    clutter_objects: 4
  07_sr_for_grasping:  # reuses 03's detectors and 04's modules; trains 4 low-resolution detectors and 4 SR modules
    max_test_images: 60  # 60 rendered test images, the 49 real ones (the evaluation is the budget's largest part)
    ensemble_images: 10
    rendered_sr_iterations: 1000
    lowres_epochs: 40  # at 20 (03's) the 90 and 180 px detectors were still learning by the rule
    lowres_epochs_x4: 80  # the rendered 90 px detector still rose 1.5 points per epoch at epoch 40 (7 s per epoch)
    robot_repetitions: 5
