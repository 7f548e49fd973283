"""The run context of one notebook execution: seeds, data sources, and outputs with provenance.

A notebook opens a :class:`Run` right after its parameters cell, records the data it reads, and writes
every table and figure through it. Each output gets a ``<name>.provenance.json`` beside it, and
:meth:`Run.finish` writes ``manifest.json`` (what the report lists, in thesis order).

Under the runner, ``output_dir`` is a staging folder that replaces ``results/<profile>/<notebook>/``
only when the whole notebook succeeded; the runner leaves ``_run.json`` there with the resolved
parameters. Run interactively (empty ``output_dir``), outputs go to ``results/interactive/<notebook>/``.
"""
from __future__ import annotations

import hashlib
import json
import random
import sys
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from graspsr_lib import paths
from graspsr_lib.paths import display_path
from graspsr_lib.common import provenance
from graspsr_lib.common.atomic import atomic_write_bytes, atomic_write_text
from graspsr_lib.common.fingerprint import code_fingerprint, module_path
from graspsr_lib.common.figures import FIGURE_FORMATS, render_figure
from graspsr_lib.common.lifeline import exit_with_parent
from graspsr_lib.report.tables import to_csv_text, to_latex_text, to_markdown_text

RUN_FILE = "_run.json"
#: Key of ``manifest.json`` holding the code fingerprint of the run (see :func:`run_code_record`).
CODE_KEY = "code"
MANIFEST_FILE = "manifest.json"
INPUTS_FILE = "inputs.sha256"

DataRole = Literal["source", "reference"]
SourceKind = Literal["real", "embedded", "absent"]


@dataclass
class DataSource:
    """One dataset a notebook read: its role, whether it is real or embedded, and its files."""

    name: str
    role: DataRole
    kind: SourceKind
    root: str | None
    files: dict[str, str] = field(default_factory=dict)  # display path -> sha256
    note: str = ""

    def summary(self) -> dict[str, Any]:
        """Role, kind, root, file count and one digest over all (path, sha256) pairs."""
        digest = hashlib.sha256("".join(f"{p}\0{h}\n" for p, h in sorted(self.files.items())).encode())
        return {"name": self.name, "role": self.role, "kind": self.kind, "root": self.root,
                "n_files": len(self.files), "files_sha256": digest.hexdigest(), "note": self.note}


