"""Simulated robot grasp trials (thesis Section 2.3.2, Table 2.2, Fig. 2.9).

**Protocol.** After the learning-based calibration (:func:`learn_calibration`, the automatic placements of
:mod:`graspsr_lib.robot.calibration`), each of the six novel objects is dropped ``repetitions`` times at a
random pose with its whole outline inside the arm's reach (:func:`~graspsr_lib.robot.placement.place_object`).
The arm is parked, the robot camera's 360x360 workspace crop
(:meth:`~graspsr_lib.robot.workspace.RobotWorkspace.capture_crop`) is turned into the detector's input by
the trial's :class:`~graspsr_lib.robot.detector_view.DetectorView` (pixels outside the learned workspace
masked, so the arm's base is never shown; the camera's own scale or a resampled one), the method's top
grasp is mapped back to the crop and to the robot with the *learned* map (never the simulator's camera
model), the gripper
opens to its maximum (27.5 mm, the thesis's known ``w``; the predicted width is only reported), the arm
approaches from above, closes, lifts ``lift_mm`` and holds. A trial succeeds when the object stays lifted
for ``hold_s`` (3 s). Failures are ``no detection`` (empty detections), ``unreachable`` (the pose is
outside the arm's reach or joint ranges), ``missed`` (not lifted) and ``slipped`` (lifted, dropped before
``hold_s``).

**Grasp height.** From the crop's depth, the same rule for every method
(:mod:`graspsr_lib.robot.grasp_planning`, shared with ``graspsr detect --calibration``).

**Audit.** Each trial records how many pixels of the detector's input show the arm in the simulator's
segmentation (``input_arm_px``, 0 by construction of the mask) and whether the executed grasp's centre
lies on the arm in the crop (``grasp_on_arm``); the simulator's truth is used for these records only.

**Fairness.** Trial seeds depend on the experiment seed, the object and the repetition only, so every
method meets the same object poses; each trial of :func:`run_trials` runs in a fresh build of the same
set-up (same camera, crop and table), so trials do not depend on each other or on their order.

**Reference rows** (not learned; they see the scene through a :class:`TrialObservation`):
:class:`RandomMaskGrasp` (a floor: random centre on the object's mask, random angle) and
:class:`OracleGrasp` (a ceiling: geometric candidates from the mask and depth, each executed in a saved
state of the scene with the real gripper, the best verified one executed).
"""
from __future__ import annotations

import copy
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
import pandas as pd
import pybullet as p
from tqdm import tqdm

from graspsr_lib.grasp.inference import Detections
from graspsr_lib.grasp.rectangles import grasp_to_corners
from graspsr_lib.robot import calibration as cal
from graspsr_lib.robot.arm import UnreachablePoseError, inverse_kinematics, max_height_mm
from graspsr_lib.robot.grasp_planning import (GRIP_DEPTH_MAX_MM, MIN_TIP_MM, TIP_ABOVE_SURFACE_MM,  # noqa: F401
                                              GraspPlan, heights_above_table_mm, jaw_profile_mm, pixel_jacobian,
                                              plan_robot_grasp, table_plane_depth)
from graspsr_lib.robot.calibration_map import RobotCalibration, fit_calibration
from graspsr_lib.robot.detector_view import DetectorInput, DetectorView, detector_input
from graspsr_lib.robot.placement import (check_object_name, object_pose_mm, place_object,  # noqa: F401
                                         settle)
from graspsr_lib.robot.side_camera import capture_side
from graspsr_lib.robot.trial_tables import (FAILURES, MISS_CAUSES, NOVEL_OBJECT_ORDER, UNDER_JAWS_MIN_MM,  # noqa: F401
                                            failure_breakdown, miss_cause, miss_causes, success_matrix,
                                            success_table, wilson_interval)
from graspsr_lib.robot.workspace import RobotWorkspace, WorkspaceConfig, build_workspace

HOLD_CHECK_S = 0.05
"""Interval (s) at which the hold is checked."""
LIFTED_FRACTION = 0.5
"""An object counts as lifted while it is at least this fraction of the achieved lift above its rest height."""
APPROACH_CLEARANCE_MM = 10.0
"""The fingertips arrive above the grasp at least this far above the object's top (mm)."""
PROGRESS_MININTERVAL_S = 5.0
FRAME_STAGES: tuple[str, ...] = ("approach", "closed", "lifted", "held")
"""When a recorded execution takes its side-camera frames: at the grasp pose with the gripper open, after
closing, after lifting, at the end of the hold."""


