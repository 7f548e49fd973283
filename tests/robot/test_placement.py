"""Where a trial's object lies: outlines from the parts, every placed object wholly inside the arm's reach,
the draws deterministic by seed; and the miss causes read from a plan's depth profile."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pybullet as p
import pytest
from scipy.spatial import ConvexHull

from graspsr_lib.robot import placement as pl
from graspsr_lib.robot import trials as tr
from graspsr_lib.robot.arm import MAGICIAN, is_reachable
from graspsr_lib.robot.objects import NOVEL_OBJECTS, Part
from graspsr_lib.robot.workspace import build_workspace

SETUP_SEED = tr.TrialConfig().setup_seed()


@pytest.fixture
def workspace():
    ws = build_workspace(SETUP_SEED)
    yield ws
    ws.close()


def test_part_outlines_span_the_parts():
    box = pl.part_outline_points(Part("box", (0.02, 0.04, 0.06), (0.1, 0.0, 0.0)))
    assert box.shape == (8, 3)
    np.testing.assert_allclose(box.min(axis=0), [0.09, -0.02, -0.03])
    np.testing.assert_allclose(box.max(axis=0), [0.11, 0.02, 0.03])
    lying = pl.part_outline_points(Part("cylinder", (0.002, 0.09), (0.058, 0, 0.0035), (0, math.pi / 2, 0)))
    np.testing.assert_allclose(lying[:, 0].min(), 0.058 - 0.045, atol=1e-9)  # the stick's axis along x
    np.testing.assert_allclose(lying[:, 0].max(), 0.058 + 0.045, atol=1e-9)
    sphere = pl.part_outline_points(Part("sphere", (0.0135,)))
    np.testing.assert_allclose(np.linalg.norm(sphere, axis=1), 0.0135)
    with pytest.raises(ValueError, match="part shape 'cone'"):
        pl.part_outline_points(Part("cone", (0.01,)))


def _ray_hits_mm(workspace, body: int, centre_mm: tuple[float, float], half_mm: float, step_mm: float) -> np.ndarray:
    """Robot ``(x, y)`` mm of the vertical rays over a square grid that hit ``body`` (the simulator's truth)."""
    xs = np.arange(-half_mm, half_mm + 1e-9, step_mm)
    grid = np.array([[centre_mm[0] + a, centre_mm[1] + b] for a in xs for b in xs])
    top = workspace.frame.to_world(np.c_[grid, np.full(len(grid), workspace.table_z_mm + 200.0)])
    bottom = workspace.frame.to_world(np.c_[grid, np.full(len(grid), workspace.table_z_mm - 1.0)])
    hits = []
    for start in range(0, len(grid), 10000):
        results = p.rayTestBatch(top[start:start + 10000].tolist(), bottom[start:start + 10000].tolist(),
                                 physicsClientId=workspace.client)
        hits += [start + k for k, r in enumerate(results) if r[0] == body]
    return grid[hits]


@pytest.mark.parametrize("name", list(NOVEL_OBJECTS))
def test_outline_matches_the_simulated_body(workspace, name):
    # dropped at a known place and yaw: rays cast down onto the body hit it only near the outline, and the
    # outline reaches as far as the hits, to within the ray spacing (1 mm) and Bullet's collision margin
    # (the simulated shapes are about 1.5 mm larger than the parts)
    body = pl.place_object(workspace, name, np.random.default_rng(0), xy_mm=(230.0, 0.0), yaw_deg=30.0)
    outline = pl.footprint_mm(workspace, body, name)
    hits = _ray_hits_mm(workspace, body, (230.0, 0.0), 140.0, 1.0)
    assert len(hits) > 20
    assert _inside_within(hits, outline, 2.5)
    np.testing.assert_allclose(outline.min(axis=0), hits.min(axis=0), atol=2.5)
    np.testing.assert_allclose(outline.max(axis=0), hits.max(axis=0), atol=2.5)


def _inside_within(points: np.ndarray, outline: np.ndarray, tolerance_mm: float) -> bool:
    """Whether every point lies inside the convex hull of ``outline`` grown by ``tolerance_mm``."""
    hull = ConvexHull(outline)
    return bool(np.all(points @ hull.equations[:, :2].T + hull.equations[:, 2] <= tolerance_mm))


def test_placed_objects_lie_wholly_inside_the_reach_and_the_draw_is_deterministic(workspace):
    for name in NOVEL_OBJECTS:
        poses = []
        for seed in range(4):
            body = pl.place_object(workspace, name, np.random.default_rng(seed))
            outline = pl.footprint_mm(workspace, body, name)
            assert pl.outline_reachable(outline, workspace.table_z_mm, MAGICIAN), (name, seed)
            poses.append(pl.object_pose_mm(workspace, body))
            p.removeBody(body, physicsClientId=workspace.client)
        again = pl.place_object(workspace, name, np.random.default_rng(3))
        np.testing.assert_allclose(pl.object_pose_mm(workspace, again), poses[3], atol=1e-6)
        p.removeBody(again, physicsClientId=workspace.client)


def test_an_outline_beyond_the_reach_is_refused():
    table_z = -MAGICIAN.shoulder_height_mm
    inside = np.array([[200.0, 0.0], [230.0, 40.0]])
    assert pl.outline_reachable(inside, table_z, MAGICIAN)
    assert not pl.outline_reachable(np.vstack([inside, [[340.0, 0.0]]]), table_z, MAGICIAN)
    # the margin: a point just inside the reach fails once moved outwards by the margin
    edge = next(x for x in np.arange(300.0, 340.0, 0.5)
                if not pl.outline_reachable(np.array([[x + 0.5, 0.0]]), table_z, MAGICIAN, margin_mm=0.0))
    assert pl.outline_reachable(np.array([[edge, 0.0]]), table_z, MAGICIAN, margin_mm=0.0)
    assert not pl.outline_reachable(np.array([[edge, 0.0]]), table_z, MAGICIAN, margin_mm=pl.REACH_MARGIN_MM)


def test_the_inner_edge_of_the_reach_and_the_grasp_height_are_checked():
    table_z = -MAGICIAN.shoulder_height_mm
    low, high = (table_z + dz for dz in pl.REACH_HEIGHTS_MM)
    # find where the reach's ring starts at the grasp height, along robot x
    inner = next(x for x in np.arange(100.0, 200.0, 0.5) if is_reachable(x, 0.0, low, 0.0, MAGICIAN))
    assert is_reachable(inner - 3.0, 0.0, high, 0.0, MAGICIAN)  # higher up the arm reaches further in
    assert not pl.outline_reachable(np.array([[inner - 3.0, 0.0]]), table_z, MAGICIAN, margin_mm=0.0)
    assert pl.outline_reachable(np.array([[inner + 1.0, 0.0]]), table_z, MAGICIAN, margin_mm=0.0)
    # with the margin, a point just inside the inner edge is refused as well
    assert not pl.outline_reachable(np.array([[inner + 1.0, 0.0]]), table_z, MAGICIAN, margin_mm=pl.REACH_MARGIN_MM)
    assert pl.outline_reachable(np.array([[inner + pl.REACH_MARGIN_MM + 1.0, 0.0]]), table_z, MAGICIAN)
    assert not pl.outline_reachable(np.array([[0.0, 0.0]]), table_z, MAGICIAN)


def test_placed_outlines_are_reachable_by_the_simulators_own_shape(workspace):
    # independent of the outline: every point where a ray hits the placed body is reachable at grasp height
    table_z = workspace.table_z_mm
    for name in ("toothbrush", "cable", "styrofoam_bowl"):
        for seed in range(3):
            body = pl.place_object(workspace, name, np.random.default_rng(seed))
            x, y, _ = pl.object_pose_mm(workspace, body)
            hits = _ray_hits_mm(workspace, body, (x, y), 130.0, 2.0)
            assert len(hits) > 10
            assert all(is_reachable(hx, hy, table_z + pl.REACH_HEIGHTS_MM[0], 0.0, MAGICIAN) for hx, hy in hits), (
                name, seed)
            p.removeBody(body, physicsClientId=workspace.client)


def test_miss_causes_read_the_plans_depth_profile():
    assert tr.miss_cause(math.nan, 18.0) == "object under the open jaws"
    assert tr.miss_cause(3.0, tr.UNDER_JAWS_MIN_MM) == "object under the open jaws"
    assert tr.miss_cause(math.nan, 0.4) == "nothing between the jaws"
    assert tr.miss_cause(2.5, 2.3) == "between the jaws"
    trials = pd.DataFrame({"method": ["a", "a", "a", "a", "b"],
                           "failure": ["missed", "missed", "", "missed", "slipped"],
                           "jaw_gap_mm": [1.0, math.nan, 5.0, 4.0, 2.0],
                           "under_jaws_mm": [17.0, 0.5, 20.0, 1.0, 30.0]})
    table = tr.miss_causes(trials).set_index("method")
    assert table.loc["a", ["missed", *tr.MISS_CAUSES]].tolist() == [3, 1, 1, 1]  # the success is not counted
    assert table.loc["a", "under_jaws_pct_of_missed"] == pytest.approx(100.0 / 3)
    assert table.loc["b", "missed"] == 0 and math.isnan(table.loc["b", "under_jaws_pct_of_missed"])
    with pytest.raises(ValueError, match="lacks columns"):
        tr.miss_causes(trials.drop(columns="jaw_gap_mm"))
    assert tr.miss_cause(-1.0, 0.4) == "nothing between the jaws"
    with pytest.raises(ValueError, match="under_jaws_mm is NaN"):
        tr.miss_cause(3.0, math.nan)
