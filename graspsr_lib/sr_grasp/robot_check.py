"""Robot check: Table 2.2's trials with the robot camera reduced x4 and a front end before Ours(360).

:class:`ReducedCameraMethod` is a grasp method of :func:`graspsr_lib.robot.trials.run_trials`: the trial's
360x360 detector input (primary protocol, robot masked out) is MATLAB-bicubic-downsampled x4 (90x90, the
table's x4 camera), brought back to 360 by a front end, and given to Ours(360). The trials' seeds and object
poses depend only on the object and the repetition, so every method meets the same poses.
:func:`robot_summary`: success per method with the 95% Wilson interval, and each method's difference from
the x4-bicubic method.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from graspsr_lib.grasp.inference import CropDetector, Detections
from graspsr_lib.sr.protocol import bicubic_downscale
from graspsr_lib.sr_grasp.front_ends import FrontEnd

REDUCTION = 4
"""The robot camera's reduction."""


class ReducedCameraMethod:
    """``detector`` behind a camera reduced :data:`REDUCTION` times and ``front_end`` (its scale must match)."""

    def __init__(self, detector: CropDetector, front_end: FrontEnd, name: str) -> None:
        if front_end.scale != REDUCTION:
            raise ValueError(f"{name}: front end {front_end.label} is x{front_end.scale}; expected x{REDUCTION}")
        self.detector = detector
        self.front_end = front_end
        self.name = name

    def reduced(self, rgb: np.ndarray) -> np.ndarray:
        """The restored input: uint8 ``(S, S, 3)`` -> x4 down (MATLAB bicubic) -> front end -> ``(S, S, 3)``."""
        if rgb.ndim != 3 or rgb.shape[0] != rgb.shape[1] or rgb.shape[0] % REDUCTION:
            raise ValueError(f"{self.name}: input of shape {rgb.shape}; expected a square crop divisible by "
                             f"{REDUCTION}")
        return self.front_end.restore(bicubic_downscale(rgb, REDUCTION))

    def detect(self, rgb: np.ndarray, depth: np.ndarray) -> Detections:
        """Detections in the crop's pixels, as :meth:`CropDetector.detect` on the restored input."""
        return self.detector.detect(self.reduced(rgb), depth)


def robot_summary(success: pd.DataFrame, reference: str) -> pd.DataFrame:
    """The ``average`` lines of :func:`graspsr_lib.robot.trial_tables.success_table` per method (successes,
    n, success %, Wilson interval) with ``minus_<reference>_points`` and whether the intervals overlap."""
    average = success[success["object"] == "average"].set_index("method")
    if reference not in average.index:
        raise ValueError(f"robot_summary: no method {reference!r}; have {list(average.index)}")
    ref = average.loc[reference]
    out = average[["successes", "n", "success_pct", "ci_low_pct", "ci_high_pct"]].copy()
    out[f"minus_{reference}_points"] = out["success_pct"] - ref["success_pct"]
    overlap = (out["ci_low_pct"] <= ref["ci_high_pct"]) & (out["ci_high_pct"] >= ref["ci_low_pct"])
    out["intervals_overlap_reference"] = overlap
    return out.reset_index()
