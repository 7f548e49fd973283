"""Physics labels for the rendered dataset: a free-floating parallel gripper executes candidate grasps.

The labelling gripper
---------------------
A parallel-jaw gripper without an arm, held by a fixed constraint that moves it (PyBullet's usual way to
drive a free-floating hand). Its size is chosen for Cornell's openings: positives there open about 40 px
at the median and 82 px at the 95th percentile, i.e. 76 mm and 156 mm at the dataset camera's 1.9 mm/px,
so the jaws open up to :attr:`LabellingGripper.max_opening_m` = 200 mm; each jaw is a pad 45 mm wide
(the rectangle's ``h``: about 24 px, Cornell's median plate length is 25 px), 10 mm thick and 80 mm long,
closing with 40 N per jaw at friction 1.0.

Candidates come from the camera view only: the object's visible surface (segmentation mask and z-buffer
depth, deprojected) is rasterised into a top-down height map; a candidate is a centre on that footprint,
a closing direction, an opening and a fingertip height (:class:`WorldGrasp`). Its extent along the jaw
line over the pad width gives the opening: the extent plus a clearance of 8-24 mm per side (the margin
Cornell's annotators leave), or for some candidates less than the extent (the jaws land on the object:
Cornell's small near-miss negatives). Executing one: approach from above, close with the force limit, lift
10 cm and hold 0.3 s (:class:`LabellerConfig`); it succeeds when the object rose and both jaws still touch it.

Labels are the candidates whose outcome is stable: a positive succeeds nominally and in
:attr:`LabellerConfig.confirm_positive` perturbed re-executions (labelling seeds), a negative fails
nominally and in :attr:`LabellerConfig.confirm_negative`; candidates with mixed outcomes are dropped.
Rectangles are drawn in the image on the plane of the object's top within the jaw band (where an
annotator sees the object) and turn back into world grasps with :func:`rectangle_to_grasp`.
"""
from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
import pybullet as p

from graspsr_lib import paths
from graspsr_lib.common.atomic import atomic_write_text
from graspsr_lib.grasp.rectangles import grasp_to_corners
from graspsr_lib.robot import camera
from graspsr_lib.robot.scene import client_seed

HEIGHT_MAP_RESOLUTION_M = 0.002
APPROACH_SPEED_M_S = 0.5
LIFT_SPEED_M_S = 0.5
MIN_NARROW_OPENING_M = 0.015
"""Narrow candidates open at least 15 mm (8 px at 1.9 mm/px; 5% of Cornell's negatives open under 12.7 px)."""
PARK_POSITION = (3.0, 3.0, 1.0)
"""Where the gripper waits between grasps, outside every camera's view."""


class LabellingError(RuntimeError):
    """A physics failure while labelling; the message names the object and the seed."""


@dataclass(frozen=True)
class LabellingGripper:
    """Sizes (metres), force (newtons) and friction of the free-floating labelling gripper."""

    max_opening_m: float = 0.200
    pad_width_m: float = 0.045
    finger_thickness_m: float = 0.010
    finger_length_m: float = 0.080
    grip_force_n: float = 40.0
    close_speed_m_s: float = 0.4
    lateral_friction: float = 1.0
    spinning_friction: float = 0.005

    def urdf_text(self) -> str:
        """URDF: a palm and two prismatic fingers closing along the palm's x axis; the base frame is the
        point midway between the fingertips (the tool centre at the tips)."""
        t, length, width = self.finger_thickness_m, self.finger_length_m, self.pad_width_m
        palm = (self.max_opening_m + 2 * t + 0.02, width + 0.01, 0.03)
        half = self.max_opening_m / 2

        def finger(side: str, sign: int) -> str:
            origin = f'<origin xyz="{sign * t / 2:.5f} 0 {length / 2:.5f}"/>'
            geometry = f'<geometry><box size="{t:.5f} {width:.5f} {length:.5f}"/></geometry>'
            return (
                f'  <link name="{side}_finger"><inertial><mass value="0.05"/>'
                '<inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>'
                f"<visual>{origin}{geometry}</visual><collision>{origin}{geometry}</collision></link>\n"
                f'  <joint name="{side}_joint" type="prismatic"><parent link="palm"/><child link="{side}_finger"/>'
                f'<origin xyz="0 0 0"/><axis xyz="{sign} 0 0"/>'
                f'<limit lower="0" upper="{half:.5f}" effort="{self.grip_force_n}" velocity="1"/></joint>\n'
            )

        palm_origin = f'<origin xyz="0 0 {length + palm[2] / 2:.5f}"/>'
        palm_geometry = f'<geometry><box size="{palm[0]:.5f} {palm[1]:.5f} {palm[2]:.5f}"/></geometry>'
        return (
            '<?xml version="1.0"?>\n<robot name="labelling_gripper">\n'
            '  <link name="palm"><inertial><mass value="0.5"/>'
            '<inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/></inertial>'
            f"<visual>{palm_origin}{palm_geometry}</visual><collision>{palm_origin}{palm_geometry}</collision></link>\n"
            f"{finger('left', -1)}{finger('right', 1)}</robot>\n"
        )


