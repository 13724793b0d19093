"""Pillarizer: points (x, y, z, intensity) -> the pillar tensor the pillar feature net reads.

Interpreter: any python3 with numpy (torch is not needed here).

The rules, which the C++ pillarizer must follow to the letter (docs/weights.md repeats them):

* Pillar indices are computed in double: ix = floor((x - x_min) / pillar_x),
  iy = floor((y - y_min) / pillar_y). A point is in range iff 0 <= ix < nx, 0 <= iy < ny and
  z_min <= z < z_max. Points out of range are counted, not used.
* Pillars are taken in order of their first point (input order, i.e. arrival / GPS-time order
  for a LAS frame); when there are more than max_pillars, the later ones are dropped and
  counted (with their points). Inside a pillar the first max_points_per_pillar points in input
  order are kept, the rest counted. Nothing is dropped without being counted.
* The kept pillars are then listed in raster order of (iy, ix): row iy along the range's y
  axis, column ix along x. That is the site order of the input sparse tensor.
* The 9 features of a kept point, computed in double and stored as float32:
  x, y, z, intensity * intensity_scale (0 when use_intensity is false),
  x - mean_x, y - mean_y, z - mean_z   (mean over the pillar's kept points),
  x - centre_x, y - centre_y          (centre_x = x_min + (ix + 0.5) * pillar_x, likewise y).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict

import numpy as np

from .config import Config


@dataclass
class PillarFrame:
    features: np.ndarray  # (P, T, 9) float32, rows past num_points[p] are zero
    num_points: np.ndarray  # (P,) int32, 1..max_points_per_pillar
    coords: np.ndarray  # (P, 2) int32 (iy, ix), raster order
    stats: Dict[str, int] = field(default_factory=dict)

    @property
    def num_pillars(self) -> int:
        return int(self.coords.shape[0])


def pillar_indices(points: np.ndarray, cfg: Config):
    """(ix, iy, in_range) for every point, in double precision as documented above."""
    r = cfg.pillars.point_cloud_range
    sx, sy = cfg.pillars.pillar_size
    nx, ny = cfg.grid_size()
    p = np.asarray(points, dtype=np.float64)
    ix = np.floor((p[:, 0] - r[0]) / sx)
    iy = np.floor((p[:, 1] - r[1]) / sy)
    ok = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny) & (p[:, 2] >= r[2]) & (p[:, 2] < r[5])
    ok &= np.isfinite(p[:, :4]).all(axis=1)
    ix = np.where(ok, ix, 0).astype(np.int64)
    iy = np.where(ok, iy, 0).astype(np.int64)
    return ix, iy, ok


def pillarize(points: np.ndarray, cfg: Config, pad_to_max: bool = False) -> PillarFrame:
    """points: (N, 4) x, y, z, intensity (any float dtype). Returns the kept pillars.

    T (the padded points axis) is the largest kept count in this frame, or
    max_points_per_pillar when pad_to_max is set (the C++ layout)."""
    pc = cfg.pillars
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] < 4:
        raise ValueError(f"points must be (N, 4) x, y, z, intensity; got shape {points.shape}")
    n_in = int(points.shape[0])
    nx, ny = cfg.grid_size()
    ix, iy, ok = pillar_indices(points, cfg)
    order_in = np.nonzero(ok)[0]  # input order of in-range points
    key = iy[order_in] * nx + ix[order_in]

    # Pillars in order of first appearance; keep the first max_pillars.
    uniq, first = np.unique(key, return_index=True)
    by_arrival = uniq[np.argsort(first, kind="stable")]
    kept_keys = np.sort(by_arrival[: pc.max_pillars])  # raster order
    dropped_pillars = max(0, len(uniq) - pc.max_pillars)
    in_kept = np.isin(key, kept_keys)
    points_in_dropped_pillars = int((~in_kept).sum())

    sel = order_in[in_kept]
    k = key[in_kept]
    # Rank of each point inside its pillar, in input order: stable sort by key keeps input order.
    srt = np.argsort(k, kind="stable")
    k_sorted = k[srt]
    starts = np.searchsorted(k_sorted, k_sorted, side="left")
    rank = np.arange(len(k_sorted)) - starts
    keep = rank < pc.max_points_per_pillar
    over_points = int((~keep).sum())
    pts_idx = sel[srt][keep]
    pil = np.searchsorted(kept_keys, k_sorted[keep])  # pillar row of each kept point
    slot = rank[keep]

    num_pillars = len(kept_keys)
    counts = np.bincount(pil, minlength=num_pillars).astype(np.int32)
    xyz = points[pts_idx, :3].astype(np.float64)
    inten = points[pts_idx, 3].astype(np.float64) * pc.intensity_scale
    if not pc.use_intensity:
        inten = np.zeros_like(inten)
    sums = np.zeros((num_pillars, 3), dtype=np.float64)
    np.add.at(sums, pil, xyz)
    mean = sums / np.maximum(counts, 1)[:, None]
    r = pc.point_cloud_range
    sx, sy = pc.pillar_size
    cy_idx, cx_idx = kept_keys // nx, kept_keys % nx
    centre_x = r[0] + (cx_idx + 0.5) * sx
    centre_y = r[1] + (cy_idx + 0.5) * sy

    feat = np.empty((len(pts_idx), 9), dtype=np.float64)
    feat[:, 0:3] = xyz
    feat[:, 3] = inten
    feat[:, 4:7] = xyz - mean[pil]
    feat[:, 7] = xyz[:, 0] - centre_x[pil]
    feat[:, 8] = xyz[:, 1] - centre_y[pil]

    t = pc.max_points_per_pillar if pad_to_max else max(1, int(counts.max()) if num_pillars else 1)
    features = np.zeros((num_pillars, t, 9), dtype=np.float32)
    features[pil, slot] = feat.astype(np.float32)
    coords = np.stack([cy_idx, cx_idx], axis=1).astype(np.int32).reshape(-1, 2)
    stats = {
        "points_in": n_in,
        "points_out_of_range": int(n_in - len(order_in)),
        "points_over_pillar_limit": over_points,  # pillar already had max_points_per_pillar
        "pillars_over_limit": int(dropped_pillars),  # pillars beyond max_pillars
        "points_in_dropped_pillars": points_in_dropped_pillars,
        "points_used": int(len(pts_idx)),
        "pillars": int(num_pillars),
    }
    assert stats["points_used"] + over_points + points_in_dropped_pillars + stats["points_out_of_range"] == n_in
    return PillarFrame(features=features, num_points=counts, coords=coords, stats=stats)
