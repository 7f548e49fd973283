"""Figures 1.2 (right), 2.4 and 2.7 of the thesis rendered from the project's PyBullet scene: the robot
workspace of :func:`graspsr_lib.robot.workspace.build_workspace` (table, arm, D435 camera) with the six
novel objects of :data:`graspsr_lib.robot.objects.NOVEL_OBJECTS`, seen by cameras placed for the figure.

A few renders with the TINY renderer (seconds); the arm is moved with its own motion commands.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from graspsr_lib.robot import camera as cam
from graspsr_lib.robot.objects import NOVEL_OBJECTS, load_novel_object
from graspsr_lib.robot.workspace import (CROP_SIZE_PX, WORKSPACE_X_MM, WORKSPACE_Y_MM, RobotWorkspace,
                                         build_workspace)

#: Where the six objects lie for Fig 2.4 (robot frame, mm): a 3 x 2 layout in the workspace.
LAYOUT_MM: tuple[tuple[float, float], ...] = ((190.0, -90.0), (190.0, 0.0), (190.0, 90.0),
                                              (280.0, -90.0), (280.0, 0.0), (280.0, 90.0))


def _ideal(spec: cam.CameraSpec, width: int = 640, height: int = 480) -> cam.CameraSpec:
    """``spec`` without sensor noise, at ``width`` x ``height`` with the same vertical field of view."""
    k = spec.intrinsics
    scale = height / k.height
    intrinsics = cam.CameraIntrinsics(width, height, k.fy * scale, k.fy * scale, (width - 1) / 2, (height - 1) / 2)
    return replace(spec.ideal(), intrinsics=intrinsics)


def _view(workspace: RobotWorkspace, eye_mm: Sequence[float], target_mm: Sequence[float],
          size: tuple[int, int] = (640, 480)) -> np.ndarray:
    """An RGB render ``(H, W, 3)`` uint8 from ``eye_mm`` towards ``target_mm`` (robot frame)."""
    eye, target = workspace.frame.to_world(np.array([eye_mm, target_mm]))
    spec = _ideal(cam.realsense_d435_camera(tuple(eye), tuple(target), (0.0, 0.0, 1.0)), *size)
    return cam.render(workspace.client, spec, np.random.default_rng(0)).rgb


#: Where the six objects lie for Fig 2.7 (robot frame, mm): far apart, so each close-up shows one object.
APART_MM: tuple[tuple[float, float], ...] = ((420.0, -200.0), (420.0, 0.0), (420.0, 200.0),
                                             (640.0, -200.0), (640.0, 0.0), (640.0, 200.0))


def _place_objects(workspace: RobotWorkspace, names: Sequence[str],
                   layout: Sequence[tuple[float, float]] = LAYOUT_MM) -> dict[str, int]:
    z_m = 0.0  # the table top is the world's z = 0
    bodies = {}
    for name, (x, y) in zip(names, layout):
        position = workspace.frame.to_world(np.array([[x, y, workspace.table_z_mm]]))[0]
        bodies[name] = load_novel_object(workspace.client, name, (float(position[0]), float(position[1]), z_m),
                                         yaw=math.radians(30.0))
    return bodies


def novel_objects_figure(seed: int = 0) -> Figure:
    """Fig 2.7: the six novel objects in the workspace, each seen from above at 1:1 scale of its crop."""
    workspace = build_workspace(seed)
    try:
        names = list(NOVEL_OBJECTS)
        _place_objects(workspace, names, APART_MM)
        fig = Figure(figsize=(9.0, 6.0))
        for index, (name, (x, y)) in enumerate(zip(names, APART_MM)):
            z = workspace.table_z_mm
            rgb = _view(workspace, (x - 50.0, y, z + 190.0), (x, y, z), size=(320, 320))
            ax = fig.add_subplot(2, 3, index + 1)
            ax.imshow(rgb)
            ax.set_title(name.replace("_", " "), fontsize=9)
            ax.axis("off")
        return fig
    finally:
        workspace.close()


def workspace_figure(seed: int = 0) -> Figure:
    """Fig 2.4: the calibration set-up, an overview render of the arm, the table with the objects, the
    D435 camera's position and its 360x360 workspace crop (yellow), beside the camera's own frame."""
    workspace = build_workspace(seed)
    try:
        _place_objects(workspace, list(NOVEL_OBJECTS))
        z = workspace.table_z_mm
        eye_mm, target_mm = (1150.0, -1000.0, z + 700.0), (230.0, 0.0, z + 330.0)
        eye, target = workspace.frame.to_world(np.array([eye_mm, target_mm]))
        overview_spec = _ideal(cam.realsense_d435_camera(tuple(eye), tuple(target), (0.0, 0.0, 1.0)), 800, 600)
        overview = cam.render(workspace.client, overview_spec, np.random.default_rng(0)).rgb
        camera_frame = cam.render(workspace.client, workspace.camera.ideal(), np.random.default_rng(0)).rgb
        fig = Figure(figsize=(11.0, 4.4))
        ax = fig.add_subplot(1, 2, 1)
        ax.imshow(overview)
        camera_px = cam.project(overview_spec, np.array([workspace.camera.pose.eye]))[0]
        corners_mm = np.array([[WORKSPACE_X_MM[i], WORKSPACE_Y_MM[j], z] for i, j in ((0, 0), (1, 0), (1, 1), (0, 1))])
        corners_px = cam.project(overview_spec, workspace.frame.to_world(corners_mm))
        for corner in corners_px:
            ax.plot([camera_px[0], corner[0]], [camera_px[1], corner[1]], color="gold", lw=0.8)
        ax.fill(*corners_px.T, facecolor="none", edgecolor="gold", lw=1.5)
        ax.plot(*camera_px, marker="s", color="black", markersize=7)
        ax.annotate("D435 camera", camera_px, camera_px + [12, 12], fontsize=8)
        ax.set_xlim(0, overview.shape[1])
        ax.set_ylim(overview.shape[0], 0)
        ax.set_title("arm, table, objects; camera and its workspace (yellow)", fontsize=9)
        ax.axis("off")
        ax = fig.add_subplot(1, 2, 2)
        ax.imshow(camera_frame)
        u0, v0 = workspace.crop_origin_px
        ax.add_patch(Rectangle(
            (u0, v0), CROP_SIZE_PX, CROP_SIZE_PX, fill=False, edgecolor="gold", lw=1.5))
        ax.set_title(f"the camera's frame and its {CROP_SIZE_PX}x{CROP_SIZE_PX} crop", fontsize=9)
        ax.axis("off")
        return fig
    finally:
        workspace.close()


def side_view_figure(seed: int = 0, name: str = "toothbrush") -> Figure:
    """Fig 1.2 (right): a side camera's view of the arm at the grasp pose above ``name`` (gripper open),
    as in the thesis's photograph of the robot picking up a toothbrush."""
    workspace = build_workspace(seed)
    try:
        x, y = LAYOUT_MM[1]
        z = workspace.table_z_mm
        position = workspace.frame.to_world(np.array([[x, y, z]]))[0]
        load_novel_object(workspace.client, name, (float(position[0]), float(position[1]), 0.0), yaw=math.radians(90.0))
        workspace.arm.gripper_open()
        workspace.arm.jump_to(x, y, z + 20.0, 0.0)
        rgb = _view(workspace, (x + 260.0, y - 300.0, z + 110.0), (x, y, z + 50.0), size=(640, 480))
        fig = Figure(figsize=(5.4, 4.2))
        ax = fig.add_subplot(1, 1, 1)
        ax.imshow(rgb)
        ax.set_title(f"side view: the arm at the grasp above the {name}", fontsize=9)
        ax.axis("off")
        return fig
    finally:
        workspace.close()
