"""Chapter III tables: ours beside the thesis's, training budgets, modules and inputs.

* :func:`table_3_1` / :func:`table_3_2`: our mean PSNR beside the thesis's (``psnr_db_ours``,
  ``psnr_db_thesis``); Table 3.2 also carries the reference rows "Registered input (no restoration)" and
  "Unregistered input (no restoration)" (the thesis has none).
* :func:`ntire_table` (Tables 3.3-3.5): the thesis's values (DIV2K test set, NTIRE 2018) and ours (named
  images) in separate columns, never one mixed column; the thesis's team entry "Ours" is EMBSR.
* :func:`registration_gain_table`: what registering the track-2 inputs gains, ours beside the thesis's.
* :func:`budget_table`, :func:`module_table` (with the convergence columns), :func:`runtime_table`,
  :func:`degradation_table`.
"""
from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from graspsr_lib.report.compare import beside_thesis
from graspsr_lib.report.thesis_numbers import thesis_table
from graspsr_lib.sr.embsr import DegradedSet
from graspsr_lib.sr.networks import count_parameters
from graspsr_lib.sr.training import TrainedModule
from graspsr_lib.sr.verdicts import convergence_columns, paired_difference

COUNT_COLUMNS = ("networks", "parameters", "training_iterations", "batch_size", "patch_px")

REGISTERED_INPUT = "Registered input (no restoration)"
UNREGISTERED_INPUT = "Unregistered input (no restoration)"
"""Table 3.2's reference rows: the degraded x4 input scored as is, registered to the target or not."""

THESIS_TEAM_ENTRY = "Ours"
"""The thesis's name of its own (EMBSR) entry in Tables 3.3-3.5."""

NTIRE_THESIS_DATA = "DIV2K test set (100 images, ground truth not public), NTIRE 2018 challenge"


def table_3_1(ours: pd.DataFrame) -> pd.DataFrame:
    """Our mean PSNR per (scale, method) beside the thesis's Table 3.1.

    The thesis's "EDSR" column is put beside our EDSR+ (self-ensembled EDSR): it is likely EDSR+
    (``docs/protocols.md``); our single-pass EDSR and EDSR-PP rows have no thesis value.
    """
    thesis = thesis_table("table_3_1")
    thesis["method"] = thesis["method"].replace({"EDSR": "EDSR+"})
    thesis["scale"] = thesis["scale"].astype("int64")
    table = beside_thesis(ours.astype({"scale": "int64"}), thesis, keys=["scale", "method"],
                          value_columns=["psnr_db"])
    extra = ours.set_index(["scale", "method"])[[c for c in ("ssim", "images") if c in ours.columns]]
    return table.join(extra, on=["scale", "method"]).sort_values("scale", kind="stable").reset_index(drop=True)


def table_3_2(ours: pd.DataFrame) -> pd.DataFrame:
    """Our mean PSNR per method (the four denoisers and the reference rows) beside the thesis's Table 3.2."""
    thesis = thesis_table("table_3_2")[["method", "psnr_db"]]
    table = beside_thesis(ours, thesis, keys=["method"], value_columns=["psnr_db"])
    return table.join(ours.set_index("method")[["ssim", "images"]], on="method")


REGISTRATION_COMPARISONS: tuple[tuple[str, str, str, str | None], ...] = (
    ("DnCNN (aligned)", "DnCNN", "training pairs", "DnCNN"),
    ("DnResNet (aligned)", "DnResNet", "training pairs", "DnResNet"),
    ("DnCNN (aligned)", "DnCNN (unregistered input)", "training pairs and evaluation input", "DnCNN"),
    ("DnResNet (aligned)", "DnResNet (unregistered input)", "training pairs and evaluation input", "DnResNet"),
    (REGISTERED_INPUT, UNREGISTERED_INPUT, "evaluation input (no restoration)", None),
)
"""``(better, worse, what registration changes, thesis's misaligned row)`` of :func:`registration_gain_table`."""


def registration_gain_table(per_image: pd.DataFrame) -> pd.DataFrame:
    """What registration gains in Table 3.2: per comparison of :data:`REGISTRATION_COMPARISONS` present in
    ``per_image`` (``method``, ``image``, ``psnr_db``), our mean paired difference with its standard error
    and image count, beside the thesis's difference of its means (``aligned`` minus misaligned; the thesis
    does not say whether its misaligned networks were scored on registered or unregistered inputs, so its
    value stands beside both of ours)."""
    thesis = thesis_table("table_3_2").set_index("method")["psnr_db"]
    values = {m: pd.Series(g["psnr_db"].to_numpy(), index=g["image"].to_numpy())
              for m, g in per_image.groupby("method", sort=False)}
    rows = []
    for better, worse, changes, thesis_worse in REGISTRATION_COMPARISONS:
        if better not in values or worse not in values:
            continue
        diff = paired_difference(values[better], values[worse])
        thesis_gain = float(thesis[better] - thesis[thesis_worse]) if thesis_worse else math.nan
        rows.append({"comparison": f"{better} - {worse}", "registered": changes, "gain_db_ours": diff.mean_db,
                     "se_db_ours": diff.se_db, "images": diff.n, "gain_db_thesis": thesis_gain})
    return pd.DataFrame(rows).astype({"images": "Int64"}) if rows else pd.DataFrame()


