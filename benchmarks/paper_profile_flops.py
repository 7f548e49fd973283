"""Training FLOPs of the paper profile (notebooks/profiles/paper.yaml) and the GPU hours they imply.

A simple conv count: every ``Conv2d``/``Linear`` of one forward pass costs ``2 * C_in / groups * k_h * k_w``
multiply-adds-as-two-FLOPs per output value (hooks on a real forward of one sample; batch norm, activations,
pixel shuffles and the loss are left out); a training sample costs 3 forward passes (forward, and the
backward's input and weight gradients). Counts per notebook of the paper profile:

* 03 (Table 2.1): the 8 rows x (5 object-wise + 5 image-wise folds) = 80 trainings of 500 epochs on
  885 Cornell images x 4/5 (training folds) x 0.85 (less the validation share), plus 8 x 5 x 500
  validation passes of 885 x 4/5 x 0.15 images (forward only);
* 04 and 05 (EMBSR): each EDSR-PP module (32 blocks, 256 channels, 48 px LR patches, batch 16) trains
  300,000 iterations and each DnResNet denoiser (16 blocks, 128 channels, scale 1) as many, a recycled
  (fine-tuned) module 100,000; the counts per notebook are in ``MODULES``;
* 06: one Darknet-19 360 transfer training of 500 epochs on the rendered paper dataset (``RENDERED_IMAGES``).

``--tflops`` is the assumed sustained training throughput (default 40 TFLOP/s: about a quarter of an
H100's dense TF32 peak, typical of convolution training at these sizes); time = FLOPs / throughput /
GPUs (perfect data-parallel scaling, an upper bound on the speed-up). Writes
``results/benchmarks/paper_profile_flops.json``. Runs on a CPU in seconds (one forward per model).
"""
from __future__ import annotations

import argparse

import torch

from graspsr_lib.common.benchmarks import write_benchmark

CORNELL_IMAGES = 885
RENDERED_IMAGES = 885
EPOCHS = 500
SR_ITERATIONS = 300_000
SR_BATCH, SR_PATCH = 16, 48
FINE_TUNE = 100_000 / SR_ITERATIONS
MODULES = {"04_div2k_sr": {"edsr_pp": 3 + 2 * FINE_TUNE},
           "05_ntire2018_tracks": {"dnresnet": 2, "edsr_pp": 4 * FINE_TUNE}}
"""Long trainings per notebook in units of one 300,000-iteration training (graspsr_lib/sr/embsr.py: three
SR modules and the two sequential fine-tunes ``sr4to2_seq``/``sr2to1_seq`` in 04; two denoisers and four
recycled modules of 100,000 iterations in 05); every EDSR-PP counted at scale 2."""


def forward_flops(model: torch.nn.Module, shape: tuple[int, ...]) -> float:
    """FLOPs of one forward pass of ``model`` on one input of ``shape`` ``(C, H, W)`` (conv/linear only)."""
    total = [0.0]

    def hook(module: torch.nn.Module, _inputs: tuple, output: torch.Tensor) -> None:
        if isinstance(module, torch.nn.Conv2d):
            k = module.kernel_size[0] * module.kernel_size[1] * module.in_channels / module.groups
            total[0] += 2.0 * k * output.numel()
        elif isinstance(module, torch.nn.Linear):
            total[0] += 2.0 * module.in_features * output.numel()

    handles = [m.register_forward_hook(hook) for m in model.modules() if isinstance(m, (torch.nn.Conv2d, torch.nn.Linear))]
    model.eval()
    with torch.no_grad():
        model(torch.zeros((1, *shape)))
    for h in handles:
        h.remove()
    return total[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tflops", type=float, default=40.0, help="assumed sustained TFLOP/s per GPU")
    args = parser.parse_args()
    from graspsr_lib.grasp.experiments import THESIS_ROWS
    from graspsr_lib.sr.networks import build_network

    rows = {}
    for row in THESIS_ROWS:
        model = row.detector(1.0).build(0)
        rows[row.label()] = forward_flops(model, (3, row.input_size, row.input_size))
    n_train = CORNELL_IMAGES * 4 / 5 * 0.85
    n_val = CORNELL_IMAGES * 4 / 5 * 0.15
    folds = 10
    nb03 = sum(f * (3 * n_train + n_val) * EPOCHS * folds for f in rows.values())
    sr = {"edsr_pp": forward_flops(build_network("edsr_pp", scale=2), (3, SR_PATCH, SR_PATCH)),
          "dnresnet": forward_flops(build_network("dnresnet"), (3, SR_PATCH, SR_PATCH))}
    per_module = {k: 3 * v * SR_BATCH * SR_ITERATIONS for k, v in sr.items()}
    nb = {"03_cornell_grasp_detection": nb03,
          **{name: sum(per_module[k] * n for k, n in counts.items()) for name, counts in MODULES.items()},
          "06_robot_trials": rows["Darknet-19 360 offset RGB"] * 3 * RENDERED_IMAGES * 0.85 * EPOCHS}
    hours = {name: flops / (args.tflops * 1e12) / 3600 for name, flops in nb.items()}
    record = {"assumed_tflops_per_gpu": args.tflops,
              "detector_forward_gflops_per_image": {k: v / 1e9 for k, v in rows.items()},
              "sr_forward_gflops_per_48px_patch": {k: v / 1e9 for k, v in sr.items()},
              "sr_training_pflops_per_module": {k: v / 1e15 for k, v in per_module.items()},
              "notebook_training_pflops": {k: v / 1e15 for k, v in nb.items()},
              "gpu_hours_1_gpu": hours, "gpu_hours_8_gpus": {k: v / 8 for k, v in hours.items()}}
    print(write_benchmark("paper_profile_flops", record))
    for name in nb:
        print(f"{name}: {nb[name] / 1e15:.1f} PFLOP, {hours[name]:.1f} h on 1 GPU at {args.tflops} TFLOP/s")


if __name__ == "__main__":
    main()
