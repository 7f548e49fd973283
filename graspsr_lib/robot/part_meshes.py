"""Convex parts and the one mesh a multi-part object is rendered and collided as (issue 12, item 1).

A :class:`MeshPart` is a convex primitive (box, frustum or cylinder, ellipsoid) with a pose in the object
frame and a material slot. :func:`part_mesh` writes every part of an object as one ``o`` group of an OBJ
file (PyBullet collides an OBJ of several groups as a compound of their convex hulls, and renders the same
triangles, so what the camera sees is what the gripper touches). Texture coordinates map each face into
its part's slot of a texture atlas (:data:`ATLAS_SLOTS` square tiles side by side in a 2 x 2 grid) by
projecting it onto the part's local plane it faces most (box mapping), so a printed slot shows upright on
every face of a box.
"""
from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from graspsr_lib import paths
from graspsr_lib.common.atomic import atomic_write_text

PART_SHAPES: tuple[str, ...] = ("box", "frustum", "ellipsoid")
ATLAS_SLOTS = 4
"""Material slots of an object: tiles of a 2 x 2 texture atlas (0 = main, 1 = second, 2 = accent, 3 = print)."""
FRUSTUM_SIDES = 20
ELLIPSOID_RINGS = (10, 16)
UV_MARGIN = 0.03
"""Share of a tile left at its edges so that texture filtering never reaches the next tile."""


class PartError(ValueError):
    """A part cannot be built (bad shape or size)."""