@dataclass(frozen=True)
class WorldGrasp:
    """A top-down parallel grasp in the world (metres, radians).

    Attributes:
        x, y: centre between the jaws.
        yaw: direction of the closing line (jaw to jaw) about z, from +x.
        opening_m: jaw separation before closing.
        tip_z: height of the fingertips at the grasp.
        draw_z: height of the plane the image rectangle is drawn on (the object's top in the jaw band).
    """

    x: float
    y: float
    yaw: float
    opening_m: float
    tip_z: float
    draw_z: float

    def perturbed(self, rng: np.random.Generator, position_error_m: float, yaw_error_deg: float) -> WorldGrasp:
        """The grasp displaced by ``position_error_m`` in a random horizontal direction and rotated by
        ``yaw_error_deg`` with a random sign (the pose error of a real robot and its calibration)."""
        direction = rng.uniform(0, 2 * math.pi)
        sign = 1.0 if rng.random() < 0.5 else -1.0
        return replace(
            self,
            x=self.x + position_error_m * math.cos(direction),
            y=self.y + position_error_m * math.sin(direction),
            yaw=self.yaw + sign * math.radians(yaw_error_deg),
        )


@dataclass(frozen=True)
class GraspOutcome:
    """Result of one execution: ``success``, ``reason`` (``held``, ``approach_collision``, ``dropped``,
    ``not_lifted``) and the object's rise ``lift_m``."""

    success: bool
    reason: str
    lift_m: float


@dataclass(frozen=True)
class LabellerConfig:
    """How many candidates to try and labels to keep per object view, and the perturbation used to
    confirm them (labelling seeds; the quality check uses other seeds).

    ``clearance_m``: range of the margin (per side, metres) an ``aligned`` or ``random`` candidate opens
    beyond the object's jaw-line extent. ``centre_draws``: footprint centres an ``aligned`` candidate draws;
    it keeps the one whose least extent is smallest (1 = any centre alike; more favours the thin parts an
    annotator grasps: handles, necks, rims; draws of 1 reproduce the earlier random stream exactly).
    """

    max_candidates: int = 30
    max_positives: int = 5
    max_negatives: int = 3
    narrow_share: float = 0.2
    aligned_share: float = 0.6
    clearance_m: tuple[float, float] = (0.008, 0.024)
    centre_draws: int = 1
    confirm_positive: int = 2
    confirm_negative: int = 2
    position_error_m: float = 0.0015
    yaw_error_deg: float = 5.0
    friction_range: float = 0.2
    lift_m: float = 0.10
    hold_s: float = 0.3
    min_separation_m: float = 0.012
    min_angle_separation_deg: float = 25.0

    def __post_init__(self) -> None:
        if isinstance(self.centre_draws, bool) or not isinstance(self.centre_draws, int) or self.centre_draws < 1:
            raise ValueError(f"LabellerConfig.centre_draws = {self.centre_draws!r}; expected an integer >= 1")
        low, high = self.clearance_m
        if not 0 <= low <= high:
            raise ValueError(f"LabellerConfig.clearance_m = {self.clearance_m}; expected 0 <= low <= high (metres)")


