"""Module training: schedule, fingerprints, exact resume after interruption, the model cache, fine-tuning."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from graspsr_lib.sr import training
from graspsr_lib.sr.training import (
    ITERATIONS_PER_EPOCH,
    TrainConfig,
    cached_module,
    fine_tune,
    load_module,
    train_module,
)


def tiny_config(**changes: object) -> TrainConfig:
    """A 1-block, 4-channel EDSR x2 on 8 px LR patches, 2 per batch: milliseconds per iteration."""
    values: dict[str, object] = dict(
        network="edsr", network_kwargs={"n_resblocks": 1, "n_feats": 4}, scale=2, batch_size=2, patch=8,
        iterations=6, lr=1e-3, lr_milestones=((4, 1e-4),), seed=3, threads=1, checkpoint_every=2,
    )
    values.update(changes)
    return TrainConfig(**values)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def pairs() -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(0)
    out = []
    for _ in range(2):
        lr = rng.integers(0, 256, (12, 14, 3), dtype=np.uint8)
        out.append((lr, lr.repeat(2, axis=0).repeat(2, axis=1)))
    return out


def assert_same_weights(a: torch.nn.Module, b: torch.nn.Module) -> None:
    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys()
    for key in sa:
        assert torch.equal(sa[key], sb[key]), key


def test_defaults_are_the_thesis_schedule_in_authors_epochs() -> None:
    config = TrainConfig(network="edsr_pp")
    assert ITERATIONS_PER_EPOCH == 1000
    assert (config.batch_size, config.patch, config.iterations) == (16, 48, 300_000)
    assert (config.betas, config.eps, config.loss) == ((0.9, 0.999), 1e-8, "l1")
    assert config.lr_at(0) == config.lr_at(99_999) == 1e-4
    assert config.lr_at(100_000) == config.lr_at(299_999) == 1e-5


def test_config_round_trip_and_validation() -> None:
    config = tiny_config(network="edsr_pp", network_kwargs={"n_resblocks": 1, "n_feats": 8, "bins": (1, 2)})
    assert TrainConfig.from_dict(json.loads(json.dumps(config.as_dict()))) == config
    with pytest.raises(ValueError, match="network must be one of"):
        TrainConfig(network="edsr_ultra")
    with pytest.raises(ValueError, match="lr_milestones must have strictly increasing"):
        tiny_config(lr_milestones=((4, 1e-4), (4, 1e-5)))
    with pytest.raises(ValueError, match="set TrainConfig.scale"):
        tiny_config(network_kwargs={"scale": 2})
    with pytest.raises(TypeError, match=r"unknown TrainConfig field\(s\) \['epochs'\]"):
        TrainConfig.from_dict({"network": "edsr", "epochs": 3})


def test_fingerprint_depends_on_what_defines_the_module_only() -> None:
    config = tiny_config(network="edsr_pp", network_kwargs={"n_resblocks": 1, "n_feats": 8, "bins": (1, 2)})
    base = config.fingerprint("data")
    assert len(base) == 64 and base == config.fingerprint("data")
    same = tiny_config(network="edsr_pp", network_kwargs={"bins": [1, 2], "n_feats": 8, "n_resblocks": 1})
    assert same.fingerprint("data") == base
    assert dataclasses.replace(config, threads=2, checkpoint_every=5).fingerprint("data") == base
    others = {
        dataclasses.replace(config, lr=2e-3).fingerprint("data"),
        dataclasses.replace(config, seed=4).fingerprint("data"),
        dataclasses.replace(config, bf16=True).fingerprint("data"),
        config.fingerprint("other data"),
        config.fingerprint("data", parent="f" * 64),
    }
    assert base not in others and len(others) == 5


def test_resumed_run_ends_with_the_weights_of_an_uninterrupted_one(pairs, tmp_path: Path) -> None:
    config = tiny_config()
    straight = train_module(config, pairs, workdir=tmp_path / "straight", progress=False)
    assert straight.complete and len(straight.history) == 6 and not straight.model.training

    first = train_module(config, pairs, workdir=tmp_path / "resumed", progress=False, stop_after=3)
    assert not first.complete and first.iterations_done == 3
    resumed = train_module(config, pairs, workdir=tmp_path / "resumed", progress=False)
    assert resumed.complete
    assert_same_weights(straight.model, resumed.model)
    assert resumed.history == straight.history
    assert not torch.equal(first.model.state_dict()["head.weight"], resumed.model.state_dict()["head.weight"])


def test_crash_between_checkpoints_resumes_from_the_last_one(pairs, tmp_path: Path) -> None:
    config = tiny_config()
    straight = train_module(config, pairs, workdir=tmp_path / "straight", progress=False)

    def crash(done: int, loss: float) -> None:
        if done == 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_module(config, pairs, workdir=tmp_path / "crashed", progress=False, callback=crash)
    state = torch.load(tmp_path / "crashed" / training.CHECKPOINT_FILE, weights_only=True)
    assert state["iteration"] == 4
    assert not list((tmp_path / "crashed").glob("*.tmp"))
    seen: list[int] = []
    resumed = train_module(
        config, pairs, workdir=tmp_path / "crashed", progress=False, callback=lambda done, loss: seen.append(done)
    )
    assert seen == [5, 6]
    assert_same_weights(straight.model, resumed.model)


def test_a_checkpoint_of_another_config_is_refused(pairs, tmp_path: Path) -> None:
    train_module(tiny_config(), pairs, workdir=tmp_path, progress=False, stop_after=2)
    with pytest.raises(ValueError, match="is a checkpoint of module .* not of"):
        train_module(tiny_config(lr=5e-4), pairs, workdir=tmp_path, progress=False)


def test_training_lowers_the_loss_and_restores_global_torch_settings(pairs, tmp_path: Path) -> None:
    deterministic, threads = torch.are_deterministic_algorithms_enabled(), torch.get_num_threads()
    rng_state = torch.get_rng_state()
    config = tiny_config(iterations=60, lr_milestones=(), lr=3e-3, checkpoint_every=60, batch_size=4)
    module = train_module(config, pairs, workdir=tmp_path, progress=False)
    assert np.mean(module.history[-10:]) < 0.7 * np.mean(module.history[:10])
    assert torch.are_deterministic_algorithms_enabled() == deterministic
    assert torch.get_num_threads() == threads
    assert torch.equal(torch.get_rng_state(), rng_state)


def test_bf16_autocast_trains(pairs, tmp_path: Path) -> None:
    module = train_module(tiny_config(iterations=2, bf16=True), pairs, workdir=tmp_path, progress=False)
    assert module.complete and all(np.isfinite(module.history))


def test_network_and_scale_must_agree(pairs, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="'dncnn' keeps the input size: its pairs must have scale 1"):
        train_module(tiny_config(network="dncnn", network_kwargs={"depth": 3, "width": 4}), pairs,
                     workdir=tmp_path, progress=False)


def test_cached_module_trains_once_then_loads(pairs, tmp_path: Path) -> None:
    calls: list[int] = []

    def load_pairs() -> list[tuple[np.ndarray, np.ndarray]]:
        calls.append(1)
        return pairs

    config = tiny_config()
    first = cached_module(config, load_pairs, "pairs-v1", cache_root=tmp_path, progress=False)
    folder = tmp_path / "sr_module" / config.fingerprint("pairs-v1")[:16]
    assert first.path == folder == training.module_folder(tmp_path, first.fingerprint)
    assert sorted(p.name for p in folder.iterdir()) == ["config.json", "history.csv", "key.json", "module.json",
                                                            "validation.csv",
                                                        "weights.pt"]
    assert not (tmp_path / "sr_module" / f".{first.fingerprint[:16]}.work").exists()
    metadata = json.loads((folder / "module.json").read_text())
    assert metadata["data_fingerprint"] == "pairs-v1" and metadata["iterations_done"] == 6
    assert metadata["kind"] == "sr_module" and metadata["fingerprint"] == first.fingerprint
    key = json.loads((folder / "key.json").read_text())
    assert key["digest"] == first.fingerprint and key["inputs"]["files"] == {"pairs": "pairs-v1"}
    assert "graspsr_lib.sr.networks.edsr" in key["inputs"]["code"]

    second = cached_module(config, load_pairs, "pairs-v1", cache_root=tmp_path, progress=False)
    assert calls == [1], "the second call must load the cached module, not train"
    assert_same_weights(first.model, second.model)
    assert second.history == first.history and second.fingerprint == first.fingerprint
    assert not second.model.training

    other = cached_module(tiny_config(seed=4), pairs, "pairs-v1", cache_root=tmp_path, progress=False)
    assert other.path != folder and calls == [1]


def test_load_module_round_trip_and_bad_folder(pairs, tmp_path: Path) -> None:
    module = train_module(tiny_config(iterations=2), pairs, workdir=tmp_path / "work", progress=False)
    training.save_module(module, tmp_path / "saved")
    loaded = load_module(tmp_path / "saved")
    assert loaded.config == module.config and loaded.iterations_done == 2
    assert_same_weights(module.model, loaded.model)
    with pytest.raises(FileNotFoundError, match=r"is not a saved SR module: missing \['module.json'"):
        load_module(tmp_path / "work")


def test_fine_tune_starts_from_the_parent_and_is_cached_under_its_own_fingerprint(pairs, tmp_path: Path) -> None:
    parent = cached_module(tiny_config(), pairs, "pairs-v1", cache_root=tmp_path, progress=False)
    child = fine_tune(parent, pairs, "pairs-v2", lr=1e-12, iterations=2, cache_root=tmp_path, progress=False)
    assert child.parent_fingerprint == parent.fingerprint
    assert child.fingerprint == child.config.fingerprint("pairs-v2", parent=parent.fingerprint)
    assert child.fingerprint != child.config.fingerprint("pairs-v2")
    assert (child.config.lr, child.config.iterations, child.config.lr_milestones) == (1e-12, 2, ())
    for key, value in parent.model.state_dict().items():
        torch.testing.assert_close(child.model.state_dict()[key], value, atol=1e-9, rtol=0)
    again = fine_tune(parent, [], "pairs-v2", lr=1e-12, iterations=2, cache_root=tmp_path, progress=False)
    assert again.path == child.path and again.parent_fingerprint == parent.fingerprint
    with pytest.raises(ValueError, match=r"keeps the parent's architecture: \['scale'\]"):
        fine_tune(parent, pairs, "pairs-v2", scale=4, cache_root=tmp_path)


def test_validation_holds_the_last_pairs_apart_and_records_a_curve(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    three = []
    for _ in range(3):
        lr = rng.integers(0, 256, (12, 14, 3), dtype=np.uint8)
        three.append((lr, lr.repeat(2, axis=0).repeat(2, axis=1)))
    config = tiny_config(validation_images=1, validate_every=2, validation_crop_px=8)
    module = train_module(config, three, workdir=tmp_path / "a", progress=False)
    assert [i for i, _ in module.validation] == [0, 2, 4, 6]
    # the held-apart pair never trains: changing it changes the curve, not the weights
    other = [three[0], three[1], (255 - three[2][0], 255 - three[2][1])]
    changed = train_module(config, other, workdir=tmp_path / "b", progress=False, data_fingerprint=module.data_fingerprint)
    assert_same_weights(module.model, changed.model)
    assert module.validation != changed.validation
    # resumed runs keep the curve; saved modules load it
    first = train_module(config, three, workdir=tmp_path / "c", progress=False, stop_after=3)
    assert [i for i, _ in first.validation] == [0, 2]
    resumed = train_module(config, three, workdir=tmp_path / "c", progress=False)
    assert resumed.validation == module.validation
    saved = training.save_module(module, tmp_path / "saved")
    assert load_module(saved).validation == module.validation
    with pytest.raises(ValueError, match="holds apart every one of the 3 training pairs"):
        train_module(tiny_config(validation_images=3, validate_every=2), three, workdir=tmp_path / "d", progress=False)
    with pytest.raises(ValueError, match="validate_every must be >= 1"):
        tiny_config(validation_images=1)


def test_channels_last_trains_the_same_network_to_float_rounding(pairs, tmp_path: Path) -> None:
    plain = train_module(tiny_config(), pairs, workdir=tmp_path / "plain", progress=False)
    fast = train_module(tiny_config(channels_last=True), pairs, workdir=tmp_path / "cl", progress=False)
    for key, value in plain.model.state_dict().items():
        assert torch.allclose(value, fast.model.state_dict()[key].contiguous(), atol=1e-4), key


def test_convergence_rule_on_curves() -> None:
    rising = [(i, 30.0 + i / 100) for i in range(0, 101, 10)]  # +0.25 dB over the last quarter
    flat = [(i, 30.0 + min(i, 50) / 100) for i in range(0, 101, 10)]
    late_drop = [(i, 30.0 + i / 1000 - (0.2 if i > 75 else 0.0)) for i in range(0, 101, 10)]
    assert training.convergence_of(rising, 100).converged is False
    assert training.convergence_of(rising, 100).gain_db == pytest.approx(0.30)
    assert training.convergence_of(flat, 100).converged is True
    assert training.convergence_of(late_drop, 100).converged is True
    assert training.convergence_of(flat[:7], 100) is None  # nothing after 3/4 of the run
    assert training.convergence_of([], 100) is None
    assert "0.05 dB over the last quarter" in training.CONVERGENCE_RULE


def test_convergence_rule_compares_best_values_not_the_point_at_three_quarters() -> None:
    # a plateau at 31 dB whose point at 3/4 dips by noise has not improved: the best so far stays 31.0
    dip = [(i, 31.0 - (0.1 if i == 70 else 0.0) + (0.02 if i == 90 else 0.0)) for i in range(0, 101, 10)]
    assert training.convergence_of(dip, 100).gain_db == pytest.approx(0.02)
    assert training.convergence_of(dip, 100).converged is True
    # a new best 0.08 dB above everything before 3/4 is still improving, dip or not
    late_rise = [(i, 31.0 - (0.1 if i == 70 else 0.0) + (0.08 if i == 100 else 0.0)) for i in range(0, 101, 10)]
    assert training.convergence_of(late_rise, 100).gain_db == pytest.approx(0.08)
    assert training.convergence_of(late_rise, 100).converged is False


def test_keep_best_returns_the_weights_of_the_best_validation_point(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    three = []
    for _ in range(3):
        lr = rng.integers(0, 256, (12, 14, 3), dtype=np.uint8)
        three.append((lr, lr.repeat(2, axis=0).repeat(2, axis=1)))
    # a rate high enough that the curve is not monotone, so the best point is not the last
    base = dict(validation_images=1, validate_every=1, validation_crop_px=8, iterations=6, lr=0.05,
                checkpoint_every=2)
    last = train_module(tiny_config(**base), three, workdir=tmp_path / "last", progress=False)
    best = train_module(tiny_config(keep_best=True, **base), three, workdir=tmp_path / "best", progress=False)
    assert last.selected_iteration is None and best.validation == last.validation
    points = dict(best.validation)
    chosen = max(points, key=lambda i: (points[i], -i))
    assert best.selected_iteration == chosen != 6  # the curve of these pairs peaks before the end
    crops = [training._validation_crop(lr, hr, best.config) for lr, hr in three[2:]]
    # the returned model scores the selected point's value on the held-apart crop, the last one its own
    assert training._validation_psnr(best.model, crops, best.config, torch.device("cpu")) == pytest.approx(points[chosen])
    assert training._validation_psnr(last.model, crops, last.config, torch.device("cpu")) == pytest.approx(points[6])
    # a resumed run selects the same point (the best weights travel in the checkpoint); the choice is saved
    train_module(tiny_config(keep_best=True, **base), three, workdir=tmp_path / "resumed", progress=False, stop_after=4)
    resumed = train_module(tiny_config(keep_best=True, **base), three, workdir=tmp_path / "resumed", progress=False)
    assert resumed.selected_iteration == chosen
    assert_same_weights(resumed.model, best.model)
    assert load_module(training.save_module(best, tmp_path / "saved")).selected_iteration == chosen
    with pytest.raises(ValueError, match="keep_best needs validation_images"):
        tiny_config(keep_best=True)
