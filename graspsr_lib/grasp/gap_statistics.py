"""Statistics of Cornell-format images that put real and rendered data side by side (issue 12, item 5).

One estimator for every source, real or rendered, so that a difference is a difference of the data and not
of the measurement: nothing here uses the renderer's segmentation, only what a Cornell root holds (RGB,
``d.tiff`` range, rectangles).

Per image (:func:`image_statistics`):

* colour: mean R, G, B (0-255), mean HSV saturation and value (0-1), the colourfulness of Hasler and
  Suesstrunk (2003), the plate colour (median RGB of the border of the object's region, below);
* edges: mean Sobel gradient magnitude of the grey image (levels per pixel) and the share of Canny edge
  pixels (thresholds 50 / 150), over the whole image and over the object's region;
* the object mask (:func:`object_mask`): inside the region of interest (the bounding box of every
  rectangle grown by :data:`ROI_MARGIN_PX`), pixels whose CIE Lab colour differs from the plate's by more
  than :data:`COLOUR_DISTANCE` (lightness counted half, so that soft shadows stay plate) or that stand more
  than :data:`HEIGHT_M` above the plate plane (least squares on the region's border, Kinect intrinsics),
  opened, holes filled, and the components that touch a rectangle kept;
  its area in pixels and the sides of its minimum-area rectangle (``mask_length_px`` >= ``mask_width_px``);
* the opening widths of the positive rectangles (pixels) and the rectangle counts.

:func:`gap_table` compares sources statistic by statistic (median, and the Wasserstein-1 distance to the
real subset divided by the real spread); :func:`gap_figure` draws the distributions.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from scipy import ndimage
from scipy.stats import wasserstein_distance

from graspsr_lib.common.figures import new_figure
from graspsr_lib.grasp.cornell import CornellSample, load_cornell, opening_widths_px

ROI_MARGIN_PX = 40
"""The region of interest: the bounding box of all rectangles of the image grown by this many pixels."""
BORDER_PX = 6
"""Width of the region's border strip that gives the plate colour and the plate plane."""
COLOUR_DISTANCE = 14.0
"""CIE Lab distance (lightness weighted 0.5) from the plate colour above which a pixel is object."""
HEIGHT_M = 0.008
"""Height above the plate plane above which a pixel is object (Kinect depth steps are about 3 mm at 1 m)."""
FOCAL_PX = 525.0
"""Kinect v1 colour focal length at 640x480 (the same as :data:`graspsr_lib.robot.camera.KINECT_FOCAL_PX`;
``grasp`` never imports ``robot``)."""

IMAGE_STATISTICS: tuple[str, ...] = (
    "mean_r", "mean_g", "mean_b", "saturation", "value", "colourfulness",
    "plate_r", "plate_g", "plate_b", "gradient", "edge_density", "object_gradient", "object_edge_density",
    "object_saturation", "object_value", "mask_area_px", "mask_length_px", "mask_width_px", "positives",
    "negatives",
)
"""Columns of :func:`dataset_statistics` with one value per image (besides ``image_id``, ``object_id``)."""


def _roi(corners: np.ndarray, shape: tuple[int, int]) -> tuple[int, int, int, int]:
    """``(top, bottom, left, right)`` of the rectangles' bounding box grown by :data:`ROI_MARGIN_PX`."""
    points = corners.reshape(-1, 2)
    left, top = np.floor(points.min(axis=0)).astype(int) - ROI_MARGIN_PX
    right, bottom = np.ceil(points.max(axis=0)).astype(int) + ROI_MARGIN_PX
    return max(top, 0), min(bottom, shape[0]), max(left, 0), min(right, shape[1])


def _border(height: int, width: int) -> np.ndarray:
    """Bool ``(height, width)``: the outer :data:`BORDER_PX` pixels."""
    border = np.ones((height, width), bool)
    border[BORDER_PX:-BORDER_PX, BORDER_PX:-BORDER_PX] = False
    return border


