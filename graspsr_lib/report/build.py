"""``results/<profile>/REPORT.md`` (and ``.html``): every output in thesis order, with its sources."""
from __future__ import annotations

import json
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from graspsr_lib.common.atomic import atomic_write_text, recover_folder
from graspsr_lib.common.locks import LockHeld, file_lock
from graspsr_lib.report.layout import FAILED_FOLDER, notebook_lock_path
from graspsr_lib.report.first_page import first_page
from graspsr_lib.report.html import write_html
from graspsr_lib.report.figure_list import figures_section
from graspsr_lib.report.results import NotebookResults, load_profile
from graspsr_lib.report.rules import collect_rules, refer, rules_section
from graspsr_lib.report.run import MANIFEST_FILE
from graspsr_lib.report.sections import PROTOCOLS_NOTE, output_sections, protocol_section


#: Tables and figures in the order the thesis presents them.
THESIS_ORDER: tuple[str, ...] = (
    "Fig 1.2", "Fig 1.3", "Fig 2.5", "Section 2.2.5", "Fig 2.6", "Table 2.1", "Section 2.4.1", "Fig 2.8",
    "Table 2.2", "Section 2.4.2", "Fig 2.9",
    "Table 3.1", "Table 3.2", "Table 3.3", "Fig 3.5", "Table 3.4", "Fig 3.6", "Fig 3.7", "Table 3.5",
)


def _order_key(entry: dict[str, Any], position: int) -> tuple[int, int]:
    ref = entry.get("thesis_ref")
    if ref in THESIS_ORDER:
        return (THESIS_ORDER.index(ref), position)
    return (len(THESIS_ORDER), position)


def collect_outputs(profile_dir: Path, notebook_order: list[str]) -> list[dict[str, Any]]:
    """Manifest entries of every published notebook of ``profile_dir``, in thesis order.

    Each entry gains ``notebook``. Entries with no thesis reference follow the thesis's ones.
    """
    entries: list[dict[str, Any]] = []
    for notebook in notebook_order:
        manifest_path = profile_dir / notebook / MANIFEST_FILE
        if manifest_path.is_file():
            manifest = json.loads(manifest_path.read_text())
            entries += [{**o, "notebook": notebook} for o in manifest["outputs"]]
    ranked = sorted(enumerate(entries), key=lambda pair: _order_key(pair[1], pair[0]))
    return [entry for _, entry in ranked]


def recover_published(profile_dir: Path, notebook_order: list[str]) -> list[str]:
    """Put back every notebook folder that a kill during a folder swap left aside (as ``graspsr run`` does).

    A notebook whose run is in progress (its lock held) is left alone: its swap may be under way. Returns
    those notebooks.
    """
    running = []
    for notebook in notebook_order:
        try:
            with file_lock(notebook_lock_path(profile_dir, notebook), wait=False, what=f"notebook {notebook}"):
                recover_folder(profile_dir / notebook)
        except LockHeld:
            running.append(notebook)
    return running


def _utc(timestamp: float) -> str:
    return datetime.fromtimestamp(timestamp, timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")


def latest_failures(profile_dir: Path, notebook_order: list[str]) -> dict[str, str]:
    """``{notebook: sentence}`` for each notebook whose latest attempt failed after (or without) its
    published results: a ``failed/<notebook>.ipynb`` newer than ``<notebook>/manifest.json``."""
    notes: dict[str, str] = {}
    for notebook in notebook_order:
        failed = profile_dir / FAILED_FOLDER / f"{notebook}.ipynb"
        if not failed.is_file():
            continue
        failed_at = failed.stat().st_mtime
        manifest = profile_dir / notebook / MANIFEST_FILE
        if not manifest.is_file():
            notes[notebook] = (f"the latest attempt failed at {_utc(failed_at)} "
                               f"(executed copy `{FAILED_FOLDER}/{notebook}.ipynb`); no results of an earlier run")
        elif failed_at > manifest.stat().st_mtime:
            notes[notebook] = (f"the latest attempt failed at {_utc(failed_at)} "
                               f"(executed copy `{FAILED_FOLDER}/{notebook}.ipynb`); the results shown are older, "
                               f"from the run of {_utc(manifest.stat().st_mtime)}")
    return notes


def _notebook_of(results: dict[str, NotebookResults], entry: dict[str, Any]) -> NotebookResults:
    return results[entry["notebook"]]


def report_markdown(profile: str, profile_dir: Path, notebook_order: list[str]) -> str:
    """Text of REPORT.md for ``profile``: the first page (claims, budgets), the rules (each stated once
    and linked by name everywhere else: :mod:`graspsr_lib.report.rules`), the figures of the thesis, each
    notebook's protocol once, then every output in thesis order with its verdicts and files."""
    results = load_profile(profile_dir, notebook_order)
    lines = [f"# graspsr results: profile `{profile}`", "",
             "The first page says which claims of the thesis our results bear out, and what we ran against "
             "what the thesis ran. Then the thesis's figures (which are drawn, and why the others are not), "
             "each notebook's protocol once, and every table and figure the notebooks wrote, in thesis "
             "order, each with its files and `.provenance.json`.", "",
             "Contents: [claims](#claims) · [budgets](#budgets) · [rules](#rules) · [figures of the thesis](#figures) · "
             "[protocols](#protocols) · [outputs](#outputs)", ""]
    missing = [nb for nb in notebook_order if nb not in results]
    if missing:
        lines += [f"Not run (or failed) for this profile: {', '.join(missing)}.", ""]
    failures = latest_failures(profile_dir, notebook_order)
    if failures:
        lines += ["**Latest attempts that failed:**", ""]
        lines += [f"- `{notebook}`: {note}" for notebook, note in failures.items()]
        lines.append("")
    rules = collect_rules(results)
    lines.append(refer("\n".join(first_page(results)), rules))
    lines += rules_section(rules)
    body = figures_section(profile_dir, results)
    body += ['<a id="protocols"></a>', "", "## Protocols, once per notebook", "", PROTOCOLS_NOTE, ""]
    for notebook in results.values():
        body += protocol_section(notebook)
    ordered = [(_notebook_of(results, e), e) for e in collect_outputs(profile_dir, notebook_order)]
    body += ['<a id="outputs"></a>', "", "## Outputs in thesis order", ""]
    body += output_sections(ordered)
    lines.append(refer("\n".join(body), rules))
    return "\n".join(lines).rstrip() + "\n"


def write_report(profile: str, profile_dir: Path, notebook_order: list[str], *, draw_figures: bool = True) -> Path:
    """Write ``REPORT.md`` and ``REPORT.html`` into ``profile_dir``; return the Markdown path.

    Interrupted folder swaps are recovered first (:func:`recover_published`), so a complete result
    left aside by a kill is reported, not listed as "not run". With ``draw_figures`` the thesis figures
    drawn from the project's own objects are drawn first (:mod:`graspsr_lib.report.thesis_figures`,
    cached). The HTML page is self-contained
    (:mod:`graspsr_lib.report.html`), with the executed notebooks rendered beside it.
    """
    recover_published(profile_dir, notebook_order)
    if draw_figures:
        from graspsr_lib.report.thesis_figures import draw_thesis_figures

        draw_thesis_figures(profile_dir, load_profile(profile_dir, notebook_order))
    text = report_markdown(profile, profile_dir, notebook_order)
    md_path = profile_dir / "REPORT.md"
    atomic_write_text(md_path, text)
    write_html(profile, text, profile_dir)
    return md_path
