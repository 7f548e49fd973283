"""The Cornell scene and a Kinect-like colour model for the rendered dataset (issue 12, item 2).

What the real subset shows (measured on pcd0100-pcd0148 with plain region means): a white plate filling
most of the frame (mean RGB about 212, 197, 195: warm, red above green and blue), a vertical white board
behind its far edge (about 178, 160, 155, darker: it faces the camera, not the ceiling lights), a brown-grey
carpet around it (about 70, 55, 57, strongly textured: standard deviation about 40 levels) with cardboard
boxes standing on it, soft indoor light.

:func:`build_cornell_scene` builds the plate (the physics table the object rests on), the carpet a few
centimetres below it, the board at the plate's far edge (+y, away from the camera's lean) and one to three
boxes beyond it, with sizes, positions, colours and textures drawn from ``rng``. Textures come from small
banks of grey patterns (:func:`carpet_pattern`, :func:`board_pattern`) tinted by the body colour, so a
dataset writes a few texture files, not one per image.

:class:`KinectColour` is the colour camera: white balance that corrects the light's colour only in part,
exposure and a mild tone curve, blur, signal-dependent and chroma noise; :func:`random_lighting` draws the
light (direction, intensity, colour temperature, shadows).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
import pybullet as p

from graspsr_lib.robot import camera, scene

CARPET_BANK = 6
BOARD_BANK = 4
CARPET_PX = 1024
FLOOR_HALF_M = 1.0


@lru_cache(maxsize=None)
def carpet_pattern(index: int) -> np.ndarray:
    """uint8 ``(CARPET_PX, CARPET_PX, 3)`` grey carpet: fine pile noise over coarse blotches, mean about
    200 (the body colour tints it); bank entry ``index`` (deterministic)."""
    rng = np.random.default_rng([4242, index])
    fine = cv2.GaussianBlur(rng.standard_normal((CARPET_PX, CARPET_PX)).astype(np.float32), (0, 0), 0.8)
    coarse = cv2.GaussianBlur(rng.standard_normal((CARPET_PX, CARPET_PX)).astype(np.float32), (0, 0), 12)
    pattern = fine / (fine.std() + 1e-6) * 0.22 + coarse / (coarse.std() + 1e-6) * 0.08
    grey = np.clip(200 * (1 + pattern), 0, 255).astype(np.uint8)
    return np.repeat(grey[..., None], 3, axis=2)


@lru_cache(maxsize=None)
def board_pattern(index: int, size: int = 256) -> np.ndarray:
    """uint8 ``(size, size, 3)`` near-white board surface with faint smudges; bank entry ``index``."""
    rng = np.random.default_rng([4343, index])
    blotch = cv2.GaussianBlur(rng.standard_normal((size, size)).astype(np.float32), (0, 0), size / 20)
    grey = np.clip(250 * (1 + 0.012 * blotch / (blotch.std() + 1e-6)), 0, 255).astype(np.uint8)
    return np.repeat(grey[..., None], 3, axis=2)


def _tinted_box(client: int, half: tuple[float, float, float], centre: tuple[float, float, float], colour,
                texture: np.ndarray | None, *, yaw_deg: float = 0.0, collision: bool = True) -> int:
    body = scene.add_box(client, half, centre, rgba=(*colour, 1.0), collision=collision)
    if texture is not None:
        p.changeVisualShape(body, -1, textureUniqueId=scene.load_texture(client, texture),
                            rgbaColor=[*colour, 1.0], physicsClientId=client)
    if yaw_deg:
        p.resetBasePositionAndOrientation(body, centre, p.getQuaternionFromEuler([0, 0, math.radians(yaw_deg)]),
                                          physicsClientId=client)
    return body


@dataclass(frozen=True)
class CornellScene:
    """Body ids of one built scene: ``plate`` (the table the object rests on), ``floor``, ``board``, ``boxes``."""

    plate: int
    floor: int
    board: int
    boxes: tuple[int, ...]


def build_cornell_scene(client: int, rng: np.random.Generator) -> CornellScene:
    """Plate (upper face at z = 0), carpet, board and boxes around the origin, where the object is dropped.

    The plate is 1.0-1.3 x 0.85-1.1 m, centred up to 10 cm beside and 2-20 cm nearer the camera than the
    origin (the camera leans back towards -y; in the real subset the plate runs from the left image edge to
    about 85% of the width and from beyond the bottom edge to the board), slightly rotated; the carpet lies
    3-10 cm below it."""
    size = (float(rng.uniform(1.0, 1.3)), float(rng.uniform(0.85, 1.1)))
    centre = (float(rng.uniform(-0.10, 0.10)), float(rng.uniform(-0.2, -0.02)))
    yaw = float(rng.uniform(-4, 4))
    plate_colour = tuple(float(c) for c in np.clip(rng.uniform(0.90, 1.0) + rng.normal(0, 0.012, 3), 0, 1))
    plate = scene.add_table(client, size=size, centre=centre, yaw_deg=yaw, colour=plate_colour,
                            texture=board_pattern(int(rng.integers(BOARD_BANK)), 512))
    p.changeVisualShape(plate, -1, rgbaColor=[*plate_colour, 1.0], physicsClientId=client)
    carpet_colour = np.clip(np.array([0.42, 0.33, 0.32]) * rng.uniform(0.75, 1.25) + rng.normal(0, 0.025, 3), 0, 1)
    floor_z = -float(rng.uniform(0.03, 0.10))
    floor = _tinted_box(client, (FLOOR_HALF_M, FLOOR_HALF_M, 0.01), (0.0, 0.0, floor_z - 0.01),
                        tuple(float(c) for c in carpet_colour), carpet_pattern(int(rng.integers(CARPET_BANK))))
    far = centre[1] + size[1] / 2 + float(rng.uniform(0.0, 0.03))
    board_w, board_h = size[0] * float(rng.uniform(0.7, 1.0)), float(rng.uniform(0.35, 0.7))
    board_x = centre[0] + float(rng.uniform(-0.15, 0.05))
    board_colour = tuple(float(c) for c in np.clip(rng.uniform(0.88, 0.98) + rng.normal(0, 0.01, 3), 0, 1))
    board = _tinted_box(client, (board_w / 2, 0.01, board_h / 2), (board_x, far + 0.01, floor_z + board_h / 2),
                        board_colour, board_pattern(int(rng.integers(BOARD_BANK))), collision=False)
    boxes = []
    for _ in range(int(rng.integers(1, 4))):
        half = tuple(float(v) for v in rng.uniform([0.08, 0.08, 0.06], [0.2, 0.18, 0.2]))
        side = float(rng.choice([-1.0, 1.0]))
        x = board_x + side * (board_w / 2 + float(rng.uniform(-0.1, 0.25)))
        y = far + 0.03 + half[1] + float(rng.uniform(0.0, 0.25))
        cardboard = np.clip(np.array([0.62, 0.47, 0.32]) * rng.uniform(0.8, 1.15) + rng.normal(0, 0.03, 3), 0, 1)
        boxes.append(_tinted_box(client, half, (x, y, floor_z + half[2]), tuple(float(c) for c in cardboard),
                                 carpet_pattern(int(rng.integers(CARPET_BANK)))[::4, ::4].copy(),
                                 yaw_deg=float(rng.uniform(-30, 30)), collision=False))
    return CornellScene(plate, floor, board, tuple(boxes))


def colour_of_temperature(kelvin: float) -> np.ndarray:
    """``(3,)`` RGB of a black body at ``kelvin`` (1000-40000 K), normalised to green 1 (Tanner Helland's
    fit of the CIE 1964 colour matching functions)."""
    if not 1000.0 <= kelvin <= 40000.0:
        raise ValueError(f"colour_of_temperature: kelvin = {kelvin}; expected 1000-40000 K")
    t = kelvin / 100.0
    red = 255.0 if t <= 66 else 329.698727446 * (t - 60) ** -0.1332047592
    green = 99.4708025861 * math.log(t) - 161.1195681661 if t <= 66 else 288.1221695283 * (t - 60) ** -0.0755148492
    blue = 255.0 if t >= 66 else (0.0 if t <= 19 else 138.5177312231 * math.log(t - 10) - 305.0447927307)
    rgb = np.clip(np.array([red, green, blue]), 1.0, 255.0)
    return rgb / rgb[1]


def random_lighting(rng: np.random.Generator) -> tuple[camera.Lighting, np.ndarray]:
    """Indoor light: 10-50 deg from the zenith, from the camera's side (azimuth -90 +- 70 deg: it lights the
    board's face, as the real subset's ceiling lights do), ambient 0.45-0.7, diffuse 0.25-0.5, soft
    shadows 80% of the time, colour temperature 2800-6500 K. Returns the TINY renderer's light and the
    colour of the light the scene receives (RGB, green 1: white ambient plus the tinted diffuse term; what
    the camera's white balance sees)."""
    azimuth, zenith = math.radians(rng.uniform(-160, -20)), math.radians(rng.uniform(10, 50))
    direction = (math.sin(zenith) * math.cos(azimuth), math.sin(zenith) * math.sin(azimuth), math.cos(zenith))
    light_rgb = colour_of_temperature(float(rng.uniform(2800, 6500)))
    colour = light_rgb / light_rgb.max()
    ambient, diffuse = float(rng.uniform(0.45, 0.7)), float(rng.uniform(0.25, 0.5))
    lighting = camera.Lighting(direction=direction, colour=tuple(float(c) for c in colour), ambient=ambient,
                               diffuse=diffuse, specular=float(rng.uniform(0.0, 0.12)), shadow=bool(rng.random() < 0.8))
    # the TINY renderer tints only the diffuse term: the scene's light is white ambient plus tinted diffuse
    effective = (ambient + diffuse * colour) / (ambient + diffuse)
    return lighting, effective / effective[1]


def fixed_lighting() -> tuple[camera.Lighting, np.ndarray]:
    """The light of the ``lighting`` ablation: the middle of :func:`random_lighting`'s ranges (30 deg from
    the zenith at azimuth -90 deg, ambient 0.575, diffuse 0.375, shadows on) in white light."""
    zenith = math.radians(30.0)
    direction = (0.0, -math.sin(zenith), math.cos(zenith))
    lighting = camera.Lighting(direction=direction, colour=(1.0, 1.0, 1.0), ambient=0.575, diffuse=0.375,
                               specular=0.06, shadow=True)
    return lighting, np.ones(3)


@dataclass(frozen=True)
class KinectColour:
    """The Kinect v1 colour camera after the renderer: applied by :meth:`apply` to a uint8 RGB frame.

    Attributes:
        white_balance: the share (0-1) of the light's colour cast the camera removes; the rest stays.
        cast: ``(3,)`` extra per-channel gain (the real subset's warm, red-heavy rendering).
        exposure: global gain before clipping; gamma: tone curve exponent on [0, 1] values.
        blur_sigma_px: Gaussian blur (optics and demosaicking).
        read_noise: Gaussian noise standard deviation, levels; shot_noise: scale of the noise that grows
            with the square root of the signal (levels at full scale); chroma_noise: standard deviation of
            low-frequency per-channel noise, levels.
    """

    white_balance: float = 0.7
    cast: tuple[float, float, float] = (1.06, 1.0, 0.99)
    exposure: float = 1.0
    gamma: float = 1.0
    blur_sigma_px: float = 0.8
    read_noise: float = 1.5
    shot_noise: float = 3.0
    chroma_noise: float = 1.5

    @classmethod
    def random(cls, rng: np.random.Generator) -> KinectColour:
        """Settings drawn around the real subset's look (warm cast, slight blur, visible noise)."""
        return cls(white_balance=float(rng.uniform(0.4, 0.95)),
                   cast=tuple(float(c) for c in (rng.uniform(1.02, 1.09), 1.0, rng.uniform(0.98, 1.04))),
                   exposure=float(rng.uniform(0.9, 1.04)), gamma=float(rng.uniform(0.92, 1.08)),
                   blur_sigma_px=float(rng.uniform(0.5, 1.2)), read_noise=float(rng.uniform(1.0, 3.0)),
                   shot_noise=float(rng.uniform(1.5, 4.0)), chroma_noise=float(rng.uniform(0.5, 2.5)))

    def apply(self, rgb: np.ndarray, light_rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """``(H, W, 3)`` uint8 rendered frame lit by ``light_rgb`` -> the camera's uint8 frame."""
        image = np.asarray(rgb, dtype=np.float32) / 255.0
        residual = np.asarray(light_rgb, dtype=np.float32) ** (-self.white_balance)
        image = image * (residual / residual[1]) * np.asarray(self.cast, dtype=np.float32) * self.exposure
        image = np.clip(image, 0, 1) ** self.gamma
        if self.blur_sigma_px > 0:
            image = cv2.GaussianBlur(image, (0, 0), self.blur_sigma_px)
        image = image * 255.0
        noise = rng.standard_normal(image.shape).astype(np.float32)
        image += noise * np.sqrt(self.read_noise**2 + self.shot_noise**2 * np.clip(image, 0, 255) / 255.0)
        if self.chroma_noise > 0:
            h, w = image.shape[:2]
            low = rng.standard_normal((h // 8 + 1, w // 8 + 1, 3)).astype(np.float32)
            image += self.chroma_noise * cv2.resize(low, (w, h), interpolation=cv2.INTER_LINEAR)
        return np.clip(np.rint(image), 0, 255).astype(np.uint8)
