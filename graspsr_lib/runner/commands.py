"""The argument parsers of the ``detect``, ``calibrate``, ``upscale``, ``export`` and ``train`` subcommands (argparse code lives in ``runner/``).

They are defined here, without importing the detector or SR code (torch, OpenCV), so that ``graspsr
--help`` starts fast; the CLI imports :func:`graspsr_lib.grasp.detect.run_detect` and
:func:`graspsr_lib.sr.upscale.run_upscale` only when the subcommand runs. The few constants the help
texts need are repeated here; ``tests/runner/test_cli.py`` checks they equal the library's.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path

#: As ``graspsr_lib.grasp.detect``: the notebook that trains the default detector, and its file name.
DETECT_TRAINING_NOTEBOOK = "03_cornell_grasp_detection"
DEFAULT_CHECKPOINT_NAME = "ours360.pt"
#: As ``graspsr_lib.grasp.crop.CROP_SIZE_PX``: the side of the centred window ``detect`` searches, pixels.
DETECT_WINDOW_PX = 360
#: As ``graspsr_lib.sr.upscale.CHAIN_SCALES``: the factors of the trained EMBSR chains.
CHAIN_SCALES: tuple[int, ...] = (2, 4, 8)
#: As ``graspsr_lib.common.onnx_runtime.BACKEND_CHOICES``: the runtimes ``--backend`` accepts.
BACKEND_CHOICES: tuple[str, ...] = ("torch", "onnxruntime", "openvino", "auto")


#: As ``graspsr_lib.robot.calibration_map.SERIALISABLE``: the maps ``calibrate`` can write.
CALIBRATION_METHODS: tuple[str, ...] = ("lasso_affine", "ols_affine", "homography", "quadratic")
#: As ``graspsr_lib.robot.detector_view.DEFAULT_MARGIN_MM``: the learned workspace's margin, mm.
DETECT_MARGIN_MM = 50.0

#: Environment variable giving ``--backend``'s default (``auto`` when unset); the test suite pins it to torch.
BACKEND_ENV = "GRASPSR_BACKEND"


def add_backend_option(parser: argparse.ArgumentParser) -> None:
    """``--backend torch|onnxruntime|openvino|auto``; default ``$GRASPSR_BACKEND`` or ``auto`` (the fastest
    measured here). A bad ``$GRASPSR_BACKEND`` is refused when the command runs, naming the variable."""
    parser.add_argument("--backend", choices=BACKEND_CHOICES, default=os.environ.get(BACKEND_ENV, "auto"),
                        help=f"inference runtime; auto (default, or ${BACKEND_ENV}) = the fastest available one, "
                             "measured once per machine and model (recorded in the cache folder), torch when no "
                             "other runs")


def _int_at_least(text: str, minimum: int, below: str) -> int:
    """``text`` as an integer >= ``minimum``; ``argparse.ArgumentTypeError`` saying ``below`` otherwise."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"{value} {below} (expected >= {minimum})")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1 (``--tile 0`` or ``--top-k 0`` is refused, not read as the default)."""
    return _int_at_least(text, 1, "is not a positive integer")


def non_negative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    return _int_at_least(text, 0, "is negative")


