"""Quality of the rendered dataset's labels, measured from the written files.

:func:`reexecute_labels` reads the rectangles back through the project's Cornell loader, turns each into a
world grasp with the image's camera (from ``scenes.jsonl``; the object is put back in its recorded resting
pose and seen again by the camera), perturbs it with seeds never used in labelling (stream tag
:data:`QUALITY_SEED_TAG`; labelling uses 1) and executes it with the labelling gripper:

* pose error: ``position_error_m`` (1.5 mm) in a random direction and ``yaw_error_deg`` (5 deg) either way;
* the object's friction scaled by a factor uniform in ``1 +- friction_range`` (20%).

:func:`label_quality` summarises it against the bars of issue 3: at least 90% of positives still lift
and hold, at most 15% of negatives do, every negative's jaw line crosses the object's mask, at least 3
positives per image. :func:`opening_width_table` puts the opening widths beside the real Cornell subset's.
"""
from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pybullet as p

from graspsr_lib.grasp.cornell import load_cornell, opening_widths_px
from graspsr_lib.grasp.real_halves import proportion_record
from graspsr_lib.robot import camera, dataset_objects, labeller, scene
from graspsr_lib.robot.rendered_dataset import read_manifest, read_scenes

QUALITY_SEED_TAG = 2
BARS: dict[str, float] = {
    "positive_hold_rate_min": 0.90,
    "negative_hold_rate_max": 0.15,
    "negatives_crossing_mask_min": 1.0,
    "positives_per_image_min": 3.0,
}
"""The label-quality bars of issue 3."""


@dataclass(frozen=True)
class QualityParams:
    """Perturbation of the re-execution and its seed; ``trials`` re-executions per rectangle."""

    position_error_m: float = 0.0015
    yaw_error_deg: float = 5.0
    friction_range: float = 0.2
    trials: int = 1
    seed: int = 0


def reexecute_labels(
    root: Path,
    *,
    quality: QualityParams | None = None,
    image_ids: Sequence[int] | None = None,
    gripper: labeller.LabellingGripper | None = None,
    config: labeller.LabellerConfig | None = None,
) -> pd.DataFrame:
    """Re-execute the written rectangles of a rendered (single-object) root under perturbation.

    Args:
        root: a rendered dataset root (``build_rendered_dataset``'s result).
        image_ids: the images to check (default all).
        gripper, config: default the ones recorded in the root's manifest.

    Returns:
        one row per rectangle and trial: ``image_id``, ``object_id``, ``kind`` (``positive`` / ``negative``),
        ``rectangle``, ``trial``, ``success``, ``reason``, ``lift_m``, ``jaw_line_crosses_mask``,
        ``opening_px`` and ``seconds`` (wall time of the image's check, on its first row).
    """
    quality = quality or QualityParams()
    manifest = read_manifest(root)
    recorded = manifest["params"]
    gripper = gripper or labeller.LabellingGripper(**recorded["gripper"])
    config = config or _labeller_config(recorded["labelling"])
    scenes = read_scenes(root)
    dataset = load_cornell(root)
    wanted = set(image_ids) if image_ids is not None else None
    rows: list[dict] = []
    for sample in dataset:
        if wanted is not None and sample.image_id not in wanted:
            continue
        start = time.perf_counter()
        image_rows = _check_image(sample, scenes[sample.image_id], gripper, config, quality)
        if image_rows:
            image_rows[0]["seconds"] = time.perf_counter() - start
        rows += image_rows
    columns = ["image_id", "object_id", "kind", "rectangle", "trial", "success", "reason", "lift_m",
               "jaw_line_crosses_mask", "opening_px", "seconds"]
    return pd.DataFrame(rows, columns=columns)


def _labeller_config(record: Mapping) -> labeller.LabellerConfig:
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in record.items()}
    return labeller.LabellerConfig(**values)


def _check_image(sample, record: dict, gripper, config, quality: QualityParams) -> list[dict]:
    seed = [quality.seed, QUALITY_SEED_TAG, sample.image_id]
    rng = np.random.default_rng(seed)
    client = scene.connect(seed=sample.image_id)
    try:
        scene.add_table(client, size=(1.6, 1.6))
        handle = labeller.load_gripper(client, gripper)
        obj = dataset_objects.object_from_record(record["object"])
        body = dataset_objects.load_dataset_object(client, obj, record["position"], record["orientation"])
        spec = camera.spec_from_dict(record["camera"])
        frame = camera.render(client, spec)
        hmap = labeller.height_map(spec, frame, body)
        if hmap is None:
            raise RuntimeError(f"image {sample.image_id}: object {obj.name} not visible when rebuilt (seed {seed})")
        mask = frame.segmentation == body
        state = p.saveState(physicsClientId=client)
        rows = []
        for kind, rectangles in (("positive", sample.positives), ("negative", sample.negatives)):
            for index, corners in enumerate(rectangles):
                grasp = labeller.rectangle_to_grasp(spec, corners, hmap, gripper)
                crosses = labeller.jaw_line_crosses_mask(corners, mask)
                for trial in range(quality.trials):
                    moved = grasp.perturbed(rng, quality.position_error_m, quality.yaw_error_deg)
                    friction = record["friction"] * (1 + rng.uniform(-quality.friction_range, quality.friction_range))
                    p.restoreState(state, physicsClientId=client)
                    outcome = labeller.execute_grasp(handle, body, moved, config=config, friction=friction)
                    rows.append({
                        "image_id": sample.image_id, "object_id": sample.object_id, "kind": kind, "rectangle": index,
                        "trial": trial, "success": outcome.success, "reason": outcome.reason,
                        "lift_m": outcome.lift_m, "jaw_line_crosses_mask": crosses,
                        "opening_px": float(opening_widths_px(corners[None])[0]), "seconds": math.nan,
                    })
        return rows
    finally:
        scene.disconnect(client)