def ntire_table(thesis_name: str, ours: pd.DataFrame, *, ours_data: str) -> pd.DataFrame:
    """Table 3.3, 3.4 or 3.5: one row per method, the thesis's values and ours in separate columns.

    ``thesis_*``: as reported (NTIRE 2018, DIV2K test set; ``thesis_runtime_s`` is the challenge's, Table 3.3
    only); its team entry "Ours" is our EMBSR row. ``ours_*``: the mean of ``ours`` (columns ``method``,
    ``psnr_db``, ``ssim``, ``runtime_s``, ``images`` and, for tracks 2/3, ``psnr_unregistered_db``) on
    ``ours_data`` (which images, how many); our runtime is seconds per image on this machine. The thesis's
    rows come first in its order, then ours that it has not.
    """
    thesis = thesis_table(thesis_name).copy()
    thesis["method"] = thesis["method"].replace({THESIS_TEAM_ENTRY: "EMBSR"})
    thesis_cols = [c for c in ("rank", "psnr_db", "ssim", "runtime_s") if c in thesis.columns]
    thesis = thesis[["method", *thesis_cols]].rename(columns={c: f"thesis_{c}" for c in thesis_cols})
    ours_cols = [c for c in ("psnr_db", "ssim", "psnr_unregistered_db", "runtime_s", "images") if c in ours.columns]
    mine = ours[["method", *ours_cols]].rename(columns={c: f"ours_{c}" for c in ours_cols})
    table = thesis.merge(mine, on="method", how="outer", sort=False)
    order = list(thesis["method"]) + [m for m in mine["method"] if m not in set(thesis["method"])]
    table = table.set_index("method").loc[order].reset_index()
    table["thesis_data"] = np.where(table["method"].isin(set(thesis["method"])), NTIRE_THESIS_DATA, "")
    table["ours_data"] = np.where(table["method"].isin(set(mine["method"])), ours_data, "")
    return table.astype({c: "Int64" for c in ("thesis_rank", "ours_images") if c in table.columns})


def training_cost(modules: Sequence[TrainedModule], known: Mapping[str, TrainedModule]) -> tuple[int, float]:
    """``(iterations, seconds)`` of training ``modules`` and their ancestors in ``known`` (by fingerprint),
    each counted once: a recycled module's cost includes its parent's."""
    seen: dict[str, TrainedModule] = {}
    stack = list(modules)
    while stack:
        module = stack.pop()
        if module.fingerprint in seen:
            continue
        seen[module.fingerprint] = module
        if module.parent_fingerprint and module.parent_fingerprint in known:
            stack.append(known[module.parent_fingerprint])
    return sum(m.iterations_done for m in seen.values()), sum(m.wall_time_s for m in seen.values())


def budget_table(methods: Sequence[Any], known: Mapping[str, TrainedModule]) -> pd.DataFrame:
    """Parameters, training iterations and seconds of each learned method (``SRMethod``; ancestors included)."""
    rows = []
    for method in methods:
        if not method.modules:
            continue
        iterations, seconds = training_cost(method.modules, known)
        config = method.modules[0].config
        rows.append({"scale": method.scale, "method": method.name, "networks": len(method.modules),
                     "parameters": method.parameters, "training_iterations": iterations,
                     "training_s": seconds, "batch_size": config.batch_size, "patch_px": config.patch,
                     "self_ensemble": method.self_ensemble})
    return pd.DataFrame(rows).astype({c: "Int64" for c in COUNT_COLUMNS if rows})


def recycling_count(modules: pd.DataFrame) -> str:
    """``"<n> long, <m> recycled"``: the EMBSR modules of a :func:`module_table` (every row but the
    ``baseline`` roles) without and with a parent (a recycled module is fine-tuned from its parent)."""
    embsr = modules[modules["role"] != "baseline"]
    recycled = int((embsr["parent"].fillna("") != "").sum())
    return f"{len(embsr) - recycled} long, {recycled} recycled"


def module_table(modules: Mapping[str, TrainedModule], cached_before: set[str], roles: Mapping[str, str]
                 ) -> pd.DataFrame:
    """One row per named module: network, size, training, convergence (``converged``: NA when no validation
    curve was recorded; ``val_gain_last_quarter_db``), fingerprint and whether this run trained it."""
    rows = []
    for name, module in modules.items():
        config = module.config
        rows.append({"module": name, "role": roles.get(name, ""), "network": config.network,
                     "network_kwargs": json.dumps(dict(config.network_kwargs), sort_keys=True), "scale": config.scale,
                     "parameters": count_parameters(module.model), "iterations": module.iterations_done,
                     "final_loss": module.history[-1] if module.history else math.nan,
                     **convergence_columns(module),
                     "training_s": module.wall_time_s, "fingerprint": module.fingerprint[:12],
                     "parent": (module.parent_fingerprint or "")[:12],
                     "origin": "cache" if module.fingerprint in cached_before else "trained in this run"})
    table = pd.DataFrame(rows)
    return table.astype({"converged": "boolean"}) if rows else table


def runtime_table(means: pd.DataFrame, budget: pd.DataFrame) -> pd.DataFrame:
    """Runtime per image and per output megapixel beside each method's parameters and training budget."""
    runtime = means[["scale", "method", "runtime_s", "ms_per_output_mpx", "images"]]
    table = runtime.merge(budget, on=["scale", "method"], how="left")
    return table.astype({c: "Int64" for c in COUNT_COLUMNS if c in table.columns})


def degradation_table(degraded: DegradedSet) -> pd.DataFrame:
    """One row per image of a track: the generator's parameters (synthetic) or the input file (real)."""
    if degraded.kind == "real":
        return pd.DataFrame([{"track": degraded.track, "image": n, "kind": "real", "file": str(p)}
                             for n, p in degraded.files.items()])
    return pd.DataFrame([{"image": n, "kind": "synthetic", **p.as_dict()} for n, p in degraded.params.items()])
