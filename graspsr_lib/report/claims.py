"""The report's first page: one row per claim of the thesis, computed from the result files.

Each row holds the thesis's number, ours, whether the two are comparable (derived from the data sources
and the budget/protocol comparison of :mod:`graspsr_lib.report.budget`), the verdict and the rule that
gave it. Verdicts come from the files: the claims table of Table 2.1 (``claim_verdict`` column), the
verdict strings the SR notebooks record in their manifests (the verdict word first, then the rule or
effect), and, for the claims whose notebooks record none (calibration, Table 2.2), from a rule applied here
to the notebook's CSV. Editing a result file changes the row.
"""
from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import pandas as pd

from graspsr_lib.report.budget import Comparison, comparability, compare_budget, load_budgets
from graspsr_lib.report.protocols import flatten
from graspsr_lib.report.results import NotebookResults, find_output
from graspsr_lib.report.rules import is_rule_key
from graspsr_lib.report.thesis_numbers import THESIS_TABLES, thesis_table

HOLDS, CONTRADICTED, NOT_RESOLVED, NOT_RUN = "holds", "contradicted", "not resolved", "not run"
#: Verdict words a verdict string may start with, longest first (the rest is the rule or effect).
VERDICT_WORDS: tuple[str, ...] = ("not testable at this budget", "does not hold", "not resolved",
                                  "contradicted", "supported", "holds", "not run")
CLAIM_COLUMNS: tuple[str, ...] = ("thesis ref", "claim", "thesis", "ours", "comparable?", "verdict", "rule")


@dataclass(frozen=True)
class ClaimRow:
    """One claim of the thesis as the report's first page shows it."""

    thesis_ref: str
    claim: str
    thesis: str
    ours: str
    comparable: str
    verdict: str
    rule: str


def split_verdict(text: str) -> tuple[str, str]:
    """``("holds", "EMBSR 29.657 > EDSR 29.649 (+0.008)")`` from ``"holds: EMBSR 29.657 > ..."``.

    The verdict is the first of :data:`VERDICT_WORDS` the string starts with (case-insensitive); without
    one, the text before the first ``":"`` (or the whole string). The rest, stripped of ``": "``, is the
    rule or effect text.
    """
    stripped = text.strip()
    for word in VERDICT_WORDS:
        if stripped.lower().startswith(word):
            return word, stripped[len(word):].lstrip(" :;,-").strip()
    head, sep, rest = stripped.partition(":")
    return (head.strip(), rest.strip()) if sep else (stripped, "")


def _fmt(value: float, digits: int = 1, signed: bool = False) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return f"{value:+.{digits}f}" if signed else f"{value:.{digits}f}"


# ---------------------------------------------------------------- Section 2.2.5: calibration

def calibration_claims(notebook: NotebookResults, comparisons: list[Comparison]) -> list[ClaimRow]:
    """"Error below 1.5 mm with more than 40 samples", from ``calibration_claim.csv``.

    Rule: holds when the fewest samples from which our error (larger of x, y) stays at or below the
    thesis's bound is at most the thesis's count + 1 ("more than 40"); contradicted otherwise.
    """
    table, entry = notebook.table("calibration_claim"), notebook.output("calibration_claim")
    if table is None:
        return []
    rows = table.set_index("quantity")
    try:
        bound = float(rows.loc["max_error_mm", "value_thesis"])
        thesis_count = float(rows.loc["min_samples", "value_thesis"])
        ours_count = float(rows.loc["min_samples", "value_ours"])
        ours_error = float(rows.loc["max_error_mm", "value_ours"])
    except KeyError as exc:
        raise ValueError(f"{notebook.folder / 'calibration_claim.csv'}: lacks row or column {exc}; expected "
                         "rows max_error_mm and min_samples with value_ours and value_thesis") from None
    verdict = HOLDS if not math.isnan(ours_count) and ours_count <= thesis_count + 1 else CONTRADICTED
    ours = (f"at or below {bound:g} mm from {ours_count:.0f} samples" if not math.isnan(ours_count)
            else f"never at or below {bound:g} mm") + f"; {ours_error:.2f} mm at the largest count"
    return [ClaimRow("Section 2.2.5", f"calibration error below {bound:g} mm with more than "
                     f"{thesis_count:.0f} samples", f"below {bound:g} mm from more than {thesis_count:.0f} samples",
                     ours, comparability(entry, comparisons), verdict,
                     f"holds if our error (larger of x, y) stays at or below {bound:g} mm from "
                     f"{thesis_count + 1:.0f} samples on; contradicted otherwise")]


