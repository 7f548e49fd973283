"""The before/after speed harness on a tiny temporary git repository (a slow and a fast commit)."""
from __future__ import annotations

import json
import subprocess
import tempfile
from pathlib import Path

import pytest

from graspsr_lib.common.speed import (
    SpeedError,
    compare_commits,
    median_interval,
    schedule,
    summarise,
    write_comparison,
)

SLOW_S, FAST_S = 0.06, 0.015
SETUP = "import os, mod\nassert os.environ['OMP_NUM_THREADS'] == '2', os.environ['OMP_NUM_THREADS']"


def _git(repo: Path, *args: str) -> str:
    done = subprocess.run(["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@example.org", *args],
                          capture_output=True, text=True, check=True)
    return done.stdout.strip()


def _write_module(repo: Path, seconds: float) -> None:
    (repo / "mod.py").write_text(f"import time\n\n\ndef work():\n    time.sleep({seconds})\n")


@pytest.fixture()
def repo(tmp_path: Path) -> Path:
    """A git repository: commit 1 where ``mod.work`` sleeps SLOW_S, commit 2 (HEAD) where it sleeps FAST_S."""
    root = tmp_path / "repo"
    root.mkdir()
    _git(root, "init", "-q")
    (root / ".gitignore").write_text("__pycache__/\n")
    _write_module(root, SLOW_S)
    _git(root, "add", ".")
    _git(root, "commit", "-q", "-m", "slow work")
    _write_module(root, FAST_S)
    _git(root, "commit", "-q", "-am", "fast work")
    return root


