"""EMBSR chains: module steps and order, output sizes, recycling, sequential re-training, registered pairs."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from graspsr_lib.sr import embsr, tracks
from graspsr_lib.sr.embedded import load_embedded
from graspsr_lib.sr.embsr import (
    DegradedSet,
    EMBSRConfig,
    ImageSet,
    chained_pairs,
    denoiser_pairs,
    embsr_chain,
    pyramid_level,
    run_chain,
    run_module,
    step_pairs,
    synthetic_track_inputs,
    track_seed,
    track1_role,
    train_pyramid_modules,
    train_track,
    train_track1,
    x4_target,
)
from graspsr_lib.sr.metrics import psnr
from graspsr_lib.sr.protocol import bicubic_downscale, modcrop
from graspsr_lib.sr.registration import shift_image
from graspsr_lib.sr.training import TrainConfig, build_module_network


def tiny_config(**changes: object) -> EMBSRConfig:
    """1-block, 4-channel EDSR-PP and DnResNet, 2 iterations of 2 patches of 4 px: milliseconds each."""
    common = dict(batch_size=2, patch=4, iterations=2, lr=1e-3, lr_milestones=(), threads=1, checkpoint_every=2)
    values: dict[str, object] = dict(
        sr_module=TrainConfig(network="edsr_pp", network_kwargs={"n_resblocks": 1, "n_feats": 4}, scale=2, **common),
        denoiser=TrainConfig(network="dnresnet", network_kwargs={"n_resblocks": 1, "n_feats": 4, "head_kernel": 3},
                             scale=1, **common),
        fine_tune_iterations=1, fine_tune_lr=1e-3, tile=64, overlap=4,
    )
    values.update(changes)
    return EMBSRConfig(**values)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def hr_set() -> ImageSet:
    """Two real-photo crops of 99 x 101 px (not multiples of 8: cropped to 96 x 96 by the rule)."""
    photo = load_embedded("astronaut")
    return ImageSet.from_images({"a": photo[100:199, 150:251].copy(), "b": photo[300:399, 200:301].copy()})


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("sr_modules")


@pytest.fixture(scope="module")
def track1(hr_set: ImageSet, cache: Path) -> dict:
    return train_track1(hr_set, tiny_config(), cache_root=cache, progress=False)


def test_pyramid_levels_crop_to_a_multiple_of_8_and_each_step_has_its_own_pairs(hr_set: ImageSet) -> None:
    hr = hr_set.images["a"]
    assert pyramid_level(hr, 1, multiple=8).shape == (96, 96, 3)
    assert np.array_equal(pyramid_level(hr, 1, multiple=8), hr[:96, :96])
    assert np.array_equal(pyramid_level(hr, 4, multiple=8), bicubic_downscale(modcrop(hr, 8), 4))
    for step, (lr_side, target_side) in {(8, 4): (12, 24), (4, 2): (24, 48), (2, 1): (48, 96)}.items():
        pairs, used, skipped = step_pairs(hr_set, step, patch=4)
        assert used == ["a", "b"] and skipped == []
        assert [(lr.shape[0], target.shape[0]) for lr, target in pairs] == [(lr_side, target_side)] * 2
        assert np.array_equal(pairs[0][0], pyramid_level(hr, step[0], multiple=8))
        assert np.array_equal(pairs[0][1], pyramid_level(hr, step[1], multiple=8))
    with pytest.raises(ValueError, match="no training image is large enough"):
        step_pairs(hr_set, (8, 4), patch=16)


def test_track1_modules_chain_in_order_and_the_x8_chain_outputs_8x(track1: dict, hr_set: ImageSet) -> None:
    assert list(track1) == ["sr8to4", "sr4to2", "sr2to1", "sr4to2_seq", "sr2to1_seq"]
    assert all(m.config.network == "edsr_pp" and m.config.scale == 2 for m in track1.values())
    chain = embsr_chain(track1, 8)
    assert chain.module_names == ["sr8to4", "sr4to2_seq", "sr2to1_seq"] and chain.scale == 8
    assert embsr_chain(track1, 4).module_names == ["sr4to2", "sr2to1"]
    assert embsr_chain(track1, 2).module_names == ["sr2to1"]
    assert embsr_chain(track1, 8, sequential_retraining=False).module_names == ["sr8to4", "sr4to2", "sr2to1"]
    lr = pyramid_level(hr_set.images["a"], 8, multiple=8)[:, :11]
    out = run_chain(chain, lr, tile=64, overlap=4)
    assert out.shape == (8 * 12, 8 * 11, 3) and out.dtype == np.uint8
    step = lr
    for _, module in chain.modules:
        step = run_module(module, step, self_ensemble=True, tile=64, overlap=4)
    assert np.array_equal(out, step)
    with pytest.raises(KeyError, match="dn_mild"):
        embsr_chain(track1, "mild")


def test_sequential_retraining_trains_on_the_ensemble_outputs_of_the_earlier_modules(
    hr_set: ImageSet, track1: dict, cache: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    captured: dict[str, list] = {}
    original = embsr.fine_tune

    def spy(parent, pairs, data_fingerprint, **kwargs):
        built = pairs()
        captured[parent.fingerprint] = built
        return original(parent, built, data_fingerprint, **kwargs)

    monkeypatch.setattr(embsr, "fine_tune", spy)
    config = tiny_config(fine_tune_iterations=2)
    modules = train_track1(hr_set, config, cache_root=cache, progress=False)
    x8 = {n: pyramid_level(hr, 8, multiple=8) for n, hr in hr_set.images.items()}
    expected = chained_pairs([modules["sr8to4"]], x8, {n: pyramid_level(hr, 2, multiple=8)
                                                      for n, hr in hr_set.images.items()},
                             self_ensemble=True, tile=64, overlap=4)
    got = captured[modules["sr4to2"].fingerprint]
    assert all(np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) for a, b in zip(got, expected))
    single = run_module(modules["sr8to4"], x8["a"], self_ensemble=False, tile=64, overlap=4)
    assert not np.array_equal(got[0][0], single), "the inputs must be the self-ensembled outputs"
    third = captured[modules["sr2to1"].fingerprint]
    two_steps = run_chain(embsr.Chain("p", (("1", modules["sr8to4"]), ("2", modules["sr4to2_seq"])), True),
                          x8["a"], tile=64, overlap=4)
    assert np.array_equal(third[0][0], two_steps) and np.array_equal(third[0][1], hr_set.images["a"][:96, :96])
    assert modules["sr4to2_seq"].parent_fingerprint == modules["sr4to2"].fingerprint


def test_recycled_modules_start_from_their_parents_weights(hr_set: ImageSet, track1: dict, cache: Path) -> None:
    config = tiny_config(fine_tune_lr=1e-12, sequential_retraining=False)
    base = train_track1(hr_set, config, cache_root=cache, progress=False)
    degraded = synthetic_track_inputs(hr_set, "mild", seed=1)
    modules = train_track(degraded, hr_set, base, config, cache_root=cache, progress=False)
    assert list(modules) == ["dn_mild", "sr4to2_mild", "sr2to1_mild"]
    torch.manual_seed(123)
    fresh = build_module_network(config.sr_module).state_dict()
    for name, parent in (("sr4to2_mild", "sr4to2"), ("sr2to1_mild", "sr2to1")):
        child, source = modules[name], base[parent]
        assert child.parent_fingerprint == source.fingerprint
        state, parent_state = child.model.state_dict(), source.model.state_dict()
        assert max(float((state[k].float() - parent_state[k].float()).abs().max()) for k in state) < 1e-6
        assert max(float((fresh[k].float() - parent_state[k].float()).abs().max()) for k in fresh) > 1e-2
    assert embsr_chain({**base, **modules}, "mild").module_names == ["dn_mild", "sr4to2_mild", "sr2to1_mild"]


def test_five_long_trainings_and_four_recycled_modules(hr_set: ImageSet, cache: Path) -> None:
    config = tiny_config(sequential_retraining=False)
    modules = dict(train_track1(hr_set, config, cache_root=cache, progress=False))
    for track in ("mild", "difficult"):
        degraded = synthetic_track_inputs(hr_set, track, seed=0)
        modules.update(train_track(degraded, hr_set, modules, config, cache_root=cache, progress=False))
    long = [n for n, m in modules.items() if m.parent_fingerprint is None]
    recycled = [n for n, m in modules.items() if m.parent_fingerprint is not None]
    assert long == ["sr8to4", "sr4to2", "sr2to1", "dn_mild", "dn_difficult"]
    assert recycled == ["sr4to2_mild", "sr2to1_mild", "sr4to2_difficult", "sr2to1_difficult"]
    chain = embsr_chain(modules, "difficult")
    lr = synthetic_track_inputs(hr_set, "difficult", seed=5).inputs["a"]
    assert run_chain(chain, lr, tile=64, overlap=4).shape == (96, 100, 3)


def test_recycled_pyramid_fine_tunes_each_coarser_module_from_the_finer(hr_set: ImageSet, cache: Path) -> None:
    config = tiny_config(recycle_pyramid=True, sequential_retraining=False, fine_tune_lr=1e-12)
    modules = train_track1(hr_set, config, cache_root=cache, progress=False)
    assert list(modules) == ["sr8to4", "sr4to2", "sr2to1"]
    assert modules["sr2to1"].parent_fingerprint is None
    assert modules["sr4to2"].parent_fingerprint == modules["sr2to1"].fingerprint
    assert modules["sr8to4"].parent_fingerprint == modules["sr4to2"].fingerprint
    assert modules["sr4to2"].iterations_done == config.fine_tune_iterations
    for child, parent in (("sr4to2", "sr2to1"), ("sr8to4", "sr4to2")):  # at a rate of 1e-12: the parent's weights
        state, parent_state = modules[child].model.state_dict(), modules[parent].model.state_dict()
        assert max(float((state[k].float() - parent_state[k].float()).abs().max()) for k in state) < 1e-6
    # the coarse module's own pairs: it is fine-tuned on the x4 -> x2 step, not on the parent's
    assert modules["sr4to2"].data_fingerprint != modules["sr2to1"].data_fingerprint
    # asking for the coarse module alone still trains its finer start, and returns only what was asked
    only = train_pyramid_modules(hr_set, config, ("sr4to2",), cache_root=cache, progress=False)
    assert list(only) == ["sr4to2"] and only["sr4to2"].fingerprint == modules["sr4to2"].fingerprint
    long = train_track1(hr_set, tiny_config(sequential_retraining=False), cache_root=cache, progress=False)
    assert all(m.parent_fingerprint is None for m in long.values())
    assert long["sr4to2"].fingerprint != modules["sr4to2"].fingerprint
    assert track1_role("sr4to2", modules["sr4to2"]) != track1_role("sr4to2", long["sr4to2"])
    with pytest.raises(ValueError, match="unknown modules"):
        train_pyramid_modules(hr_set, config, ("sr16to8",), cache_root=cache, progress=False)


def test_registered_pairs_are_aligned_and_misaligned_pairs_are_not(hr_set: ImageSet) -> None:
    targets = {n: pyramid_level(hr, 4, multiple=4) for n, hr in hr_set.images.items()}
    moved = {n: np.clip(np.rint(shift_image(t, 0.6, -0.8)), 0, 255).astype(np.uint8) for n, t in targets.items()}
    degraded = DegradedSet("mild", "synthetic", moved, "test")
    aligned = denoiser_pairs(degraded, hr_set, registered=True)
    misaligned = denoiser_pairs(degraded, hr_set, registered=False)
    for (a_in, a_target), (m_in, m_target) in zip(aligned, misaligned):
        assert a_in.shape == a_target.shape == m_in.shape == (22, 23, 3)
        assert np.array_equal(a_target, m_target)
        assert psnr(a_in, a_target, channel="rgb", shave=1) > psnr(m_in, m_target, channel="rgb", shave=1) + 3


def test_a_degraded_input_of_the_wrong_size_names_both_images(hr_set: ImageSet) -> None:
    wrong = DegradedSet("mild", "real", {"a": np.zeros((20, 24, 3), np.uint8), "b": np.zeros((24, 24, 3), np.uint8)},
                        "test", files={"a": Path("DIV2K_train_LR_mild/0001x4m.png")})
    with pytest.raises(ValueError, match=r"0001x4m\.png of shape \(20, 24, 3\).*HR image 'a'"):
        x4_target(wrong, hr_set, "a")


def test_synthetic_track_seeds_are_per_image_and_stable(hr_set: ImageSet) -> None:
    assert track_seed(0, "mild", "a") == track_seed(0, "mild", "a")
    assert len({track_seed(0, "mild", "a"), track_seed(0, "mild", "b"), track_seed(0, "difficult", "a"),
                track_seed(1, "mild", "a")}) == 4
    first, again = synthetic_track_inputs(hr_set, "mild", seed=2), synthetic_track_inputs(hr_set, "mild", seed=2)
    assert first.fingerprint == again.fingerprint and set(first.params) == {"a", "b"}
    assert first.inputs["a"].shape == (24, 25, 3)
    assert synthetic_track_inputs(hr_set, "difficult", seed=2).fingerprint != first.fingerprint


def test_configuration_errors() -> None:
    config = tiny_config()
    with pytest.raises(ValueError, match="x2 modules"):
        dataclasses.replace(config, sr_module=dataclasses.replace(config.sr_module, scale=4))
    with pytest.raises(ValueError, match="scale 1"):
        dataclasses.replace(config, denoiser=dataclasses.replace(config.denoiser, scale=2))
    with pytest.raises(ValueError, match="EMBSR chains exist"):
        embsr_chain({}, 3)


def test_extra_degradation_draws_never_train_on_the_held_apart_images(hr_set: ImageSet) -> None:
    first = synthetic_track_inputs(hr_set, "mild", seed=2)
    extra = [synthetic_track_inputs(hr_set, "mild", seed=s) for s in (3, 4)]
    pairs = embsr.denoiser_draw_pairs(first, extra, hr_set, registered=True, held_apart=1)
    alone = denoiser_pairs(first, hr_set, registered=True)
    # two extra draws of "a" (the held-apart "b" left out), then draw 0 of both, "b" last
    assert len(pairs) == 2 + len(alone)
    for (got_in, got_target), (want_in, want_target) in zip(pairs[-2:], alone):
        assert np.array_equal(got_in, want_in) and np.array_equal(got_target, want_target)
    b_inputs = [denoiser_pairs(d, hr_set, registered=True)[1][0] for d in extra]
    assert not any(p[0].shape == b.shape and np.array_equal(p[0], b) for p in pairs[:2] for b in b_inputs)
    assert not np.array_equal(pairs[0][0], pairs[1][0])  # two different draws of "a"
    assert np.array_equal(pairs[0][1][:10, :10], alone[0][1][:10, :10]) or pairs[0][1].shape != alone[0][1].shape
    with pytest.raises(ValueError, match="extra degradation draw 0"):
        embsr.denoiser_draw_pairs(first, [synthetic_track_inputs(hr_set, "difficult", seed=3)], hr_set,
                                  registered=True)
    with pytest.raises(ValueError, match="held_apart"):
        embsr.denoiser_draw_pairs(first, extra, hr_set, registered=True, held_apart=3)
    # an extra draw may hold some of the images (the colour ones), in the same order, never others
    only_a = [tracks.subset(d, ["a"]) for d in extra]
    part = embsr.denoiser_draw_pairs(first, only_a, hr_set, registered=True)
    assert len(part) == 2 + len(alone)
    assert all(np.array_equal(p[0], q[0]) for p, q in zip(part[:2], pairs[:2]))
    with pytest.raises(ValueError, match="same order"):
        embsr.denoiser_draw_pairs(first, [tracks.subset(extra[0], ["b", "a"])], hr_set, registered=True)


def test_a_denoiser_with_extra_draws_is_a_different_module(hr_set: ImageSet, cache: Path) -> None:
    config = dataclasses.replace(tiny_config().denoiser, validation_images=1, validate_every=1)
    first = synthetic_track_inputs(hr_set, "mild", seed=2)
    one = embsr.train_denoiser(config, first, hr_set, registered=True, cache_root=cache, progress=False)
    again = embsr.train_denoiser(config, first, hr_set, registered=True, extra_draws=(), cache_root=cache,
                                 progress=False)
    more = embsr.train_denoiser(config, first, hr_set, registered=True, cache_root=cache, progress=False,
                                extra_draws=[synthetic_track_inputs(hr_set, "mild", seed=3)])
    assert one.fingerprint == again.fingerprint != more.fingerprint


def test_colour_only_denoisers_leave_out_grey_training_images_but_keep_the_held_apart_ones(
        hr_set: ImageSet, cache: Path) -> None:
    grey = np.repeat(hr_set.images["a"][..., :1], 3, axis=2)
    images = ImageSet.from_images({"g": grey, "a": hr_set.images["a"], "h": grey.copy()})
    assert tracks.is_grey(grey) and not tracks.is_grey(hr_set.images["a"])
    assert tracks.colour_training_names(images, held_apart=1) == ["a", "h"]  # the grey held-apart "h" stays
    assert tracks.colour_training_names(images, held_apart=0) == ["a"]
    with pytest.raises(ValueError, match="every training image is grey"):
        tracks.colour_training_names(ImageSet.from_images({"g": grey, "a": hr_set.images["a"]}), held_apart=1)
    degraded = synthetic_track_inputs(images, "mild", seed=2)
    part = tracks.subset(degraded, ["a", "h"])
    assert list(part.inputs) == ["a", "h"] and set(part.params) == {"a", "h"}
    assert np.array_equal(part.inputs["a"], degraded.inputs["a"]) and part.fingerprint != degraded.fingerprint
    with pytest.raises(KeyError, match="no image"):
        tracks.subset(degraded, ["zz"])
    config = dataclasses.replace(tiny_config().denoiser, validation_images=1, validate_every=1)
    seen: list[int] = []
    original = tracks.denoiser_draw_pairs

    def spy(*args: object, **kwargs: object) -> list:
        pairs = original(*args, **kwargs)  # type: ignore[arg-type]
        seen.append(len(pairs))
        return pairs

    monkey = pytest.MonkeyPatch()
    monkey.setattr(tracks, "denoiser_draw_pairs", spy)
    try:
        every = tracks.train_denoiser(config, degraded, images, registered=True, cache_root=cache, progress=False)
        colour = tracks.train_denoiser(config, degraded, images, registered=True, colour_only=True, cache_root=cache,
                                       progress=False)
    finally:
        monkey.undo()
    assert seen == [3, 2] and every.fingerprint != colour.fingerprint
    # extra draws of the colour training image only ("first_draw"), with and without colour_only: the grey
    # held-apart "h" is in draw 0 alone, and "g" trains once or not at all
    colour_draw = tracks.subset(synthetic_track_inputs(images, "mild", seed=5), ["a"])
    monkey.setattr(tracks, "denoiser_draw_pairs", spy)
    try:
        once = tracks.train_denoiser(config, degraded, images, registered=True, extra_draws=[colour_draw],
                                     cache_root=cache, progress=False)
        never = tracks.train_denoiser(config, degraded, images, registered=True, extra_draws=[colour_draw],
                                      colour_only=True, cache_root=cache, progress=False)
    finally:
        monkey.undo()
    assert seen[2:] == [4, 3] and len({every.fingerprint, colour.fingerprint, once.fingerprint, never.fingerprint}) == 4
