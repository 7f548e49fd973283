"""SR modules on the one model cache: what changes a key, what does not, and safe loading of every file.

The pickle tests plant a ``__reduce__`` payload (a pickle that would call ``open(marker, "w")`` when
unpickled) as a module's ``weights.pt`` and as its resume ``checkpoint.pt``: each must be refused with an
error naming the file, and the marker must never appear. A control loads the same bytes with plain
``pickle`` to show that the payload is real.
"""
from __future__ import annotations

import dataclasses
import io
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from graspsr_lib.common.cache import Cache, KEY_FILE
from graspsr_lib.common.checkpoints import CheckpointError, save_checkpoint
from graspsr_lib.common.fingerprint import PACKAGE_ROOT, code_fingerprint
from graspsr_lib.sr import training
from graspsr_lib.sr.training import TrainConfig, cached_module, fine_tune, load_module, module_key


def tiny_config(**changes: object) -> TrainConfig:
    """A 1-block, 4-channel EDSR x2 on 8 px LR patches: milliseconds per iteration."""
    values: dict[str, object] = dict(
        network="edsr", network_kwargs={"n_resblocks": 1, "n_feats": 4}, scale=2, batch_size=2, patch=8,
        iterations=4, lr=1e-3, lr_milestones=(), seed=3, threads=1, checkpoint_every=2,
    )
    values.update(changes)
    return TrainConfig(**values)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def pairs() -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(0)
    lr = rng.integers(0, 256, (12, 14, 3), dtype=np.uint8)
    return [(lr, lr.repeat(2, axis=0).repeat(2, axis=1))]


class _Payload:
    """Unpickling this calls ``open(marker, "w")``: the marker file appears if the pickle is ever run."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


def plant_payload(path: Path, marker: Path) -> None:
    """Write a torch file at ``path`` whose unpickling would run the payload."""
    buffer = io.BytesIO()
    torch.save({"model": _Payload(marker)}, buffer)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(buffer.getvalue())


def test_the_planted_payload_would_run_if_unpickled(tmp_path: Path) -> None:
    """Control: a plain (unsafe) load of the planted file does create the marker."""
    marker = tmp_path / "ran"
    plant_payload(tmp_path / "evil.pt", marker)
    torch.load(tmp_path / "evil.pt", weights_only=False)  # noqa: S614 - the point of the control
    assert marker.exists()


def test_key_changes_with_config_data_parent_and_seed_but_not_execution_fields() -> None:
    config = tiny_config()
    base = module_key(config, "pairs-a")
    assert base.kind == "sr_module" and base.digest == config.fingerprint("pairs-a")
    assert base.inputs["files"] == {"pairs": "pairs-a"} and base.inputs["seeds"] == {"seed": 3}
    assert base.inputs["parents"] == {} and "threads" not in base.inputs["config"]
    assert base.inputs["code"] == code_fingerprint(["graspsr_lib.sr.training", "graspsr_lib.sr.embsr"])
    assert module_key(dataclasses.replace(config, threads=2, checkpoint_every=1), "pairs-a").digest == base.digest
    changed = {
        "lr": module_key(dataclasses.replace(config, lr=2e-3), "pairs-a"),
        "iterations": module_key(dataclasses.replace(config, iterations=5), "pairs-a"),
        "network_kwargs": module_key(dataclasses.replace(config, network_kwargs={"n_resblocks": 2, "n_feats": 4}),
                                     "pairs-a"),
        "seed": module_key(dataclasses.replace(config, seed=4), "pairs-a"),
        "data": module_key(config, "pairs-b"),
        "parent": module_key(config, "pairs-a", parent="f" * 64),
        "other parent": module_key(config, "pairs-a", parent="e" * 64),
    }
    digests = {name: key.digest for name, key in changed.items()}
    assert base.digest not in digests.values() and len(set(digests.values())) == len(digests)
    assert changed["parent"].inputs["parents"] == {"parent": "f" * 64}
    with pytest.raises(ValueError, match="data_fingerprint must be a non-empty string"):
        module_key(config, "")


def _fingerprint_in_copy(root: Path) -> dict[str, str]:
    """``code_fingerprint(["graspsr_lib.sr.training"])`` computed by a Python started on the copy ``root``."""
    script = ("import json; from graspsr_lib.common.fingerprint import code_fingerprint; "
              "print(json.dumps(code_fingerprint(['graspsr_lib.sr.training'])))")
    done = subprocess.run([sys.executable, "-c", script], cwd=root, env={"PYTHONPATH": str(root)},
                          capture_output=True, text=True, timeout=60, check=True)
    return json.loads(done.stdout)


def test_a_docstring_edit_keeps_the_code_fingerprint_and_an_expression_edit_changes_it(tmp_path: Path) -> None:
    copy = tmp_path / "graspsr_lib"
    shutil.copytree(PACKAGE_ROOT, copy, ignore=shutil.ignore_patterns("__pycache__", "assets"))
    before = _fingerprint_in_copy(tmp_path)
    assert before == code_fingerprint(["graspsr_lib.sr.training"])
    source = copy / "sr" / "training.py"
    text = source.read_text()
    edited = text.replace('"""Training the Chapter III modules', '"""EDITED DOCSTRING. Training the Chapter III modules', 1)
    edited = edited.replace('"""Rate of the 0-based ``iteration``.', '"""Rate (edited).', 1)
    edited = edited.replace('"""Learning rate of the 0-based ``iteration``."""', '"""Edited: the rate."""', 1)
    assert edited != text
    source.write_text(edited + "\n# a comment changes nothing\n")
    assert _fingerprint_in_copy(tmp_path) == before
    source.write_text(edited.replace("ITERATIONS_PER_EPOCH = 1000", "ITERATIONS_PER_EPOCH = 1001", 1))
    after = _fingerprint_in_copy(tmp_path)
    assert after["graspsr_lib.sr.training"] != before["graspsr_lib.sr.training"]
    assert {m: v for m, v in after.items() if m != "graspsr_lib.sr.training"} == \
        {m: v for m, v in before.items() if m != "graspsr_lib.sr.training"}
    network = copy / "sr" / "networks" / "edsr.py"
    network.write_text(network.read_text() + "\nUNUSED_CONSTANT = 1\n")
    assert _fingerprint_in_copy(tmp_path)["graspsr_lib.sr.networks.edsr"] != before["graspsr_lib.sr.networks.edsr"]


def test_an_entry_of_other_code_is_never_served(pairs, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A key made with another code fingerprint is another entry: the cached module is not loaded."""
    config = tiny_config(iterations=2)
    first = cached_module(config, pairs, "pairs", cache_root=tmp_path, progress=False)
    import graspsr_lib.common.cache as cache_module
    real_fingerprint = cache_module.code_fingerprint
    monkeypatch.setattr(cache_module, "code_fingerprint",
                        lambda entries: {**real_fingerprint(entries), "graspsr_lib.sr.training": "0" * 64})
    calls: list[int] = []
    second = cached_module(config, lambda: calls.append(1) or pairs, "pairs", cache_root=tmp_path, progress=False)
    assert calls == [1] and second.fingerprint != first.fingerprint and second.path != first.path