@dataclass
class HeightMap:
    """Top-down height map of one object's visible surface.

    Attributes:
        origin: world ``(x, y)`` of cell ``[0, 0]``'s centre, metres.
        resolution: cell size, metres.
        heights: float32 ``(H, W)`` surface height above the table, metres (0 off the object); row = y, col = x.
        footprint: bool ``(H, W)`` cells on the object.
    """

    origin: tuple[float, float]
    resolution: float
    heights: np.ndarray
    footprint: np.ndarray

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Integer ``(row, col)`` of world points ``(N, 2)`` (may fall outside the map)."""
        col = np.rint((xy[:, 0] - self.origin[0]) / self.resolution).astype(np.int64)
        row = np.rint((xy[:, 1] - self.origin[1]) / self.resolution).astype(np.int64)
        return row, col

    def sample(self, xy: np.ndarray) -> np.ndarray:
        """Heights ``(N,)`` at world points ``(N, 2)``; 0 outside the map."""
        row, col = self.cells(xy)
        inside = (row >= 0) & (row < self.heights.shape[0]) & (col >= 0) & (col < self.heights.shape[1])
        out = np.zeros(len(xy), np.float32)
        out[inside] = self.heights[row[inside], col[inside]]
        return out


def height_map(
    spec: camera.CameraSpec,
    frame: camera.RGBD,
    body: int,
    table_height: float = 0.0,
    resolution: float = HEIGHT_MAP_RESOLUTION_M,
) -> HeightMap | None:
    """The height map of ``body`` as the camera sees it (mask + true depth), or ``None`` when not visible."""
    v, u = np.nonzero(frame.segmentation == body)
    if len(u) < 10:
        return None
    points = camera.deproject(spec, np.stack([u, v], axis=1), frame.depth_true[v, u])
    xy, z = points[:, :2], np.maximum(points[:, 2] - table_height, 0.0)
    low = xy.min(axis=0) - 0.02
    size = np.ceil((xy.max(axis=0) + 0.02 - low) / resolution).astype(int) + 1
    heights = np.zeros((size[1], size[0]), np.float32)
    col = np.rint((xy[:, 0] - low[0]) / resolution).astype(int)
    row = np.rint((xy[:, 1] - low[1]) / resolution).astype(int)
    np.maximum.at(heights, (row, col), z.astype(np.float32))
    occupied = (heights > 0).astype(np.uint8)
    kernel = np.ones((5, 5), np.uint8)
    footprint = cv2.morphologyEx(occupied, cv2.MORPH_CLOSE, kernel).astype(bool)
    filled = cv2.dilate(heights, kernel)
    heights = np.where(footprint & (heights == 0), filled, heights)
    return HeightMap((float(low[0]), float(low[1])), resolution, heights, footprint)


def jaw_extents(
    hmap: HeightMap, centre: np.ndarray, yaws: np.ndarray, pad_width_m: float, reach_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The object's extent along jaw lines through ``centre`` at each of ``yaws`` ``(A,)``, over the pad width.

    Along each line the footprint is looked up on 5 parallel lines across the pad; the run of occupied
    positions connected to the centre, up to ``reach_m`` either side, is where the jaws must pass outside.

    Returns:
        ``s_min, s_max`` ``(A,)``: signed distances (metres, along the closing direction ``(cos yaw, sin yaw)``
        from ``centre``) of the run's ends; ``top`` ``(A,)``: the highest surface over the run and band.
        Lines whose centre is off the footprint get ``s_min = s_max = 0`` and ``top = 0``.
    """
    yaws = np.asarray(yaws, dtype=np.float64).reshape(-1)
    direction = np.stack([np.cos(yaws), np.sin(yaws)], axis=-1)
    normal = np.stack([-direction[:, 1], direction[:, 0]], axis=-1)
    step = hmap.resolution
    n_side = int(math.ceil(reach_m / step))
    steps = np.arange(-n_side, n_side + 1) * step
    offsets = np.linspace(-pad_width_m / 2, pad_width_m / 2, 5)
    points = (
        centre[None, None, None, :]
        + offsets[None, :, None, None] * normal[:, None, None, :]
        + steps[None, None, :, None] * direction[:, None, None, :]
    )
    row, col = hmap.cells(points.reshape(-1, 2))
    h, w = hmap.footprint.shape
    inside = (row >= 0) & (row < h) & (col >= 0) & (col < w)
    on = np.zeros(row.shape, bool)
    heights = np.zeros(row.shape, np.float32)
    on[inside] = hmap.footprint[row[inside], col[inside]]
    heights[inside] = hmap.heights[row[inside], col[inside]]
    band = on.reshape(len(yaws), len(offsets), len(steps)).any(axis=1)
    top_band = heights.reshape(len(yaws), len(offsets), len(steps)).max(axis=1)
    forward = np.cumprod(band[:, n_side:], axis=1).astype(bool)
    backward = np.cumprod(band[:, n_side::-1], axis=1).astype(bool)
    run = np.concatenate([backward[:, :0:-1], forward], axis=1)
    s_max = forward.sum(axis=1) * step - step
    s_min = -(backward.sum(axis=1) * step - step)
    top = np.where(run, top_band, 0.0).max(axis=1)
    valid = band[:, n_side]
    return np.where(valid, s_min, 0.0), np.where(valid, s_max, 0.0), np.where(valid, top, 0.0)


