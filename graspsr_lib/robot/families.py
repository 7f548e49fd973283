"""Object families with Cornell's shape vocabulary: the pool of the rendered dataset (issue 12, item 1).

Each family builds an object from convex parts (:mod:`graspsr_lib.robot.part_meshes`) with random
dimensions: a box with printed faces, a bottle (body, shoulder, neck, cap), a mug (wall, bottom, handle), a
cup (tapered wall), a can, a tool (a handle and one of several heads: screwdriver, hammer, brush, spatula,
pliers, open-end wrench), a tape roll, a pair of glasses (rims, lenses, bridge, folded temples), a cable
(a chain of segments with a plug), a shoe (sole, upper, toe), fruit (apple, lemon, banana, pear), a bowl,
a remote (body, button panel) and a pen or marker (body, cap, clip). Hollow shapes are rings of staves,
so a mug or a bowl can be grasped at its rim.

Sizes: the builders draw household dimensions; every object is then scaled as a whole by a factor
uniform in :data:`SIZE_SCALE`, chosen so that the pool's longest and middle extents match the real subset's
object lengths and widths (:data:`graspsr_lib.robot.cornell_sizes.CORNELL_SUBSET_SIZES_M`, less the about
10% by which those masks exceed the objects; checked by ``tests/robot/test_families.py``): the 13 objects
of the subset (shoes, boxes, a remote) are larger than household averages. Colours, materials and prints are drawn per view (:func:`printed_textures.object_atlas`).

The six novel objects of the robot trials stay out: :func:`novel_conflict` rejects an object of a family
a novel object belongs to (:data:`NOVEL_OBJECT_FAMILIES`) whose three sorted extents all lie within
+-:data:`NOVEL_MARGIN` of the novel object's, and the pool draws such an object again.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from functools import lru_cache

import numpy as np
import pybullet as p

from graspsr_lib.robot import objects, scene
from graspsr_lib.robot.part_meshes import MeshPart, part_mesh, parts_extents
from graspsr_lib.robot.printed_textures import object_atlas

Builder = Callable[[np.random.Generator], tuple[str, list[MeshPart]]]
NOVEL_MARGIN = 0.20
SIZE_SCALE: tuple[float, float] = (0.95, 1.3)
"""Range of the whole-object scale factor (see the module docstring)."""
MAX_DRAWS = 50


@dataclass(frozen=True)
class FamilyObject:
    """One dataset object of a family.

    Attributes:
        object_id: id written to ``z.txt``; name: ``<family>_<kind>_<id>`` (one token).
        family: key of :data:`FAMILIES`; kind: the family's variant (e.g. ``hammer`` for a tool).
        parts: the convex parts in the object frame.
        extents_m: ``(3,)`` axis-aligned size in the object frame, metres.
        mass_kg: from the parts' volume and the family's density, clipped to 15-600 g.
    """

    object_id: int
    name: str
    family: str
    kind: str
    parts: tuple[MeshPart, ...]
    extents_m: tuple[float, float, float]
    mass_kg: float

    @classmethod
    def from_record(cls, record: dict) -> FamilyObject:
        """The object of an ``asdict`` record (``scenes.jsonl``)."""
        parts = tuple(MeshPart(**{k: tuple(v) if isinstance(v, list) else v for k, v in part.items()})
                      for part in record["parts"])
        return cls(record["object_id"], record["name"], record["family"], record["kind"], parts,
                   tuple(record["extents_m"]), record["mass_kg"])


# ---------------------------------------------------------------- part helpers


def _cylinder(radius: float, length: float, xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0), slot: int = 0,
              top_radius: float | None = None) -> MeshPart:
    """A cylinder (frustum when ``top_radius`` is given) along the local z axis."""
    return MeshPart("frustum", (radius, radius if top_radius is None else top_radius, length), tuple(xyz), tuple(rpy), slot)


def _along_x(radius: float, length: float, x: float, slot: int, top_radius: float | None = None, z: float = 0.0) -> MeshPart:
    """A cylinder lying along x centred at ``(x, 0, z)``."""
    return _cylinder(radius, length, (x, 0.0, z), (0.0, math.pi / 2, 0.0), slot, top_radius)


def _segment(a: Sequence[float], b: Sequence[float], radius: float, slot: int) -> MeshPart:
    """A cylinder from point ``a`` to point ``b`` (object frame, metres)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    length = float(np.linalg.norm(d))
    pitch = math.atan2(math.hypot(d[0], d[1]), d[2])
    yaw = math.atan2(d[1], d[0])
    return _cylinder(radius, length, tuple((a + b) / 2), (0.0, pitch, yaw), slot)


