"""Time the start-up of the ``graspsr`` command: ``graspsr --help`` and ``import graspsr_lib.runner.cli``.

Writes ``results/benchmarks/cli_startup.json``: wall seconds (median, min and max of ``--repeats`` fresh
processes, after one warm-up run that fills the OS file cache) of ``graspsr --help`` and of ``python -c
"import graspsr_lib.runner.cli"``, the peak resident memory of ``--help`` (MB), and which of the heavy
modules the import loaded (expected: none). The target (issue 10) is ``--help`` under 1.5 s on an idle
machine. Run: ``.venv/bin/python benchmarks/bench_cli_startup.py``.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

from graspsr_lib import paths
from graspsr_lib.common.benchmarks import write_benchmark
from graspsr_lib.common.roofline import limit_context

#: Modules ``import graspsr_lib.runner.cli`` must not load (each costs seconds or hundreds of MB).
HEAVY_MODULES: tuple[str, ...] = ("torch", "torchvision", "papermill", "scipy", "jupyter_client", "nbformat",
                                  "matplotlib", "pandas", "cv2", "numpy")
TARGET_HELP_S = 1.5


def _graspsr_command() -> list[str]:
    """The installed ``graspsr`` script beside this interpreter, else ``python -m graspsr_lib``."""
    script = Path(sys.executable).with_name("graspsr")
    if script.is_file():
        return [str(script)]
    found = shutil.which("graspsr")
    return [found] if found else [sys.executable, "-m", "graspsr_lib"]


def _time_runs(command: list[str], repeats: int) -> dict[str, float | int]:
    """Wall seconds of ``repeats`` runs of ``command`` (after one warm-up) and the children's peak RSS (MB)."""
    subprocess.run(command, cwd=paths.REPO_ROOT, capture_output=True, check=True)
    seconds = []
    for _ in range(repeats):
        start = time.perf_counter()
        subprocess.run(command, cwd=paths.REPO_ROOT, capture_output=True, check=True)
        seconds.append(time.perf_counter() - start)
    peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return {"seconds_median": statistics.median(seconds), "seconds_min": min(seconds),
            "seconds_max": max(seconds), "repeats": repeats, "peak_rss_mb_children": round(peak_kb / 1024, 1)}


def heavy_modules_loaded() -> list[str]:
    """Which of :data:`HEAVY_MODULES` a fresh ``import graspsr_lib.runner.cli`` loads (sorted)."""
    probe = "import sys, json, graspsr_lib.runner.cli; print(json.dumps(sorted(sys.modules)))"
    done = subprocess.run([sys.executable, "-c", probe], cwd=paths.REPO_ROOT, capture_output=True, text=True,
                          check=True)
    loaded = set(json.loads(done.stdout.splitlines()[-1]))
    return sorted(m for m in HEAVY_MODULES if m in loaded)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="timed runs of each command (>= 1)")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    help_command = _graspsr_command() + ["--help"]
    help_timing = _time_runs(help_command, args.repeats)
    import_timing = _time_runs([sys.executable, "-c", "import graspsr_lib.runner.cli"], args.repeats)
    heavy = heavy_modules_loaded()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    record = {
        "help": {"command": " ".join(Path(help_command[0]).name if i == 0 else part
                                     for i, part in enumerate(help_command)), **help_timing},
        "import_cli": {"command": 'python -c "import graspsr_lib.runner.cli"', **import_timing},
        "heavy_modules_imported": heavy,
        "target_help_s": TARGET_HELP_S,
        "meets_target": help_timing["seconds_median"] < TARGET_HELP_S and not heavy,
        "load_average_1min": load,
        "roofline": limit_context("fp32", threads=1),
        "roofline_note": "context only (start-up has no FLOPs): this CPU's capabilities and fp32 GEMM limit, "
                         "measured in this benchmark's process after the timed runs, never in the CLI's",
        "note": "the peak RSS is the largest of all child processes of this benchmark (the --help runs and "
                "the import runs)",
    }
    out = write_benchmark("cli_startup", record)
    print(f"graspsr --help: median {help_timing['seconds_median']:.3f} s "
          f"(min {help_timing['seconds_min']:.3f}, max {help_timing['seconds_max']:.3f})")
    print(f"import graspsr_lib.runner.cli: median {import_timing['seconds_median']:.3f} s")
    print(f"heavy modules imported: {heavy or 'none'}; 1-min load average {load}")
    print(f"wrote {paths.display_path(out)}")


if __name__ == "__main__":
    main()
