"""The declared protocols of the robot trials (notebook 06) and the tables that compare them.

**Primary** (the thesis's, Section 2.3.2): the method's top-1 grasp is executed; the detector sees the
360x360 crop at the camera's own scale (no rescaling); pixels outside the learned workspace are masked
(:mod:`graspsr_lib.robot.detector_view`), so that the arm is never in the input.
**Variant** (at most one, declared before the run): ``matched_scale``, the same with the crop resampled to
the rendered training data's mm/px (:data:`~graspsr_lib.robot.detector_view.TRAINING_MM_PER_PX`) and padded
with the mask's fill.

The ordering the thesis reports in Table 2.2 is ``Ours(360) >= Ours(224) > MultiGrasp, Lenz``;
:func:`protocol_summary` reports whether the measured rates follow it, computed, never typed.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd

from graspsr_lib.robot.detector_view import DEFAULT_MARGIN_MM, TRAINING_MM_PER_PX, DetectorView

VARIANTS: tuple[str, ...] = ("none", "matched_scale")
PRIMARY_NAME = "primary"
ORDER_METHODS: tuple[str, ...] = ("Ours(360)", "Ours(224)", "MultiGrasp (ours)", "Lenz (ours)")


@dataclass(frozen=True)
class TrialProtocol:
    """A named protocol: what the detector is shown (``view``), always the top-1 grasp executed."""

    name: str
    description: str
    view: DetectorView
    primary: bool

    def as_dict(self) -> dict:
        """JSON-ready record."""
        return {"name": self.name, "description": self.description, "primary": self.primary,
                "view": asdict(self.view), "executed": "top-1 grasp"}


def declared_protocols(variant: str = "matched_scale", *, variant_mm_per_px: float = 0.0,
                       margin_mm: float = DEFAULT_MARGIN_MM) -> list[TrialProtocol]:
    """The primary protocol and at most one ``variant`` (:data:`VARIANTS`); ``variant_mm_per_px`` 0 means
    the training data's scale."""
    if variant not in VARIANTS:
        raise ValueError(f"variant {variant!r}: expected one of {VARIANTS}")
    if variant_mm_per_px < 0:
        raise ValueError(f"variant_mm_per_px = {variant_mm_per_px}; expected >= 0 (0: the training data's)")
    protocols = [TrialProtocol(PRIMARY_NAME, "the thesis's: top-1 grasp, the camera's own scale (no rescaling), "
                               f"robot masked out (learned workspace + {margin_mm:g} mm)",
                               DetectorView(None, margin_mm), True)]
    if variant == "matched_scale":
        scale = variant_mm_per_px or TRAINING_MM_PER_PX
        protocols.append(TrialProtocol("matched_scale", f"top-1 grasp, input resampled to {scale:.2f} mm/px (the "
                                       "rendered training data's) and padded with the mask's fill, robot masked out",
                                       DetectorView(scale, margin_mm), False))
    return protocols


def protocol_table(protocols: list[TrialProtocol]) -> pd.DataFrame:
    """One row per protocol: name, primary, description, scale and margin."""
    return pd.DataFrame([{"protocol": p.name, "primary": p.primary, "description": p.description,
                          "executed": "top-1 grasp",
                          "input_mm_per_px": "camera's own" if p.view.mm_per_px is None else round(p.view.mm_per_px, 3),
                          "margin_mm": p.view.margin_mm, "masked_outside_workspace": p.view.mask_outside_workspace}
                         for p in protocols])