def _staves(r_bottom: float, r_top: float, height: float, wall: float, n: int, slot: int, z0: float = 0.0) -> list[MeshPart]:
    """A thin wall of revolution: ``n`` boxes around z, leaning out from ``r_bottom`` to ``r_top``, each
    showing one strip of its slot's tile (so a print wraps around)."""
    slant = math.atan2(r_top - r_bottom, height)
    length = math.hypot(r_top - r_bottom, height)
    mid = (r_top + r_bottom) / 2
    width = 2 * math.pi * max(r_top, r_bottom) / n * 1.08
    return [MeshPart("box", (wall, width, length), (mid * math.cos(phi), mid * math.sin(phi), z0 + height / 2),
                     (0.0, slant, phi), slot, (k / n, (k + 1) / n, 0.0, 1.0))
            for k, phi in enumerate(2 * math.pi * np.arange(n) / n)]


def _ring(r_outer: float, r_inner: float, height: float, n: int, slot: int) -> list[MeshPart]:
    """A thick ring (tape roll): ``n`` radial blocks between ``r_inner`` and ``r_outer``."""
    mid, thick = (r_outer + r_inner) / 2, r_outer - r_inner
    width = 2 * math.pi * r_outer / n * 1.05
    return [MeshPart("box", (thick, width, height), (mid * math.cos(phi), mid * math.sin(phi), height / 2),
                     (0.0, 0.0, phi), slot, (k / n, (k + 1) / n, 0.0, 1.0))
            for k, phi in enumerate(2 * math.pi * np.arange(n) / n)]


# ---------------------------------------------------------------- families


def _box(rng):
    length = rng.uniform(0.10, 0.30)
    width = min(length * rng.uniform(0.35, 0.8), 0.16)
    height = min(rng.uniform(0.025, 0.10), width)
    return "carton", [MeshPart("box", (length, width, height), slot=3)]


def _bottle(rng):
    r, body = rng.uniform(0.024, 0.042), rng.uniform(0.12, 0.22)
    neck_r, neck = rng.uniform(0.011, 0.016), rng.uniform(0.015, 0.04)
    shoulder = r * rng.uniform(0.8, 1.6)
    cap = rng.uniform(0.012, 0.025)
    x = body / 2
    return "bottle", [_along_x(r, body, 0.0, 3),
                      _along_x(r, shoulder, x + shoulder / 2, 0, top_radius=neck_r),
                      _along_x(neck_r, neck, x + shoulder + neck / 2, 0),
                      _along_x(neck_r * 1.15, cap, x + shoulder + neck + cap / 2, 1)]


def _mug(rng):
    r, h, wall = rng.uniform(0.035, 0.048), rng.uniform(0.08, 0.11), 0.005
    grip = rng.uniform(0.025, 0.035)
    hz = h * rng.uniform(0.3, 0.4)
    handle = [MeshPart("box", (0.010, 0.010, 2 * hz), (r + grip, 0, h / 2), slot=1),
              MeshPart("box", (grip, 0.010, 0.010), (r + grip / 2, 0, h / 2 + hz), slot=1),
              MeshPart("box", (grip, 0.010, 0.010), (r + grip / 2, 0, h / 2 - hz), slot=1)]
    return "mug", [_cylinder(r, wall, (0, 0, wall / 2), slot=0), *_staves(r, r, h, wall, 14, 3), *handle]


def _cup(rng):
    r_top, h, wall = rng.uniform(0.035, 0.05), rng.uniform(0.07, 0.12), 0.004
    r_bottom = r_top * rng.uniform(0.65, 0.85)
    return "cup", [_cylinder(r_bottom, wall, (0, 0, wall / 2), slot=0), *_staves(r_bottom, r_top, h, wall, 14, 3)]


