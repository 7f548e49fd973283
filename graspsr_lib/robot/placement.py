"""Where a trial's novel object lies (thesis Section 2.3.2): dropped at random inside the arm's reach.

The thesis places its objects in the workspace its calibration spans (robot x 150..326 mm, y -150..150 mm),
which the arm's 320 mm reach cuts (:mod:`graspsr_lib.robot.workspace`). A trial measures the grasp a method
chooses, so the whole object must lie where the arm can grasp: an object whose centre is reachable but
whose far end is not (the 185 mm toothbrush, the 116 mm bowl near the edge of the reach) would turn a good
detection into an ``unreachable`` failure. :func:`place_object` therefore draws the object's place and yaw,
drops it, and keeps it only when every point of its outline (:func:`outline_points`, from the object's
parts, not from the image) is reachable at the table's grasp height and at the approach height above it,
with :data:`REACH_MARGIN_MM` to spare towards both edges of the reach's ring; otherwise it removes the body
and draws again from the same generator (deterministic for a seed). The outline is a set of points (box
corners, circles of 16 points), so a long straight edge is checked at its ends: the ring's inner edge could
cut between two of them only for an edge longer than the ring's inner radius allows, which the parts here
are not.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pybullet as p

from graspsr_lib.robot.arm import MagicianSpec, is_reachable
from graspsr_lib.robot.objects import NOVEL_OBJECTS, NovelObject, Part, load_novel_object
from graspsr_lib.robot.trial_tables import NOVEL_OBJECT_ORDER
from graspsr_lib.robot.workspace import RobotWorkspace, sample_workspace_xy

SETTLE_STEP_S = 0.05
"""Physics interval (s) between the rest checks of :func:`settle`."""
REACH_MARGIN_MM = 5.0
"""Radial margin (mm) every outline point keeps inside the arm's reach, at its outer and at its inner edge
(the arm's repeatability and the calibration's error, a few mm, beside a grasp on the outline)."""
REACH_HEIGHTS_MM: tuple[float, float] = (7.0, 52.0)
"""Heights above the table (mm) at which an outline point must be reachable: a grasp low on the object and
the approach from above it."""
MAX_PLACEMENT_DRAWS = 200
"""Draws of a place before :func:`place_object` gives up (``RuntimeError`` naming the object)."""
OUTLINE_POINTS_PER_CIRCLE = 16
"""Points on each circle of a cylinder or sphere in :func:`part_outline_points`; the polygon lies inside
the circle by at most ``r (1 - cos(pi / 16))``: 0.3 mm on the 16 mm cap."""


def check_object_name(name: str) -> str:
    """``name`` if it is a novel object, else ``ValueError`` listing them."""
    if name not in NOVEL_OBJECTS:
        raise ValueError(f"object {name!r}: expected one of the novel objects {list(NOVEL_OBJECT_ORDER)}")
    return name


def part_outline_points(part: Part) -> np.ndarray:
    """``(N, 3)`` metres in the object frame: points spanning ``part``: a box's 8 corners, a cylinder's two
    end circles, a sphere's equator and poles (:data:`OUTLINE_POINTS_PER_CIRCLE` points per circle)."""
    n = OUTLINE_POINTS_PER_CIRCLE
    angles = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    if part.shape == "box":
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
        local = signs * np.asarray(part.size, dtype=np.float64) / 2.0
    elif part.shape == "cylinder":
        radius, length = part.size
        ring = np.stack([radius * np.cos(angles), radius * np.sin(angles)], axis=1)
        local = np.concatenate([np.c_[ring, np.full(n, z)] for z in (-length / 2.0, length / 2.0)])
    elif part.shape == "sphere":
        radius = part.size[0]
        equator = np.stack([radius * np.cos(angles), radius * np.sin(angles), np.zeros(n)], axis=1)
        local = np.concatenate([equator, [[0.0, 0.0, radius], [0.0, 0.0, -radius]]])
    else:
        raise ValueError(f"part shape {part.shape!r}; expected box, cylinder or sphere")
    rotation = np.asarray(p.getMatrixFromQuaternion(p.getQuaternionFromEuler(part.rpy)), dtype=np.float64)
    return local @ rotation.reshape(3, 3).T + np.asarray(part.xyz, dtype=np.float64)


def outline_points(obj: NovelObject) -> np.ndarray:
    """``(N, 3)`` metres in the object's frame (its URDF link): the outline points of every part."""
    return np.concatenate([part_outline_points(part) for part in obj.parts])


