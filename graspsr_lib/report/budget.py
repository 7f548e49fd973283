"""What each notebook ran against what the thesis ran, and whether today's code produced it.

The thesis's side is transcribed once, with quotes, in ``thesis/budgets.yaml``; our side is read from
each notebook's ``run.json`` and ``manifest.json`` (never typed in). Whether a result is today's is judged
the way ``graspsr cache ls`` judges a cache entry: the code fingerprint the run recorded
(:func:`graspsr_lib.report.run.run_code_record`) against the fingerprint of the code now
(:func:`graspsr_lib.common.cache.staleness`). Runs from before fingerprints were recorded fall back to
their commit, with a warning that says so.
"""
from __future__ import annotations

import math
import subprocess
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from typing import Any

import yaml

from graspsr_lib import paths
from graspsr_lib.common.cache import KEY_FORMAT, staleness
from graspsr_lib.report.results import NotebookResults, dotted
from graspsr_lib.report.run import CODE_KEY

BUDGETS_FILE = "budgets.yaml"
ASPECTS: tuple[str, ...] = ("budget", "protocol")


@dataclass(frozen=True)
class BudgetItem:
    """One quantity the thesis states about a notebook's experiment, and where ours is read."""

    quantity: str
    aspect: str
    thesis: float | str
    quote: str
    ours: str
    thesis_unit: str = ""
    ours_unit: str = ""
    empty_means: str = ""
    note: str = ""


@dataclass(frozen=True)
class Comparison:
    """One :class:`BudgetItem` evaluated on a run: our value, and whether it equals the thesis's."""

    item: BudgetItem
    ours: Any
    same: bool

    def text(self) -> str:
        """``"epochs 4 / 500"``: the quantity, ours / thesis, with units where they differ."""
        return f"{self.item.quantity} {_show(self.ours, self.item.ours_unit, self.item.empty_means)} / " \
               f"{_show(self.item.thesis, self.item.thesis_unit, '')}"


def _show(value: Any, unit: str, empty_means: str) -> str:
    if value is None:
        return "not recorded"
    if value == "" and empty_means:
        return empty_means
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    return f"{value} {unit}".strip()


def load_budgets() -> dict[str, list[BudgetItem]]:
    """``{notebook: [BudgetItem, ...]}`` from ``thesis/budgets.yaml``; ValueError naming a bad entry."""
    source = resources.files("graspsr_lib.report").joinpath("thesis", BUDGETS_FILE)
    data = yaml.safe_load(source.read_text(encoding="utf-8"))
    if not isinstance(data, Mapping):
        raise ValueError(f"{source}: expected a mapping of notebook names")
    budgets: dict[str, list[BudgetItem]] = {}
    fields = set(BudgetItem.__dataclass_fields__)
    for notebook, items in data.items():
        parsed = []
        for index, item in enumerate(items or []):
            where = f"{source}, {notebook}[{index}]"
            if not isinstance(item, Mapping) or not {"quantity", "aspect", "thesis", "quote", "ours"} <= set(item):
                raise ValueError(f"{where}: expected quantity, aspect, thesis, quote and ours")
            unknown = sorted(set(item) - fields)
            if unknown:
                raise ValueError(f"{where}: unknown fields {unknown}; known: {sorted(fields)}")
            if item["aspect"] not in ASPECTS:
                raise ValueError(f"{where}: aspect {item['aspect']!r}, expected one of {ASPECTS}")
            parsed.append(BudgetItem(**{k: (str(v) if k != "thesis" else v) for k, v in item.items()}))
        budgets[str(notebook)] = parsed
    return budgets


def read_ours(results: NotebookResults, path: str) -> Any:
    """Our value at ``path`` (``parameters.X``, ``machine.X``, ``[count:]protocol.<output>.<key>``)."""
    count = path.startswith("count:")
    path = path.removeprefix("count:")
    if path.startswith("protocol."):
        output_name, _, key = path.removeprefix("protocol.").partition(".")
        entry = results.output(output_name)
        value = dotted(entry.get("protocol") or {}, key) if entry else None
    elif path.startswith(("parameters.", "machine.")):
        value = dotted(results.run, path)
    else:
        raise ValueError(f"budgets.yaml: ours path {path!r}: expected parameters.*, machine.* or protocol.*")
    if count:
        return len(value) if isinstance(value, (list, tuple)) else None
    return value


def _same(ours: Any, item: BudgetItem) -> bool:
    if ours is None or item.ours_unit != item.thesis_unit:
        return False
    if isinstance(item.thesis, (int, float)) and isinstance(ours, (int, float)) and not isinstance(ours, bool):
        return math.isclose(float(ours), float(item.thesis))
    return str(ours) == str(item.thesis)