def tip_height(top_m: float, gripper: LabellingGripper) -> float:
    """Fingertip height (above the table) for an object whose top in the jaw band is ``top_m``: 4 mm above
    the table, but no deeper than the finger length less 20 mm below the top (the palm stays clear)."""
    return max(0.004, top_m - (gripper.finger_length_m - 0.02))


CANDIDATE_MODES: tuple[str, ...] = ("aligned", "random", "narrow")
"""``aligned``: the closing direction of least extent at the centre (antipodal, likely to hold); ``random``:
any direction; ``narrow``: any direction with an opening smaller than the extent (jaws land on the object)."""


def sample_candidate(
    hmap: HeightMap,
    gripper: LabellingGripper,
    config: LabellerConfig,
    rng: np.random.Generator,
    mode: str,
    table_height: float = 0.0,
) -> WorldGrasp | None:
    """One candidate grasp with its centre on the footprint (``None`` when the draw found no valid line)."""
    if mode not in CANDIDATE_MODES:
        raise ValueError(f"candidate mode {mode!r}; expected one of {CANDIDATE_MODES}")
    rows, cols = np.nonzero(hmap.footprint)
    if not len(rows):
        return None
    draws = config.centre_draws if mode == "aligned" else 1
    chosen: tuple | None = None  # (width, centre, yaws, s_min, s_max, top, best) of the narrowest draw
    for _ in range(draws):
        k = int(rng.integers(len(rows)))
        centre = np.array(hmap.origin) + hmap.resolution * (np.array([cols[k], rows[k]], float) + rng.uniform(-0.5, 0.5, 2))
        if mode == "aligned":
            yaws = np.arange(18) * math.pi / 18 + rng.uniform(0, math.pi / 18)
        else:
            yaws = np.array([rng.uniform(0, math.pi)])
        s_min, s_max, top = jaw_extents(hmap, centre, yaws, gripper.pad_width_m, gripper.max_opening_m)
        widths = np.where(s_max > s_min, s_max - s_min, np.inf)
        best = int(np.argmin(widths)) if mode == "aligned" else 0
        if chosen is None or widths[best] < chosen[0]:
            chosen = (float(widths[best]), centre, yaws, s_min, s_max, top, best)
    _, centre, yaws, s_min, s_max, top, best = chosen
    if s_max[best] <= s_min[best]:
        return None
    yaw, width = float(yaws[best]), float(s_max[best] - s_min[best])
    mid = centre + 0.5 * (s_min[best] + s_max[best]) * np.array([math.cos(yaw), math.sin(yaw)])
    if mode == "narrow":
        opening = width * rng.uniform(0.4, 0.85)
        if opening < MIN_NARROW_OPENING_M:
            return None
    else:
        opening = width + 2 * rng.uniform(*config.clearance_m)
    opening = min(opening, gripper.max_opening_m)
    top_m = float(top[best])
    return WorldGrasp(
        float(mid[0]), float(mid[1]), yaw, float(opening), table_height + tip_height(top_m, gripper), table_height + top_m
    )


