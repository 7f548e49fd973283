"""The rendered Cornell-format dataset: layout read by the Cornell loader, cache, resume, bad input, quality."""
from __future__ import annotations

import filecmp
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from graspsr_lib.grasp.cornell import IMAGE_SHAPE, load_cornell, read_rectangles
from graspsr_lib.robot import camera, label_quality, labeller, objects
from graspsr_lib.robot import rendered_dataset as rd

TINY = rd.RenderedDatasetParams(
    n_objects=3,
    images_per_object=2.0,
    n_clutter_images=1,
    clutter_objects=(2, 2),
    labelling=labeller.LabellerConfig(max_candidates=24, max_positives=4, max_negatives=2),
    clutter_labelling=labeller.LabellerConfig(max_candidates=8, max_positives=2, max_negatives=1),
    generator="pool",
)
"""The earlier ``pool`` generator: its oversized disc is what the exclusion test needs (the families'
objects are all graspable); the ``families`` default is tested in test_rendered_families.py."""


def _giant_disc(object_id: int) -> objects.PoolObject:
    """A 50 cm flat disc: wider than the 200 mm labelling gripper everywhere."""
    _, raw = objects.hull_mesh("sphere")
    size = np.array([0.5, 0.5, 0.03])
    return objects.PoolObject(object_id, "giant_disc", "sphere", "broad", tuple(size / np.asarray(raw)), tuple(size), 0.5)


@pytest.fixture(scope="session")
def tiny_root(tmp_path_factory) -> Path:
    """A tiny dataset whose third pool object is too large for the gripper."""
    cache = tmp_path_factory.mktemp("cache")
    real_pool = objects.dataset_pool
    with pytest.MonkeyPatch.context() as env:
        env.setenv("GRASPSR_CACHE_DIR", str(cache))
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(objects, "dataset_pool", lambda n, seed: [*real_pool(n - 1, seed), _giant_disc(n - 1)])
            root = rd.build_rendered_dataset(TINY, workers=1, progress=False)
        yield root


def test_cornell_loader_reads_the_rendered_dataset_unchanged(tiny_root):
    dataset = load_cornell(tiny_root)
    manifest = rd.read_manifest(tiny_root)
    assert len(dataset) == manifest["images"] == 4
    assert [s.image_id for s in dataset] == [100, 101, 102, 103]
    assert all(s.folder.name == "01" for s in dataset)
    assert set(dataset.object_ids.tolist()) == {0, 1}
    for sample in dataset:
        assert len(sample.positives) >= 1
        rgb, depth = sample.load_rgb(), sample.load_depth()
        assert rgb.shape == (*IMAGE_SHAPE, 3) and depth.shape == IMAGE_SHAPE and depth.dtype == np.float32
        assert np.isfinite(depth).all() and 0.7 < np.median(depth) < 1.6
        corners = np.concatenate([sample.positives, sample.negatives])
        assert (corners[..., 0] > -50).all() and (corners[..., 0] < 690).all()
        assert (corners[..., 1] > -50).all() and (corners[..., 1] < 530).all()
    z_lines = (tiny_root / "z.txt").read_text().split("\n")
    assert z_lines[0].split() == ["0100", "0", dataset[0].object_name, rd.BACKGROUND_NAME]


def test_labels_follow_cornell_corner_convention(tiny_root):
    """p0->p1 is the opening: its length is the recorded world opening seen by the camera."""
    scenes = rd.read_scenes(tiny_root)
    sample = load_cornell(tiny_root)[0]
    record = scenes[sample.image_id]
    spec = camera.spec_from_dict(record["camera"])
    grasp = labeller.WorldGrasp(**record["positives_world"][0])
    np.testing.assert_allclose(
        labeller.grasp_to_rectangle(spec, grasp, TINY.gripper.pad_width_m), sample.positives[0], atol=0.01
    )
    opening_px = np.linalg.norm(sample.positives[0][1] - sample.positives[0][0])
    distance = np.linalg.norm(np.subtract(spec.pose.eye, (grasp.x, grasp.y, grasp.draw_z)))
    assert opening_px == pytest.approx(grasp.opening_m * spec.intrinsics.fx / distance, rel=0.2)


def test_oversized_object_is_reported_and_excluded(tiny_root):
    manifest = rd.read_manifest(tiny_root)
    assert [e["object_id"] for e in manifest["excluded_objects"]] == [2]
    assert "too large for the gripper" in manifest["excluded_objects"][0]["reason"]
    assert "200 mm" in manifest["excluded_objects"][0]["reason"]
    assert 2 not in load_cornell(tiny_root).object_ids


def test_cache_is_reused_and_keyed_by_parameters(tiny_root, monkeypatch):
    monkeypatch.setenv("GRASPSR_CACHE_DIR", str(tiny_root.parent.parent))
    stamp = (tiny_root / "manifest.json").stat().st_mtime_ns
    assert rd.rendered_dataset_root(TINY) == tiny_root and rd.is_built(TINY)
    assert tiny_root.parent.name == "rendered_dataset" and tiny_root.name == TINY.cache_key()
    assert json.loads((tiny_root / "key.json").read_text())["digest"] == rd.dataset_key(TINY).digest
    assert rd.read_manifest(tiny_root)["cache_key"] == TINY.cache_key() and "version" not in rd.read_manifest(tiny_root)
    assert rd.build_rendered_dataset(TINY, progress=False) == tiny_root
    assert (tiny_root / "manifest.json").stat().st_mtime_ns == stamp
    assert replace(TINY, seed=1).cache_key() != TINY.cache_key()
    assert replace(TINY, labelling=replace(TINY.labelling, max_positives=5)).cache_key() != TINY.cache_key()
    assert not rd.is_built(replace(TINY, seed=1))


