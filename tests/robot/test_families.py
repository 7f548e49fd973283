"""Object families (Cornell's shape vocabulary): parts, sizes against the real subset, the novel objects kept
out, surfaces from training photographs only, and the stored size constants against a re-measurement."""
from __future__ import annotations

import math
from dataclasses import asdict

import numpy as np
import pybullet as p
import pytest

from graspsr_lib.grasp import gap_statistics
from graspsr_lib.robot import camera, dataset_objects, families, objects, printed_textures, scene
from graspsr_lib.robot.cornell_sizes import CORNELL_SUBSET_SIZES_M
from graspsr_lib.robot.part_meshes import MeshPart, PartError, part_obj_text, parts_extents
from graspsr_lib.sr import embedded

POOL = families.family_pool(400, seed=0)


def test_every_family_of_the_issue_is_built_with_parts():
    wanted = {"box", "bottle", "mug", "cup", "can", "tool", "tape", "glasses", "cable", "shoe", "fruit", "bowl",
              "remote", "pen"}
    assert set(families.FAMILIES) == wanted == set(families.FAMILY_WEIGHTS) == set(families.DENSITY_KG_M3)
    assert {o.family for o in POOL} == wanted
    parts = {f: max(len(o.parts) for o in POOL if o.family == f) for f in wanted}
    assert parts["bottle"] == 4 and parts["mug"] >= 15 and parts["glasses"] >= 20 and parts["cable"] >= 11
    assert {o.kind for o in POOL if o.family == "tool"} == {"screwdriver", "hammer", "brush", "spatula", "pliers", "wrench"}
    assert all(" " not in o.name and 0.015 <= o.mass_kg <= 0.6 for o in POOL)


def test_pool_is_deterministic_and_follows_the_family_counts():
    assert families.family_pool(30, seed=2) == families.family_pool(30, seed=2)
    assert families.family_pool(30, seed=2) != families.family_pool(30, seed=3)
    counts = families.family_counts(150)
    assert sum(counts.values()) == 150 and counts["tool"] == max(counts.values())
    pool = families.family_pool(150, seed=0)
    assert {f: sum(o.family == f for o in pool) for f in families.FAMILIES} == counts


def test_pool_sizes_cover_the_real_subset():
    """Longest / middle extents against the subset's mask lengths / widths, less their 10% excess."""
    extents = np.sort(np.array([o.extents_m for o in POOL]), axis=1)
    for column, key in ((2, "length_m"), (1, "width_m")):
        real = CORNELL_SUBSET_SIZES_M[key]
        for q in (25, 50, 75):
            assert np.percentile(extents[:, column], q) == pytest.approx(real[f"p{q}"] / 1.1, rel=0.2), (key, q)


def test_no_training_object_is_within_20_percent_of_a_novel_object_of_its_family():
    novel = families.novel_extents()
    assert set(novel) == set(objects.NOVEL_OBJECTS) == set(families.NOVEL_OBJECT_FAMILIES)
    assert novel["toothbrush"][2] == pytest.approx(0.183, abs=0.003)
    for obj in POOL:
        mine = np.sort(obj.extents_m)
        for name, fams in families.NOVEL_OBJECT_FAMILIES.items():
            if obj.family in fams:
                theirs = np.asarray(novel[name])
                assert not np.all(np.abs(mine - theirs) <= 0.2 * theirs), (obj.name, name)


def test_novel_conflict_rejects_a_copy_and_accepts_a_larger_object():
    wrench = families.novel_extents()["L-wrench"]
    assert families.novel_conflict("tool", wrench) == "L-wrench"
    assert families.novel_conflict("tool", np.asarray(wrench) * 1.19) == "L-wrench"
    assert families.novel_conflict("tool", np.asarray(wrench) * 1.25) is None
    assert families.novel_conflict("shoe", wrench) is None
    bowl = families.novel_extents()["styrofoam_bowl"]
    assert families.novel_conflict("bowl", bowl) == families.novel_conflict("cup", bowl) == "styrofoam_bowl"


