"""The first page of the report: the claims table, then the budget table with its warnings.

Markdown text from the published results (:func:`graspsr_lib.report.results.load_profile`); every cell is
read or derived from the result files (see :mod:`graspsr_lib.report.claims` and
:mod:`graspsr_lib.report.budget`).
"""
from __future__ import annotations

import re
from collections import Counter

import pandas as pd

from graspsr_lib.report.budget import (code_state, compare_budget, data_differences, describe_device,
                                       format_wall_time, load_budgets)
from graspsr_lib.report.claims import claims_frame
from graspsr_lib.report.readable import markdown
from graspsr_lib.report.results import NotebookResults, dotted

CLAIMS_ANCHOR = "claims"
BUDGET_ANCHOR = "budgets"
#: Changed files listed per stale notebook before "and N more".
MAX_REASONS = 3


_AT_SCALE = re.compile(r"^(?P<head>.*?) at x(?P<scale>\d+)(?P<tail>.*)$")


def _joined(values: list[str], scales: list[str]) -> str:
    """One cell for rows of several scales: the value once when all agree, else ``x2: a; x4: b``."""
    if len(set(values)) == 1:
        return values[0]
    return "; ".join(f"x{s}: {v}" for s, v in zip(scales, values))


def _union(values: list[str]) -> str:
    """The ``"; "``-separated parts of ``values``, each once, in order."""
    parts = [p for v in values for p in v.split("; ") if p]
    return "; ".join(dict.fromkeys(parts))


def collapse_scales(frame: pd.DataFrame) -> pd.DataFrame:
    """Claims that differ only in their scale (``"A > B at x2"``, ``"... at x4"``) as one row
    ``"A > B at x2 / x4"``: thesis, ours and verdict per scale where they differ, the rule's parts once."""
    groups: dict[tuple[str, ...], list[tuple[str, pd.Series]]] = {}
    order: list[tuple[str, ...]] = []
    for _, row in frame.iterrows():
        match = _AT_SCALE.match(str(row["claim"]))
        key = ((row["thesis ref"], match["head"], match["tail"], row["comparable?"]) if match
               else ("", str(len(order)), "", ""))
        if key not in groups:
            groups[key] = []
            order.append(key)
        groups[key].append((match["scale"] if match else "", row))
    rows = []
    for key in order:
        members = groups[key]
        if len(members) == 1:
            rows.append(members[0][1].to_dict())
            continue
        scales = [s for s, _ in members]
        first = members[0][1]
        rows.append({"thesis ref": first["thesis ref"],
                     "claim": f"{key[1]} at {' / '.join('x' + s for s in scales)}{key[2]}",
                     "thesis": _joined([str(r["thesis"]) for _, r in members], scales),
                     "ours": _joined([str(r["ours"]) for _, r in members], scales),
                     "comparable?": first["comparable?"],
                     "verdict": _joined([str(r["verdict"]) for _, r in members], scales),
                     "rule": _union([str(r["rule"]) for _, r in members])})
    return pd.DataFrame(rows, columns=list(frame.columns))


def claims_section(results: dict[str, NotebookResults]) -> list[str]:
    """``## Claims of the thesis``: a count of the verdicts, then the claims, those that differ only in
    their scale on one row (:func:`collapse_scales`)."""
    frame = claims_frame(results)
    lines = [f'<a id="{CLAIMS_ANCHOR}"></a>', "", "## Claims of the thesis", ""]
    if frame.empty:
        return lines + ["No notebook with a claim of the thesis has published results for this profile.", ""]
    counts = Counter(frame.verdict)
    shown = collapse_scales(frame)
    for column in ("thesis ref", "comparable?", "rule"):  # a value repeated from the row above is said once
        shown[column] = [v if i == 0 or v != shown[column].iloc[i - 1] else "as above"
                         for i, v in enumerate(shown[column])]
    lines += ["Computed from the result files. *comparable?*: same data, protocol and budget as the thesis, or "
              "what differs (details below). A verdict says whether our numbers bear the claim out by its rule, "
              "not whether they match the thesis's.",
              "", "Verdicts: " + ", ".join(f"{word} {n}" for word, n in counts.most_common()) + ".", "",
              markdown(shown, notes=False), ""]
    return lines


