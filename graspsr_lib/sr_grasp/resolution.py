"""Grasp accuracy vs camera resolution on one dataset: every (camera, way back to 360) scored and judged.

:func:`evaluate_dataset` runs, on the test images of one dataset (the rendered test fold, or the real
reference images):

* ``x1``: the detector on the 360 crops (row :data:`HIGH_RESOLUTION`);
* for every low-resolution camera (``x2``, ``x4``, ``low-cost``): every front end of the camera's scale,
  its restoration fed to the 360 detector, and the detector trained at the camera's resolution (row
  :data:`LOWRES_ROW`) on the camera's image itself;
* each row against bicubic (same camera, same images) by :mod:`.verdicts`, at every threshold asked for (a
  front-end row is not testable when the 360 detector or one of its SR modules did not converge);
  self-ensembled rows run only on the declared fixed subset of images (:func:`ensemble_subset`) and are
  paired with bicubic on those images;
* a front end sharing another's function (EMBSR x2 is the EDSR-PP module) is scored once; its line repeats the
  other's and names it in ``same_as``, and :func:`graspsr_lib.sr_grasp.tables.sr_rows` does not count it again.

It returns the long table (one line per dataset, camera and row) and every per-image outcome.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
import pandas as pd

from graspsr_lib.grasp.crop import CroppedSample
from graspsr_lib.grasp.training import GraspDetector
from graspsr_lib.sr_grasp import outcomes as oc
from graspsr_lib.sr_grasp import verdicts as vd
from graspsr_lib.sr_grasp.cameras import Camera
from graspsr_lib.sr_grasp.front_ends import BICUBIC, NONE, FrontEnd

HIGH_RESOLUTION = "none: 360 camera"
"""The x1 row: the detector on the high-resolution crop."""
LOWRES_ROW = "detector trained at the camera's resolution"
"""The competing answer: no front end, a detector at 360 / s."""


def ensemble_subset(image_ids: Sequence[int], n: int, *, seed: int) -> list[int]:
    """The declared fixed subset of self-ensembled rows: ``n`` image ids drawn by ``seed`` (all when ``n`` is 0
    or at least their number), in the given order."""
    ids = [int(i) for i in image_ids]
    if n <= 0 or n >= len(ids):
        return ids
    chosen = set(np.random.default_rng(seed).permutation(len(ids))[:n].tolist())
    return [i for k, i in enumerate(ids) if k in chosen]


@dataclass(frozen=True)
class LowresDetector:
    """A detector at ``360 / scale`` with whether its training ``converged`` and the ``reason``."""

    model: GraspDetector
    scale: int
    converged: bool
    reason: str


@dataclass(frozen=True)
class DatasetSetup:
    """What :func:`evaluate_dataset` scores on one dataset: its ``name``, the 360 ``detector``, the 360
    ``samples`` with their ``image_ids``, the ``cameras``, the ``front_ends`` per scale, the ``lowres``
    detectors per scale, the columns ``thresholds`` (e.g. ``["25", "35"]``), the ``ensemble_ids`` and
    ``costs_ms`` per (front-end label, scale); ``detector_problem``: why the 360 detector did not converge
    (empty when it did): then no front-end row is testable."""

    name: str
    detector: GraspDetector
    samples: Sequence[CroppedSample]
    image_ids: Sequence[int]
    cameras: Sequence[Camera]
    front_ends: Mapping[int, Sequence[FrontEnd]]
    lowres: Mapping[int, LowresDetector]
    thresholds: Sequence[str]
    ensemble_ids: Sequence[int]
    costs_ms: Mapping[tuple[str, int], float] = field(default_factory=dict)
    seed: int = 0
    bf16: bool = False
    detector_problem: str = ""


class DatasetResult(NamedTuple):
    """``table``: one line per (camera, row); ``outcomes``: one line per (camera, row, image)."""

    table: pd.DataFrame
    outcomes: pd.DataFrame


def _subset(samples: Sequence[Any], ids: Sequence[int], keep: set[int]) -> tuple[list[Any], list[int]]:
    picked = [(s, i) for s, i in zip(samples, ids) if int(i) in keep]
    return [s for s, _ in picked], [i for _, i in picked]


def _line(setup: DatasetSetup, camera: Camera, row: str, trained_on: str, outcome: pd.DataFrame,
          reference: pd.DataFrame | None, *, testable: bool, reason: str, cost_ms: float, ensemble: bool
          ) -> dict[str, Any]:
    line: dict[str, Any] = {"dataset": setup.name, "camera": camera.name, "row": row, "trained_on": trained_on,
                            "images": "ensemble subset" if ensemble else "all",
                            "n_scored": int(outcome["scorable"].sum()), "sr_ms_per_frame": cost_ms,
                            "testable": testable, "untestable_reason": reason, "same_as": ""}
    for t in setup.thresholds:
        column = f"correct_{t}"
        line[f"acc_{t}"] = oc.accuracy_pct(outcome, column)
        if reference is None or row == BICUBIC:
            line.update({f"gain_{t}": np.nan, f"p_{t}": np.nan, f"verdict_{t}": "reference" if row == BICUBIC else "-"})
            continue
        pair = vd.paired(outcome, reference, column)
        line.update({f"bicubic_same_images_{t}": pair.reference_pct, f"gain_{t}": pair.gain_points,
                     f"only_row_{t}": pair.only_row, f"only_bicubic_{t}": pair.only_reference, f"p_{t}": pair.p,
                     f"verdict_{t}": vd.verdict(pair.gain_points, pair.p, testable=testable)})
    return line


def evaluate_dataset(setup: DatasetSetup) -> DatasetResult:
    """Score every camera and row of ``setup`` (module docstring)."""
    lines, frames = [], []
    ids = [int(i) for i in setup.image_ids]
    keep = {int(i) for i in setup.ensemble_ids}

    def record(frame: pd.DataFrame, camera: Camera, row: str, trained_on: str) -> pd.DataFrame:
        frames.append(frame.assign(dataset=setup.name, camera=camera.name, row=row, trained_on=trained_on))
        return frame

    for camera in setup.cameras:
        if camera.scale == 1:
            outcome = record(oc.detector_outcomes(setup.detector, setup.samples, ids, bf16=setup.bf16), camera,
                             HIGH_RESOLUTION, NONE)
            lines.append(_line(setup, camera, HIGH_RESOLUTION, NONE, outcome, None, testable=True, reason="",
                               cost_ms=0.0, ensemble=False))
            continue
        views = oc.camera_views(setup.samples, ids, camera, seed=setup.seed)
        ends = list(setup.front_ends.get(camera.scale, ()))
        if not ends or ends[0].name != BICUBIC:
            raise ValueError(f"{setup.name}, camera {camera.name}: the first front end must be {BICUBIC}")
        reference, scored, first_name = None, {}, {}
        for end in ends:
            samples, views_used, used_ids = setup.samples, views, ids
            if end.self_ensemble:
                samples, used_ids = _subset(setup.samples, ids, keep)
                views_used = [v for v, i in zip(views, ids) if i in keep]
            if end.upscale not in scored:  # front ends sharing one function (EMBSR x2 = EDSR-PP) are scored once
                scored[end.upscale] = oc.front_end_outcomes(setup.detector, samples, views_used, used_ids, end,
                                                            bf16=setup.bf16)
                first_name[end.upscale] = end.name
            outcome = record(scored[end.upscale].copy(), camera, end.name, end.trained_on)
            if end.name == BICUBIC:
                reference = outcome
            problems = [p for p in (setup.detector_problem,) if p] + end.convergence_problems()
            lines.append(_line(setup, camera, end.name, end.trained_on, outcome, reference,
                               testable=not problems, reason="; ".join(problems),
                               cost_ms=setup.costs_ms.get((end.label, camera.scale), np.nan),
                               ensemble=end.self_ensemble))
            lines[-1]["same_as"] = "" if first_name[end.upscale] == end.name else first_name[end.upscale]
        low = setup.lowres.get(camera.scale)
        if low is not None:
            outcome = record(oc.lowres_outcomes(low.model, setup.samples, views, ids, bf16=setup.bf16), camera,
                             LOWRES_ROW, f"rendered, {camera.size_px} px input")
            lines.append(_line(setup, camera, LOWRES_ROW, f"rendered, {camera.size_px} px input", outcome, reference,
                               testable=low.converged, reason="" if low.converged else low.reason, cost_ms=0.0,
                               ensemble=False))
    return DatasetResult(pd.DataFrame(lines), pd.concat(frames, ignore_index=True))