@dataclass(frozen=True)
class MeshPart:
    """One convex part of an object.

    Attributes:
        shape: ``box`` (``size`` = full x, y, z), ``frustum`` (``size`` = bottom radius, top radius, length
            along local z; equal radii give a cylinder) or ``ellipsoid`` (``size`` = semi-axes x, y, z); metres.
        xyz: centre in the object frame, metres; rpy: roll, pitch, yaw (rad, extrinsic x-y-z).
        slot: material slot in ``[0, ATLAS_SLOTS)``.
        uv_span: ``(u0, u1, v0, v1)`` the part of its slot's tile the part shows (the staves of a mug each
            show one strip of the printed tile, so that the print wraps around).
    """

    shape: str
    size: tuple[float, ...]
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    slot: int = 0
    uv_span: tuple[float, float, float, float] = (0.0, 1.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        if self.shape not in PART_SHAPES:
            raise PartError(f"MeshPart.shape = {self.shape!r}; expected one of {PART_SHAPES}")
        if len(self.size) != 3 or min(self.size) < 0 or max(self.size) <= 0:
            raise PartError(f"MeshPart {self.shape}: size = {self.size}; expected 3 non-negative lengths (m), one > 0")
        if not 0 <= self.slot < ATLAS_SLOTS:
            raise PartError(f"MeshPart.slot = {self.slot}; expected 0..{ATLAS_SLOTS - 1}")

    def local_vertices(self) -> np.ndarray:
        """``(V, 3)`` vertices in the part's own frame, metres."""
        a, b, c = self.size
        if self.shape == "box":
            corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
            return corners * np.array([a, b, c]) / 2
        if self.shape == "frustum":
            phi = np.linspace(0, 2 * math.pi, FRUSTUM_SIDES, endpoint=False)
            ring = np.stack([np.cos(phi), np.sin(phi)], axis=1)
            bottom = np.column_stack([ring * max(a, 1e-4), np.full(len(phi), -c / 2)])
            top = np.column_stack([ring * max(b, 1e-4), np.full(len(phi), c / 2)])
            return np.concatenate([bottom, top])
        rings, sectors = ELLIPSOID_RINGS
        theta = np.linspace(0, math.pi, rings + 1)[1:-1]
        phi = np.linspace(0, 2 * math.pi, sectors, endpoint=False)
        t, f = np.meshgrid(theta, phi, indexing="ij")
        unit = np.stack([np.sin(t) * np.cos(f), np.sin(t) * np.sin(f), np.cos(t)], axis=-1).reshape(-1, 3)
        unit = np.concatenate([unit, [[0, 0, 1], [0, 0, -1]]])
        return unit * np.array([a, b, c])

    def rotation(self) -> np.ndarray:
        """``(3, 3)`` rotation of the part frame into the object frame."""
        return Rotation.from_euler("xyz", self.rpy).as_matrix()

    def vertices(self) -> np.ndarray:
        """``(V, 3)`` vertices in the object frame, metres."""
        return self.local_vertices() @ self.rotation().T + np.asarray(self.xyz)


def parts_extents(parts: Sequence[MeshPart]) -> np.ndarray:
    """``(3,)`` size of the axis-aligned box around every part, metres (object frame)."""
    points = np.concatenate([part.vertices() for part in parts])
    return np.ptp(points, axis=0)


def _slot_uv(slot: int, uv: np.ndarray) -> np.ndarray:
    """Map ``(N, 2)`` coordinates in [0, 1] into ``slot``'s tile of the atlas (2 x 2 grid, v up)."""
    col, row = slot % 2, slot // 2
    inner = UV_MARGIN + np.clip(uv, 0, 1) * (1 - 2 * UV_MARGIN)
    return np.column_stack([(col + inner[:, 0]) / 2, 1 - (row + 1 - inner[:, 1]) / 2])


def part_obj_text(parts: Sequence[MeshPart]) -> str:
    """OBJ text: one ``o`` group per part (its convex hull, outward triangles), moved so that the centre of
    the object's bounding box is the origin (PyBullet puts the centre of mass there), with box-mapped
    texture coordinates into each part's atlas slot."""
    if not parts:
        raise PartError("part_obj_text: no parts; expected at least one MeshPart")
    all_points = [part.vertices() for part in parts]
    stacked = np.concatenate(all_points)
    centre = 0.5 * (stacked.min(axis=0) + stacked.max(axis=0))
    lines: list[str] = []
    v_offset = vt_offset = 1
    for k, (part, points) in enumerate(zip(parts, all_points)):
        points = points - centre
        hull = ConvexHull(points)
        verts = points[hull.vertices]
        index = {v: j for j, v in enumerate(hull.vertices)}
        local = part.local_vertices()[hull.vertices]
        low, span = local.min(axis=0), np.maximum(np.ptp(local, axis=0), 1e-9)
        rot = part.rotation()
        inner = verts.mean(axis=0)
        lines.append(f"o part{k}")
        lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in verts]
        faces, uvs = [], []
        for tri in hull.simplices:
            a, b, c = (index[t] for t in tri)
            normal = np.cross(verts[b] - verts[a], verts[c] - verts[a])
            if normal @ (verts[a] - inner) < 0:
                b, c = c, b
                normal = -normal
            axis = int(np.argmax(np.abs(rot.T @ normal)))
            u_axis, v_axis = [d for d in range(3) if d != axis]
            corner_uv = (local[[a, b, c]][:, [u_axis, v_axis]] - low[[u_axis, v_axis]]) / span[[u_axis, v_axis]]
            u0, u1, v0, v1 = part.uv_span
            corner_uv = np.column_stack([u0 + corner_uv[:, 0] * (u1 - u0), v0 + corner_uv[:, 1] * (v1 - v0)])
            uvs.append(_slot_uv(part.slot, corner_uv))
            faces.append((a, b, c))
        for j, (a, b, c) in enumerate(faces):
            lines += [f"vt {u:.5f} {v:.5f}" for u, v in uvs[j]]
            t0 = vt_offset + 3 * j
            lines.append(f"f {a + v_offset}/{t0} {b + v_offset}/{t0 + 1} {c + v_offset}/{t0 + 2}")
        v_offset += len(verts)
        vt_offset += 3 * len(faces)
    return "\n".join(lines) + "\n"


def part_mesh(parts: Sequence[MeshPart], name: str) -> Path:
    """The OBJ of ``parts`` (:func:`part_obj_text`), written once to
    ``paths.cache_dir()/meshes/<name>-<sha1 of the text>.obj``; returns its path."""
    text = part_obj_text(parts)
    folder = paths.cache_dir() / "meshes"
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / f"{name}-{hashlib.sha1(text.encode()).hexdigest()[:12]}.obj"
    if not out.is_file():
        atomic_write_text(out, text)
    return out
