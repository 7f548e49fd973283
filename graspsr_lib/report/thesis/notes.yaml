# Caption, schema and caveats of every table transcribed from the thesis (D. Park, UNIST, 2019).
# One entry per CSV file of this folder; read by graspsr_lib/report/thesis_numbers.py.
#
# columns: every CSV column in file order with its type (string, int, float, boolean); empty cells
#   are missing values (the thesis's '-' or blank).
# facts: numbers and names the thesis states in the caption or text about the table; `quote` is the
#   thesis's own wording (verbatim, whitespace aside) containing the value.
# wide: how the thesis lays the tidy table out (rows = index, columns = columns), where it is a grid.

table_2_1:
  caption: >-
    Performance summary on the Cornell dataset with IOU metric. Our proposed methods yielded
    state-of-the-art prediction accuracy in both image-wise and object-wise splits with
    state-of-the-art computation time. Note that Resnet-50, Darknet-19, Alexnet require 82.6, 48.5,
    and 6.0MB memory, respectively. Performance unit is in % unless specified.
  section: "2.4.1"
  unit: "% of test images whose top-1 grasp is correct (rectangle metric), mean of five folds"
  columns:
    method: string
    input_size: int
    offset: boolean
    backbone: string
    data_type: string
    image_25: float
    image_30: float
    image_35: float
    image_40: float
    object_25: float
    object_30: float
    object_35: float
    object_40: float
  key_columns: [method, input_size, offset, backbone, data_type]
  value_columns: [image_25, image_30, image_35, image_40, object_25, object_30, object_35, object_40]
  caveats:
    - >-
      image_NN / object_NN: image-wise / object-wise five-fold split, Jaccard threshold NN% and angle
      difference below 30 degrees.
    - >-
      offset: the thesis's 'O' (anchor-box re-parametrisation) is true and '-' is false. Two rows have
      no offset: 360 Darknet-19 RGB and 224 AlexNet RGB. Baseline rows leave offset, backbone and data
      type blank (NA).
    - >-
      The 227 rows are the baselines' numbers from their own papers; the thesis did not re-run them.
      'Redmon [17]' is MultiGrasp (88.0/87.1); the text also gives his direct regression at 84.4/84.9.
    - >-
      The text gives Guo as 93.2% image-wise and 89.1% object-wise, but these two numbers come from
      different variants (#a and #c).
    - >-
      The memory figures 82.6 / 48.5 / 6.0 MB for ResNet-50 / Darknet-19 / AlexNet cannot be fp32 weight
      sizes (AlexNet's convolutions alone are 9.9 MB). Report what we measure and say what it is.
    - >-
      The timing claims disagree: 3-20 ms per image in Section 2.4.1, 6-20 ms per 360x360 image in the
      abstract, and 10 ms in the contributions. All were measured on one NVIDIA GeForce GTX 1080 Ti with
      an Intel i7-7700K, so times measured on other hardware are not comparable.
    - >-
      The thesis says Cornell has 855 images of 240 objects. The release holds 885 images (see
      docs/protocols.md). The table does not say how objects were assigned to folds.
    - >-
      The thesis's bold "best" marks are not transcribed; they are inconsistent (96.4 is bold beside
      96.6).
  facts:
    memory_mb_resnet50:
      value: 82.6
      unit: MB
      quote: "Resnet-50, Darknet-19, Alexnet require 82.6, 48.5, and 6.0MB memory"
    memory_mb_darknet19:
      value: 48.5
      unit: MB
      quote: "Resnet-50, Darknet-19, Alexnet require 82.6, 48.5, and 6.0MB memory"
    memory_mb_alexnet:
      value: 6.0
      unit: MB
      quote: "Resnet-50, Darknet-19, Alexnet require 82.6, 48.5, and 6.0MB memory"
    runtime_ms_min:
      value: 3
      unit: ms
      quote: "state-of-the-art computation time of 3-20 ms"
    runtime_ms_max:
      value: 20
      unit: ms
      quote: "state-of-the-art computation time of 3-20 ms"
    runtime_ms_abstract_min:
      value: 6
      unit: ms
      quote: "(6-20ms per  $360 \\times 360$  image)"
    runtime_ms_contributions:
      value: 10
      unit: ms
      quote: "95.1% object-wise with 10 ms per high-resolution image"
    timing_gpu:
      value: NVIDIA GeForce GTX1080Ti
      unit: ""
      quote: "a single GPU (NVIDIA GeForce GTX1080Ti)"
    timing_cpu:
      value: Intel i7-7700K 4.20GHz
      unit: ""
      quote: "a single CPU (Intel i7-7700K 4.20GHz)"
    training_epochs:
      value: 500
      unit: epochs
      quote: "trained with 500 epochs and data augmentation"
    angle_tolerance_deg:
      value: 30
      unit: degree
      quote: "is less than 30 degree"
    cornell_images_stated:
      value: 855
      unit: images
      quote: "This dataset consists of 855 images (RGB color and depth) of 240 different objects"
    cornell_objects_stated:
      value: 240
      unit: objects
      quote: "This dataset consists of 855 images (RGB color and depth) of 240 different objects"
    chu_runtime_ms:
      value: 120
      unit: ms
      quote: "96.1% object-wise with 120 ms per low-resolution image"

table_2_2:
  caption: >-
    Performance summary of real robotic grasping for 6 novel, small objects with 5 repetitions. For Lenz
    and Redmon, our in-house implementations (modifications) were used after validating their
    performance with the Cornell dataset. Darknet implementation was used for Ours with resized image
    (224) and with high resolution image (360).
  section: "2.4.2"
  unit: "% of 5 grasp trials per object that succeeded"
  columns:
    object: string
    method: string
    success_pct: float
  key_columns: [object, method]
  value_columns: [success_pct]
  wide: {index: object, columns: method, values: success_pct}
  caveats:
    - >-
      Each object was tried 5 times, so every per-object rate is a multiple of 20%. The 'Average' row
      is the mean over the 6 objects, rounded to an integer percent (33.3 -> 33, 46.7 -> 47, 53.3 -> 53).
    - >-
      Lenz* and Redmon* are the thesis's in-house re-implementations. Ours(224) and Ours(360) are the
      Darknet-19 model, on resized and on 360x360 input. Their data type (RGB or RG-D) is not stated.
    - >-
      A trial counts as a success when the arm holds the object for more than 3 s. The setup is a real
      Dobot Magician with an Intel RealSense D435 and six household objects, so a simulated re-run is a
      different experiment: compare the ordering of the methods, not the percentages.
    - >-
      The text's claim "90% grasp success rate while other methods yielded 53% or less" comes from the
      Average row: Ours(360) is 90 and the best other method, max(33, 47, 53), is 53.
  facts:
    n_objects:
      value: 6
      unit: objects
      quote: "real robotic grasping for 6 novel, small objects with 5 repetitions"
    repetitions:
      value: 5
      unit: trials per object
      quote: "real robotic grasping for 6 novel, small objects with 5 repetitions"
    hold_s:
      value: 3
      unit: s
      quote: "holding an object for more than 3 sec"
    success_pct_ours_360:
      value: 90
      unit: "%"
      quote: "yielded 90% grasp success rate while other methods yielded 53% or less"
    success_pct_others_max:
      value: 53
      unit: "%"
      quote: "yielded 90% grasp success rate while other methods yielded 53% or less"

table_3_1:
  caption: >-
    PSNR (dB) results of different methods for DIV2K validation data set: SRCNN [4], VDSR [5], EDSR
    [1], and our proposed EMBSR.
  section: "3.3.3"
  unit: dB
  columns:
    scale: int
    method: string
    psnr_db: float
  key_columns: [scale, method]
  value_columns: [psnr_db]
  wide: {index: scale, columns: method, values: psnr_db}
  caveats:
    - >-
      PSNR is read as RGB (all channels) on DIV2K validation images, using the EDSR-family convention
      shave = scale + 6 (docs/protocols.md). The thesis states neither the channel nor the shave.
    - >-
      The thesis says it used 10 images (0801-0810). Yet the bicubic values 31.01 / 26.66 / 24.51 equal
      the EDSR paper's values over all 100 validation images.
    - >-
      The EDSR column probably is EDSR+ (self-ensembled), as printed in the EDSR paper.
    - >-
      SRCNN and VDSR have no x8 value ('-', NaN here).
  facts:
    validation_images_used:
      value: 10
      unit: images
      quote: "In this article, we only use 10 images (801 to 810)."
    first_validation_image:
      value: 801
      unit: image id
      quote: "we only use 10 images (801 to 810)"
    last_validation_image:
      value: 810
      unit: image id
      quote: "we only use 10 images (801 to 810)"

table_3_2:
  caption: Performance comparison between architectures on the DIV2K validation set (PSNR in dB).
  section: "3.3.3"
  unit: dB
  columns:
    method: string
    aligned: boolean
    psnr_db: float
  key_columns: [method]
  value_columns: [psnr_db]
  caveats:
    - >-
      The degradation and the target are not stated. By Sections 3.2 and 3.3.2, the denoising /
      deblurring module maps Track 2 / 3 inputs to x4 bicubic-downsampled ground truth. This PSNR is
      then measured at the low-resolution scale, presumably on Track 2 (mild) data.
    - >-
      aligned: the targets were registered to the inputs by intensity-based, translation-only
      registration (MATLAB), with bicubic interpolation for sub-pixel shifts. The unaligned columns
      train and test on the misaligned pairs as given.
    - >-
      Neither the channel nor the shave is stated, and the same 10-image subset (0801-0810) is likely.

table_3_3:
  caption: >-
    Preliminary results of NTIRE 2018 challenge, Track 1,  $\times 8$  bicubic downsampling (PSNR in
    dB).
  section: "3.3.4"
  unit: "PSNR in dB, SSIM unitless, run time as printed (no unit given)"
  columns:
    method: string
    rank: int
    psnr_db: float
    ssim: float
    runtime_s: float
  key_columns: [method]
  value_columns: [psnr_db, ssim, runtime_s]
  caveats:
    - >-
      Preliminary results computed by the NTIRE 2018 organisers on the DIV2K test images (0901-1000),
      whose HR images are not public. A reproduction can only put DIV2K validation numbers beside them.
    - >-
      The other rows are anonymous teams ranked by PSNR; Ours is 9th of 24 teams. The 8th method's SSIM
      (0.7037) is above ours: the ranking is by PSNR.
    - >-
      Run time: the thesis gives no unit. NTIRE challenge reports list seconds per image, hence
      runtime_s. Each team reported its own time on its own hardware.
  facts:
    n_teams:
      value: 24
      unit: teams
      quote: "Our team won the ninth place out of 24 teams"
    psnr_gap_to_first_db:
      value: 0.124
      unit: dB
      quote: "PSNR difference between the 1st place and ours was 0.124 dB"
    ssim_gap_to_first:
      value: 0.0062
      unit: ""
      quote: "SSIM difference was 0.0062"

table_3_4:
  caption: >-
    Preliminary results of NTIRE 2018 challenge, Track 2,  $\times 4$  unknown downsampling with mild blur
    and noise (PSNR in dB).
  section: "3.3.4"
  unit: "PSNR in dB, SSIM unitless"
  columns:
    method: string
    rank: int
    psnr_db: float
    ssim: float
  key_columns: [method]
  value_columns: [psnr_db, ssim]
  caveats:
    - >-
      Preliminary results computed by the NTIRE 2018 organisers on the DIV2K test images with their own
      protocol, which the thesis does not restate. The HR test images are not public.
    - >-
      Only the top three of 18 teams are listed; Ours is 2nd.
  facts:
    n_teams:
      value: 18
      unit: teams
      quote: "Our team won the 2nd place out of 18 teams with PSNR 24.106 and SSIM 0.6124 in Track 2"

table_3_5:
  caption: >-
    Preliminary results of NTIRE 2018 challenge, Track 3,  $\times 4$  unknown downsampling with
    difficult blur and noise (PSNR in dB).
  section: "3.3.4"
  unit: "PSNR in dB, SSIM unitless"
  columns:
    method: string
    rank: int
    psnr_db: float
    ssim: float
  key_columns: [method]
  value_columns: [psnr_db, ssim]
  caveats:
    - >-
      Preliminary results computed by the NTIRE 2018 organisers on the DIV2K test images with their own
      protocol, which the thesis does not restate. The HR test images are not public.
    - >-
      Only the top three of 18 teams are listed; Ours is 3rd. The caption of Figure 3.7 calls Track 3
      "mild"; the track is the difficult one.
  facts:
    n_teams:
      value: 18
      unit: teams
      quote: "Our team won the 3rd place out of 18 teams with PSNR 22.569 and SSIM 0.5420 in Track 3"

calibration_claim:
  caption: >-
    Learning-based vision-robot calibration (Section 2.2.5 and Fig. 2.5): the error falls below 1.5 mm
    with more than 40 samples. Workspace ranges and pixel scale as stated in the text.
  section: "2.2.5"
  unit: "per row (unit column)"
  columns:
    quantity: string
    value: float
    unit: string
  key_columns: [quantity]
  value_columns: [value]
  caveats:
    - >-
      There is no table in the thesis: the rows are claims from the text. The error curve of Fig. 2.5 is
      only an image, so it is not data here.
    - >-
      "More than 40 samples": min_samples is an exclusive bound. The thesis does not say which error
      the 1.5 mm bounds (mean or maximum, per axis or Euclidean); Fig. 2.5 plots x and y separately.
    - >-
      The map is an affine transform of x, y fitted with LASSO. It has 6 coefficients, so 3 points
      determine it in principle.
    - >-
      pixel_mm_x and pixel_mm_y equal the ratios of the stated ranges (176 mm / 130 px = 1.354,
      300 mm / 265 px = 1.132). So robot x pairs with vision x, robot y with vision y, and the ranges
      describe the same workspace.
    - >-
      The gripper opens at most 27.5 mm and the target objects are 10-20 mm wide, hence the thesis's
      requirement of a calibration error of at most 1-2 mm.
  facts:
    lasso_coefficients:
      value: 6
      unit: coefficients
      quote: "there are 6 LASSO coefficients for mapping  $x, y$ 's"
    min_points:
      value: 3
      unit: points
      quote: "theoretically only 3 points should be enough to determine all 6 coefficients"
