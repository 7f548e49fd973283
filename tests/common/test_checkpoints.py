"""Safe checkpoints: kinds recorded, code-carrying pickles refused without running them."""
from __future__ import annotations

import os
import pickle

import pytest
import torch

from graspsr_lib.common.checkpoints import CheckpointError, load_checkpoint, save_checkpoint


class _Payload:
    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_round_trip_records_kind(tmp_path):
    path = tmp_path / "c.pt"
    save_checkpoint(path, "detector", {"model": {"w": torch.ones(2)}, "epoch": 3, "history": [{"loss": 1.5}]})
    data = load_checkpoint(path, "detector")
    assert data["kind"] == "detector" and data["epoch"] == 3 and torch.equal(data["model"]["w"], torch.ones(2))
    with pytest.raises(CheckpointError, match="'detector' checkpoint; expected 'sr_module'"):
        load_checkpoint(path, "sr_module")


def test_save_refuses_objects_a_safe_load_would_refuse(tmp_path):
    path = tmp_path / "c.pt"
    with pytest.raises(TypeError, match="safe load refuses"):
        save_checkpoint(path, "detector", {"obj": _Payload(str(tmp_path / "never"))})
    assert not path.exists() and not (tmp_path / "never").exists()


@pytest.mark.parametrize("how", ["torch", "pickle"])
def test_reduce_payload_is_refused_and_never_runs(tmp_path, how):
    marker = tmp_path / "ran"
    path = tmp_path / "evil.pt"
    payload = {"format": 1, "kind": "detector", "model": _Payload(str(marker))}
    if how == "torch":
        torch.save(payload, path)
    else:
        path.write_bytes(pickle.dumps(payload))
    with pytest.raises(CheckpointError, match=str(path)):
        load_checkpoint(path, "detector")
    assert not marker.exists()


@pytest.mark.parametrize("content", [b"", b"not a checkpoint", None])
def test_corrupt_truncated_and_missing_files_name_the_file(tmp_path, content):
    path = tmp_path / "bad.pt"
    if content is None:
        good = tmp_path / "good.pt"
        save_checkpoint(good, "detector", {"model": {"w": torch.ones(100)}})
        path.write_bytes(good.read_bytes()[: len(good.read_bytes()) // 2])
    else:
        path.write_bytes(content)
    with pytest.raises(CheckpointError, match="bad.pt"):
        load_checkpoint(path, "detector")


def test_foreign_checkpoint_is_refused(tmp_path):
    path = tmp_path / "foreign.pt"
    torch.save({"w": torch.ones(1)}, path)
    with pytest.raises(CheckpointError, match="not a graspsr checkpoint"):
        load_checkpoint(path, "detector")
    with pytest.raises(CheckpointError, match="absent.pt: no such file"):
        load_checkpoint(tmp_path / "absent.pt", "detector")
