"""Objects: the dataset pool (pybullet_data meshes scaled to household sizes) and the thesis's six novel
small objects (Section 2.3.2, Fig. 2.7) modelled to real dimensions.

Pool objects
------------
Sources are pybullet_data's 1000 procedural ``random_urdfs/NNN/NNN.obj`` blobs (each a union of convex
pieces) and its other shipped meshes (duck, teddy, mug, lego brick, bunny, toy cylinder and prism, jenga
block, domino, cube, sphere). Each source mesh is simplified once into at most :data:`MAX_HULLS` convex hulls (k-means
of its pieces, so L-, T- and mug-like concavities survive) with planar texture coordinates, written to
``paths.cache_dir()/meshes``; the same hulls are rendered and collided, so what the camera sees is what
the gripper touches. A pool object scales its source mesh per axis to a target size drawn from three
families covering Cornell's household objects (longest side 5-25 cm):

* ``long_thin`` (45%): 10-22 cm long, 1.5-4.5 cm wide (markers, remotes, brushes, tools);
* ``compact`` (35%): 5-12 cm long, 0.5-1 times as wide (mice, cans, tape, toys);
* ``broad`` (20%): 12-25 cm long, 6-18 cm wide (shoes, boxes, bowls), graspable only at thin parts or edges.

Novel objects
-------------
URDFs generated from primitive parts (boxes, cylinders, spheres); dimensions in :data:`NOVEL_OBJECTS`.
The figure of the thesis is not available as text, so the dimensions are those of common retail items,
stated per object. They are never part of the training dataset.
"""
from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import pybullet as p
import pybullet_data
from scipy.cluster.vq import kmeans2
from scipy.spatial import ConvexHull

from graspsr_lib import paths
from graspsr_lib.common.atomic import atomic_write_text
from graspsr_lib.robot import scene

MAX_HULLS = 3
N_RANDOM_URDFS = 1000
SHIPPED_MESHES: dict[str, str] = {
    "duck": "duck_vhacd.obj",
    "teddy": "teddy2_VHACD_CHs.obj",
    "mug": "urdf/mug_col.obj",
    "lego": "lego/lego_vhacd.obj",
    "bunny": "bunny.obj",
    "toy_cylinder": "toys/cylinder.obj",
    "toy_prism": "toys/prism.obj",
    "jenga": "jenga/jenga.obj",
    "domino": "domino/domino.obj",
    "cube": "cube.obj",
    "sphere": "sphere_smooth.obj",
}
"""Name -> path under ``pybullet_data`` of the non-procedural pool sources."""
SIZE_FAMILIES: dict[str, float] = {"long_thin": 0.45, "compact": 0.35, "broad": 0.20}
"""Size family -> share of the pool."""
DENSITY_KG_M3 = 350.0


class ObjectError(ValueError):
    """An object cannot be built or placed."""


@dataclass(frozen=True)
class PoolObject:
    """One dataset object: a source mesh scaled to a household size.

    Attributes:
        object_id: id written to ``z.txt`` (position in the pool).
        name: ``<source>_<family>`` e.g. ``blob037_long_thin``; one token (no spaces).
        source: key of the source mesh (``blobNNN`` or a :data:`SHIPPED_MESHES` name).
        family: size family (see :data:`SIZE_FAMILIES`).
        mesh_scale: ``(3,)`` per-axis scale applied to the hull mesh, metres per mesh unit.
        extents_m: ``(3,)`` axis-aligned size of the scaled object in its mesh frame, metres.
        mass_kg: from :data:`DENSITY_KG_M3` and half the box volume, clipped to 20-600 g.
    """

    object_id: int
    name: str
    source: str
    family: str
    mesh_scale: tuple[float, float, float]
    extents_m: tuple[float, float, float]
    mass_kg: float


def source_mesh_path(source: str) -> Path:
    """The pybullet_data ``.obj`` of a source key (``blobNNN`` or a :data:`SHIPPED_MESHES` name)."""
    root = Path(pybullet_data.getDataPath())
    if source.startswith("blob"):
        index = int(source[4:])
        return root / "random_urdfs" / f"{index:03d}" / f"{index:03d}.obj"
    if source not in SHIPPED_MESHES:
        raise ObjectError(f"unknown object source {source!r}; expected 'blobNNN' or one of {sorted(SHIPPED_MESHES)}")
    return root / SHIPPED_MESHES[source]


