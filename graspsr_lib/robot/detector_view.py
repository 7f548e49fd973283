"""What a grasp detector is shown of the robot camera's image (thesis Section 2.3.2, issue 13).

**No robot in the input.** The robot camera sees the arm's fixed base (and, at other poses, its links).
Everything outside the *learned workspace* (the bounding box of the calibration samples' robot ``(x, y)``,
:class:`~graspsr_lib.robot.calibration_map.RobotCalibration`, grown by ``margin_mm``) is masked: a pixel is
kept when the learned map sends it inside; every other pixel is replaced by the **fill**, the median colour
of the kept pixels (mostly table) and the depth of the table plane fitted to the image's depth
(:func:`~graspsr_lib.robot.grasp_planning.table_plane_depth`). Only the learned map is used, never the
simulator's camera model. At the default 50 mm margin the kept region of the simulated set-up ends at
robot x of about 100 mm (the samples start near x = 150 mm), 20 mm clear of the base's 158 mm box
(x <= 79 mm); parallax only moves the base's top further out, and the parked arm lies at x near 0. The
price: an object lying partly beyond the margin is shown cut at the mask's edge.

**Scale.** ``mm_per_px`` = ``None`` shows the image at the camera's own scale (the thesis's protocol: the
360x360 crop at 1.24 mm/px in the simulated set-up). A number resamples the image about its centre so that
one input pixel spans ``mm_per_px`` (the map's scale at the image centre divided by it): the rendered
training data's 1.90 mm/px (:data:`TRAINING_MM_PER_PX`) makes the 446 mm of the crop 235 px; the input
stays 360x360 and the **padding** beyond the image is the same fill as the mask (at 1.9 mm/px the learned
workspace with its margin, about 276 x 400 mm, is 145 x 210 px, so everything padded would be masked
anyway). Colour is pre-blurred (Gaussian, sigma ``0.5 sqrt(1/s^2 - 1)`` for a factor ``s < 1``) and
resampled bilinearly; depth and the segmentation nearest.

**Pixels.** The input's grasps are in the detector's continuous pixels (pixel ``i`` covers ``[i, i + 1)``,
:mod:`graspsr_lib.grasp.crop`); :meth:`DetectorInput.to_image_px` turns them into the image's pixels with
integer coordinates at pixel centres (the calibration's, :mod:`graspsr_lib.robot.camera`). At the native
scale the input is the image itself and the conversion is ``-0.5``.

The trials (:mod:`graspsr_lib.robot.trials`) and ``graspsr detect --calibration`` both build the input
with :func:`detector_input`.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import cv2
import numpy as np

from graspsr_lib.robot.calibration_map import RobotCalibration
from graspsr_lib.robot.camera import CORNELL_OBJECT_RANGE_M, KINECT_FOCAL_PX
from graspsr_lib.robot.grasp_planning import table_plane_depth

INPUT_SIZE_PX = 360
"""Side of the detector input (the thesis's crop)."""
TRAINING_MM_PER_PX = 1000.0 * CORNELL_OBJECT_RANGE_M / KINECT_FOCAL_PX
"""Scale of the rendered Cornell-format training data at the objects: 1000 mm / 525 px = 1.90 mm/px."""
DEFAULT_MARGIN_MM = 50.0


@dataclass(frozen=True)
class DetectorView:
    """How the image is shown to a detector: ``mm_per_px`` (``None``: the camera's own scale) and whether
    pixels outside the learned workspace grown by ``margin_mm`` are masked."""

    mm_per_px: float | None = None
    margin_mm: float = DEFAULT_MARGIN_MM
    mask_outside_workspace: bool = True

    def __post_init__(self) -> None:
        if self.mm_per_px is not None and not (math.isfinite(self.mm_per_px) and self.mm_per_px > 0):
            raise ValueError(f"DetectorView: mm_per_px = {self.mm_per_px}; expected a positive number of mm per "
                             "pixel or None (the camera's own scale)")
        if not (math.isfinite(self.margin_mm) and self.margin_mm >= 0):
            raise ValueError(f"DetectorView: margin_mm = {self.margin_mm}; expected >= 0 mm")

    def as_dict(self) -> dict:
        """JSON-ready record."""
        return asdict(self)


@dataclass
class DetectorInput:
    """The detector's input and how it relates to the image.

    Attributes:
        rgb: uint8 ``(S, S, 3)``; depth: float32 ``(S, S)`` metres (0 = hole).
        shown: bool ``(S, S)``: the pixel shows the scene (not the fill).
        segmentation: int32 ``(S, S)`` body ids of the shown pixels, -1 elsewhere (``None`` when none given).
        scale: input pixels per image pixel (1 at the camera's own scale).
        anchor_px: the image point (integer = pixel centre) at the input's centre.
    """

    rgb: np.ndarray
    depth: np.ndarray
    shown: np.ndarray
    segmentation: np.ndarray | None
    scale: float
    anchor_px: tuple[float, float]

    def to_image_px(self, grasps: np.ndarray) -> np.ndarray:
        """Grasps ``(K, 5)`` ``[x, y, theta, w, h]`` in the input's continuous pixels -> the image's pixels
        (integer = pixel centre); ``theta`` kept, ``w`` and ``h`` divided by :attr:`scale`."""
        g = np.array(grasps, dtype=np.float64, copy=True).reshape(-1, 5)
        centre = self.rgb.shape[0] / 2.0
        g[:, 0] = self.anchor_px[0] + (g[:, 0] - centre) / self.scale
        g[:, 1] = self.anchor_px[1] + (g[:, 1] - centre) / self.scale
        g[:, 3:5] /= self.scale
        return g

    def to_input_px(self, grasps_image_px: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`to_image_px` (for drawing executed grasps on the input)."""
        g = np.array(grasps_image_px, dtype=np.float64, copy=True).reshape(-1, 5)
        centre = self.rgb.shape[0] / 2.0
        g[:, 0] = centre + (g[:, 0] - self.anchor_px[0]) * self.scale
        g[:, 1] = centre + (g[:, 1] - self.anchor_px[1]) * self.scale
        g[:, 3:5] *= self.scale
        return g


def workspace_mask(calibration: RobotCalibration, shape: tuple[int, int], margin_mm: float) -> np.ndarray:
    """bool ``(H, W)``: pixels (integer = centre) whose learned-map robot ``(x, y)`` lies in the learned
    workspace grown by ``margin_mm``."""
    height, width = shape
    v, u = np.mgrid[0:height, 0:width]
    robot = calibration(np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float64))
    return calibration.workspace_contains(robot, margin_mm).reshape(height, width)


def view_scale(calibration: RobotCalibration | None, view: DetectorView, shape: tuple[int, int]) -> float:
    """Input pixels per image pixel: 1 at the camera's own scale, else the map's mm/px at the image centre
    divided by ``view.mm_per_px`` (``ValueError`` when a scale is asked for without a calibration)."""
    if view.mm_per_px is None:
        return 1.0
    if calibration is None:
        raise ValueError("a detector-input scale in mm/px needs the calibration (its map gives the image's mm/px)")
    centre = np.array([(shape[1] - 1) / 2.0, (shape[0] - 1) / 2.0])
    return calibration.mm_per_px(centre) / view.mm_per_px


def _warp(image: np.ndarray, matrix: np.ndarray, size: int, interpolation: int, border: float) -> np.ndarray:
    return cv2.warpAffine(image, matrix, (size, size), flags=interpolation | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=border)


def detector_input(rgb: np.ndarray, depth: np.ndarray, calibration: RobotCalibration | None, view: DetectorView, *,
                   segmentation: np.ndarray | None = None, size: int = INPUT_SIZE_PX) -> DetectorInput:
    """The ``size`` x ``size`` input of an image ``rgb`` uint8 ``(H, W, 3)`` with ``depth`` float32 ``(H, W)``
    metres, centred on the image centre, at ``view``'s scale, masked outside the learned workspace (see
    the module docstring; ``calibration`` may be ``None`` only for an unmasked view at the camera's scale).
    ``segmentation`` ``(H, W)`` (simulator truth, for tests) is carried along."""
    rgb, depth = np.asarray(rgb), np.asarray(depth, dtype=np.float32)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"detector_input: rgb {rgb.shape} {rgb.dtype}; expected uint8 (H, W, 3)")
    if depth.shape != rgb.shape[:2]:
        raise ValueError(f"detector_input: depth {depth.shape}; expected {rgb.shape[:2]}, the image's (H, W)")
    needs = view.mask_outside_workspace or view.mm_per_px is not None
    if needs and not isinstance(calibration, RobotCalibration):
        raise ValueError(f"detector_input: {view} needs a RobotCalibration (the learned map with its workspace, "
                         f"graspsr_lib.robot.calibration_map), got {type(calibration).__name__}")
    shape = rgb.shape[:2]
    scale = view_scale(calibration, view, shape)
    anchor = ((shape[1] - 1) / 2.0, (shape[0] - 1) / 2.0)
    # input pixel index i (centre at continuous i + 0.5) -> image pixel anchor + (i + 0.5 - size / 2) / scale
    offset = (0.5 - size / 2.0) / scale
    matrix = np.array([[1.0 / scale, 0.0, anchor[0] + offset], [0.0, 1.0 / scale, anchor[1] + offset]])
    kept = workspace_mask(calibration, shape, view.margin_mm) if view.mask_outside_workspace else np.ones(shape, bool)
    source = rgb
    if scale < 1.0:
        source = cv2.GaussianBlur(rgb, (0, 0), 0.5 * math.sqrt(1.0 / scale**2 - 1.0))
    exact = scale == 1.0 and float(anchor[0] + offset).is_integer() and float(anchor[1] + offset).is_integer()
    colour = _warp(source, matrix, size, cv2.INTER_NEAREST if exact else cv2.INTER_LINEAR, 0)
    shown = _warp(kept.astype(np.uint8), matrix, size, cv2.INTER_NEAREST, 0).astype(bool)
    warped_depth = _warp(depth, matrix, size, cv2.INTER_NEAREST, 0)
    fill_colour = np.median(rgb[kept], axis=0) if kept.any() else np.median(rgb.reshape(-1, 3), axis=0)
    out_rgb = np.where(shown[..., None], colour, np.rint(fill_colour).astype(np.uint8)).astype(np.uint8)
    if (depth > 0).sum() >= 3:
        fill_depth = _plane_in_input(table_plane_depth(depth), matrix, size)
    else:
        fill_depth = np.zeros((size, size), np.float32)
    out_depth = np.where(shown, warped_depth, fill_depth).astype(np.float32)
    seg = None
    if segmentation is not None:
        seg = _warp(np.asarray(segmentation, np.float32), matrix, size, cv2.INTER_NEAREST, -1).astype(np.int32)
        seg[~shown] = -1
    return DetectorInput(out_rgb, out_depth, shown, seg, float(scale), anchor)


def _plane_in_input(plane: np.ndarray, matrix: np.ndarray, size: int) -> np.ndarray:
    """The fitted table plane's depth ``(H, W)`` evaluated at every input pixel, beyond the image's border
    too: ``1 / z`` is affine in the pixel, so it is refitted from the plane and evaluated at the input's
    image positions. float32 ``(size, size)`` metres."""
    v, u = np.mgrid[0:plane.shape[0]:8, 0:plane.shape[1]:8]
    design = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], axis=1).astype(np.float64)
    coefficients = np.linalg.lstsq(design, 1.0 / plane[::8, ::8].ravel().astype(np.float64), rcond=None)[0]
    j, i = np.mgrid[0:size, 0:size]
    source_u = matrix[0, 0] * i + matrix[0, 2]
    source_v = matrix[1, 1] * j + matrix[1, 2]
    inverse = coefficients[0] * source_u + coefficients[1] * source_v + coefficients[2]
    return np.where(inverse > 0, 1.0 / np.maximum(inverse, 1e-9), 0.0).astype(np.float32)
