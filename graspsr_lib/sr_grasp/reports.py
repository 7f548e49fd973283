"""The side tables of notebook 07: the SR modules behind the front ends and the detectors' convergence."""
from __future__ import annotations

from collections.abc import Mapping, Sequence, Set as AbstractSet
from typing import Any

import pandas as pd

from graspsr_lib.grasp.crop import CroppedSample
from graspsr_lib.grasp.training import GraspDetector, TrainedDetector
from graspsr_lib.sr.training import TrainedModule
from graspsr_lib.sr.verdicts import convergence_columns
from graspsr_lib.sr_grasp import outcomes as oc
from graspsr_lib.sr_grasp.cameras import Camera
from graspsr_lib.sr_grasp.detectors import Judged


def modules_table(modules: Mapping[str, Mapping[str, TrainedModule]], cached_before: AbstractSet[str]
                  ) -> pd.DataFrame:
    """One line per module: ``trained_on``, ``module``, network, scale, iterations done of planned, training
    seconds (summed over the sessions that trained it), ``from_cache`` (its fingerprint was in the module
    cache before this run: :func:`graspsr_lib.sr.experiments.cached_fingerprints`), fingerprint, and the
    convergence columns of :func:`graspsr_lib.sr.verdicts.convergence_columns`."""
    rows = []
    for trained_on, named in modules.items():
        for name, module in named.items():
            rows.append({"trained_on": trained_on, "module": name, "network": module.config.network,
                         "scale": module.config.scale, "iterations_done": module.iterations_done,
                         "iterations": module.config.iterations, "train_seconds": round(module.wall_time_s, 1),
                         "from_cache": module.fingerprint in cached_before,
                         "fingerprint": module.fingerprint[:12], **convergence_columns(module)})
    return pd.DataFrame(rows)


def detector_test_score(model: GraspDetector, samples: Sequence[CroppedSample], image_ids: Sequence[int],
                        camera: Camera, *, seed: int, bf16: bool = False, column: str = "correct_25") -> float:
    """Test accuracy (%) of ``model`` on its own camera: the 360 crops for a 360 detector (``camera`` x1), the
    camera's views for a low-resolution one."""
    if camera.scale == 1:
        outcome = oc.detector_outcomes(model, samples, image_ids, bf16=bf16)
    else:
        views = oc.camera_views(samples, image_ids, camera, seed=seed)
        outcome = oc.lowres_outcomes(model, samples, views, image_ids, bf16=bf16)
    return oc.accuracy_pct(outcome, column)


def detector_row(dataset: str, name: str, trained: TrainedDetector, judged: Judged) -> dict[str, Any]:
    """One line of the detectors table."""
    return {"dataset": dataset, "detector": name, "input_px": int(trained.model.config.input_size[0]),
            "test_25": judged.score, "trivial_25": judged.trivial, "converged": judged.convergence.converged,
            "reason": judged.convergence.reason, "epochs_done": len(trained.history),
            "best_epoch": trained.record.get("best_epoch"), "from_cache": trained.record.get("from_cache"),
            "model_key": trained.record.get("key")}