def footprint_mm(workspace: RobotWorkspace, body: int, name: str) -> np.ndarray:
    """``(N, 2)`` robot-frame ``(x, y)`` mm of the outline of novel object ``name`` as body ``body`` lies now
    (its link frame: the simulator's base pose composed with the inverse of the body's inertial offset)."""
    client = workspace.client
    position, orientation = p.getBasePositionAndOrientation(body, physicsClientId=client)
    inertial_position, inertial_orientation = p.getDynamicsInfo(body, -1, physicsClientId=client)[3:5]
    link = p.multiplyTransforms(position, orientation, *p.invertTransform(inertial_position, inertial_orientation))
    rotation = np.asarray(p.getMatrixFromQuaternion(link[1]), dtype=np.float64).reshape(3, 3)
    world = outline_points(NOVEL_OBJECTS[check_object_name(name)]) @ rotation.T + np.asarray(link[0])
    return workspace.frame.from_world(world)[:, :2]


def outline_reachable(points_mm: np.ndarray, table_z_mm: float, spec: MagicianSpec,
                      margin_mm: float = REACH_MARGIN_MM) -> bool:
    """Whether every robot ``(x, y)`` of ``points_mm`` ``(N, 2)`` is reachable at each of
    :data:`REACH_HEIGHTS_MM` above the table, itself and moved ``margin_mm`` towards and away from the arm's
    axis (the reach is a ring: both its inner and its outer edge must keep the margin). A point on the axis
    is unreachable."""
    for x, y in np.asarray(points_mm, dtype=np.float64).reshape(-1, 2):
        radial = math.hypot(x, y)
        if radial <= margin_mm:
            return False
        scales = (1.0 - margin_mm / radial, 1.0, 1.0 + margin_mm / radial)
        if not all(is_reachable(x * k, y * k, table_z_mm + dz, 0.0, spec) for k in scales for dz in REACH_HEIGHTS_MM):
            return False
    return True


def settle(workspace: RobotWorkspace, bodies: Sequence[int], *, max_s: float = 3.0) -> None:
    """Step the physics until ``bodies`` are at rest (or ``max_s`` passed)."""
    for k in range(int(max_s / SETTLE_STEP_S)):
        workspace.arm.step(SETTLE_STEP_S)
        if k < 3:
            continue
        speeds = [np.linalg.norm(np.concatenate(p.getBaseVelocity(b, physicsClientId=workspace.client)))
                  for b in bodies]
        if max(speeds) < 2e-3:
            break


def drop_object(workspace: RobotWorkspace, name: str, xy_mm: tuple[float, float], yaw_deg: float) -> int:
    """Drop novel object ``name`` lying on its base at robot ``xy_mm`` with yaw ``yaw_deg``, 3 mm above the
    table, and let it settle. Returns its body id."""
    position = workspace.frame.to_world(np.array([[*xy_mm, workspace.table_z_mm + 3.0]]))[0]
    body = load_novel_object(workspace.client, check_object_name(name), position.tolist(),
                             math.radians(yaw_deg + workspace.config.robot_yaw_deg))
    settle(workspace, [body])
    return body


def place_object(workspace: RobotWorkspace, name: str, rng: np.random.Generator, *,
                 xy_mm: tuple[float, float] | None = None, yaw_deg: float | None = None) -> int:
    """Drop novel object ``name`` at a random place and yaw with its whole outline inside the arm's reach
    (see the module docstring), or at ``xy_mm`` / ``yaw_deg`` when given (not checked). Returns its body id.

    Each draw takes a centre from :func:`~graspsr_lib.robot.workspace.sample_workspace_xy` and a yaw from
    ``rng``; ``RuntimeError`` after :data:`MAX_PLACEMENT_DRAWS` draws without a reachable outline."""
    check_object_name(name)
    if xy_mm is not None:
        return drop_object(workspace, name, xy_mm, float(rng.uniform(0.0, 360.0)) if yaw_deg is None else yaw_deg)
    spec, table_z = workspace.config.arm, workspace.table_z_mm
    for _ in range(MAX_PLACEMENT_DRAWS):
        centre = tuple(float(v) for v in sample_workspace_xy(rng, 1, table_z + REACH_HEIGHTS_MM[0], spec)[0])
        yaw = float(rng.uniform(0.0, 360.0)) if yaw_deg is None else float(yaw_deg)
        body = drop_object(workspace, name, centre, yaw)
        if outline_reachable(footprint_mm(workspace, body, name), table_z, spec):
            return body
        p.removeBody(body, physicsClientId=workspace.client)
    raise RuntimeError(f"place_object: no place for {name!r} with its whole outline inside the arm's reach in "
                       f"{MAX_PLACEMENT_DRAWS} draws")


def object_pose_mm(workspace: RobotWorkspace, body: int) -> tuple[float, float, float]:
    """Robot-frame ``(x, y)`` mm of a body's base (PyBullet's centre of mass: the link origin of the novel
    objects, whose inertial origin is 0) and its yaw (deg), from the simulator (reporting only)."""
    position, orientation = p.getBasePositionAndOrientation(body, physicsClientId=workspace.client)
    xy = workspace.frame.from_world(np.asarray(position))[0]
    yaw = math.degrees(p.getEulerFromQuaternion(orientation)[2]) - workspace.config.robot_yaw_deg
    return float(xy[0]), float(xy[1]), yaw