def add_detect_command(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``detect RGB [DEPTH] [--checkpoint PATH] [--top-k K] [--out-dir DIR]`` (run by ``run_detect``)."""
    parser = subparsers.add_parser(
        "detect", help="grasps for your own RGB(-D) image from a trained detector",
        description=f"Grasps for your own RGB(-D) image. As in the Cornell test protocol, only the centred "
                    f"{DETECT_WINDOW_PX}x{DETECT_WINDOW_PX} window of a larger image is searched (an image "
                    f"smaller than {DETECT_WINDOW_PX} in a side is used whole); the grasps are given in the "
                    "whole image's pixel coordinates. Writes <stem>_grasps.json and <stem>_grasps.png.")
    parser.add_argument("rgb", type=Path, help="8-bit RGB image (PNG, JPEG, ...)")
    parser.add_argument("depth", type=Path, nargs="?", default=None,
                        help="depth: float TIFF in metres or 16-bit PNG in millimetres (RG-D detectors)")
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help=f"detector checkpoint file (default: the default profile's {DEFAULT_CHECKPOINT_NAME} "
                             f"from {DETECT_TRAINING_NOTEBOOK})")
    parser.add_argument("--top-k", type=positive_int, default=5, help="grasps kept after NMS (>= 1)")
    parser.add_argument("--out-dir", type=Path, default=None, help="where the JSON and PNG go (default: beside RGB)")
    parser.add_argument("--intrinsics", default=None, metavar="FX,FY,CX,CY",
                        help="camera intrinsics in pixels (integer coordinates at pixel centres): with DEPTH, each "
                             "grasp is also given in the camera frame (metres, approach along the optical axis, "
                             "width in mm)")
    parser.add_argument("--calibration", type=Path, default=None, metavar="MAP",
                        help="a vision-to-robot map written by `graspsr calibrate`: the detector sees the image "
                             "as in the robot trials (masked outside the learned workspace) and each grasp is "
                             "also given in robot coordinates (x, y, z, rotation, opening)")
    parser.add_argument("--mm-per-px", type=float, default=None,
                        help="with --calibration: resample the image so that one detector pixel spans this many "
                             "mm (e.g. 1.9, the rendered training data's); default the camera's own scale")
    parser.add_argument("--margin-mm", type=float, default=DETECT_MARGIN_MM,
                        help=f"with --calibration: the learned workspace grown by this much is shown, the rest "
                             f"masked (default {DETECT_MARGIN_MM:g})")
    add_backend_option(parser)
    return parser


def add_calibrate_command(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``calibrate SAMPLES.csv [--method M] [--table-z MM] [--folds K] [--out MAP]`` (run by
    ``graspsr_lib.robot.calibrated_detect.run_calibrate``)."""
    parser = subparsers.add_parser(
        "calibrate", help="fit the vision-to-robot map (thesis Section 2.2.5) from your (pixel, robot) pairs",
        description="Fit the learned vision-to-robot map of the thesis's Section 2.2.5 (LASSO affine by default) "
                    "from your robot's (pixel, robot) samples, and write it as JSON with its k-fold held-out "
                    "error and the learned workspace (the samples' bounding box). SAMPLES.csv needs columns "
                    "u_px, v_px (pixels, integer at pixel centres) and x_mm, y_mm (robot frame).")
    parser.add_argument("samples", type=Path, help="CSV of (pixel, robot) pairs: u_px, v_px, x_mm, y_mm")
    parser.add_argument("--method", default="lasso_affine", choices=CALIBRATION_METHODS,
                        help="the map (default lasso_affine, the thesis's)")
    parser.add_argument("--table-z", type=float, default=None, metavar="MM",
                        help="the table top's height in the robot frame (enables the grasp height z in detect)")
    parser.add_argument("--folds", type=positive_int, default=5, help="folds of the held-out error (>= 1)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the folds")
    parser.add_argument("--out", type=Path, default=None,
                        help="the map file (default <samples stem>_calibration.json beside SAMPLES.csv)")
    return parser


def add_upscale_command(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``upscale IMAGE --scale N [--no-self-ensemble] [--out PATH]`` (run by ``run_upscale``)."""
    parser = subparsers.add_parser("upscale", help="upscale your own image with a trained EMBSR chain")
    parser.add_argument("image", type=Path, help="8-bit image file (PNG, JPEG, ...)")
    parser.add_argument("--scale", type=int, required=True, choices=CHAIN_SCALES, help="upscaling factor")
    parser.add_argument("--out", type=Path, default=None,
                        help="output PNG (default <image stem>_embsr_x<scale>.png beside the image)")
    parser.add_argument("--no-self-ensemble", action="store_true",
                        help="one pass per module instead of the 8-variant geometric self-ensemble (8x faster)")
    parser.add_argument("--profile", default="default", help="profile whose trained chain to use")
    parser.add_argument("--tile", type=positive_int, default=None,
                        help="tile side in LR pixels, >= 1 (default: the chain's)")
    parser.add_argument("--overlap", type=non_negative_int, default=None,
                        help="tile overlap in LR pixels, >= 0 (default: the chain's)")
    add_backend_option(parser)
    return parser


def add_export_command(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``export detector|sr ...`` (run by ``grasp.export.run_export_detector`` / ``sr.export.run_export_sr``)."""
    parser = subparsers.add_parser("export", help="ONNX files (with sidecar JSON) of a detector or an EMBSR chain")
    parser.add_argument("what", choices=["detector", "sr"], help="detector checkpoint or the EMBSR chain's modules")
    parser.add_argument("--out-dir", type=Path, required=True, help="folder for the .onnx and .json files")
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help=f"detector: checkpoint file (default: the default profile's {DEFAULT_CHECKPOINT_NAME})")
    parser.add_argument("--scale", type=int, choices=CHAIN_SCALES, default=2, help="sr: the chain's factor")
    parser.add_argument("--profile", default="default", help="sr: profile whose trained chain to export")
    parser.add_argument("--int8", action="store_true",
                        help="detector: also write an int8 copy (post-training static quantisation, calibrated "
                             "on --calibration-dir); offered only on a CPU with VNNI")
    parser.add_argument("--calibration-dir", type=Path, default=None,
                        help="detector --int8: folder of TRAINING images (PNG/JPEG, the centred window is used)")
    parser.add_argument("--allow-slow-int8", action="store_true",
                        help="detector --int8 on a CPU without VNNI (slower than fp32; to measure accuracy)")
    return parser


#: The ``train`` subcommand's models and where each one's work lives (imported when it runs).
TRAIN_TARGETS: tuple[str, ...] = ("detector", "sr")
RENDERED_SIZES: tuple[str, ...] = ("smoke", "default", "paper")


def add_train_command(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``train detector|sr --config FILE.json --run-dir DIR [data source] [--device D] [--stop-after N]``.

    Run alone (one process) or under ``torchrun --nproc_per_node N -m graspsr_lib train ...`` (data
    parallel: the config's ``batch_size`` is the global batch). Run by
    :func:`graspsr_lib.grasp.train_command.run_train_detector` / :func:`graspsr_lib.sr.train_command.run_train_sr`.
    """
    parser = subparsers.add_parser(
        "train", help="train one detector or one SR module (also under torchrun, data parallel)",
        description="Train one grasp detector or one SR module from a JSON config, alone or under "
                    "'torchrun --nproc_per_node N -m graspsr_lib train ...' (gloo on CPU, nccl on CUDA; the "
                    "config's batch_size is the global batch, split over the processes). Rank 0 writes the "
                    "checkpoint and the results in --run-dir; a run dir with a checkpoint resumes.")
    parser.add_argument("target", choices=TRAIN_TARGETS, help="what to train")
    parser.add_argument("--config", type=Path, required=True,
                        help="JSON file: detector {\"spec\": {...DetectorSpec}, \"train_config\": {...}}; "
                             "sr {\"train_config\": {...sr TrainConfig}}")
    parser.add_argument("--run-dir", type=Path, required=True,
                        help="checkpoint and results folder (all ranks must see the same one)")
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--cornell", type=Path, default=None, help="detector: a Cornell-format folder")
    source.add_argument("--rendered", choices=RENDERED_SIZES, default=None,
                        help="detector: the rendered Cornell-format dataset of this size (built if absent)")
    source.add_argument("--photos", default=None,
                        help="sr: 'embedded' (the package's photographs) or a folder of PNG/JPEG images")
    parser.add_argument("--val-images", type=non_negative_int, default=0,
                        help="detector: the last N images (dataset order) select the epoch (default 0: the last epoch)")
    parser.add_argument("--device", default="cpu", help="cpu or cuda (under torchrun: cuda:LOCAL_RANK)")
    parser.add_argument("--stop-after", type=positive_int, default=None,
                        help="stop after this many epochs (detector) or iterations (sr), checkpoint written")
    return parser
