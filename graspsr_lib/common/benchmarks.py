"""Benchmark records: ``results/benchmarks/<name>.json`` with the code and machine that produced them."""
from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from graspsr_lib import paths
from graspsr_lib.common.atomic import atomic_write_text
from graspsr_lib.common.provenance import git_state, machine, package_versions


def write_benchmark(name: str, record: Mapping[str, Any], *, out_dir: Path | None = None) -> Path:
    """Write ``record`` plus a ``provenance`` entry (git commit and dirty flag, packages, machine, CPU
    capabilities) to ``<out_dir>/<name>.json`` (default ``results/benchmarks/``), atomically."""
    if not name or "/" in name or name.startswith("."):
        raise ValueError(f"benchmark name {name!r}: expected a plain file stem such as 'sr_speed'")
    if "provenance" in record:
        raise ValueError(f"benchmark {name!r}: 'provenance' is added by write_benchmark, not by the caller")
    out = (paths.RESULTS_DIR / "benchmarks" if out_dir is None else Path(out_dir)) / f"{name}.json"
    full = {**record, "provenance": {"git": git_state(), "packages": package_versions(), "machine": machine()}}
    atomic_write_text(out, json.dumps(full, indent=2, default=str) + "\n")
    return out
