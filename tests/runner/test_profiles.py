"""Profiles are names or explicit files; results always go under --results-dir; duplicate YAML keys refused."""
from __future__ import annotations

import json
from pathlib import Path

import papermill
import pytest

from graspsr_lib import paths
from graspsr_lib.runner import cli
from graspsr_lib.runner import notebooks as nbs
from graspsr_lib.runner.profiles import check_profile_name, load_profile, load_profile_file, load_yaml_unique
from tests.runner.toys import toy_notebooks, toy_profile


@pytest.mark.parametrize("name", ["/abs/x", "../profiles/smoke", "smoke.yaml", "./smoke", "sub/smoke"])
def test_a_path_given_to_profile_is_refused_pointing_to_profile_file(name: str) -> None:
    with pytest.raises(nbs.NotebookError, match="looks like a path.*use --profile-file PATH"):
        load_profile(name)


@pytest.mark.parametrize("name", ["Smoke", "my profile", "a.b", ""])
def test_profile_names_are_lower_case_words(name: str) -> None:
    with pytest.raises(nbs.NotebookError):
        check_profile_name(name)
    assert check_profile_name("smoke-2_b") == "smoke-2_b"


def test_unknown_profile_names_the_available_ones() -> None:
    with pytest.raises(nbs.NotebookError, match=r"unknown profile 'nosuch'.*available: \[.*'smoke'"):
        load_profile("nosuch")


def test_profile_file_takes_its_stem_as_name(tmp_path: Path) -> None:
    profile = load_profile_file(toy_profile(tmp_path / "elsewhere" / "mine.yaml"))
    assert profile.name == "mine" and profile.notebooks == {"01_toy": {"n_rows": 2}}
    with pytest.raises(nbs.NotebookError, match="--profile-file .*name 'Bad Name'"):
        load_profile_file(toy_profile(tmp_path / "Bad Name.yaml"))
    with pytest.raises(nbs.NotebookError, match="no such file"):
        load_profile_file(tmp_path / "absent.yaml")


@pytest.mark.parametrize(("text", "line", "key"), [
    ("description: a\nnotebooks: {}\ndescription: b\n", 3, "description"),
    ("notebooks:\n  01_toy:\n    n_rows: 2\n  01_toy:\n    n_rows: 9\n", 4, "01_toy"),
    ("notebooks:\n  01_toy:\n    n_rows: 2\n    seed: 1\n    n_rows: 9\n", 5, "n_rows"),
])
def test_duplicate_keys_are_refused_naming_file_line_and_key(tmp_path: Path, text: str, line: int,
                                                             key: str) -> None:
    path = tmp_path / "dup.yaml"
    path.write_text(text)
    with pytest.raises(nbs.NotebookError, match=rf"dup.yaml: line {line}: duplicate key '{key}'"):
        load_profile_file(path)


def test_the_unique_key_loader_is_still_a_safe_loader() -> None:
    assert load_yaml_unique("a: [1, 2]\nb: {c: .inf}\n", "x") == {"a": [1, 2], "b": {"c": float("inf")}}
    with pytest.raises(Exception, match="could not determine a constructor"):
        load_yaml_unique("a: !!python/object/apply:os.system ['true']\n", "x")


def test_repository_profiles_have_no_duplicate_keys() -> None:
    for path in sorted(paths.PROFILES_DIR.glob("*.yaml")):
        load_profile_file(path)


def test_cli_refuses_a_profile_path_with_exit_status_2(capsys) -> None:
    assert cli.main(["run", "01", "--profile", "../profiles/smoke"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("graspsr: error: --profile '../profiles/smoke' looks like a path") and "--profile-file" in err


def test_results_of_a_profile_file_go_under_results_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    notebooks = toy_notebooks(tmp_path / "notebooks")
    profile = toy_profile(tmp_path / "elsewhere" / "mine.yaml")
    results = tmp_path / "results"
    code = cli.main(["run", "01_toy", "--notebooks-dir", str(notebooks), "--profile-file", str(profile),
                     "--no-reference", "--results-dir", str(results)])
    assert code == 0
    run = json.loads((results / "mine" / "01_toy" / "run.json").read_text())
    assert run["profile"] == "mine" and run["parameters"]["n_rows"] == 2
    assert sorted(p.name for p in (tmp_path / "elsewhere").iterdir()) == ["mine.yaml"], "wrote beside the profile"
    assert (results / "mine" / "REPORT.md").is_file()
    assert not any((results / "mine" / ".staging").iterdir())


def test_results_dir_that_is_a_file_is_a_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                     capsys) -> None:
    monkeypatch.setattr(papermill, "execute_notebook", lambda *a, **k: pytest.fail("a kernel was started"))
    notebooks = toy_notebooks(tmp_path / "notebooks")
    blocker = tmp_path / "results.txt"
    blocker.write_text("not a folder")
    args = ["--notebooks-dir", str(notebooks), "--profile-file", str(toy_profile(tmp_path / "p.yaml")),
            "--no-reference"]
    assert cli.main(["run", "01_toy", *args, "--results-dir", str(blocker)]) == 2
    assert f"--results-dir {blocker} is a file; expected a folder" in capsys.readouterr().err
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "p").write_text("a file where the profile's folder goes")
    assert cli.main(["run", "01_toy", *args, "--results-dir", str(tmp_path / "results")]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err


def test_a_profile_file_named_like_a_shipped_profile_is_refused(tmp_path: Path) -> None:


    copy = tmp_path / "default.yaml"
    copy.write_text((paths.PROFILES_DIR / "default.yaml").read_text())
    with pytest.raises(nbs.NotebookError, match=r"name 'default' is that of the profile .*default\.yaml.*rename"):
        load_profile_file(copy)
    assert load_profile_file(paths.PROFILES_DIR / "smoke.yaml").name == "smoke"  # the shipped file itself