def _read_obj_pieces(path: Path) -> list[np.ndarray]:
    """Vertex arrays ``(V_i, 3)`` of the ``o``/``g`` pieces of an OBJ file (one piece when ungrouped)."""
    pieces: list[list[list[float]]] = [[]]
    for line in path.read_text().splitlines():
        if line.startswith(("o ", "g ")) and pieces[-1]:
            pieces.append([])
        elif line.startswith("v "):
            pieces[-1].append([float(v) for v in line.split()[1:4]])
    arrays = [np.asarray(piece) for piece in pieces if len(piece) >= 4]
    if not arrays:
        raise ObjectError(f"{path}: no vertices; expected an OBJ mesh")
    return arrays


def _hull_obj_text(hulls: Sequence[np.ndarray]) -> str:
    """OBJ text of convex hulls as separate ``o`` groups, outward-facing triangles, planar (x, y) UVs, moved
    so that the centre of their bounding box is the origin (PyBullet puts the centre of mass there)."""
    centre = 0.5 * (np.concatenate(hulls).min(axis=0) + np.concatenate(hulls).max(axis=0))
    hulls = [hull - centre for hull in hulls]
    allpts = np.concatenate(hulls)
    low, span = allpts.min(axis=0), max(float(np.ptp(allpts[:, :2], axis=0).max()), 1e-9)
    lines = []
    offset = 1
    for k, points in enumerate(hulls):
        hull = ConvexHull(points)
        verts = points[hull.vertices]
        index = {v: j for j, v in enumerate(hull.vertices)}
        inner = verts.mean(axis=0)
        lines.append(f"o hull{k}")
        lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in verts]
        lines += [f"vt {(x - low[0]) / span:.5f} {(y - low[1]) / span:.5f}" for x, y, _ in verts]
        for tri in hull.simplices:
            a, b, c = (index[t] for t in tri)
            normal = np.cross(verts[b] - verts[a], verts[c] - verts[a])
            if normal @ (verts[a] - inner) < 0:
                b, c = c, b
            lines.append("f " + " ".join(f"{i + offset}/{i + offset}" for i in (a, b, c)))
        offset += len(verts)
    return "\n".join(lines) + "\n"


@lru_cache(maxsize=None)
def hull_mesh(source: str) -> tuple[Path, tuple[float, float, float]]:
    """The simplified mesh of a source (at most :data:`MAX_HULLS` convex hulls, centred on the origin) and its
    unscaled extents. Written once to ``paths.cache_dir()/meshes/<source>-<hash>.obj``.
    """
    path = source_mesh_path(source)
    pieces = _read_obj_pieces(path)
    if len(pieces) > MAX_HULLS:
        centroids = np.stack([piece.mean(axis=0) for piece in pieces])
        _, labels = kmeans2(centroids, MAX_HULLS, seed=0, minit="++")
        groups = [np.concatenate([pieces[i] for i in np.flatnonzero(labels == k)]) for k in range(MAX_HULLS)]
        pieces = [g for g in groups if len(g) >= 4]
    pieces = [piece for piece in pieces if np.linalg.matrix_rank(piece - piece.mean(axis=0)) == 3]
    text = _hull_obj_text(pieces)
    folder = paths.cache_dir() / "meshes"
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / f"{source}-{hashlib.sha1(text.encode()).hexdigest()[:10]}.obj"
    if not out.is_file():
        atomic_write_text(out, text)
    extents = np.ptp(np.concatenate(pieces), axis=0)
    return out, tuple(float(e) for e in extents)


