"""``graspsr detect RGB [DEPTH]``: grasps for a user's own image from a trained detector checkpoint.

The image goes through the test-time protocol of the Cornell evaluation: the centred 360x360 window
(:func:`~graspsr_lib.grasp.crop.evaluation_crop`), resized to the detector's input size (224 for "Ours
224"); an image smaller than 360 in a side is used whole (the detector is fully convolutional; at least
32 pixels, the stride, per side). The most probable grasps after rectangle NMS are written as JSON in
the image's pixel coordinates, and drawn on the image as an overlay PNG.

Inputs: an 8-bit RGB image (3 channels; grey, alpha or 16-bit images are refused with the reason); the
depth, needed by RG-D detectors, as a float TIFF in metres (Cornell's ``d.tiff``) or a 16-bit PNG in
millimetres; it must be finite (holes as 0) and the size of the image.

Only the centred 360x360 window of a larger image is searched: grasps outside it are never found (the
JSON's ``window`` gives the searched region in image pixels and says so). A predicted centre that falls
outside the image (the offset reparametrisation lets a cell at the border predict one) is moved onto the
image's edge, keeping its angle and size (:func:`clip_to_image`).

Metric frames: ``--intrinsics fx,fy,cx,cy`` with a depth image adds each grasp in the camera frame (metres,
approach along the optical axis, width in mm); ``--calibration MAP`` (written by ``graspsr calibrate``) shows
the detector the image as the robot trials do (masked outside the map's learned workspace, optionally
resampled to ``--mm-per-px``) and adds each grasp in robot coordinates (x, y, z, rotation, opening), by the
trials' own code (:mod:`graspsr_lib.robot.calibrated_detect`); the JSON's ``frames`` says what each means.

Default checkpoint: ``results/default/03_cornell_grasp_detection/ours360.pt``, the default profile's
Ours(360) (Darknet-19, offset, RGB), committed with its provenance and its cache key. Checkpoints are read
with ``weights_only=True`` (a pickle holding code is refused, never run). When the key recorded in the file
no longer matches the current code (or no key is recorded), it is loaded with a warning, returned in the
JSON's ``warnings``, that names the command regenerating it (:data:`REGENERATE_COMMAND`).
"""
from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path
from typing import Any, NamedTuple

import cv2
import numpy as np
import tifffile

from graspsr_lib import paths
from graspsr_lib.grasp.crop import CROP_SIZE_PX, CropWindow, evaluation_crop
from graspsr_lib.grasp.detector import GraspDetector, load_checkpoint
from graspsr_lib.grasp.encoding import STRIDE_PX
from graspsr_lib.grasp.inference import Detections, detect_in_window
from graspsr_lib.grasp.rectangles import grasp_to_corners
from graspsr_lib.common.atomic import atomic_write_bytes, atomic_write_text
from graspsr_lib.common.cache import staleness

TRAINING_NOTEBOOK = "03_cornell_grasp_detection"
DEFAULT_CHECKPOINT_NAME = "ours360.pt"
REGENERATE_COMMAND = f"graspsr run {TRAINING_NOTEBOOK} --profile default"
"""The command that writes ``ours360.pt`` again with the current code."""
CACHE_KEY_ENTRY = "cache_key"
"""The entry of a detector checkpoint's ``extra`` holding the key record of the run that trained it."""
CALIBRATED_NOTE = ("with --calibration the detector saw the image as in the robot trials: centred on the image, "
                   "pixels outside the learned workspace (grown by margin_mm) replaced by the table's median colour "
                   "and plane depth, resampled to mm_per_px when given (null: the camera's own scale)")
SEARCH_NOTE = ("only the centred 360x360 window of the image is searched (the whole image when a side is under "
               "360 pixels); grasps outside it are not found")


class CommittedDetector(NamedTuple):
    """Weights loaded from a committed checkpoint: the model, its ``extra`` and the staleness warnings."""

    model: GraspDetector
    extra: dict[str, Any]
    warnings: list[str]


def weights_warnings(extra: dict[str, Any], path: Path, *, regenerate: str = REGENERATE_COMMAND) -> list[str]:
    """Why the current code might not produce the weights at ``path`` (empty when it would): no cache key
    recorded in ``extra``, or the recorded key's code fingerprint or package versions no longer match
    (:func:`graspsr_lib.common.cache.staleness`). Each message names the file (repository-relative when
    inside it) and ``regenerate``."""
    record = extra.get(CACHE_KEY_ENTRY)
    shown = paths.display_path(path)
    if not isinstance(record, dict):
        return [f"{shown}: records no cache key, so whether the current code would produce these weights is "
                f"unknown; regenerate them with `{regenerate}`"]
    reasons = staleness(record)
    if not reasons:
        return []
    return [f"{shown}: stale weights, the current code would not produce them ({'; '.join(reasons)}); "
            f"regenerate them with `{regenerate}`"]


