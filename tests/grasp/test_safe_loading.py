"""Every grasp checkpoint is read with ``weights_only=True``: a planted pickle that would run code
(``__reduce__``) as the detector cache model, the resume checkpoint ``last.pt``, a Lenz or MultiGrasp cache
entry, or ``ours360.pt`` given to ``graspsr detect`` is refused naming the file, and its code never runs.
Truncated, empty and foreign files are refused the same way."""
from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from graspsr_lib.common.cache import Cache
from graspsr_lib.common.checkpoints import CheckpointError, save_checkpoint
from graspsr_lib.grasp.cornell import CornellDataset
from graspsr_lib.grasp.detect import load_committed_detector
from graspsr_lib.grasp.lenz import LenzConfig, LenzModel, cached_lenz, lenz_key
from graspsr_lib.grasp.multigrasp import MultiGraspConfig, MultiGraspModel, cached_multigrasp, multigrasp_key
from graspsr_lib.grasp.training import (
    CHECKPOINT_NAME,
    MODEL_NAME,
    RECORD_NAME,
    DetectorSpec,
    TrainConfig,
    cached_detector,
    run_key,
)
from graspsr_lib.runner.cli import main
from tests.grasp.test_training import write_tiny_cornell

SPEC = DetectorSpec("darknet19", 224, width_mult=0.125)
CONFIG = TrainConfig(epochs=1, batch_size=4, channels_last=False)
LENZ = LenzConfig(epochs=1, stride_px=24, n_angles=4, hidden=(8,))
MULTIGRASP = MultiGraspConfig(epochs=1, batch_size=4, width_mult=0.1, head_channels=8, input_size=64)
TRAIN, VAL = [0, 1, 2, 3], [4, 5]


class Payload:
    """Unpickling it runs ``touch <marker>`` (what a hostile file in the cache would do)."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def plant(path: Path, marker: Path, kind: str) -> Path:
    """A checkpoint-looking dict of ``kind`` whose weights entry runs code when unpickled."""
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"format": 1, "kind": kind, "config": {}, "state_dict": Payload(marker), "state": Payload(marker),
                "model": Payload(marker), "identity": {}, "extra": {}}, path)
    return path


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> CornellDataset:
    return CornellDataset.from_root(write_tiny_cornell(tmp_path_factory.mktemp("cornell") / "cornell"))


def test_the_planted_payload_would_run_under_an_unsafe_load(tmp_path: Path) -> None:
    """Without this the tests below would pass on a payload that does nothing."""
    marker = tmp_path / "ran"
    plant(tmp_path / "evil.pt", marker, "grasp_detector")
    torch.load(tmp_path / "evil.pt", weights_only=False)  # the unsafe load this issue removed
    assert marker.exists()


def _publish(cache: Cache, key, files: dict[str, bytes | Path]) -> Path:
    """An entry of ``key`` holding ``files`` (bytes, or a file to copy), as a writer of the cache would."""
    staged = cache.root / "staged"
    staged.mkdir(parents=True)
    for name, content in files.items():
        (staged / name).write_bytes(content if isinstance(content, bytes) else Path(content).read_bytes())
    with cache.lock(key):
        return cache.publish(key, staged)


def test_a_planted_detector_cache_model_is_refused(tmp_path: Path, dataset: CornellDataset) -> None:
    cache, marker = Cache(tmp_path / "cache"), tmp_path / "ran"
    key = run_key(SPEC, CONFIG, dataset, TRAIN, VAL)
    evil = plant(tmp_path / "evil.pt", marker, "grasp_detector")
    record = json.dumps({"record": {"best_epoch": 1}, "history": []}).encode()
    entry = _publish(cache, key, {MODEL_NAME: evil, RECORD_NAME: record})
    with pytest.raises(CheckpointError, match=rf"{entry / MODEL_NAME}: refused, it holds objects other than "
                                              r"tensors.*expected a graspsr 'grasp_detector' checkpoint"):
        cached_detector(SPEC, CONFIG, dataset, TRAIN, VAL, cache, progress=False)
    assert not marker.exists()


@pytest.mark.parametrize("damage", ["planted", "truncated", "empty", "foreign"])
def test_a_bad_resume_checkpoint_is_refused(tmp_path: Path, dataset: CornellDataset, damage: str) -> None:
    cache, marker = Cache(tmp_path / "cache"), tmp_path / "ran"
    key = run_key(SPEC, CONFIG, dataset, TRAIN, VAL)
    last = cache.work_dir(key) / CHECKPOINT_NAME
    if damage == "planted":
        plant(last, marker, "grasp_detector_resume")
        message = r"refused, it holds objects other than tensors"
    elif damage == "foreign":
        last.parent.mkdir(parents=True)
        torch.save({"weights": torch.zeros(64)}, last)  # a plain state dict, no graspsr kind
        message = r"not a graspsr checkpoint \(no 'kind' and 'format' entries\)"
    else:
        save_checkpoint(last, "grasp_detector_resume", {"model": {"w": torch.zeros(4096)}, "epoch": 0})
        last.write_bytes(last.read_bytes()[:1000] if damage == "truncated" else b"")
        message = r"not a readable checkpoint"
    with pytest.raises(CheckpointError, match=rf"{last}: {message}.*'grasp_detector_resume'"):
        cached_detector(SPEC, CONFIG, dataset, TRAIN, VAL, cache, progress=False)
    assert not marker.exists() and cache.lookup(key) is None


@pytest.mark.parametrize("baseline", ["lenz", "multigrasp"])
def test_a_planted_baseline_cache_entry_is_refused(tmp_path: Path, dataset: CornellDataset, baseline: str) -> None:
    cache, marker = Cache(tmp_path / "cache"), tmp_path / "ran"
    if baseline == "lenz":
        key, run, model = lenz_key(dataset, TRAIN, LENZ), lambda: cached_lenz(dataset, TRAIN, LENZ, cache), LenzModel
    else:
        key = multigrasp_key(dataset, TRAIN, MULTIGRASP)
        run, model = (lambda: cached_multigrasp(dataset, TRAIN, MULTIGRASP, cache)), MultiGraspModel
    entry = _publish(cache, key, {"model.pt": plant(tmp_path / "evil.pt", marker, f"baseline/{baseline}")})
    expected = rf"{entry / 'model.pt'}: refused, it holds objects other than tensors.*'baseline/{baseline}'"
    with pytest.raises(CheckpointError, match=expected):
        run()
    with pytest.raises(CheckpointError, match=expected):
        model.load(entry / "model.pt")
    assert not marker.exists()


def test_a_planted_ours360_is_refused_by_detect(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    marker = tmp_path / "ran"
    evil = plant(tmp_path / "ours360.pt", marker, "grasp_detector")
    with pytest.raises(CheckpointError, match=rf"{evil}: refused, it holds objects other than tensors"):
        load_committed_detector(evil)
    image = tmp_path / "scene.png"
    cv2.imwrite(str(image), np.zeros((480, 640, 3), np.uint8))
    assert main(["detect", str(image), "--checkpoint", str(evil), "--out-dir", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"graspsr detect: error: {evil}: refused") and not (tmp_path / "out").exists()
    assert not marker.exists()
