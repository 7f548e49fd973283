"""The learned vision-to-robot calibration as a record and a file (thesis Section 2.2.5).

A :class:`RobotCalibration` is what ``graspsr calibrate SAMPLES.csv`` writes and what the simulated trials
use: the map fitted to (pixel, robot) pairs (LASSO affine by default,
:func:`graspsr_lib.robot.calibration.fit_map`), its **held-out error** (k-fold cross-validation over the
samples: every sample is predicted once by a map fitted without it), the **learned workspace** (the
bounding box of the samples' robot ``(x, y)``: where the robot put things during the calibration, so
where the map is known to hold), and optionally the table top's height in the robot frame (for the
grasp height, :mod:`graspsr_lib.robot.grasp_planning`).

Pixels: integer coordinates are pixel centres (as :mod:`graspsr_lib.robot.camera` and the calibration's
detections). Robot frame: millimetres (the arm's own coordinates). A :class:`RobotCalibration` is itself
a map: ``calibration(pixels (N, 2)) -> robot xy (N, 2)``.

File (JSON): ``method``, ``parameters`` (the map's coefficients), ``workspace_mm``, ``table_z_mm``,
``held_out`` (errors in mm and the folds), ``n_samples``, ``frames`` (what the coordinates mean). Maps
with a closed form are written (``lasso_affine``, ``ols_affine``, ``homography``, ``quadratic``); the MLP
is refused (its weights are not a few coefficients).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from graspsr_lib.common.atomic import atomic_write_text
from graspsr_lib.robot import calibration as cal

FILE_KIND = "graspsr vision-to-robot calibration"
SERIALISABLE: tuple[str, ...] = ("lasso_affine", "ols_affine", "homography", "quadratic")
DEFAULT_FOLDS = 5
PIXEL_COLUMNS: tuple[tuple[str, str], ...] = (("u_px", "v_px"), ("u", "v"))
ROBOT_COLUMNS: tuple[tuple[str, str], ...] = (("x_mm", "y_mm"), ("robot_x_mm", "robot_y_mm"), ("x", "y"))
FRAMES = {
    "pixels": "image pixels of the calibration's camera image, x (u) right, y (v) down, integer coordinates at "
              "pixel centres",
    "robot": "the robot's own frame, millimetres (x, y as the arm is commanded); the map covers x, y only",
    "workspace_mm": "bounding box of the samples' robot (x, y): where the map was learned",
}


@dataclass(frozen=True)
class RobotCalibration:
    """A fitted map plus what the calibration learned about its validity.

    Attributes:
        vision_map: pixels ``(N, 2)`` -> robot ``(x, y)`` mm ``(N, 2)``.
        method: the map's name (:data:`graspsr_lib.robot.calibration.METHODS`).
        workspace_mm: ``(x_min, x_max, y_min, y_max)`` of the samples' robot coordinates.
        n_samples: samples the map was fitted to.
        held_out: k-fold held-out errors: ``error_x_mm``, ``error_y_mm`` (mean absolute), ``error_mm`` (mean
            Euclidean), ``folds`` (empty when too few samples).
        table_z_mm: the table top's height in the robot frame (``None``: unknown, no grasp height).
    """

    vision_map: cal.VisionToRobotMap
    method: str
    workspace_mm: tuple[float, float, float, float]
    n_samples: int
    held_out: dict[str, float] = field(default_factory=dict)
    table_z_mm: float | None = None

    def __call__(self, pixels: np.ndarray) -> np.ndarray:
        return self.vision_map(pixels)

    def mm_per_px(self, at_px: np.ndarray) -> float:
        """Mean length (mm) of one pixel step along the image's columns and rows at ``at_px`` ``(2,)``
        (central differences through the map)."""
        c = np.asarray(at_px, dtype=np.float64).reshape(2)
        steps = np.array([[0.5, 0.0], [0.0, 0.5]])
        jacobian = (self(c + steps) - self(c - steps)).T
        return float(np.mean(np.linalg.norm(jacobian, axis=0)))

    def workspace_contains(self, robot_xy: np.ndarray, margin_mm: float = 0.0) -> np.ndarray:
        """``(N,)`` bool: robot points ``(N, 2)`` mm inside the learned workspace grown by ``margin_mm``."""
        xy = np.asarray(robot_xy, dtype=np.float64).reshape(-1, 2)
        x0, x1, y0, y1 = self.workspace_mm
        return ((xy[:, 0] >= x0 - margin_mm) & (xy[:, 0] <= x1 + margin_mm)
                & (xy[:, 1] >= y0 - margin_mm) & (xy[:, 1] <= y1 + margin_mm))

    def as_record(self) -> dict[str, Any]:
        """JSON-ready description (the file's content)."""
        if self.method not in SERIALISABLE:
            raise ValueError(f"calibration method {self.method!r} cannot be written to a file; expected one of "
                             f"{SERIALISABLE}")
        return {"kind": FILE_KIND, "method": self.method, "parameters": map_parameters(self.vision_map),
                "workspace_mm": dict(zip(("x_min", "x_max", "y_min", "y_max"), self.workspace_mm)),
                "n_samples": self.n_samples, "held_out": self.held_out, "table_z_mm": self.table_z_mm,
                "frames": FRAMES}

    def save(self, path: Path) -> Path:
        """Write :meth:`as_record` as JSON (atomically); returns ``path``."""
        atomic_write_text(Path(path), json.dumps(self.as_record(), indent=1))
        return Path(path)


def map_parameters(vision_map: cal.VisionToRobotMap) -> dict[str, Any]:
    """The coefficients of a closed-form map, as lists."""
    if isinstance(vision_map, cal.AffineMap):
        return {"coefficients": vision_map.coefficients.tolist(),
                "form": "[x, y] = A [u, v] + b; coefficients [[a1, a2, b1], [a3, a4, b2]]"}
    if isinstance(vision_map, cal.HomographyMap):
        return {"matrix": vision_map.matrix.tolist(), "form": "[x, y, 1] ~ H [u, v, 1]"}
    if isinstance(vision_map, cal.QuadraticMap):
        return {"coefficients": vision_map.coefficients.tolist(),
                "form": "per axis over [1, u, v, u^2, u v, v^2] of (pixel - 179.5) / 100"}
    raise ValueError(f"map {type(vision_map).__name__} has no file form; expected one of {SERIALISABLE}")


def _map_from_parameters(method: str, parameters: dict[str, Any], where: str) -> cal.VisionToRobotMap:
    try:
        if method in ("lasso_affine", "ols_affine"):
            return cal.AffineMap(np.asarray(parameters["coefficients"], dtype=np.float64).reshape(2, 3))
        if method == "homography":
            return cal.HomographyMap(np.asarray(parameters["matrix"], dtype=np.float64).reshape(3, 3))
        if method == "quadratic":
            return cal.QuadraticMap(np.asarray(parameters["coefficients"], dtype=np.float64).reshape(2, 6))
    except (KeyError, TypeError, ValueError) as error:
        raise ValueError(f"{where}: parameters of the {method!r} map are malformed ({error})") from None
    raise ValueError(f"{where}: method {method!r}; expected one of {SERIALISABLE}")


def load_calibration(path: Path) -> RobotCalibration:
    """Read a file written by :meth:`RobotCalibration.save`; ``ValueError`` naming ``path`` otherwise."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no calibration file there (write one with `graspsr calibrate SAMPLES.csv`)")
    try:
        record = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{path}: not JSON ({error}); expected a file written by `graspsr calibrate`") from None
    if not isinstance(record, dict) or record.get("kind") != FILE_KIND:
        raise ValueError(f"{path}: expected a {FILE_KIND!r} file written by `graspsr calibrate`")
    method = str(record.get("method"))
    box = record.get("workspace_mm") or {}
    try:
        workspace = tuple(float(box[k]) for k in ("x_min", "x_max", "y_min", "y_max"))
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"{path}: workspace_mm must hold x_min, x_max, y_min, y_max in mm") from None
    table_z = record.get("table_z_mm")
    return RobotCalibration(_map_from_parameters(method, record.get("parameters") or {}, str(path)), method,
                            workspace, int(record.get("n_samples", 0)), dict(record.get("held_out") or {}),
                            None if table_z is None else float(table_z))


def held_out_errors(pixels: np.ndarray, robot_xy: np.ndarray, method: str, *, folds: int = DEFAULT_FOLDS,
                    seed: int = 0) -> dict[str, float]:
    """k-fold held-out error (mm) of ``method`` on pairs ``pixels`` ``(N, 2)``, ``robot_xy`` ``(N, 2)``: seeded
    folds (``min(folds, N)``), each sample predicted by the map fitted on the other folds. NaN errors when
    a training part is below the method's minimum sample count."""
    uv, xy = np.asarray(pixels, float), np.asarray(robot_xy, float)
    k = min(folds, len(uv))
    nan = {"error_x_mm": math.nan, "error_y_mm": math.nan, "error_mm": math.nan, "folds": k}
    if k < 2:
        return nan
    assignment = np.random.default_rng(seed).permutation(len(uv)) % k
    residual = np.zeros_like(xy)
    for fold in range(k):
        test = assignment == fold
        if (~test).sum() < max(cal.MIN_SAMPLES[method], 3 if method.endswith("affine") else 1):
            return nan
        fitted = cal.fit_map(method, uv[~test], xy[~test], seed=seed)
        residual[test] = fitted(uv[test]) - xy[test]
    return {"error_x_mm": float(np.mean(np.abs(residual[:, 0]))), "error_y_mm": float(np.mean(np.abs(residual[:, 1]))),
            "error_mm": float(np.mean(np.linalg.norm(residual, axis=1))), "folds": k}


def fit_calibration(pixels: np.ndarray, robot_xy: np.ndarray, *, method: str = "lasso_affine",
                    table_z_mm: float | None = None, folds: int = DEFAULT_FOLDS, seed: int = 0) -> RobotCalibration:
    """The map ``method`` fitted to all pairs, with its :func:`held_out_errors` and the samples' workspace."""
    if method not in cal.METHODS:
        raise ValueError(f"calibration method {method!r}: expected one of {cal.METHODS}")
    uv, xy = np.asarray(pixels, float), np.asarray(robot_xy, float)
    fitted = cal.fit_map(method, uv, xy, seed=seed)
    box = (float(xy[:, 0].min()), float(xy[:, 0].max()), float(xy[:, 1].min()), float(xy[:, 1].max()))
    return RobotCalibration(fitted, method, box, len(uv), held_out_errors(uv, xy, method, folds=folds, seed=seed),
                            None if table_z_mm is None else float(table_z_mm))


def _pick_columns(table: pd.DataFrame, choices: tuple[tuple[str, str], ...], what: str, path: Path) -> np.ndarray:
    for a, b in choices:
        if a in table.columns and b in table.columns:
            values = table[[a, b]].to_numpy(dtype=np.float64)
            if not np.isfinite(values).all():
                bad = int((~np.isfinite(values).all(axis=1)).sum())
                raise ValueError(f"{path}: {bad} row(s) with missing or non-numeric {a}/{b}; expected numbers "
                                 "(drop the samples whose detection failed)")
            return values
    names = " or ".join(f"{a},{b}" for a, b in choices)
    raise ValueError(f"{path}: no {what} columns; expected {names} (found {list(table.columns)})")


def read_samples(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """``(pixels (N, 2), robot_xy (N, 2))`` from a CSV with columns ``u_px, v_px, x_mm, y_mm`` (also
    ``robot_x_mm, robot_y_mm`` as :func:`graspsr_lib.robot.calibration.collect_placements` writes them; a
    ``found`` column, when present, keeps its true rows)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no samples file there; expected a CSV of (pixel, robot) pairs")
    try:
        table = pd.read_csv(path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as error:
        raise ValueError(f"{path}: not a readable CSV ({error})") from None
    if "found" in table.columns:
        table = table[table["found"].astype(str).str.lower().isin(["true", "1"])]
    pixels = _pick_columns(table, PIXEL_COLUMNS, "pixel", path)
    robot = _pick_columns(table, ROBOT_COLUMNS, "robot", path)
    if len(pixels) < 3:
        raise ValueError(f"{path}: {len(pixels)} sample(s); expected at least 3 (pixel, robot) pairs for an affine map")
    return pixels, robot