def load_committed_detector(path: Path, *, regenerate: str = REGENERATE_COMMAND) -> CommittedDetector:
    """Load detector weights (e.g. ``ours360.pt``) safely, warning (``warnings.warn`` and returned) when
    they are stale or record no cache key; :class:`~graspsr_lib.common.checkpoints.CheckpointError` naming
    ``path`` for anything that is not a detector checkpoint (a folder, a pickle holding code, ...)."""
    path = Path(path)
    loaded = load_checkpoint(path)
    found = weights_warnings(loaded.extra, path, regenerate=regenerate)
    for message in found:
        warnings.warn(message, stacklevel=2)
    return CommittedDetector(loaded.model, loaded.extra, found)


def default_checkpoint(profile: str = "default") -> Path:
    """``results/<profile>/03_cornell_grasp_detection/ours360.pt``."""
    return paths.results_dir(profile) / TRAINING_NOTEBOOK / DEFAULT_CHECKPOINT_NAME


def read_rgb(path: Path) -> np.ndarray:
    """uint8 ``(H, W, 3)`` RGB from an 8-bit 3-channel image file; ``ValueError`` naming the file otherwise."""
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise FileNotFoundError(f"{path}: no image file there (or not readable as one)")
    if image.dtype != np.uint8:
        raise ValueError(f"{path}: {image.dtype} pixels; expected an 8-bit RGB image")
    if image.ndim != 3 or image.shape[2] != 3:
        channels = 1 if image.ndim == 2 else image.shape[2]
        raise ValueError(f"{path}: {channels} channel(s); expected an RGB image with 3 channels")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def read_depth(path: Path, shape: tuple[int, int]) -> np.ndarray:
    """float32 ``(H, W)`` metres from a float TIFF (metres) or a 16-bit PNG (millimetres)."""
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no depth file there")
    if path.stat().st_size == 0:
        raise ValueError(f"{path}: empty depth file (0 bytes); expected a float TIFF in metres or a 16-bit PNG "
                         "in millimetres")
    if path.suffix.lower() in (".tif", ".tiff"):
        try:
            depth = np.asarray(tifffile.imread(path), dtype=np.float32)
        except Exception as error:  # noqa: BLE001 - tifffile raises several types for a damaged file
            raise ValueError(f"{path}: not a readable TIFF ({type(error).__name__}: {error}); expected a float "
                             "TIFF depth in metres") from None
    else:
        raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if raw is None or raw.dtype != np.uint16 or raw.ndim != 2:
            raise ValueError(f"{path}: expected a float TIFF in metres or a single-channel 16-bit PNG in millimetres")
        depth = raw.astype(np.float32) / 1000.0
    if depth.shape != shape:
        raise ValueError(f"{path}: depth of shape {depth.shape}; expected {shape}, the image's (H, W)")
    if not np.isfinite(depth).all():
        raise ValueError(f"{path}: {int((~np.isfinite(depth)).sum())} NaN or infinite depth values; expected "
                         "finite depth in metres with holes as 0")
    return depth


def detection_window(shape: tuple[int, int], input_size: int) -> CropWindow:
    """The centred 360 window resized to ``input_size``; the whole image (square crop of its short side)
    when a side is under 360, resized by the same factor ``input_size / 360`` so that objects keep the scale
    the detector was trained at. ``ValueError`` when a side is under the 32-pixel stride."""
    height, width = shape
    if min(height, width) < STRIDE_PX:
        raise ValueError(f"image of {width}x{height} pixels; expected at least {STRIDE_PX} pixels per side "
                         "(the detector's stride)")
    size = min(CROP_SIZE_PX, height, width)
    scaled = input_size if size == CROP_SIZE_PX else max(STRIDE_PX, round(size * input_size / CROP_SIZE_PX))
    return evaluation_crop(shape, size=size, output_size=scaled)


