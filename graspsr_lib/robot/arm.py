"""A simulated Dobot Magician: 4-axis arm (x, y, z, wrist rotation) with a small parallel gripper.

**Kinematics: the real arm's chain, not a gantry.** The Magician is a base rotation J1, a rear arm J2
and a forearm J3 whose parallelograms keep the tool flange level, and a wrist servo J4. Here the arm is a
serial PyBullet chain with those joints plus one levelling joint driven to ``-J3`` (standing in for the
parallelograms), and an analytic inverse kinematics. The chain is kept, rather than a Cartesian gantry
of the same envelope, because the reach envelope then follows from the published link lengths and joint
ranges instead of being drawn by hand, and because the links show in the robot camera like the real
arm's. Only the gripper body and fingers collide; the links are visual (arm dynamics matter little for
the thesis's trials, the fingers on the object matter).

**Robot frame** (millimetres, degrees), as the real arm's Cartesian API: origin on the J1 axis at the
height of the J2 axis, x forward, y to the left, z up. ``(x, y, z)`` is the tool centre point (TCP),
6 mm above the fingertips between the pads; ``r`` is the gripper yaw ``J1 + J4`` (the real arm reports
the same sum). At ``r = 0`` the jaws close along the robot y axis. The table top is at
``z = -shoulder_height_mm``.

**Joint conventions** (the real arm's): J2 is the rear arm's angle from the vertical (forward
positive), J3 the forearm's angle below the horizontal (down positive), so that the wrist point is at
radial distance ``L1 sin J2 + L2 cos J3`` and height ``L1 cos J2 - L2 sin J3``.

**Published specification** (Dobot Magician User Guide, Shenzhen Yuejiang Technology, "Technical
specifications"; transcribed, not re-checked against a copy offline): 4 axes; maximum reach 320 mm;
position repeatability 0.2 mm; J1 base -90..+90 deg, J2 rear arm 0..85 deg, J3 forearm -10..+95 deg
(some editions print +90), J4 rotation servo -90..+90 deg; maximum joint speed 320 deg/s (J1-J3, 250 g
load); gripper kit pneumatic, range 27.5 mm (the thesis's "maximum open width 27.5 mm"), grip force
8 N. Link lengths: rear arm 135 mm, forearm 147 mm (published dimension drawing; also used by the
public open-dobot and arcor2 models). Approximations of this model, not published: the flange offset of
61 mm (third-party DH tables of the arm), the J2 axis 139 mm above the table, the TCP 75 mm below the
wrist point, the finger friction 0.8 and the repeatability model below.

**Repeatability**: ISO 9283 states repeatability as ``RP = mean(l) + 3 std(l)`` of the distances ``l``
of repeated arrivals from their mean. For a 3-D isotropic Gaussian error of per-axis spread ``s``,
``RP = 3.62 s``; so each move lands at its target plus a seeded Gaussian offset with
``s = 0.2 / 3.62 = 0.055 mm`` per axis. :meth:`MagicianArm.pose` reports the commanded pose (what the
controller believes, as the real arm's ``GetPose``); :meth:`MagicianArm.measured_pose` reads the
simulator and is for checks only.
"""
from __future__ import annotations

import hashlib
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Literal

import numpy as np
import pybullet as p

from graspsr_lib import paths
from graspsr_lib.common.atomic import atomic_write_text

ARM_URDF_RESOURCE = "assets/arm/dobot_magician.urdf"
ISO9283_RP_PER_SIGMA_3D = 3.62
"""``RP / s`` for a 3-D isotropic Gaussian error (mean 1.596 s plus three standard deviations 0.674 s)."""
MoveMode = Literal["movj", "movl"]


@dataclass(frozen=True)
class MagicianSpec:
    """Dimensions (mm), joint ranges (deg), speeds and gripper of the arm; see the module docstring."""

    rear_arm_mm: float = 135.0
    forearm_mm: float = 147.0
    flange_offset_mm: float = 61.0
    tcp_drop_mm: float = 75.0
    shoulder_height_mm: float = 139.0
    max_reach_mm: float = 320.0
    repeatability_mm: float = 0.2
    j1_deg: tuple[float, float] = (-90.0, 90.0)
    j2_deg: tuple[float, float] = (0.0, 85.0)
    j3_deg: tuple[float, float] = (-10.0, 95.0)
    j4_deg: tuple[float, float] = (-90.0, 90.0)
    max_joint_speed_deg_s: float = 320.0
    gripper_max_open_mm: float = 27.5
    grip_force_n: float = 8.0
    finger_friction: float = 0.8
    finger_speed_mm_s: float = 60.0