# ---------------------------------------------------------------- Table 2.1: the three claims

_ROW_LABEL = re.compile(r"^(?P<backbone>.+) (?P<size>\d+) (?P<offset>offset|no offset) (?P<data>\S+)$")


def _thesis_accuracy(label: str, column: str) -> float:
    """The thesis's Table 2.1 value of row ``label`` (``"Darknet-19 360 offset RGB"``) in ``column``."""
    match = _ROW_LABEL.match(label)
    if match is None:
        return math.nan
    table = thesis_table("table_2_1")
    rows = table[(table.backbone == match["backbone"]) & (table.input_size == int(match["size"]))
                 & (table.offset == (match["offset"] == "offset")) & (table.data_type == match["data"])]
    return float(rows[column].iloc[0]) if len(rows) == 1 and column in rows else math.nan


def _ours_pair(pair: Any) -> str:
    """Our side of one claim pair: the paired effect and McNemar's p (``grasp.claims.judge_claims``), or,
    for results written before paired outcomes, the mean fold difference and its spread."""
    if hasattr(pair, "effect_points"):
        return (f"{_fmt(pair.effect_points, signed=True)} points on {int(pair.paired_images)} paired images over "
                f"{int(pair.shared_folds)} folds (McNemar p = {pair.p_value:.3g})")
    return (f"{_fmt(pair.mean_difference, signed=True)} ± {_fmt(pair.spread_of_difference)} "
            f"points over {int(pair.shared_folds)} folds")


def table_2_1_claims(notebook: NotebookResults, comparisons: list[Comparison]) -> list[ClaimRow]:
    """One row per claim of ``claims_table_2_1.csv`` (its pairs joined), verdict from ``claim_verdict``."""
    table, entry = notebook.table("claims_table_2_1"), notebook.output("claims_table_2_1")
    if table is None or entry is None:
        return []
    rule = (entry.get("protocol") or {}).get("rule", "as recorded in claims_table_2_1")
    rows = []
    for claim, pairs in table.groupby("claim", sort=False):
        thesis_parts, ours_parts = [], []
        for pair in pairs.itertuples(index=False):
            column = f"{pair.split}_{int(pair.threshold)}"
            thesis_diff = _thesis_accuracy(pair.better, column) - _thesis_accuracy(pair.worse, column)
            versus = f"{pair.better} - {pair.worse}"
            thesis_parts.append(f"{_fmt(thesis_diff, signed=True)} points ({versus})")
            ours_parts.append(_ours_pair(pair))
        first = pairs.iloc[0]
        rows.append(ClaimRow("Table 2.1", f"{claim} ({first.split}-wise, Jaccard {int(first.threshold)}%)",
                             "; ".join(thesis_parts), "; ".join(ours_parts), comparability(entry, comparisons),
                             str(first.claim_verdict), str(rule)))
    return rows


# ---------------------------------------------------------------- Table 2.2: ordering and 90%

def _interval(row: pd.Series) -> str:
    return f"{row.success_pct:.1f}% [{row.ci_low_pct:.1f}, {row.ci_high_pct:.1f}]"


