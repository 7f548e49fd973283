"""Learning-based, fully automatic vision-robot calibration (thesis Section 2.2.5, Figs 2.4 and 2.5).

**Procedure** (Fig. 2.4): (1) a small round object lies at a known place; (2) the robot picks it and
carries it to a random reachable place of the workspace; (3) places it; (4) moves out of view; (5) the
vision side finds the object in the robot camera's image; (6) repeat, picking the object where it was
put. Each placement gives one sample: the robot's commanded ``(x, y)`` (mm) and the detected pixel
``(u, v)`` in the 360x360 workspace crop.

**What the method sees.** Two sides, kept apart by the code's structure:

* the *robot side* (:func:`collect_placements`) knows only what the real arm's controller knows: the
  poses it was commanded (:meth:`~graspsr_lib.robot.arm.MagicianArm.pose`);
* the *vision side* (:func:`detect_round_object`) receives only a :class:`SensorImage` (colour and depth,
  what a RealSense delivers): no segmentation, no simulator state, no camera pose.

The map is fitted from those pairs alone (:func:`fit_map`). The simulator's object position is recorded
in ``sim_*`` columns for auditing the placements when ``audit=True``; no fit or detector reads them.

**Maps.** The thesis's: an affine map ``x = a1 u + a2 v + a3, y = a4 u + a5 v + a6`` (six coefficients)
fitted with LASSO (scikit-learn ``Lasso``, ``alpha = 0.01`` mm on raw pixel features: the shrinkage it
causes, about ``alpha / var(u)``, is below 1e-5 of a coefficient, so it mainly resolves fits from fewer
than three samples). For comparison: ordinary least squares, a homography (DLT least squares, at least
4 samples), and beyond the thesis a quadratic polynomial (12 coefficients, at least 6 samples) and a
small MLP (one hidden layer of 16 tanh units, L-BFGS, standardised inputs and outputs).

**Error.** Mean absolute error per robot axis on held-out placements (Fig. 2.5 plots x and y
separately) and the mean Euclidean error, in mm, against the commanded positions, as the thesis could
measure it. :func:`crossing_sample_count` reports the fewest samples from which the mean error stays
at or below 1.5 mm.

**Error floor.** :func:`source_floor_curve` replays the same placements through the stated error
sources only (lens distortion, camera tilt and roll, arm repeatability; see
:mod:`graspsr_lib.robot.workspace` and :mod:`graspsr_lib.robot.arm`) using the camera model, with an
ideal detector: the error the fit would reach if finding the object were perfect.
"""
from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np
import pandas as pd
import pybullet as p
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from tqdm import tqdm

from graspsr_lib.common.figures import new_figure
from graspsr_lib.robot.arm import ISO9283_RP_PER_SIGMA_3D, MAGICIAN, yaw_within_wrist_range
from graspsr_lib.robot.camera import RGBD
from graspsr_lib.robot.workspace import (CROP_SIZE_PX, WORKSPACE_X_MM, WORKSPACE_Y_MM, RobotWorkspace, WorkspaceConfig,
                                         build_workspace, pixel_scale_mm, sample_workspace_xy, table_points_to_crop)

LASSO_ALPHA = 0.01
"""LASSO penalty (scikit-learn ``alpha``; mm, the loss being ``||y - X w||^2 / (2 n)`` in mm^2)."""
ERROR_THRESHOLD_MM = 1.5
"""The thesis's bound: "the error is below 1.5 mm ... if there are more than 40 samples"."""
START_XY_MM: tuple[float, float] = (200.0, 0.0)
"""The known place where the calibration object lies before the first pick."""
PROGRESS_MININTERVAL_S = 5.0
METHODS: tuple[str, ...] = ("lasso_affine", "ols_affine", "homography", "quadratic", "mlp")


@dataclass(frozen=True)
class CalibrationObject:
    """The small known round object: a red puck (a bottle cap), mm, kg.

    It looks like a cylinder; it collides as a ``sides``-gon prism (convex hull) because Bullet's cylinder
    primitive makes unstable contacts with the box fingers (the puck tips and is flung in the grasp).
    """

    diameter_mm: float = 20.0
    height_mm: float = 12.0
    rgba: tuple[float, float, float, float] = (0.80, 0.08, 0.06, 1.0)
    mass_kg: float = 0.01
    friction: float = 0.6
    sides: int = 24


def add_calibration_object(workspace: RobotWorkspace, xy_mm: tuple[float, float],
                           obj: CalibrationObject = CalibrationObject()) -> int:
    """Put ``obj`` on the table at robot ``xy_mm``; returns its body id."""
    client = workspace.client
    radius, length = obj.diameter_mm / 2000.0, obj.height_mm / 1000.0
    angles = np.linspace(0.0, 2.0 * np.pi, obj.sides, endpoint=False)
    corners = [(radius * math.cos(a), radius * math.sin(a), z) for a in angles for z in (-length / 2, length / 2)]
    shape = p.createCollisionShape(p.GEOM_MESH, vertices=corners, physicsClientId=client)
    visual = p.createVisualShape(p.GEOM_CYLINDER, radius=radius, length=length, rgbaColor=list(obj.rgba),
                                 physicsClientId=client)
    centre = workspace.frame.to_world(np.array([[*xy_mm, workspace.table_z_mm + obj.height_mm / 2]]))[0]
    body = p.createMultiBody(obj.mass_kg, shape, visual, basePosition=centre.tolist(), physicsClientId=client)
    p.changeDynamics(body, -1, lateralFriction=obj.friction, spinningFriction=0.001, rollingFriction=0.0,
                     collisionMargin=0.0001, physicsClientId=client)
    return body


# Vision side -----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SensorImage:
    """What the camera delivers to the vision side: uint8 colour ``(H, W, 3)`` and float32 depth ``(H, W)``
    in metres (holes 0). Nothing else: no segmentation, no true depth, no poses."""

    rgb: np.ndarray
    depth: np.ndarray

    @classmethod
    def from_frame(cls, frame: RGBD) -> SensorImage:
        """The sensor part of a rendered frame (copies, so the simulator's arrays stay behind)."""
        return cls(frame.rgb.copy(), frame.depth.copy())