# Configuration ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class TrialConfig:
    """The trial protocol. The input size (360 or 224) is the method adapter's business: every learned method
    receives the 360x360 input of ``view``.

    Attributes:
        repetitions: trials per object (thesis: 5).
        hold_s: the object must stay lifted this long (thesis: more than 3 s).
        lift_mm: how far the arm lifts after closing (capped where the arm cannot reach that high).
        seed: seeds the set-up, the calibration placements and every trial.
        calibration_placements: automatic placements of the learned calibration (thesis: more than 40 suffice).
        calibration_method: map fitted to them (:data:`graspsr_lib.robot.calibration.METHODS`).
        workspace: the scene (camera, lens, arm).
        view: what a learned method is shown (:class:`~graspsr_lib.robot.detector_view.DetectorView`).
        record_frames: keep side-camera frames at the approach, after closing, after lifting and after the hold
            (:mod:`graspsr_lib.robot.side_camera`, for an image strip).
    """

    repetitions: int = 5
    hold_s: float = 3.0
    lift_mm: float = 50.0
    seed: int = 0
    calibration_placements: int = 50
    calibration_method: str = "lasso_affine"
    workspace: WorkspaceConfig = WorkspaceConfig()
    view: DetectorView = DetectorView()
    record_frames: bool = False

    def __post_init__(self) -> None:
        if self.repetitions < 1:
            raise ValueError(f"TrialConfig: repetitions = {self.repetitions}; expected at least 1")
        if not self.hold_s > 0:
            raise ValueError(f"TrialConfig: hold_s = {self.hold_s}; expected > 0 seconds")
        if not self.lift_mm > 0:
            raise ValueError(f"TrialConfig: lift_mm = {self.lift_mm}; expected > 0 mm")
        if self.calibration_placements < 3:
            raise ValueError(f"TrialConfig: calibration_placements = {self.calibration_placements}; expected >= 3")
        if self.calibration_method not in cal.METHODS:
            raise ValueError(f"TrialConfig: calibration_method {self.calibration_method!r}; expected one of "
                             f"{cal.METHODS}")

    def setup_seed(self) -> int:
        """Seed of the set-up's builds (table look, arm), shared by the calibration and every trial."""
        return int(np.random.SeedSequence([self.seed, 1]).generate_state(1)[0])

    def as_dict(self) -> dict:
        """JSON-ready protocol record."""
        return asdict(self)


def trial_seed(seed: int, object_name: str, repetition: int) -> int:
    """Seed of one trial: the same for every method, so methods meet the same object poses."""
    index = NOVEL_OBJECT_ORDER.index(check_object_name(object_name))
    return int(np.random.SeedSequence([seed, 2, index, repetition]).generate_state(1)[0])


# Calibration -----------------------------------------------------------------------------------------

def learn_calibration(workspace: RobotWorkspace, *, n_placements: int, seed: int, method: str = "lasso_affine",
                      progress: bool = False) -> RobotCalibration:
    """The thesis's learned vision-to-robot map: ``n_placements`` automatic placements of the calibration
    puck (:func:`~graspsr_lib.robot.calibration.collect_placements`, colour and depth only), the map
    ``method`` fitted to those whose puck was found (:func:`~graspsr_lib.robot.calibration_map.fit_calibration`,
    as ``graspsr calibrate``: with its held-out error and learned workspace), the table height the
    controller placed on. The puck stays in ``workspace``: use a workspace for calibrating only."""
    placements = cal.collect_placements(workspace, n_placements, seed=seed, audit=False, progress=progress,
                                        description="calibration")
    found = placements[placements["found"]]
    if len(found) < cal.MIN_SAMPLES[method] or len(found) < 3:
        raise ValueError(f"learn_calibration: the puck was found in {len(found)} of {n_placements} placements; "
                         f"expected at least 3 for {method!r}")
    return fit_calibration(*cal.pairs(found), method=method, table_z_mm=workspace.table_z_mm, seed=seed)


