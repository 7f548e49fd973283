"""The noise rule of every Chapter III verdict: "A beats B" judged on per-image paired PSNR differences.

A claim "A beats B" is judged on ``d_i = PSNR_A(i) - PSNR_B(i)`` over the images both were scored on
(same scale, same protocol): it **holds** when ``mean d > MIN_GAIN_DB`` and ``mean d > SE_FACTOR * SE``
(``SE = sample standard deviation / sqrt(n)``), is **contradicted** by the mirror condition, and is
otherwise **not resolved**; fewer than 2 images is "not resolved (1 image)". A method that rests on a
module whose validation PSNR had not stopped improving (:attr:`TrainedModule.convergence`) is "not
testable at this budget": its number says how far that module got, not what the method can do.

:data:`NOISE_RULE` is the rule in words; every verdict table stores it under :data:`NOISE_RULE_KEY`
(:func:`with_rule`) so that a reader of any table finds the rule beside the verdicts.

Example::

    >>> per_image = pd.DataFrame({"scale": 2, "method": ["A"] * 3 + ["B"] * 3, "image": list("xyz") * 2,
    ...                           "psnr_db": [30.2, 31.2, 29.2, 30.0, 31.0, 29.0]})
    >>> paired_verdict("A", "B", per_image).split(":")[0]
    'holds'
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import numpy as np
import pandas as pd

MIN_GAIN_DB = 0.05
"""Smallest mean paired difference (dB) a verdict may rest on."""

SE_FACTOR = 2.0
"""The mean paired difference must also exceed this many standard errors."""

NOISE_RULE = (
    "'A beats B' is judged on the per-image paired differences d_i = PSNR_A(i) - PSNR_B(i) over the same "
    f"images: holds when mean d > {MIN_GAIN_DB} dB and mean d > {SE_FACTOR:g} standard errors (SE = sample sd / "
    f"sqrt(n)); contradicted when mean d < -{MIN_GAIN_DB} dB and mean d < -{SE_FACTOR:g} SE; otherwise not "
    "resolved; fewer than 2 images: not resolved; not testable at this budget when the method rests on a module "
    "whose validation PSNR had not converged"
)
"""The rule in words, stored with every verdict table."""

NOISE_RULE_KEY = "noise rule"
"""Key of :data:`NOISE_RULE` in a table's verdicts and protocol."""

Outcome = Literal["holds", "contradicted", "not resolved"]


@dataclass(frozen=True)
class PairedDifference:
    """Mean of ``d_i = A(i) - B(i)`` (dB) over ``n`` images and its standard error (NaN for ``n < 2``)."""

    mean_db: float
    se_db: float
    n: int

    @property
    def outcome(self) -> Outcome:
        """The noise rule applied to this difference (``n < 2`` is never resolved)."""
        if self.n < 2 or not math.isfinite(self.mean_db) or not math.isfinite(self.se_db):
            return "not resolved"
        if self.mean_db > MIN_GAIN_DB and self.mean_db > SE_FACTOR * self.se_db:
            return "holds"
        if self.mean_db < -MIN_GAIN_DB and self.mean_db < -SE_FACTOR * self.se_db:
            return "contradicted"
        return "not resolved"

    def describe(self, better: str, worse: str) -> str:
        """``"A - B: mean d = +0.123 dB, SE = 0.020 dB, n = 5"``."""
        se = "n/a" if math.isnan(self.se_db) else f"{self.se_db:.3f} dB"
        return f"{better} - {worse}: mean d = {self.mean_db:+.3f} dB, SE = {se}, n = {self.n}"


def paired_difference(a: pd.Series, b: pd.Series) -> PairedDifference:
    """Paired difference of two per-image series (index: image name; values: PSNR in dB).

    Only images present (and finite) in both enter; ``SE = std(d, ddof=1) / sqrt(n)``.
    """
    joined = pd.concat([a.rename("a"), b.rename("b")], axis=1, join="inner").astype(float)
    d = (joined["a"] - joined["b"]).to_numpy()
    d = d[np.isfinite(d)]
    n = int(d.size)
    if n == 0:
        return PairedDifference(math.nan, math.nan, 0)
    se = float(np.std(d, ddof=1) / math.sqrt(n)) if n >= 2 else math.nan
    return PairedDifference(float(np.mean(d)), se, n)


RULE_SHORT = f"rule: > {MIN_GAIN_DB} dB and > {SE_FACTOR:g} SE"