def _height_above_plane(range_m: np.ndarray, border: np.ndarray, offset: tuple[int, int]) -> np.ndarray:
    """``(h, w)`` height (m) of each pixel's point above the plane fitted to the ``border`` points.

    ``range_m`` is the region's Cornell range (Euclidean distance to the camera centre); ``offset`` its
    top-left pixel in the 640x480 image (principal point 319.5, 239.5)."""
    h, w = range_m.shape
    v, u = np.mgrid[offset[0]:offset[0] + h, offset[1]:offset[1] + w].astype(np.float64)
    rays = np.stack([(u - 319.5) / FOCAL_PX, (v - 239.5) / FOCAL_PX, np.ones_like(u)], axis=-1)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    points = rays * range_m[..., None]
    valid = border & (range_m > 0.1) & np.isfinite(range_m)
    if valid.sum() < 10:
        return np.zeros((h, w))
    fit = points[valid]
    design = np.column_stack([fit[:, 0], fit[:, 1], np.ones(len(fit))])
    coef, *_ = np.linalg.lstsq(design, fit[:, 2], rcond=None)
    normal = np.array([coef[0], coef[1], -1.0])
    signed = (points @ normal + coef[2]) / np.linalg.norm(normal)
    # the camera sits at the origin, on the side of the plane the objects stand on
    side = np.sign(coef[2]) if coef[2] != 0 else 1.0
    return np.where(np.isfinite(signed), signed * side, 0.0)


def object_mask(rgb: np.ndarray, range_m: np.ndarray, positives: np.ndarray,
                negatives: np.ndarray) -> np.ndarray:
    """Bool ``(480, 640)`` estimate of the object's pixels from colour and depth (see the module docstring).

    Args:
        rgb: uint8 ``(H, W, 3)``; range_m: float ``(H, W)`` Cornell range, metres (0 = hole);
        positives, negatives: ``(P, 4, 2)`` / ``(Q, 4, 2)`` rectangle corners, pixels.
    """
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"object_mask: rgb of shape {rgb.shape} and dtype {rgb.dtype}; expected (H, W, 3) uint8")
    if np.shape(range_m) != rgb.shape[:2]:
        raise ValueError(f"object_mask: range_m of shape {np.shape(range_m)}; expected {rgb.shape[:2]}")
    corners = np.concatenate([np.reshape(positives, (-1, 4, 2)), np.reshape(negatives, (-1, 4, 2))])
    mask = np.zeros(rgb.shape[:2], bool)
    if not len(corners):
        return mask
    top, bottom, left, right = _roi(corners, rgb.shape[:2])
    if bottom - top <= 2 * BORDER_PX or right - left <= 2 * BORDER_PX:
        return mask
    patch = rgb[top:bottom, left:right]
    border = _border(bottom - top, right - left)
    lab = cv2.cvtColor(patch, cv2.COLOR_RGB2LAB).astype(np.float32)
    lab[..., 0] *= 100.0 / 255.0
    lab[..., 1:] -= 128.0
    plate = np.median(lab[border], axis=0)
    diff = lab - plate
    distance = np.sqrt((0.5 * diff[..., 0]) ** 2 + diff[..., 1] ** 2 + diff[..., 2] ** 2)
    height = _height_above_plane(np.asarray(range_m, dtype=np.float64)[top:bottom, left:right], border, (top, left))
    candidate = (distance > COLOUR_DISTANCE) | (height > HEIGHT_M)
    candidate = cv2.morphologyEx(candidate.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)).astype(bool)
    candidate = ndimage.binary_fill_holes(candidate)
    seeds = np.zeros_like(candidate, dtype=np.uint8)
    for rect in corners:
        cv2.fillPoly(seeds, [np.rint(rect - [left, top]).astype(np.int32)], 1)
    labels, count = ndimage.label(candidate)
    keep = np.setdiff1d(np.unique(labels[(seeds > 0) & candidate]), [0])
    mask[top:bottom, left:right] = np.isin(labels, keep) if count else False
    return mask


def _colourfulness(rgb: np.ndarray) -> float:
    """Hasler and Suesstrunk's colourfulness of uint8 RGB pixels ``(..., 3)`` (0 = grey; vivid > 100)."""
    r, g, b = (rgb[..., k].astype(np.float64) for k in range(3))
    rg, yb = r - g, 0.5 * (r + g) - b
    return float(math.hypot(rg.std(), yb.std()) + 0.3 * math.hypot(rg.mean(), yb.mean()))


def _mask_sides(mask: np.ndarray) -> tuple[float, float]:
    """``(length, width)`` pixels of the minimum-area rectangle around ``mask`` (NaN when empty)."""
    points = np.column_stack(np.nonzero(mask)[::-1]).astype(np.float32)
    if len(points) < 3:
        return math.nan, math.nan
    (_, _), (a, b), _ = cv2.minAreaRect(points)
    return float(max(a, b) + 1.0), float(min(a, b) + 1.0)