@dataclass(frozen=True)
class Detection:
    """The object found in an image: sub-pixel centre ``(u, v)`` (pixel centres at integers), blob area
    (pixels) and height above its surroundings from depth (mm); ``found`` False when nothing qualified."""

    u_px: float
    v_px: float
    area_px: int
    height_mm: float
    found: bool


NOT_FOUND = Detection(math.nan, math.nan, 0, math.nan, False)


def redness(rgb: np.ndarray) -> np.ndarray:
    """``R - max(G, B)`` per pixel, float32 ``(H, W)`` (0-255 levels)."""
    image = rgb.astype(np.float32)
    return image[..., 0] - np.maximum(image[..., 1], image[..., 2])


def detect_round_object(image: SensorImage, *, threshold: float = 60.0, min_area_px: int = 40,
                        max_area_px: int = 2000, min_height_mm: float = 4.0) -> Detection:
    """Find the red calibration object: the largest blob of ``redness > threshold`` with an area in
    ``[min_area_px, max_area_px]`` that stands at least ``min_height_mm`` above its surroundings in the
    depth image. The centre is the redness-weighted centroid over the blob grown by 2 px (weights ramp
    from ``threshold / 2`` to ``1.5 threshold``), which resolves the blurred rim to sub-pixel accuracy.
    Segmentation-free: colour and depth only.
    """
    if not isinstance(image, SensorImage):
        raise TypeError(f"detect_round_object: expected a SensorImage (colour and depth only), got "
                        f"{type(image).__name__}")
    red = redness(image.rgb)
    count, labels, stats, _ = cv2.connectedComponentsWithStats((red > threshold).astype(np.uint8), connectivity=8)
    order = np.argsort(-stats[1:, cv2.CC_STAT_AREA]) + 1
    for label in order:
        area = int(stats[label, cv2.CC_STAT_AREA])
        if area < min_area_px:
            break
        if area > max_area_px:
            continue
        blob = (labels == label).astype(np.uint8)
        height = _height_above_surroundings_mm(blob, image.depth)
        if not height >= min_height_mm:
            continue
        grown = cv2.dilate(blob, np.ones((5, 5), np.uint8)).astype(bool)
        weights = np.clip((red - threshold / 2) / threshold, 0.0, 1.0) * grown
        v, u = np.nonzero(weights)
        w = weights[v, u]
        return Detection(float(np.dot(u, w) / w.sum()), float(np.dot(v, w) / w.sum()), area, height, True)
    return NOT_FOUND


def _height_above_surroundings_mm(blob: np.ndarray, depth: np.ndarray) -> float:
    """Median depth of a ring 4-10 px around ``blob`` minus the blob's median depth, mm (holes skipped)."""
    inner = cv2.dilate(blob, np.ones((9, 9), np.uint8))
    ring = cv2.dilate(blob, np.ones((21, 21), np.uint8)).astype(bool) & ~inner.astype(bool)
    inside = depth[blob.astype(bool)]
    around = depth[ring]
    inside, around = inside[inside > 0], around[around > 0]
    if len(inside) < 5 or len(around) < 5:
        return math.nan
    return 1000.0 * float(np.median(around) - np.median(inside))


# Robot side ------------------------------------------------------------------------------------------

def collect_placements(workspace: RobotWorkspace, n_placements: int, *, seed: int,
                       obj: CalibrationObject = CalibrationObject(), audit: bool = True,
                       detector: Callable[[SensorImage], Detection] = detect_round_object,
                       speed_ratio: float = 1.0, progress: bool = True,
                       description: str = "placements") -> pd.DataFrame:
    """Run the automatic procedure ``n_placements`` times; one row per placement.

    Columns: ``placement``; ``robot_x_mm``, ``robot_y_mm``, ``robot_r_deg`` (the commanded place pose, as
    the arm reports it); ``u_px``, ``v_px`` (the detection in the 360x360 crop), ``area_px``,
    ``height_mm``, ``found``; with ``audit``, ``sim_x_mm``, ``sim_y_mm``: where the simulator has the
    object (robot frame), for checking the placements only.

    The object starts at :data:`START_XY_MM`. Each cycle picks it where it was last put, with a random
    wrist yaw (so the closing jaws re-centre it along a different direction each time), carries it to a
    uniform random place of the reachable workspace (:func:`~graspsr_lib.robot.workspace.sample_workspace_xy`),
    releases it, parks the arm, and hands the camera's crop to ``detector`` as a :class:`SensorImage`.
    Joint moves run at ``speed_ratio`` of the arm's maximum joint speed.
    """
    if n_placements < 1:
        raise ValueError(f"n_placements = {n_placements}: expected at least 1")
    rng = np.random.default_rng(seed)
    arm, table_z = workspace.arm, workspace.table_z_mm
    arm.speed(speed_ratio)
    grasp_z = table_z + min(obj.height_mm - 5.0, 7.0)  # TCP 6 mm above the fingertips: tips 1 mm above the table
    body = add_calibration_object(workspace, START_XY_MM, obj)
    workspace.arm.step(0.3)
    here = START_XY_MM
    rows = []
    targets = sample_workspace_xy(rng, n_placements, grasp_z, workspace.config.arm)
    bar = tqdm(total=n_placements, desc=description, unit="placement", mininterval=PROGRESS_MININTERVAL_S,
               disable=not progress)
    for index, (x, y) in enumerate(targets):
        arm.gripper_open()
        arm.jump_to(*here, grasp_z, yaw_within_wrist_range(*here, float(rng.uniform(0, 180))))
        arm.gripper_close()
        place_r = yaw_within_wrist_range(x, y, float(rng.uniform(0, 180)))
        arm.jump_to(float(x), float(y), grasp_z + 0.5, place_r)
        arm.gripper_open()
        workspace.park()
        detection = detector(SensorImage.from_frame(workspace.capture_crop()))
        commanded_x, commanded_y = float(x), float(y)
        row = {"placement": index, "robot_x_mm": commanded_x, "robot_y_mm": commanded_y, "robot_r_deg": place_r,
               "u_px": detection.u_px, "v_px": detection.v_px, "area_px": detection.area_px,
               "height_mm": detection.height_mm, "found": detection.found}
        if audit:
            position = np.asarray(p.getBasePositionAndOrientation(body, physicsClientId=workspace.client)[0])
            sim = workspace.frame.from_world(position)[0]
            row |= {"sim_x_mm": float(sim[0]), "sim_y_mm": float(sim[1])}
        rows.append(row)
        here = (commanded_x, commanded_y)
        bar.update()
    bar.close()
    return pd.DataFrame(rows)