MAGICIAN = MagicianSpec()


class UnreachablePoseError(ValueError):
    """A Cartesian target outside the arm's reach or joint ranges; the message names pose and limit."""


@dataclass(frozen=True)
class JointAngles:
    """The four joint angles of the real arm, degrees."""

    j1: float
    j2: float
    j3: float
    j4: float

    def as_array(self) -> np.ndarray:
        """``(4,)`` degrees ``[j1, j2, j3, j4]``."""
        return np.array([self.j1, self.j2, self.j3, self.j4])


def _describe(x: float, y: float, z: float, r: float) -> str:
    return f"target pose (x={x:.1f} mm, y={y:.1f} mm, z={z:.1f} mm, r={r:.1f} deg)"


def _check_range(name: str, value: float, limits: tuple[float, float], pose: str) -> None:
    low, high = limits
    if not low - 1e-9 <= value <= high + 1e-9:
        raise UnreachablePoseError(f"{pose} is unreachable for the Dobot Magician: it needs {name} = "
                                   f"{value:.1f} deg, outside the {name} limit {low:g}..{high:g} deg")


def inverse_kinematics(x: float, y: float, z: float, r: float, spec: MagicianSpec = MAGICIAN) -> JointAngles:
    """Joint angles (deg) placing the TCP at ``(x, y, z)`` mm with gripper yaw ``r`` deg (robot frame).

    Raises :class:`UnreachablePoseError` naming the pose and the limit it breaks: the maximum reach
    (radial distance of the TCP from the J1 axis), the arm length, or a joint range.
    """
    pose = _describe(x, y, z, r)
    if not all(math.isfinite(v) for v in (x, y, z, r)):
        raise UnreachablePoseError(f"{pose}: expected finite coordinates")
    radial = math.hypot(x, y)
    if radial > spec.max_reach_mm + 1e-9:
        raise UnreachablePoseError(f"{pose} is unreachable for the Dobot Magician: radial reach {radial:.1f} mm "
                                   f"exceeds the maximum reach {spec.max_reach_mm:g} mm")
    j1 = math.degrees(math.atan2(y, x))
    _check_range("J1", j1, spec.j1_deg, pose)
    wrist_r = radial - spec.flange_offset_mm
    wrist_z = z + spec.tcp_drop_mm
    l1, l2 = spec.rear_arm_mm, spec.forearm_mm
    distance = math.hypot(wrist_r, wrist_z)
    if distance > l1 + l2 or distance < abs(l1 - l2):
        raise UnreachablePoseError(
            f"{pose} is unreachable for the Dobot Magician: its wrist point lies {distance:.1f} mm from the "
            f"J2 axis, outside the arm's span {abs(l1 - l2):g}..{l1 + l2:g} mm (rear arm {l1:g} mm, forearm {l2:g} mm)")
    cos_gamma = (l1 * l1 + distance * distance - l2 * l2) / (2.0 * l1 * distance)
    elevation = math.atan2(wrist_z, wrist_r) + math.acos(min(1.0, max(-1.0, cos_gamma)))
    j2 = 90.0 - math.degrees(elevation)
    forearm = math.atan2(wrist_z - l1 * math.sin(elevation), wrist_r - l1 * math.cos(elevation))
    j3 = -math.degrees(forearm)
    j4 = r - j1
    _check_range("J2", j2, spec.j2_deg, pose)
    _check_range("J3", j3, spec.j3_deg, pose)
    _check_range("J4 (= r - J1)", j4, spec.j4_deg, pose)
    return JointAngles(j1, j2, j3, j4)


