"""``graspsr cache ls`` / ``ls --diff`` / ``prune`` on a temporary cache with hand-made entries."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from graspsr_lib import paths
from graspsr_lib.common.cache import Cache, CacheKey, make_key
from graspsr_lib.runner import cli

ENTRY_MODULE = "graspsr_lib.runner.commands"


@pytest.fixture()
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Cache:
    monkeypatch.setenv(paths.CACHE_DIR_ENV, str(tmp_path / "cache"))
    return Cache(tmp_path / "cache")


def _entry(cache: Cache, kind: str, config: dict, payload: bytes = b"w" * 2_000_000) -> tuple[CacheKey, Path]:
    key = make_key(kind, entries=[ENTRY_MODULE], config=config, seeds={"seed": 0})

    def build(staged: Path, work: Path) -> None:
        (staged / "weights.bin").write_bytes(payload)

    folder, built = cache.get_or_build(key, build)
    assert built
    return key, folder


def _make_stale(folder: Path) -> None:
    """Pretend the entry was built by other code: change the recorded fingerprint of its entry module."""
    record = json.loads((folder / "key.json").read_text())
    record["inputs"]["code"][ENTRY_MODULE] = "0" * 64
    (folder / "key.json").write_text(json.dumps(record))


def test_ls_shows_kind_digest_size_age_and_status(cache: Cache, capsys) -> None:
    current, _ = _entry(cache, "toy_model", {"lr": 0.1})
    stale, stale_folder = _entry(cache, "toy_model/sub", {"lr": 0.2})
    _make_stale(stale_folder)
    assert cli.main(["cache", "ls"]) == 0
    lines = capsys.readouterr().out.splitlines()
    [current_line] = [line for line in lines if current.short in line]
    [stale_line] = [line for line in lines if stale.short in line]
    assert current_line.split()[0] == "toy_model" and current_line.endswith("current")
    assert " 2.0 MB " in current_line
    assert stale_line.split()[0] == "toy_model/sub"
    assert stale_line.endswith(f"stale: code of {ENTRY_MODULE} changed")


def test_ls_of_an_empty_cache(cache: Cache, capsys) -> None:
    assert cli.main(["cache", "ls"]) == 0
    assert "holds no entries" in capsys.readouterr().out


def test_diff_names_the_differing_key_inputs(cache: Cache, capsys) -> None:
    first, _ = _entry(cache, "toy_model", {"lr": 0.1, "epochs": 3})
    second, second_folder = _entry(cache, "toy_model", {"lr": 0.2, "epochs": 3})
    _make_stale(second_folder)
    assert cli.main(["cache", "ls", "--diff", first.digest[:6], second.digest[:8]]) == 0
    out = capsys.readouterr().out
    assert f"A: toy_model/{first.short}" in out and f"B: toy_model/{second.short}" in out
    differs = [line.split("differs: ")[1] for line in out.splitlines() if "differs: " in line]
    assert differs == ["code." + ENTRY_MODULE, "config.lr"]


def test_diff_refuses_unknown_or_ambiguous_prefixes(cache: Cache, capsys) -> None:
    first, _ = _entry(cache, "toy_model", {"lr": 0.1})
    assert cli.main(["cache", "ls", "--diff", first.digest[:8], "zzzz"]) == 2
    assert "no entry whose digest starts with 'zzzz'" in capsys.readouterr().err
    for n in range(2, 40):  # make a second entry share a first digit with the first one
        other, _ = _entry(cache, "toy_model", {"lr": 0.1, "n": n})
        if other.digest[0] == first.digest[0]:
            break
    assert cli.main(["cache", "ls", "--diff", first.digest[0], first.digest[:8]]) == 2
    assert "matches 2 entries" in capsys.readouterr().err


def test_prune_dry_run_lists_and_prune_removes_only_stale_entries(cache: Cache, capsys) -> None:
    current, current_folder = _entry(cache, "toy_model", {"lr": 0.1})
    stale, stale_folder = _entry(cache, "toy_model", {"lr": 0.2})
    _make_stale(stale_folder)
    assert cli.main(["cache", "prune", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert f"would remove toy_model/{stale.short}" in out and current.short not in out
    assert "would remove 1 stale entries" in out
    assert stale_folder.is_dir(), "a dry run removed an entry"
    assert cli.main(["cache", "prune"]) == 0
    assert f"removed toy_model/{stale.short}" in capsys.readouterr().out
    assert not stale_folder.exists() and (current_folder / "weights.bin").is_file()
    assert cache.lookup(current) == current_folder