def calibrate_setup(config: TrialConfig, *, progress: bool = False) -> RobotCalibration:
    """:func:`learn_calibration` on a build of ``config``'s set-up (closed afterwards)."""
    workspace = build_workspace(config.setup_seed(), config.workspace)
    try:
        return learn_calibration(workspace, n_placements=config.calibration_placements, seed=config.seed,
                                 method=config.calibration_method, progress=progress)
    finally:
        workspace.close()


# What methods see ------------------------------------------------------------------------------------

@runtime_checkable
class GraspMethod(Protocol):
    """A learned method: sees only the detector input. ``rgb`` uint8 ``(360, 360, 3)``, ``depth`` float32
    ``(360, 360)`` metres (0 = hole); returns :class:`~graspsr_lib.grasp.inference.Detections` in the input's
    pixels, most probable first (empty = no detection)."""

    name: str

    def detect(self, rgb: np.ndarray, depth: np.ndarray) -> Detections: ...


@dataclass
class TrialObservation:
    """What a reference method sees: the crop, the mask of the graspable objects, and the scene.

    Attributes:
        rgb, depth: the crop (the calibration's pixels).
        target_mask: bool ``(360, 360)``, pixels of the objects to pick (segmentation: simulator truth).
        segmentation: int32 ``(360, 360)``, PyBullet body id per pixel (-1 background).
        bodies: PyBullet ids of those objects.
        workspace: the scene (for physics verification in a saved state).
        calibration: the learned map the trial uses.
        config: the protocol.
        seed: the trial's seed.
        view: what a :class:`GraspMethod` gets (:class:`~graspsr_lib.robot.detector_view.DetectorInput`,
            with the simulator's segmentation of its shown pixels).
    """

    rgb: np.ndarray
    depth: np.ndarray
    target_mask: np.ndarray
    segmentation: np.ndarray
    bodies: tuple[int, ...]
    workspace: RobotWorkspace
    calibration: RobotCalibration
    config: TrialConfig
    seed: int
    view: DetectorInput | None = None
    probability: float = math.nan

    def input_arm_px(self) -> int:
        """Pixels of the detector input that show the arm (simulator segmentation; 0 expected)."""
        if self.view is None or self.view.segmentation is None:
            return 0
        return int((self.view.segmentation == self.workspace.arm.body).sum())

    def on_arm(self, grasp_px: np.ndarray) -> bool:
        """Whether a grasp's centre (crop pixels) lies on the arm in the crop's segmentation."""
        height, width = self.segmentation.shape
        col = int(np.clip(round(float(grasp_px[0])), 0, width - 1))
        row = int(np.clip(round(float(grasp_px[1])), 0, height - 1))
        return bool(self.segmentation[row, col] == self.workspace.arm.body)

    def heights_mm(self) -> np.ndarray:
        """:func:`heights_above_table_mm` of the crop's depth."""
        return heights_above_table_mm(self.depth)


@runtime_checkable
class ReferenceMethod(Protocol):
    """A reference row (floor, oracle): proposes grasps from a :class:`TrialObservation`."""

    name: str

    def propose(self, observation: TrialObservation) -> Detections: ...


Method = GraspMethod | ReferenceMethod


def detections_from_grasps(grasps: np.ndarray, probability: np.ndarray | None = None) -> Detections:
    """:class:`Detections` of grasps ``(K, 5)`` ``[x, y, theta, w, h]`` (crop pixels), in the given order."""
    g = np.asarray(grasps, dtype=np.float64).reshape(-1, 5)
    z = np.linspace(1.0, 0.5, len(g)) if probability is None else np.asarray(probability, dtype=np.float64)
    return Detections(grasp_to_corners(g), g, z)


NO_DETECTION = detections_from_grasps(np.zeros((0, 5)))


# Planning (graspsr_lib.robot.grasp_planning) -------------------------------------------------

def plan_grasp(grasp_px: np.ndarray, heights: np.ndarray, calibration: cal.VisionToRobotMap,
               workspace: RobotWorkspace) -> GraspPlan:
    """:func:`~graspsr_lib.robot.grasp_planning.plan_robot_grasp` with ``workspace``'s table height and arm."""
    return plan_robot_grasp(grasp_px, heights, calibration, table_z_mm=workspace.table_z_mm,
                            arm=workspace.config.arm)



# Executing -------------------------------------------------------------------------------------------

