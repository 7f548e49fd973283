"""Tiny notebooks and profiles for the runner tests (written as .ipynb JSON into a temp folder)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from graspsr_lib import paths

RUNNER_CELL = '''profile: str = "default"  # profile name (set by the runner)
output_dir: str = ""  # staging folder (set by the runner)
data_dir: str = ""  # real datasets (set by the runner)
reference_dir: str = ""  # reference subsets (set by the runner)
dry_run: bool = False  # dry run (set by the runner)
'''

DECLARED_PARAMETERS = '''seed: int = 0  # seed of the toy [>= 0]
n_rows: int = 3  # rows of the toy table [>= 1]
fraction: float = 0.5  # a share [0, 1]
scale: float = 1.5  # any finite float
mode: str = "fast"  # how to run [one of: fast, slow]
counts: list = [1, 2]  # sample counts [each >= 1]
sleep_s: float = 0.0  # seconds to wait before writing [>= 0]
pid_file: str = ""  # where the kernel writes its pid (empty: nowhere)
'''

SLOW_BODY = '''import os
import time
from pathlib import Path

import pandas as pd

from graspsr_lib.report.run import open_run

run = open_run("01_toy", output_dir, profile)
run.set_seed(seed)
if pid_file:
    Path(pid_file).write_text(str(os.getpid()))
run.record_source("toy", role="source", kind="embedded", root=None)
run.write_table(pd.DataFrame({"i": list(range(n_rows))}), "first", caption="first table")
time.sleep(sleep_s)
run.write_table(pd.DataFrame({"seed": [seed] * n_rows}), "second", caption="second table")
run.finish()
'''


def write_notebook(path: Path, parameters: str, body: str) -> Path:
    """A minimal nbformat-4 notebook: a markdown cell, the tagged parameters cell, one code cell."""
    def cell(kind: str, source: str, tags: list[str] | None = None) -> dict:
        record: dict = {"cell_type": kind, "metadata": {"tags": tags} if tags else {}, "source": source}
        if kind == "code":
            record.update(execution_count=None, outputs=[])
        return record

    notebook = {"nbformat": 4, "nbformat_minor": 5,
                "metadata": {"kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"}},
                "cells": [cell("markdown", "# toy"), cell("code", RUNNER_CELL + parameters, ["parameters"]),
                          cell("code", body)]}
    for index, item in enumerate(notebook["cells"]):
        item["id"] = f"cell-{index}"
    path.write_text(json.dumps(notebook, indent=1))
    return path


def toy_notebooks(folder: Path, body: str = SLOW_BODY) -> Path:
    """``folder`` holding ``01_toy.ipynb`` with :data:`DECLARED_PARAMETERS`; returns ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    write_notebook(folder / "01_toy.ipynb", DECLARED_PARAMETERS, body)
    return folder


def toy_profile(path: Path, values: str = "") -> Path:
    """A profile file at ``path`` (its stem is the profile name) setting ``values`` for ``01_toy``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("description: a toy profile\nnotebooks:\n  01_toy:\n" + (values or "    n_rows: 2\n"))
    return path


def graspsr(*args: str, **popen) -> subprocess.Popen:
    """Start ``python -m graspsr_lib ARGS`` in the repository root (a real, separate process)."""
    return subprocess.Popen([sys.executable, "-m", "graspsr_lib", *args], cwd=paths.REPO_ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **popen)