@pytest.fixture()
def private_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Every temporary folder the harness makes lands here, so the test can see it is gone afterwards."""
    folder = tmp_path / "tmp"
    folder.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(folder))
    return folder


def _compare(repo: Path, **kwargs):
    options = {"rounds": 6, "threads": 2, "setup": SETUP, "repeats": 1, "warmup": 0, "check_module": "mod",
               "repo": repo, "timeout_s": 60.0}
    return compare_commits("HEAD~1", "mod.work()", **{**options, **kwargs})


def test_faster_commit_has_ratio_below_one_and_both_commits_named(repo: Path, private_tmp: Path) -> None:
    result = _compare(repo)
    assert result["before"]["commit"] == _git(repo, "rev-parse", "HEAD~1")
    assert result["after"]["commit"] == _git(repo, "rev-parse", "HEAD")
    assert len(result["before"]["commit"]) == 40 and result["before"]["subject"] == "slow work"
    assert result["after"]["dirty"] is False and result["commits_between"] == 1
    times = result["times"]
    assert len(times["before_s"]) == len(times["after_s"]) == 6
    assert min(times["before_s"]) >= SLOW_S and min(times["after_s"]) >= FAST_S
    summary = result["summary"]
    assert summary["ratio_after_over_before"]["of_medians"] < 0.6
    assert summary["ratio_after_over_before"]["per_round_q3"] < 1.0
    assert summary["verdict"] == "after faster"
    interval = summary["ratio_after_over_before"]["per_round_median_interval"]
    assert interval[0] <= interval[1] < 1.0
    assert result["threads"] == 2 and result["rounds"] == 6
    assert "avx2" in result["cpu_capabilities"] and "default_precision" in result["cpu_capabilities"]
    json.dumps(result)  # JSON-able as it stands
    # the worktree is gone: git knows only the main tree, and no temporary folder is left
    assert _git(repo, "worktree", "list", "--porcelain").count("worktree ") == 1
    assert list(private_tmp.iterdir()) == []


def test_rounds_interleave_in_time(repo: Path, private_tmp: Path) -> None:
    result = _compare(repo, rounds=4)
    runs = result["runs"]
    assert [run["version"] for run in runs] == ["before", "after", "after", "before",
                                                "before", "after", "after", "before"]
    assert [run["round"] for run in runs] == [0, 0, 1, 1, 2, 2, 3, 3]
    starts = [run["started_s"] for run in runs]
    assert starts == sorted(starts) and len(set(starts)) == len(starts)
    assert result["schedule"] == [["before", "after"], ["after", "before"]] * 2


def test_dirty_slower_working_tree(repo: Path, private_tmp: Path) -> None:
    _write_module(repo, 2 * SLOW_S)  # uncommitted: after is now slower than before
    result = _compare(repo, rounds=6, order="random", seed=3)
    assert result["after"]["dirty"] is True and result["after"]["changed_files"] == ["mod.py"]
    assert result["after"]["commit"] == _git(repo, "rev-parse", "HEAD")
    assert result["summary"]["ratio_after_over_before"]["of_medians"] > 1.5
    assert result["summary"]["verdict"] == "after slower"
    assert result["schedule"] == [list(pair) for pair in schedule(6, "random", 3)]


def test_script_statement(repo: Path, private_tmp: Path, tmp_path: Path) -> None:
    script = tmp_path / "bench.py"
    script.write_text("import sys, mod\nassert sys.argv[1:] == ['--n', '1'], sys.argv\nmod.work()\n")
    result = compare_commits("HEAD~1", script, rounds=6, threads=1, repeats=1, warmup=0, check_module="mod",
                             repo=repo, script_args=["--n", "1"])
    assert result["statement"] is None and result["script"] == "bench.py"
    assert result["summary"]["verdict"] == "after faster"


def test_module_from_another_tree_is_refused(repo: Path, private_tmp: Path) -> None:
    with pytest.raises(SpeedError, match="json was imported from"):
        _compare(repo, rounds=1, check_module="json")
    assert list(private_tmp.iterdir()) == []
    assert _git(repo, "worktree", "list", "--porcelain").count("worktree ") == 1


def test_failing_statement_names_round_and_error(repo: Path, private_tmp: Path) -> None:
    with pytest.raises(SpeedError, match=r"(?s)round 1 of 1, before .*ZeroDivisionError"):
        compare_commits("HEAD~1", "1 / 0", rounds=1, threads=1, repo=repo, check_module=None, warmup=0)
    assert list(private_tmp.iterdir()) == []


def test_unknown_ref_and_bad_settings(repo: Path) -> None:
    with pytest.raises(SpeedError, match="no_such_ref"):
        compare_commits("no_such_ref", "pass", rounds=1, threads=1, repo=repo)
    with pytest.raises(ValueError, match="rounds=0"):
        compare_commits("HEAD~1", "pass", rounds=0, threads=1, repo=repo)
    with pytest.raises(ValueError, match="threads"):
        compare_commits("HEAD~1", "pass", rounds=1, threads=0, repo=repo)


def test_schedule_orders() -> None:
    assert schedule(3, "alternate", 0) == [("before", "after"), ("after", "before"), ("before", "after")]
    shuffled = schedule(40, "random", 7)
    assert shuffled == schedule(40, "random", 7)
    assert set(shuffled) == {("before", "after"), ("after", "before")}
    assert shuffled != schedule(40, "random", 8)
    with pytest.raises(ValueError, match="order"):
        schedule(2, "sometimes", 0)  # type: ignore[arg-type]


def test_summarise_numbers() -> None:
    summary = summarise([1.0, 2.0, 3.0, 4.0, 5.0], [2.0, 4.0, 6.0, 8.0, 10.0])
    assert summary["before"] == {"median_s": 3.0, "best_s": 1.0, "q1_s": 2.0, "q3_s": 4.0, "iqr_s": 2.0}
    ratio = summary["ratio_after_over_before"]
    assert ratio["of_medians"] == 2.0 and ratio["of_bests"] == 2.0 and ratio["per_round"] == [2.0] * 5
    assert summary["speedup_of_medians"] == 0.5
    assert summary["verdict"] == "too few rounds" and ratio["per_round_median_interval"] is None
    slower = summarise([1.0] * 6, [1.1, 1.3, 1.2, 1.05, 1.4, 1.2])
    assert slower["verdict"] == "after slower"
    assert slower["ratio_after_over_before"]["per_round_median_interval"] == pytest.approx([1.05, 1.4])
    # quartiles wholly below 1, but one round of six above: the sign test cannot call it
    mixed = summarise([1.0] * 6, [0.8, 0.85, 0.9, 0.9, 0.92, 1.05])
    assert mixed["ratio_after_over_before"]["per_round_q3"] < 1.0
    assert mixed["verdict"] == "within noise"
    with pytest.raises(ValueError, match="one time per round"):
        summarise([1.0], [1.0, 2.0])
    with pytest.raises(ValueError, match="positive"):
        summarise([1.0], [0.0])


def test_median_interval_coverage() -> None:
    assert median_interval([3.0, 1.0, 2.0, 5.0, 4.0]) is None  # [min, max] of 5 covers only 94%
    assert median_interval([6.0, 1.0, 2.0, 5.0, 4.0, 3.0]) == (1.0, 6.0)  # 96.9%
    assert median_interval([float(v) for v in range(9)]) == (1.0, 7.0)  # 2nd and 8th of 9: 96.1%
    assert median_interval([float(v) for v in range(8)]) == (0.0, 7.0)  # 2nd and 7th of 8 would be 93%


def test_write_comparison(repo: Path, private_tmp: Path, tmp_path: Path) -> None:
    result = _compare(repo, rounds=1)
    out = write_comparison("example", result, out_dir=tmp_path / "out")
    written = json.loads(out.read_text())
    assert out == tmp_path / "out" / "example.json"
    assert written["before"]["commit"] == result["before"]["commit"]
    assert {"git", "packages", "machine"} <= set(written["provenance"])
    cases = write_comparison("cases", {"what": "two", "cases": {"a": result, "b": result}}, out_dir=tmp_path / "out")
    assert set(json.loads(cases.read_text())["cases"]) == {"a", "b"}
    with pytest.raises(ValueError, match="compare_commits result"):
        write_comparison("bad", {"seconds": 1.0}, out_dir=tmp_path / "out")
    with pytest.raises(ValueError, match="plain file stem"):
        write_comparison("../escape", result, out_dir=tmp_path / "out")
