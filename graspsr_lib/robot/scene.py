"""The PyBullet world shared by the rendered dataset, the robot and the calibration (thesis Section 2.3).

One headless (``p.DIRECT``) client per scene, deterministic settings, gravity along -z, metres. The table
top is a box whose upper face lies at ``height``; below it a floor, and optionally a back board, give the
Cornell look (a light board on a table, the floor visible at the image edges). Textures are photographs
shipped with scikit-image (brick, grass, gravel) tinted and blended, or procedural wood grain and noise;
PyBullet loads textures from files, so each is written once as a PNG under ``paths.cache_dir()/textures``
named by the hash of its pixels.
"""
from __future__ import annotations

import hashlib
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np
import pybullet as p
import pybullet_data

from graspsr_lib import paths
from graspsr_lib.common.atomic import atomic_write_bytes

TIME_STEP_S = 1.0 / 240.0
GRAVITY_M_S2 = 9.81
TEXTURE_KINDS: tuple[str, ...] = ("brick", "grass", "gravel", "wood", "noise", "plain")
"""Texture families: scikit-image photographs (brick, grass, gravel), procedural wood grain and blotchy
noise, and plain colour."""
TABLE_THICKNESS_M = 0.02

_CLIENT_SEEDS: dict[int, int] = {}


class SceneError(RuntimeError):
    """A PyBullet call building or stepping the scene failed."""


def connect(seed: int) -> int:
    """A new headless PyBullet client with deterministic settings; returns its client id.

    Gravity -9.81 m/s^2 along z, fixed step 1/240 s, 50 solver iterations, deterministic overlapping pairs,
    ``pybullet_data`` on the search path. ``seed`` is remembered (see :func:`client_seed`) so that errors
    can name it; PyBullet itself draws no random numbers.
    """
    client = p.connect(p.DIRECT)
    if client < 0:
        raise SceneError(f"PyBullet DIRECT connection failed (seed {seed})")
    p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
    p.setGravity(0, 0, -GRAVITY_M_S2, physicsClientId=client)
    p.setPhysicsEngineParameter(
        fixedTimeStep=TIME_STEP_S,
        numSolverIterations=50,
        deterministicOverlappingPairs=1,
        physicsClientId=client,
    )
    _CLIENT_SEEDS[client] = int(seed)
    return client


def client_seed(client: int) -> int:
    """The seed given to :func:`connect` for ``client`` (-1 when unknown)."""
    return _CLIENT_SEEDS.get(client, -1)


def disconnect(client: int) -> None:
    """Close ``client`` (no error when it is already closed)."""
    _CLIENT_SEEDS.pop(client, None)
    if p.isConnected(physicsClientId=client):
        p.disconnect(physicsClientId=client)


def step(client: int, n_steps: int) -> None:
    """Advance the simulation ``n_steps`` fixed steps of :data:`TIME_STEP_S`."""
    for _ in range(n_steps):
        p.stepSimulation(physicsClientId=client)


@lru_cache(maxsize=None)
def _photo(kind: str) -> np.ndarray:
    """A scikit-image texture photograph, float32 ``(512, 512)`` in [0, 1]."""
    from skimage import data

    return getattr(data, kind)().astype(np.float32) / 255.0