def forward_kinematics(joints: JointAngles, spec: MagicianSpec = MAGICIAN) -> tuple[float, float, float, float]:
    """TCP pose ``(x, y, z, r)`` (mm, deg) in the robot frame for the joint angles ``joints`` (deg)."""
    j1, j2, j3 = (math.radians(a) for a in (joints.j1, joints.j2, joints.j3))
    radial = spec.rear_arm_mm * math.sin(j2) + spec.forearm_mm * math.cos(j3) + spec.flange_offset_mm
    z = spec.rear_arm_mm * math.cos(j2) - spec.forearm_mm * math.sin(j3) - spec.tcp_drop_mm
    return radial * math.cos(j1), radial * math.sin(j1), z, joints.j1 + joints.j4


def is_reachable(x: float, y: float, z: float, r: float = 0.0, spec: MagicianSpec = MAGICIAN) -> bool:
    """Whether :func:`inverse_kinematics` accepts the pose."""
    try:
        inverse_kinematics(x, y, z, r, spec)
    except UnreachablePoseError:
        return False
    return True


def max_height_mm(x: float, y: float, r: float = 0.0, spec: MagicianSpec = MAGICIAN, z_from: float = -300.0,
                  z_to: float = 300.0) -> float:
    """Highest reachable TCP height (mm) above ``(x, y)`` mm with yaw ``r``, within ``z_from..z_to`` (bisection
    to 0.01 mm); ``nan`` when no height there is reachable. Assumes the reachable heights form one interval
    containing its lowest reachable point found by a 1 mm scan."""
    heights = np.arange(z_from, z_to, 1.0)
    reachable = [z for z in heights if is_reachable(x, y, float(z), r, spec)]
    if not reachable:
        return math.nan
    low, high = float(max(reachable)), float(max(reachable)) + 1.0
    while high - low > 0.01:
        middle = 0.5 * (low + high)
        low, high = (middle, high) if is_reachable(x, y, middle, r, spec) else (low, middle)
    return low


def yaw_within_wrist_range(x: float, y: float, r: float, spec: MagicianSpec = MAGICIAN) -> float:
    """The gripper yaw equivalent to ``r`` deg (``r + k 180``: a parallel gripper is symmetric under a
    half turn) that keeps ``J4 = r - J1`` nearest the middle of its range, in degrees."""
    j1 = math.degrees(math.atan2(y, x))
    middle = 0.5 * (spec.j4_deg[0] + spec.j4_deg[1])
    k = round((middle - (r - j1)) / 180.0)
    return r + 180.0 * k


@lru_cache(maxsize=4096)
def _jump_ceiling(x: float, y: float, r: float, spec: MagicianSpec) -> float:
    return max_height_mm(x, y, r, spec, z_from=-200.0, z_to=150.0) - 0.5


@dataclass(frozen=True)
class RobotFrame:
    """Pose of the robot frame in the world: origin (metres, world frame) and yaw about world z (deg).

    The robot frame's z axis is the world's (the arm stands on a level table).
    """

    origin_world_m: tuple[float, float, float]
    yaw_deg: float = 0.0

    def _rotation(self) -> np.ndarray:
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def to_world(self, points_mm: np.ndarray) -> np.ndarray:
        """Robot-frame points ``(N, 3)`` mm -> world points ``(N, 3)`` metres."""
        points = np.asarray(points_mm, dtype=np.float64).reshape(-1, 3)
        return points @ self._rotation().T / 1000.0 + np.asarray(self.origin_world_m)

    def from_world(self, points_m: np.ndarray) -> np.ndarray:
        """World points ``(N, 3)`` metres -> robot-frame points ``(N, 3)`` mm."""
        points = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        return (points - np.asarray(self.origin_world_m)) @ self._rotation() * 1000.0

    def quaternion(self) -> tuple[float, float, float, float]:
        """World orientation of the robot frame, PyBullet ``(x, y, z, w)``."""
        return tuple(p.getQuaternionFromEuler((0.0, 0.0, math.radians(self.yaw_deg))))


# URDF ------------------------------------------------------------------------------------------------

def _box_inertia(mass: float, size: tuple[float, float, float]) -> str:
    x, y, z = size
    ixx, iyy, izz = (mass * (b * b + c * c) / 12.0 for b, c in ((y, z), (x, z), (x, y)))
    return (f'<inertial><mass value="{mass:g}"/><inertia ixx="{ixx:.3e}" ixy="0" ixz="0" '
            f'iyy="{iyy:.3e}" iyz="0" izz="{izz:.3e}"/></inertial>')


