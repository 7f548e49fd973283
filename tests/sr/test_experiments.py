"""Chapter III orchestration: data split, size rules, protocols, "not run" rows, tables and verdicts."""
from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from graspsr_lib.sr import evaluation as ev
from graspsr_lib.sr import experiments as ex
from graspsr_lib.sr import tables
from graspsr_lib.sr.embedded import EMBEDDED_PHOTOS, load_embedded
from graspsr_lib.sr.embsr import ImageSet
from graspsr_lib.sr.metrics import psnr, quantize_8bit, rgb_to_y
from graspsr_lib.sr.protocol import bicubic_downscale
from graspsr_lib.sr.training import TrainedModule


def test_embedded_training_and_evaluation_images_never_overlap() -> None:
    data = ex.load_sr_data(None, n_train=0, n_eval=3, seed=0)
    assert data.kind == "embedded" and len(data.evaluation.images) == 3
    assert not set(data.train.images) & set(data.evaluation.images)
    groups = lambda names: {EMBEDDED_PHOTOS[n].group for n in names}  # noqa: E731
    assert not groups(data.train.images) & groups(data.evaluation.images)
    assert all(not EMBEDDED_PHOTOS[n].grey for n in data.evaluation.images)
    assert {n for n in data.train.images if EMBEDDED_PHOTOS[n].grey} == {
        n for n, photo in EMBEDDED_PHOTOS.items() if photo.grey}
    colour_only = ex.load_sr_data(None, n_train=0, n_eval=3, seed=0, grey_training=False)
    assert all(not EMBEDDED_PHOTOS[n].grey for n in colour_only.train.images)
    cropped = ex.load_sr_data(None, n_train=1, n_eval=1, seed=0, train_crop_px=100, eval_crop_px=100)
    assert len(cropped.train.images) == 1
    assert {im.shape for im in [*cropped.train.images.values(), *cropped.evaluation.images.values()]} == {(96, 96, 3)}


def test_validation_images_are_colour_training_side_images_put_last() -> None:
    data = ex.load_sr_data(None, n_train=3, n_eval=5, seed=0, n_validation=2)
    names = data.train.names
    assert len(names) == 5 and not set(names) & set(data.evaluation.images)
    held = names[-2:]
    assert all(not EMBEDDED_PHOTOS[n].grey for n in held)
    assert "held apart for validation" in data.description and all(n in data.description for n in held)
    plain = ex.load_sr_data(None, n_train=0, n_eval=5, seed=0)
    assert set(held) <= set(plain.train.images)
    with pytest.raises(ValueError, match="n_validation=4 leaves no colour training image"):
        ex.load_sr_data(None, n_train=0, n_eval=5, seed=0, n_validation=4)


def test_train_config_carries_validation_speed_and_srcnn_rate() -> None:
    settings = ex.SRSettings(iterations=300, validate_every=100, validation_images=2, srcnn_lr=1e-4, lr=1e-3,
                             lr_step_fraction=2 / 3, threads=2, x8_patch=16)
    config = settings.train_config("edsr", scale=2)
    assert (config.validation_images, config.validate_every, config.channels_last, config.threads) == (2, 100, True, 2)
    srcnn = settings.train_config("srcnn")
    assert srcnn.lr == pytest.approx(1e-4) and srcnn.lr_milestones == ((200, pytest.approx(1e-5)),)
    assert settings.train_config("edsr", scale=2).lr == pytest.approx(1e-3)
    assert ex.SRSettings(iterations=50, validate_every=1000).train_config("dncnn").validate_every == 50
    assert settings.for_dry_run().train_config("edsr").validation_images == 0
    assert ex.training_bf16("fp32") is False and ex.training_bf16("bf16") is True
    with pytest.raises(ValueError, match="precision must be one of"):
        ex.training_bf16("fp16")


