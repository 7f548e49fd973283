"""The report's body: each notebook's protocol once, then every output in thesis order.

An output section holds its caption, the table (readable: :mod:`graspsr_lib.report.readable`) or a link to
its CSV when it is a raw log, or the figure; its verdicts; only what its protocol changes from its
notebook's; its data sources where they differ from the notebook's; and its files.
"""
from __future__ import annotations

from typing import Any

from graspsr_lib.report.claims import CLAIM_OUTPUTS, SR_REFS
from graspsr_lib.report.budget import compare_budget, is_comparable, load_budgets
from graspsr_lib.report.protocols import common_protocol, protocol_changes, protocol_lines, value_text
from graspsr_lib.report.readable import (beside_tables, linked, markdown, memory_of_thesis, paired_values,
                                         raw_log, success_grid)
from graspsr_lib.report.results import NotebookResults
from graspsr_lib.report.thesis_numbers import THESIS_TABLES


def anchor(name: str) -> str:
    """The HTML id of a notebook's protocol section."""
    return f"protocol-{name}"


def _sources_text(sources: list[dict[str, Any]]) -> str:
    parts = [f"{s['name']} ({s['role']}, {s['kind']}, {s['n_files']} files"
             + (f", `{s['root']}`" if s.get("root") else "") + (f"; {s['note']}" if s.get("note") else "") + ")"
             for s in sources]
    return "; ".join(parts) if parts else "none recorded"


def notebook_common(notebook: NotebookResults) -> dict[str, Any]:
    """The common protocol of ``notebook``'s outputs (:func:`graspsr_lib.report.protocols.common_protocol`)."""
    return common_protocol([o.get("protocol") or {} for o in notebook.manifest.get("outputs", [])])


#: Said once above the protocol sections.
PROTOCOLS_NOTE = ("Each notebook's data and the protocol its outputs share; an output below lists only what it "
                  "changes. Every output `<name>` has `<name>.csv`, `.md` and `.tex` (tables) or `.png` and `.pdf` "
                  "(figures) and `<name>.provenance.json` in its notebook's folder; its heading links the CSV or PNG.")


def protocol_section(notebook: NotebookResults) -> list[str]:
    """``### <notebook>``: its data sources and common protocol, stated once."""
    lines = [f'<a id="{anchor(notebook.notebook)}"></a>', "", f"### {notebook.notebook}", "",
             f"- Data: {_sources_text(notebook.manifest.get('data_sources', []))}",
             f"- Seeds: {value_text(notebook.manifest.get('seeds', {}))}",
             f"- Executed notebook: [`notebooks/{notebook.notebook}.ipynb`](notebooks/{notebook.notebook}.ipynb); "
             f"files: [`{notebook.notebook}/`]({notebook.notebook}/)", ""]
    common = notebook_common(notebook)
    if common:
        lines += protocol_lines(common) + [""]
    return lines


def _table_body(notebook: NotebookResults, entry: dict[str, Any], comparable: bool) -> list[str]:
    name = entry["name"]
    table = notebook.table(name)
    link = f"{notebook.notebook}/{name}.csv"
    if table is None:
        return [f"(no `{link}`)", ""]
    if name == "table_2_2" and "thesis_method" in table:
        return [markdown(success_grid(table), float_digits=1), "",
                f"Success in % of trials, ours / thesis; intervals and counts per cell in [`{name}.csv`]({link}).", ""]
    if linked(table, name, entry.get("thesis_ref")):
        kind = "Raw log" if raw_log(table, name) else "Table"
        return [f"{kind}, {len(table)} rows x {len(table.columns)} columns, linked: [`{name}.csv`]({link}).", ""]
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


def output_section(notebook: NotebookResults, entry: dict[str, Any], common: dict[str, Any],
                   comparable: bool) -> list[str]:
    """One output's section (see the module docstring)."""
    ref = entry.get("thesis_ref") or "Beyond the thesis"
    main_file = next((f for f in entry.get("files", []) if f.endswith((".csv", ".png"))), None)
    title = f"[{entry['name']}]({notebook.notebook}/{main_file})" if main_file else entry["name"]
    lines = [f"### {ref}: {title}", "", f"*{entry['caption']}*", ""]
    if entry.get("not_run"):
        return lines + [f"**Not run**: {entry['not_run']}", "", f"- Notebook: `{notebook.notebook}`", ""]
    if entry["kind"] == "table":
        lines += _table_body(notebook, entry, comparable)
    else:
        lines += [f"![{entry['name']}]({notebook.notebook}/{entry['name']}.png)", ""]
    verdicts = entry.get("verdicts") or {}
    if verdicts and (entry.get("name") in CLAIM_OUTPUTS or entry.get("thesis_ref") in SR_REFS):
        lines.append(f"- Verdicts ({len(verdicts)}): in the [claims table](#claims)")
    else:
        lines += [f"- **{claim}**: {verdict}" for claim, verdict in verdicts.items()]
    changes = protocol_changes(entry.get("protocol") or {}, common)
    protocol_link = f"[{notebook.notebook}](#{anchor(notebook.notebook)})"
    if changes:
        lines.append(f"- Protocol: as {protocol_link}, with: " + "; ".join(
            line.removeprefix("- ") for line in protocol_lines(changes)))
    elif entry.get("protocol"):
        lines.append(f"- Protocol: as {protocol_link}")
    notebook_sources = {s["name"] for s in notebook.manifest.get("data_sources", [])}
    own = entry.get("data_sources", [])
    if {s["name"] for s in own} != notebook_sources:
        lines.append("- Data: " + ", ".join(s["name"] for s in own) if own else "- Data: none")
    return lines + [""]


def output_sections(ordered: list[tuple[NotebookResults, dict[str, Any]]]) -> list[str]:
    """The sections of ``ordered`` (notebook, manifest entry) pairs, in that order."""
    budgets = load_budgets()
    commons = {}
    comparisons = {}
    lines: list[str] = []
    for notebook, entry in ordered:
        if notebook.notebook not in commons:
            commons[notebook.notebook] = notebook_common(notebook)
            comparisons[notebook.notebook] = compare_budget(notebook, budgets.get(notebook.notebook, []))
        comparable = is_comparable(entry, comparisons[notebook.notebook])
        lines += output_section(notebook, entry, commons[notebook.notebook], comparable)
    return lines