@dataclass
class Run:
    """Context of one notebook run; see the module docstring."""

    notebook: str
    profile: str
    output_dir: Path
    parameters: dict[str, Any]
    data_roles: dict[str, Any]
    seeds: dict[str, int] = field(default_factory=dict)
    sources: dict[str, DataSource] = field(default_factory=dict)
    outputs: list[dict[str, Any]] = field(default_factory=list)
    started: float = field(default_factory=time.perf_counter)

    def set_seed(self, seed: int, name: str = "seed") -> np.random.Generator:
        """Seed Python, NumPy and (when imported) torch; record it; return a NumPy generator."""
        if not isinstance(seed, int) or isinstance(seed, bool):
            raise TypeError(f"seed {name!r} must be an int, got {seed!r}")
        random.seed(seed)
        np.random.seed(seed % 2**32)
        torch = sys.modules.get("torch")
        if torch is not None:
            torch.manual_seed(seed)
        self.seeds[name] = seed
        return np.random.default_rng(seed)

    def record_source(self, name: str, *, role: DataRole, kind: SourceKind, root: Path | None,
                      files: Iterable[Path] = (), note: str = "") -> DataSource:
        """Record a dataset read by this run; ``files`` are hashed (sha256)."""
        if role not in ("source", "reference"):
            raise ValueError(f"data role {role!r}: expected 'source' or 'reference'")
        if kind not in ("real", "embedded", "absent"):
            raise ValueError(f"data kind {kind!r}: expected 'real', 'embedded' or 'absent'")
        hashed = {display_path(f): provenance.sha256_file(f) for f in files}
        source = DataSource(name, role, kind, display_path(root) if root else None, hashed, note)
        self.sources[name] = source
        return source

    def _provenance(self, name: str, files: list[str], extra: Mapping[str, Any]) -> dict[str, Any]:
        used = list(self.sources) if extra.get("sources") is None else extra["sources"]
        unknown = [s for s in used if s not in self.sources]
        if unknown:
            raise KeyError(f"output {name!r} names unrecorded data sources {unknown}; "
                           f"recorded: {sorted(self.sources)}")
        return {
            "notebook": self.notebook,
            "output": name,
            "files": files,
            **{k: v for k, v in extra.items() if k != "sources"},
            "data_sources": [self.sources[s].summary() for s in used],
            "data_roles": self.data_roles,
            "profile": self.profile,
            "parameters": self.parameters,
            "seeds": self.seeds,
            "git": provenance.git_state(),
            "packages": provenance.package_versions(),
            "machine": provenance.machine(),
            "wall_time_s": round(time.perf_counter() - self.started, 3),
        }

    def _register(self, kind: str, name: str, files: list[str], meta: dict[str, Any]) -> None:
        if any(o["name"] == name for o in self.outputs):
            raise ValueError(f"output {name!r} written twice in notebook {self.notebook}")
        record = self._provenance(name, files, meta)
        atomic_write_text(self.output_dir / f"{name}.provenance.json",
                          json.dumps(record, indent=2, sort_keys=True, default=str) + "\n")
        self.outputs.append({"kind": kind, "name": name, "files": files,
                             **{k: v for k, v in meta.items() if k != "sources"},
                             "data_sources": record["data_sources"]})

    def write_table(self, table: pd.DataFrame, name: str, *, caption: str, thesis_ref: str | None = None,
                    protocol: Mapping[str, Any] | None = None, sources: list[str] | None = None,
                    verdicts: Mapping[str, str] | None = None, float_digits: int = 3) -> pd.DataFrame:
        """Write ``table`` as ``<name>.csv``, ``.md`` and ``.tex`` with its provenance; return it."""
        files = {f"{name}.csv": to_csv_text(table),
                 f"{name}.md": to_markdown_text(table, float_digits=float_digits),
                 f"{name}.tex": to_latex_text(table, caption=caption, label=f"tab:{name}",
                                              float_digits=float_digits)}
        for filename, text in files.items():
            atomic_write_text(self.output_dir / filename, text)
        self._register("table", name, list(files), {
            "caption": caption, "thesis_ref": thesis_ref, "protocol": dict(protocol or {}),
            "verdicts": dict(verdicts or {}), "sources": sources})
        return table

    def write_figure(self, fig: Figure, name: str, *, caption: str, thesis_ref: str | None = None,
                     protocol: Mapping[str, Any] | None = None, sources: list[str] | None = None) -> Figure:
        """Write ``fig`` as ``<name>.png`` and ``<name>.pdf`` with its provenance; return it.

        ``sources`` must name the data the figure shows (default: every recorded source); a figure may not
        show a reference subset (they are never drawn in committed figures).
        """
        shown = list(self.sources) if sources is None else sources
        drawn_references = [s for s in shown if s in self.sources and self.sources[s].role == "reference"
                            and self.sources[s].kind != "absent"]
        if drawn_references:
            raise ValueError(f"figure {name!r} would show reference subsets {drawn_references}: figures draw "
                             "sources only (reference subsets are for evaluation and tests)")
        files = []
        for fmt in FIGURE_FORMATS:
            atomic_write_bytes(self.output_dir / f"{name}.{fmt}", render_figure(fig, fmt))
            files.append(f"{name}.{fmt}")
        self._register("figure", name, files, {
            "caption": caption, "thesis_ref": thesis_ref, "protocol": dict(protocol or {}),
            "sources": sources})
        return fig

    def record_not_run(self, name: str, *, kind: Literal["table", "figure"], caption: str, reason: str,
                       thesis_ref: str | None = None) -> None:
        """List an output that this run could not produce (e.g. no data), with the reason, in the report."""
        if any(o["name"] == name for o in self.outputs):
            raise ValueError(f"output {name!r} written twice in notebook {self.notebook}")
        self.outputs.append({"kind": kind, "name": name, "files": [], "caption": caption,
                             "thesis_ref": thesis_ref, "not_run": reason, "protocol": {}, "verdicts": {},
                             "data_sources": []})

    def finish(self) -> None:
        """Write ``manifest.json`` and ``inputs.sha256`` (the runner publishes the run only after this).

        The manifest records under :data:`CODE_KEY` the code fingerprint of the library modules this
        run imported (:func:`run_code_record`), so the report can tell results of today's code from
        results of older code the way ``graspsr cache ls`` tells current entries from stale ones.
        """
        lines = sorted({f"{h}  {p}" for s in self.sources.values() for p, h in s.files.items()})
        atomic_write_text(self.output_dir / INPUTS_FILE, "".join(line + "\n" for line in lines))
        manifest = {"notebook": self.notebook, "profile": self.profile, "seeds": self.seeds,
                    "outputs": self.outputs,
                    "data_sources": [s.summary() for s in self.sources.values()],
                    CODE_KEY: run_code_record(),
                    "wall_time_s": round(time.perf_counter() - self.started, 3)}
        atomic_write_text(self.output_dir / MANIFEST_FILE,
                          json.dumps(manifest, indent=2, sort_keys=True, default=str) + "\n")