def test_check_disjoint_catches_shared_names_paths_and_identical_files(tmp_path: Path) -> None:
    a, b, c = tmp_path / "a.png", tmp_path / "b.png", tmp_path / "c.png"
    for path, value in ((a, 1), (b, 2)):
        Image.fromarray(np.full((8, 8, 3), value, np.uint8)).save(path)
    shutil.copyfile(a, c)
    ex.check_disjoint({"a": a}, {"b": b})
    with pytest.raises(ValueError, match=r"names \['a'\]"):
        ex.check_disjoint({"a": a}, {"a": b})
    with pytest.raises(ValueError, match="overlap"):
        ex.check_disjoint({"a": a}, {"other": a})
    with pytest.raises(ValueError, match="identical files"):
        ex.check_disjoint({"a": a}, {"c": c})


def test_div2k_layout_is_used_when_present(tmp_path: Path) -> None:
    for split, ids in (("train", (1, 2)), ("valid", (801,))):
        folder = tmp_path / f"DIV2K_{split}_HR"
        folder.mkdir()
        for i in ids:
            Image.fromarray(np.full((40, 48, 3), i % 250, np.uint8)).save(folder / f"{i:04d}.png")
    data = ex.load_sr_data(tmp_path, n_train=0, n_eval=10, seed=0)
    assert data.kind == "real" and data.train.names == ["0001", "0002"] and data.evaluation.names == ["0801"]
    assert ev.bicubic_eval_pairs(data, 4, degradation="bicubic_x4")[0].lr_source.startswith("MATLAB bicubic")
    lr_folder = tmp_path / "DIV2K_valid_LR_bicubic" / "X4"
    lr_folder.mkdir(parents=True)
    Image.fromarray(np.zeros((9, 12, 3), np.uint8)).save(lr_folder / "0801x4.png")
    with pytest.raises(ValueError, match=r"HR image .*0801\.png .* and LR image .*0801x4\.png .* expected an LR image of 12x10"):
        ev.bicubic_eval_pairs(data, 4, degradation="bicubic_x4")


def test_sizes_not_divisible_by_the_scale_are_cropped_to_a_multiple_keeping_the_top_left() -> None:
    hr = load_embedded("astronaut")[:101, :99]
    lr = bicubic_downscale(hr, 4)
    assert lr.shape == (25, 24, 3)
    cropped = ev.check_pair(hr, lr, 4, hr_name="hr.png", lr_name="lr.png")
    assert np.array_equal(cropped, hr[:100, :96])
    with pytest.raises(ValueError, match=r"HR image hr\.png \(99x101 px, cropped to 96x100\) and LR image lr\.png "
                                         r"\(24x24 px\) do not match at x4: expected an LR image of 24x25 px"):
        ev.check_pair(hr, lr[:24], 4, hr_name="hr.png", lr_name="lr.png")
    data = ex.SRData("embedded", "test", None, ImageSet.from_images({"x": hr}), ImageSet.from_images({"x": hr}),
                     {"x": Path("x.png")}, {"x": Path("x.png")})
    pair = ev.bicubic_eval_pairs(data, 8)[0]
    assert pair.hr.shape == (96, 96, 3) and pair.lr.shape == (12, 12, 3)


def test_protocols_score_as_stated() -> None:
    rng = np.random.default_rng(0)
    hr = rng.integers(0, 256, (40, 40, 3), dtype=np.uint8)
    sr = np.clip(hr.astype(int) + rng.integers(-3, 4, hr.shape), 0, 255).astype(np.uint8)
    assert ev.DIV2K_CONVENTION.shave(4) == 10 and ev.BENCHMARK_CONVENTION.shave(4) == 4
    value, _ = ev.score(sr, hr, scale=4, protocol=ev.DIV2K_CONVENTION)
    assert value == psnr(sr, hr, channel="rgb", shave=10)
    value, _ = ev.score(sr, hr, scale=2, protocol=ev.BENCHMARK_CONVENTION)
    y = lambda image: quantize_8bit(rgb_to_y(image))  # noqa: E731
    assert value == psnr(y(sr), y(hr), channel="y", shave=2)
    assert ev.score(hr, hr, scale=2, protocol=ev.DIV2K_CONVENTION)[0] == math.inf