def clip_to_image(detections: Detections, shape: tuple[int, int]) -> tuple[Detections, np.ndarray]:
    """The grasps with their centres clipped into the image of ``shape`` ``(H, W)``, and which were clipped.

    Coordinates are continuous image pixels (the image spans ``[0, W] x [0, H]``, pixel ``(i, j)`` centred
    at ``(j + 0.5, i + 0.5)``); a centre outside is moved to the nearest point of that rectangle, angle,
    opening and plate kept, corners recomputed. Returns ``(detections, clipped (K,) bool)``; probabilities
    and order are unchanged.
    """
    height, width = shape
    grasps = np.array(detections.grasps, dtype=np.float64, copy=True).reshape(-1, 5)
    centres = grasps[:, :2].copy()
    grasps[:, 0] = np.clip(grasps[:, 0], 0.0, float(width))
    grasps[:, 1] = np.clip(grasps[:, 1], 0.0, float(height))
    clipped = np.any(grasps[:, :2] != centres, axis=1)
    corners = np.array(detections.corners, dtype=np.float64, copy=True).reshape(-1, 4, 2)
    if clipped.any():
        corners[clipped] = grasp_to_corners(grasps[clipped])
    return Detections(corners=corners, grasps=grasps, probability=detections.probability), clipped


def detect_image(model: Any, rgb: np.ndarray, depth: np.ndarray | None, *, k: int = 5) -> Detections:
    """The ``k`` most probable grasps (after NMS) of ``model`` on an image, in image pixels, centres clipped
    into the image (:func:`clip_to_image`; ``model``: a :class:`GraspDetector` or an
    :class:`graspsr_lib.grasp.export.OnnxDetector`)."""
    if model.config.channels == "rgd" and depth is None:
        raise ValueError("this checkpoint is an RG-D detector: pass the DEPTH file as well")
    window = detection_window(rgb.shape[:2], model.config.input_size[0])
    found = detect_in_window(model, rgb, depth if depth is not None else np.zeros(rgb.shape[:2], np.float32),
                             window, k=k)
    return clip_to_image(found, rgb.shape[:2])[0]



def detections_json(detections: Detections, *, image: Path, checkpoint: Path, model: GraspDetector,
                    window: CropWindow | None = None,
                    checkpoint_warnings: list[str] | None = None) -> dict[str, Any]:
    """JSON-ready grasps: centre, angle (degrees, anticlockwise as displayed), opening ``w`` and plate ``h``
    (pixels), probability and the four corners (``p0 -> p1`` the opening), most probable first; the searched
    ``window`` (image pixels) and the ``checkpoint_warnings`` (as ``warnings``)."""
    searched = None if window is None else {"left": window.left, "top": window.top, "size": window.size,
                                            "resized_to": window.output_size, "note": SEARCH_NOTE}
    return {
        "image": str(image), "checkpoint": str(checkpoint), "detector": model.config.describe(),
        "coordinates": "image pixels, x right, y down; theta anticlockwise as displayed",
        "window": searched, "warnings": list(checkpoint_warnings or []),
        "grasps": [{"x": float(g[0]), "y": float(g[1]), "theta_deg": float(np.degrees(g[2])), "w": float(g[3]),
                    "h": float(g[4]), "probability": float(p), "corners": c.round(3).tolist()}
                   for g, p, c in zip(detections.grasps, detections.probability, detections.corners)],
    }


def overlay_png(rgb: np.ndarray, detections: Detections, path: Path) -> None:
    """Draw the grasps on the image (top-1 thick; opening edges red, plates blue) and write a PNG."""
    canvas = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    for rank, corners in reversed(list(enumerate(detections.corners))):
        pts = np.round(corners - 0.5).astype(np.int32)
        thickness = 3 if rank == 0 else 1
        for a, b, colour in ((0, 1, (0, 0, 255)), (2, 3, (0, 0, 255)), (1, 2, (255, 0, 0)), (3, 0, (255, 0, 0))):
            cv2.line(canvas, tuple(pts[a]), tuple(pts[b]), colour, thickness, cv2.LINE_AA)
    ok, encoded = cv2.imencode(".png", canvas)
    if not ok:
        raise OSError(f"{path}: the overlay could not be encoded as PNG")
    atomic_write_bytes(path, encoded.tobytes())


def _checkpoint_path(given: Path | None) -> Path:
    """The checkpoint to read: ``given`` or the default one; ``FileNotFoundError`` / ``ValueError`` saying
    what was expected (a .pt file) when it is missing or a folder."""
    if given is None:
        checkpoint = default_checkpoint()
        if not checkpoint.is_file():
            raise FileNotFoundError(f"no detector checkpoint at {checkpoint}: pass --checkpoint or run "
                                    f"`{REGENERATE_COMMAND}` first")
        return checkpoint
    if given.is_dir():
        raise ValueError(f"--checkpoint {given} is a folder; expected a detector checkpoint .pt file (e.g. "
                         f"{given / DEFAULT_CHECKPOINT_NAME} if it is there)")
    if not given.is_file():
        raise FileNotFoundError(f"no detector checkpoint at {given}: pass --checkpoint with a .pt file or run "
                                f"`{REGENERATE_COMMAND}` first")
    return given


