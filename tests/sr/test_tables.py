"""Chapter III tables, evaluation against doing nothing, and the computed findings of 04/05."""
from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from graspsr_lib.sr import evaluation as ev
from graspsr_lib.sr import experiments as ex
from graspsr_lib.sr import findings, tables
from graspsr_lib.sr import track_evaluation as te
from graspsr_lib.sr.embedded import load_embedded
from graspsr_lib.sr.embsr import ImageSet
from graspsr_lib.sr.training import TrainedModule, build_module_network
from graspsr_lib.sr.verdicts import untestable_methods


def small_data(names: tuple[str, ...] = ("coffee", "chelsea", "astronaut"), side: int = 160) -> ex.SRData:
    images = ImageSet.from_images({n: np.ascontiguousarray(load_embedded(n)[:side, :side]) for n in names})
    files = {n: Path(f"{n}.png") for n in names}
    return ex.SRData("embedded", "test crops", None, images, images, files, files)


def test_track_inputs_pass_the_shift_factor_through_and_refuse_it_with_real_files(tmp_path: Path) -> None:
    data = small_data(("coffee",))
    default = ex.track_inputs(data, "mild", side="evaluation", seed=0)
    harder = ex.track_inputs(data, "mild", side="evaluation", seed=0, shift_factor=3.0)
    shift = lambda d: (d.params["coffee"].shift_y_px, d.params["coffee"].shift_x_px)  # noqa: E731
    assert shift(harder) == pytest.approx(tuple(3.0 * v for v in shift(default)))
    (tmp_path / "DIV2K_valid_LR_mild").mkdir()
    real = ex.SRData("real", "DIV2K", tmp_path, data.train, data.evaluation, data.train_files, data.eval_files,
                     div2k_root=tmp_path)
    with pytest.raises(ValueError, match="shift_factor = 2.0 applies to the synthetic tracks only"):
        ex.track_inputs(real, "mild", side="evaluation", seed=0, shift_factor=2.0)


def test_table_3_2_scores_doing_nothing_registered_and_as_given() -> None:
    data = small_data()
    degraded = ex.track_inputs(data, "mild", side="evaluation", seed=0, shift_factor=2.0)
    settings = ex.SRSettings(dncnn_depth=3, dncnn_width=4)
    config = settings.train_config("dncnn", iterations=1)
    untrained = TrainedModule(model=build_module_network(config).eval(), config=config, fingerprint="f" * 40,
                              data_fingerprint="d", history=[], wall_time_s=0.0, iterations_done=0)
    per_image = te.evaluate_denoisers({"DnCNN": untrained, "DnCNN (aligned)": untrained}, degraded, data, settings)
    assert list(dict.fromkeys(per_image["method"])) == [
        tables.REGISTERED_INPUT, "DnCNN", "DnCNN (aligned)", tables.UNREGISTERED_INPUT, "DnCNN (unregistered input)"]
    assert set(per_image["shave"]) == {6} and len(per_image) == 5 * 3
    values = per_image.pivot(index="image", columns="method", values="psnr_db")
    assert (values[tables.REGISTERED_INPUT] > values[tables.UNREGISTERED_INPUT]).all()
    gains = tables.registration_gain_table(per_image)
    row = gains.iloc[-1]
    assert row.comparison == f"{tables.REGISTERED_INPUT} - {tables.UNREGISTERED_INPUT}" and row.images == 3
    assert row.gain_db_ours == pytest.approx((values[tables.REGISTERED_INPUT] - values[tables.UNREGISTERED_INPUT]).mean())
    assert math.isnan(row.gain_db_thesis)
    table = tables.table_3_2(ev.summarise(per_image, ["method"])).set_index("method")
    assert table.loc["DnCNN (aligned)", "psnr_db_thesis"] == 29.439
    assert math.isnan(table.loc[tables.REGISTERED_INPUT, "psnr_db_thesis"])


def test_registration_gain_beside_the_thesis_and_its_note() -> None:
    rows = []
    for method, values in (("DnCNN", [30.0, 31.0, 32.0]), ("DnCNN (aligned)", [30.5, 31.6, 32.4]),
                           ("DnCNN (unregistered input)", [25.0, 26.0, 27.0]),
                           (tables.REGISTERED_INPUT, [33.0, 34.0, 35.0]), (tables.UNREGISTERED_INPUT, [32.8, 33.9, 34.6])):
        rows += [{"scale": 1, "method": method, "image": f"i{k}", "psnr_db": v} for k, v in enumerate(values)]
    gains = tables.registration_gain_table(pd.DataFrame(rows)).set_index("comparison")
    assert list(gains.index) == ["DnCNN (aligned) - DnCNN", "DnCNN (aligned) - DnCNN (unregistered input)",
                                 f"{tables.REGISTERED_INPUT} - {tables.UNREGISTERED_INPUT}"]
    training = gains.loc["DnCNN (aligned) - DnCNN"]
    assert training.gain_db_ours == pytest.approx(0.5) and training.gain_db_thesis == pytest.approx(8.434)
    assert training.se_db_ours == pytest.approx(np.std([0.5, 0.6, 0.4], ddof=1) / np.sqrt(3))
    both = gains.loc["DnCNN (aligned) - DnCNN (unregistered input)"]
    assert both.gain_db_ours == pytest.approx(5.5) and both.gain_db_thesis == pytest.approx(8.434)
    assert both.registered == "training pairs and evaluation input"
    shifts = pd.DataFrame({"image": ["i0"], "drawn_dy_lr_px": [0.5], "drawn_dx_lr_px": [0.0],
                           "estimated_dy_lr_px": [-0.3], "estimated_dx_lr_px": [0.4]})
    note = findings.registration_note(gains.reset_index(), shifts, kind="synthetic", shift_factor=1.0)
    assert "registering the training pairs: DnCNN (aligned) - DnCNN: +0.50 dB (SE 0.06, 3 images); thesis +8.43 dB" in note
    assert "DnCNN (aligned) - DnCNN (unregistered input): +5.50 dB" in note
    assert "+-4 HR px (+-1 x4 LR px; shift_factor = 1)" in note and "0.50 LR px on average" in note
    assert "trained on registered pairs gain only +0.50 dB (DnCNN) over those trained on misaligned pairs" in note
    assert "gives no size of the misalignment" in note
    assert "+-8 HR px (+-2 x4 LR px" in findings.registration_note(gains.reset_index(), shifts, kind="synthetic",
                                                                 shift_factor=2.0)