def compare_budget(results: NotebookResults, items: list[BudgetItem]) -> list[Comparison]:
    """Each of ``items`` evaluated on ``results``."""
    comparisons = []
    for item in items:
        ours = read_ours(results, item.ours)
        comparisons.append(Comparison(item, ours, _same(ours, item)))
    return comparisons


def data_differences(entry: Mapping[str, Any]) -> list[str]:
    """The data sources of one output that are not the thesis's real data (``kind`` other than ``real``)."""
    return [f"{s['name']} ({s['kind']})" for s in entry.get("data_sources", [])
            if s.get("role") == "source" and s.get("kind") != "real"]


def comparability(entry: Mapping[str, Any] | None, comparisons: list[Comparison], *,
                  detailed: bool = False) -> str:
    """``"same data, protocol and budget"``, or ``"no: data (...), budget"`` naming what differs.

    ``entry`` is the manifest entry of the output a number comes from (its ``data_sources``: any source
    that is not ``real`` data differs from the thesis's), and ``comparisons`` its notebook's
    :func:`compare_budget` (protocol and budget items that differ). ``detailed`` lists each differing
    item with ours / thesis and each source; the short form names the aspects (the budget table has the
    details).
    """
    parts = []
    data = data_differences(entry or {})
    if data:
        parts.append("data (" + ", ".join(data) + ")" if detailed else "data")
    for aspect in ASPECTS:
        differing = [c.text() for c in comparisons if c.item.aspect == aspect and not c.same]
        if differing:
            parts.append(f"{aspect} (" + "; ".join(differing) + ")" if detailed else aspect)
    if not parts:
        return "same data, protocol and budget"
    return "no: " + ", ".join(parts)


def is_comparable(entry: Mapping[str, Any] | None, comparisons: list[Comparison]) -> bool:
    """True when :func:`comparability` finds nothing that differs."""
    return comparability(entry, comparisons) == "same data, protocol and budget"


@dataclass(frozen=True)
class CodeState:
    """Whether a notebook's results were produced by today's code: ``current`` and why not."""

    current: bool | None  # None: unknown (no fingerprint and no usable commit)
    basis: str  # "fingerprint" or "commit"
    reasons: tuple[str, ...]


def _git(*args: str) -> str | None:
    try:
        done = subprocess.run(["git", *args], cwd=paths.REPO_ROOT, capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return done.stdout if done.returncode == 0 else None


def code_state(results: NotebookResults) -> CodeState:
    """:class:`CodeState` of ``results``: by its recorded code fingerprint, else by its commit.

    With a fingerprint (``manifest.json`` key ``code``), the reasons are those of
    :func:`graspsr_lib.common.cache.staleness` (modules whose code changed, package versions). Without
    one, the library files of the run's commit modified or removed by ``HEAD`` (``git diff``) are the reasons,
    and the basis says that this is git history, not the code itself.
    """
    recorded = results.manifest.get(CODE_KEY)
    if isinstance(recorded, Mapping) and recorded.get("fingerprint"):
        record = {"format": KEY_FORMAT, "entries": recorded.get("entries") or [],
                  "inputs": {"code": recorded["fingerprint"], "packages": recorded.get("packages") or {}}}
        reasons = staleness(record)
        return CodeState(not reasons, "fingerprint", tuple(reasons))
    commit = dotted(results.run, "git.commit")
    head = (_git("rev-parse", "HEAD") or "").strip()
    if not commit or not head:
        return CodeState(None, "commit", ("no code fingerprint and no commit recorded",))
    if commit == head and not dotted(results.run, "git.dirty"):
        return CodeState(True, "commit", ())
    # Files the run's code had and that changed since (modules added later cannot have produced it).
    changed = _git("diff", "--name-only", "--diff-filter=MDR", commit, "HEAD", "--", "graspsr_lib")
    if changed is None:
        return CodeState(None, "commit", (f"commit {commit[:7]} is not in this repository",))
    files = [line for line in changed.splitlines() if line.endswith(".py")]
    dirty = ("the run's working tree had uncommitted changes",) if dotted(results.run, "git.dirty") else ()
    return CodeState(not files and not dirty, "commit", tuple(f"{f} changed" for f in files) + dirty)


def describe_device(results: NotebookResults) -> str:
    """The machine of the run as recorded in ``run.json``: the GPU, or the CPU model and core count."""
    machine = results.run.get("machine") or {}
    if machine.get("gpu"):
        return str(machine["gpu"])
    if machine.get("cpu_model"):
        return f"CPU, {machine.get('cpu_count', '?')} cores ({machine['cpu_model']})"
    return "not recorded"


def format_wall_time(seconds: float | None) -> str:
    """``"49 min"``, ``"1.8 h"`` or ``"16 s"`` for a wall time in seconds; ``"not recorded"`` for None."""
    if seconds is None:
        return "not recorded"
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"