def _target_extents(family: str, rng: np.random.Generator) -> np.ndarray:
    """Sorted (small, middle, large) target sizes in metres for a size family."""
    if family == "long_thin":
        length = rng.uniform(0.10, 0.22)
        width = rng.uniform(0.015, 0.045)
        height = rng.uniform(0.010, min(0.040, width * 1.5))
    elif family == "compact":
        length = rng.uniform(0.05, 0.12)
        width = length * rng.uniform(0.5, 1.0)
        height = rng.uniform(0.02, min(0.07, width))
    elif family == "broad":
        length = rng.uniform(0.12, 0.25)
        width = min(length, rng.uniform(0.06, 0.18))
        height = rng.uniform(0.015, 0.06)
    else:
        raise ObjectError(f"size family {family!r}; expected one of {sorted(SIZE_FAMILIES)}")
    return np.sort([height, width, length])


def make_pool_object(object_id: int, source: str, family: str, rng: np.random.Generator) -> PoolObject:
    """A pool object from a source mesh: per-axis scale so its sorted extents match a family's sizes."""
    _, raw = hull_mesh(source)
    raw_arr = np.asarray(raw)
    order = np.argsort(raw_arr)
    target = np.empty(3)
    target[order] = _target_extents(family, rng)
    scale = target / np.maximum(raw_arr, 1e-9)
    mass = float(np.clip(DENSITY_KG_M3 * 0.5 * np.prod(target), 0.02, 0.6))
    return PoolObject(
        object_id=object_id,
        name=f"{source}_{family}",
        source=source,
        family=family,
        mesh_scale=tuple(float(s) for s in scale),
        extents_m=tuple(float(t) for t in target),
        mass_kg=mass,
    )


def dataset_pool(n_objects: int, seed: int, *, shipped_share: float = 0.1) -> list[PoolObject]:
    """``n_objects`` pool objects: distinct sources (``shipped_share`` of them non-procedural meshes when
    available), size families drawn with :data:`SIZE_FAMILIES`; deterministic in ``seed``."""
    if n_objects < 1:
        raise ValueError(f"dataset_pool: n_objects = {n_objects}; expected >= 1")
    rng = np.random.default_rng([seed, 7001])
    n_shipped = min(len(SHIPPED_MESHES), int(round(shipped_share * n_objects)))
    n_blobs = n_objects - n_shipped
    if n_blobs > N_RANDOM_URDFS:
        raise ValueError(f"dataset_pool: n_objects = {n_objects}; at most {N_RANDOM_URDFS + len(SHIPPED_MESHES)}")
    blobs = [f"blob{i:03d}" for i in rng.choice(N_RANDOM_URDFS, n_blobs, replace=False)]
    shipped = list(rng.choice(sorted(SHIPPED_MESHES), n_shipped, replace=False))
    sources = blobs + shipped
    rng.shuffle(sources)
    families = rng.choice(list(SIZE_FAMILIES), n_objects, p=list(SIZE_FAMILIES.values()))
    return [make_pool_object(i, str(s), str(f), rng) for i, (s, f) in enumerate(zip(sources, families))]


def random_object_colour(rng: np.random.Generator) -> tuple[float, float, float]:
    """An object colour: saturated, dark or pale, as household objects are (RGB in [0, 1])."""
    hue = rng.uniform(0, 1)
    kind = rng.choice(["saturated", "dark", "pale"], p=[0.5, 0.3, 0.2])
    sat, val = {"saturated": (0.8, 0.85), "dark": (0.4, 0.2), "pale": (0.25, 0.8)}[str(kind)]
    sat, val = np.clip(sat + rng.normal(0, 0.1), 0, 1), np.clip(val + rng.normal(0, 0.08), 0.05, 1)
    k = (np.array([5, 3, 1]) + hue * 6) % 6
    rgb = val - val * sat * np.clip(np.minimum(k, 4 - k), 0, 1)
    return tuple(float(c) for c in rgb)