def _can(rng):
    r, h = rng.uniform(0.026, 0.034), rng.uniform(0.09, 0.16)
    return "can", [_cylinder(r, h, (0, 0, 0), slot=3), _cylinder(r * 0.92, 0.004, (0, 0, h / 2 + 0.002), slot=2)]


def _tool(rng):
    kind = str(rng.choice(("screwdriver", "hammer", "brush", "spatula", "pliers", "wrench")))
    if kind == "pliers":
        arm, jaw, spread = rng.uniform(0.09, 0.13), rng.uniform(0.035, 0.055), math.radians(rng.uniform(8, 16))
        r = rng.uniform(0.004, 0.007)
        ends = [(-arm * math.cos(spread), s * arm * math.sin(spread), 0.0) for s in (-1, 1)]
        return kind, [_segment((0, 0, 0), ends[0], r * 1.3, 0), _segment((0, 0, 0), ends[1], r * 1.3, 0),
                      _segment((0, 0, 0), (jaw, -0.004, 0), r, 2), _segment((0, 0, 0), (jaw, 0.004, 0), r, 2),
                      _cylinder(r * 2.2, 2.2 * r, slot=2)]
    if kind == "wrench":
        length, w, t = rng.uniform(0.12, 0.22), rng.uniform(0.012, 0.02), rng.uniform(0.004, 0.007)
        head = w * rng.uniform(2.0, 2.8)
        return kind, [MeshPart("box", (length, w, t), slot=2),
                      MeshPart("box", (head * 0.5, head, t), (length / 2 + head * 0.2, 0, 0), slot=2)]
    r, handle = rng.uniform(0.008, 0.016), rng.uniform(0.08, 0.14)
    parts = [_along_x(r, handle, 0.0, 0)]
    end = handle / 2
    if kind == "screwdriver":
        shaft_r, shaft = rng.uniform(0.002, 0.004), rng.uniform(0.05, 0.12)
        parts += [_along_x(r * 0.8, 0.012, end + 0.006, 1, top_radius=shaft_r * 1.5),
                  _along_x(shaft_r, shaft, end + 0.012 + shaft / 2, 2)]
    elif kind == "hammer":
        shaft = rng.uniform(0.10, 0.18)
        head = (rng.uniform(0.022, 0.03), rng.uniform(0.08, 0.12), rng.uniform(0.022, 0.03))
        parts = [_along_x(r, handle + shaft, 0.0, 0), MeshPart("box", head, (end + shaft / 2, 0, 0), slot=2)]
    elif kind == "brush":
        head = (rng.uniform(0.04, 0.08), rng.uniform(0.02, 0.045), rng.uniform(0.008, 0.014))
        bristle = rng.uniform(0.012, 0.025)
        parts += [MeshPart("box", head, (end + head[0] / 2, 0, 0), slot=1),
                  MeshPart("box", (head[0] * 0.9, head[1] * 0.85, bristle), (end + head[0] / 2, 0, head[2] / 2 + bristle / 2), slot=2)]
    else:
        neck, blade = rng.uniform(0.03, 0.06), (rng.uniform(0.06, 0.09), rng.uniform(0.045, 0.075), 0.003)
        parts += [MeshPart("box", (neck, 0.012, 0.004), (end + neck / 2, 0, 0), slot=2),
                  MeshPart("box", blade, (end + neck + blade[0] / 2, 0, 0), slot=1)]
    return kind, parts


def _tape(rng):
    r_outer, h = rng.uniform(0.03, 0.06), rng.uniform(0.015, 0.05)
    return "tape", _ring(r_outer, r_outer * rng.uniform(0.55, 0.75), h, 14, 3)


def _glasses(rng):
    lens, rim = rng.uniform(0.02, 0.028), rng.uniform(0.0015, 0.0025)
    gap = rng.uniform(0.012, 0.02)
    temple = rng.uniform(0.12, 0.15)
    parts = []
    for side in (-1, 1):
        cx = side * (gap / 2 + lens)
        ring = [(cx + lens * math.cos(a), 0.85 * lens * math.sin(a), 0.0) for a in np.linspace(0, 2 * math.pi, 11)]
        parts += [_segment(a, b, rim, 0) for a, b in zip(ring[:-1], ring[1:])]
        parts.append(MeshPart("ellipsoid", (lens * 0.95, 0.8 * lens, 0.0015), (cx, 0, 0), slot=1))
        x_end = side * (gap / 2 + 2 * lens)
        parts.append(_segment((x_end, 0, 0.004), (x_end - side * temple * 0.9, 0.004, 0.006), rim, 2))
    parts.append(_segment((-gap / 2, 0.3 * lens, 0), (gap / 2, 0.3 * lens, 0), rim, 0))
    return "glasses", parts