def held_duration_s(rise_mm: Sequence[float], times_s: Sequence[float], threshold_mm: float) -> float:
    """The hold rule: how long the object stayed lifted. ``rise_mm`` ``(K,)`` its height above rest at the
    checks ``times_s`` ``(K,)`` (s since the hold began, increasing); the duration is the time of the last
    check before the first one below ``threshold_mm`` (0 when the first is below), else the last time."""
    rise, times = np.asarray(rise_mm, float), np.asarray(times_s, float)
    if rise.shape != times.shape or rise.ndim != 1:
        raise ValueError(f"held_duration_s: rise_mm {rise.shape} and times_s {times.shape}; expected equal (K,)")
    below = np.flatnonzero(~(rise >= threshold_mm))
    if not len(below):
        return float(times[-1]) if len(times) else 0.0
    return float(times[below[0] - 1]) if below[0] > 0 else 0.0


def hold_failure(lifted: bool, held_s: float, hold_s: float) -> str:
    """``""`` (success) when lifted and held for ``hold_s``; else ``missed`` (never lifted) or ``slipped``."""
    if not lifted:
        return "missed"
    return "" if held_s >= hold_s - 1e-9 else "slipped"


@dataclass
class Execution:
    """What happened to a grasp: ``failure`` (``""`` = success), the body lifted (-1: none), how long it was
    held (s), the rise at the end of the lift (mm), and side-camera frames (uint8, one per
    :data:`FRAME_STAGES`) when recorded."""

    failure: str
    body: int
    hold_time_s: float
    lift_rise_mm: float
    frames: list[np.ndarray] = field(default_factory=list)


def _heights_mm(workspace: RobotWorkspace, bodies: Sequence[int]) -> np.ndarray:
    z = [p.getBasePositionAndOrientation(b, physicsClientId=workspace.client)[0][2] for b in bodies]
    return 1000.0 * np.asarray(z, dtype=np.float64)


def execute_plan(workspace: RobotWorkspace, plan: GraspPlan, bodies: Sequence[int], *, hold_s: float, lift_mm: float,
                 record_frames: bool = False) -> Execution:
    """Execute ``plan`` with the arm's PTP interface: open fully, jump to the grasp (arriving from above the
    object's top), close, lift ``lift_mm`` (capped at the arm's reach), hold ``hold_s`` checking every
    :data:`HOLD_CHECK_S`. The body of ``bodies`` that rose most is the one judged. ``UnreachablePoseError``
    propagates (nothing moves when the grasp pose itself is unreachable). ``record_frames``: a side-camera
    frame at each of :data:`FRAME_STAGES` (:func:`~graspsr_lib.robot.side_camera.capture_side`, aimed at
    the grasp)."""
    arm = workspace.arm
    inverse_kinematics(plan.x_mm, plan.y_mm, plan.z_mm, plan.r_deg, arm.spec)
    rest = _heights_mm(workspace, bodies)
    frames: list[np.ndarray] = []
    arm.gripper_open()
    clearance = max(20.0, plan.top_mm - plan.tip_mm + APPROACH_CLEARANCE_MM)
    arm.jump_to(plan.x_mm, plan.y_mm, plan.z_mm, plan.r_deg, clearance_mm=clearance)

    def record() -> None:
        if record_frames:
            frames.append(capture_side(workspace, (plan.x_mm, plan.y_mm)))

    record()
    arm.gripper_close()
    record()
    ceiling = max_height_mm(round(plan.x_mm, 1), round(plan.y_mm, 1), round(plan.r_deg, 1), arm.spec,
                            z_from=-200.0, z_to=150.0) - 0.5
    lift_z = max(plan.z_mm, min(plan.z_mm + lift_mm, ceiling))
    arm.move_to(plan.x_mm, plan.y_mm, lift_z, plan.r_deg, mode="movl")
    rise = _heights_mm(workspace, bodies) - rest
    chosen = int(np.argmax(rise))
    threshold = max(5.0, LIFTED_FRACTION * (lift_z - plan.z_mm))
    lifted = bool(rise[chosen] >= threshold)
    record()
    n_checks = max(1, int(math.ceil(hold_s / HOLD_CHECK_S - 1e-9)))
    times, trace = [], []
    for k in range(1, n_checks + 1):
        arm.step(HOLD_CHECK_S)
        times.append(min(k * HOLD_CHECK_S, hold_s))
        trace.append(float(_heights_mm(workspace, [bodies[chosen]])[0] - rest[chosen]))
        if trace[-1] < threshold:
            break
    held = held_duration_s(trace, times, threshold) if lifted else 0.0
    record()
    failure = hold_failure(lifted, held, hold_s)
    return Execution(failure, bodies[chosen] if lifted else -1, held, float(rise[chosen]), frames)