# Maps ------------------------------------------------------------------------------------------------

class VisionToRobotMap(Protocol):
    """A fitted map from crop pixels ``(N, 2)`` to robot ``(x, y)`` mm ``(N, 2)``."""

    def __call__(self, pixels: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class AffineMap:
    """``[x, y] = A [u, v] + b``; ``coefficients`` ``(2, 3)`` = ``[[a1, a2, a3], [a4, a5, a6]]`` (mm/px, mm)."""

    coefficients: np.ndarray

    def __call__(self, pixels: np.ndarray) -> np.ndarray:
        uv = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        return uv @ self.coefficients[:, :2].T + self.coefficients[:, 2]

    def mm_per_pixel(self) -> tuple[float, float]:
        """Lengths (mm) of one pixel step along the crop's columns and rows."""
        return float(np.linalg.norm(self.coefficients[:, 0])), float(np.linalg.norm(self.coefficients[:, 1]))


@dataclass(frozen=True)
class HomographyMap:
    """``[x, y, 1] ~ H [u, v, 1]`` with ``H`` ``(3, 3)``."""

    matrix: np.ndarray

    def __call__(self, pixels: np.ndarray) -> np.ndarray:
        uv = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        h = np.c_[uv, np.ones(len(uv))] @ self.matrix.T
        return h[:, :2] / h[:, 2:3]


@dataclass(frozen=True)
class QuadraticMap:
    """Full quadratic in ``(u, v)`` per axis: coefficients ``(2, 6)`` for ``[1, u, v, u^2, u v, v^2]``,
    pixels centred on the crop centre and scaled by 1/100 first."""

    coefficients: np.ndarray

    def __call__(self, pixels: np.ndarray) -> np.ndarray:
        return _quadratic_features(pixels) @ self.coefficients.T


@dataclass(frozen=True)
class RegressorMap:
    """A scikit-learn regressor on standardised pixels and outputs."""

    model: object
    pixel_mean: np.ndarray
    pixel_std: np.ndarray
    robot_mean: np.ndarray
    robot_std: np.ndarray

    def __call__(self, pixels: np.ndarray) -> np.ndarray:
        uv = (np.asarray(pixels, dtype=np.float64).reshape(-1, 2) - self.pixel_mean) / self.pixel_std
        return self.model.predict(uv).reshape(-1, 2) * self.robot_std + self.robot_mean


def _check_pairs(pixels: np.ndarray, robot_xy: np.ndarray, minimum: int, method: str) -> tuple[np.ndarray, np.ndarray]:
    uv = np.asarray(pixels, dtype=np.float64)
    xy = np.asarray(robot_xy, dtype=np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2 or xy.shape != uv.shape:
        raise ValueError(f"{method}: expected pixels (N, 2) and robot_xy (N, 2), got {uv.shape} and {xy.shape}")
    if len(uv) < minimum:
        raise ValueError(f"{method}: needs at least {minimum} samples, got {len(uv)}")
    if not (np.isfinite(uv).all() and np.isfinite(xy).all()):
        raise ValueError(f"{method}: pixels and robot_xy must be finite (drop placements whose detection failed)")
    return uv, xy


def fit_affine_lasso(pixels: np.ndarray, robot_xy: np.ndarray, alpha: float = LASSO_ALPHA) -> AffineMap:
    """The thesis's map: affine, six coefficients, fitted per robot axis with scikit-learn ``Lasso(alpha)``."""
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.linear_model import Lasso

    uv, xy = _check_pairs(pixels, robot_xy, 1, "fit_affine_lasso")
    rows = []
    with warnings.catch_warnings():
        if len(uv) < 3:  # two samples: a line of equally good solutions, coordinate descent need not settle
            warnings.simplefilter("ignore", ConvergenceWarning)
        for axis in range(2):
            model = Lasso(alpha=alpha, max_iter=100_000, tol=1e-10).fit(uv, xy[:, axis])
            rows.append([*model.coef_, model.intercept_])
    return AffineMap(np.array(rows))


def fit_affine_ols(pixels: np.ndarray, robot_xy: np.ndarray) -> AffineMap:
    """Affine map by ordinary least squares (minimum-norm solution below three samples)."""
    uv, xy = _check_pairs(pixels, robot_xy, 1, "fit_affine_ols")
    centre = uv.mean(axis=0)
    design = uv - centre
    slope = np.linalg.lstsq(design, xy - xy.mean(axis=0), rcond=None)[0].T
    return AffineMap(np.c_[slope, xy.mean(axis=0) - slope @ centre])


def fit_homography(pixels: np.ndarray, robot_xy: np.ndarray) -> HomographyMap:
    """Homography by least squares on all points (``cv2.findHomography`` method 0); at least 4 samples."""
    uv, xy = _check_pairs(pixels, robot_xy, 4, "fit_homography")
    matrix, _ = cv2.findHomography(uv, xy, 0)
    if matrix is None:
        raise ValueError(f"fit_homography: degenerate configuration of {len(uv)} samples")
    return HomographyMap(matrix)


def _quadratic_features(pixels: np.ndarray) -> np.ndarray:
    uv = (np.asarray(pixels, dtype=np.float64).reshape(-1, 2) - (CROP_SIZE_PX - 1) / 2) / 100.0
    u, v = uv[:, 0], uv[:, 1]
    return np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], axis=1)