def table_2_2_claims(notebook: NotebookResults, comparisons: list[Comparison]) -> list[ClaimRow]:
    """Ours(360) above the other three methods (Average row), and its 90% success, from ``table_2_2.csv``.

    Rules use the CSV's 95% intervals (``ci_low_pct``, ``ci_high_pct``): the ordering holds when Ours(360)'s
    average is above each other method's with no overlap of intervals, is contradicted when some method is
    above it with no overlap, and is not resolved otherwise; the 90% claim holds when 90% lies in our
    interval and is contradicted when it does not.
    """
    table, entry = notebook.table("table_2_2"), notebook.output("table_2_2")
    if table is None:
        return []
    average = table[(table.object == "average") & table.thesis_method.notna()].set_index("thesis_method")
    if "Ours(360)" not in average.index:
        return []
    ours360, others = average.loc["Ours(360)"], average.drop(index="Ours(360)")
    thesis = thesis_table("table_2_2")
    thesis_avg = thesis[thesis.object == "Average"].set_index("method").success_pct
    below = [m for m, r in others.iterrows() if r.ci_high_pct < ours360.ci_low_pct]
    above = [m for m, r in others.iterrows() if r.ci_low_pct > ours360.ci_high_pct]
    ordering = HOLDS if len(below) == len(others) else CONTRADICTED if above else NOT_RESOLVED
    comparable = comparability(entry, comparisons)
    others_ours = "; ".join(f"{m} {_interval(r)}" for m, r in others.iterrows())
    others_thesis = ", ".join(f"{m} {thesis_avg.get(m, math.nan):.0f}%" for m in others.index)
    claimed = float(THESIS_TABLES["table_2_2"].fact("success_pct_ours_360"))
    level = HOLDS if ours360.ci_low_pct <= claimed <= ours360.ci_high_pct else CONTRADICTED
    return [
        ClaimRow("Table 2.2", "Ours(360) grasps more often than Lenz*, Redmon* and Ours(224) (average of 6 "
                 "objects)", f"Ours(360) {thesis_avg.get('Ours(360)', math.nan):.0f}% vs {others_thesis}",
                 f"Ours(360) {_interval(ours360)} vs {others_ours}", comparable, ordering,
                 "holds if Ours(360)'s 95% interval lies above every other method's; contradicted if one lies "
                 "above it; otherwise not resolved"),
        ClaimRow("Table 2.2", f"Ours(360) succeeds in {claimed:.0f}% of grasps", f"{claimed:.0f}%",
                 _interval(ours360), comparable, level,
                 f"holds if {claimed:.0f}% lies in our 95% interval; contradicted otherwise"),
    ]


# ---------------------------------------------------------------- Tables 3.1-3.5: the SR orderings

_ORDERING = re.compile(r"^(?P<a>.+?) > (?P<b>.+?)(?: at x(?P<scale>\d+))?(?: on (?:the )?(?P<track>[^(]+?))?"
                       r"(?: \((?P<condition>[^)]*)\))?$")


def _psnr(table: pd.DataFrame, method: str, scale: str | None, column: str) -> float:
    rows = table[table.method == method]
    if scale is not None and "scale" in rows:
        rows = rows[rows.scale == int(scale)]
    if "source" in rows:
        rows = rows[rows.source == "ours"] if column == "psnr_db" else rows
    return float(rows[column].iloc[0]) if len(rows) == 1 and column in rows else math.nan


def _registration_name(method: str) -> str:
    """Table 3.2's row name of ``"DnCNN on registered pairs"`` (``"DnCNN (aligned)"``) and of
    ``"DnCNN on misaligned pairs"`` (``"DnCNN"``); other names unchanged."""
    if method.endswith(" on registered pairs"):
        return method.removesuffix(" on registered pairs") + " (aligned)"
    return method.removesuffix(" on misaligned pairs")


def _ordering_numbers(table: pd.DataFrame | None, claim: str) -> tuple[float, float]:
    """(ours, thesis) PSNR difference A - B of an ordering claim ``"A > B at xN (...)"``; NaN when the
    claim is not an ordering or the CSV lacks the cells."""
    match = _ORDERING.match(claim)
    if table is None or match is None:
        return math.nan, math.nan
    a, b, scale = match["a"], match["b"], match["scale"]
    if match["track"] and "pairs" in match["track"]:  # "X on registered pairs > X on misaligned pairs"
        b = f"{b} on {match['track']}"
    if match["condition"] and "registered" in match["condition"]:  # "A > B (registered pairs)"
        a, b = f"{a} on registered pairs", f"{b} on registered pairs"
    a, b = _registration_name(a), _registration_name(b)
    ours_col = "psnr_db_ours" if "psnr_db_ours" in table else "psnr_db"
    ours = _psnr(table, a, scale, ours_col) - _psnr(table, b, scale, ours_col)
    thesis = (_psnr(table, a, scale, "psnr_db_thesis") - _psnr(table, b, scale, "psnr_db_thesis")
              if "psnr_db_thesis" in table else math.nan)
    return ours, thesis


