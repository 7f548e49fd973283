"""Benchmark records: ``results/benchmarks/<name>.json`` with the code and machine that produced them."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from graspsr_lib import paths
from graspsr_lib.common.atomic import atomic_write_text
from graspsr_lib.common.provenance import git_state, machine, package_versions


def write_benchmark(name: str, record: dict[str, Any]) -> Path:
    """Write ``record`` plus a ``provenance`` entry (git commit and dirty flag, packages, machine)."""
    if "provenance" in record:
        raise ValueError(f"benchmark {name!r}: 'provenance' is added by write_benchmark, not by the caller")
    out = paths.RESULTS_DIR / "benchmarks" / f"{name}.json"
    full = {**record, "provenance": {"git": git_state(), "packages": package_versions(), "machine": machine()}}
    atomic_write_text(out, json.dumps(full, indent=2, default=str) + "\n")
    return out
