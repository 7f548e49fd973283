"""A side camera for showing a grasp trial (Fig 2.9's strip, Fig 1.2 right): the approach, the closed
gripper, the lift and the hold seen from beside the grasp, where the top-down robot camera cannot show
height. It is never shown to a method and plays no part in any outcome.

The camera stands :data:`SIDE_DISTANCE_MM` from the grasp point towards robot +y (the arm reaches in from
the robot origin, so it is seen from its side), :data:`SIDE_HEIGHT_MM` above the table, and looks at a
point :data:`LOOK_HEIGHT_MM` above the table over the grasp: the lift of 50 mm and the 3 s hold are in
view. Ideal optics (no noise): 320x240 pixels, 60 degrees horizontal field of view.
"""
from __future__ import annotations

import numpy as np

from graspsr_lib.robot import camera as cam
from graspsr_lib.robot.workspace import RobotWorkspace

SIDE_DISTANCE_MM = 320.0
SIDE_HEIGHT_MM = 90.0
LOOK_HEIGHT_MM = 35.0
SIDE_SIZE_PX: tuple[int, int] = (320, 240)


def side_camera(workspace: RobotWorkspace, grasp_xy_mm: tuple[float, float]) -> cam.CameraSpec:
    """The side camera of ``workspace`` aimed at the grasp at robot ``grasp_xy_mm`` (see the module docstring)."""
    x, y = (float(v) for v in grasp_xy_mm)
    table = workspace.table_z_mm
    eye, target = workspace.frame.to_world(np.array([[x, y + SIDE_DISTANCE_MM, table + SIDE_HEIGHT_MM],
                                                     [x, y, table + LOOK_HEIGHT_MM]]))
    width, height = SIDE_SIZE_PX
    intrinsics = cam.CameraIntrinsics.from_fov(width, height, 60.0, 2 * np.degrees(np.arctan(
        np.tan(np.radians(30.0)) * height / width)))
    return cam.CameraSpec(name="side", intrinsics=intrinsics,
                          pose=cam.CameraPose(tuple(map(float, eye)), tuple(map(float, target)), (0.0, 0.0, 1.0)),
                          near=0.02, far=3.0, depth_noise=cam.DepthNoise.perfect(), image_noise=cam.ImageNoise.none())


def capture_side(workspace: RobotWorkspace, grasp_xy_mm: tuple[float, float]) -> np.ndarray:
    """uint8 ``(240, 320, 3)``: the side camera's view now (rendered without touching the robot camera's noise)."""
    return cam.render(workspace.client, side_camera(workspace, grasp_xy_mm), np.random.default_rng(0)).rgb