def label_quality(
    root: Path, *, quality: QualityParams | None = None, image_ids: Sequence[int] | None = None
) -> dict:
    """The label-quality figures of a rendered root (see the module docstring) and whether each bar holds.

    Keys: ``images``, ``positives``, ``negatives``, ``positive_hold_rate``, ``negative_hold_rate``,
    ``negatives_crossing_mask``, ``positives_per_image``, ``negatives_per_image``, ``check_seconds_per_image``,
    ``build_seconds_per_image_one_core`` (from the manifest), ``bars``, ``passes`` (bar name -> bool),
    ``quality`` (the perturbation), ``reasons`` (outcome counts per kind), ``hold_intervals`` (per kind the
    re-executions held out of those run, with the Wilson 95% interval, :func:`real_halves.proportion_record`).
    """
    quality = quality or QualityParams()
    rows = reexecute_labels(root, quality=quality, image_ids=image_ids)
    dataset = load_cornell(root)
    chosen = [s for s in dataset if image_ids is None or s.image_id in set(image_ids)]
    pos, neg = rows[rows.kind == "positive"], rows[rows.kind == "negative"]
    n_images = len(chosen)
    figures = {
        "images": n_images,
        "positives": int(sum(len(s.positives) for s in chosen)),
        "negatives": int(sum(len(s.negatives) for s in chosen)),
        "positive_hold_rate": float(pos.success.mean()) if len(pos) else math.nan,
        "negative_hold_rate": float(neg.success.mean()) if len(neg) else math.nan,
        "negatives_crossing_mask": float(neg.jaw_line_crosses_mask.mean()) if len(neg) else math.nan,
        "positives_per_image": sum(len(s.positives) for s in chosen) / max(n_images, 1),
        "negatives_per_image": sum(len(s.negatives) for s in chosen) / max(n_images, 1),
        "check_seconds_per_image": float(rows.seconds.sum() / max(n_images, 1)),
        "build_seconds_per_image_one_core": read_manifest(root)["seconds_per_image_one_core"],
        "quality": {"position_error_m": quality.position_error_m, "yaw_error_deg": quality.yaw_error_deg,
                    "friction_range": quality.friction_range, "trials": quality.trials, "seed": quality.seed,
                    "seed_tag": QUALITY_SEED_TAG},
        "reasons": {kind: rows[rows.kind == kind].reason.value_counts().to_dict() for kind in ("positive", "negative")},
        "bars": dict(BARS),
        "hold_intervals": {kind: proportion_record(int(part.success.sum()), len(part))
                           for kind, part in (("positive", pos), ("negative", neg))},
    }
    figures["passes"] = {
        "positive_hold_rate_min": figures["positive_hold_rate"] >= BARS["positive_hold_rate_min"],
        "negative_hold_rate_max": figures["negative_hold_rate"] <= BARS["negative_hold_rate_max"],
        "negatives_crossing_mask_min": figures["negatives_crossing_mask"] >= BARS["negatives_crossing_mask_min"],
        "positives_per_image_min": figures["positives_per_image"] >= BARS["positives_per_image_min"],
    }
    return figures


def opening_widths(root: Path) -> dict[str, np.ndarray]:
    """Opening widths ``w`` (pixels) of the positives and negatives of a Cornell-layout root."""
    dataset = load_cornell(root)
    out = {}
    for kind in ("positives", "negatives"):
        arrays = [getattr(s, kind) for s in dataset if len(getattr(s, kind))]
        out[kind] = opening_widths_px(np.concatenate(arrays)) if arrays else np.empty(0)
    return out


def opening_width_table(roots: Mapping[str, Path]) -> pd.DataFrame:
    """Opening-width distribution (pixels) per source and rectangle kind: ``n``, ``p5``, ``p25``,
    ``median``, ``p75``, ``p95``, ``mean`` (e.g. ``{"rendered": root, "cornell (shared subset)": real}``)."""
    rows = []
    for source, root in roots.items():
        for kind, widths in opening_widths(Path(root)).items():
            stats = np.percentile(widths, [5, 25, 50, 75, 95]) if len(widths) else [math.nan] * 5
            rows.append({"source": source, "kind": kind, "n": int(len(widths)),
                         **dict(zip(["p5", "p25", "median", "p75", "p95"], map(float, stats))),
                         "mean": float(widths.mean()) if len(widths) else math.nan})
    return pd.DataFrame(rows)


def build_figures(root: Path) -> dict:
    """Counts and build times of a rendered root, from its manifest."""
    manifest = read_manifest(root)
    keys = ("objects", "images", "clutter_images", "seconds_per_image_one_core",
            "seconds_per_clutter_image_one_core", "cpu_seconds_per_image", "cpu_seconds_per_clutter_image",
            "cpu_seconds_kept_views", "build_seconds_wall", "workers", "cache_key")
    figures = {key: manifest[key] for key in keys}
    figures["excluded_objects"] = len(manifest["excluded_objects"])
    figures["dropped_views"] = len(manifest["dropped_views"])
    figures["build_seconds_per_image_wall"] = manifest["build_seconds_wall"] / max(
        manifest["images"] + manifest["clutter_images"], 1
    )
    return json.loads(json.dumps(figures, default=float))
