# What the thesis ran, per notebook, beside where our value is read from the result files.
# Read by graspsr_lib/report/budget.py; tests/report/test_budget.py checks every quote against the thesis.
#
# Each item:
#   quantity: what it is, in the thesis's words
#   aspect:   budget (how much was run) or protocol (how it was run); both decide whether a number of ours
#             is comparable with the thesis's
#   thesis:   the thesis's value (a number or a name), with thesis_unit when the units matter
#   quote:    the thesis's own wording (verbatim up to whitespace) that contains the value
#   ours:     where our value is read: parameters.<name> (the run's run.json), machine.<name> (run.json),
#             or protocol.<output>.<dotted key> (the protocol of one output in manifest.json);
#             ours_unit names its unit; empty_means says what an empty value means (e.g. no pretrained file)
# Never a number of ours: ours is always read from the results.

03_cornell_grasp_detection:
  - quantity: training epochs
    aspect: budget
    thesis: 500
    thesis_unit: epochs
    quote: "trained with 500 epochs and data augmentation"
    ours: parameters.epochs
    ours_unit: epochs
  - quantity: cross-validation folds
    aspect: protocol
    thesis: 5
    quote: "Five-fold cross validation was performed"
    ours: parameters.k_folds
  - quantity: Darknet-19 width (channel multiplier)
    aspect: budget
    thesis: 1.0
    quote: "a passthrough layer was added in between the final  $3 \\times 3 \\times 512$  layer and the second to last convolutional layer for Darknet-19"
    note: "the published network (512 channels in the last block), multiplier 1"
    ours: parameters.width_darknet19
  - quantity: ResNet-50 width (channel multiplier)
    aspect: budget
    thesis: 1.0
    quote: "Resnet-50 [12] (base network for [18, 36])"
    note: "the published network, multiplier 1"
    ours: parameters.width_resnet50
  - quantity: AlexNet width (channel multiplier)
    aspect: budget
    thesis: 1.0
    quote: "These pre-trained networks were modified to yield robotic grasp parameters"
    note: "the published network, multiplier 1"
    ours: parameters.width_alexnet
  - quantity: ImageNet pretraining
    aspect: protocol
    thesis: ImageNet
    quote: "These pre-trained networks were modified to yield robotic grasp parameters"
    ours: parameters.pretrained_dir
    empty_means: none

04_div2k_sr:
  - quantity: training of each module
    aspect: budget
    thesis: 300
    thesis_unit: epochs
    quote: "For individual module training, 300 epochs were run"
    ours: parameters.iterations
    ours_unit: iterations
  - quantity: re-training of a recycled module
    aspect: budget
    thesis: 100
    thesis_unit: epochs
    quote: "Re-training learning rate was set to  $10^{-5}$  for 100 epochs"
    ours: parameters.fine_tune_iterations
    ours_unit: iterations
  - quantity: mini-batch size
    aspect: budget
    thesis: 16
    quote: "Mini batch size was 16"
    ours: parameters.batch_size
  - quantity: patch size (px)
    aspect: budget
    thesis: 48
    quote: "patch size was  $48 \\times 48$"
    ours: parameters.patch
  - quantity: DnResNet channels
    aspect: budget
    thesis: 128
    quote: "our DnResNet used 128 feature map channels"
    ours: parameters.dn_width
  - quantity: DnCNN channels
    aspect: budget
    thesis: 64
    quote: "DnCNN used 64 feature map channels"
    ours: parameters.dncnn_width
  - quantity: evaluation images
    aspect: protocol
    thesis: 10
    quote: "In this article, we only use 10 images (801 to 810)."
    ours: parameters.n_eval_images

05_ntire2018_tracks:
  - quantity: training of each module
    aspect: budget
    thesis: 300
    thesis_unit: epochs
    quote: "For individual module training, 300 epochs were run"
    ours: parameters.iterations
    ours_unit: iterations
  - quantity: re-training of a recycled module
    aspect: budget
    thesis: 100
    thesis_unit: epochs
    quote: "Re-training learning rate was set to  $10^{-5}$  for 100 epochs"
    ours: parameters.fine_tune_iterations
    ours_unit: iterations
  - quantity: DnResNet channels
    aspect: budget
    thesis: 128
    quote: "our DnResNet used 128 feature map channels"
    ours: parameters.dn_width
  - quantity: evaluation images
    aspect: protocol
    thesis: 100
    quote: "For each track, 800 training images, 100 validation images, and 100 test images were given."
    note: "Tables 3.3-3.5 are the organisers' scores on the 100 test images"
    ours: parameters.n_eval_images

06_robot_trials:
  - quantity: novel objects
    aspect: protocol
    thesis: 6
    quote: "real robotic grasping for 6 novel, small objects with 5 repetitions"
    ours: count:protocol.table_2_2.objects
  - quantity: repetitions per object
    aspect: budget
    thesis: 5
    quote: "real robotic grasping for 6 novel, small objects with 5 repetitions"
    ours: parameters.repetitions
  - quantity: hold time (s)
    aspect: protocol
    thesis: 3
    quote: "holding an object for more than 3 sec"
    ours: parameters.hold_s
