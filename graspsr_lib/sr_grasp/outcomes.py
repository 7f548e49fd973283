"""Per-image outcomes of a detector behind a camera and a front end (the paired outcomes of the verdicts).

Every outcome frame has one line per test image: ``image_id``, ``scorable`` and ``correct_25`` ...
``correct_40`` (:func:`graspsr_lib.grasp.experiments.image_outcomes`: the rectangle metric of the top-1 grasp
on the label-free 360 crop, angle < 30 degrees). Methods are compared only on the same images (the join in
:func:`graspsr_lib.sr_grasp.verdicts.paired`).
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from graspsr_lib.grasp.crop import CroppedSample
from graspsr_lib.grasp.experiments import image_outcomes
from graspsr_lib.grasp.training import GraspDetector, predict_top1
from graspsr_lib.sr_grasp.cameras import Camera, camera_image, low_resolution_sample, restored_sample
from graspsr_lib.sr_grasp.front_ends import FrontEnd


def camera_views(samples: Sequence[CroppedSample], image_ids: Sequence[int], camera: Camera, *, seed: int
                 ) -> list[np.ndarray]:
    """What ``camera`` sees of every 360 crop in ``samples`` (uint8 ``(360 / s, 360 / s, 3)`` each)."""
    if len(samples) != len(image_ids):
        raise ValueError(f"camera_views: {len(samples)} samples but {len(image_ids)} image ids")
    return [camera_image(s.rgb, camera, seed=seed, image_id=i) for s, i in zip(samples, image_ids)]


def detector_outcomes(model: GraspDetector, samples: Sequence[CroppedSample], image_ids: Sequence[int], *,
                      bf16: bool = False) -> pd.DataFrame:
    """Outcomes of ``model`` (RGB) on ``samples`` as they are (crops at the detector's input size)."""
    grasps = predict_top1(model, list(samples), "rgb", bf16=bf16)
    return image_outcomes(grasps, list(samples), list(image_ids))


def front_end_outcomes(model: GraspDetector, samples: Sequence[CroppedSample], views: Sequence[np.ndarray],
                       image_ids: Sequence[int], front_end: FrontEnd, *, bf16: bool = False) -> pd.DataFrame:
    """Outcomes of the 360 detector ``model`` on ``front_end``'s restoration of every camera view."""
    restored = [restored_sample(s, front_end.restore(v)) for s, v in zip(samples, views)]
    return detector_outcomes(model, restored, image_ids, bf16=bf16)


def lowres_outcomes(model: GraspDetector, samples: Sequence[CroppedSample], views: Sequence[np.ndarray],
                    image_ids: Sequence[int], *, bf16: bool = False) -> pd.DataFrame:
    """Outcomes of a detector working at the camera's resolution on the camera views themselves."""
    side = int(model.config.input_size[0])
    if views and views[0].shape[0] != side:
        raise ValueError(f"lowres_outcomes: views of {views[0].shape[0]} px for a detector of input size {side}")
    low = [low_resolution_sample(s, v) for s, v in zip(samples, views)]
    return detector_outcomes(model, low, image_ids, bf16=bf16)


def accuracy_pct(outcomes: pd.DataFrame, column: str) -> float:
    """Accuracy (%) over the scorable images of an outcome frame; NaN with none."""
    scored = outcomes[outcomes["scorable"]]
    return float(100.0 * scored[column].mean()) if len(scored) else float("nan")