def release_and_park(workspace: RobotWorkspace) -> None:
    """Open the gripper and park the arm out of the camera's view."""
    workspace.arm.gripper_open()
    workspace.park()


# One trial -------------------------------------------------------------------------------------------

@dataclass
class TrialResult:
    """One trial. ``grasp_px`` ``[x, y, theta, w, h]`` in crop pixels (NaN when no detection); ``robot_pose``
    ``(x, y, z, r)`` mm/deg used (NaN when none); ``grasp_probability`` the executed detection's (NaN when
    none); ``input_arm_px`` arm pixels in the detector input and ``grasp_on_arm`` (see the module
    docstring's audit); ``input_mm_per_px`` the input's scale at its centre; ``crop_rgb``, ``crop_depth`` the crop
    and ``input_rgb`` the detector's input; ``frames`` side-camera frames (:data:`FRAME_STAGES`) when recorded;
    ``jaw_gap_mm`` and ``under_jaws_mm`` the plan's :attr:`~graspsr_lib.robot.grasp_planning.GraspPlan.gap_mm`
    and ``under_mm`` (what the depth showed between and under the open jaws; NaN without a plan), which
    :func:`~graspsr_lib.robot.trial_tables.miss_causes` reads."""

    method: str
    object: str
    repetition: int
    seed: int
    success: bool
    failure: str
    grasp_px: tuple[float, float, float, float, float]
    predicted_width_mm: float
    robot_pose: tuple[float, float, float, float]
    tip_mm: float
    hold_time_s: float
    lift_rise_mm: float
    object_pose: tuple[float, float, float]
    crop_rgb: np.ndarray
    frames: list[np.ndarray] = field(default_factory=list)
    grasp_probability: float = math.nan
    input_arm_px: int = 0
    grasp_on_arm: bool = False
    input_mm_per_px: float = math.nan
    input_rgb: np.ndarray | None = None
    crop_depth: np.ndarray | None = None
    jaw_gap_mm: float = math.nan
    under_jaws_mm: float = math.nan

    def as_row(self) -> dict:
        """The scalar fields, flattened for a DataFrame row (no images)."""
        x, y, theta, w, h = self.grasp_px
        rx, ry, rz, rr = self.robot_pose
        ox, oy, oyaw = self.object_pose
        return {"method": self.method, "object": self.object, "repetition": self.repetition, "seed": self.seed,
                "success": self.success, "failure": self.failure, "grasp_x_px": x, "grasp_y_px": y,
                "grasp_theta_rad": theta, "grasp_w_px": w, "grasp_h_px": h,
                "predicted_width_mm": self.predicted_width_mm, "robot_x_mm": rx, "robot_y_mm": ry, "robot_z_mm": rz,
                "robot_r_deg": rr, "tip_mm": self.tip_mm, "hold_time_s": self.hold_time_s,
                "lift_rise_mm": self.lift_rise_mm, "object_x_mm": ox, "object_y_mm": oy, "object_yaw_deg": oyaw,
                "grasp_probability": self.grasp_probability, "input_arm_px": self.input_arm_px,
                "grasp_on_arm": self.grasp_on_arm, "input_mm_per_px": self.input_mm_per_px,
                "jaw_gap_mm": self.jaw_gap_mm, "under_jaws_mm": self.under_jaws_mm}


def method_name(method: Method) -> str:
    """``method.name``, checked to be a non-empty string."""
    name = getattr(method, "name", None)
    if not isinstance(name, str) or not name:
        raise ValueError(f"method {method!r}: expected a non-empty string attribute 'name'")
    return name