def min_graspable_width(hmap: HeightMap, gripper: LabellingGripper, n_centres: int = 40) -> float:
    """Smallest jaw-line extent (metres) over 18 directions at ``n_centres`` footprint cells spread over the
    object, capped at the gripper's maximum opening: an object reaching the cap cannot be grasped anywhere."""
    rows, cols = np.nonzero(hmap.footprint)
    if not len(rows):
        return math.inf
    pick = np.linspace(0, len(rows) - 1, min(n_centres, len(rows))).astype(int)
    yaws = np.arange(18) * math.pi / 18
    best = math.inf
    for k in pick:
        centre = np.array(hmap.origin) + hmap.resolution * np.array([cols[k], rows[k]], float)
        s_min, s_max, _ = jaw_extents(hmap, centre, yaws, gripper.pad_width_m, gripper.max_opening_m)
        widths = np.where(s_max > s_min, s_max - s_min, np.inf)
        best = min(best, float(widths.min()))
    return best


# ---------------------------------------------------------------- image rectangles <-> world grasps


def grasp_to_rectangle(spec: camera.CameraSpec, grasp: WorldGrasp, pad_width_m: float) -> np.ndarray:
    """Image rectangle ``(4, 2)`` of a world grasp, in the Cornell corner order (p0 -> p1 = the opening).

    The centre and the two jaw positions are projected from the plane ``z = draw_z``; the rectangle is the
    exact one with that centre, opening edge and the projected pad width as ``h``.
    """
    direction = np.array([math.cos(grasp.yaw), math.sin(grasp.yaw), 0.0])
    normal = np.array([-direction[1], direction[0], 0.0])
    centre = np.array([grasp.x, grasp.y, grasp.draw_z])
    points = np.stack(
        [
            centre,
            centre - direction * grasp.opening_m / 2,
            centre + direction * grasp.opening_m / 2,
            centre - normal * pad_width_m / 2,
            centre + normal * pad_width_m / 2,
        ]
    )
    uv = camera.project(spec, points)
    opening = uv[2] - uv[1]
    theta = math.atan2(-opening[1], opening[0])
    w = float(np.linalg.norm(opening))
    h = float(np.linalg.norm(uv[4] - uv[3]))
    return grasp_to_corners(np.array([uv[0, 0], uv[0, 1], theta, w, h]))


def _ray_plane(spec: camera.CameraSpec, pixels: np.ndarray, z: float) -> np.ndarray:
    """World points ``(N, 3)`` where the rays of ``pixels`` ``(N, 2)`` meet the plane ``z``."""
    rays = camera.pixel_rays(spec, pixels)
    eye = np.asarray(spec.pose.eye)
    t = (z - eye[2]) / rays[:, 2]
    return eye + rays * t[:, None]


def rectangle_to_grasp(
    spec: camera.CameraSpec,
    corners: np.ndarray,
    hmap: HeightMap,
    gripper: LabellingGripper,
    table_height: float = 0.0,
    iterations: int = 4,
) -> WorldGrasp:
    """The world grasp of an image rectangle ``(4, 2)``: its jaw line is intersected with the plane of the
    object's top inside the rectangle (found by iterating from the table plane), the fingertip height
    follows :func:`tip_height`. Inverse of :func:`grasp_to_rectangle` for the labeller's own rectangles."""
    quad = np.asarray(corners, dtype=np.float64)
    jaws = np.stack([(quad[0] + quad[3]) / 2, (quad[1] + quad[2]) / 2])
    z = table_height
    for _ in range(iterations):
        ends = _ray_plane(spec, jaws, z)
        corners_world = _ray_plane(spec, quad, z)[:, :2]
        top = _max_height_in_quad(hmap, corners_world)
        z = table_height + top
    ends = _ray_plane(spec, jaws, z)
    delta = ends[1] - ends[0]
    centre = ends.mean(axis=0)
    return WorldGrasp(
        float(centre[0]), float(centre[1]), math.atan2(delta[1], delta[0]), float(np.hypot(delta[0], delta[1])),
        table_height + tip_height(z - table_height, gripper), float(z),
    )