def _cable(rng):
    n, total, r = int(rng.integers(10, 19)), rng.uniform(0.25, 0.6), rng.uniform(0.0025, 0.005)
    step, heading, turn = total / n, rng.uniform(0, 2 * math.pi), rng.uniform(-0.5, 0.5)
    points = [np.zeros(3)]
    for _ in range(n):
        turn = 0.7 * turn + rng.normal(0, 0.35)
        heading += turn
        points.append(points[-1] + step * np.array([math.cos(heading), math.sin(heading), 0.0]))
    parts = [_segment(a, b, r, 0) for a, b in zip(points[:-1], points[1:])]
    direction = (points[-1] - points[-2]) / np.linalg.norm(points[-1] - points[-2])
    plug = rng.uniform(0.025, 0.045)
    parts.append(_segment(points[-1], points[-1] + plug * direction, r * 2.2, 2))
    return "cable", parts


def _shoe(rng):
    length, width = rng.uniform(0.22, 0.29), rng.uniform(0.08, 0.10)
    upper = rng.uniform(0.05, 0.08)
    return "shoe", [MeshPart("box", (length, width, 0.02), (0, 0, 0.01), slot=1),
                    MeshPart("ellipsoid", (0.32 * length, 0.46 * width, upper), (-0.15 * length, 0, 0.02), slot=0),
                    MeshPart("ellipsoid", (0.25 * length, 0.44 * width, 0.035), (0.22 * length, 0, 0.015), slot=0)]


def _fruit(rng):
    kind = str(rng.choice(("apple", "lemon", "banana", "pear")))
    if kind == "banana":
        radius, bend = rng.uniform(0.05, 0.07), rng.uniform(0.4, 0.8)
        r = rng.uniform(0.014, 0.02)
        angles = np.linspace(-bend, bend, 4)
        return kind, [MeshPart("ellipsoid", (radius * bend / 2.2, r, r), (radius * math.sin(a), -radius * math.cos(a), 0),
                               (0, 0, a), slot=0) for a in angles] + [
            _segment((radius * math.sin(bend), -radius * math.cos(bend), 0),
                     (radius * math.sin(bend) * 1.25, -radius * math.cos(bend) * 1.1, 0), 0.004, 2)]
    r = rng.uniform(0.03, 0.045)
    if kind == "apple":
        body = [MeshPart("ellipsoid", (r, r, r * rng.uniform(0.85, 1.0)), slot=0)]
    elif kind == "lemon":
        body = [MeshPart("ellipsoid", (r * rng.uniform(1.2, 1.5), r, r), slot=0)]
    else:
        body = [MeshPart("ellipsoid", (r, r, r), slot=0), MeshPart("ellipsoid", (r * 0.65,) * 3, (0, 0, r * 1.1), slot=0)]
    top = max(v[2] for v in (part.vertices().max(axis=0) for part in body))
    return kind, [*body, _cylinder(0.0025, 0.015, (0, 0, top + 0.005), slot=2)]


def _bowl(rng):
    r_top, h, wall = rng.uniform(0.06, 0.10), rng.uniform(0.04, 0.08), 0.004
    r_bottom = r_top * rng.uniform(0.45, 0.65)
    return "bowl", [_cylinder(r_bottom, wall, (0, 0, wall / 2), slot=0), *_staves(r_bottom, r_top, h, wall, 16, 0)]


def _remote(rng):
    length, width, height = rng.uniform(0.14, 0.22), rng.uniform(0.035, 0.06), rng.uniform(0.015, 0.028)
    return "remote", [MeshPart("box", (length, width, height), slot=0),
                      MeshPart("box", (length * 0.75, width * 0.75, 0.003), (0.05 * length, 0, height / 2 + 0.0015), slot=3)]


