"""The model cache: keys, entries, concurrent writers, staleness and pruning."""
from __future__ import annotations

import json
import multiprocessing
import time
from pathlib import Path

import pytest

from graspsr_lib.common import cache as cache_mod
from graspsr_lib.common.cache import Cache, key_differences, list_entries, make_key, prune, staleness

ENTRY = ["graspsr_lib.grasp.rectangles"]


def _key(**config):
    return make_key("detector", entries=ENTRY, config={"lr": 1e-3, **config}, files={"a.png": "00"},
                    seeds={"seed": 0})


def test_key_depends_on_every_input():
    base = _key()
    assert _key().digest == base.digest
    assert _key(lr=2e-3).digest != base.digest
    assert make_key("detector", entries=ENTRY, config={"lr": 1e-3}, files={"a.png": "01"},
                    seeds={"seed": 0}).digest != base.digest
    assert make_key("detector", entries=ENTRY, config={"lr": 1e-3}, files={"a.png": "00"},
                    seeds={"seed": 1}).digest != base.digest
    assert make_key("detector", entries=["graspsr_lib.grasp.metric"], config={"lr": 1e-3},
                    files={"a.png": "00"}, seeds={"seed": 0}).digest != base.digest
    assert make_key("sr_module", entries=ENTRY, config={"lr": 1e-3}, files={"a.png": "00"},
                    seeds={"seed": 0}).digest != base.digest
    assert "torch" in base.inputs["packages"] and "graspsr_lib.grasp.rectangles" in base.inputs["code"]


def test_key_refuses_non_finite_and_foreign_values():
    with pytest.raises(ValueError, match="config.lr"):
        _key(lr=float("nan"))
    with pytest.raises(TypeError, match="config.path"):
        _key(path=Path("/x"))
    with pytest.raises(ValueError, match="kind"):
        make_key("no such kind!", entries=ENTRY, config={})


def test_key_differences_names_the_fields():
    a, b = _key().inputs, _key(lr=2e-3, extra=1).inputs
    assert key_differences(a, b) == ["config.extra", "config.lr"]


def _build(staged: Path, work: Path) -> None:
    (staged / "model.bin").write_bytes(b"weights")


def test_get_or_build_builds_once_and_records_the_key(tmp_path):
    cache = Cache(tmp_path)
    key = _key()
    folder, built = cache.get_or_build(key, _build)
    assert built and (folder / "model.bin").read_bytes() == b"weights"
    assert json.loads((folder / "key.json").read_text())["digest"] == key.digest
    calls = []
    again, built_again = cache.get_or_build(key, lambda s, w: calls.append(1))
    assert again == folder and not built_again and not calls
    assert not cache.work_dir(key).exists()


def test_failed_build_publishes_nothing_and_keeps_work(tmp_path):
    cache = Cache(tmp_path)
    key = _key()

    def fail(staged: Path, work: Path) -> None:
        (work / "checkpoint").write_text("epoch 3")
        (staged / "half").write_text("x")
        raise RuntimeError("killed")

    with pytest.raises(RuntimeError):
        cache.get_or_build(key, fail)
    assert cache.lookup(key) is None
    assert (cache.work_dir(key) / "checkpoint").read_text() == "epoch 3"
    seen = []
    cache.get_or_build(key, lambda s, w: (seen.append((w / "checkpoint").read_text()), _build(s, w)))
    assert seen == ["epoch 3"]


def test_folder_without_key_is_not_an_entry(tmp_path):
    cache = Cache(tmp_path)
    key = _key()
    cache.entry_dir(key).mkdir(parents=True)
    (cache.entry_dir(key) / "model.bin").write_bytes(b"half")
    assert cache.lookup(key) is None


def test_entry_of_another_key_is_refused(tmp_path):
    cache = Cache(tmp_path)
    key, other = _key(), _key(lr=5.0)
    folder, _ = cache.get_or_build(other, _build)
    cache.entry_dir(key).parent.mkdir(parents=True, exist_ok=True)
    folder.rename(cache.entry_dir(key))
    with pytest.raises(ValueError, match="holds key"):
        cache.lookup(key)


def _concurrent_writer(root: str, marker_dir: str, delay_s: float) -> None:
    cache = Cache(Path(root))

    def build(staged: Path, work: Path) -> None:
        (Path(marker_dir) / f"built-{multiprocessing.current_process().pid}").write_text("1")
        time.sleep(delay_s)
        (staged / "model.bin").write_bytes(b"weights")

    cache.get_or_build(_key(), build)


def test_two_processes_build_one_entry_once(tmp_path):
    root, markers = tmp_path / "cache", tmp_path / "markers"
    markers.mkdir()
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=_concurrent_writer, args=(str(root), str(markers), 1.0)) for _ in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
        assert p.exitcode == 0
    assert len(list(markers.iterdir())) == 1
    entries = list_entries(root)
    assert len(entries) == 1 and (entries[0].folder / "model.bin").read_bytes() == b"weights"


def test_staleness_and_prune(tmp_path, monkeypatch):
    cache = Cache(tmp_path)
    current = _key()
    folder, _ = cache.get_or_build(current, _build)
    old = _key(lr=9.0)
    old_folder, _ = cache.get_or_build(old, _build)
    record = json.loads((old_folder / "key.json").read_text())
    record["inputs"]["code"]["graspsr_lib.grasp.rectangles"] = "0" * 64
    record["inputs"]["packages"]["torch"] = "0.0.1"
    (old_folder / "key.json").write_text(json.dumps(record))
    assert staleness(json.loads((folder / "key.json").read_text())) == []
    reasons = staleness(record)
    assert "code of graspsr_lib.grasp.rectangles changed" in reasons
    assert any(r.startswith("torch 0.0.1 ->") for r in reasons)
    assert [e.folder for e in prune(tmp_path, dry_run=True)] == [old_folder] and old_folder.exists()
    assert [e.folder for e in prune(tmp_path)] == [old_folder]
    assert not old_folder.exists() and folder.exists()


def test_unknown_key_format_is_stale():
    assert staleness({"format": 0}) and staleness({}) == [f"key format None, expected {cache_mod.KEY_FORMAT}"]


def test_a_module_the_entry_no_longer_imports_makes_it_stale(tmp_path):
    cache = Cache(tmp_path)
    folder, _ = cache.get_or_build(_key(), _build)
    record = json.loads((folder / "key.json").read_text())
    assert record["entries"] == ENTRY and staleness(record) == []
    record["inputs"]["code"]["graspsr_lib.grasp.metric"] = "0" * 64  # imported when the entry was made
    assert staleness(record) == ["code of graspsr_lib.grasp.metric is no longer imported"]
    del record["inputs"]["code"]["graspsr_lib.grasp.metric"]
    del record["inputs"]["code"]["graspsr_lib.grasp.rectangles"]
    assert staleness(record) == ["code of graspsr_lib.grasp.rectangles is now imported"]
