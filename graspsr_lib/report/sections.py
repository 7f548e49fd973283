"""The report's body: each notebook's protocol once, then every output in thesis order.

An output section holds its caption, the table (readable: :mod:`graspsr_lib.report.readable`) or a link to
its CSV when it is a raw log, or the figure; its verdicts; only what its protocol changes from its
notebook's; its data sources where they differ from the notebook's; and its files.
"""
from __future__ import annotations

from typing import Any

import pandas as pd

from graspsr_lib.report.claims import CLAIM_OUTPUTS, HOLDS, SR_REFS, compact_evidence, split_verdict
from graspsr_lib.report.budget import compare_budget, is_comparable, load_budgets
from graspsr_lib.report.protocols import CUT_NOTE, common_protocol, protocol_changes, protocol_lines, value_text
from graspsr_lib.report.readable import (beside_tables, is_success_table, linked, markdown, memory_of_thesis,
                                         paired_values, raw_log, success_grid)
from graspsr_lib.report.results import NotebookResults
from graspsr_lib.report.rules import is_rule_key
from graspsr_lib.report.thesis_numbers import THESIS_TABLES


def anchor(name: str) -> str:
    """The HTML id of a notebook's protocol section."""
    return f"protocol-{name}"


#: A data source's note in a protocol section's Data line is cut after this many characters.
MAX_SOURCE_NOTE = 120


def _sources_text(sources: list[dict[str, Any]], stated: str | None = None) -> str:
    """The data sources, one clause each; a note equal to ``stated`` (the protocol's ``data`` line, printed
    below it) is referred to, not repeated."""
    def note(source: dict[str, Any]) -> str:
        if not source.get("note"):
            return ""
        if source["note"] == stated:
            return "; see `data` below"
        text = str(source["note"])
        if len(text) > MAX_SOURCE_NOTE:
            text = text[:MAX_SOURCE_NOTE].rsplit(" ", 1)[0] + " ... (whole in its `manifest.json`)"
        return f"; {text}"

    parts = [f"{s['name']} ({s['role']}, {s['kind']}, {s['n_files']} files"
             + (f", `{s['root']}`" if s.get("root") else "") + note(s) + ")"
             for s in sources]
    return "; ".join(parts) if parts else "none recorded"


def notebook_common(notebook: NotebookResults) -> dict[str, Any]:
    """The common protocol of ``notebook``'s outputs (:func:`graspsr_lib.report.protocols.common_protocol`)."""
    return common_protocol([o.get("protocol") or {} for o in notebook.manifest.get("outputs", [])])


#: Said once above the protocol sections.
PROTOCOLS_NOTE = ("Each notebook's data and the protocol its outputs share; an output below lists only what it "
                  "changes (no protocol line: its notebook's, the folder of its heading's link). Every output "
                  "`<name>` has `<name>.csv`, `.md` and `.tex` (tables) or `.png` and `.pdf` (figures) and "
                  "`<name>.provenance.json` in its notebook's folder; its heading links the CSV or PNG.")


def protocol_section(notebook: NotebookResults) -> list[str]:
    """``### <notebook>``: its data sources and common protocol, stated once."""
    common = notebook_common(notebook)
    lines = [f'<a id="{anchor(notebook.notebook)}"></a>', "", f"### {notebook.notebook}", "",
             f"- Data: {_sources_text(notebook.manifest.get('data_sources', []), common.get('data'))}",
             f"- Seeds: {value_text(notebook.manifest.get('seeds', {}))}; "
             f"[executed notebook](notebooks/{notebook.notebook}.ipynb); [files]({notebook.notebook}/)", ""]
    if common:
        lines += protocol_lines(common) + [""]
    return lines