def fit_quadratic(pixels: np.ndarray, robot_xy: np.ndarray) -> QuadraticMap:
    """Quadratic polynomial per axis by least squares; at least 6 samples."""
    uv, xy = _check_pairs(pixels, robot_xy, 6, "fit_quadratic")
    return QuadraticMap(np.linalg.lstsq(_quadratic_features(uv), xy, rcond=None)[0].T)


def fit_mlp(pixels: np.ndarray, robot_xy: np.ndarray, seed: int = 0, hidden: int = 16) -> RegressorMap:
    """One-hidden-layer tanh MLP (scikit-learn, L-BFGS, L2 1e-3) on standardised data; at least 6 samples."""
    from sklearn.neural_network import MLPRegressor

    uv, xy = _check_pairs(pixels, robot_xy, 6, "fit_mlp")
    pm, ps = uv.mean(axis=0), uv.std(axis=0) + 1e-9
    rm, rs = xy.mean(axis=0), xy.std(axis=0) + 1e-9
    model = MLPRegressor(hidden_layer_sizes=(hidden,), activation="tanh", solver="lbfgs", alpha=1e-3,
                         max_iter=3000, tol=1e-9, random_state=seed)
    model.fit((uv - pm) / ps, (xy - rm) / rs)
    return RegressorMap(model, pm, ps, rm, rs)


MIN_SAMPLES: dict[str, int] = {"lasso_affine": 1, "ols_affine": 1, "homography": 4, "quadratic": 6, "mlp": 6}


def fit_map(method: str, pixels: np.ndarray, robot_xy: np.ndarray, seed: int = 0) -> VisionToRobotMap:
    """Fit the map named ``method`` (one of :data:`METHODS`)."""
    if method == "lasso_affine":
        return fit_affine_lasso(pixels, robot_xy)
    if method == "ols_affine":
        return fit_affine_ols(pixels, robot_xy)
    if method == "homography":
        return fit_homography(pixels, robot_xy)
    if method == "quadratic":
        return fit_quadratic(pixels, robot_xy)
    if method == "mlp":
        return fit_mlp(pixels, robot_xy, seed=seed)
    raise ValueError(f"calibration method {method!r}: expected one of {METHODS}")


def map_grasps(vision_map: VisionToRobotMap, grasps_px: np.ndarray) -> pd.DataFrame:
    """Map 5-D grasps ``(N, 5)`` ``[x, y, theta, w, h]`` in crop pixels (theta in radians, anticlockwise as
    displayed, as :mod:`graspsr_lib.grasp.rectangles`) to the robot: ``x_mm``, ``y_mm`` (centre),
    ``r_deg`` (gripper yaw in the arm's convention: at ``r = 0`` the jaws close along robot y; in
    ``[-90, 90)``), ``w_mm`` (opening) and ``h_mm`` (plate length), by mapping the centre and the ends of
    the opening and plate segments through ``vision_map`` (exact for nonlinear maps at the grasp's scale).
    """
    g = np.asarray(grasps_px, dtype=np.float64).reshape(-1, 5)
    if not np.isfinite(g).all():
        raise ValueError("map_grasps: grasps must be finite (N, 5) [x, y, theta, w, h] in pixels")
    centre, theta, w, h = g[:, :2], g[:, 2], g[:, 3], g[:, 4]
    opening = np.stack([np.cos(theta), -np.sin(theta)], axis=1)
    plate = np.stack([np.sin(theta), np.cos(theta)], axis=1)
    mapped_centre = vision_map(centre)
    w_ends = vision_map(centre + 0.5 * w[:, None] * opening) - vision_map(centre - 0.5 * w[:, None] * opening)
    h_ends = vision_map(centre + 0.5 * h[:, None] * plate) - vision_map(centre - 0.5 * h[:, None] * plate)
    closing = np.degrees(np.arctan2(w_ends[:, 1], w_ends[:, 0]))
    r = (closing - 90.0 + 90.0) % 180.0 - 90.0
    return pd.DataFrame({"x_mm": mapped_centre[:, 0], "y_mm": mapped_centre[:, 1], "r_deg": r,
                         "w_mm": np.linalg.norm(w_ends, axis=1), "h_mm": np.linalg.norm(h_ends, axis=1)})


# Learning curves -------------------------------------------------------------------------------------

def _errors(vision_map: VisionToRobotMap, pixels: np.ndarray, robot_xy: np.ndarray) -> dict[str, float]:
    residual = vision_map(pixels) - robot_xy
    return {"error_x_mm": float(np.mean(np.abs(residual[:, 0]))), "error_y_mm": float(np.mean(np.abs(residual[:, 1]))),
            "error_mm": float(np.mean(np.linalg.norm(residual, axis=1)))}


def learning_curve(train_pixels: np.ndarray, train_xy: np.ndarray, test_pixels: np.ndarray, test_xy: np.ndarray,
                   sample_counts: Sequence[int], *, methods: Sequence[str] = ("lasso_affine",), n_orderings: int = 1,
                   seed: int = 0, run: int = 0) -> pd.DataFrame:
    """Held-out error of each method fitted on the first ``n`` training samples, for each ``n``.

    Ordering 0 is the procedure's own order; orderings 1.. are seeded permutations of the training
    samples (as if the robot had placed the same points in another order). One row per
    (run, ordering, method, n): ``error_x_mm``, ``error_y_mm``, ``error_mm`` (see module docstring).
    Counts above the number of training samples, or below a method's :data:`MIN_SAMPLES`, are skipped.
    """
    train_pixels, train_xy = np.asarray(train_pixels, float), np.asarray(train_xy, float)
    rng = np.random.default_rng(seed)
    rows = []
    for ordering in range(n_orderings):
        order = np.arange(len(train_xy)) if ordering == 0 else rng.permutation(len(train_xy))
        for method in methods:
            for n in sample_counts:
                if n > len(order) or n < MIN_SAMPLES[method]:
                    continue
                chosen = order[:n]
                try:
                    fitted = fit_map(method, train_pixels[chosen], train_xy[chosen], seed=ordering)
                    errors = _errors(fitted, test_pixels, test_xy)
                except (ValueError, np.linalg.LinAlgError):
                    errors = {"error_x_mm": math.nan, "error_y_mm": math.nan, "error_mm": math.nan}
                rows.append({"run": run, "ordering": ordering, "method": method, "n_samples": int(n), **errors})
    return pd.DataFrame(rows)