def test_module_folder_and_resume_checkpoint_record_their_kind(pairs, tmp_path: Path) -> None:
    config = tiny_config()
    key = module_key(config, "pairs")
    work = Cache(tmp_path).work_dir(key)
    partial = training.train_module(config, pairs, workdir=work, progress=False, data_fingerprint="pairs",
                                    stop_after=2)
    state = torch.load(work / training.CHECKPOINT_FILE, weights_only=True)
    assert (state["kind"], state["fingerprint"], state["iteration"]) == ("sr_module_resume", key.digest, 2)
    module = cached_module(config, pairs, "pairs", cache_root=tmp_path, progress=False)
    assert module.iterations_done == 4 and module.history[:2] == partial.history
    assert json.loads((module.path / "module.json").read_text())["kind"] == "sr_module"
    assert not work.exists()


def test_weights_with_a_pickled_payload_are_refused_naming_the_file(pairs, tmp_path: Path) -> None:
    module = cached_module(tiny_config(iterations=2), pairs, "pairs", cache_root=tmp_path, progress=False)
    marker = tmp_path / "payload-ran"
    plant_payload(module.path / "weights.pt", marker)
    with pytest.raises(CheckpointError, match=rf"{module.path / 'weights.pt'}: refused.*state dict"):
        load_module(module.path)
    with pytest.raises(CheckpointError, match="weights.pt"):
        cached_module(tiny_config(iterations=2), pairs, "pairs", cache_root=tmp_path, progress=False)
    assert not marker.exists()