def test_registration_before_scoring_removes_a_translation() -> None:
    hr = load_embedded("coffee")[:96, :96]
    shifted = SRMethodShift(hr)
    pair = ev.EvalPair("coffee", hr, hr[::4, ::4], 4, "hr", "lr")
    rows = ev.evaluate([shifted], [pair], ev.DIV2K_CONVENTION, register_to_hr=True)
    row = rows.iloc[0]
    assert row.psnr_db > row.psnr_unregistered_db + 10
    assert (row.shift_y_px, row.shift_x_px) == pytest.approx((-2.0, 1.0), abs=0.05)


def SRMethodShift(hr: np.ndarray) -> ev.SRMethod:  # noqa: N802  (a method factory, named like the class)
    moved = np.roll(np.roll(hr, 2, axis=0), -1, axis=1)
    return ev.SRMethod("shifted HR", 4, lambda lr: moved)


def test_benchmark_table_is_not_run_when_the_set_is_absent(tmp_path: Path) -> None:
    names = ["Bicubic", "EDSR"]
    for root in (None, tmp_path / "Set5"):
        means, per_image = ev.benchmark_results(root, lambda s: [ev.bicubic_method(s)], (2, 4), names)
        assert per_image.empty and len(means) == 4
        assert means["psnr_db"].isna().all() and means["note"].str.startswith("not run").all()


def test_benchmark_table_on_the_reference_set5(sr_reference: Path) -> None:
    means, per_image = ev.benchmark_results(sr_reference / "Set5", lambda s: [ev.bicubic_method(s)], (2,), ["Bicubic"])
    assert len(per_image) == 5 and set(per_image["shave"]) == {2} and set(per_image["channel"]) == {"y"}
    assert means.loc[0, "psnr_db"] == pytest.approx(33.65, abs=0.02)
    classic = ev.bicubic_classic_rows(ev.benchmark_eval_pairs(sr_reference / "Set5", 2))
    assert classic.loc[0, "psnr_db"] == pytest.approx(classic.loc[0, "published_psnr_db"], abs=0.005)


def test_table_3_1_puts_the_thesis_edsr_column_beside_edsr_plus() -> None:
    ours = pd.DataFrame({"scale": [2, 2, 2, 2], "method": ["Bicubic", "EDSR", "EDSR+", "EMBSR"],
                         "psnr_db": [30.0, 31.0, 31.1, 31.2], "ssim": [0.9] * 4, "images": [3] * 4})
    table = tables.table_3_1(ours).set_index(["scale", "method"])
    assert table.loc[(2, "EDSR+"), "psnr_db_thesis"] == 35.12
    assert math.isnan(table.loc[(2, "EDSR"), "psnr_db_thesis"])
    assert table.loc[(8, "SRCNN"), "psnr_db_thesis"] != table.loc[(8, "SRCNN"), "psnr_db_thesis"]


def test_ntire_table_keeps_the_thesis_values_and_ours_in_separate_columns() -> None:
    ours = pd.DataFrame({"method": ["Bicubic", "EMBSR", "EMBSR (registered input, oracle)"],
                         "psnr_db": [20.0, 21.0, 21.5], "ssim": [0.5, 0.6, 0.61], "runtime_s": [0.1, 2.0, 2.1],
                         "images": [2, 2, 2]})
    table = tables.ntire_table("table_3_3", ours, ours_data="2 images: embedded photographs, synthetic x8")
    assert "psnr_db" not in table.columns and {"thesis_psnr_db", "ours_psnr_db"} <= set(table.columns)
    assert len(table) == 11 and list(table["method"][:9]) == [f"{n} method" for n in
                                                           ("1st", "2nd", "3rd", "4th", "5th", "6th", "7th", "8th")] + ["EMBSR"]
    rows = table.set_index("method")
    assert (rows.loc["EMBSR", "thesis_psnr_db"], rows.loc["EMBSR", "ours_psnr_db"]) == (25.331, 21.0)
    assert rows.loc["EMBSR", "thesis_runtime_s"] == 2.52 and rows.loc["EMBSR", "thesis_rank"] == 9
    assert math.isnan(rows.loc["Bicubic", "thesis_psnr_db"]) and math.isnan(rows.loc["1st method", "ours_psnr_db"])
    assert rows.loc["Bicubic", "ours_data"].startswith("2 images") and rows.loc["Bicubic", "thesis_data"] == ""
    assert rows.loc["1st method", "thesis_data"] == tables.NTIRE_THESIS_DATA and rows.loc["1st method", "ours_data"] == ""
    track2 = tables.ntire_table("table_3_4", ours.assign(psnr_unregistered_db=[19.0, 18.5, 21.4]), ours_data="x")
    assert "thesis_runtime_s" not in track2.columns and "ours_psnr_unregistered_db" in track2.columns
    assert list(track2["method"]) == ["1st method", "EMBSR", "3rd method", "Bicubic", "EMBSR (registered input, oracle)"]


