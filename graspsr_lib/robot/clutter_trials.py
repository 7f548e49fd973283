"""Cluttered-scene picking (beyond the thesis): the trial protocol of :mod:`graspsr_lib.robot.trials` on a
heap of novel objects, picked until the table is empty or two attempts in a row fail.

Objects are dropped one after another inside a disc of ``spread_mm`` around a random reachable centre,
each from just above whatever already lies there, with random yaws, and settle by physics (they may lean
on each other). Every attempt looks, detects, plans and executes exactly as a single-object trial; the
object that stays lifted for ``hold_s`` counts as picked and is taken out of the scene (dropped in a bin).
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd
import pybullet as p

from graspsr_lib.robot.calibration_map import RobotCalibration
from graspsr_lib.robot.objects import load_novel_object
from graspsr_lib.robot.trials import (FAILURES, NOVEL_OBJECT_ORDER, Method, TrialConfig, attempt_grasp, calibrate_setup,
                                      check_object_name, method_name, release_and_park, settle)
from graspsr_lib.robot.workspace import RobotWorkspace, build_workspace, sample_workspace_xy


def drop_heap(workspace: RobotWorkspace, names: Sequence[str], rng: np.random.Generator, *,
              spread_mm: float = 50.0) -> list[int]:
    """Drop ``names`` one by one within ``spread_mm`` of a random reachable centre, each lying on its base 3 mm
    above the highest object below its footprint, with a random yaw; settle after each. Returns body ids."""
    for name in names:
        check_object_name(name)
    arm_spec = workspace.config.arm
    table_z = workspace.table_z_mm
    centre = sample_workspace_xy(rng, 1, table_z + 7.0, arm_spec, margin_mm=spread_mm)[0]
    bodies: list[int] = []
    for name in names:
        angle, radius = rng.uniform(0, 2 * math.pi), spread_mm * math.sqrt(rng.uniform())
        xy = centre + radius * np.array([math.cos(angle), math.sin(angle)])
        yaw = math.radians(float(rng.uniform(0.0, 360.0)) + workspace.config.robot_yaw_deg)
        start = workspace.frame.to_world(np.array([[*xy, table_z + 3.0]]))[0]
        body = load_novel_object(workspace.client, name, start.tolist(), yaw)
        low, high = p.getAABB(body, physicsClientId=workspace.client)
        below = [p.getAABB(b, physicsClientId=workspace.client) for b in bodies]
        overlapping = [b_high[2] for b_low, b_high in below
                       if b_low[0] < high[0] and low[0] < b_high[0] and b_low[1] < high[1] and low[1] < b_high[1]]
        if overlapping:
            lift = max(overlapping) + 0.003 - low[2]
            position, orientation = p.getBasePositionAndOrientation(body, physicsClientId=workspace.client)
            p.resetBasePositionAndOrientation(body, [position[0], position[1], position[2] + lift], orientation,
                                              physicsClientId=workspace.client)
        bodies.append(body)
        settle(workspace, bodies)
    return bodies


def run_clutter_trial(method: Method, n_objects: int, *, seed: int, config: TrialConfig = TrialConfig(),
                      calibration: RobotCalibration | None = None, objects: Sequence[str] | None = None,
                      max_attempts: int | None = None, spread_mm: float = 50.0) -> pd.DataFrame:
    """Pick a heap of ``n_objects`` novel objects until none is left or two attempts in a row fail (or
    ``max_attempts``, default ``2 n_objects + 2``). ``objects`` defaults to the novel objects drawn without
    replacement (with replacement beyond six) from ``seed``.

    One row per attempt: ``method``, ``seed``, ``attempt``, ``n_objects``, ``success``, ``failure`` (as the
    single-object trials), ``picked`` (object name, "" when none), ``aimed_at`` (the object under the grasp
    centre, "" when none), ``remaining`` (objects left after the attempt), ``predicted_width_mm``,
    ``hold_time_s``.
    """
    if n_objects < 1:
        raise ValueError(f"run_clutter_trial: n_objects = {n_objects}; expected at least 1")
    name = method_name(method)
    rng = np.random.default_rng([seed, 3])
    if objects is None:
        replace = n_objects > len(NOVEL_OBJECT_ORDER)
        objects = [str(o) for o in rng.choice(NOVEL_OBJECT_ORDER, n_objects, replace=replace)]
    elif len(objects) != n_objects:
        raise ValueError(f"run_clutter_trial: {len(objects)} objects given for n_objects = {n_objects}")
    limit = 2 * n_objects + 2 if max_attempts is None else max_attempts
    if limit < 1:
        raise ValueError(f"run_clutter_trial: max_attempts = {max_attempts}; expected at least 1")
    vision_map = calibration if calibration is not None else calibrate_setup(config)
    workspace = build_workspace(config.setup_seed(), config.workspace)
    rows = []
    try:
        workspace.arm.rng = np.random.default_rng(int(rng.integers(2**63)))
        workspace.rng = np.random.default_rng(int(rng.integers(2**63)))
        bodies = drop_heap(workspace, objects, rng, spread_mm=spread_mm)
        names = dict(zip(bodies, objects))
        failures_in_row = 0
        for attempt in range(limit):
            if not bodies or failures_in_row >= 2:
                break
            observation, grasp, plan, execution = attempt_grasp(workspace, vision_map, method, bodies,
                                                                config=config, seed=int(rng.integers(2**31)))
            aimed = ""
            if grasp is not None:
                height, width = observation.segmentation.shape
                col = int(np.clip(round(grasp[0]), 0, width - 1))
                row = int(np.clip(round(grasp[1]), 0, height - 1))
                aimed = names.get(int(observation.segmentation[row, col]), "")
            picked = names[execution.body] if execution.failure == "" else ""
            if picked:
                p.removeBody(execution.body, physicsClientId=workspace.client)
                bodies.remove(execution.body)
                failures_in_row = 0
            else:
                failures_in_row += 1
            release_and_park(workspace)
            if bodies:
                settle(workspace, bodies)
            rows.append({"method": name, "seed": seed, "attempt": attempt, "n_objects": n_objects,
                         "success": execution.failure == "", "failure": execution.failure, "picked": picked,
                         "aimed_at": aimed, "remaining": len(bodies),
                         "predicted_width_mm": math.nan if plan is None else plan.predicted_width_mm,
                         "hold_time_s": execution.hold_time_s})
    finally:
        workspace.close()
    return pd.DataFrame(rows)


def clutter_summary(attempts: pd.DataFrame) -> pd.DataFrame:
    """Per method and heap (seed): ``n_objects``, ``attempts``, ``picked``, ``failures`` (each kind counted),
    ``picked_fraction`` (picks per object), ``success_per_attempt``, ``cleared`` (nothing left) and
    ``failed_aimed_off_objects`` (failed attempts whose grasp centre lay on no object)."""
    missing = [c for c in ("method", "seed", "n_objects", "success", "failure", "remaining") if c not in attempts]
    if missing:
        raise ValueError(f"clutter_summary: attempts table lacks columns {missing}; expected run_clutter_trial rows")
    rows = []
    for (method, seed), heap in attempts.groupby(["method", "seed"], sort=False):
        n = int(heap["n_objects"].iloc[0])
        picked = int(heap["success"].sum())
        failures = heap.loc[~heap["success"], "failure"].value_counts()
        rows.append({"method": method, "seed": seed, "n_objects": n, "attempts": len(heap), "picked": picked,
                     "failures": len(heap) - picked, "picked_fraction": picked / n,
                     "success_per_attempt": picked / len(heap), "cleared": int(heap["remaining"].iloc[-1]) == 0,
                     "failed_aimed_off_objects": int(((~heap["success"]) & (heap["aimed_at"] == "")).sum())
                     if "aimed_at" in heap else 0,
                     **{f"failures_{kind.replace(' ', '_')}": int(failures.get(kind, 0)) for kind in FAILURES}})
    return pd.DataFrame(rows)
