"""Data-parallel and fold-parallel training under torchrun (gloo, 2 CPU processes) against one process.

The launch tests start ``python -m torch.distributed.run --standalone --nproc_per_node 2`` in a
subprocess (a free port is picked by the c10d rendezvous), with a timeout so that a hang fails the test.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from graspsr_lib.common import distributed
from graspsr_lib.common.checkpoints import load_checkpoint
from graspsr_lib.grasp import training
from graspsr_lib.runner.cli import build_parser
from tests.grasp.test_training import write_tiny_cornell

ROOT = Path(__file__).resolve().parents[2]
WORKER = ROOT / "tests" / "common" / "ddp_worker.py"
LAUNCH_TIMEOUT_S = 420
RELATIVE_TOLERANCE = 1e-4

DETECTOR_CONFIG = {"spec": {"backbone": "darknet19", "input_size": 224, "width_mult": 0.125},
                   # 5 training images, global batch 2: steps of 2, 2 and 1 images (the last one leaves
                   # rank 1 an empty slice); 7 epochs = 21 steps. lr 2e-6: Adam's first steps move each
                   # weight by about +-lr whatever the gradient's size, and the fp32 gradient of this
                   # network is ~2% off its float64 value (see the gradient test), so rounding differences
                   # grow with lr (at 1e-3 the losses part by 3% in 20 steps, at 1e-5 by 2e-4: the same
                   # happens between any two runs whose sums are ordered differently, e.g. thread counts)
                   "train_config": {"epochs": 7, "batch_size": 2, "warmup_epochs": 1, "learning_rate": 2e-6}}
SR_CONFIG = {"train_config": {"network": "dncnn", "network_kwargs": {"depth": 3, "width": 4}, "scale": 1,
                              "batch_size": 4, "patch": 8, "iterations": 20, "lr": 1e-3, "lr_milestones": [],
                              "threads": 1, "checkpoint_every": 5}}


def _env(**extra: str) -> dict[str, str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", **extra}
    env.pop("WORLD_SIZE", None)
    return env


def _run(args: list[str], *, nproc: int = 1, timeout: float = LAUNCH_TIMEOUT_S,
         **env: str) -> subprocess.CompletedProcess:
    """``python ARGS`` (``nproc == 1``) or the same under torchrun with ``nproc`` processes."""
    launcher = [] if nproc == 1 else ["-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={nproc}"]
    return subprocess.run([sys.executable, *launcher, *args], cwd=ROOT, env=_env(**env), capture_output=True,
                          text=True, timeout=timeout)


def _ok(done: subprocess.CompletedProcess) -> None:
    assert done.returncode == 0, f"exit {done.returncode}\n{done.stdout[-3000:]}\n{done.stderr[-6000:]}"


def _relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b)) / np.abs(np.asarray(a))))


def _close_states(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor], rtol: float, atol: float = 0.0) -> None:
    """Every floating tensor of ``b`` within ``rtol`` times the tensor's largest entry plus ``atol`` of ``a``
    (``atol`` for tensors that are themselves tiny, such as batch-norm biases a few steps away from 0)."""
    assert a.keys() == b.keys()
    for name in a:
        if a[name].is_floating_point():
            scale = float(a[name].abs().max())
            assert float((a[name] - b[name]).abs().max()) <= rtol * scale + atol, name
        else:
            assert torch.equal(a[name], b[name]), name


@pytest.fixture(scope="module")
def cornell(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_tiny_cornell(tmp_path_factory.mktemp("ddp") / "cornell")


@pytest.fixture(scope="module")
def photos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("photos")
    for i in range(3):
        image = (np.random.default_rng(i).random((36, 44, 3)) * 255).astype(np.uint8)
        cv2.imwrite(str(folder / f"p{i}.png"), cv2.GaussianBlur(image, (5, 5), 1.5))
    return folder


# ---- the pieces, in one process ------------------------------------------------------------------


def test_shard_partitions_a_global_batch_in_rank_order() -> None:
    for n in range(0, 9):
        for world in (1, 2, 3):
            parts = [distributed.shard(n, r, world) for r in range(world)]
            assert [i for p in parts for i in range(n)[p]] == list(range(n))
            sizes = [len(range(n)[p]) for p in parts]
            assert max(sizes) - min(sizes) <= 1 and sizes == sorted(sizes, reverse=True)
    assert distributed.shard(5, 1, 2) == slice(3, 5)
    with pytest.raises(ValueError, match="rank 2: expected 0 <= rank < world_size=2"):
        distributed.shard(4, 2, 2)


def test_fold_schedule_is_round_robin_and_runs_each_fold_once() -> None:
    folds = ["f0", "f1", "f2", "f3", "f4"]
    assert distributed.scheduled(folds, 0, 2) == [0, 2, 4] and distributed.scheduled(folds, 1, 2) == [1, 3]
    assert sorted(i for r in range(3) for i in distributed.scheduled(folds, r, 3)) == list(range(5))
    assert distributed.run_scheduled(folds, str.upper) == ["F0", "F1", "F2", "F3", "F4"]  # one process: serial


def test_global_batch_must_divide_by_the_world_size() -> None:
    assert distributed.per_rank_batch(16, distributed.DistContext(0, 4, "gloo")) == 4
    with pytest.raises(ValueError, match=r"batch_size=6 is the global batch: it must be divisible by the world size 4"):
        distributed.per_rank_batch(6, distributed.DistContext(0, 4, "gloo"))


def test_not_launched_is_one_process_and_the_backend_follows_the_device(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("WORLD_SIZE", raising=False)
    assert distributed.init_from_env("cpu") == distributed.DistContext()
    assert distributed.DistContext().record() == {"world_size": 1, "backend": None}
    assert distributed.backend_for("cpu") == "gloo" and distributed.backend_for("cuda:1") == "nccl"
    monkeypatch.setenv("WORLD_SIZE", "two")
    with pytest.raises(ValueError, match="WORLD_SIZE='two': expected an integer"):
        distributed.launched()


def test_global_batchnorm_swaps_in_and_out_with_the_same_tensors() -> None:
    torch.manual_seed(0)
    model = torch.nn.Sequential(torch.nn.Conv2d(3, 4, 3), torch.nn.BatchNorm2d(4), torch.nn.ReLU())
    weight = model[1].weight
    distributed._swap_batchnorm(model, to_global=True)
    assert type(model[1]) is distributed.GlobalBatchNorm2d and model[1].weight is weight
    x = torch.randn(5, 3, 8, 8)
    plain = torch.nn.Sequential(torch.nn.Conv2d(3, 4, 3), torch.nn.BatchNorm2d(4), torch.nn.ReLU())
    plain.load_state_dict(model.state_dict())
    assert torch.equal(model(x), plain(x))  # one process: a plain BatchNorm2d
    distributed.unwrap(model)
    assert type(model[1]) is torch.nn.BatchNorm2d and model[1].weight is weight


def test_augmentation_is_drawn_per_image_not_per_position(cornell: Path) -> None:
    from graspsr_lib.grasp.cornell import CornellDataset

    images = training.load_images(CornellDataset.from_root(cornell), progress=False)
    spec = training.DetectorSpec(**DETECTOR_CONFIG["spec"])
    config = training.TrainConfig(epochs=2, batch_size=2)
    a = training.augmented_training_sample(images[3], spec, config, epoch=1, index=3)
    b = training.augmented_training_sample(images[3], spec, config, epoch=1, index=3)
    c = training.augmented_training_sample(images[3], spec, config, epoch=0, index=3)
    assert np.array_equal(a.rgb, b.rgb) and not np.array_equal(a.rgb, c.rgb)
    batches, skipped = training.epoch_batches(images, spec, config, 1)
    order = training.epoch_order(config, 1, len(images))
    flat = [s for batch in batches for s in batch]
    assert [len(b) for b in batches][:-1] == [2] * (len(batches) - 1) and len(flat) + skipped == len(images)
    expected = [training.augmented_training_sample(images[i], spec, config, 1, int(i)) for i in order]
    assert all(np.array_equal(s.rgb, e.rgb) for s, e in zip(flat, [e for e in expected if e.scorable]))


def test_train_subcommand_parses_without_heavy_imports() -> None:
    args = build_parser().parse_args(["train", "sr", "--config", "c.json", "--run-dir", "r", "--photos", "embedded",
                                      "--stop-after", "3"])
    assert (args.command, args.target, args.photos, args.stop_after) == ("train", "sr", "embedded", 3)
    with pytest.raises(SystemExit):
        build_parser().parse_args(["train", "detector", "--config", "c.json", "--run-dir", "r",
                                   "--cornell", "x", "--rendered", "smoke"])


# ---- under torchrun ------------------------------------------------------------------------------


@pytest.mark.distributed
def test_detector_gradient_of_a_split_batch_is_as_accurate_as_one_process(cornell: Path, tmp_path: Path) -> None:
    """One step, global batch 3 split 2/1 over the ranks, against the float64 gradient of one process.

    The fp32 one-process gradient is itself about 2% (relative L2) off the float64 one: the batch-norm
    backward of this network at initialisation cancels most of its terms, so fp32 rounding shows. The
    2-process gradient (GlobalBatchNorm, DDP average, loss weighted by each rank's share) must be as close
    to float64 as the one-process fp32 gradient is; a missing statistics sync (rank 1 normalising its one
    image by itself) or a wrong loss weight puts it tens of percent off."""
    _ok(_run([str(WORKER), "grads", str(tmp_path / "ref.json"), str(cornell)], GRADS_DTYPE="float64"))
    _ok(_run([str(WORKER), "grads", str(tmp_path / "one.json"), str(cornell)]))
    _ok(_run([str(WORKER), "grads", str(tmp_path / "two.json"), str(cornell)], nproc=2))
    ref, one, two = (json.loads((tmp_path / f"{n}.json").read_text()) for n in ("ref", "one", "two"))
    assert (one["world_size"], two["world_size"]) == (1, 2)
    assert abs(one["loss"] - two["loss"]) <= 1e-5 * abs(one["loss"])
    flat = {n: np.concatenate([np.asarray(r["grads"][k]) for k in ref["grads"]]) for n, r in
            (("ref", ref), ("one", one), ("two", two))}

    def error(name: str) -> float:
        return float(np.linalg.norm(flat[name] - flat["ref"]) / np.linalg.norm(flat["ref"]))

    assert error("one") < 0.1 and error("two") <= 2 * error("one") + 1e-6, (error("one"), error("two"))


@pytest.mark.distributed
def test_detector_torchrun_matches_one_process_and_resumes(cornell: Path, tmp_path: Path) -> None:
    config = tmp_path / "detector.json"
    config.write_text(json.dumps(DETECTOR_CONFIG))
    common = ["-m", "graspsr_lib", "train", "detector", "--config", str(config), "--cornell", str(cornell),
              "--val-images", "1"]
    _ok(_run([*common, "--run-dir", str(tmp_path / "one")]))
    _ok(_run([*common, "--run-dir", str(tmp_path / "two"), "--stop-after", "3"], nproc=2))
    partial = json.loads((tmp_path / "two" / training.RECORD_NAME).read_text())["record"]
    assert partial["epochs_done"] == 3 and len(partial["step_losses"]) == 9
    _ok(_run([*common, "--run-dir", str(tmp_path / "two")], nproc=2))  # resumes from epoch 3's checkpoint
    one, two = (json.loads((tmp_path / n / training.RECORD_NAME).read_text())["record"] for n in ("one", "two"))
    assert one["distributed"] == {"world_size": 1, "backend": None}
    assert two["distributed"] == {"world_size": 2, "backend": "gloo"} and two["seed"] == one["seed"] == 0
    assert len(one["step_losses"]) == len(two["step_losses"]) == 21
    assert _relative(one["step_losses"], two["step_losses"]) <= RELATIVE_TOLERANCE
    assert one["best_epoch"] == two["best_epoch"]
    assert sorted(p.name for p in (tmp_path / "two").iterdir()) == sorted(
        [training.CHECKPOINT_NAME, training.MODEL_NAME, training.RECORD_NAME])  # rank 0 alone wrote
    last_one, last_two = (load_checkpoint(tmp_path / n / training.CHECKPOINT_NAME, training.RESUME_KIND)
                          for n in ("one", "two"))
    # weights: the 2-process update (last - initial) within 5% (relative L2) of the 1-process update (1.2%
    # measured; Adam moves near-zero-gradient weights by ~lr whatever their rounding, and the fp32 gradient
    # itself is ~2% off float64, see the gradient test); batch-norm running statistics within 1e-4
    initial = training.DetectorSpec(**DETECTOR_CONFIG["spec"]).build(0).state_dict()
    weights = [k for k, v in last_one["model"].items() if v.is_floating_point() and "running" not in k]
    running = [k for k in last_one["model"] if "running" in k]

    def flat(state: dict[str, torch.Tensor], keys: list[str]) -> torch.Tensor:
        return torch.cat([state[k].flatten().double() for k in keys])

    one_w, two_w = flat(last_one["model"], weights), flat(last_two["model"], weights)
    assert float((one_w - two_w).norm() / (one_w - flat(initial, weights)).norm()) <= 0.05
    one_r, two_r = flat(last_one["model"], running), flat(last_two["model"], running)
    assert float((one_r - two_r).norm() / one_r.norm()) <= RELATIVE_TOLERANCE


@pytest.mark.distributed
def test_sr_torchrun_matches_one_process_and_resumes(photos: Path, tmp_path: Path) -> None:
    from graspsr_lib.sr.training import load_module

    config = tmp_path / "sr.json"
    config.write_text(json.dumps(SR_CONFIG))
    common = ["-m", "graspsr_lib", "train", "sr", "--config", str(config), "--photos", str(photos)]
    _ok(_run([*common, "--run-dir", str(tmp_path / "one")]))
    _ok(_run([*common, "--run-dir", str(tmp_path / "two"), "--stop-after", "10"], nproc=2))
    assert len(json.loads((tmp_path / "two" / "result.json").read_text())["history"]) == 10
    _ok(_run([*common, "--run-dir", str(tmp_path / "two")], nproc=2))
    one, two = (json.loads((tmp_path / n / "result.json").read_text()) for n in ("one", "two"))
    assert two["distributed"] == {"world_size": 2, "backend": "gloo"}
    assert one["fingerprint"] == two["fingerprint"]  # the world size is not part of the module's key
    assert len(one["history"]) == len(two["history"]) == 20
    assert _relative(one["history"], two["history"]) <= RELATIVE_TOLERANCE
    m1, m2 = (load_module(tmp_path / n / "module") for n in ("one", "two"))
    _close_states(m1.model.state_dict(), m2.model.state_dict(), rtol=1e-4)  # dncnn has BatchNorm buffers too
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"train_config": {**SR_CONFIG["train_config"], "batch_size": 3}}))
    refused = _run(["-m", "graspsr_lib", "train", "sr", "--config", str(bad), "--photos", str(photos),
                    "--run-dir", str(tmp_path / "bad")], nproc=2)
    assert refused.returncode != 0 and "must be divisible by the world size 2" in refused.stderr


@pytest.mark.distributed
def test_fold_scheduler_trains_each_fold_once_as_the_serial_run(photos: Path, tmp_path: Path) -> None:
    _ok(_run([str(WORKER), "folds", str(tmp_path / "folds.json"), str(photos)], nproc=2,
             FOLD_WORK=str(tmp_path / "work")))
    result = json.loads((tmp_path / "folds.json").read_text())
    scheduled, serial = result["scheduled"], result["serial"]
    assert [r["seed"] for r in scheduled] == [0, 1, 2, 3] and [r["rank"] for r in scheduled] == [0, 1, 0, 1]
    assert all(r["world_size_seen"] == 1 for r in scheduled)  # each fold trained alone on its rank
    assert [r["fingerprint"] for r in scheduled] == [r["fingerprint"] for r in serial]
    assert [r["history"] for r in scheduled] == [r["history"] for r in serial]  # identical, not close
    folders = sorted(p.name.rsplit("_", 1)[0] for p in (tmp_path / "work").iterdir())
    assert folders == sorted([f"scheduled_rank{r}_seed{s}" for s, r in ((0, 0), (1, 1), (2, 0), (3, 1))]
                             + [f"serial_rank0_seed{s}" for s in range(4)])  # each fold once per run


@pytest.mark.distributed
def test_a_rank_that_raises_stops_the_job_with_its_error(tmp_path: Path) -> None:
    tic = time.monotonic()
    done = _run([str(WORKER), "fail", str(tmp_path / "x.json")], nproc=2, timeout=240, GRASPSR_DIST_TIMEOUT_S="60")
    assert done.returncode != 0
    assert "rank 1 failed on purpose" in done.stdout + done.stderr
    assert time.monotonic() - tic < 200