def _max_height_in_quad(hmap: HeightMap, quad_xy: np.ndarray) -> float:
    """Highest surface of ``hmap`` inside a world quadrilateral ``(4, 2)``."""
    mask = np.zeros(hmap.heights.shape, np.uint8)
    cells = np.stack(
        [(quad_xy[:, 0] - hmap.origin[0]) / hmap.resolution, (quad_xy[:, 1] - hmap.origin[1]) / hmap.resolution],
        axis=1,
    )
    cv2.fillConvexPoly(mask, np.rint(cells).astype(np.int32), 1)
    inside = mask.astype(bool) & hmap.footprint
    return float(hmap.heights[inside].max()) if inside.any() else 0.0


def jaw_line_crosses_mask(corners: np.ndarray, mask: np.ndarray, samples: int = 64) -> bool:
    """Whether the jaw line (from the middle of edge p0-p3 to the middle of p1-p2) of an image rectangle
    ``(4, 2)`` passes over a ``True`` pixel of ``mask`` ``(H, W)``."""
    quad = np.asarray(corners, dtype=np.float64)
    start, end = (quad[0] + quad[3]) / 2, (quad[1] + quad[2]) / 2
    t = np.linspace(0, 1, samples)[:, None]
    uv = np.rint(start + t * (end - start)).astype(int)
    h, w = mask.shape
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    return bool(mask[uv[inside, 1], uv[inside, 0]].any())


# ---------------------------------------------------------------- executing grasps


@dataclass
class GripperHandle:
    """A loaded labelling gripper: body id, finger joint indices, driving constraint."""

    client: int
    body: int
    fingers: tuple[int, int]
    constraint: int
    gripper: LabellingGripper = field(default_factory=LabellingGripper)


def gripper_urdf_path(gripper: LabellingGripper) -> Path:
    """The gripper's URDF, written once to ``paths.cache_dir()/urdf/labelling_gripper-<hash>.urdf``."""
    text = gripper.urdf_text()
    folder = paths.cache_dir() / "urdf"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"labelling_gripper-{hashlib.sha1(text.encode()).hexdigest()[:10]}.urdf"
    if not path.is_file():
        atomic_write_text(path, text)
    return path


def load_gripper(client: int, gripper: LabellingGripper) -> GripperHandle:
    """Load the labelling gripper parked out of view, fingers open, held by its driving constraint."""
    urdf_path = str(gripper_urdf_path(gripper))
    body = p.loadURDF(urdf_path, PARK_POSITION, physicsClientId=client)
    if body < 0:
        raise LabellingError(f"labelling gripper {urdf_path} could not be loaded (seed {client_seed(client)})")
    fingers = (0, 1)
    for link in fingers:
        p.changeDynamics(
            body, link, lateralFriction=gripper.lateral_friction, spinningFriction=gripper.spinning_friction,
            physicsClientId=client,
        )
    constraint = p.createConstraint(
        body, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], PARK_POSITION, physicsClientId=client
    )
    return GripperHandle(client, body, fingers, constraint, gripper)


def _place(handle: GripperHandle, position: Sequence[float], yaw: float, half_opening: float) -> None:
    orientation = p.getQuaternionFromEuler([0, 0, yaw])
    c = handle.client
    p.resetBasePositionAndOrientation(handle.body, list(position), orientation, physicsClientId=c)
    p.resetBaseVelocity(handle.body, [0, 0, 0], [0, 0, 0], physicsClientId=c)
    for joint in handle.fingers:
        p.resetJointState(handle.body, joint, half_opening, 0.0, physicsClientId=c)
        p.setJointMotorControl2(
            handle.body, joint, p.POSITION_CONTROL, targetPosition=half_opening, force=200.0, physicsClientId=c
        )
    p.changeConstraint(handle.constraint, list(position), orientation, maxForce=400.0, physicsClientId=c)