def test_settings_schedule_budgets_and_dry_run() -> None:
    paper = ex.SRSettings()
    config = paper.train_config("edsr_pp", scale=2)
    assert (config.iterations, config.lr_milestones, config.batch_size, config.patch) == (
        300_000, ((100_000, 1e-5),), 16, 48)
    assert config.network_kwargs == {"n_resblocks": 32, "n_feats": 256, "res_scale": 0.1, "bicubic_residual": False,
                                     "variant": "thesis"}
    assert paper.train_config("dnresnet").network_kwargs == {"n_resblocks": 16, "n_feats": 128}
    assert paper.train_config("vdsr").patch == 96
    assert [paper.edsr_iterations(s) for s in (2, 4, 8)] == [300_000, 600_000, 1_100_000]
    assert ex.SRSettings(edsr_budget="module").edsr_iterations(8) == 300_000
    recycled = ex.SRSettings(recycle_pyramid=True)  # one long training, then a fine-tuning per coarser level
    assert [recycled.edsr_iterations(s) for s in (2, 4, 8)] == [300_000, 400_000, 700_000]
    assert recycled.embsr_config().recycle_pyramid and not paper.embsr_config().recycle_pyramid
    dry = paper.for_dry_run()
    assert (dry.iterations, dry.fine_tune_iterations, dry.sr_width, dry.sr_blocks) == (1, 1, 256, 32)
    assert dry.train_config("edsr_pp", scale=2).lr_milestones == ()
    with pytest.raises(ValueError, match="edsr_budget"):
        ex.SRSettings(edsr_budget="equal")  # type: ignore[arg-type]


def test_denoisers_train_for_dn_iterations_and_the_rest_for_iterations() -> None:
    settings = ex.SRSettings(iterations=3000, lr_step_fraction=2 / 3, dn_iterations=6000)
    for network in ("dncnn", "dnresnet"):
        config = settings.train_config(network)
        assert (config.iterations, config.lr_milestones) == (6000, ((4000, 1e-5),)), network
    assert settings.embsr_config().denoiser.iterations == 6000  # the tracks' dn_* modules too
    assert settings.embsr_config().sr_module.iterations == 3000
    assert settings.train_config("edsr", scale=4).iterations == 3000
    assert settings.train_config("dncnn", iterations=10).iterations == 10  # an explicit count wins
    assert ex.SRSettings(iterations=3000).train_config("dncnn").iterations == 3000  # None: as the others
    assert settings.for_dry_run().train_config("dncnn").iterations == 1
    for bad in (0, -5, 2.5, True):
        with pytest.raises(ValueError, match="dn_iterations"):
            ex.SRSettings(dn_iterations=bad)  # type: ignore[arg-type]


def test_training_cost_counts_recycled_modules_with_their_parents() -> None:
    def module(fingerprint: str, iterations: int, parent: str | None = None) -> TrainedModule:
        return TrainedModule(model=None, config=None, fingerprint=fingerprint, data_fingerprint="d",  # type: ignore[arg-type]
                             history=[], wall_time_s=float(iterations), iterations_done=iterations,
                             parent_fingerprint=parent)

    parent, child, other = module("p", 100), module("c", 10, "p"), module("o", 50)
    known = {m.fingerprint: m for m in (parent, child, other)}
    assert tables.training_cost([child, other], known) == (160, 160.0)
    assert tables.training_cost([child, parent], known) == (110, 110.0)


