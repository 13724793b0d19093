"""Pillarization against a per-point reference (plain Python loops).

Interpreter: /usr/bin/python3 with Debian's python3-torch, or any python3 with torch >= 1.13.
"""
import math

import numpy as np

from ppdrone.config import tiny_config
from ppdrone.pillars import pillarize


def reference(points, cfg):
    r, (sx, sy) = cfg.pillars.point_cloud_range, cfg.pillars.pillar_size
    nx, ny = cfg.grid_size()
    pillars, order, out_of_range = {}, [], 0
    for p in points.astype(np.float64):
        ix, iy = math.floor((p[0] - r[0]) / sx), math.floor((p[1] - r[1]) / sy)
        if not (0 <= ix < nx and 0 <= iy < ny and r[2] <= p[2] < r[5]):
            out_of_range += 1
            continue
        if (iy, ix) not in pillars:
            pillars[(iy, ix)] = []
            order.append((iy, ix))
        pillars[(iy, ix)].append(p)
    kept = order[: cfg.pillars.max_pillars]
    dropped_pts = sum(len(pillars[k]) for k in order[cfg.pillars.max_pillars:])
    over = 0
    result = {}
    for key in sorted(kept):
        pts = pillars[key]
        over += max(0, len(pts) - cfg.pillars.max_points_per_pillar)
        pts = pts[: cfg.pillars.max_points_per_pillar]
        mean = [sum(q[i] for q in pts) / len(pts) for i in range(3)]
        cx, cy = r[0] + (key[1] + 0.5) * sx, r[1] + (key[0] + 0.5) * sy
        feats = []
        for q in pts:
            inten = q[3] * cfg.pillars.intensity_scale if cfg.pillars.use_intensity else 0.0
            feats.append([q[0], q[1], q[2], inten, q[0] - mean[0], q[1] - mean[1], q[2] - mean[2], q[0] - cx,
                          q[1] - cy])
        result[key] = feats
    return result, {"points_out_of_range": out_of_range, "points_over_pillar_limit": over,
                    "pillars_over_limit": max(0, len(order) - cfg.pillars.max_pillars),
                    "points_in_dropped_pillars": dropped_pts}


def make_points(seed, n=3000):
    rng = np.random.default_rng(seed)
    cfg = tiny_config()
    r = cfg.pillars.point_cloud_range
    pts = np.stack([rng.uniform(r[0] - 1, r[3] + 1, n), rng.uniform(r[1] - 1, r[4] + 1, n),
                    rng.uniform(r[2] - 0.5, r[5] + 0.5, n), rng.uniform(0, 1, n)], axis=1)
    # A dense cluster in one pillar (over the per-pillar limit) and points exactly on edges.
    cluster = np.stack([np.full(80, 3.05), np.full(80, 0.05), rng.uniform(-1, 1, 80), rng.uniform(0, 1, 80)], axis=1)
    edges = np.array([[0.0, -10.24, -3.5, 0.5], [20.48, 0.0, 0.0, 0.5], [1.0, 10.24, 0.0, 0.5],
                      [1.0, 1.0, 3.5, 0.5], [0.16, 0.16, 0.0, 0.5], [20.48 - 1e-9, 10.24 - 1e-9, 3.5 - 1e-9, 0.5]])
    return np.concatenate([pts[: n // 2], cluster, edges, pts[n // 2:]]).astype(np.float32), cfg


def check(points, cfg):
    frame = pillarize(points, cfg)
    ref, ref_stats = reference(points, cfg)
    keys = [tuple(k) for k in frame.coords.tolist()]
    assert keys == sorted(ref), "pillars differ or are not in raster order (iy, ix)"
    for row, key in enumerate(keys):
        feats = np.asarray(ref[key], dtype=np.float64)
        assert frame.num_points[row] == len(feats)
        np.testing.assert_allclose(frame.features[row, : len(feats)], feats, rtol=1e-6, atol=1e-5)
        assert np.all(frame.features[row, len(feats):] == 0)
    for k, v in ref_stats.items():
        assert frame.stats[k] == v, k
    assert frame.stats["points_used"] == int(frame.num_points.sum())
    return frame


def test_pillarize_matches_reference():
    points, cfg = make_points(0)
    frame = check(points, cfg)
    assert frame.stats["points_over_pillar_limit"] == 80 - 32  # the cluster pillar
    assert frame.stats["points_out_of_range"] > 0


def test_pillar_limit_counts_dropped_pillars():
    points, cfg = make_points(1)
    cfg.pillars.max_pillars = 200
    frame = check(points, cfg)
    assert frame.num_pillars == 200 and frame.stats["pillars_over_limit"] > 0
    assert frame.stats["points_in_dropped_pillars"] > 0


def test_intensity_flag_and_scale():
    points, cfg = make_points(2, n=400)
    cfg.pillars.use_intensity = False
    frame = check(points, cfg)
    assert np.all(frame.features[..., 3] == 0)
    cfg.pillars.use_intensity, cfg.pillars.intensity_scale = True, 0.5
    check(points, cfg)


def test_pad_to_max_and_empty():
    points, cfg = make_points(3, n=100)
    assert pillarize(points, cfg, pad_to_max=True).features.shape[1] == cfg.pillars.max_points_per_pillar
    empty = pillarize(np.zeros((0, 4), dtype=np.float32), cfg)
    assert empty.num_pillars == 0 and empty.stats["points_in"] == 0
