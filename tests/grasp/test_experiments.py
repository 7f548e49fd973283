"""Table 2.1 experiments: folds disjoint by object, trivial baseline, summaries, convergence per fold, plan checks
(the claim rule: tests/grasp/test_claims.py)."""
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

    def corrupted(folds, test_fold, val_fraction, *, seed, object_ids=None, min_val_images=0):
        p = real(folds, test_fold, val_fraction, seed=seed, object_ids=object_ids, min_val_images=min_val_images)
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


def test_summarise_mean_and_spread() -> None:
    frame = _per_fold({ex.OURS_360: {0: 90.0, 1: 92.0, 2: 97.0}, ALEXNET: {0: 70.0}})
    summary = ex.summarise(frame).set_index("row")
    ours = summary.loc[ex.OURS_360.label()]
    assert ours["folds"] == 3 and ours["split"] == "object"
    assert ours["25_mean"] == pytest.approx(93.0) and ours["40_mean"] == pytest.approx(90.0)
    assert ours["25_std"] == pytest.approx(np.std([90.0, 92.0, 97.0], ddof=1))
    alex = summary.loc[ALEXNET.label()]
    assert alex["folds"] == 1 and alex["25_mean"] == 70.0 and math.isnan(alex["25_std"])
    assert "converged" not in summary.columns  # no convergence judged: no column

    judged = frame.assign(converged=[True, False, True, True])
    judged = pd.concat([judged, pd.DataFrame([{"split": "object", "fold": 0, "row": "trivial baseline", "25": 5.0,
                                               "30": 5.0, "35": 5.0, "40": 5.0, "converged": None}])], ignore_index=True)
    summary = ex.summarise(judged).set_index("row")
    assert not summary.loc[ex.OURS_360.label(), "converged"]
    assert summary.loc[ex.OURS_360.label(), "not_converged_folds"] == [1]
    assert bool(summary.loc[ALEXNET.label(), "converged"]) and summary.loc[ALEXNET.label(), "not_converged_folds"] == []
    assert summary.loc["trivial baseline", "converged"] is None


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
        return TrainedDetector(model, pd.DataFrame({"epoch": [1, 2, 3, 4], "val_25": [5.0, 5.0, 5.0, 5.0]}),
                               {"best_epoch": 1, "train_seconds": 0.0, "from_cache": False,
                                "pretrained": False, "key": f"key{len(calls)}"})

    monkeypatch.setattr(ex, "cached_detector", fake_cached)
    plan = ex.Plan(folds={(ex.OURS_360.label(), "object"): 2, (ex.OURS_224.label(), "image"): 1},
                   width_mult={"darknet19": 0.125}, config=TrainConfig(epochs=1), k=5, val_fraction=0.2, seed=1)
    per_fold, models, outcomes = ex.cross_validate(dataset, images, plan, tmp_path, progress=False)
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
    # a flat curve, and no margin over a perfect trivial baseline: no fold converged, with the reason
    assert not rows["converged"].any() and rows["convergence_reason"].str.contains("at the trivial level").all()
    assert (rows["plateau_gain_points"] == 0.0).all() and (rows["epochs_done"] == 4).all()
    np.testing.assert_allclose(rows["margin_over_trivial_points"], rows["25"] - 100.0)
    # one outcome line per (row, fold, test image), their mean the fold's score
    assert len(outcomes) == sum(len(splits[r.split][r.fold].test) for r in rows.itertuples())
    for _, r in rows.iterrows():
        mine = outcomes[(outcomes["row"] == r["row"]) & (outcomes["split"] == r["split"]) & (outcomes["fold"] == r["fold"])]
        test = splits[r["split"]][r["fold"]].test
        assert sorted(mine["image_id"]) == sorted(images[int(i)].image_id for i in test)
        assert 100.0 * mine.loc[mine["scorable"], "correct_25"].mean() == pytest.approx(r["25"])


def test_min_val_images_grows_the_validation_objects_of_every_fold_and_of_the_transfer_split() -> None:
    dataset = _dataset()
    plain = ex.fold_splits(dataset, "object", k=3, seed=1, val_fraction=0.1)
    grown = ex.fold_splits(dataset, "object", k=3, seed=1, val_fraction=0.1, min_val_images=8)
    for a, b in zip(plain, grown):
        np.testing.assert_array_equal(a.test, b.test)  # the fold construction rule is untouched
        assert len(b.val) >= 8 > len(a.val) and set(a.val.tolist()) <= set(b.val.tolist())
        assert not _objects(dataset, b.val) & (_objects(dataset, b.train) | _objects(dataset, b.test))
    whole = ex.whole_dataset_split(dataset, val_fraction=0.1, seed=0, min_val_images=8)
    assert len(whole.val) >= 8 and not _objects(dataset, whole.train) & _objects(dataset, whole.val)