def paired_verdict(
    better: str,
    worse: str,
    per_image: pd.DataFrame,
    *,
    scale: int | None = None,
    value: str = "psnr_db",
    untestable: Mapping[tuple[int, str], str] | None = None,
) -> str:
    """The verdict on "``better`` beats ``worse``" from ``per_image`` rows (``method``, ``image``, ``scale``,
    ``value``), at ``scale`` (or the only scale present when None).

    Returns ``"<outcome>: A - B: mean d = ..., SE = ..., n = ... (rule: ...)"``; outcome ``holds``,
    ``contradicted``, ``not resolved``, ``not resolved (1 image)``, ``not testable at this budget`` (when
    ``untestable`` names ``(scale, A)`` or ``(scale, B)``, with its reason) or ``not run`` (a method has no
    row).
    """
    rows = per_image if scale is None else per_image[per_image["scale"] == scale]
    if scale is None and "scale" in rows.columns and rows["scale"].nunique() > 1:
        raise ValueError(f"paired_verdict: per_image holds scales {sorted(rows['scale'].unique())}: pass scale=")
    methods = set(rows["method"]) if not rows.empty else set()
    if better not in methods or worse not in methods:
        return f"not run: {better} or {worse} missing"

    def series(method: str) -> pd.Series:
        picked = rows[rows["method"] == method]
        return pd.Series(picked[value].to_numpy(), index=picked["image"].to_numpy())

    diff = paired_difference(series(better), series(worse))
    if diff.n == 0:
        return f"not run: no image scored for both {better} and {worse}"
    at = scale if scale is not None else (int(rows["scale"].iloc[0]) if "scale" in rows.columns else None)
    reasons = [r for m in (better, worse) if (r := (untestable or {}).get((at, m)))] if at is not None else []
    detail = f"{diff.describe(better, worse)} ({RULE_SHORT})"
    if reasons:
        return f"not testable at this budget: {'; '.join(reasons)}; {detail}"
    if diff.n < 2:
        return f"not resolved (1 image): {detail}"
    return f"{diff.outcome}: {detail}"


def beats_reference_verdicts(per_image: pd.DataFrame, reference: str, *, label: str = "",
                             untestable: Mapping[tuple[int, str], str] | None = None,
                             methods: Sequence[str] | None = None) -> dict[str, str]:
    """``{"M > reference at xS<label>": verdict}`` for every method M (other than ``reference``) at every
    scale of ``per_image`` where ``reference`` was scored (in first-appearance order); ``methods``
    restricts and orders the methods judged."""
    verdicts = {}
    for scale in dict.fromkeys(per_image["scale"]):
        rows = per_image[per_image["scale"] == scale]
        if reference not in set(rows["method"]):
            continue
        names = [m for m in dict.fromkeys(rows["method"]) if m != reference]
        if methods is not None:
            names = [m for m in methods if m in names]
        for method in names:
            where = f" at x{scale}" if scale != 1 else ""
            verdicts[f"{method} > {reference}{where}{label}"] = paired_verdict(
                method, reference, per_image, scale=int(scale), untestable=untestable)
    return verdicts


def beats_bicubic_verdicts(per_image: pd.DataFrame, *, label: str = "",
                           untestable: Mapping[tuple[int, str], str] | None = None) -> dict[str, str]:
    """Per (method, scale): "M beats Bicubic" by the noise rule (:func:`beats_reference_verdicts`)."""
    return beats_reference_verdicts(per_image, "Bicubic", label=label, untestable=untestable)


def with_rule(verdicts: Mapping[str, str]) -> dict[str, str]:
    """``verdicts`` with :data:`NOISE_RULE` under :data:`NOISE_RULE_KEY` first (as stored with a table)."""
    return {NOISE_RULE_KEY: NOISE_RULE, **verdicts}


class _HasConvergence(Protocol):
    config: Any
    fingerprint: str


class _MethodLike(Protocol):
    name: str
    scale: int
    modules: Sequence[Any]


def convergence_problem(module: _HasConvergence) -> str | None:
    """Why ``module`` makes a verdict untestable (its validation PSNR had not converged), or None.

    A module without a recorded curve (``convergence`` None or absent) is not a problem: there is nothing
    to judge it by, and the modules table says so.
    """
    convergence = getattr(module, "convergence", None)
    if convergence is None or convergence.converged:
        return None
    return (f"{module.config.network} x{module.config.scale} module {module.fingerprint[:12]} had not converged "
            f"(validation PSNR {convergence.final_db:.2f} dB, {convergence.gain_db:+.3f} dB over the last quarter; "
            f"{convergence.rule})")


def untestable_methods(methods: Sequence[_MethodLike]) -> dict[tuple[int, str], str]:
    """``{(scale, method name): reason}`` for the methods resting on a module that had not converged."""
    found = {}
    for method in methods:
        problems = list(dict.fromkeys(p for m in method.modules if (p := convergence_problem(m))))
        if problems:
            found[(method.scale, method.name)] = f"{method.name}: " + "; ".join(problems)
    return found


def convergence_columns(module: Any) -> dict[str, Any]:
    """``converged`` (True / False / NA when no validation curve was recorded),
    ``val_gain_last_quarter_db`` (NaN when none) and ``selected_iteration`` (the validation point whose
    weights the module keeps; NA: its last iteration's) of one module, for the modules tables."""
    convergence = getattr(module, "convergence", None)
    selected = getattr(module, "selected_iteration", None)
    columns = {"converged": pd.NA, "val_gain_last_quarter_db": math.nan}
    if convergence is not None:
        columns = {"converged": bool(convergence.converged), "val_gain_last_quarter_db": float(convergence.gain_db)}
    return {**columns, "selected_iteration": pd.NA if selected is None else int(selected)}