def load_pool_object(
    client: int,
    obj: PoolObject,
    position: Sequence[float],
    orientation: Sequence[float] = (0, 0, 0, 1),
    *,
    rng: np.random.Generator | None = None,
    lateral_friction: float = 0.9,
) -> int:
    """Create a pool object in ``client``; with ``rng`` its colour and texture are randomised.

    Returns:
        the body id.

    Raises:
        ObjectError: PyBullet could not create the shapes (names the object).
    """
    mesh, _ = hull_mesh(obj.source)
    scale = list(obj.mesh_scale)
    colour = random_object_colour(rng) if rng is not None else (0.5, 0.5, 0.55)
    visual = p.createVisualShape(
        p.GEOM_MESH, fileName=str(mesh), meshScale=scale, rgbaColor=[*colour, 1], physicsClientId=client
    )
    collision = p.createCollisionShape(p.GEOM_MESH, fileName=str(mesh), meshScale=scale, physicsClientId=client)
    if visual < 0 or collision < 0:
        raise ObjectError(f"object {obj.name} (id {obj.object_id}): PyBullet could not load {mesh}")
    body = p.createMultiBody(
        obj.mass_kg, collision, visual, basePosition=list(position), baseOrientation=list(orientation),
        physicsClientId=client,
    )
    _finish_body(client, body, lateral_friction)
    if rng is not None and rng.random() < 0.5:
        kind = str(rng.choice(("brick", "grass", "gravel", "wood", "noise")))
        second = random_object_colour(rng) if rng.random() < 0.5 else None
        image = scene.texture_image(kind, colour, rng, contrast=float(rng.uniform(0.2, 0.7)), second_colour=second)
        p.changeVisualShape(
            body, -1, textureUniqueId=scene.load_texture(client, image), rgbaColor=[1, 1, 1, 1], physicsClientId=client
        )
    return body


def _finish_body(client: int, body: int, lateral_friction: float) -> None:
    p.changeDynamics(
        body, -1, lateralFriction=lateral_friction, spinningFriction=0.002, rollingFriction=0.003,
        restitution=0.0, linearDamping=0.05, angularDamping=0.05, physicsClientId=client,
    )


def random_orientation(rng: np.random.Generator) -> tuple[float, float, float, float]:
    """A uniformly random unit quaternion ``(x, y, z, w)``."""
    q = rng.standard_normal(4)
    return tuple(float(v) for v in q / np.linalg.norm(q))


def drop_to_rest(
    client: int,
    body: int,
    rng: np.random.Generator,
    *,
    xy: Sequence[float] = (0.0, 0.0),
    table_height: float = 0.0,
    orientation: Sequence[float] | None = None,
    max_steps: int = 480,
) -> tuple[np.ndarray, np.ndarray]:
    """Drop ``body`` from a random orientation just above ``xy`` and let it settle on the table.

    Returns:
        position ``(3,)`` and orientation quaternion ``(4,)`` at rest.
    """
    quat = orientation if orientation is not None else random_orientation(rng)
    p.resetBasePositionAndOrientation(body, [xy[0], xy[1], 1.0], list(quat), physicsClientId=client)
    low, _ = p.getAABB(body, physicsClientId=client)
    p.resetBasePositionAndOrientation(
        body, [xy[0], xy[1], 1.0 - (low[2] - table_height) + 0.003], list(quat), physicsClientId=client
    )
    p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=client)
    for step in range(max_steps):
        p.stepSimulation(physicsClientId=client)
        if step > 60 and step % 20 == 0:
            lin, ang = p.getBaseVelocity(body, physicsClientId=client)
            if np.linalg.norm(lin) < 2e-3 and np.linalg.norm(ang) < 2e-2:
                break
    p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=client)
    pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=client)
    return np.asarray(pos), np.asarray(orn)


# ---------------------------------------------------------------- the six novel objects (Fig. 2.7)


@dataclass(frozen=True)
class Part:
    """A primitive of a novel object: ``shape`` box (``size`` = full x, y, z), cylinder (``size`` = radius,
    length along local z) or sphere (``size`` = radius); pose ``xyz`` (m) and ``rpy`` (rad) in the object
    frame; ``rgba`` colour."""

    shape: str
    size: tuple[float, ...]
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rgba: tuple[float, float, float, float] = (0.8, 0.8, 0.8, 1.0)


@dataclass(frozen=True)
class NovelObject:
    """A novel test object: parts, total mass, friction, and where its dimensions come from."""

    name: str
    parts: tuple[Part, ...]
    mass_kg: float
    lateral_friction: float
    dimensions: str


