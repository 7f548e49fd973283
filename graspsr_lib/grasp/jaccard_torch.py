"""The Jaccard index of rotated grasp rectangles as tensor code, on the training device (the loss's targets).

The loss (:mod:`graspsr_lib.grasp.loss`) needs, every step, the Jaccard index of decoded rectangles with
ground truths: the probability target ``z^g`` (thesis Eq. II.1) of every matched slot and the no-object
ignore rule over the empty slots. :func:`jaccard_grasps` computes it in torch on the tensors' device (no copy to
the host, no numpy), by the method of :func:`graspsr_lib.grasp.rectangles.jaccard` (the evaluation metric,
which stays the reference): Green's theorem over the edges of each rectangle clipped to the other by
Cyrus-Beck, in float64, relative to the first rectangle's centre in units of the pair's longest edge.

Pairs where a corner lies within the tolerance of the other's edge line (collinear edges, which the fast
sum double-counts or drops) are rare for decoded rectangles; they are recomputed by the reference on the
host, so the result equals :func:`~graspsr_lib.grasp.rectangles.jaccard` to float rounding
(``tests/grasp/test_jaccard_torch.py``). Zero-area rectangles (``w = 0`` or ``h = 0``) give 0.
"""
from __future__ import annotations

import numpy as np
import torch

from graspsr_lib.grasp.rectangles import jaccard as reference_jaccard

TOLERANCE = 1e-12
"""Slack of the inside test relative to the longest edge of a pair (that of the reference)."""
DEGENERATE_AREA = 1e-12
"""Area, relative to the squared longest edge, below which a rectangle counts as zero-area (the reference's)."""
_NEXT = [1, 2, 3, 0]


def grasp_corners(grasps: torch.Tensor) -> torch.Tensor:
    """Corners ``(..., 4, 2)`` of grasps ``(..., 5)`` ``[x, y, theta, w, h]`` (the corner order of
    :func:`graspsr_lib.grasp.rectangles.grasp_to_corners`), in the grasps' dtype and device."""
    x, y, theta, w, h = grasps.unbind(-1)
    opening = torch.stack([torch.cos(theta), -torch.sin(theta)], dim=-1) * (0.5 * w)[..., None]
    plate = torch.stack([torch.sin(theta), torch.cos(theta)], dim=-1) * (0.5 * h)[..., None]
    centre = torch.stack([x, y], dim=-1)
    return torch.stack([centre - opening - plate, centre + opening - plate, centre + opening + plate,
                        centre - opening + plate], dim=-2)


def _clipped_cross(px: torch.Tensor, py: torch.Tensor, qx: torch.Tensor, qy: torch.Tensor,
                   orient_q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Sum ``(n,)`` of ``cross(start, end)`` of the pieces of ``p``'s edges inside ``q`` (corners ``(4, n)``),
    and ``(n,)`` whether a corner of ``p`` lies within the tolerance of an edge line of ``q``."""
    ex, ey = (qx[_NEXT] - qx) * orient_q, (qy[_NEXT] - qy) * orient_q
    length = torch.sqrt(ex * ex + ey * ey)
    offset = ex * qy - ey * qx
    distance = ex[None] * py[:, None] - ey[None] * px[:, None] - offset[None]  # (4 corners of p, 4 edges of q, n)
    near = (distance.abs() <= TOLERANCE * length[None]).flatten(0, 1).any(dim=0)
    below = distance.clamp(max=0.0)
    step = distance - distance[_NEXT]
    lo = below / step
    hi = below[_NEXT] / step
    # 0/0 (a parallel edge inside) is ignored, as numpy's fmax/fmin do
    t_lo = torch.where(torch.isnan(lo), torch.full_like(lo, -torch.inf), lo).amax(dim=1).clamp(min=0.0)
    t_hi = torch.where(torch.isnan(hi), torch.full_like(hi, torch.inf), hi).amin(dim=1).clamp(max=0.0) + 1.0
    piece = (t_hi - t_lo).clamp(min=0.0) * (px * py[_NEXT] - py * px[_NEXT])
    return piece.sum(dim=0), near


def jaccard_corners(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Jaccard index ``(n,)`` float64 of convex quads ``a``, ``b`` ``(n, 4, 2)`` (corners in order, either way
    round), on their device; see the module for the method."""
    if a.shape != b.shape or a.ndim != 3 or a.shape[1:] != (4, 2):
        raise ValueError(f"a and b: expected corners (n, 4, 2) of the same n, got {tuple(a.shape)} and {tuple(b.shape)}")
    if a.shape[0] == 0:
        return torch.zeros(0, dtype=torch.float64, device=a.device)
    a64, b64 = a.detach().to(torch.float64), b.detach().to(torch.float64)
    ax, ay = a64[..., 0].T, a64[..., 1].T
    bx, by = b64[..., 0].T, b64[..., 1].T

    def longest(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        ex, ey = x[_NEXT] - x, y[_NEXT] - y
        return torch.sqrt((ex * ex + ey * ey).amax(dim=0))

    long_a, long_b = longest(ax, ay), longest(bx, by)
    scale = torch.maximum(long_a, long_b)
    scale = torch.where(scale > 0, scale, torch.ones_like(scale))
    ox, oy = ax.mean(dim=0), ay.mean(dim=0)
    ax, ay, bx, by = (ax - ox) / scale, (ay - oy) / scale, (bx - ox) / scale, (by - oy) / scale
    signed_a = 0.5 * (ax * ay[_NEXT] - ax[_NEXT] * ay).sum(dim=0)
    signed_b = 0.5 * (bx * by[_NEXT] - bx[_NEXT] * by).sum(dim=0)
    area_a, area_b = signed_a.abs(), signed_b.abs()
    degenerate = (area_a <= DEGENERATE_AREA * (long_a / scale) ** 2) | (area_b <= DEGENERATE_AREA * (long_b / scale) ** 2)
    orient_a, orient_b = torch.sign(signed_a), torch.sign(signed_b)
    from_a, near_a = _clipped_cross(ax, ay, bx, by, orient_b)
    from_b, near_b = _clipped_cross(bx, by, ax, ay, orient_a)
    intersection = 0.5 * (orient_a * from_a + orient_b * from_b).clamp(min=0.0)
    union = area_a + area_b - intersection
    ok = ~degenerate & (union > 0)
    iou = torch.where(ok, intersection / torch.where(ok, union, torch.ones_like(union)), torch.zeros_like(union))
    iou = iou.clamp(0.0, 1.0)
    careful = torch.nonzero(near_a | near_b).flatten()
    if careful.numel():  # collinear edges possible: the reference decides them explicitly
        exact = reference_jaccard(a64[careful].cpu().numpy(), b64[careful].cpu().numpy())
        iou[careful] = torch.as_tensor(np.asarray(exact, dtype=np.float64), device=iou.device)
    return iou


def jaccard_grasps(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Jaccard index ``(n,)`` float64 of grasps ``a``, ``b`` ``(n, 5)`` ``[x, y, theta, w, h]`` (sizes clamped
    at 0), on their device."""
    def corners(g: torch.Tensor) -> torch.Tensor:
        g = g.detach().to(torch.float64)
        return grasp_corners(torch.cat([g[:, :3], g[:, 3:].clamp(min=0.0)], dim=1))

    return jaccard_corners(corners(a), corners(b))