def _table_body(notebook: NotebookResults, entry: dict[str, Any], comparable: bool) -> list[str]:
    name = entry["name"]
    table = notebook.table(name)
    link = f"{notebook.notebook}/{name}.csv"
    if table is None:
        return [f"(no `{link}`)", ""]
    if is_success_table(name, table):
        return [markdown(success_grid(table), float_digits=1), "",
                f"Success in % of trials, ours / thesis; intervals and counts per cell in [`{name}.csv`]({link}).", ""]
    if linked(table, name, entry.get("thesis_ref")):
        kind = "Raw log" if raw_log(table, name) else "Table"
        return [f"{kind}, {len(table)} rows x {len(table.columns)} columns: the CSV its heading links.", ""]
    if not paired_values(table):
        return [markdown(table), ""]
    extra = {}
    if name == "table_2_1" and "backbone" in table:
        extra["mb_thesis"] = memory_of_thesis(table.backbone, THESIS_TABLES["table_2_1"].facts)
    main, extras = beside_tables(table, comparable=comparable, extra_columns=extra)
    lines = [markdown(main, float_digits=1), ""]
    if not comparable:
        lines += ["Ours / thesis side by side only: the numbers come from other data, protocol or budget "
                  "(see the first page), so no differences are printed.", ""]
    if extras is not None:
        extras = extras.dropna(axis="columns", how="all")
        lines += ["Other columns of this table:", "", markdown(extras, float_digits=2), ""]
    return lines


#: A notebook's data description at least this long is stated in full in its protocol section only; its
#: outputs link there (:func:`refer_to_data`).
MIN_DATA_CHARS = 150


def refer_to_data(text: str, notebook: NotebookResults, common: dict[str, Any]) -> str:
    """``text`` with ``notebook``'s long data description (its common protocol's ``data``, printed whole in
    its protocol section) replaced by a link to that section."""
    data = common.get("data")
    if not isinstance(data, str) or len(data) < MIN_DATA_CHARS:
        return text
    return text.replace(data, f"the data of [{notebook.notebook}](#{anchor(notebook.notebook)})")


def _linked_name(notebook: NotebookResults, entry: dict[str, Any]) -> str:
    """The output's name linked to its main file (the first CSV or PNG), or the bare name without one."""
    main_file = next((f for f in entry.get("files", []) if f.endswith((".csv", ".png"))), None)
    return f"[{entry['name']}]({notebook.notebook}/{main_file})" if main_file else entry["name"]


def _verdicts(entry: dict[str, Any]) -> dict[str, Any]:
    """The output's verdicts without the rule stored beside them (stated once in ``## Rules``)."""
    return {k: v for k, v in (entry.get("verdicts") or {}).items() if not is_rule_key(k)}


def output_section(notebook: NotebookResults, entry: dict[str, Any], common: dict[str, Any],
                   comparable: bool) -> list[str]:
    """One output's section (see the module docstring)."""
    ref = entry.get("thesis_ref") or "Beyond the thesis"
    title = _linked_name(notebook, entry)
    lines = [f"### {ref}: {title}", "", f"*{entry['caption']}*", ""]
    if entry.get("not_run"):
        lines += [f"**Not run**: {entry['not_run']}", "", f"- Notebook: `{notebook.notebook}`"]
        return [refer_to_data(line, notebook, common) for line in lines] + [""]
    if entry["kind"] == "table":
        lines += _table_body(notebook, entry, comparable)
    else:
        lines += [f"![{entry['name']}]({notebook.notebook}/{entry['name']}.png)", ""]
    verdicts = _verdicts(entry)
    if verdicts and (entry.get("name") in CLAIM_OUTPUTS or entry.get("thesis_ref") in SR_REFS):
        lines.append(f"- Verdicts ({len(verdicts)}): in the [claims table](#claims)")
    else:
        lines += [f"- **{claim}**: {compact_evidence(str(verdict))}" for claim, verdict in verdicts.items()]
    changes = protocol_changes(entry.get("protocol") or {}, common)
    protocol_link = f"[{notebook.notebook}](#{anchor(notebook.notebook)})"
    if changes:
        line = f"- Protocol: as {protocol_link}, with: " + "; ".join(
            item.removeprefix("- ") for item in protocol_lines(changes))
        lines.append(line if len(line) <= MAX_CHANGES_LINE
                     else line[:MAX_CHANGES_LINE].rsplit("; ", 1)[0] + CUT_NOTE)
    notebook_sources = {s["name"] for s in notebook.manifest.get("data_sources", [])}
    own = entry.get("data_sources", [])
    if {s["name"] for s in own} != notebook_sources:
        lines.append("- Data: " + ", ".join(s["name"] for s in own) if own else "- Data: none")
    return [refer_to_data(line, notebook, common) for line in lines] + [""]


