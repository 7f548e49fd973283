"""Table 2.1 experiments: folds disjoint by object, trivial baseline, claim rule, summaries, plan checks."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from graspsr_lib.grasp import experiments as ex
from graspsr_lib.grasp.cornell import CornellDataset, CornellSample
from graspsr_lib.grasp.detector import build_detector
from graspsr_lib.grasp.rectangles import grasp_to_corners
from graspsr_lib.grasp.splits import SplitIndices, check_disjoint_by_object
from graspsr_lib.grasp.training import LoadedImage, TrainConfig, TrainedDetector
from graspsr_lib.report.thesis_numbers import thesis_table

# 11 objects with 1 to 3 images each (24 images), ids not contiguous
OBJECT_IMAGES = {3: 2, 7: 3, 8: 1, 12: 2, 15: 3, 21: 2, 22: 1, 30: 3, 31: 2, 40: 3, 41: 2}
NO_OFFSET = ex.RowSpec(360, False, "darknet19", "rgb")
RESNET = ex.RowSpec(360, True, "resnet50", "rgb")
ALEXNET = ex.RowSpec(360, True, "alexnet", "rgb")


def _dataset() -> CornellDataset:
    """Samples with ids and objects only (the splits read nothing else)."""
    samples, image_id = [], 100
    for object_id, n in OBJECT_IMAGES.items():
        for _ in range(n):
            samples.append(CornellSample(
                image_id=image_id, object_id=object_id, object_name=f"object_{object_id}", folder=Path("01"),
                rgb_path=Path(f"01/pcd{image_id:04d}r.png"), depth_path=None, pcd_path=None,
                positives=np.zeros((0, 4, 2)), negatives=np.zeros((0, 4, 2)),
                positives_nan_dropped=0, negatives_nan_dropped=0))
            image_id += 1
    return CornellDataset(Path("."), samples)


def _objects(dataset: CornellDataset, positions: np.ndarray) -> set[int]:
    return set(dataset.object_ids[positions].tolist())


def test_object_wise_folds_are_disjoint_by_object() -> None:
    dataset = _dataset()
    parts = ex.fold_splits(dataset, "object", k=5, seed=1, val_fraction=0.2)
    assert len(parts) == 5
    test_objects = []
    for p in parts:
        train, val, test = _objects(dataset, p.train), _objects(dataset, p.val), _objects(dataset, p.test)
        assert train and val and test
        assert not (train & val) and not (train & test) and not (val & test)
        assert sorted(np.concatenate([p.train, p.val, p.test]).tolist()) == list(range(len(dataset)))
        test_objects.append(test)
    assert set().union(*test_objects) == set(OBJECT_IMAGES)
    assert sum(len(t) for t in test_objects) == len(OBJECT_IMAGES)  # every object is tested exactly once
    assert [p.test.tolist() for p in parts] == [p.test.tolist() for p in
                                                 ex.fold_splits(dataset, "object", k=5, seed=1, val_fraction=0.2)]


def test_image_wise_folds_cover_every_image_once() -> None:
    dataset = _dataset()
    parts = ex.fold_splits(dataset, "image", k=5, seed=0, val_fraction=0.25)
    tests = np.concatenate([p.test for p in parts])
    assert sorted(tests.tolist()) == list(range(len(dataset)))
    for p in parts:
        assert not set(p.train.tolist()) & set(p.val.tolist())
        assert not (set(p.train.tolist()) | set(p.val.tolist())) & set(p.test.tolist())
        assert len(p.train) + len(p.val) + len(p.test) == len(dataset)
        assert len(p.val) == round(0.25 * (len(dataset) - len(p.test)))
    with pytest.raises(ValueError, match=r"split: expected one of \('image', 'object'\), got 'pixel'"):
        ex.fold_splits(dataset, "pixel", k=5, seed=0, val_fraction=0.25)


def test_a_split_leaking_an_object_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    dataset = _dataset()
    parts = ex.fold_splits(dataset, "object", k=5, seed=1, val_fraction=0.2)[0]
    # move one image of an object with several test images into training
    shared = next(i for i in parts.test if (dataset.object_ids[parts.test] == dataset.object_ids[i]).sum() > 1)
    leaking = SplitIndices(np.append(parts.train, shared), parts.val, parts.test[parts.test != shared])
    obj = int(dataset.object_ids[shared])
    with pytest.raises(AssertionError, match=rf"object {obj} is in folds 0 and 2"):
        check_disjoint_by_object([leaking.train, leaking.val, leaking.test], dataset.object_ids)

    real = ex.train_val_test

    def corrupted(folds, test_fold, val_fraction, *, seed, object_ids=None):
        p = real(folds, test_fold, val_fraction, seed=seed, object_ids=object_ids)
        return SplitIndices(np.append(p.train, p.test[0]), p.val, p.test)  # a test image also trained on

    monkeypatch.setattr(ex, "train_val_test", corrupted)
    with pytest.raises(AssertionError, match=r"object \d+ is in folds 0 and 2"):
        ex.fold_splits(dataset, "object", k=5, seed=1, val_fraction=0.2)


def test_whole_dataset_split_holds_out_whole_objects() -> None:
    dataset = _dataset()
    parts = ex.whole_dataset_split(dataset, val_fraction=0.2, seed=0)
    assert len(parts.test) == 0
    assert sorted(np.concatenate([parts.train, parts.val]).tolist()) == list(range(len(dataset)))
    assert not _objects(dataset, parts.train) & _objects(dataset, parts.val)
    assert len(_objects(dataset, parts.val)) == round(0.2 * len(OBJECT_IMAGES))


def _image(grasps: list[list[float]]) -> LoadedImage:
    positives = grasp_to_corners(np.array(grasps)) if grasps else np.zeros((0, 4, 2))
    return LoadedImage(0, 0, np.zeros((480, 640, 3), np.uint8), np.ones((480, 640), np.float32), positives,
                       np.zeros((0, 4, 2)))


def test_trivial_grasp_by_hand() -> None:
    train = [
        _image([[300.0, 200.0, 0.2, 60.0, 20.0], [310.0, 260.0, 1.0, 40.0, 30.0]]),  # classes 1 and 6
        _image([[350.0, 250.0, 0.17, 50.0, 10.0]]),  # class 1
        _image([]),
    ]
    np.testing.assert_allclose(ex.trivial_grasp(train, 360), [180.0, 180.0, math.pi / 18, 50.0, 20.0])
    scale = 224 / 360
    np.testing.assert_allclose(ex.trivial_grasp(train, 224), [112.0, 112.0, math.pi / 18, 50.0 * scale, 20.0 * scale])
    # the crop centre is the image centre (320, 240) for a 640x480 image, at both input sizes
    test = [_image([[320.0, 240.0, math.pi / 18, 50.0, 20.0]]), _image([[200.0, 150.0, 1.2, 50.0, 20.0]]),
            _image([])]
    for size in (360, 224):
        scores, unscorable = ex.score_trivial(train, test, size)
        assert unscorable == 1 and scores == {0.25: 50.0, 0.30: 50.0, 0.35: 50.0, 0.40: 50.0}


def _per_fold(rows: dict[ex.RowSpec, dict[int, float]], split: str = "object") -> pd.DataFrame:
    return pd.DataFrame([{"split": split, "fold": fold, "row": row.label(), "25": v, "30": v - 1.0, "35": v - 2.0,
                          "40": v - 3.0} for row, values in rows.items() for fold, v in values.items()])


def _verdicts(claims: pd.DataFrame) -> dict[tuple[str, str, str], str]:
    return {(r.claim, r.better, r.worse): r.pair_verdict for r in claims.itertuples()}


def test_judge_claims_rule() -> None:
    frame = pd.concat([
        _per_fold({
            ex.OURS_360: {0: 90.0, 1: 92.0, 2: 94.0},
            NO_OFFSET: {0: 80.0, 1: 83.0, 2: 84.0, 3: 99.0},  # fold 3 has no partner: ignored
            ex.OURS_224: {0: 95.0, 1: 96.0, 2: 97.0},
            ALEXNET: {0: 70.0, 1: 71.0, 2: 72.0},
            RESNET: {0: 72.0, 1: 75.0, 2: 70.0},
        }),
        _per_fold({ex.OURS_360: {0: 10.0, 1: 10.0}, NO_OFFSET: {0: 90.0, 1: 95.0}}, split="image"),
    ], ignore_index=True)
    claims = ex.judge_claims(frame, split="object", threshold=0.25)
    assert len(claims) == 4
    offset = claims[claims["claim"] == "offset beats no offset"].iloc[0]
    assert offset["shared_folds"] == 3 and offset["pair_verdict"] == offset["claim_verdict"] == "supported"
    assert offset["mean_difference"] == pytest.approx(29 / 3)
    assert offset["spread_of_difference"] == pytest.approx(np.std([10.0, 9.0, 10.0], ddof=1))
    size = claims[claims["claim"] == "360 beats 224"].iloc[0]
    assert size["mean_difference"] == pytest.approx(-4.0) and size["spread_of_difference"] == pytest.approx(1.0)
    assert size["pair_verdict"] == size["claim_verdict"] == "contradicted"
    backbone = claims[claims["claim"] == "Darknet-19 and ResNet-50 beat AlexNet"]
    verdicts = _verdicts(claims)
    assert verdicts[(backbone.iloc[0]["claim"], ex.OURS_360.label(), ALEXNET.label())] == "supported"
    # ResNet - AlexNet = 2, 4, -2: a small mean (1.3) against a large spread (3.1)
    assert verdicts[(backbone.iloc[0]["claim"], RESNET.label(), ALEXNET.label())] == "not resolved"
    assert set(backbone["claim_verdict"]) == {"not resolved"}  # one of two pairs fails: the claim is not supported

    worse_resnet = frame.copy()
    worse_resnet.loc[(worse_resnet["row"] == RESNET.label()), "25"] = [60.0, 61.0, 61.5]
    claims = ex.judge_claims(worse_resnet, split="object", threshold=0.25)
    backbone = claims[claims["claim"] == "Darknet-19 and ResNet-50 beat AlexNet"]
    assert backbone["pair_verdict"].tolist() == ["supported", "contradicted"]
    assert set(backbone["claim_verdict"]) == {"contradicted"}

    # one shared fold: never resolved, whatever the difference
    one_fold = frame[(frame["fold"] == 0) | (frame["split"] == "image")]
    claims = ex.judge_claims(one_fold, split="object", threshold=0.25)
    assert set(claims["pair_verdict"]) == {"not resolved"} and set(claims["shared_folds"]) == {1}
    assert claims["spread_of_difference"].isna().all()
    # the image-wise rows are judged only when asked for
    image = ex.judge_claims(frame, split="image", threshold=0.25)
    offset = image[image["claim"] == "offset beats no offset"].iloc[0]
    assert offset["pair_verdict"] == "contradicted" and offset["mean_difference"] == pytest.approx(-82.5)
    # another threshold column
    at_40 = ex.judge_claims(frame, split="object", threshold=0.40)
    assert set(at_40["threshold"]) == {"40"}


def test_summarise_mean_and_spread() -> None:
    frame = _per_fold({ex.OURS_360: {0: 90.0, 1: 92.0, 2: 97.0}, ALEXNET: {0: 70.0}})
    summary = ex.summarise(frame).set_index("row")
    ours = summary.loc[ex.OURS_360.label()]
    assert ours["folds"] == 3 and ours["split"] == "object"
    assert ours["25_mean"] == pytest.approx(93.0) and ours["40_mean"] == pytest.approx(90.0)
    assert ours["25_std"] == pytest.approx(np.std([90.0, 92.0, 97.0], ddof=1))
    alex = summary.loc[ALEXNET.label()]
    assert alex["folds"] == 1 and alex["25_mean"] == 70.0 and math.isnan(alex["25_std"])


def test_plan_and_row_labels_are_checked() -> None:
    widths = {"darknet19": 0.125, "resnet50": 0.125, "alexnet": 0.125}
    config = TrainConfig(epochs=1)
    ex.Plan(folds={(ex.OURS_360.label(), "object"): 5}, width_mult=widths, config=config)
    with pytest.raises(ValueError, match=r"row 'Darknet-19 999 offset RGB': expected one of \["):
        ex.Plan(folds={("Darknet-19 999 offset RGB", "object"): 1}, width_mult=widths, config=config)
    with pytest.raises(ValueError, match=r"split 'pixel' of row .*expected one of \('image', 'object'\)"):
        ex.Plan(folds={(ex.OURS_360.label(), "pixel"): 1}, width_mult=widths, config=config)
    with pytest.raises(ValueError, match=r"6 folds for 'Darknet-19 360 offset RGB' object-wise; expected 0\.\.5"):
        ex.Plan(folds={(ex.OURS_360.label(), "object"): 6}, width_mult=widths, config=config)
    with pytest.raises(ValueError, match=r"-1 folds"):
        ex.Plan(folds={(ex.OURS_360.label(), "image"): -1}, width_mult=widths, config=config)
    for row in ex.THESIS_ROWS:
        assert ex.row_from_label(row.label()) == row
    assert ex.row_from_label("Darknet-19 224 offset RGB") == ex.OURS_224
    with pytest.raises(ValueError, match=r"row 'darknet19': expected one of \['ResNet-50 360 offset RG-D'"):
        ex.row_from_label("darknet19")


def test_thesis_rows_match_the_thesis_table() -> None:
    table = thesis_table("table_2_1")
    ours = table[table["method"] == "Ours"]
    keys = ["method", "input_size", "offset", "backbone", "data_type"]
    expected = [tuple(r) for r in ours[keys].astype(object).itertuples(index=False)]
    got = [tuple(row.thesis_key()[k] for k in keys) for row in ex.THESIS_ROWS]
    assert got == expected and len(got) == 8
    assert len({row.label() for row in ex.THESIS_ROWS}) == 8
    assert set(ex.CLAIM_ROWS) <= set(ex.THESIS_ROWS)
    assert {b for c in ex.CLAIMS for pair in c.pairs for b in pair} <= set(ex.CLAIM_ROWS)


def test_cross_validate_selects_on_validation_folds_only(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    dataset = _dataset()
    images = {i: _image([[320.0, 240.0, 0.3, 50.0, 20.0]]) for i in range(len(dataset))}
    model = build_detector("darknet19", input_size=360, width_mult=0.125).eval()
    calls = []

    def fake_cached(spec, config, dataset_, train_indices, val_indices, cache_root, **kwargs):
        calls.append((spec, np.asarray(train_indices), np.asarray(val_indices)))
        return TrainedDetector(model, pd.DataFrame(), {"best_epoch": 1, "train_seconds": 0.0, "from_cache": False,
                                                       "pretrained": False, "key": f"key{len(calls)}"})

    monkeypatch.setattr(ex, "cached_detector", fake_cached)
    plan = ex.Plan(folds={(ex.OURS_360.label(), "object"): 2, (ex.OURS_224.label(), "image"): 1},
                   width_mult={"darknet19": 0.125}, config=TrainConfig(epochs=1), k=5, val_fraction=0.2, seed=1)
    per_fold, models = ex.cross_validate(dataset, images, plan, tmp_path, progress=False)
    splits = {s: ex.fold_splits(dataset, s, k=5, seed=1, val_fraction=0.2) for s in ex.SPLITS}
    jobs = [(ex.OURS_360, "object", 0), (ex.OURS_360, "object", 1), (ex.OURS_224, "image", 0)]
    assert len(calls) == 3 and set(models) == {(r.label(), s, f) for r, s, f in jobs}
    for (spec, train, val), (row, split, fold) in zip(calls, jobs):
        test = splits[split][fold].test
        assert spec == row.detector(0.125)
        assert not set(train.tolist()) & set(test.tolist()) and not set(val.tolist()) & set(test.tolist())
        np.testing.assert_array_equal(val, splits[split][fold].val)
        if split == "object":
            assert not _objects(dataset, val) & _objects(dataset, test)
    baseline = per_fold[per_fold["row"] == "trivial baseline"]
    assert sorted(zip(baseline["split"], baseline["fold"])) == [("image", 0), ("object", 0), ("object", 1)]
    rows = per_fold[per_fold["row"] != "trivial baseline"]
    assert len(rows) == 3 and rows["model_key"].tolist() == ["key1", "key2", "key3"]
    for r in rows.itertuples():
        assert r.n_test == len(splits[r.split][r.fold].test) and r.unscorable == 0
    assert rows["25"].between(0.0, 100.0).all() and rows["best_epoch"].tolist() == [1, 1, 1]
    # the trivial baseline's crop-centre grasp is the test images' positive up to the mean size: all correct
    assert (baseline["25"] == 100.0).all()