def texture_pattern(kind: str, rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """A grey pattern of family ``kind`` (see :data:`TEXTURE_KINDS`), float32 ``(size, size)``, mean 0,
    values within about [-1, 1]: a random crop, rotation and scale of a photograph, or procedural."""
    if kind in ("brick", "grass", "gravel"):
        photo = _photo(kind)
        crop = int(rng.integers(size // 2, photo.shape[0]))
        y, x = (int(rng.integers(0, photo.shape[0] - crop + 1)) for _ in range(2))
        patch = cv2.resize(photo[y : y + crop, x : x + crop], (size, size), interpolation=cv2.INTER_AREA)
        patch = np.rot90(patch, int(rng.integers(4))).copy()
    elif kind == "wood":
        yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
        warp = cv2.GaussianBlur(rng.standard_normal((size, size)).astype(np.float32), (0, 0), size / 16)
        freq = rng.uniform(8, 30)
        patch = np.sin(2 * np.pi * (freq * yy + 40 * warp + 0.3 * xx))
    elif kind == "noise":
        patch = cv2.GaussianBlur(rng.standard_normal((size, size)).astype(np.float32), (0, 0), rng.uniform(2, 12))
    elif kind == "plain":
        return np.zeros((size, size), np.float32)
    else:
        raise ValueError(f"texture kind {kind!r}; expected one of {TEXTURE_KINDS}")
    patch = patch - patch.mean()
    return (patch / (np.abs(patch).max() + 1e-6)).astype(np.float32)


def texture_image(
    kind: str,
    colour: Sequence[float],
    rng: np.random.Generator,
    *,
    contrast: float = 0.3,
    second_colour: Sequence[float] | None = None,
    size: int = 256,
) -> np.ndarray:
    """uint8 ``(size, size, 3)`` texture: ``colour`` (RGB in [0, 1]) modulated by a ``kind`` pattern with
    relative ``contrast``, or blended towards ``second_colour`` by the pattern when given."""
    pattern = texture_pattern(kind, rng, size)[..., None]
    base = np.asarray(colour[:3], dtype=np.float32)
    if second_colour is None:
        image = base * (1.0 + contrast * pattern)
    else:
        weight = np.clip(0.5 + 0.5 * pattern, 0, 1) * contrast
        image = base * (1 - weight) + np.asarray(second_colour[:3], dtype=np.float32) * weight
    return np.clip(np.rint(image * 255), 0, 255).astype(np.uint8)


def load_texture(client: int, image: np.ndarray) -> int:
    """Load a uint8 ``(H, W, 3)`` RGB image as a PyBullet texture; returns its id.

    The PNG is written once to ``paths.cache_dir()/textures/<sha1>.png`` (atomically, so parallel builds may
    share it).
    """
    image = np.ascontiguousarray(image, dtype=np.uint8)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"load_texture: image of shape {image.shape}; expected (H, W, 3) uint8")
    folder = paths.cache_dir() / "textures"
    folder.mkdir(parents=True, exist_ok=True)
    digest = hashlib.sha1(image.tobytes() + str(image.shape).encode()).hexdigest()
    path = folder / f"{digest}.png"
    if not path.is_file():
        _write_png_atomic(path, image)
    texture = p.loadTexture(str(path), physicsClientId=client)
    if texture < 0:
        raise SceneError(f"PyBullet could not load texture {path} (client {client}, seed {client_seed(client)})")
    return texture


def _write_png_atomic(path: Path, image: np.ndarray) -> None:
    ok, encoded = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise SceneError(f"could not encode texture {path} as PNG (image {image.shape}, {image.dtype})")
    atomic_write_bytes(path, encoded.tobytes())


def random_light_colour(rng: np.random.Generator) -> tuple[float, float, float]:
    """A light, slightly tinted table colour (white board, cream, light grey), RGB in [0, 1]."""
    level = rng.uniform(0.78, 0.97)
    tint = rng.normal(0, 0.015, 3)
    return tuple(float(c) for c in np.clip(level + tint, 0, 1))


def add_box(
    client: int,
    half_extents: Sequence[float],
    position: Sequence[float],
    *,
    rgba: Sequence[float] = (1, 1, 1, 1),
    texture: int | None = None,
    mass: float = 0.0,
    collision: bool = True,
    lateral_friction: float = 0.8,
) -> int:
    """A box body (static when ``mass`` is 0); returns its body id."""
    visual = p.createVisualShape(p.GEOM_BOX, halfExtents=list(half_extents), rgbaColor=list(rgba), physicsClientId=client)
    shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=list(half_extents), physicsClientId=client) if collision else -1
    body = p.createMultiBody(mass, shape, visual, basePosition=list(position), physicsClientId=client)
    if body < 0:
        raise SceneError(f"PyBullet could not create a box {tuple(half_extents)} (client {client}, seed {client_seed(client)})")
    if texture is not None:
        p.changeVisualShape(body, -1, textureUniqueId=texture, rgbaColor=[1, 1, 1, 1], physicsClientId=client)
    p.changeDynamics(body, -1, lateralFriction=lateral_friction, physicsClientId=client)
    return body


def add_table(
    client: int,
    *,
    height: float = 0.0,
    size: tuple[float, float] = (0.9, 0.7),
    centre: tuple[float, float] = (0.0, 0.0),
    yaw_deg: float = 0.0,
    colour: Sequence[float] | None = None,
    texture: str | np.ndarray | None = None,
    rng: np.random.Generator | None = None,
    lateral_friction: float = 0.8,
) -> int:
    """The table top: a static box ``size`` (x, y metres) whose upper face is at z = ``height``.

    Args:
        colour: RGB(A) in [0, 1]; default a random light colour (needs ``rng``) or light grey.
        texture: a :data:`TEXTURE_KINDS` name, a uint8 ``(H, W, 3)`` image, or ``None``; with ``rng`` and no
            texture, a random low-contrast texture family is drawn.
        rng: randomises what is not given; without it the table is plain and light grey.

    Returns:
        the body id.
    """
    if min(size) <= 0:
        raise ValueError(f"add_table: size = {size}; expected two positive lengths in metres")
    if colour is None:
        colour = random_light_colour(rng) if rng is not None else (0.88, 0.88, 0.86)
    texture_id = None
    if texture is None and rng is not None:
        texture = str(rng.choice(TEXTURE_KINDS))
    if isinstance(texture, str):
        generator = rng if rng is not None else np.random.default_rng(0)
        contrast = float(generator.uniform(0.01, 0.05)) if texture != "plain" else 0.0
        image = texture_image(texture, colour, generator, contrast=contrast, size=512)
        texture_id = load_texture(client, image)
    elif texture is not None:
        texture_id = load_texture(client, np.asarray(texture))
    rgba = (*tuple(colour)[:3], 1.0)
    body = add_box(
        client,
        (size[0] / 2, size[1] / 2, TABLE_THICKNESS_M / 2),
        (centre[0], centre[1], height - TABLE_THICKNESS_M / 2),
        rgba=rgba,
        texture=texture_id,
        lateral_friction=lateral_friction,
    )
    if yaw_deg:
        orientation = p.getQuaternionFromEuler([0, 0, np.radians(yaw_deg)])
        p.resetBasePositionAndOrientation(
            body, (centre[0], centre[1], height - TABLE_THICKNESS_M / 2), orientation, physicsClientId=client
        )
    return body


def add_floor(
    client: int,
    *,
    height: float = -0.75,
    rng: np.random.Generator | None = None,
    colour: Sequence[float] | None = None,
    texture: str = "gravel",
) -> int:
    """A large textured floor (carpet-like, darker than the table) at z = ``height``; returns its body id."""
    generator = rng if rng is not None else np.random.default_rng(0)
    if colour is None:
        colour = tuple(np.clip(generator.uniform(0.2, 0.5) + generator.normal(0, 0.05, 3), 0, 1))
    kind = str(generator.choice(("gravel", "grass", "noise", "brick"))) if rng is not None else texture
    image = texture_image(kind, colour, generator, contrast=float(generator.uniform(0.2, 0.5)), size=512)
    return add_box(
        client, (2.0, 2.0, 0.01), (0.0, 0.0, height - 0.01), rgba=(*tuple(colour)[:3], 1), texture=load_texture(client, image)
    )


def add_backdrop(
    client: int,
    *,
    distance_m: float,
    width_m: float = 1.2,
    height_m: float = 0.6,
    base_height: float = 0.0,
    yaw_deg: float = 0.0,
    colour: Sequence[float] = (0.93, 0.93, 0.92),
) -> int:
    """A vertical board (Cornell's white wall board) standing ``distance_m`` from the origin towards +y
    rotated by ``yaw_deg`` about z; visual only (no collision); returns its body id."""
    yaw = np.radians(yaw_deg)
    direction = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    centre = direction * distance_m + np.array([0, 0, base_height + height_m / 2])
    body = add_box(client, (width_m / 2, 0.005, height_m / 2), centre, rgba=(*tuple(colour)[:3], 1), collision=False)
    p.resetBasePositionAndOrientation(
        body, centre.tolist(), p.getQuaternionFromEuler([0, 0, yaw]), physicsClientId=client
    )
    return body