#: An output's protocol changes are cut after this many characters (whole in its ``.provenance.json``).
MAX_CHANGES_LINE = 300
#: Captions in the beyond-the-thesis table are cut after this many characters (whole in the manifest).
MAX_CAPTION = 60
#: An output with more verdicts than this is summarised in the beyond-the-thesis section: counts per verdict
#: word, and the claims whose verdict is not "holds" by name (every verdict is in its ``.provenance.json``).
MAX_VERDICT_BULLETS = 4

BEYOND_NOTE = ("Outputs the thesis has no table or figure for, one row each: the heading links the CSV or PNG; "
               "the protocol of each is its notebook's (above) with what it changes in its `.provenance.json`.")


def verdict_bullets(verdicts: dict[str, Any], output: str) -> list[str]:
    """The bullets of one output's ``verdicts`` (claim -> verdict text) in the beyond-the-thesis section: one
    per claim up to :data:`MAX_VERDICT_BULLETS`; above that a count per verdict word, with the claims that do
    not hold named, and where each verdict is (``output``: ``notebook/name``)."""
    if len(verdicts) <= MAX_VERDICT_BULLETS:
        return [f"  - {claim}: {compact_evidence(str(verdict))}" for claim, verdict in verdicts.items()]
    by_word: dict[str, list[str]] = {}
    for claim, verdict in verdicts.items():
        by_word.setdefault(split_verdict(str(verdict))[0], []).append(claim)
    lines = [f"  - {len(verdicts)} verdicts, each in `{output}.provenance.json`: " +
             "; ".join(f"{word} {len(claims)}" for word, claims in by_word.items())]
    return lines + [f"  - {word}: {', '.join(claims)}" for word, claims in by_word.items() if word != HOLDS]


def beyond_section(ordered: list[tuple[NotebookResults, dict[str, Any]]],
                   commons: dict[str, dict[str, Any]] | None = None) -> list[str]:
    """``### Beyond the thesis``: one row per output without a thesis reference (linked file, caption; "verdicts
    below" when it records any), then those verdicts as short bullets (:func:`verdict_bullets`)."""
    if not ordered:
        return []
    rows, verdict_lines = [], []
    for notebook, entry in ordered:
        name = entry["name"]
        link = _linked_name(notebook, entry)
        verdicts = _verdicts(entry)
        common = commons.get(notebook.notebook, {}) if commons else {}
        what = refer_to_data(entry.get("caption", ""), notebook, common)
        if len(what) > MAX_CAPTION:
            what = what[:MAX_CAPTION].rsplit(" ", 1)[0] + " ..."
        if entry.get("not_run"):
            what = f"**not run**: {entry['not_run']} ({what})" if what else f"**not run**: {entry['not_run']}"
        rows.append({"output": link + (" (verdicts below)" if verdicts else ""), "what": what})
        if verdicts:
            verdict_lines += [f"- **{name}**:"] + verdict_bullets(verdicts, f"{notebook.notebook}/{name}")
    lines = ['<a id="beyond"></a>', "", "### Beyond the thesis", "", BEYOND_NOTE, "",
             markdown(pd.DataFrame(rows), notes=False), ""]
    return lines + (["Their verdicts:", ""] + verdict_lines + [""] if verdict_lines else [])


def output_sections(ordered: list[tuple[NotebookResults, dict[str, Any]]]) -> list[str]:
    """The sections of ``ordered`` (notebook, manifest entry) pairs, in that order: one section per output
    with a thesis reference, then :func:`beyond_section` for the others."""
    budgets = load_budgets()
    commons = {}
    comparisons = {}
    lines: list[str] = []
    beyond = [(notebook, entry) for notebook, entry in ordered if not entry.get("thesis_ref")]
    for notebook, _ in ordered:
        if notebook.notebook not in commons:
            commons[notebook.notebook] = notebook_common(notebook)
            comparisons[notebook.notebook] = compare_budget(notebook, budgets.get(notebook.notebook, []))
    for notebook, entry in ordered:
        if entry.get("thesis_ref"):
            comparable = is_comparable(entry, comparisons[notebook.notebook])
            lines += output_section(notebook, entry, commons[notebook.notebook], comparable)
    return lines + beyond_section(beyond, commons)
