"""Rotated BEV and 3D IoU by exact convex-polygon clipping.

Interpreter: any python3 with torch >= 1.13 (the reference functions need only the standard
library).

Vectorised form (bev_intersection): the area of the intersection of two convex polygons is
the boundary integral (1/2) sum (x dy - y dx) over the intersection's boundary, and that
boundary is made of the pieces of A's edges that lie inside B plus the pieces of B's edges
that lie inside A. Each piece is found exactly by clipping the edge segment against the other
box's four half-planes (Cyrus-Beck: each half-plane bounds the segment parameter t from one
side). Edges on a common line are counted once: an edge of A that is collinear with an edge
of B is kept when both run the same way (the shared boundary) and dropped when they run
opposite ways (the boxes only touch); an edge of B collinear with an edge of A is always
dropped. Everything is fixed-size tensor arithmetic, so it runs batched on CPU or GPU.

Reference form (reference_bev_intersection): Sutherland-Hodgman clipping of one polygon by
the other and the shoelace area, in Python floats; the tests check both against each other
and against hand-computed cases.
"""
from __future__ import annotations

import math
from typing import List, Sequence, Tuple

import torch


def bev_corners(boxes: torch.Tensor) -> torch.Tensor:
    """(..., 7) boxes -> (..., 4, 2) BEV corners, counter-clockwise."""
    x, y, l, w, yaw = boxes[..., 0], boxes[..., 1], boxes[..., 3], boxes[..., 4], boxes[..., 6]
    c, s = torch.cos(yaw), torch.sin(yaw)
    u = torch.stack([-l, l, l, -l], dim=-1) * 0.5
    v = torch.stack([-w, -w, w, w], dim=-1) * 0.5
    cx = x[..., None] + c[..., None] * u - s[..., None] * v
    cy = y[..., None] + s[..., None] * u + c[..., None] * v
    return torch.stack([cx, cy], dim=-1)


def _cross(ax, ay, bx, by):
    return ax * by - ay * bx


def _clipped_edge_area(p: torch.Tensor, q: torch.Tensor, keep_same_direction: bool) -> torch.Tensor:
    """Sum over p's edges of (1/2) cross(start, end) of the part of the edge inside q.

    p, q: (N, 4, 2) counter-clockwise polygons. Returns (N,)."""
    ps, pe = p, torch.roll(p, -1, dims=-2)  # segment i: ps[i] -> pe[i]
    qs, qe = q, torch.roll(q, -1, dims=-2)  # half-plane j: left of qs[j] -> qe[j]
    ex = (qe[..., 0] - qs[..., 0])[:, None, :]  # (N, 1, 4) over j
    ey = (qe[..., 1] - qs[..., 1])[:, None, :]
    f0 = _cross(ex, ey, ps[..., 0, None] - qs[:, None, :, 0], ps[..., 1, None] - qs[:, None, :, 1])  # (N, i, j)
    f1 = _cross(ex, ey, pe[..., 0, None] - qs[:, None, :, 0], pe[..., 1, None] - qs[:, None, :, 1])
    inside0, inside1 = f0 >= 0, f1 >= 0
    both_out = (~inside0) & (~inside1)
    crossing = inside0 ^ inside1
    collinear = (f0 == 0) & (f1 == 0)
    if keep_same_direction:
        dx = (pe[..., 0] - ps[..., 0])[:, :, None]
        dy = (pe[..., 1] - ps[..., 1])[:, :, None]
        drop_collinear = collinear & ((dx * ex + dy * ey) <= 0)
    else:
        drop_collinear = collinear
    denom = torch.where(crossing, f0 - f1, torch.ones_like(f0))
    t_star = f0 / denom
    zero, one = torch.zeros_like(f0), torch.ones_like(f0)
    t_lo = torch.where(crossing & ~inside0, t_star, zero).amax(dim=-1)  # entering bounds below
    t_hi = torch.where(crossing & inside0, t_star, one).amin(dim=-1)  # leaving bounds above
    empty = (both_out | drop_collinear).any(dim=-1) | (t_hi <= t_lo)
    sx = ps[..., 0] + t_lo * (pe[..., 0] - ps[..., 0])
    sy = ps[..., 1] + t_lo * (pe[..., 1] - ps[..., 1])
    tx = ps[..., 0] + t_hi * (pe[..., 0] - ps[..., 0])
    ty = ps[..., 1] + t_hi * (pe[..., 1] - ps[..., 1])
    contrib = 0.5 * _cross(sx, sy, tx, ty)
    return torch.where(empty, torch.zeros_like(contrib), contrib).sum(dim=-1)