def propose(method: Method, observation: TrialObservation) -> Detections:
    """The method's detections in crop pixels: a :class:`ReferenceMethod` gets the observation, a
    :class:`GraspMethod` only the detector input's colour and depth (copies), its grasps mapped back to the
    crop (:meth:`~graspsr_lib.robot.detector_view.DetectorInput.to_image_px`)."""
    if isinstance(method, ReferenceMethod):
        return method.propose(observation)
    if isinstance(method, GraspMethod):
        view = observation.view
        if view is None:
            raise ValueError("propose: a learned method needs the observation's detector input (view)")
        found = method.detect(view.rgb.copy(), view.depth.copy())
        return detections_from_grasps(view.to_image_px(found.grasps), found.probability)
    raise ValueError(f"method {method!r}: expected detect(rgb, depth) or propose(observation)")


def observe(workspace: RobotWorkspace, calibration: RobotCalibration, bodies: Sequence[int], *, config: TrialConfig,
            seed: int) -> TrialObservation:
    """Look: the crop, the masks of ``bodies`` and the detector input of ``config.view``."""
    frame = workspace.capture_crop()
    view = detector_input(frame.rgb, frame.depth, calibration, config.view, segmentation=frame.segmentation)
    return TrialObservation(frame.rgb, frame.depth, np.isin(frame.segmentation, list(bodies)), frame.segmentation,
                            tuple(bodies), workspace, calibration, config, seed, view)


def attempt_grasp(workspace: RobotWorkspace, calibration: RobotCalibration, method: Method,
                  bodies: Sequence[int], *, config: TrialConfig,
                  seed: int) -> tuple[TrialObservation, np.ndarray | None, GraspPlan | None, Execution]:
    """Look, detect, plan and execute the top-1 grasp once; returns ``(observation, grasp_px or None, plan or
    None, execution)`` where a missing detection or an unreachable pose is an :class:`Execution` with that
    failure; ``observation.probability`` holds the executed detection's probability."""
    observation = observe(workspace, calibration, bodies, config=config, seed=seed)
    detections = propose(method, observation)
    if len(detections.grasps) == 0:
        return observation, None, None, Execution("no detection", -1, 0.0, 0.0)
    grasp = np.asarray(detections.grasps[0], dtype=np.float64)
    observation.probability = float(detections.probability[0])
    plan = plan_grasp(grasp, observation.heights_mm(), calibration, workspace)
    try:
        execution = execute_plan(workspace, plan, bodies, hold_s=config.hold_s, lift_mm=config.lift_mm,
                                 record_frames=config.record_frames)
    except UnreachablePoseError:
        execution = Execution("unreachable", -1, 0.0, 0.0)
    return observation, grasp, plan, execution


def run_trial(workspace: RobotWorkspace, calibration: RobotCalibration, method: Method, object_name: str, *,
              seed: int, config: TrialConfig = TrialConfig(), repetition: int = 0) -> TrialResult:
    """One trial in ``workspace`` (arm parked, no other object): the arm's repeatability errors and the camera
    noise are reseeded from ``seed``, ``object_name`` is dropped at the pose drawn from ``seed``, and one
    grasp is attempted (see the module docstring). The workspace keeps the object afterwards."""
    check_object_name(object_name)
    name = method_name(method)
    rng = np.random.default_rng(seed)
    workspace.arm.rng = np.random.default_rng(int(rng.integers(2**63)))
    workspace.rng = np.random.default_rng(int(rng.integers(2**63)))
    body = place_object(workspace, object_name, rng)
    pose = object_pose_mm(workspace, body)
    observation, grasp, plan, execution = attempt_grasp(workspace, calibration, method, [body], config=config,
                                                        seed=seed)
    nan5 = (math.nan,) * 5
    return TrialResult(
        method=name, object=object_name, repetition=repetition, seed=seed, success=execution.failure == "",
        failure=execution.failure, grasp_px=nan5 if grasp is None else tuple(float(v) for v in grasp),
        predicted_width_mm=math.nan if plan is None else plan.predicted_width_mm,
        robot_pose=(math.nan,) * 4 if plan is None else (plan.x_mm, plan.y_mm, plan.z_mm, plan.r_deg),
        tip_mm=math.nan if plan is None else plan.tip_mm, hold_time_s=execution.hold_time_s,
        lift_rise_mm=execution.lift_rise_mm, object_pose=pose, crop_rgb=observation.rgb, frames=execution.frames,
        grasp_probability=observation.probability, input_arm_px=observation.input_arm_px(),
        grasp_on_arm=False if grasp is None else observation.on_arm(grasp),
        input_mm_per_px=input_mm_per_px(calibration, observation),
        input_rgb=None if observation.view is None else observation.view.rgb, crop_depth=observation.depth,
        jaw_gap_mm=math.nan if plan is None else plan.gap_mm, under_jaws_mm=math.nan if plan is None else plan.under_mm)