def test_input_shifts_recover_the_drawn_shift() -> None:
    data = small_data(("coffee",), side=128)
    degraded = ex.track_inputs(data, "mild", side="evaluation", seed=0, shift_factor=2.0)
    shifts = findings.input_shifts(degraded, data.evaluation).iloc[0]
    assert shifts.estimated_dy_lr_px == pytest.approx(-shifts.drawn_dy_lr_px, abs=0.25)
    assert shifts.estimated_dx_lr_px == pytest.approx(-shifts.drawn_dx_lr_px, abs=0.25)


def test_misalignment_note_states_the_computed_costs() -> None:
    means = pd.DataFrame({"method": ["Bicubic", "EMBSR", te.REGISTERED_INPUT_EMBSR],
                          "psnr_db": [24.6, 25.5, 25.6], "psnr_unregistered_db": [22.0, 21.3, 25.58]})
    note = findings.misalignment_note(means, registered_input=te.REGISTERED_INPUT_EMBSR)
    assert "EMBSR is -0.70 dB against Bicubic (21.30 vs 22.00 dB)" in note
    assert "after registering each output to HR it is +0.90 dB" in note
    assert "costs EMBSR more (4.20 dB) than Bicubic (2.60 dB)" in note
    assert "agree within 0.02 dB" in note
    far = means.assign(psnr_unregistered_db=[22.0, 21.3, 24.0])
    assert "still differ by 1.60 dB" in findings.misalignment_note(far, registered_input=te.REGISTERED_INPUT_EMBSR)
    assert findings.misalignment_note(means.iloc[:2], registered_input="X").startswith("not run")


def test_module_table_has_the_convergence_columns() -> None:
    import torch

    def module(fingerprint: str, validation: list[tuple[int, float]]) -> TrainedModule:
        config = ex.SRSettings(sr_blocks=1, sr_width=4).train_config("edsr", scale=2, iterations=400)
        return TrainedModule(model=torch.nn.Conv2d(3, 3, 1), config=config, fingerprint=fingerprint,
                             data_fingerprint="d", history=[0.1], wall_time_s=1.0, iterations_done=400,
                             validation=validation)

    named = {"a": module("a" * 40, [(100, 29.0), (300, 29.7), (400, 30.0)]), "b": module("b" * 40, [])}
    table = tables.module_table(named, {"b" * 40}, {"a": "baseline x2"}).set_index("module")
    assert table.loc["a", "converged"] == False  # noqa: E712  (pandas boolean NA-aware dtype)
    assert table.loc["a", "val_gain_last_quarter_db"] == pytest.approx(0.3)
    assert table.loc["b", "converged"] is pd.NA and math.isnan(table.loc["b", "val_gain_last_quarter_db"])
    assert list(table["origin"]) == ["trained in this run", "cache"]
    assert "not converged" in ev_untestable(named["a"])


def ev_untestable(module: TrainedModule) -> str:
    """The not-testable reason a method on ``module`` gets (through the real ``convergence`` property)."""
    method = ev.SRMethod("EDSR", 2, lambda lr: lr, (module,))
    return untestable_methods([method])[(2, "EDSR")]


def test_training_cost_counts_a_parent_once() -> None:
    def module(fingerprint: str, iterations: int, parent: str | None = None) -> TrainedModule:
        return TrainedModule(model=None, config=None, fingerprint=fingerprint, data_fingerprint="d",  # type: ignore[arg-type]
                             history=[], wall_time_s=1.0, iterations_done=iterations, parent_fingerprint=parent)

    parent = module("p", 100)
    known = {"p": parent}
    assert tables.training_cost([module("c1", 10, "p"), module("c2", 20, "p")], known) == (130, 3.0)


def test_recycling_count_counts_modules_with_a_parent() -> None:
    table = pd.DataFrame({"module": ["sr2to1", "sr4to2", "dn_mild", "sr4to2_mild", "edsr_x4"],
                          "role": ["long", "recycled", "long", "recycled", "baseline"],
                          "parent": ["", "abc", "", "def", ""]})
    assert tables.recycling_count(table) == "2 long, 2 recycled"