def test_record_round_trip_rebuilds_the_object():
    for obj in POOL[:20]:
        record = asdict(obj)
        assert dataset_objects.object_from_record(record) == obj
    pool_obj = objects.dataset_pool(1, seed=0)[0]
    assert dataset_objects.object_from_record(asdict(pool_obj)) == pool_obj


def test_part_mesh_groups_and_bad_parts():
    parts = [MeshPart("box", (0.1, 0.02, 0.01)), MeshPart("frustum", (0.01, 0.005, 0.04), (0.07, 0, 0), (0, math.pi / 2, 0))]
    text = part_obj_text(parts)
    assert text.count("\no part") + text.startswith("o part") == 2
    np.testing.assert_allclose(parts_extents(parts), [0.14, 0.02, 0.02], atol=1e-6)
    with pytest.raises(PartError, match="shape"):
        MeshPart("torus", (0.1, 0.1, 0.1))
    with pytest.raises(PartError, match="slot"):
        MeshPart("box", (0.1, 0.1, 0.1), slot=4)


@pytest.fixture()
def client(tmp_path, monkeypatch):
    monkeypatch.setenv("GRASPSR_CACHE_DIR", str(tmp_path))
    cid = scene.connect(seed=3)
    scene.add_table(cid, size=(1.0, 1.0))
    yield cid
    scene.disconnect(cid)


def test_a_mug_is_hollow_and_rests_on_the_table(client):
    rng = np.random.default_rng(0)
    mug = families.make_family_object(0, "mug", rng)
    body = families.load_family_object(client, mug, (0, 0, 0.3), rng=rng)
    objects.drop_to_rest(client, body, rng, orientation=(0, 0, 0, 1))
    low, high = p.getAABB(body, physicsClientId=client)
    assert low[2] == pytest.approx(0.0, abs=0.004)
    top = high[2]
    ball = p.createMultiBody(0.01, p.createCollisionShape(p.GEOM_SPHERE, radius=0.01, physicsClientId=client),
                             basePosition=[*p.getBasePositionAndOrientation(body, physicsClientId=client)[0][:2], top + 0.05],
                             physicsClientId=client)
    scene.step(client, 300)
    assert p.getBasePositionAndOrientation(ball, physicsClientId=client)[0][2] < 0.5 * top


def test_every_family_renders_textured_and_visible(client):
    spec = camera.kinect_dataset_camera(distance_m=0.7).ideal()
    for k, family in enumerate(families.FAMILIES):
        rng = np.random.default_rng(k)
        obj = families.make_family_object(k, family, rng)
        body = families.load_family_object(client, obj, (0, 0, 0.3), rng=rng)
        objects.drop_to_rest(client, body, rng)
        frame = camera.render(client, spec)
        mask = frame.segmentation == body
        assert mask.sum() > 30, family
        p.removeBody(body, physicsClientId=client)


def test_printed_faces_use_training_photographs_only():
    grey = {n for n in embedded.embedded_names() if embedded.EMBEDDED_PHOTOS[n].grey}
    colour = set(embedded.embedded_names(colour_only=True))
    assert set(printed_textures.TRAINING_PHOTOGRAPHS) <= grey and not set(printed_textures.TRAINING_PHOTOGRAPHS) & colour
    with pytest.raises(ValueError, match="expected one of"):
        printed_textures.training_photograph("astronaut")
    atlas = printed_textures.object_atlas(np.random.default_rng(0))
    assert atlas.shape == (printed_textures.ATLAS_PX, printed_textures.ATLAS_PX, 3) and atlas.dtype == np.uint8
    np.testing.assert_array_equal(atlas, printed_textures.object_atlas(np.random.default_rng(0)))


def test_stored_sizes_match_a_remeasurement_of_the_subset(cornell_reference):
    measured = gap_statistics.object_sizes_m(cornell_reference)
    for key, stored in CORNELL_SUBSET_SIZES_M.items():
        tolerance = 1e-4 if key == "area_m2" else 1e-3
        for q, value in stored.items():
            assert measured[key][q] == pytest.approx(value, abs=tolerance), (key, q)