def input_mm_per_px(calibration: RobotCalibration, observation: TrialObservation) -> float:
    """The detector input's scale (mm per input pixel) at the crop's centre."""
    scale = 1.0 if observation.view is None else observation.view.scale
    height, width = observation.depth.shape
    return calibration.mm_per_px(np.array([(width - 1) / 2.0, (height - 1) / 2.0])) / scale


def run_trials(methods: Sequence[Method], objects: Sequence[str] = NOVEL_OBJECT_ORDER,
               config: TrialConfig = TrialConfig(), progress: bool = True, *,
               calibration: RobotCalibration | None = None,
               keep_images: bool = False) -> pd.DataFrame:
    """Every method on every object ``config.repetitions`` times; one row per trial
    (:meth:`TrialResult.as_row`, plus ``seconds``: the trial's wall time including the scene's build), methods
    in the given order, then objects, then repetitions.

    The calibration is learned first (:func:`calibrate_setup`) unless given. Each trial runs in a fresh
    build of the set-up, so the frame is the same for the same ``config`` whatever the order.
    ``keep_images`` adds ``crop_rgb``, ``input_rgb`` and ``frames`` columns (objects).
    """
    if not methods:
        raise ValueError("run_trials: expected at least one method")
    names = [method_name(m) for m in methods]
    if len(set(names)) != len(names):
        raise ValueError(f"run_trials: method names {names}; expected distinct names")
    for name in objects:
        check_object_name(name)
    vision_map = calibration if calibration is not None else calibrate_setup(config, progress=progress)
    rows = []
    total = len(methods) * len(objects) * config.repetitions
    with tqdm(total=total, desc="trials", unit="trial", mininterval=PROGRESS_MININTERVAL_S,
              disable=not progress) as bar:
        for method in methods:
            for name in objects:
                for repetition in range(config.repetitions):
                    tic = time.perf_counter()
                    workspace = build_workspace(config.setup_seed(), config.workspace)
                    try:
                        result = run_trial(workspace, vision_map, method, name, config=config, repetition=repetition,
                                           seed=trial_seed(config.seed, name, repetition))
                    finally:
                        workspace.close()
                    row = result.as_row() | {"seconds": time.perf_counter() - tic}
                    if keep_images:
                        row |= {"crop_rgb": result.crop_rgb, "input_rgb": result.input_rgb, "frames": result.frames}
                    rows.append(row)
                    bar.update()
    return pd.DataFrame(rows)


# Tables: graspsr_lib.robot.trial_tables (re-exported above) ------------------------------------


# Reference rows --------------------------------------------------------------------------------------

@dataclass
class RandomMaskGrasp:
    """The floor: a centre drawn uniformly on the objects' mask, a uniform angle, any width (10-80 px) and
    plate length (10-30 px), from ``seed`` and the trial's seed. If it succeeds often, the scene forgives
    too much."""

    seed: int = 0
    name: str = "random on mask"

    def propose(self, observation: TrialObservation) -> Detections:
        rows, cols = np.nonzero(observation.target_mask)
        if not len(rows):
            return NO_DETECTION
        rng = np.random.default_rng([self.seed, observation.seed])
        k = int(rng.integers(len(rows)))
        grasp = [cols[k] + rng.uniform(-0.5, 0.5), rows[k] + rng.uniform(-0.5, 0.5), rng.uniform(0.0, math.pi),
                 rng.uniform(10.0, 80.0), rng.uniform(10.0, 30.0)]
        return detections_from_grasps(np.array([grasp]))