def run_code_record(modules: Iterable[str] | None = None) -> dict[str, Any]:
    """What code produced a run: ``{"entries": [...], "fingerprint": {module: sha256}, "packages": {...}}``.

    ``entries`` are the ``graspsr_lib`` modules imported in this process (default: those in
    ``sys.modules``, i.e. what the notebook used); ``fingerprint`` is their import closure hashed as in
    :func:`graspsr_lib.common.fingerprint.code_fingerprint`, and ``packages`` the versions of the
    numerics packages, the same inputs the model cache keys hold (``common.cache.staleness`` reads it).
    """
    from graspsr_lib.common.cache import NUMERICS_PACKAGES

    names = sorted(m for m in (sys.modules if modules is None else modules)
                   if (m == "graspsr_lib" or m.startswith("graspsr_lib.")) and module_path(m) is not None)
    return {"entries": names, "fingerprint": code_fingerprint(names),
            "packages": provenance.package_versions(NUMERICS_PACKAGES)}


def open_run(notebook: str, output_dir: str, profile: str) -> Run:
    """Open the run context of ``notebook``.

    ``output_dir`` is the runner's staging folder (holding ``_run.json``), or empty when the notebook
    runs interactively, in which case outputs go to ``results/interactive/<notebook>/`` and the
    parameters are recorded as those of an interactive session.

    Under the runner (``output_dir`` given) the kernel also starts its parent watch
    (:func:`graspsr_lib.common.lifeline.exit_with_parent`): the kernel ends when the runner dies, even by
    SIGKILL, instead of computing on for nobody.
    """
    if output_dir:
        exit_with_parent()
        out = Path(output_dir)
        run_file = out / RUN_FILE
        if not run_file.is_file():
            raise FileNotFoundError(f"{run_file} missing: output_dir must be a folder prepared by the "
                                    "graspsr runner, or empty for an interactive run")
        spec = json.loads(run_file.read_text())
        if spec["notebook"] != notebook:
            raise ValueError(f"{run_file} is for notebook {spec['notebook']!r}, not {notebook!r}")
        return Run(notebook, spec["profile"], out, spec["parameters"], spec["data_roles"])
    out = paths.RESULTS_DIR / "interactive" / notebook
    out.mkdir(parents=True, exist_ok=True)
    return Run(notebook, profile, out, {"interactive": "parameters as set in the notebook session"},
               {"data_dir": display_path(paths.data_dir()),
                "reference_dir": display_path(ref) if (ref := paths.reference_dir()) else None})