def _move(handle: GripperHandle, start: np.ndarray, end: np.ndarray, yaw: float, n_steps: int) -> None:
    orientation = p.getQuaternionFromEuler([0, 0, yaw])
    for k in range(1, n_steps + 1):
        target = start + (end - start) * k / n_steps
        p.changeConstraint(handle.constraint, target.tolist(), orientation, maxForce=400.0, physicsClientId=handle.client)
        p.stepSimulation(physicsClientId=handle.client)


def execute_grasp(
    handle: GripperHandle,
    body: int,
    grasp: WorldGrasp,
    *,
    config: LabellerConfig,
    friction: float,
    obstacles: Sequence[int] = (),
) -> GraspOutcome:
    """Execute ``grasp`` on ``body`` from the current state: approach from 3 cm above the object's top in
    the jaw band, close with the force limit, lift ``config.lift_m``, hold ``config.hold_s``.

    Touching ``body`` or any of ``obstacles`` (other objects) on the way down is an ``approach_collision``;
    an opening beyond the gripper's is clamped to its maximum.
    ``friction`` sets the object's lateral friction (the jaws keep theirs). The caller restores the state.
    """
    c, g = handle.client, handle.gripper
    grasp = replace(grasp, opening_m=min(grasp.opening_m, g.max_opening_m))
    p.changeDynamics(body, -1, lateralFriction=friction, physicsClientId=c)
    rest_z = p.getBasePositionAndOrientation(body, physicsClientId=c)[0][2]
    above = np.array([grasp.x, grasp.y, max(grasp.draw_z, grasp.tip_z) + 0.03])
    at = np.array([grasp.x, grasp.y, grasp.tip_z])
    _place(handle, above, grasp.yaw, grasp.opening_m / 2)
    touched = (body, *obstacles)
    if any(p.getClosestPoints(handle.body, other, 0.0, physicsClientId=c) for other in touched):
        return GraspOutcome(False, "approach_collision", 0.0)
    descent = max(2, int(math.ceil((above[2] - at[2]) / APPROACH_SPEED_M_S * 240)))
    for k in range(1, descent + 1):
        _move(handle, above + (at - above) * (k - 1) / descent, above + (at - above) * k / descent, grasp.yaw, 1)
        if any(p.getContactPoints(handle.body, other, physicsClientId=c) for other in touched):
            return GraspOutcome(False, "approach_collision", 0.0)
    for joint in handle.fingers:
        p.setJointMotorControl2(
            handle.body, joint, p.VELOCITY_CONTROL, targetVelocity=-g.close_speed_m_s, force=g.grip_force_n,
            physicsClientId=c,
        )
    close_steps = int(math.ceil((grasp.opening_m / 2) / g.close_speed_m_s * 240)) + 12
    _move(handle, at, at, grasp.yaw, close_steps)
    lift_steps = int(config.lift_m / LIFT_SPEED_M_S * 240)
    _move(handle, at, at + [0, 0, config.lift_m], grasp.yaw, lift_steps)
    _move(handle, at + [0, 0, config.lift_m], at + [0, 0, config.lift_m], grasp.yaw, int(config.hold_s * 240))
    lift = p.getBasePositionAndOrientation(body, physicsClientId=c)[0][2] - rest_z
    held = all(p.getContactPoints(handle.body, body, joint, -1, physicsClientId=c) for joint in handle.fingers)
    if lift > 0.6 * config.lift_m and held:
        return GraspOutcome(True, "held", float(lift))
    return GraspOutcome(False, "dropped" if lift > 0.02 else "not_lifted", float(lift))


@dataclass
class ViewLabels:
    """Labels of one object in one view: world grasps and image rectangles ``(N, 4, 2)``."""

    positives: list[WorldGrasp]
    negatives: list[WorldGrasp]
    positive_rectangles: np.ndarray
    negative_rectangles: np.ndarray
    executions: int
    candidates: int
    outcomes: dict[str, int]