def test_single_networks_get_the_bicubic_residual_only_when_their_builder_takes_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    settings = ex.SRSettings(bicubic_residual=True)
    assert settings.train_config("srcnn").network_kwargs["bicubic_residual"] is True
    assert settings.train_config("vdsr").network_kwargs["bicubic_residual"] is True
    assert settings.train_config("edsr", scale=2).network_kwargs["bicubic_residual"] is True

    def srcnn(*, channels=(64, 32), kernels=(9, 1, 5)):  # noqa: ANN001, ANN202
        raise AssertionError("not built")

    monkeypatch.setitem(ex.NETWORKS, "srcnn", srcnn)
    assert "bicubic_residual" not in settings.train_config("srcnn").network_kwargs


def test_denoiser_draws_are_new_synthetic_draws_of_the_training_images(tmp_path: Path) -> None:
    hr = load_embedded("astronaut")[:96, :96].copy()
    images = ImageSet.from_images({"x": hr, "y": hr[::-1].copy()})
    data = ex.SRData("embedded", "test", None, images, images, {"x": Path("x.png"), "y": Path("y.png")},
                     {"x": Path("x.png"), "y": Path("y.png")})
    first = ex.track_inputs(data, "mild", side="train", seed=0)
    draws = ex.denoiser_draws(data, "mild", seed=0, draws=3)
    assert len(draws) == 2 and all(d.kind == "synthetic" and list(d.inputs) == ["x", "y"] for d in draws)
    assert len({first.fingerprint, *(d.fingerprint for d in draws)}) == 3
    assert [d.fingerprint for d in ex.denoiser_draws(data, "mild", seed=0, draws=3)] == [d.fingerprint for d in draws]
    assert ex.denoiser_draws(data, "mild", seed=0, draws=1) == ()
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="dn_draws"):
            ex.denoiser_draws(data, "mild", seed=0, draws=bad)  # type: ignore[arg-type]
    (tmp_path / "DIV2K_train_LR_mild").mkdir()
    real = ex.SRData("real", "test", tmp_path, images, images, {}, {}, div2k_root=tmp_path)
    assert ex.real_track_folder(real, "mild", side="train") == tmp_path / "DIV2K_train_LR_mild"
    assert ex.real_track_folder(real, "mild", side="evaluation") is None
    assert ex.denoiser_draws(real, "mild", seed=0, draws=8) == ()  # one degraded file per HR image


def test_dn_grey_first_draw_degrades_only_the_colour_photographs_again() -> None:
    hr = load_embedded("astronaut")[:96, :96].copy()
    grey = np.repeat(hr[..., :1], 3, axis=2)
    images = ImageSet.from_images({"g": grey, "x": hr, "y": hr[::-1].copy()})
    files = {n: Path(f"{n}.png") for n in images.images}
    data = ex.SRData("embedded", "test", None, images, images, files, files)
    every = ex.denoiser_draws(data, "mild", seed=0, draws=3)
    first = ex.denoiser_draws(data, "mild", seed=0, draws=3, grey="first_draw")
    assert [list(d.inputs) for d in every] == [["g", "x", "y"]] * 2
    assert [list(d.inputs) for d in first] == [["x", "y"]] * 2
    for a, b in zip(every, first):  # the same draws of the colour photographs (per-image seeds)
        assert all(np.array_equal(a.inputs[n], b.inputs[n]) for n in ("x", "y")) and a.fingerprint != b.fingerprint
    assert [d.fingerprint for d in ex.denoiser_draws(data, "mild", seed=0, draws=3, grey="none")] == \
        [d.fingerprint for d in first]
    assert ex.grey_left_out("none") and not ex.grey_left_out("first_draw") and not ex.grey_left_out("every_draw")
    with pytest.raises(ValueError, match="dn_grey must be one of"):
        ex.denoiser_draws(data, "mild", seed=0, draws=3, grey="some")
    with pytest.raises(ValueError, match="dn_grey must be one of"):
        ex.grey_left_out("colour")
    only_grey = ImageSet.from_images({"g": grey})
    data = ex.SRData("embedded", "test", None, only_grey, only_grey, {"g": files["g"]}, {"g": files["g"]})
    with pytest.raises(ValueError, match="every training image is grey"):
        ex.denoiser_draws(data, "mild", seed=0, draws=2, grey="first_draw")
    assert len(ex.denoiser_draws(data, "mild", seed=0, draws=2)) == 1