def _pen(rng):
    r, length = rng.uniform(0.005, 0.01), rng.uniform(0.11, 0.16)
    cap = length * rng.uniform(0.3, 0.4)
    return "marker" if r > 0.0075 else "pen", [
        _along_x(r, length - cap, -cap / 2, 0),
        _along_x(r * 1.12, cap, (length - cap) / 2, 1),
        MeshPart("box", (cap * 0.7, 0.003, 0.004), ((length - cap) / 2, 0, r * 1.12 + 0.002), slot=1),
        _along_x(r * 0.6, 0.008, -length / 2 - 0.004, 2, top_radius=r)]


FAMILIES: dict[str, Builder] = {
    "box": _box, "bottle": _bottle, "mug": _mug, "cup": _cup, "can": _can, "tool": _tool, "tape": _tape,
    "glasses": _glasses, "cable": _cable, "shoe": _shoe, "fruit": _fruit, "bowl": _bowl, "remote": _remote,
    "pen": _pen,
}
"""Family name -> builder ``rng -> (kind, parts)``."""
FAMILY_WEIGHTS: dict[str, float] = {
    "box": 0.11, "bottle": 0.08, "mug": 0.06, "cup": 0.05, "can": 0.06, "tool": 0.14, "tape": 0.05,
    "glasses": 0.05, "cable": 0.05, "shoe": 0.08, "fruit": 0.07, "bowl": 0.05, "remote": 0.07, "pen": 0.08,
}
"""Share of each family in a pool (Cornell's categories, tools and packaging most common)."""
DENSITY_KG_M3: dict[str, float] = {
    "box": 250.0, "bottle": 600.0, "mug": 2000.0, "cup": 900.0, "can": 800.0, "tool": 1500.0, "tape": 900.0,
    "glasses": 1200.0, "cable": 1500.0, "shoe": 350.0, "fruit": 900.0, "bowl": 900.0, "remote": 700.0, "pen": 800.0,
}
"""Density of the parts' solid volume (hollow parts are their walls)."""
NOVEL_OBJECT_FAMILIES: dict[str, tuple[str, ...]] = {
    "toothbrush": ("tool", "pen"), "candy": ("tool", "fruit", "pen"), "earphone_cap": ("can", "cup", "tape"),
    "cable": ("cable",), "styrofoam_bowl": ("bowl", "cup"), "L-wrench": ("tool",),
}
"""The families each novel object of the robot trials belongs to (its shape vocabulary)."""


def _volume(part: MeshPart) -> float:
    a, b, c = part.size
    if part.shape == "box":
        return a * b * c
    if part.shape == "frustum":
        return math.pi / 3 * c * (a * a + a * b + b * b)
    return 4 / 3 * math.pi * a * b * c


@lru_cache(maxsize=None)
def novel_extents() -> dict[str, tuple[float, float, float]]:
    """Sorted extents (small, middle, large; metres) of the six novel objects, from their parts."""
    out = {}
    for name, obj in objects.NOVEL_OBJECTS.items():
        parts = []
        for part in obj.parts:
            if part.shape == "box":
                parts.append(MeshPart("box", part.size, part.xyz, part.rpy))
            elif part.shape == "cylinder":
                parts.append(MeshPart("frustum", (part.size[0], part.size[0], part.size[1]), part.xyz, part.rpy))
            else:
                parts.append(MeshPart("ellipsoid", (part.size[0],) * 3, part.xyz, part.rpy))
        out[name] = tuple(float(e) for e in np.sort(parts_extents(parts)))
    return out


def novel_conflict(family: str, extents_m: Sequence[float]) -> str | None:
    """The novel object an object of ``family`` with ``extents_m`` is too close to (all sorted extents within
    +-:data:`NOVEL_MARGIN`), or ``None``."""
    mine = np.sort(np.asarray(extents_m, dtype=np.float64))
    for name, families in NOVEL_OBJECT_FAMILIES.items():
        if family in families:
            theirs = np.asarray(novel_extents()[name])
            if np.all(np.abs(mine - theirs) <= NOVEL_MARGIN * theirs):
                return name
    return None