def _ranking_text(thesis_name: str) -> str:
    """``"Ours 25.331 dB, rank 9 of 24"`` from a transcribed NTIRE table (empty when it has no Ours row)."""
    table = thesis_table(thesis_name)
    ours = table[table.method == "Ours"]
    if ours.empty:
        return ""
    teams = THESIS_TABLES[thesis_name].facts.get("n_teams")
    of = f" of {teams.value:.0f} teams" if teams else ""
    return f"NTIRE 2018: Ours {ours.psnr_db.iloc[0]:.3f} dB, rank {int(ours['rank'].iloc[0])}{of}"


_NTIRE_TABLES = {"Table 3.3": "table_3_3", "Table 3.4": "table_3_4", "Table 3.5": "table_3_5"}


#: The paired-difference evidence the SR verdicts record after the verdict word:
#: ``"A - B: mean d = +0.200 dB, SE = 0.010 dB, n = 5 (rule: > 0.05 dB and > 2 SE)"``.
_PAIRED = re.compile(r"(?:(?P<pair>[^;:]+? - [^;:]+?): )?mean d = (?P<d>[+-]?\d+(?:\.\d+)?|nan) dB, "
                     r"SE = (?P<se>\d+(?:\.\d+)?|nan) dB, n = (?P<n>\d+)(?: \(rule: [^)]*\))?")


def paired_evidence(text: str) -> tuple[str, str]:
    """``("+0.200 dB (SE 0.010, n = 5)", what else the text says)`` from a verdict's rule-or-effect text;
    ``("", text)`` when it holds no paired evidence. The rule's thresholds are dropped (the rule is
    stated once, in the report's rules)."""
    match = _PAIRED.search(text)
    if match is None:
        return "", text
    short = f"{match['d']} dB (SE {match['se']}, n = {match['n']})"
    rest = (text[:match.start()] + text[match.end():]).strip(" ;")
    return short, re.sub(r"\s*;\s*;\s*", "; ", rest)


#: The reason a verdict is not testable, as the SR verdicts word it: ``"EDSR: edsr x2 module 0b7c76c4fa02 had
#: not converged (validation PSNR 32.31 dB, +0.057 dB over the last quarter; <rule>)"``.
_NOT_CONVERGED = re.compile(r"(?P<method>[^;:]+): (?P<net>\w+) x(?P<scale>\d+) module (?P<fp>[0-9a-f]+) had not "
                            r"converged \(validation PSNR (?P<v>[\d.]+) dB, (?P<gain>[+-][\d.]+) dB over the last "
                            r"quarter; (?P<rule>[^()]*(?:\([^()]*\)[^()]*)*)\)")


def compact_reason(text: str, described: set[str] | None = None) -> str:
    """``text`` with each not-converged reason shortened: ``"EDSR: edsr x2 0b7c76c4 not converged
    (+0.057 dB in the last quarter, <rule>)"``. With ``described`` (the module fingerprints already stated in
    the same table, updated here), a module stated before reads ``"... not converged (as above)"``."""
    def short(m: re.Match) -> str:
        head = f"{m['method'].strip()}: {m['net']} x{m['scale']} {m['fp'][:8]} not converged"
        if described is not None:
            if m["fp"] in described:
                return f"{head} (as above)"
            described.add(m["fp"])
        return f"{head} ({m['gain']} dB in the last quarter, {m['rule']})"

    return _NOT_CONVERGED.sub(short, text)


def compact_evidence(text: str) -> str:
    """``text`` with each paired evidence shortened in place: ``"A - B: d = +0.200 dB (SE 0.010, n = 5)"``."""
    return _PAIRED.sub(lambda m: (f"{m['pair']}: " if m["pair"] else "")
                       + f"d = {m['d']} dB (SE {m['se']}, n = {m['n']})", text)


