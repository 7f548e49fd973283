"""paths: a bad GRASPSR_CACHE_DIR is a clear error; display_path never writes an absolute path."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from graspsr_lib import paths


def test_cache_dir_that_is_a_file_names_the_variable_and_the_path(tmp_path: Path,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    not_a_folder = tmp_path / "cache.txt"
    not_a_folder.write_text("x")
    monkeypatch.setenv(paths.CACHE_DIR_ENV, str(not_a_folder))
    with pytest.raises(paths.PathSettingError, match=rf"\$GRASPSR_CACHE_DIR {not_a_folder} is a file, not a folder"):
        paths.cache_dir()
    assert issubclass(paths.PathSettingError, FileNotFoundError)  # what the CLI reports without a traceback


def test_cache_dir_that_cannot_be_created_names_the_variable_and_the_path(tmp_path: Path,
                                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "file").write_text("x")
    below_a_file = tmp_path / "file" / "cache"
    monkeypatch.setenv(paths.CACHE_DIR_ENV, str(below_a_file))
    with pytest.raises(paths.PathSettingError, match=rf"\$GRASPSR_CACHE_DIR {below_a_file} cannot be created"):
        paths.cache_dir()


def test_cache_dir_is_created_when_absent(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(paths.CACHE_DIR_ENV, str(tmp_path / "new" / "cache"))
    assert paths.cache_dir() == (tmp_path / "new" / "cache").resolve() and (tmp_path / "new" / "cache").is_dir()


def test_data_dir_that_is_a_file_names_the_option(tmp_path: Path) -> None:
    (tmp_path / "f").write_text("x")
    with pytest.raises(FileNotFoundError, match=r"data-dir .*f is a file, not a folder"):
        paths.data_dir(tmp_path / "f")


def test_display_path_of_a_cache_entry_is_its_cache_key_wherever_the_cache_is(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(paths.CACHE_DIR_ENV, str(tmp_path / "elsewhere"))
    entry = tmp_path / "elsewhere" / "rendered_cornell" / "d61910086eaf"
    assert paths.display_path(entry) == "cache:rendered_cornell/d61910086eaf"
    assert not (tmp_path / "elsewhere").exists()  # displaying a path creates nothing
    monkeypatch.delenv(paths.CACHE_DIR_ENV)  # the default cache, inside the repository, is shown the same way
    assert paths.display_path(paths.DEFAULT_DATA_DIR / "cache" / "sr_modules" / "ab12") == "cache:sr_modules/ab12"


def test_display_path_inside_the_repository_and_beside_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(paths.CACHE_DIR_ENV, str(tmp_path / "cache"))
    assert paths.display_path(paths.RESULTS_DIR / "default" / "01_datasets") == "results/default/01_datasets"
    assert paths.display_path(paths.REPO_ROOT) == "."
    repo = tmp_path / "work" / "graspsr"
    monkeypatch.setattr(paths, "REPO_ROOT", repo)
    assert paths.display_path(tmp_path / "work" / "shared" / "data") == "../shared/data"


def test_display_path_outside_repository_and_cache_is_never_absolute(tmp_path: Path,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(paths.CACHE_DIR_ENV, str(tmp_path / "cache"))
    monkeypatch.setattr(paths, "REPO_ROOT", tmp_path / "a" / "b" / "repo")
    outside = tmp_path / "x" / "DIV2K"
    shown = paths.display_path(outside)
    assert shown == "<outside>/DIV2K"
    assert not os.path.isabs(shown) and str(tmp_path) not in shown
    # A repository directly under the file-system root: its parent is not shown as "../".
    monkeypatch.setattr(paths, "REPO_ROOT", Path("/graspsr-checkout"))
    assert paths.display_path(outside) == "<outside>/DIV2K"


def test_kernel_path_stays_openable(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(paths.CACHE_DIR_ENV, str(tmp_path / "cache"))
    assert paths.kernel_path(paths.RESULTS_DIR / "smoke") == "results/smoke"
    monkeypatch.setattr(paths, "REPO_ROOT", tmp_path / "a" / "repo")
    assert paths.kernel_path(tmp_path / "x" / "DIV2K") == str((tmp_path / "x" / "DIV2K").resolve())
    assert paths.kernel_path(tmp_path / "a" / "shared") == "../shared"


def test_display_path_under_a_data_dir_set_by_the_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(paths.CACHE_DIR_ENV, str(tmp_path / "cache"))
    monkeypatch.setattr(paths, "REPO_ROOT", tmp_path / "a" / "b" / "repo")
    monkeypatch.setenv(paths.DATA_DIR_ENV, str(tmp_path / "datasets"))
    monkeypatch.setenv(paths.REFERENCE_DIR_ENV, str(tmp_path / "ref"))
    assert paths.display_path(tmp_path / "datasets" / "cornell" / "01" / "pcd0100r.png") == \
        "data-dir:cornell/01/pcd0100r.png"
    assert paths.display_path(tmp_path / "ref" / "sr" / "Set5") == "reference-dir:sr/Set5"