def _distinct(grasp: WorldGrasp, kept: Sequence[WorldGrasp], config: LabellerConfig) -> bool:
    for other in kept:
        close = math.hypot(grasp.x - other.x, grasp.y - other.y) < config.min_separation_m
        angle = abs((grasp.yaw - other.yaw + math.pi / 2) % math.pi - math.pi / 2)
        if close and angle < math.radians(config.min_angle_separation_deg):
            return False
    return True


def _mode(rng: np.random.Generator, config: LabellerConfig, need_pos: bool, need_neg: bool) -> str:
    """Candidate mode: mostly aligned while positives are missing, mostly narrow / random for negatives."""
    if need_pos and need_neg:
        weights = (config.aligned_share, 1 - config.aligned_share - config.narrow_share, config.narrow_share)
    elif need_pos:
        weights = (0.85, 0.15, 0.0)
    else:
        weights = (0.0, 0.3, 0.7)
    return str(rng.choice(CANDIDATE_MODES, p=weights))


def label_view(
    handle: GripperHandle,
    body: int,
    spec: camera.CameraSpec,
    frame: camera.RGBD,
    state_id: int,
    rng: np.random.Generator,
    config: LabellerConfig,
    *,
    base_friction: float,
    table_height: float = 0.0,
    obstacles: Sequence[int] = (),
) -> ViewLabels:
    """Sample, execute and confirm candidates for ``body`` in ``frame`` until ``config.max_positives`` and
    ``config.max_negatives`` are found or ``config.max_candidates`` are spent. The world is restored to
    ``state_id`` before each execution and at the end. Negatives are kept only when their jaw line
    crosses the object's mask in the image; labels closer than ``min_separation_m`` and
    ``min_angle_separation_deg`` to a kept one are skipped.
    """
    empty = np.zeros((0, 4, 2))
    hmap = height_map(spec, frame, body, table_height)
    if hmap is None:
        return ViewLabels([], [], empty, empty, 0, 0, {"not_visible": 1})
    mask = frame.segmentation == body
    positives: list[WorldGrasp] = []
    negatives: list[WorldGrasp] = []
    outcomes: dict[str, int] = {}
    executions = 0

    def run(grasp: WorldGrasp, friction: float) -> GraspOutcome:
        nonlocal executions
        p.restoreState(state_id, physicsClientId=handle.client)
        executions += 1
        outcome = execute_grasp(handle, body, grasp, config=config, friction=friction, obstacles=obstacles)
        outcomes[outcome.reason] = outcomes.get(outcome.reason, 0) + 1
        return outcome

    def confirm(grasp: WorldGrasp, expected: bool, times: int) -> bool:
        for _ in range(times):
            moved = grasp.perturbed(rng, config.position_error_m, config.yaw_error_deg)
            scale = 1 + rng.uniform(-config.friction_range, config.friction_range)
            if run(moved, base_friction * scale).success != expected:
                return False
        return True

    candidates = 0
    while candidates < config.max_candidates:
        need_pos = len(positives) < config.max_positives
        need_neg = len(negatives) < config.max_negatives
        if not (need_pos or need_neg):
            break
        candidates += 1
        grasp = sample_candidate(hmap, handle.gripper, config, rng, _mode(rng, config, need_pos, need_neg), table_height)
        if grasp is None or not _distinct(grasp, positives + negatives, config):
            continue
        success = run(grasp, base_friction).success
        if success and need_pos and confirm(grasp, True, config.confirm_positive):
            positives.append(grasp)
        elif not success and need_neg:
            corners = grasp_to_rectangle(spec, grasp, handle.gripper.pad_width_m)
            if jaw_line_crosses_mask(corners, mask) and confirm(grasp, False, config.confirm_negative):
                negatives.append(grasp)
    p.restoreState(state_id, physicsClientId=handle.client)

    def rectangles(grasps: list[WorldGrasp]) -> np.ndarray:
        if not grasps:
            return empty
        return np.stack([grasp_to_rectangle(spec, g, handle.gripper.pad_width_m) for g in grasps])

    return ViewLabels(
        positives, negatives, rectangles(positives), rectangles(negatives), executions, candidates, outcomes
    )