def split_placements(placements: pd.DataFrame, n_train: int) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The procedure's first ``n_train`` placements with a detection (training pool) and the found ones
    after them (held out)."""
    train = placements.iloc[:n_train]
    test = placements.iloc[n_train:]
    return train[train["found"]], test[test["found"]]


def pairs(placements: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """``(pixels (N, 2), robot_xy (N, 2))`` of a placements table."""
    return placements[["u_px", "v_px"]].to_numpy(float), placements[["robot_x_mm", "robot_y_mm"]].to_numpy(float)


def summarise_curve(curve: pd.DataFrame) -> pd.DataFrame:
    """Mean, standard deviation and 10th/90th percentiles over runs and orderings, per (method, n), of
    ``error_x_mm``, ``error_y_mm`` and ``error_mm``; ``error_axis_mm`` is the larger of the x and y means."""
    grouped = curve.groupby(["method", "n_samples"])
    columns = ["error_x_mm", "error_y_mm", "error_mm"]
    out = grouped[columns].agg(["mean", "std"])
    out.columns = [f"{a}_{b}" for a, b in out.columns]
    for column in columns:
        out[f"{column}_p10"] = grouped[column].quantile(0.1)
        out[f"{column}_p90"] = grouped[column].quantile(0.9)
    out["n_curves"] = grouped.size()
    out = out.reset_index()
    out["error_axis_mm"] = out[["error_x_mm_mean", "error_y_mm_mean"]].max(axis=1)
    return out


def crossing_sample_count(summary: pd.DataFrame, method: str = "lasso_affine", column: str = "error_axis_mm",
                          threshold_mm: float = ERROR_THRESHOLD_MM) -> int | None:
    """The fewest samples ``n`` from which ``column`` of ``method`` stays at or below ``threshold_mm`` for
    every larger ``n`` in ``summary``; ``None`` if the last count is still above it."""
    rows = summary[summary["method"] == method].sort_values("n_samples")
    above = rows[~(rows[column] <= threshold_mm)]
    if len(rows) == 0 or (len(above) and above["n_samples"].iloc[-1] == rows["n_samples"].iloc[-1]):
        return None
    later = rows[rows["n_samples"] > above["n_samples"].max()] if len(above) else rows
    return int(later["n_samples"].iloc[0])


# Error floor from the stated sources -----------------------------------------------------------------

def source_floor_curve(workspace: RobotWorkspace, train_xy: np.ndarray, test_xy: np.ndarray,
                       sample_counts: Sequence[int], *, object_height_mm: float, n_orderings: int = 1, seed: int = 0,
                       run: int = 0) -> pd.DataFrame:
    """Learning curve of the LASSO map when the only errors are the stated sources (analysis only: uses the
    simulator's camera model).

    Each placement lands at its commanded position plus the arm's repeatability error (ISO 9283 model,
    see :mod:`graspsr_lib.robot.arm`); its pixel is the exact projection of the object's top centre through
    the tilted, rolled camera and the distorted lens. Same placements, orderings and held-out set as the
    measured curve. Returns :func:`learning_curve` rows with ``method = "stated_sources"``.
    """
    rng = np.random.default_rng(seed)
    sigma = workspace.config.arm.repeatability_mm / ISO9283_RP_PER_SIGMA_3D
    top = workspace.table_z_mm + object_height_mm

    def pixels_of(xy: np.ndarray) -> np.ndarray:
        landed = np.asarray(xy, float) + rng.normal(0.0, sigma, (len(xy), 2))
        return table_points_to_crop(workspace, np.c_[landed, np.full(len(xy), top)])

    curve = learning_curve(pixels_of(train_xy), train_xy, pixels_of(test_xy), test_xy, sample_counts,
                           n_orderings=n_orderings, seed=seed, run=run)
    return curve.assign(method="stated_sources")


def model_misfit_mm(workspace: RobotWorkspace, *, object_height_mm: float, grid: int = 41) -> dict[str, float]:
    """Mean absolute residual (mm, per axis) of the best affine map over a dense grid of the workspace
    rectangle, through the camera model and lens without any noise: the part of the floor that no number
    of samples removes (analysis only)."""
    xs, ys = np.linspace(*WORKSPACE_X_MM, grid), np.linspace(*WORKSPACE_Y_MM, grid)
    xy = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    uv = table_points_to_crop(workspace, np.c_[xy, np.full(len(xy), workspace.table_z_mm + object_height_mm)])
    residual = fit_affine_ols(uv, xy)(uv) - xy
    return {"misfit_x_mm": float(np.mean(np.abs(residual[:, 0]))),
            "misfit_y_mm": float(np.mean(np.abs(residual[:, 1]))),
            "misfit_max_mm": float(np.max(np.linalg.norm(residual, axis=1)))}


# The experiment of Fig. 2.5 ------------------------------------------------------------------------

DETECTION_NOISE_PX: tuple[float, ...] = (0.0, 0.5, 1.0, 1.5, 2.0)
"""Gaussian detection noise (pixels, per axis) of the sensitivity analysis (:func:`detection_noise_sensitivity`)."""


@dataclass(frozen=True)
class CalibrationExperiment:
    """The Fig. 2.5 experiment: ``n_runs`` independent runs of the procedure (each a new scene, new
    placements and new noise), ``n_train`` learning placements and ``n_test`` held-out ones per run,
    ``n_orderings`` orders of each run's learning placements. The MLP is fitted only at
    ``mlp_sample_counts`` with ``mlp_orderings`` orders (it is slow)."""

    n_runs: int = 2
    n_train: int = 100
    n_test: int = 30
    n_orderings: int = 10
    seed: int = 0
    methods: tuple[str, ...] = ("lasso_affine", "ols_affine", "homography", "quadratic")
    mlp_sample_counts: tuple[int, ...] = (10, 20, 40, 70, 100)
    mlp_orderings: int = 3
    workspace: WorkspaceConfig = WorkspaceConfig()
    obj: CalibrationObject = CalibrationObject()

    def __post_init__(self) -> None:
        for name in ("n_runs", "n_train", "n_test", "n_orderings", "mlp_orderings"):
            if getattr(self, name) < 1:
                raise ValueError(f"CalibrationExperiment: {name} = {getattr(self, name)}; expected at least 1")
        unknown = [m for m in self.methods if m not in METHODS]
        if unknown:
            raise ValueError(f"CalibrationExperiment: unknown methods {unknown}; expected some of {METHODS}")

    def run_seed(self, run: int) -> int:
        """Seed of run ``run`` (scene and placements), derived from ``seed``."""
        return int(np.random.SeedSequence([self.seed, run]).generate_state(1)[0])


@dataclass
class CalibrationResult:
    """What :func:`run_experiment` measured.

    ``placements``: every placement of every run (:func:`collect_placements` columns plus ``run``);
    ``curve``: :func:`learning_curve` rows of every method, run and ordering, and the ``stated_sources``
    floor; ``summary``: :func:`summarise_curve` of it; ``misfit`` (:func:`model_misfit_mm`) and
    ``pixel_scale`` (:func:`~graspsr_lib.robot.workspace.pixel_scale_mm`) of run 0's set-up;
    ``scene_frame``: run 0's full camera frame after its last placement (arm parked), with
    ``crop_origin_px``; ``lasso_map``: run 0's LASSO map from all its learning placements.
    """

    experiment: CalibrationExperiment
    placements: pd.DataFrame
    curve: pd.DataFrame
    summary: pd.DataFrame
    misfit: dict[str, float]
    pixel_scale: dict[str, float]
    scene_frame: RGBD
    crop_origin_px: tuple[int, int]
    lasso_map: AffineMap


def run_experiment(experiment: CalibrationExperiment, *, progress: bool = True) -> CalibrationResult:
    """Run the procedure and every fit of the Fig. 2.5 experiment; seeded by ``experiment.seed``."""
    placements, curves = [], []
    counts = list(range(1, experiment.n_train + 1))
    mlp_counts = [n for n in experiment.mlp_sample_counts if n <= experiment.n_train]
    for run in range(experiment.n_runs):
        seed = experiment.run_seed(run)
        workspace = build_workspace(seed, experiment.workspace)
        try:
            run_placements = collect_placements(workspace, experiment.n_train + experiment.n_test, seed=seed + 1,
                                                obj=experiment.obj, progress=progress,
                                                description=f"run {run + 1}/{experiment.n_runs}")
            train, test = split_placements(run_placements, experiment.n_train)
            (train_uv, train_xy), (test_uv, test_xy) = pairs(train), pairs(test)
            curves.append(learning_curve(train_uv, train_xy, test_uv, test_xy, counts, methods=experiment.methods,
                                         n_orderings=experiment.n_orderings, seed=seed, run=run))
            if mlp_counts:
                curves.append(learning_curve(train_uv, train_xy, test_uv, test_xy, mlp_counts, methods=("mlp",),
                                             n_orderings=experiment.mlp_orderings, seed=seed, run=run))
            curves.append(source_floor_curve(workspace, train_xy, test_xy, counts,
                                             object_height_mm=experiment.obj.height_mm,
                                             n_orderings=experiment.n_orderings, seed=seed, run=run))
            if run == 0:
                misfit = model_misfit_mm(workspace, object_height_mm=experiment.obj.height_mm)
                scale = pixel_scale_mm(workspace)
                frame = workspace.capture()
                origin = workspace.crop_origin_px
                lasso = fit_affine_lasso(train_uv, train_xy)
        finally:
            workspace.close()
        placements.append(run_placements.assign(run=run))
    curve = pd.concat(curves, ignore_index=True)
    return CalibrationResult(experiment, pd.concat(placements, ignore_index=True), curve, summarise_curve(curve),
                             misfit, scale, frame, origin, lasso)


def detection_noise_sensitivity(result: CalibrationResult, *, noise_px: Sequence[float] = DETECTION_NOISE_PX,
                                seed: int = 0) -> pd.DataFrame:
    """LASSO learning curves of ``result``'s placements with Gaussian noise of ``noise_px`` (per axis) added to
    every detection, learning and held-out alike: how the curve and its 1.5 mm crossing move with a noisier
    detector (such as the grasp detector the thesis used in step 5) than the colour centroid. Same runs,
    orderings and held-out sets as ``result`` (so the 0 px curve is its LASSO curve); the noise is drawn
    from ``seed``. Rows as :func:`learning_curve` plus ``noise_px``."""
    experiment = result.experiment
    rng = np.random.default_rng(seed)
    curves = []
    for run, run_placements in result.placements.groupby("run"):
        train, test = split_placements(run_placements.reset_index(drop=True), experiment.n_train)
        (train_uv, train_xy), (test_uv, test_xy) = pairs(train), pairs(test)
        for sigma in noise_px:
            noisy_train = train_uv + rng.normal(0.0, sigma, train_uv.shape)
            noisy_test = test_uv + rng.normal(0.0, sigma, test_uv.shape)
            curve = learning_curve(noisy_train, train_xy, noisy_test, test_xy, range(1, experiment.n_train + 1),
                                   n_orderings=experiment.n_orderings, seed=experiment.run_seed(int(run)), run=int(run))
            curves.append(curve.assign(noise_px=float(sigma)))
    return pd.concat(curves, ignore_index=True)


def noise_crossings(sensitivity: pd.DataFrame, threshold_mm: float = ERROR_THRESHOLD_MM) -> pd.DataFrame:
    """Per noise level: the LASSO crossing count (:func:`crossing_sample_count`, NaN when never) and the
    error at the largest count."""
    rows = []
    for sigma, curve in sensitivity.groupby("noise_px"):
        summary = summarise_curve(curve)
        last = summary.sort_values("n_samples").iloc[-1]
        crossing = crossing_sample_count(summary, threshold_mm=threshold_mm)
        rows.append({"noise_px": float(sigma), "samples_below_threshold": math.nan if crossing is None else crossing,
                     "error_axis_mm_at_max": float(last["error_axis_mm"]), "max_samples": int(last["n_samples"])})
    return pd.DataFrame(rows)


def _at(summary: pd.DataFrame, method: str, n: int, column: str) -> float:
    rows = summary[(summary["method"] == method) & (summary["n_samples"] == n)]
    return float(rows[column].iloc[0]) if len(rows) else math.nan


def claim_values(result: CalibrationResult) -> pd.DataFrame:
    """Our values for the quantities of the thesis's ``calibration_claim`` table (same names), then ours only.

    Columns ``quantity``, ``value``, ``unit``, ``note``. ``max_error_mm`` is our LASSO error at the largest
    sample count (larger of the x and y means); ``min_samples`` our crossing count (NaN when the error
    never stays below 1.5 mm); robot and vision ranges are those of our placements and detections.
    """
    s, placements = result.summary, result.placements
    n_max = result.experiment.n_train
    crossing = crossing_sample_count(s)
    found = placements[placements["found"]]
    rows = [
        ("max_error_mm", _at(s, "lasso_affine", n_max, "error_axis_mm"), "mm",
         f"LASSO affine, mean absolute error on held-out placements at {n_max} samples, larger of x and y"),
        ("min_samples", math.nan if crossing is None else crossing, "samples",
         "fewest samples from which the LASSO error (larger of x, y) stays at or below 1.5 mm"),
        ("pixel_mm_x", result.pixel_scale["mm_per_px_x"], "mm/px", "camera model, table plane, along crop columns"),
        ("pixel_mm_y", result.pixel_scale["mm_per_px_y"], "mm/px", "camera model, table plane, along crop rows"),
        ("robot_x_min_mm", found["robot_x_mm"].min(), "mm", "placements"),
        ("robot_x_max_mm", found["robot_x_mm"].max(), "mm", "placements (maximum reach 320 mm)"),
        ("robot_y_min_mm", found["robot_y_mm"].min(), "mm", "placements"),
        ("robot_y_max_mm", found["robot_y_mm"].max(), "mm", "placements"),
        ("vision_x_min_px", found["u_px"].min(), "px", "detections, crop column"),
        ("vision_x_max_px", found["u_px"].max(), "px", "detections, crop column"),
        ("vision_y_min_px", found["v_px"].min(), "px", "detections, crop row"),
        ("vision_y_max_px", found["v_px"].max(), "px", "detections, crop row"),
        ("gripper_max_open_mm", MAGICIAN.gripper_max_open_mm, "mm", "simulated gripper's joint limit"),
    ]
    for n in sorted({n for n in (10, 40, n_max) if n <= n_max}):
        for axis in ("x", "y"):
            rows.append((f"error_{axis}_at_{n}_mm", _at(s, "lasso_affine", n, f"error_{axis}_mm_mean"), "mm",
                         f"LASSO affine, {n} samples, mean over runs and orderings"))
    rows += [
        ("floor_at_max_mm", _at(s, "stated_sources", n_max, "error_axis_mm"), "mm",
         f"stated sources only (lens, tilt, roll, repeatability), ideal detector, {n_max} samples, larger of x, y"),
        ("misfit_x_mm", result.misfit["misfit_x_mm"], "mm", "best affine map's residual over the workspace, x"),
        ("misfit_y_mm", result.misfit["misfit_y_mm"], "mm", "best affine map's residual over the workspace, y"),
        ("fitted_mm_per_px_u", result.lasso_map.mm_per_pixel()[0], "mm/px", "run 0's LASSO map, per crop column"),
        ("fitted_mm_per_px_v", result.lasso_map.mm_per_pixel()[1], "mm/px", "run 0's LASSO map, per crop row"),
        ("detected_fraction", float(placements["found"].mean()), "", "placements whose object was found"),
    ]
    if {"sim_x_mm", "sim_y_mm"} <= set(placements.columns):
        offset = np.hypot(placements["sim_x_mm"] - placements["robot_x_mm"],
                          placements["sim_y_mm"] - placements["robot_y_mm"])
        rows.append(("placement_error_mm", float(offset.mean()), "mm",
                     "audit: mean distance from the commanded place to where the simulator has the object"))
    for method in (*result.experiment.methods, "mlp"):
        if method != "lasso_affine" and (s["method"] == method).any():
            count = crossing_sample_count(s, method=method)
            rows.append((f"min_samples_{method}", math.nan if count is None else count, "samples",
                         f"{_METHOD_LABELS[method]}; counts fitted: {s.loc[s['method'] == method, 'n_samples'].min()}"
                         f"-{s.loc[s['method'] == method, 'n_samples'].max()}"))
    return pd.DataFrame(rows, columns=["quantity", "value", "unit", "note"])


def curve_table(summary: pd.DataFrame, counts: Sequence[int]) -> pd.DataFrame:
    """The summary at the sample counts ``counts`` (those present), one row per (method, n)."""
    table = summary[summary["n_samples"].isin(list(counts))]
    columns = ["method", "n_samples", "error_x_mm_mean", "error_x_mm_std", "error_y_mm_mean", "error_y_mm_std",
               "error_mm_mean", "error_mm_p10", "error_mm_p90", "n_curves"]
    return table[columns].sort_values(["method", "n_samples"]).reset_index(drop=True)


# Figures ---------------------------------------------------------------------------------------------

_METHOD_LABELS = {"lasso_affine": "affine, LASSO (thesis)", "ols_affine": "affine, least squares",
                  "homography": "homography", "quadratic": "quadratic", "mlp": "MLP (16 tanh)",
                  "stated_sources": "stated sources only (ideal detector)"}


def calibration_error_figure(summary: pd.DataFrame, *, threshold_mm: float = ERROR_THRESHOLD_MM,
                             thesis_samples: float | None = None) -> Figure:
    """Fig. 2.5: held-out error (mm) of the LASSO affine map for x and y against the number of samples:
    mean over runs and orderings with a 10-90 percentile band, the ``threshold_mm`` line, the floor of the
    stated sources when present (dashed), and the thesis's crossing count when given (dotted)."""
    fig, ax = new_figure(5.2, 3.4)
    lasso = summary[summary["method"] == "lasso_affine"].sort_values("n_samples")
    for axis, colour in (("x", "tab:blue"), ("y", "tab:orange")):
        ax.plot(lasso["n_samples"], lasso[f"error_{axis}_mm_mean"], color=colour, label=f"{axis} error (mean)")
        ax.fill_between(lasso["n_samples"], lasso[f"error_{axis}_mm_p10"], lasso[f"error_{axis}_mm_p90"],
                        color=colour, alpha=0.2, lw=0)
    floor = summary[summary["method"] == "stated_sources"].sort_values("n_samples")
    if len(floor):
        ax.plot(floor["n_samples"], floor["error_axis_mm"], "k--", lw=1, label="floor: stated sources (larger of x, y)")
    ax.axhline(threshold_mm, color="tab:red", lw=1, label=f"{threshold_mm:g} mm")
    n_max = max(int(lasso["n_samples"].max()), 2)
    if thesis_samples is not None and thesis_samples <= n_max:
        ax.axvline(thesis_samples, color="grey", ls=":", lw=1, label=f"thesis: below {threshold_mm:g} mm after "
                                                                   f"{thesis_samples:g} samples")
    ax.set_yscale("log")
    ax.set_ylim(0.05, None)
    ax.set_xlabel("number of calibration samples")
    ax.set_ylabel("held-out error (mm)")
    ax.set_xlim(1, n_max)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    return fig