def test_clutter_set_is_a_cornell_root_with_owned_rectangles(tiny_root):
    clutter = load_cornell(rd.clutter_root(tiny_root))
    assert len(clutter) == 1 and clutter[0].object_id >= rd.CLUTTER_OBJECT_ID_BASE
    record = rd.read_scenes(rd.clutter_root(tiny_root))[clutter[0].image_id]
    assert len(record["objects"]) == 2
    assert len(record["positive_objects"]) == len(clutter[0].positives) >= 1
    assert set(record["positive_objects"]) <= {o["object"]["object_id"] for o in record["objects"]}


def test_label_quality_bars_hold_on_a_small_set(tiny_root):
    figures = label_quality.label_quality(tiny_root)
    assert figures["images"] == 4
    assert figures["positive_hold_rate"] >= label_quality.BARS["positive_hold_rate_min"]
    assert figures["negative_hold_rate"] <= label_quality.BARS["negative_hold_rate_max"]
    assert figures["negatives_crossing_mask"] == 1.0
    assert figures["positives_per_image"] >= 3
    assert all(figures["passes"].values())
    assert figures["quality"]["seed_tag"] != rd.LABELLER_SEED_TAG
    json.dumps(figures)


def test_opening_width_table_beside_the_real_subset(tiny_root, cornell_reference):
    table = label_quality.opening_width_table({"rendered": tiny_root, "cornell": cornell_reference})
    real = table[(table.source == "cornell") & (table.kind == "positives")].iloc[0]
    assert real.n == 227
    assert real["median"] == pytest.approx(39.79, abs=0.01) and real.p95 == pytest.approx(82.16, abs=0.01)
    rendered = table[(table.source == "rendered") & (table.kind == "positives")].iloc[0]
    assert 10 < rendered["median"] < 120


def test_render_failure_names_the_object_and_seed(tmp_path, monkeypatch):
    monkeypatch.setenv("GRASPSR_CACHE_DIR", str(tmp_path))
    obj = objects.dataset_pool(1, seed=0)[0]

    def broken(*args, **kwargs):
        raise camera.RenderError("synthetic failure")

    with pytest.raises(rd.RenderedDatasetError, match=rf"object {obj.name} \(id 0\), seed \[0, 1, 0, 0\]"):
        rd.render_object_views(TINY, obj, 1, render=broken)


def test_interrupted_build_resumes_and_workers_do_not_change_the_result(tmp_path, monkeypatch):
    params = replace(
        TINY, n_objects=2, images_per_object=1.0, n_clutter_images=0,
        labelling=labeller.LabellerConfig(max_candidates=8, max_positives=3, max_negatives=1),
    )
    monkeypatch.setenv("GRASPSR_CACHE_DIR", str(tmp_path / "a"))
    real = rd.render_object_views
    rendered: list[int] = []
    interrupt = {"on": True}

    def failing_on_second(params_, obj, n_views, **kwargs):
        if obj.object_id == 1 and interrupt["on"]:
            raise rd.RenderedDatasetError("interrupted")
        rendered.append(obj.object_id)
        return real(params_, obj, n_views, **kwargs)

    monkeypatch.setattr(rd, "render_object_views", failing_on_second)
    with pytest.raises(rd.RenderedDatasetError, match="interrupted"):
        rd.build_rendered_dataset(params, workers=1, progress=False)
    interrupt["on"] = False
    root_a = rd.build_rendered_dataset(params, workers=1, progress=False)
    assert rendered == [0, 1]
    monkeypatch.setattr(rd, "render_object_views", real)
    monkeypatch.setenv("GRASPSR_CACHE_DIR", str(tmp_path / "b"))
    root_b = rd.build_rendered_dataset(params, workers=2, progress=False)
    files = sorted(p.relative_to(root_a) for p in root_a.rglob("pcd*"))
    assert files and files == sorted(p.relative_to(root_b) for p in root_b.rglob("pcd*"))
    assert all(filecmp.cmp(root_a / f, root_b / f, shallow=False) for f in files)


def test_write_rectangles_round_trips_through_the_loader(tmp_path):
    corners = np.random.default_rng(0).uniform(0, 600, (3, 4, 2))
    rd.write_rectangles(tmp_path / "pcd0100cpos.txt", corners)
    back, dropped = read_rectangles(tmp_path / "pcd0100cpos.txt")
    np.testing.assert_allclose(back, corners, atol=0.005)
    assert dropped == 0
    rd.write_rectangles(tmp_path / "pcd0100cneg.txt", np.zeros((0, 4, 2)))
    assert read_rectangles(tmp_path / "pcd0100cneg.txt")[0].shape == (0, 4, 2)


def test_profiles_have_the_promised_sizes():
    assert sum(rd.RenderedDatasetParams.default().views_per_object()) == 555
    assert rd.RenderedDatasetParams.default().n_objects >= 150
    assert sum(rd.RenderedDatasetParams.smoke().views_per_object()) == 36
    assert sum(rd.RenderedDatasetParams.paper().views_per_object()) == 888


@pytest.mark.parametrize(
    ("changes", "message"),
    [({"n_objects": 0}, "n_objects"), ({"images_per_object": 0.5}, "images_per_object"),
     ({"clutter_objects": (1, 3)}, "clutter_objects"), ({"n_clutter_images": -1}, "n_clutter_images"),
     ({"generator": "blobs"}, "generator")],
)
def test_bad_parameters_are_named(changes, message):
    with pytest.raises(ValueError, match=message):
        rd.RenderedDatasetParams(**changes)