def _toothbrush() -> NovelObject:
    handle = (0.15, 0.30, 0.85, 1.0)
    parts = (
        Part("box", (0.120, 0.014, 0.012), (-0.030, 0, 0.006), rgba=handle),
        Part("box", (0.035, 0.007, 0.007), (0.0475, 0, 0.0045), rgba=handle),
        Part("box", (0.028, 0.012, 0.006), (0.079, 0, 0.004), rgba=handle),
        Part("box", (0.024, 0.010, 0.011), (0.079, 0, 0.0125), rgba=(0.95, 0.95, 0.97, 1.0)),
    )
    return NovelObject("toothbrush", parts, 0.018, 0.6, "185 mm long; handle 14 x 12 mm; head 28 x 12 mm with 11 mm bristles")


def _candy() -> NovelObject:
    parts = (
        Part("sphere", (0.0135,), (0.0, 0, 0.0135), rgba=(0.9, 0.15, 0.2, 1.0)),
        Part("cylinder", (0.0022, 0.090), (0.058, 0, 0.0035), (0, math.pi / 2, 0), rgba=(0.97, 0.97, 0.95, 1.0)),
    )
    return NovelObject("candy", parts, 0.014, 0.5, "lollipop: 27 mm ball on a 90 mm x 4.4 mm paper stick")


def _earphone_cap() -> NovelObject:
    parts = (
        Part("cylinder", (0.016, 0.014), (0, 0, 0.007), rgba=(0.95, 0.95, 0.95, 1.0)),
        Part("cylinder", (0.012, 0.004), (0, 0, 0.016), rgba=(0.85, 0.85, 0.88, 1.0)),
    )
    return NovelObject("earphone_cap", parts, 0.006, 0.7, "round earphone-case cap: 32 mm across, 18 mm tall")


def _cable() -> NovelObject:
    colour = (0.08, 0.08, 0.08, 1.0)
    radius = 0.002
    arc = [(-0.09 + 0.03 * i, 0.025 * math.sin(i * 0.9)) for i in range(7)]
    parts = []
    for (x0, y0), (x1, y1) in zip(arc[:-1], arc[1:]):
        length = math.hypot(x1 - x0, y1 - y0)
        yaw = math.atan2(y1 - y0, x1 - x0)
        parts.append(Part("cylinder", (radius, length + 0.002), ((x0 + x1) / 2, (y0 + y1) / 2, radius),
                          (0, math.pi / 2, yaw), rgba=colour))
    x_end, y_end = arc[-1]
    parts.append(Part("box", (0.040, 0.012, 0.007), (x_end + 0.02, y_end, 0.0035), rgba=(0.6, 0.6, 0.62, 1.0)))
    return NovelObject("cable", tuple(parts), 0.02, 0.8, "USB cable: 4 mm thick, 180 mm lying in an S, 40 x 12 x 7 mm plug")


def _styrofoam_bowl() -> NovelObject:
    colour = (0.97, 0.97, 0.95, 1.0)
    n_staves, top_r, bottom_r, height, wall = 16, 0.058, 0.035, 0.055, 0.003
    slant = math.atan2(top_r - bottom_r, height)
    stave_len = math.hypot(top_r - bottom_r, height)
    mid_r = (top_r + bottom_r) / 2
    parts = [Part("cylinder", (bottom_r, wall), (0, 0, wall / 2), rgba=colour)]
    for k in range(n_staves):
        phi = 2 * math.pi * k / n_staves
        width = 2 * math.pi * top_r / n_staves * 1.05
        parts.append(Part("box", (wall, width, stave_len),
                          (mid_r * math.cos(phi), mid_r * math.sin(phi), height / 2),
                          (0.0, slant, phi), rgba=colour))
    return NovelObject("styrofoam_bowl", tuple(parts), 0.008, 0.7,
                       "12 oz bowl: 116 mm top, 70 mm base, 55 mm tall, 3 mm wall")