def _box(size: tuple[float, float, float], centre: tuple[float, float, float], material: str,
         collide: bool) -> str:
    geometry = f'<geometry><box size="{size[0]:g} {size[1]:g} {size[2]:g}"/></geometry>'
    origin = f'<origin xyz="{centre[0]:g} {centre[1]:g} {centre[2]:g}" rpy="0 0 0"/>'
    shapes = f'<visual>{origin}{geometry}<material name="{material}"/></visual>'
    if collide:
        shapes += f"<collision>{origin}{geometry}</collision>"
    return shapes


def _link(name: str, mass: float, boxes: list[tuple[tuple[float, float, float], tuple[float, float, float], str]],
          collide: bool) -> str:
    size = boxes[0][0] if boxes else (0.01, 0.01, 0.01)
    shapes = "".join(_box(s, c, m, collide) for s, c, m in boxes)
    return f'  <link name="{name}">{_box_inertia(mass, size)}{shapes}</link>\n'


def _joint(name: str, kind: str, parent: str, child: str, xyz: tuple[float, float, float],
           axis: tuple[float, float, float] = (0, 0, 1), limits: tuple[float, float] | None = None,
           effort: float = 100.0, velocity: float = 10.0) -> str:
    limit = (f'<limit lower="{limits[0]:.6g}" upper="{limits[1]:.6g}" effort="{effort:g}" velocity="{velocity:g}"/>'
             if limits else "")
    axis_tag = f'<axis xyz="{axis[0]:g} {axis[1]:g} {axis[2]:g}"/>' if kind != "fixed" else ""
    return (f'  <joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz[0]:g} {xyz[1]:g} {xyz[2]:g}" rpy="0 0 0"/>{axis_tag}{limit}</joint>\n')


FINGER_THICKNESS_M = 0.004
FINGER_WIDTH_M = 0.014
FINGER_LENGTH_M = 0.036
TCP_ABOVE_FINGERTIP_M = 0.006