def bev_intersection(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Elementwise BEV intersection area of boxes a[i] and b[i]: (N, 7), (N, 7) -> (N,)."""
    a, b = torch.broadcast_tensors(a, b)
    shape = a.shape[:-1]
    a, b = a.reshape(-1, 7), b.reshape(-1, 7)
    # Work relative to a's centre: the boundary sum then cancels less.
    origin = a[:, :2].clone()
    ca = bev_corners(a) - origin[:, None, :]
    cb = bev_corners(b) - origin[:, None, :]
    area = _clipped_edge_area(ca, cb, True) + _clipped_edge_area(cb, ca, False)
    return area.clamp(min=0).reshape(shape)


def bev_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Elementwise (broadcasting) rotated BEV IoU."""
    a, b = torch.broadcast_tensors(a, b)
    inter = bev_intersection(a, b)
    union = a[..., 3] * a[..., 4] + b[..., 3] * b[..., 4] - inter
    return torch.where(union > 0, inter / union.clamp(min=1e-12), torch.zeros_like(inter))


def iou3d(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Elementwise (broadcasting) rotated 3D IoU: BEV intersection times z overlap."""
    a, b = torch.broadcast_tensors(a, b)
    inter_bev = bev_intersection(a, b)
    top = torch.minimum(a[..., 2] + a[..., 5] / 2, b[..., 2] + b[..., 5] / 2)
    bottom = torch.maximum(a[..., 2] - a[..., 5] / 2, b[..., 2] - b[..., 5] / 2)
    inter = inter_bev * (top - bottom).clamp(min=0)
    vol = a[..., 3] * a[..., 4] * a[..., 5] + b[..., 3] * b[..., 4] * b[..., 5]
    union = vol - inter
    return torch.where(union > 0, inter / union.clamp(min=1e-12), torch.zeros_like(inter))


def bev_iou_matrix(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(N, 7) x (M, 7) -> (N, M)."""
    return bev_iou(a[:, None, :], b[None, :, :])


def iou3d_matrix(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return iou3d(a[:, None, :], b[None, :, :])


# ---- reference implementation (plain Python floats) --------------------------------------

Point = Tuple[float, float]


def reference_corners(box: Sequence[float]) -> List[Point]:
    x, y, _, l, w, _, yaw = [float(v) for v in box[:7]]
    c, s = math.cos(yaw), math.sin(yaw)
    return [(x + c * u - s * v, y + s * u + c * v)
            for u, v in ((-l / 2, -w / 2), (l / 2, -w / 2), (l / 2, w / 2), (-l / 2, w / 2))]


def polygon_area(poly: List[Point]) -> float:
    n = len(poly)
    return 0.5 * sum(poly[i][0] * poly[(i + 1) % n][1] - poly[(i + 1) % n][0] * poly[i][1] for i in range(n))


def sutherland_hodgman(subject: List[Point], clip: List[Point]) -> List[Point]:
    """Clips a polygon by a convex counter-clockwise polygon."""
    out = list(subject)
    for j in range(len(clip)):
        if not out:
            break
        (ax, ay), (bx, by) = clip[j], clip[(j + 1) % len(clip)]
        side = lambda p: (bx - ax) * (p[1] - ay) - (by - ay) * (p[0] - ax)  # noqa: E731
        src, out = out, []
        for i in range(len(src)):
            cur, nxt = src[i], src[(i + 1) % len(src)]
            sc, sn = side(cur), side(nxt)
            if sc >= 0:
                out.append(cur)
            if (sc >= 0) != (sn >= 0):
                t = sc / (sc - sn)
                out.append((cur[0] + t * (nxt[0] - cur[0]), cur[1] + t * (nxt[1] - cur[1])))
    return out


def reference_bev_intersection(a: Sequence[float], b: Sequence[float]) -> float:
    poly = sutherland_hodgman(reference_corners(a), reference_corners(b))
    return max(0.0, polygon_area(poly)) if len(poly) >= 3 else 0.0


def reference_bev_iou(a: Sequence[float], b: Sequence[float]) -> float:
    inter = reference_bev_intersection(a, b)
    union = float(a[3]) * float(a[4]) + float(b[3]) * float(b[4]) - inter
    return inter / union if union > 0 else 0.0


def reference_iou3d(a: Sequence[float], b: Sequence[float]) -> float:
    inter_bev = reference_bev_intersection(a, b)
    top = min(a[2] + a[5] / 2, b[2] + b[5] / 2)
    bottom = max(a[2] - a[5] / 2, b[2] - b[5] / 2)
    inter = inter_bev * max(0.0, top - bottom)
    union = a[3] * a[4] * a[5] + b[3] * b[4] * b[5] - inter
    return inter / union if union > 0 else 0.0