def budget_frame(results: dict[str, NotebookResults]) -> pd.DataFrame:
    """Per notebook: ours / thesis budget and protocol items, wall time, device, commit, code state."""
    budgets = load_budgets()
    rows = []
    for notebook in results.values():
        comparisons = compare_budget(notebook, budgets.get(notebook.notebook, []))
        items = "; ".join(c.text() + ("" if c.same else " (differs)") for c in comparisons) or \
            "the thesis states no budget for this experiment"
        state = code_state(notebook)
        code = {True: "today's", False: "older (see below)", None: "unknown (see below)"}[state.current]
        commit = dotted(notebook.run, "git.commit")
        commit_text = (commit[:7] + (" (dirty)" if dotted(notebook.run, "git.dirty") else "")) if commit else "-"
        wall = notebook.run.get("wall_time_s", notebook.manifest.get("wall_time_s"))
        sources = sorted({s for o in notebook.manifest.get("outputs", []) if o.get("thesis_ref")
                          for s in data_differences(o)})
        thesis_outputs = [o for o in notebook.manifest.get("outputs", []) if o.get("thesis_ref")]
        data = ("not the thesis's: " + ", ".join(sources) if sources
                else "real" if thesis_outputs else "-")
        rows.append([notebook.notebook, data, items, format_wall_time(wall), describe_device(notebook),
                     commit_text, f"{code}, by {state.basis}"])
    return pd.DataFrame(rows, columns=["notebook", "data", "ours / thesis", "wall time", "device", "commit",
                                       "code"])


def code_warnings(results: dict[str, NotebookResults]) -> list[str]:
    """One warning line per notebook whose results are not from today's code (or cannot be told)."""
    lines = []
    for notebook in results.values():
        state = code_state(notebook)
        if state.current:
            continue
        reasons = [r.removeprefix("graspsr_lib/").removesuffix(" changed") for r in state.reasons[:MAX_REASONS]]
        if len(state.reasons) > MAX_REASONS:
            reasons.append(f"{len(state.reasons) - MAX_REASONS} more")
        if state.basis == "fingerprint":
            lead = "produced by code other than today's (its recorded code fingerprint differs)"
        else:
            commit = str(dotted(notebook.run, "git.commit") or "?")[:7]
            lead = (f"recorded no code fingerprint (run before they were recorded); by git history since its "
                    f"commit {commit}, " + (f"{len(state.reasons)} of its graspsr_lib files changed"
                                            if state.current is False else "unknown"))
        lines.append(f"- **Warning**: `{notebook.notebook}` {lead}: {', '.join(reasons)}.")
    return lines


def budget_section(results: dict[str, NotebookResults]) -> list[str]:
    """``## What we ran`` : the budget table, the total wall time and the code warnings."""
    lines = [f'<a id="{BUDGET_ANCHOR}"></a>', "", "## What we ran against what the thesis ran", ""]
    if not results:
        return lines + ["No notebook has published results for this profile.", ""]
    total = sum(float(n.run.get("wall_time_s") or n.manifest.get("wall_time_s") or 0) for n in results.values())
    lines += ["Ours from each `run.json` / `manifest.json`, the thesis's from `report/thesis/budgets.yaml` (quoted). "
              "*code*: would today's code produce these results, by the run's code fingerprint (as `graspsr "
              "cache ls` judges), or by git history for runs that recorded none.",
              "", markdown(budget_frame(results), notes=False), "", f"Total wall time: {format_wall_time(total)}.", ""]
    warnings = code_warnings(results)
    if warnings:
        lines += warnings + [""]
    return lines


def first_page(results: dict[str, NotebookResults]) -> list[str]:
    """The claims section then the budget section, as Markdown lines."""
    return claims_section(results) + budget_section(results)