def _rule_texts(entry: dict[str, Any]) -> list[str]:
    """The rule texts of an output's protocol (items whose key names a rule), in order."""
    return [str(v) for k, v in flatten(entry.get("protocol") or {}).items() if is_rule_key(k) and v]


def sr_claims(notebook: NotebookResults, comparisons: list[Comparison], thesis_ref: str,
              described: set[str] | None = None) -> list[ClaimRow]:
    """One row per verdict recorded by the outputs of ``notebook`` with ``thesis_ref`` (Tables 3.1-3.5):
    *ours* is the paired evidence (mean difference, its SE and the image count) where the verdict holds
    one, else the difference of our means; *rule* is the output's rule, then whatever else the verdict
    says (a module that had not converged; stated in full once per ``described``, see
    :func:`compact_reason`)."""
    rows = []
    for entry in notebook.outputs_for(thesis_ref):
        table = notebook.table(entry["name"])
        rules = _rule_texts(entry)
        for claim, text in (entry.get("verdicts") or {}).items():
            if is_rule_key(claim):  # the rule stored beside the verdicts (stated once in ## Rules)
                continue
            verdict, rest = split_verdict(str(text))
            evidence, reason = paired_evidence(rest)
            ours, thesis = _ordering_numbers(table, claim)
            thesis_text = (f"{_fmt(thesis, 3, signed=True)} dB" if not math.isnan(thesis)
                           else _ranking_text(_NTIRE_TABLES[thesis_ref]) if thesis_ref in _NTIRE_TABLES else "-")
            ours_text = evidence or (f"{_fmt(ours, 3, signed=True)} dB" if not math.isnan(ours) else reason or "-")
            rule = "; ".join(part for part in (*rules, compact_reason(reason, described)) if part)
            rows.append(ClaimRow(thesis_ref, claim, thesis_text, ours_text, comparability(entry, comparisons),
                                 verdict, rule or "as recorded by the notebook"))
    return rows


# ---------------------------------------------------------------- the table

#: (thesis ref, output name that carries the claim, builder), in thesis order.
_BUILDERS: tuple[tuple[str, str, Callable[..., list[ClaimRow]]], ...] = (
    ("Section 2.2.5", "calibration_claim", calibration_claims),
    ("Section 2.4.1", "claims_table_2_1", table_2_1_claims),
    ("Table 2.2", "table_2_2", table_2_2_claims),
)
SR_REFS: tuple[str, ...] = ("Table 3.1", "Table 3.2", "Table 3.3", "Table 3.4", "Table 3.5")
#: Outputs whose verdicts or numbers the claims table shows (besides the outputs of :data:`SR_REFS`).
CLAIM_OUTPUTS: tuple[str, ...] = tuple(output for _, output, _ in _BUILDERS)


def claim_rows(results: dict[str, NotebookResults]) -> list[ClaimRow]:
    """Every claim row of the published ``results`` (see :func:`graspsr_lib.report.results.load_profile`)."""
    budgets = load_budgets()
    rows: list[ClaimRow] = []
    for _, output, build in _BUILDERS:
        found = find_output(results, output)
        if found is not None:
            notebook = found[0]
            rows += build(notebook, compare_budget(notebook, budgets.get(notebook.notebook, [])))
    described: set[str] = set()  # modules whose non-convergence a row above states in full
    for ref in SR_REFS:
        for notebook in results.values():
            if notebook.outputs_for(ref):
                rows += sr_claims(notebook, compare_budget(notebook, budgets.get(notebook.notebook, [])), ref,
                                  described)
    return rows


def claims_frame(results: dict[str, NotebookResults]) -> pd.DataFrame:
    """:func:`claim_rows` as a frame with columns :data:`CLAIM_COLUMNS`."""
    rows = claim_rows(results)
    return pd.DataFrame([[r.thesis_ref, r.claim, r.thesis, r.ours, r.comparable, r.verdict, r.rule] for r in rows],
                        columns=list(CLAIM_COLUMNS))