def test_a_resume_checkpoint_with_a_pickled_payload_is_refused_naming_the_file(pairs, tmp_path: Path) -> None:
    config = tiny_config()
    checkpoint = Cache(tmp_path).work_dir(module_key(config, "pairs")) / training.CHECKPOINT_FILE
    marker = tmp_path / "payload-ran"
    plant_payload(checkpoint, marker)
    with pytest.raises(CheckpointError, match=rf"{checkpoint}: refused"):
        cached_module(config, pairs, "pairs", cache_root=tmp_path, progress=False)
    assert not marker.exists()
    assert not (tmp_path / "sr_module" / module_key(config, "pairs").short).exists()


@pytest.mark.parametrize("damage", ["truncated", "text", "list", "other kind"])
def test_damaged_or_foreign_files_are_refused_naming_the_file(pairs, tmp_path: Path, damage: str) -> None:
    config = tiny_config(iterations=2)
    module = cached_module(config, pairs, "pairs", cache_root=tmp_path, progress=False)
    weights = module.path / "weights.pt"
    if damage == "truncated":
        weights.write_bytes(weights.read_bytes()[: weights.stat().st_size // 2])
        expected = "not a readable checkpoint"
    elif damage == "text":
        weights.write_text("not a torch file\n")
        expected = r"expected an SR module state dict \(\{parameter name: tensor\}\)"
    elif damage == "list":
        torch.save([torch.zeros(1)], weights)
        expected = r"holds a list, not \{parameter name: tensor\}"
    else:
        save_checkpoint(weights, "detector", {"model": {}})
        expected = "holds a dict, not"
    with pytest.raises(CheckpointError, match=rf"{weights}: .*{expected}"):
        load_module(module.path)
    other = Cache(tmp_path / "b").work_dir(module_key(config, "pairs")) / training.CHECKPOINT_FILE
    save_checkpoint(other, "detector_resume", {"model": {}})
    with pytest.raises(CheckpointError, match=rf"{other}: a 'detector_resume' checkpoint; expected 'sr_module_resume'"):
        cached_module(config, pairs, "pairs", cache_root=tmp_path / "b", progress=False)


def test_a_module_folder_of_another_kind_is_refused(pairs, tmp_path: Path) -> None:
    module = cached_module(tiny_config(iterations=2), pairs, "pairs", cache_root=tmp_path, progress=False)
    record = json.loads((module.path / "module.json").read_text())
    (module.path / "module.json").write_text(json.dumps({**record, "kind": "detector"}))
    with pytest.raises(ValueError, match=r"module.json: a 'detector' folder; expected a 'sr_module' module"):
        load_module(module.path)


def test_fine_tuned_module_key_names_its_parent(pairs, tmp_path: Path) -> None:
    parent = cached_module(tiny_config(iterations=2), pairs, "pairs", cache_root=tmp_path, progress=False)
    child = fine_tune(parent, pairs, "pairs-2", lr=1e-4, iterations=1, cache_root=tmp_path, progress=False)
    record = json.loads((child.path / KEY_FILE).read_text())
    assert record["inputs"]["parents"] == {"parent": parent.fingerprint}
    assert record["digest"] == child.fingerprint == child.key_record["digest"]
    assert load_module(child.path).key_record == record


def test_cached_fingerprints_lists_complete_entries_by_their_full_digest(pairs, tmp_path: Path) -> None:
    from graspsr_lib.sr.experiments import cached_fingerprints

    assert cached_fingerprints(tmp_path) == set()
    module = cached_module(tiny_config(iterations=2), pairs, "pairs", cache_root=tmp_path, progress=False)
    (tmp_path / "sr_module" / ".0123456789abcdef.work").mkdir()
    assert cached_fingerprints(tmp_path) == {module.fingerprint}


def test_the_code_that_makes_the_pairs_is_in_every_module_key() -> None:
    from graspsr_lib.sr.training import TrainConfig, module_key

    config = TrainConfig(network="edsr", network_kwargs={"n_resblocks": 1, "n_feats": 4}, scale=2, batch_size=2,
                         patch=4, iterations=2)
    code = module_key(config, "pairs-a").inputs["code"]
    # pyramid levels, pre-upsampled pairs, degradations and registration: a change there is a new key and
    # makes old entries stale (graspsr cache ls), as a change of the training loop does.
    for module in ("graspsr_lib.sr.embsr", "graspsr_lib.sr.resize", "graspsr_lib.sr.degradations",
                   "graspsr_lib.sr.registration", "graspsr_lib.sr.training"):
        assert module in code
    assert not any(m.startswith(("graspsr_lib.grasp", "graspsr_lib.robot", "graspsr_lib.report")) for m in code)