def image_statistics(rgb: np.ndarray, range_m: np.ndarray, positives: np.ndarray,
                     negatives: np.ndarray) -> dict[str, float]:
    """The per-image statistics of the module docstring (keys: :data:`IMAGE_STATISTICS`)."""
    mask = object_mask(rgb, range_m, positives, negatives)
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    gx, gy = cv2.Sobel(grey, cv2.CV_32F, 1, 0), cv2.Sobel(grey, cv2.CV_32F, 0, 1)
    gradient = np.hypot(gx, gy) / 8.0
    edges = cv2.Canny(grey, 50, 150) > 0
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV).astype(np.float64)
    corners = np.concatenate([np.reshape(positives, (-1, 4, 2)), np.reshape(negatives, (-1, 4, 2))])
    region = np.zeros(grey.shape, bool)
    if len(corners):
        top, bottom, left, right = _roi(corners, grey.shape)
        region[top:bottom, left:right] = True
    plate_pixels = rgb[region & ~mask] if (region & ~mask).any() else rgb.reshape(-1, 3)
    object_pixels = mask if mask.any() else region
    return {
        "mean_r": float(rgb[..., 0].mean()), "mean_g": float(rgb[..., 1].mean()), "mean_b": float(rgb[..., 2].mean()),
        "saturation": float(hsv[..., 1].mean() / 255.0), "value": float(hsv[..., 2].mean() / 255.0),
        "colourfulness": _colourfulness(rgb),
        **{f"plate_{c}": float(v) for c, v in zip("rgb", np.median(plate_pixels, axis=0))},
        "gradient": float(gradient.mean()), "edge_density": float(edges.mean()),
        "object_gradient": float(gradient[object_pixels].mean()) if object_pixels.any() else math.nan,
        "object_edge_density": float(edges[object_pixels].mean()) if object_pixels.any() else math.nan,
        "object_saturation": float(hsv[..., 1][mask].mean() / 255.0) if mask.any() else math.nan,
        "object_value": float(hsv[..., 2][mask].mean() / 255.0) if mask.any() else math.nan,
        "mask_area_px": float(mask.sum()),
        **dict(zip(("mask_length_px", "mask_width_px"), _mask_sides(mask))),
        "positives": float(len(np.reshape(positives, (-1, 4, 2)))),
        "negatives": float(len(np.reshape(negatives, (-1, 4, 2)))),
    }


def sample_statistics(sample: CornellSample) -> dict[str, float]:
    """:func:`image_statistics` of one Cornell sample, with its ``image_id`` and ``object_id``."""
    stats = image_statistics(sample.load_rgb(), sample.load_depth(), sample.positives, sample.negatives)
    return {"image_id": sample.image_id, "object_id": sample.object_id, **stats}


def dataset_statistics(root: Path, *, image_ids: Sequence[int] | None = None) -> tuple[pd.DataFrame, np.ndarray]:
    """Statistics of the images of a Cornell root (real or rendered).

    Returns:
        one row per image (``image_id``, ``object_id`` and :data:`IMAGE_STATISTICS`), and the opening widths
        ``(N,)`` (pixels) of every positive rectangle of those images.
    """
    dataset = load_cornell(Path(root))
    wanted = None if image_ids is None else {int(i) for i in image_ids}
    samples = [s for s in dataset if wanted is None or s.image_id in wanted]
    if not samples:
        raise ValueError(f"dataset_statistics: no image of {root} selected (image_ids = {image_ids})")
    rows = [sample_statistics(s) for s in samples]
    widths = [opening_widths_px(s.positives) for s in samples if len(s.positives)]
    return pd.DataFrame(rows), (np.concatenate(widths) if widths else np.empty(0))