def magician_urdf(spec: MagicianSpec = MAGICIAN) -> str:
    """URDF text of the arm and gripper (metres, radians) generated from ``spec``.

    Links: ``base`` (fixed; origin = robot frame origin), ``turret`` (J1), ``rear_arm`` (J2),
    ``forearm`` (``j3_relative = J3 - J2``), ``wrist`` (``j_level = -J3``), ``gripper`` (J4),
    ``finger_left`` / ``finger_right`` (prismatic, each ``0..max_open/2``), and a massless ``tcp``.
    """
    mm = 1e-3
    l1, l2, flange = spec.rear_arm_mm * mm, spec.forearm_mm * mm, spec.flange_offset_mm * mm
    shoulder, drop = spec.shoulder_height_mm * mm, spec.tcp_drop_mm * mm
    half_open = spec.gripper_max_open_mm * mm / 2.0
    rad = [tuple(math.radians(v) for v in lim) for lim in (spec.j1_deg, spec.j2_deg, spec.j3_deg, spec.j4_deg)]
    j3_relative = (rad[2][0] - rad[1][1], rad[2][1] - rad[1][0])
    finger_top = -(drop + TCP_ABOVE_FINGERTIP_M - FINGER_LENGTH_M)
    body_height = -finger_top - 0.005
    base_height = shoulder - 0.06
    text = ['<?xml version="1.0"?>\n',
            "<!-- Generated by graspsr_lib.robot.arm.magician_urdf(); do not edit by hand. -->\n",
            '<robot name="dobot_magician">\n',
            '  <material name="dark"><color rgba="0.15 0.15 0.17 1"/></material>\n',
            '  <material name="grey"><color rgba="0.55 0.56 0.58 1"/></material>\n',
            '  <material name="black"><color rgba="0.05 0.05 0.05 1"/></material>\n']
    text.append(_link("base", 1.0, [((0.158, 0.158, base_height), (0, 0, -shoulder + base_height / 2), "dark")], True))
    text.append(_link("turret", 0.2, [((0.11, 0.09, 0.07), (0, 0, -0.035), "grey")], False))
    text.append(_link("rear_arm", 0.1, [((0.025, 0.03, l1), (0, 0, l1 / 2), "dark")], False))
    text.append(_link("forearm", 0.1, [((l2, 0.03, 0.02), (l2 / 2, 0, 0), "dark")], False))
    text.append(_link("wrist", 0.05, [((flange, 0.03, 0.015), (flange / 2, 0, 0), "grey")], False))
    text.append(_link("gripper", 0.06, [((0.03, 0.045, body_height), (0, 0, -0.005 - body_height / 2), "black")],
                      True))
    finger = ((FINGER_WIDTH_M, FINGER_THICKNESS_M, FINGER_LENGTH_M), "grey")
    text.append(_link("finger_left", 0.01, [(finger[0], (0, FINGER_THICKNESS_M / 2, -FINGER_LENGTH_M / 2), finger[1])],
                      True))
    text.append(_link("finger_right", 0.01,
                      [(finger[0], (0, -FINGER_THICKNESS_M / 2, -FINGER_LENGTH_M / 2), finger[1])], True))
    text.append('  <link name="tcp"><inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" '
                'izz="0"/></inertial></link>\n')
    text.append(_joint("j1", "revolute", "base", "turret", (0, 0, 0), (0, 0, 1), rad[0]))
    text.append(_joint("j2", "revolute", "turret", "rear_arm", (0, 0, 0), (0, 1, 0), rad[1]))
    text.append(_joint("j3_relative", "revolute", "rear_arm", "forearm", (0, 0, l1), (0, 1, 0), j3_relative))
    text.append(_joint("j_level", "revolute", "forearm", "wrist", (l2, 0, 0), (0, 1, 0), (-rad[2][1], -rad[2][0])))
    text.append(_joint("j4", "revolute", "wrist", "gripper", (flange, 0, 0), (0, 0, 1), rad[3]))
    force = spec.grip_force_n
    text.append(_joint("finger_left_joint", "prismatic", "gripper", "finger_left", (0, 0, finger_top), (0, 1, 0),
                       (0.0, half_open), effort=force, velocity=0.2))
    text.append(_joint("finger_right_joint", "prismatic", "gripper", "finger_right", (0, 0, finger_top), (0, -1, 0),
                       (0.0, half_open), effort=force, velocity=0.2))
    text.append(_joint("tcp_joint", "fixed", "gripper", "tcp", (0, 0, -drop)))
    text.append("</robot>\n")
    return "".join(text)


def shipped_urdf_path() -> Path:
    """Path of the shipped URDF (``graspsr_lib/robot/assets/arm/dobot_magician.urdf``)."""
    return Path(str(resources.files("graspsr_lib.robot").joinpath(ARM_URDF_RESOURCE)))


def write_magician_urdf(path: Path, spec: MagicianSpec = MAGICIAN) -> Path:
    """Write :func:`magician_urdf` of ``spec`` to ``path``; return ``path``."""
    atomic_write_text(path, magician_urdf(spec))
    return path


# The simulated arm -----------------------------------------------------------------------------------

ARM_JOINTS = ("j1", "j2", "j3_relative", "j_level", "j4")
FINGER_JOINTS = ("finger_left_joint", "finger_right_joint")
ARM_MOTOR_FORCE = 50.0
"""Force limit (N m) of the arm joints' position servos: far above any load, so the arm tracks its path like
the real arm's steppers."""


def _min_jerk(s: np.ndarray) -> np.ndarray:
    return s ** 3 * (10.0 - 15.0 * s + 6.0 * s * s)


def chain_angles(joints: JointAngles) -> np.ndarray:
    """URDF joint targets ``(5,)`` radians ``[j1, j2, j3_relative, j_level, j4]`` for the arm's angles."""
    j1, j2, j3, j4 = np.radians(joints.as_array())
    return np.array([j1, j2, j3 - j2, -j3, j4])