def _out_dir(given: Path | None, rgb: Path) -> Path:
    """The output folder (created); ``ValueError`` when ``--out-dir`` is a file or cannot be created."""
    out_dir = given or rgb.parent
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"--out-dir {out_dir} is a file; expected a folder (created when missing) for the "
                         "JSON and PNG")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ValueError(f"--out-dir {out_dir}: cannot create the folder ({error.strerror or error}); expected a "
                         "writable folder path") from None
    return out_dir


def _metric_options(args: argparse.Namespace) -> tuple[Any, Any, Any]:
    """``(intrinsics or None, calibration or None, detector view or None)`` from ``--intrinsics``,
    ``--calibration``, ``--mm-per-px`` and ``--margin-mm`` (robot modules imported only when asked for)."""
    intrinsics = calibration = view = None
    if getattr(args, "intrinsics", None) is not None:
        from graspsr_lib.robot.grasp_frames import parse_intrinsics

        intrinsics = parse_intrinsics(args.intrinsics)
        if args.depth is None:
            raise ValueError("--intrinsics needs the DEPTH image (the camera frame's z comes from it)")
    if getattr(args, "calibration", None) is not None:
        from graspsr_lib.robot.calibration_map import load_calibration
        from graspsr_lib.robot.detector_view import DetectorView

        calibration = load_calibration(args.calibration)
        view = DetectorView(mm_per_px=args.mm_per_px, margin_mm=args.margin_mm)
    elif getattr(args, "mm_per_px", None) is not None:
        raise ValueError("--mm-per-px needs --calibration (the map gives the image's own mm per pixel)")
    return intrinsics, calibration, view


def run_detect(args: argparse.Namespace) -> int:
    """Run ``detect``: write ``<stem>_grasps.json`` and ``<stem>_grasps.png``; print their paths.

    ``args.backend`` picks the runtime (:func:`graspsr_lib.grasp.export.detect_runner`); the JSON's
    ``backend`` records which ran and why.

    Staleness warnings of the checkpoint go to stderr and into the JSON's ``warnings``.
    """
    try:
        checkpoint = _checkpoint_path(args.checkpoint)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # printed below, once, in the CLI's own format
            committed = load_committed_detector(checkpoint)
        for message in committed.warnings:
            print(f"graspsr detect: warning: {message}", file=sys.stderr)
        model = committed.model
        rgb = read_rgb(args.rgb)
        depth = read_depth(args.depth, rgb.shape[:2]) if args.depth is not None else None
        intrinsics, calibration, view = _metric_options(args)
        if model.config.channels == "rgd" and depth is None:
            raise ValueError("this checkpoint is an RG-D detector: pass the DEPTH file as well")
        window = detection_window(rgb.shape[:2], model.config.input_size[0])
        from graspsr_lib.grasp.export import detect_runner

        runner, choice = detect_runner(model, checkpoint, committed.extra, getattr(args, "backend", "torch"),
                                       window.output_size)
        extra: dict[str, Any] = {"backend": choice.as_record()}
        if calibration is None:
            detections = detect_image(runner, rgb, depth, k=args.top_k)
        else:
            from graspsr_lib.robot.calibrated_detect import detect_through_view

            detections, shown = detect_through_view(runner, model.config.input_size[0], rgb, depth, calibration, view,
                                                    k=args.top_k)
            window = None
            extra["detector_input"] = {**view.as_dict(), "scale_input_px_per_image_px": shown.scale,
                                       "centre_px": list(shown.anchor_px), "note": CALIBRATED_NOTE}
        if intrinsics is not None or calibration is not None:
            from graspsr_lib.robot.calibrated_detect import grasp_frames

            extra |= grasp_frames(detections, depth, intrinsics=intrinsics, calibration=calibration)
        out_dir = _out_dir(args.out_dir, args.rgb)
        json_path, png_path = out_dir / f"{args.rgb.stem}_grasps.json", out_dir / f"{args.rgb.stem}_grasps.png"
        atomic_write_text(json_path, json.dumps(detections_json(detections, image=args.rgb, checkpoint=checkpoint,
                                                                 model=model, window=window,
                                                                 checkpoint_warnings=committed.warnings)
                                         | extra, indent=1))
        overlay_png(rgb, detections, png_path)
    except (FileNotFoundError, ValueError, OSError) as error:
        print(f"graspsr detect: error: {error}", file=sys.stderr)
        return 2
    print(json_path)
    print(png_path)
    return 0