@dataclass
class SceneSnapshot:
    """A saved state of a workspace: PyBullet's state plus the arm's and camera's Python state (targets,
    commanded pose, random generators), so an execution can be undone exactly."""

    state_id: int
    arm_state: dict
    camera_rng: np.random.Generator

    @classmethod
    def take(cls, workspace: RobotWorkspace) -> SceneSnapshot:
        """Save ``workspace`` now."""
        return cls(p.saveState(physicsClientId=workspace.client), copy.deepcopy(vars(workspace.arm)),
                   copy.deepcopy(workspace.rng))

    def restore(self, workspace: RobotWorkspace) -> None:
        """Put ``workspace`` back to the saved state."""
        p.restoreState(stateId=self.state_id, physicsClientId=workspace.client)
        vars(workspace.arm).update(copy.deepcopy(self.arm_state))
        workspace.rng = copy.deepcopy(self.camera_rng)

    def discard(self, workspace: RobotWorkspace) -> None:
        """Free the saved PyBullet state."""
        p.removeState(self.state_id, physicsClientId=workspace.client)


def geometric_candidates(observation: TrialObservation, *, n_centres: int = 40, n_angles: int = 12,
                         plate_px: float = 12.0) -> tuple[np.ndarray, list[GraspPlan]]:
    """Candidate grasps ``(K, 5)`` (crop pixels) and their plans, best first: centres spread over the
    objects' mask, ``n_angles`` orientations each; kept where the depth shows material to squeeze between
    the open jaws with free space on both sides, and the pose is reachable; ranked by the smaller free
    space (clipped at 5 mm), then by the grip depth (clipped at 10 mm), widest margins first."""
    rows, cols = np.nonzero(observation.target_mask)
    if not len(rows):
        return np.zeros((0, 5)), []
    heights = observation.heights_mm()
    ws = observation.workspace
    pick = np.unique(np.linspace(0, len(rows) - 1, min(n_centres, len(rows))).astype(int))
    scale = float(np.mean(np.abs(np.linalg.svd(pixel_jacobian(observation.calibration,
                                                              np.array([cols[0], rows[0]], float)),
                                               compute_uv=False))))
    width_px = ws.config.arm.gripper_max_open_mm / scale
    found: list[tuple[float, float, np.ndarray, GraspPlan]] = []
    for k in pick:
        for theta in np.arange(n_angles) * math.pi / n_angles:
            grasp = np.array([cols[k], rows[k], theta, width_px, plate_px], float)
            plan = plan_grasp(grasp, heights, observation.calibration, ws)
            if not plan.gap_mm >= 1.0:
                continue
            try:
                inverse_kinematics(plan.x_mm, plan.y_mm, plan.z_mm, plan.r_deg, ws.config.arm)
            except UnreachablePoseError:
                continue
            found.append((min(plan.gap_mm, 5.0), min(plan.top_mm - plan.tip_mm, 10.0), grasp, plan))
    found.sort(key=lambda item: (-item[0], -item[1]))
    return np.array([f[2] for f in found]).reshape(-1, 5), [f[3] for f in found]


@dataclass
class OracleGrasp:
    """The ceiling: :func:`geometric_candidates` executed one by one in a saved state of the scene with the
    real gripper and the trial's hold rule (``max_verified`` at most, spread over the ranking); proposes the
    first that succeeds (then the rest of the ranking), or the best-ranked when none did. ``verified``
    records the executions each proposal spent."""

    max_verified: int = 8
    name: str = "oracle"
    verified: list[int] = field(default_factory=list)

    def propose(self, observation: TrialObservation) -> Detections:
        grasps, plans = geometric_candidates(observation)
        if not len(grasps):
            return NO_DETECTION
        ws, config = observation.workspace, observation.config
        order = np.unique(np.linspace(0, len(grasps) - 1, min(self.max_verified, len(grasps))).astype(int))
        snapshot = SceneSnapshot.take(ws)
        chosen = 0
        tried = 0
        try:
            for index in order:
                tried += 1
                execution = execute_plan(ws, plans[index], observation.bodies, hold_s=config.hold_s,
                                         lift_mm=config.lift_mm)
                snapshot.restore(ws)
                if execution.failure == "":
                    chosen = int(index)
                    break
        finally:
            snapshot.restore(ws)
            snapshot.discard(ws)
        self.verified.append(tried)
        ranking = np.r_[chosen, np.delete(np.arange(len(grasps)), chosen)]
        return detections_from_grasps(grasps[ranking])


def reference_methods(seed: int = 0) -> list[Method]:
    """The floor and the ceiling rows."""
    return [RandomMaskGrasp(seed), OracleGrasp()]