def gap_table(statistics: Mapping[str, tuple[pd.DataFrame, np.ndarray]], *, reference: str) -> pd.DataFrame:
    """Each statistic of every source beside the ``reference`` (the real subset).

    Args:
        statistics: source name -> :func:`dataset_statistics` result.
        reference: the source the others are measured against.

    Returns:
        one row per statistic and source: ``statistic``, ``source``, ``n``, ``median``, ``p10``, ``p90`` and
        ``gap`` = Wasserstein-1 distance to the reference's values divided by the reference's standard
        deviation (0 for the reference itself; NaN when either side has no finite value).
    """
    if reference not in statistics:
        raise ValueError(f"gap_table: reference {reference!r} not among the sources {sorted(statistics)}")

    def values(source: str, name: str) -> np.ndarray:
        frame, widths = statistics[source]
        data = widths if name == "opening_width_px" else frame[name].to_numpy(dtype=np.float64)
        return data[np.isfinite(data)]

    rows = []
    for name in (*IMAGE_STATISTICS, "opening_width_px"):
        ref = values(reference, name)
        scale = float(ref.std()) if len(ref) > 1 and ref.std() > 0 else 1.0
        for source in statistics:
            data = values(source, name)
            gap = wasserstein_distance(ref, data) / scale if len(ref) and len(data) else math.nan
            p10, median, p90 = np.percentile(data, [10, 50, 90]) if len(data) else (math.nan,) * 3
            rows.append({"statistic": name, "source": source, "n": int(len(data)), "median": float(median),
                         "p10": float(p10), "p90": float(p90), "gap": float(gap)})
    return pd.DataFrame(rows)


GAP_FIGURE_STATISTICS: tuple[str, ...] = (
    "value", "saturation", "colourfulness", "plate_r", "edge_density", "object_edge_density",
    "mask_area_px", "opening_width_px",
)
"""The panels of :func:`gap_figure`."""


def gap_figure(statistics: Mapping[str, tuple[pd.DataFrame, np.ndarray]], *,
               names: Sequence[str] = GAP_FIGURE_STATISTICS, ncols: int = 4) -> Figure:
    """Histograms (density, shared bins per panel) of ``names`` for every source, one panel per statistic."""
    if not statistics:
        raise ValueError("gap_figure needs at least one source")
    nrows = math.ceil(len(names) / ncols)
    fig, axes = new_figure(2.4 * ncols, 1.9 * nrows + 0.4, nrows=nrows, ncols=ncols, squeeze=False)
    for ax in axes.ravel():
        ax.set_axis_off()
    for ax, name in zip(axes.ravel(), names):
        ax.set_axis_on()
        series = {}
        for source, (frame, widths) in statistics.items():
            data = widths if name == "opening_width_px" else frame[name].to_numpy(dtype=np.float64)
            series[source] = data[np.isfinite(data)]
        pooled = np.concatenate([d for d in series.values() if len(d)]) if any(len(d) for d in series.values()) else np.zeros(1)
        bins = np.linspace(np.percentile(pooled, 1), np.percentile(pooled, 99) + 1e-9, 25)
        for source, data in series.items():
            ax.hist(np.clip(data, bins[0], bins[-1]), bins=bins, density=True, histtype="step", label=source)
        ax.set_title(name, fontsize=7)
        ax.tick_params(labelsize=6)
    axes.ravel()[0].legend(fontsize=6)
    return fig


SIZE_PERCENTILES: tuple[int, ...] = (10, 25, 50, 75, 90)


def object_sizes_m(root: Path) -> dict[str, dict[str, float]]:
    """Object sizes of a Cornell root in metres, from :func:`object_mask` and the depth at the mask.

    Each image's mask sides and area (pixels) are scaled by ``r / FOCAL_PX`` (``r`` the median range at the
    mask, metres), as seen by the camera: the sides include what of the object's flanks the tilted camera
    sees. Returns ``{"length_m" | "width_m" | "area_m2" | "opening_m": {"p10": ..., ..., "p90": ...}}``
    (``opening_m``: every positive rectangle's opening at its image's object range).
    """
    lengths, widths, areas, openings = [], [], [], []
    for sample in load_cornell(Path(root)):
        rgb, depth = sample.load_rgb(), sample.load_depth()
        mask = object_mask(rgb, depth, sample.positives, sample.negatives)
        valid = mask & (depth > 0.1)
        if not valid.any():
            continue
        scale = float(np.median(depth[valid])) / FOCAL_PX
        length, width = _mask_sides(mask)
        lengths.append(length * scale)
        widths.append(width * scale)
        areas.append(float(mask.sum()) * scale**2)
        openings += list(opening_widths_px(sample.positives) * scale)
    out = {}
    for name, data in (("length_m", lengths), ("width_m", widths), ("area_m2", areas), ("opening_m", openings)):
        values = np.percentile(data, SIZE_PERCENTILES) if data else [math.nan] * len(SIZE_PERCENTILES)
        out[name] = {f"p{q}": float(v) for q, v in zip(SIZE_PERCENTILES, values)}
    return out