@dataclass
class MagicianArm:
    """A Dobot Magician standing in a PyBullet world; build it with :meth:`load`.

    Motion is point-to-point like the real arm's PTP commands: ``movj`` interpolates joint angles,
    ``movl`` the Cartesian TCP position, both with a minimum-jerk profile whose peak speed is
    ``speed_ratio`` of the arm's maximum (joints) or ``linear_speed_mm_s`` (Cartesian). Commands queue
    when ``wait=False`` and run on :meth:`wait`, which steps the physics.
    """

    client: int
    body: int
    frame: RobotFrame
    spec: MagicianSpec
    rng: np.random.Generator
    joint_index: dict[str, int]
    speed_ratio: float = 0.5
    linear_speed_mm_s: float = 200.0
    settle_s: float = 0.05
    _commanded: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    _chain_target: np.ndarray = field(default_factory=lambda: np.zeros(5))
    _finger_target_m: float = 0.0
    _queue: list[Callable[[], None]] = field(default_factory=list)

    @classmethod
    def load(cls, client: int, frame: RobotFrame, *, seed: int, spec: MagicianSpec = MAGICIAN,
             home: tuple[float, float, float, float] = (200.0, 0.0, 0.0, 0.0)) -> MagicianArm:
        """Load the arm with its base at ``frame`` in ``client``, at pose ``home`` (mm, deg), gripper open.

        Uses the shipped URDF when ``spec`` is the default, else a URDF generated into the cache.
        ``seed`` seeds the repeatability errors.
        """
        if spec == MAGICIAN:
            urdf = shipped_urdf_path()
        else:
            digest = hashlib.sha256(repr(spec).encode()).hexdigest()[:12]
            urdf = write_magician_urdf(paths.cache_dir() / "robot" / f"dobot_magician_{digest}.urdf", spec)
        body = p.loadURDF(str(urdf), basePosition=frame.origin_world_m, baseOrientation=frame.quaternion(),
                          useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client)
        index = {p.getJointInfo(body, j, physicsClientId=client)[1].decode(): j
                 for j in range(p.getNumJoints(body, physicsClientId=client))}
        for name in FINGER_JOINTS:
            p.changeDynamics(body, index[name], lateralFriction=spec.finger_friction, spinningFriction=0.002,
                             rollingFriction=0.0, frictionAnchor=True, physicsClientId=client)
        gear = p.createConstraint(body, index[FINGER_JOINTS[0]], body, index[FINGER_JOINTS[1]], p.JOINT_GEAR,
                                  (0, 1, 0), (0, 0, 0), (0, 0, 0), physicsClientId=client)
        p.changeConstraint(gear, gearRatio=-1.0, maxForce=10.0 * spec.grip_force_n, erp=0.2, physicsClientId=client)
        arm = cls(client, body, frame, spec, np.random.default_rng(seed), index)
        target = inverse_kinematics(*home, spec)
        arm._chain_target = chain_angles(target)
        for name, angle in zip(ARM_JOINTS, arm._chain_target):
            p.resetJointState(body, index[name], float(angle), physicsClientId=client)
        half = spec.gripper_max_open_mm / 2000.0
        for name in FINGER_JOINTS:
            p.resetJointState(body, index[name], half, physicsClientId=client)
        arm._finger_target_m = half
        arm._commanded = tuple(float(v) for v in home)
        arm._apply_controls(arm._chain_target, np.zeros(5))
        return arm

    # --- the real arm's API -------------------------------------------------------------------------

    def move_to(self, x: float, y: float, z: float, r: float, *, mode: MoveMode = "movj", wait: bool = True) -> None:
        """PTP move of the TCP to ``(x, y, z)`` mm with gripper yaw ``r`` deg (robot frame).

        The target is checked when the command is given: an unreachable one raises
        :class:`UnreachablePoseError` naming the pose and the limit, and nothing moves.
        """
        if mode not in ("movj", "movl"):
            raise ValueError(f"mode {mode!r}: expected 'movj' or 'movl'")
        inverse_kinematics(x, y, z, r, self.spec)
        start = self._commanded
        self._commanded = (float(x), float(y), float(z), float(r))
        if mode == "movl":
            self._queue.append(lambda: self._run_linear(start, (x, y, z, r)))
        else:
            self._queue.append(lambda: self._run_joint((x, y, z, r)))
        if wait:
            self.wait()

    def jump_to(self, x: float, y: float, z: float, r: float, *, clearance_mm: float = 20.0) -> None:
        """The real arm's JUMP: rise ``clearance_mm``, travel with a joint move to ``clearance_mm`` above the
        target, descend (each height capped where the arm cannot reach that high); blocking."""
        inverse_kinematics(x, y, z, r, self.spec)
        x0, y0, z0, r0 = self._commanded
        rise = max(min(z0 + clearance_mm, _jump_ceiling(round(x0, 1), round(y0, 1), round(r0, 1), self.spec)), z0)
        arrive = max(min(z + clearance_mm, _jump_ceiling(round(x, 1), round(y, 1), round(r, 1), self.spec)), z)
        self.move_to(x0, y0, rise, r0, mode="movl", wait=False)
        self.move_to(x, y, arrive, r, mode="movj", wait=False)
        self.move_to(x, y, z, r, mode="movl", wait=True)

    def wait(self) -> None:
        """Run every queued command to its end (stepping the physics), then let the arm settle."""
        while self._queue:
            self._queue.pop(0)()

    def gripper_open(self, width_mm: float | None = None) -> None:
        """Open the jaws to ``width_mm`` (default: fully, 27.5 mm); blocking.

        ``ValueError`` when the width is outside ``0..gripper_max_open_mm``: the gripper cannot open
        beyond its range.
        """
        width = self.spec.gripper_max_open_mm if width_mm is None else float(width_mm)
        if not 0.0 <= width <= self.spec.gripper_max_open_mm:
            raise ValueError(f"gripper_open(width_mm={width_mm!r}): expected 0..{self.spec.gripper_max_open_mm:g} mm, "
                             "the gripper's maximum opening")
        self.wait()
        self._finger_target_m = width / 2000.0
        self._run_gripper()

    def gripper_close(self) -> None:
        """Close the jaws with the grip force (each finger pushes with at most ``grip_force_n``); blocking."""
        self.wait()
        self._finger_target_m = 0.0
        self._run_gripper()

    def pose(self) -> tuple[float, float, float, float]:
        """The controller's pose ``(x, y, z, r)`` (mm, deg): the last commanded target, as the real arm reports."""
        return self._commanded

    def speed(self, ratio: float) -> None:
        """Set the PTP joint speed as a fraction ``0 < ratio <= 1`` of the maximum joint speed."""
        if not 0.0 < ratio <= 1.0:
            raise ValueError(f"speed ratio {ratio!r}: expected 0 < ratio <= 1")
        self.speed_ratio = float(ratio)

    # --- simulation side (checks and tests only) ----------------------------------------------------

    def measured_joint_angles(self) -> JointAngles:
        """Joint angles (deg) read from the simulator, in the real arm's convention."""
        q = np.degrees([p.getJointState(self.body, self.joint_index[n], physicsClientId=self.client)[0]
                        for n in ARM_JOINTS])
        return JointAngles(q[0], q[1], q[1] + q[2], q[4])

    def measured_pose(self) -> tuple[float, float, float, float]:
        """TCP pose (mm, deg) read from the simulator's link state, in the robot frame."""
        state = p.getLinkState(self.body, self.joint_index["tcp_joint"], computeForwardKinematics=True,
                               physicsClientId=self.client)
        xyz = self.frame.from_world(np.asarray(state[4]))[0]
        yaw = math.degrees(p.getEulerFromQuaternion(state[5])[2]) - self.frame.yaw_deg
        return float(xyz[0]), float(xyz[1]), float(xyz[2]), yaw

    def gripper_width_mm(self) -> float:
        """Distance between the finger pads (mm), read from the simulator."""
        return 1000.0 * sum(p.getJointState(self.body, self.joint_index[n], physicsClientId=self.client)[0]
                            for n in FINGER_JOINTS)

    def step(self, seconds: float) -> None:
        """Advance the physics ``seconds`` holding the current targets."""
        for _ in range(max(1, round(seconds / self._dt()))):
            self._apply_controls(self._chain_target, np.zeros(5))
            p.stepSimulation(physicsClientId=self.client)

    # --- internals -----------------------------------------------------------------------------------

    def _dt(self) -> float:
        return float(p.getPhysicsEngineParameters(physicsClientId=self.client)["fixedTimeStep"])

    def _repeatability_offset(self) -> np.ndarray:
        sigma = self.spec.repeatability_mm / ISO9283_RP_PER_SIGMA_3D
        return self.rng.normal(0.0, sigma, 3)

    def _landing_angles(self, target: tuple[float, float, float, float]) -> np.ndarray:
        """Chain angles at which the move really ends: target plus the repeatability error."""
        dx, dy, dz = self._repeatability_offset()
        x, y, z, r = target
        try:
            return chain_angles(inverse_kinematics(x + dx, y + dy, z + dz, r, self.spec))
        except UnreachablePoseError:
            return chain_angles(inverse_kinematics(x, y, z, r, self.spec))

    def _apply_controls(self, chain: np.ndarray, velocity: np.ndarray) -> None:
        for name, angle, omega in zip(ARM_JOINTS, chain, velocity):
            p.setJointMotorControl2(self.body, self.joint_index[name], p.POSITION_CONTROL, targetPosition=float(angle),
                                    targetVelocity=float(omega), force=ARM_MOTOR_FORCE, positionGain=0.3,
                                    velocityGain=1.0,
                                    physicsClientId=self.client)
        for name in FINGER_JOINTS:
            p.setJointMotorControl2(self.body, self.joint_index[name], p.POSITION_CONTROL,
                                    targetPosition=self._finger_target_m, force=self.spec.grip_force_n,
                                    maxVelocity=self.spec.finger_speed_mm_s / 1000.0, physicsClientId=self.client)

    def _follow(self, path: Callable[[np.ndarray], np.ndarray], duration_s: float) -> None:
        dt = self._dt()
        steps = max(1, math.ceil(duration_s / dt))
        s = np.linspace(0.0, 1.0, steps + 1)[1:]
        chains = path(_min_jerk(s))
        velocity = np.gradient(chains, dt, axis=0) if steps > 1 else np.zeros_like(chains)
        for chain, omega in zip(chains, velocity):
            self._apply_controls(chain, omega)
            p.stepSimulation(physicsClientId=self.client)
        self._chain_target = chains[-1]
        self.step(self.settle_s)

    def _run_joint(self, target: tuple[float, float, float, float]) -> None:
        start = self._chain_target.copy()
        end = self._landing_angles(target)
        peak = math.radians(self.spec.max_joint_speed_deg_s * self.speed_ratio)
        duration = 1.875 * float(np.max(np.abs(end - start))) / peak
        self._follow(lambda s: start + np.outer(s, end - start), duration)

    def _run_linear(self, start: tuple[float, float, float, float], target: tuple[float, float, float, float]) -> None:
        a, b = np.asarray(start), np.asarray(target)
        begin, end = self._chain_target.copy(), self._landing_angles(target)
        offset_start = begin - chain_angles(inverse_kinematics(*a, self.spec))
        offset_end = end - chain_angles(inverse_kinematics(*b, self.spec))
        duration = 1.875 * max(float(np.linalg.norm(b[:3] - a[:3])) / self.linear_speed_mm_s,
                               abs(b[3] - a[3]) / (self.spec.max_joint_speed_deg_s * self.speed_ratio))

        def path(s: np.ndarray) -> np.ndarray:
            """Chain angles along the straight TCP line, blending the start and landing errors."""
            return np.array([chain_angles(inverse_kinematics(*(a + si * (b - a)), self.spec))
                             + (1.0 - si) * offset_start + si * offset_end for si in s])

        self._follow(path, duration)

    def _run_gripper(self) -> None:
        dt = self._dt()
        limit_s = self.spec.gripper_max_open_mm / self.spec.finger_speed_mm_s + 0.3
        still = 0
        for _ in range(math.ceil(limit_s / dt)):
            self._apply_controls(self._chain_target, np.zeros(5))
            p.stepSimulation(physicsClientId=self.client)
            speed = max(abs(p.getJointState(self.body, self.joint_index[n], physicsClientId=self.client)[1])
                        for n in FINGER_JOINTS)
            still = still + 1 if speed < 1e-4 else 0
            if still * dt >= 0.05:
                break
        self.step(0.05)