def label_trials(runs: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """The trials of every protocol in one table with a leading ``protocol`` column."""
    return pd.concat([rows.assign(protocol=name)[["protocol", *rows.columns]] for name, rows in runs.items()],
                     ignore_index=True)


def trial_timing(runs: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """Per protocol and method: trials, total and mean wall seconds (``seconds`` column of the trials)."""
    rows = []
    for name, trials in runs.items():
        for method, group in trials.groupby("method", sort=False):
            rows.append({"protocol": name, "method": method, "trials": len(group),
                         "seconds": float(group["seconds"].sum()), "seconds_per_trial": float(group["seconds"].mean())})
    return pd.DataFrame(rows)


def check_no_arm_in_inputs(trials: pd.DataFrame) -> None:
    """``RuntimeError`` when any trial's detector input shows arm pixels (the mask failed)."""
    bad = trials[trials["input_arm_px"] > 0]
    if len(bad):
        raise RuntimeError(f"{len(bad)} trial(s) showed the arm to the detector (e.g. {bad.iloc[0].to_dict()}); "
                           "the mask outside the learned workspace does not cover it")


def arm_audit(trials: pd.DataFrame) -> pd.DataFrame:
    """Per protocol and method: trials, arm pixels in all inputs, top-1 grasps on the arm."""
    grouped = trials.groupby(["protocol", "method"], sort=False)
    return grouped.agg(trials=("success", "size"), input_arm_px=("input_arm_px", "sum"),
                       grasps_on_arm=("grasp_on_arm", "sum")).reset_index()


def table_with_thesis(table: pd.DataFrame, thesis_22: pd.DataFrame, thesis_names: Mapping[str, str]) -> pd.DataFrame:
    """A :func:`~graspsr_lib.robot.trials.success_table` with ``thesis_method`` and ``thesis_success_pct``
    (the thesis's Table 2.2; objects spelled with underscores, ``Average`` as ``average``)."""
    thesis = thesis_22.assign(object=thesis_22["object"].str.replace(" ", "_").replace({"Average": "average"}))
    named = table.assign(thesis_method=table["method"].map(thesis_names))
    return named.merge(thesis.rename(columns={"method": "thesis_method", "success_pct": "thesis_success_pct"}),
                       on=["object", "thesis_method"], how="left")


def protocol_summary(tables: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """Per protocol and method, the ``average`` row (successes, n, success %, Wilson interval), plus per
    protocol ``ordering_holds`` (measured rates follow Ours(360) >= Ours(224) > MultiGrasp, Lenz) and
    ``ordering_beyond_intervals`` (Ours(224)'s lower bound above both baselines' upper bounds)."""
    rows = []
    for name, table in tables.items():
        average = table[table["object"] == "average"].set_index("method")
        present = [m for m in ORDER_METHODS if m in average.index]
        holds = separated = np.nan
        if len(present) == len(ORDER_METHODS):
            pct, low, high = average["success_pct"], average["ci_low_pct"], average["ci_high_pct"]
            baselines = ORDER_METHODS[2:]
            holds = bool(pct["Ours(360)"] >= pct["Ours(224)"] > max(pct[b] for b in baselines))
            separated = bool(low["Ours(224)"] > max(high[b] for b in baselines))
        for method, row in average.iterrows():
            rows.append({"protocol": name, "method": method, "successes": int(row["successes"]), "n": int(row["n"]),
                         "success_pct": row["success_pct"], "ci_low_pct": row["ci_low_pct"],
                         "ci_high_pct": row["ci_high_pct"], "thesis_success_pct": row.get("thesis_success_pct"),
                         "ordering_holds": holds, "ordering_beyond_intervals": separated})
    return pd.DataFrame(rows)


def ordering_sentence(summary: pd.DataFrame) -> str:
    """One line per protocol saying whether the thesis's ordering holds in the measured rates."""
    lines = []
    for name, rows in summary.groupby("protocol", sort=False):
        holds, separated = rows["ordering_holds"].iloc[0], rows["ordering_beyond_intervals"].iloc[0]
        rates = ", ".join(f"{m} {r:.0f}%" for m, r in zip(rows["method"], rows["success_pct"]))
        if pd.isna(holds):
            verdict = "not all four methods ran"
        elif holds:
            verdict = "the thesis's ordering Ours(360) >= Ours(224) > MultiGrasp, Lenz holds" + (
                " beyond the Wilson intervals" if separated else " in the rates (the Wilson intervals overlap)")
        else:
            verdict = "the thesis's ordering Ours(360) >= Ours(224) > MultiGrasp, Lenz does not hold"
        lines.append(f"{name}: {verdict} ({rates})")
    return "\n".join(lines)


def physics_frame(table: pd.DataFrame, floor_method: str, ceiling_method: str, thesis_22: pd.DataFrame, *,
                  limit_pct: float = 20.0) -> pd.DataFrame:
    """The floor (random grasp on the mask) and ceiling (oracle) averages with their Wilson intervals, the
    thesis's weakest method, and a computed verdict: too forgiving when the floor exceeds ``limit_pct``."""
    average = table[table["object"] == "average"].set_index("method")
    floor, ceiling = average.loc[floor_method], average.loc[ceiling_method]
    forgiving = bool(floor["success_pct"] > limit_pct)
    verdict = (f"too forgiving: the random floor ({floor['success_pct']:.0f}%) rises above {limit_pct:g}%, so the "
               "scene rewards grasps that are not aimed" if forgiving else
               f"not too forgiving: the random floor ({floor['success_pct']:.0f}%) stays at or below {limit_pct:g}%")
    thesis_average = thesis_22[thesis_22["object"].str.lower() == "average"]["success_pct"]
    return pd.DataFrame([{"floor_random_on_mask_pct": floor["success_pct"], "floor_ci_low_pct": floor["ci_low_pct"],
                          "floor_ci_high_pct": floor["ci_high_pct"], "ceiling_oracle_pct": ceiling["success_pct"],
                          "ceiling_ci_low_pct": ceiling["ci_low_pct"], "ceiling_ci_high_pct": ceiling["ci_high_pct"],
                          "floor_limit_pct": limit_pct, "too_forgiving": forgiving,
                          "lowest_thesis_method_pct": float(thesis_average.min()), "verdict": verdict}])


def clutter_by_method(clutter: pd.DataFrame) -> pd.DataFrame:
    """Per method over its heaps (a :func:`~graspsr_lib.robot.clutter_trials.clutter_summary`): heaps,
    objects, picks, attempts, heaps cleared, picks per heap (mean), and each failure cause summed."""
    causes = [c for c in clutter.columns if c.startswith(("failures_", "failed_"))]
    grouped = clutter.groupby("method", sort=False)
    out = grouped.agg(heaps=("seed", "size"), objects=("n_objects", "sum"), picked=("picked", "sum"),
                      attempts=("attempts", "sum"), cleared=("cleared", "sum"),
                      picks_per_heap=("picked", "mean"), **{c: (c, "sum") for c in causes})
    out["picked_pct"] = 100.0 * out["picked"] / out["objects"]
    return out.reset_index()