def method_comparison_figure(summary: pd.DataFrame, *, threshold_mm: float = ERROR_THRESHOLD_MM) -> Figure:
    """Mean Euclidean held-out error (mm) of every method against the number of samples."""
    fig, ax = new_figure(5.2, 3.4)
    for method, rows in summary.groupby("method", sort=False):
        rows = rows.sort_values("n_samples")
        style = {"stated_sources": {"color": "k", "ls": "--"}, "lasso_affine": {"lw": 4, "alpha": 0.4}}.get(method, {})
        ax.plot(rows["n_samples"], rows["error_mm_mean"], marker="." if len(rows) < 30 else None,
                label=_METHOD_LABELS.get(method, method), **style)
    ax.axhline(threshold_mm, color="tab:red", lw=1)
    ax.set_yscale("log")
    ax.set_ylim(0.05, None)
    ax.set_xlabel("number of calibration samples")
    ax.set_ylabel("mean Euclidean error (mm)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    return fig


def scene_figure(frame: np.ndarray, crop_origin_px: tuple[int, int], placements: pd.DataFrame,
                 vision_map: VisionToRobotMap | None = None) -> Figure:
    """The robot camera's view: the full 640x480 frame (``(H, W, 3)`` uint8) with the 360x360 workspace crop
    outlined, and the crop with the detected calibration points of ``placements`` (crosses), coloured by
    ``vision_map``'s error (mm) at each placement when given."""
    fig, (full, crop) = new_figure(8.4, 3.6, ncols=2, width_ratios=[4, 3])
    u0, v0 = crop_origin_px
    full.imshow(frame)
    full.add_patch(Rectangle((u0 - 0.5, v0 - 0.5), CROP_SIZE_PX, CROP_SIZE_PX, fill=False, color="yellow", lw=1))
    full.set_title("robot camera (D435 colour, 640x480) with the workspace crop", fontsize=8)
    crop.imshow(frame[v0:v0 + CROP_SIZE_PX, u0:u0 + CROP_SIZE_PX])
    found = placements[placements["found"]]
    if vision_map is not None and len(found):
        predicted = vision_map(found[["u_px", "v_px"]].to_numpy(float))
        error = np.linalg.norm(predicted - found[["robot_x_mm", "robot_y_mm"]].to_numpy(float), axis=1)
        points = crop.scatter(found["u_px"], found["v_px"], c=error, marker="+", s=40, linewidths=1.0, cmap="plasma",
                              vmin=0.0, vmax=max(ERROR_THRESHOLD_MM, float(error.max())))
        fig.colorbar(points, ax=crop, shrink=0.8, label="map error at the placement (mm)")
    else:
        crop.scatter(found["u_px"], found["v_px"], marker="+", s=40, linewidths=1.0, color="yellow")
    crop.set_title(f"360x360 crop with {len(found)} detected calibration points", fontsize=8)
    for ax in (full, crop):
        ax.set_xlabel("u (px)", fontsize=7)
        ax.set_ylabel("v (px)", fontsize=7)
        ax.tick_params(labelsize=6)
    return fig


def noise_sensitivity_figure(sensitivity: pd.DataFrame, *, threshold_mm: float = ERROR_THRESHOLD_MM,
                             thesis_samples: float | None = None) -> Figure:
    """LASSO error (larger of the x and y means, mm) against samples for each added detection noise level."""
    fig, ax = new_figure(5.2, 3.4)
    for sigma, curve in sensitivity.groupby("noise_px"):
        summary = summarise_curve(curve).sort_values("n_samples")
        ax.plot(summary["n_samples"], summary["error_axis_mm"], label=f"+{sigma:g} px detection noise")
    ax.axhline(threshold_mm, color="tab:red", lw=1, label=f"{threshold_mm:g} mm")
    if thesis_samples is not None and thesis_samples <= sensitivity["n_samples"].max():
        ax.axvline(thesis_samples, color="grey", ls=":", lw=1, label=f"thesis: {thesis_samples:g} samples")
    ax.set_yscale("log")
    ax.set_ylim(0.05, None)
    ax.set_xlabel("number of calibration samples")
    ax.set_ylabel("held-out error, larger of x and y (mm)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    return fig
