"""Runs cannot corrupt each other (a per-notebook lock, per-run staging) and the kernel dies with the runner.

Real processes: ``python -m graspsr_lib run`` on a tiny notebook in a temporary notebooks folder.
"""
from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest

from graspsr_lib.runner import execute
from tests.runner.toys import graspsr, toy_notebooks, toy_profile


def _wait_for(condition, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.1)


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state not in ("Z", "X")


@pytest.fixture()
def setup(tmp_path: Path) -> dict:
    notebooks = toy_notebooks(tmp_path / "notebooks")
    profile = toy_profile(tmp_path / "toyp.yaml")
    results = tmp_path / "results"
    common = ["run", "01_toy", "--notebooks-dir", str(notebooks), "--profile-file", str(profile),
              "--no-reference", "--results-dir", str(results)]
    return {"common": common, "profile_dir": results / "toyp", "tmp": tmp_path}


def test_a_second_run_of_a_running_notebook_is_refused_and_the_first_publishes_whole(setup: dict) -> None:
    lock = execute.notebook_lock_path(setup["profile_dir"], "01_toy")
    first = graspsr(*setup["common"], "-p", "seed", "5", "-p", "sleep_s", "6")
    try:
        _wait_for(lambda: lock.is_file() and lock.read_text().strip() == str(first.pid), 60, "the first run's lock")
        second = graspsr(*setup["common"], "-p", "seed", "6")
        out, err = second.communicate(timeout=60)
        assert first.poll() is None, "the first run ended before the second was refused: test inconclusive"
        assert second.returncode == 2, (out, err)
        assert err.startswith("graspsr: error: notebook 01_toy in results folder "), err
        assert f"in use by process {first.pid}" in err and "toyp" in err
        assert "Traceback" not in err and "Errno" not in err
        out, err = first.communicate(timeout=240)
    finally:
        if first.poll() is None:
            first.kill()
    assert first.returncode == 0, err
    published = setup["profile_dir"] / "01_toy"
    manifest = json.loads((published / "manifest.json").read_text())
    listed = [f for o in manifest["outputs"] for f in o["files"]] + [f"{o['name']}.provenance.json"
                                                                     for o in manifest["outputs"]]
    assert listed and all((published / f).is_file() for f in listed), "the manifest lists a missing file"
    assert json.loads((published / "run.json").read_text())["parameters"]["seed"] == 5
    for name in ("first", "second"):
        assert json.loads((published / f"{name}.provenance.json").read_text())["seeds"] == {"seed": 5}
    assert "5" in (published / "second.csv").read_text() and "6" not in (published / "second.csv").read_text()
    assert not any((setup["profile_dir"] / ".staging").iterdir()), "staging left behind"


def test_sigkill_of_the_runner_ends_its_kernel(setup: dict) -> None:
    pid_file = setup["tmp"] / "kernel.pid"
    runner = graspsr(*setup["common"], "-p", "sleep_s", "120", "-p", "pid_file", str(pid_file))
    try:
        _wait_for(lambda: pid_file.is_file() and pid_file.read_text().strip(), 120, "the kernel's pid")
        kernel = int(pid_file.read_text())
        assert _alive(kernel)
        os.kill(runner.pid, signal.SIGKILL)
        runner.wait(timeout=10)
        _wait_for(lambda: not _alive(kernel), 10, f"kernel {kernel} to exit after its runner was killed")
    finally:
        if runner.poll() is None:
            runner.kill()
    # The lock died with its holder and the leftover staging is cleared by the next run.
    assert any((setup["profile_dir"] / ".staging").iterdir())
    rerun = graspsr(*setup["common"], "-p", "seed", "3")
    out, err = rerun.communicate(timeout=240)
    assert rerun.returncode == 0, err
    assert json.loads((setup["profile_dir"] / "01_toy" / "run.json").read_text())["parameters"]["seed"] == 3
    assert not any((setup["profile_dir"] / ".staging").iterdir())