def _l_wrench() -> NovelObject:
    steel = (0.55, 0.56, 0.6, 1.0)
    r = 0.003
    parts = (
        Part("cylinder", (r, 0.120), (0.060, 0, r), (0, math.pi / 2, 0), rgba=steel),
        Part("cylinder", (r, 0.040), (r, 0.020 - r, r), (math.pi / 2, 0, 0), rgba=steel),
    )
    return NovelObject("L-wrench", parts, 0.035, 0.5, "6 mm hex key: 120 mm long arm, 40 mm short arm")


NOVEL_OBJECTS: dict[str, NovelObject] = {
    obj.name: obj for obj in (_toothbrush(), _candy(), _earphone_cap(), _cable(), _styrofoam_bowl(), _l_wrench())
}
"""The thesis's six novel objects (Table 2.2 order): toothbrush, candy, earphone cap, cable, styrofoam bowl,
L-wrench."""


def _geometry_xml(part: Part) -> str:
    if part.shape == "box":
        return f'<box size="{part.size[0]:.5f} {part.size[1]:.5f} {part.size[2]:.5f}"/>'
    if part.shape == "cylinder":
        return f'<cylinder radius="{part.size[0]:.5f}" length="{part.size[1]:.5f}"/>'
    if part.shape == "sphere":
        return f'<sphere radius="{part.size[0]:.5f}"/>'
    raise ObjectError(f"part shape {part.shape!r}; expected box, cylinder or sphere")


def novel_object_urdf_text(obj: NovelObject) -> str:
    """URDF of a novel object: one rigid link holding every part as a visual and a collision element."""
    elements = []
    for k, part in enumerate(obj.parts):
        origin = (
            f'<origin xyz="{part.xyz[0]:.5f} {part.xyz[1]:.5f} {part.xyz[2]:.5f}" '
            f'rpy="{part.rpy[0]:.5f} {part.rpy[1]:.5f} {part.rpy[2]:.5f}"/>'
        )
        colour = " ".join(f"{c:.3f}" for c in part.rgba)
        elements.append(
            f'    <visual>{origin}<geometry>{_geometry_xml(part)}</geometry>'
            f'<material name="m{k}"><color rgba="{colour}"/></material></visual>\n'
            f'    <collision>{origin}<geometry>{_geometry_xml(part)}</geometry></collision>'
        )
    body = "\n".join(elements)
    return (
        f'<?xml version="1.0"?>\n<!-- generated by graspsr_lib.robot.objects: {obj.dimensions} -->\n'
        f'<robot name="{obj.name}">\n  <link name="base">\n'
        f'    <contact><lateral_friction value="{obj.lateral_friction}"/></contact>\n'
        f'    <inertial><origin xyz="0 0 0"/><mass value="{obj.mass_kg}"/>'
        f'<inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>\n'
        f"{body}\n  </link>\n</robot>\n"
    )


def novel_object_urdf(name: str) -> Path:
    """Path of the generated URDF of a novel object (written to ``paths.cache_dir()/urdf`` once)."""
    if name not in NOVEL_OBJECTS:
        raise ObjectError(f"novel object {name!r}; expected one of {list(NOVEL_OBJECTS)}")
    text = novel_object_urdf_text(NOVEL_OBJECTS[name])
    folder = paths.cache_dir() / "urdf"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}-{hashlib.sha1(text.encode()).hexdigest()[:10]}.urdf"
    if not path.is_file():
        atomic_write_text(path, text)
    return path


def load_novel_object(
    client: int,
    name: str,
    position: Sequence[float],
    yaw: float = 0.0,
    *,
    rng: np.random.Generator | None = None,
) -> int:
    """Create novel object ``name`` lying on its base at ``position`` (x, y, z of its lowest point), rotated
    ``yaw`` rad about z; with ``rng`` its main colour is randomised. Returns the body id."""
    path = novel_object_urdf(name)
    orientation = p.getQuaternionFromEuler([0, 0, yaw])
    body = p.loadURDF(str(path), list(position), orientation, physicsClientId=client)
    if body < 0:
        raise ObjectError(f"novel object {name}: PyBullet could not load {path}")
    obj = NOVEL_OBJECTS[name]
    _finish_body(client, body, obj.lateral_friction)
    if rng is not None:
        p.changeVisualShape(body, -1, rgbaColor=[*random_object_colour(rng), 1], physicsClientId=client)
    return body
