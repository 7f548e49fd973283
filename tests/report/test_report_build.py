"""``graspsr report``: folder-swap recovery before reading, no report for a missing profile, failed attempts
newer than the published results are stated; the kernel's parent watch starts under the runner."""
from __future__ import annotations

import json
import os
from pathlib import Path

import pandas as pd
import pytest

from graspsr_lib.report import run as run_module
from graspsr_lib.report.build import latest_failures, recover_published, report_markdown
from graspsr_lib.report.layout import notebook_lock_path
from graspsr_lib.report.run import RUN_FILE, Run, open_run
from graspsr_lib.runner import cli
from tests.lock_holder import lock_held_elsewhere
from tests.runner.toys import toy_notebooks


def _publish(profile_dir: Path, notebook: str = "01_toy") -> Path:
    run = Run(notebook, "toyp", profile_dir / notebook, {}, {})
    run.output_dir.mkdir(parents=True)
    run.write_table(pd.DataFrame({"a": [1]}), "toy_table", caption="the toy table", thesis_ref="Table 2.1")
    run.finish()
    return run.output_dir


@pytest.fixture()
def notebooks(tmp_path: Path) -> Path:
    return toy_notebooks(tmp_path / "notebooks")


def _report(tmp_path: Path, notebooks: Path, profile: str = "toyp") -> int:
    return cli.main(["report", "--profile", profile, "--results-dir", str(tmp_path / "results"),
                     "--notebooks-dir", str(notebooks)])


def test_report_recovers_an_interrupted_folder_swap(tmp_path: Path, notebooks: Path, capsys) -> None:
    profile_dir = tmp_path / "results" / "toyp"
    published = _publish(profile_dir)
    os.replace(published, profile_dir / ".01_toy.old")  # a kill between the two renames of replace_folder
    assert _report(tmp_path, notebooks) == 0
    md = (profile_dir / "REPORT.md").read_text()
    assert "Not run" not in md and "### Table 2.1: [toy_table](01_toy/toy_table.csv)" in md
    assert (published / "manifest.json").is_file() and not (profile_dir / ".01_toy.old").exists()


def test_report_leaves_the_swap_of_a_running_notebook_alone(tmp_path: Path) -> None:
    profile_dir = tmp_path / "results" / "toyp"
    published = _publish(profile_dir)
    aside = profile_dir / ".01_toy.old"
    os.replace(published, aside)  # a run between the two renames of replace_folder, holding its lock
    lock = notebook_lock_path(profile_dir, "01_toy")
    with lock_held_elsewhere(lock):
        assert recover_published(profile_dir, ["01_toy"]) == ["01_toy"]
        assert aside.is_dir() and not published.exists()
    assert recover_published(profile_dir, ["01_toy"]) == []
    assert (published / "manifest.json").is_file() and not aside.exists()


def test_report_of_an_unknown_profile_is_refused_and_creates_nothing(tmp_path: Path, notebooks: Path,
                                                                   capsys) -> None:
    (tmp_path / "results").mkdir()
    assert _report(tmp_path, notebooks, "nosuch") == 2
    err = capsys.readouterr().err
    assert err.startswith("graspsr: error: no results folder") and "nosuch" in err and "no profile" in err
    assert list((tmp_path / "results").iterdir()) == []
    assert _report(tmp_path, notebooks, "smoke") == 2
    assert "graspsr reproduce --profile smoke" in capsys.readouterr().err
    assert not (tmp_path / "results" / "smoke").exists()


def test_report_says_when_the_latest_attempt_failed(tmp_path: Path, notebooks: Path) -> None:
    profile_dir = tmp_path / "results" / "toyp"
    published = _publish(profile_dir)
    failed = profile_dir / "failed" / "01_toy.ipynb"
    failed.parent.mkdir()
    failed.write_text("{}")
    os.utime(published / "manifest.json", (1_700_000_000, 1_700_000_000))  # 2023-11-14 22:13:20 UTC
    os.utime(failed, (1_700_003_600, 1_700_003_600))  # one hour later
    assert _report(tmp_path, notebooks) == 0
    md = (profile_dir / "REPORT.md").read_text()
    assert ("- `01_toy`: the latest attempt failed at 2023-11-14 23:13:20 UTC (executed copy "
            "`failed/01_toy.ipynb`); the results shown are older, from the run of 2023-11-14 22:13:20 UTC") in md
    assert "### Table 2.1: [toy_table](01_toy/toy_table.csv)" in md


def test_an_older_failed_copy_is_not_reported(tmp_path: Path) -> None:
    profile_dir = tmp_path / "toyp"
    published = _publish(profile_dir)
    failed = profile_dir / "failed" / "01_toy.ipynb"
    failed.parent.mkdir()
    failed.write_text("{}")
    os.utime(failed, (1_700_000_000, 1_700_000_000))
    assert latest_failures(profile_dir, ["01_toy"]) == {}
    assert "latest attempt failed" not in report_markdown("toyp", profile_dir, ["01_toy"])
    assert published.is_dir()


def test_a_failure_without_earlier_results_is_reported(tmp_path: Path) -> None:
    failed = tmp_path / "failed" / "02_x.ipynb"
    failed.parent.mkdir()
    failed.write_text("{}")
    [note] = latest_failures(tmp_path, ["01_toy", "02_x"]).values()
    assert "no results of an earlier run" in note


def test_open_run_starts_the_parent_watch_only_under_the_runner(tmp_path: Path,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[bool] = []
    monkeypatch.setattr(run_module, "exit_with_parent", lambda: calls.append(True))
    staging = tmp_path / "staging"
    staging.mkdir()
    (staging / RUN_FILE).write_text(json.dumps({"notebook": "01_toy", "profile": "p", "parameters": {},
                                                "data_roles": {}}))
    open_run("01_toy", str(staging), "p")
    assert calls == [True]
    monkeypatch.setattr(run_module.paths, "RESULTS_DIR", tmp_path / "results")
    open_run("01_toy", "", "p")
    assert calls == [True], "an interactive run must not watch its parent"
