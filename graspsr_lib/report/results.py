"""Reading one profile's published results: each notebook's ``manifest.json``, ``run.json`` and tables.

Nothing here writes; the report's first page (:mod:`graspsr_lib.report.claims`,
:mod:`graspsr_lib.report.budget`) and its sections read the result files through these functions, so that
every number shown comes from the files as they are now.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from graspsr_lib.report.run import MANIFEST_FILE

RUN_RECORD_FILE = "run.json"


@dataclass(frozen=True)
class NotebookResults:
    """The published results of one notebook: its folder, manifest and run record (``{}`` if absent)."""

    notebook: str
    folder: Path
    manifest: dict[str, Any]
    run: dict[str, Any]

    def output(self, name: str) -> dict[str, Any] | None:
        """The manifest entry of output ``name``, or ``None`` when this run did not write it."""
        return next((o for o in self.manifest.get("outputs", []) if o.get("name") == name), None)

    def outputs_for(self, thesis_ref: str) -> list[dict[str, Any]]:
        """Manifest entries whose ``thesis_ref`` is ``thesis_ref`` (e.g. ``"Table 3.1"``), in order."""
        return [o for o in self.manifest.get("outputs", []) if o.get("thesis_ref") == thesis_ref]

    def table(self, name: str) -> pd.DataFrame | None:
        """The CSV of table ``name`` as written by the notebook, or ``None`` when absent or not run."""
        entry = self.output(name)
        path = self.folder / f"{name}.csv"
        if entry is None or entry.get("not_run") or not path.is_file():
            return None
        try:
            return pd.read_csv(path)
        except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
            raise ValueError(f"{path}: unreadable result table ({exc}); expected the CSV the notebook "
                             "wrote through Run.write_table") from None


def _read_json(path: Path) -> dict[str, Any]:
    try:
        value = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(value, dict):
        raise ValueError(f"{path}: expected a JSON object, got {type(value).__name__}")
    return value


def load_notebook(profile_dir: Path, notebook: str) -> NotebookResults | None:
    """The results of ``notebook`` under ``profile_dir``, or ``None`` when it has no ``manifest.json``."""
    folder = Path(profile_dir) / notebook
    manifest_path = folder / MANIFEST_FILE
    if not manifest_path.is_file():
        return None
    run_path = folder / RUN_RECORD_FILE
    run = _read_json(run_path) if run_path.is_file() else {}
    return NotebookResults(notebook, folder, _read_json(manifest_path), run)


def load_profile(profile_dir: Path, notebook_order: list[str]) -> dict[str, NotebookResults]:
    """``{notebook: results}`` for every notebook of ``notebook_order`` that has published results."""
    found = {nb: load_notebook(profile_dir, nb) for nb in notebook_order}
    return {nb: results for nb, results in found.items() if results is not None}


def find_output(results: dict[str, NotebookResults], name: str,
                thesis_ref: str | None = None) -> tuple[NotebookResults, dict[str, Any]] | None:
    """The first notebook (in order) that wrote output ``name`` (optionally with ``thesis_ref``)."""
    for notebook in results.values():
        entry = notebook.output(name)
        if entry is not None and (thesis_ref is None or entry.get("thesis_ref") == thesis_ref):
            return notebook, entry
    return None


def dotted(record: Any, path: str) -> Any:
    """``record["a"]["b"]`` for ``path`` ``"a.b"``; ``None`` where a step is missing."""
    value = record
    for step in path.split("."):
        if not isinstance(value, dict) or step not in value:
            return None
        value = value[step]
    return value