def scaled_parts(parts: Sequence[MeshPart], factor: float) -> list[MeshPart]:
    """``parts`` scaled by ``factor`` about the object origin (sizes and positions)."""
    return [replace(part, size=tuple(factor * v for v in part.size), xyz=tuple(factor * v for v in part.xyz))
            for part in parts]


def make_family_object(object_id: int, family: str, rng: np.random.Generator) -> FamilyObject:
    """An object of ``family`` drawn with ``rng``, drawn again while it is too close to a novel object."""
    if family not in FAMILIES:
        raise objects.ObjectError(f"object family {family!r}; expected one of {sorted(FAMILIES)}")
    for _ in range(MAX_DRAWS):
        kind, parts = FAMILIES[family](rng)
        parts = scaled_parts(parts, float(rng.uniform(*SIZE_SCALE)))
        extents = parts_extents(parts)
        if novel_conflict(family, extents) is None:
            break
    else:
        raise objects.ObjectError(f"family {family}: {MAX_DRAWS} draws all within {NOVEL_MARGIN:.0%} of a novel object")
    mass = float(np.clip(DENSITY_KG_M3[family] * sum(_volume(part) for part in parts), 0.015, 0.6))
    return FamilyObject(object_id, f"{family}_{kind}_{object_id:04d}", family, kind, tuple(parts),
                        tuple(float(e) for e in extents), mass)


def family_counts(n_objects: int) -> dict[str, int]:
    """Objects per family in a pool of ``n_objects``: :data:`FAMILY_WEIGHTS` by largest remainders."""
    raw = {f: w * n_objects / sum(FAMILY_WEIGHTS.values()) for f, w in FAMILY_WEIGHTS.items()}
    counts = {f: int(math.floor(v)) for f, v in raw.items()}
    for f in sorted(raw, key=lambda f: counts[f] - raw[f])[: n_objects - sum(counts.values())]:
        counts[f] += 1
    return counts


def family_pool(n_objects: int, seed: int) -> list[FamilyObject]:
    """``n_objects`` family objects, :func:`family_counts` of each family in a shuffled order; deterministic
    in ``seed``."""
    if n_objects < 1:
        raise ValueError(f"family_pool: n_objects = {n_objects}; expected >= 1")
    rng = np.random.default_rng([seed, 7002])
    names = [f for f, count in family_counts(n_objects).items() for _ in range(count)]
    order = rng.permutation(len(names))
    return [make_family_object(i, names[k], rng) for i, k in enumerate(order)]


def load_family_object(
    client: int, obj: FamilyObject, position: Sequence[float], orientation: Sequence[float] = (0, 0, 0, 1), *,
    rng: np.random.Generator | None = None, lateral_friction: float = 0.9,
) -> int:
    """Create ``obj`` in ``client`` (one body: its parts as one compound mesh); with ``rng`` it gets a
    random texture atlas (:func:`printed_textures.object_atlas`). Returns the body id.

    Raises:
        ObjectError: PyBullet could not create the shapes (names the object).
    """
    mesh = part_mesh(obj.parts, obj.family)
    visual = p.createVisualShape(p.GEOM_MESH, fileName=str(mesh), rgbaColor=[0.6, 0.6, 0.62, 1], physicsClientId=client)
    collision = p.createCollisionShape(p.GEOM_MESH, fileName=str(mesh), physicsClientId=client)
    if visual < 0 or collision < 0:
        raise objects.ObjectError(f"object {obj.name} (id {obj.object_id}): PyBullet could not load {mesh}")
    body = p.createMultiBody(obj.mass_kg, collision, visual, basePosition=list(position),
                             baseOrientation=list(orientation), physicsClientId=client)
    p.changeDynamics(body, -1, lateralFriction=lateral_friction, spinningFriction=0.002, rollingFriction=0.003,
                     restitution=0.0, linearDamping=0.05, angularDamping=0.05, physicsClientId=client)
    if rng is not None:
        texture = scene.load_texture(client, object_atlas(rng))
        p.changeVisualShape(body, -1, textureUniqueId=texture, rgbaColor=[1, 1, 1, 1], physicsClientId=client)
    return body


def family_record(obj: FamilyObject) -> dict:
    """The JSON-ready record of ``obj`` (``scenes.jsonl``; :meth:`FamilyObject.from_record` reads it)."""
    return asdict(obj)
