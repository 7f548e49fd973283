"""evaluate_dataset: every row on the same images (self-ensembled rows on the declared subset), bicubic as the
reference, non-converged networks -> not testable; and the conclusion follows the verdicts."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
import torch

from graspsr_lib.grasp.crop import CropWindow, CroppedSample
from graspsr_lib.grasp.detector import build_detector
from graspsr_lib.sr.evaluation import SRMethod
from graspsr_lib.sr.experiments import SRSettings
from graspsr_lib.sr_grasp import cameras as cm
from graspsr_lib.sr_grasp import front_ends as fe
from graspsr_lib.sr_grasp import resolution as rs
from graspsr_lib.sr_grasp import tables as tb
from graspsr_lib.sr_grasp import verdicts as vd


def _samples(n: int) -> list[CroppedSample]:
    rng = np.random.default_rng(0)
    box = np.array([[[160, 170], [200, 170], [200, 190], [160, 190]]], float)
    return [CroppedSample(CropWindow(140, 60), rng.integers(0, 256, (360, 360, 3), dtype=np.uint8),
                          np.ones((360, 360), np.float32), box, np.zeros((0, 4, 2)), 0, 0) for _ in range(n)]


def _nearest(scale: int):
    return lambda lr: np.repeat(np.repeat(lr, scale, axis=0), scale, axis=1)


def _unconverged() -> SimpleNamespace:
    return SimpleNamespace(convergence=SimpleNamespace(converged=False, final_db=20.0, gain_db=0.5, rule="r"),
                           config=SimpleNamespace(network="edsr", scale=4), fingerprint="f" * 16)


@pytest.fixture(scope="module")
def result() -> rs.DatasetResult:
    torch.manual_seed(0)
    detector = build_detector("darknet19", input_size=360, width_mult=0.125, offset=True, channels="rgb").eval()
    low = build_detector("darknet19", input_size=90, width_mult=0.125, offset=True, channels="rgb").eval()
    ids = [11, 12, 13, 14, 15]
    ends = {4: [fe.bicubic_front_end(4),
                fe.FrontEnd(SRMethod("Nearest", 4, _nearest(4)), fe.RENDERED),
                fe.FrontEnd(SRMethod("Nearest+", 4, _nearest(4), self_ensemble=True), fe.RENDERED),
                fe.FrontEnd(SRMethod("Stuck", 4, _nearest(4), modules=(_unconverged(),)), fe.PHOTOGRAPHS)]}
    setup = rs.DatasetSetup("rendered", detector, _samples(5), ids, [cm.camera_named("x1"), cm.camera_named("x4")],
                            ends, {4: rs.LowresDetector(low, 4, False, "still learning")}, ["25", "35"],
                            rs.ensemble_subset(ids, 2, seed=0))
    return rs.evaluate_dataset(setup)


def test_every_row_is_scored_and_the_self_ensemble_only_on_the_subset(result: rs.DatasetResult) -> None:
    out = result.outcomes
    subset = set(rs.ensemble_subset([11, 12, 13, 14, 15], 2, seed=0))
    assert len(subset) == 2
    for row in (fe.BICUBIC, "Nearest", "Stuck", rs.LOWRES_ROW):
        assert sorted(out[(out["camera"] == "x4") & (out["row"] == row)]["image_id"]) == [11, 12, 13, 14, 15]
    assert set(out[out["row"] == "Nearest+"]["image_id"]) == subset
    assert list(out[out["camera"] == "x1"]["row"].unique()) == [rs.HIGH_RESOLUTION]


def test_reference_and_untestable_rows(result: rs.DatasetResult) -> None:
    table = result.table.set_index("row")
    assert table.loc[fe.BICUBIC, "verdict_25"] == "reference"
    assert table.loc["Stuck", "verdict_25"] == vd.NOT_TESTABLE and "had not converged" in table.loc["Stuck", "untestable_reason"]
    assert table.loc[rs.LOWRES_ROW, "verdict_35"] == vd.NOT_TESTABLE
    assert table.loc["Nearest+", "images"] == "ensemble subset"
    assert table.loc["Nearest", "verdict_25"] in (vd.HELPS, vd.NOT_RESOLVED)


def test_an_unconverged_360_detector_makes_every_row_untestable() -> None:
    torch.manual_seed(0)
    detector = build_detector("darknet19", input_size=360, width_mult=0.125, offset=True, channels="rgb").eval()
    ends = {4: [fe.bicubic_front_end(4), fe.FrontEnd(SRMethod("Nearest", 4, _nearest(4)), fe.RENDERED)]}
    setup = rs.DatasetSetup("real", detector, _samples(2), [1, 2], [cm.camera_named("x4")], ends, {}, ["25"], [1, 2],
                            detector_problem="Ours(360) did not converge (1 epochs)")
    table = rs.evaluate_dataset(setup).table.set_index("row")
    assert table.loc["Nearest", "verdict_25"] == vd.NOT_TESTABLE
    assert "Ours(360) did not converge" in table.loc["Nearest", "untestable_reason"]
    assert tb.conclusion(rs.evaluate_dataset(setup).table).startswith("No conclusion at this budget")


def test_front_ends_sharing_a_function_are_scored_once() -> None:
    torch.manual_seed(0)
    detector = build_detector("darknet19", input_size=360, width_mult=0.125, offset=True, channels="rgb").eval()
    calls = []

    def counted(lr: np.ndarray) -> np.ndarray:
        calls.append(lr.shape)
        return _nearest(2)(lr)

    ends = {2: [fe.bicubic_front_end(2), fe.FrontEnd(SRMethod("EDSR-PP", 2, counted), fe.RENDERED),
                fe.FrontEnd(SRMethod("EMBSR", 2, counted), fe.RENDERED)]}
    setup = rs.DatasetSetup("rendered", detector, _samples(3), [1, 2, 3], [cm.camera_named("x2")], ends, {}, ["25"],
                            [1, 2, 3])
    result = rs.evaluate_dataset(setup)
    assert len(calls) == 3  # three images, one pass for both rows
    table = result.table.set_index("row")
    assert table.loc["EDSR-PP", "acc_25"] == table.loc["EMBSR", "acc_25"]
    # the repeated line names the first and is counted once: one comparison, not two
    assert table.loc["EMBSR", "same_as"] == "EDSR-PP" and table.loc["EDSR-PP", "same_as"] == ""
    assert list(tb.sr_rows(result.table)["row"]) == ["EDSR-PP"]
    assert "2 testable" not in tb.conclusion(result.table) and "1 testable" in tb.conclusion(result.table)
    wide = tb.resolution_table(result.table, ["x2"], ["25"]).set_index("row")
    assert wide.loc["EMBSR", "x2_25_verdict"] == "same as EDSR-PP"
    assert wide.loc["EDSR-PP", "x2_25_verdict"] in vd.VERDICTS
    module = SimpleNamespace(config=SimpleNamespace(scale=2))
    x2 = {e.name: e for e in fe.sr_front_ends({"edsr_x2": module, "sr2to1": module, "sr4to2": module}, fe.RENDERED, 2,
                                              SRSettings(tile=64, overlap=8))}
    assert x2["EMBSR"].upscale is x2["EDSR-PP"].upscale and x2["EMBSR+"].self_ensemble


def test_wide_table_has_every_camera_and_threshold(result: rs.DatasetResult) -> None:
    wide = tb.resolution_table(result.table, ["x1", "x4"], ["25", "35"])
    assert {"x1_25", "x1_35", "x4_25", "x4_35", "x4_25_verdict", "sr_ms_x4"} <= set(wide.columns)
    assert len(wide) == len(result.table)


def test_ensemble_subset_is_fixed_and_declared() -> None:
    ids = list(range(100))
    first = rs.ensemble_subset(ids, 10, seed=3)
    assert first == rs.ensemble_subset(ids, 10, seed=3) and len(first) == 10 and set(first) <= set(ids)
    assert rs.ensemble_subset(ids, 0, seed=3) == ids


def _long(verdicts: dict[tuple[str, str], str]) -> pd.DataFrame:
    return pd.DataFrame([{"dataset": d, "camera": "x4", "row": "EDSR", "trained_on": fe.RENDERED, "images": "all",
                          "acc_25": 50.0, "verdict_25": v} for (d, _), v in verdicts.items()]
                        + [{"dataset": d, "camera": "x4", "row": fe.BICUBIC, "trained_on": fe.NONE, "images": "all",
                            "acc_25": 40.0, "verdict_25": "reference"} for d in ("rendered", "real")])


def test_conclusion_follows_the_verdicts() -> None:
    assert tb.conclusion(_long({("rendered", "a"): vd.HELPS, ("real", "a"): vd.HELPS})).startswith("SR helps at")
    assert tb.conclusion(_long({("rendered", "a"): vd.HELPS, ("real", "a"): vd.NOT_RESOLVED})).startswith(
        "SR helps only in some conditions")
    assert tb.conclusion(_long({("rendered", "a"): vd.NOT_RESOLVED, ("real", "a"): vd.NOT_TESTABLE})).startswith(
        "SR did not measurably help")
    assert tb.conclusion(_long({("rendered", "a"): vd.NOT_TESTABLE, ("real", "a"): vd.NOT_TESTABLE})).startswith(
        "No conclusion at this budget")


def test_ensemble_caveat_states_what_the_subset_can_resolve() -> None:
    # exact McNemar on (n, 0) discordant images: p = 2 / 2**n, below 0.05 from n = 6
    assert vd.min_discordant_to_resolve() == 6
    assert vd.mcnemar(5, 0).p >= vd.ALPHA > vd.mcnemar(6, 0).p
    assert vd.min_discordant_to_resolve(0.01) == 8  # 2 / 2**8 = 0.0078
    with pytest.raises(ValueError, match="alpha = 0"):
        vd.min_discordant_to_resolve(0.0)
    long = _long({("rendered", "a"): vd.NOT_RESOLVED}).assign(n_scored=60)
    assert tb.ensemble_caveat(long) == ""
    ensembled = long.iloc[[0]].assign(row="EDSR+", images="ensemble subset", n_scored=10)
    caveat = tb.ensemble_caveat(pd.concat([long, ensembled], ignore_index=True))
    assert "EDSR+" in caveat and "at most 10 images" in caveat and "at least 6 discordant" in caveat
    assert "60 points" in caveat
    tiny = tb.ensemble_caveat(pd.concat([long, ensembled.assign(n_scored=1)], ignore_index=True))
    assert "at most 1 image:" in tiny and "cannot show help" in tiny and "points" not in tiny


def test_front_end_named_finds_a_label_or_lists_them() -> None:
    ends = [fe.bicubic_front_end(4), fe.FrontEnd(SRMethod("EMBSR", 4, _nearest(4)), fe.RENDERED)]
    assert fe.front_end_named(ends, "EMBSR (rendered scenes)") is ends[1]
    with pytest.raises(ValueError, match="front end 'EMBSR \\(photographs \\(04\\)\\)'.*Bicubic"):
        fe.front_end_named(ends, "EMBSR (photographs (04))")


def test_modules_table_says_which_modules_came_from_the_cache() -> None:
    from graspsr_lib.sr_grasp.reports import modules_table

    def module(fingerprint: str) -> SimpleNamespace:
        return SimpleNamespace(config=SimpleNamespace(network="edsr", scale=2, iterations=10), iterations_done=10,
                               wall_time_s=3.0, fingerprint=fingerprint, convergence=None, selected_iteration=None)

    table = modules_table({fe.PHOTOGRAPHS: {"edsr_x2": module("a" * 64)}, fe.RENDERED: {"edsr_x2": module("b" * 64)}},
                          {"a" * 64})
    assert table["from_cache"].tolist() == [True, False]
    assert table["trained_on"].tolist() == [fe.PHOTOGRAPHS, fe.RENDERED]
