"""Altitude-stratified anchors.

Interpreter: any python3 with torch >= 1.13.

L layers of layer_height metres, centred on the sensor: layer l spans
[bottom + l h, bottom + (l + 1) h) with bottom = sensor_z - L h / 2, centre bottom + (l + 0.5) h
(-10 + l for the default 21 layers of 1 m). At every cell of the head grid (rows along y,
columns along x; cell centres x_min + (ix + 0.5) * cell_x, y_min + (iy + 0.5) * cell_y with
cell = pillar size * head stride) there are 2 L anchors, anchor index a = layer * R + r for
rotation r (R = 2: yaw 0 and 90 degrees). Flattened anchor index n = (iy * W + ix) * A + a,
the same order as the head's channels at a site.
"""
from __future__ import annotations

import math

import torch

from .config import Config


def anchor_layer_of_z(z: torch.Tensor, cfg: Config) -> torch.Tensor:
    """Layer holding z (floor((z - bottom) / h)); -1 where z is outside all layers."""
    a = cfg.anchors
    l = torch.floor((z.to(torch.float64) - cfg.layer_bottom()) / a.layer_height).long()
    return torch.where((l >= 0) & (l < a.num_layers), l, torch.full_like(l, -1))


def make_anchors(cfg: Config, dtype=torch.float32, device=None) -> torch.Tensor:
    """(H, W, A, 7) anchors [x, y, z, l, w, h, yaw] on the head grid."""
    a = cfg.anchors
    h, w = cfg.head_grid()
    stride = cfg.head_stride()
    r = cfg.pillars.point_cloud_range
    cx = cfg.pillars.pillar_size[0] * stride
    cy = cfg.pillars.pillar_size[1] * stride
    xs = r[0] + (torch.arange(w, dtype=torch.float64) + 0.5) * cx
    ys = r[1] + (torch.arange(h, dtype=torch.float64) + 0.5) * cy
    zs = torch.tensor(cfg.layer_centers(), dtype=torch.float64)
    yaws = torch.tensor([math.radians(d) for d in a.rotations_deg], dtype=torch.float64)
    L, R = len(zs), len(yaws)
    out = torch.empty(h, w, L, R, 7, dtype=torch.float64)
    out[..., 0] = xs[None, :, None, None]
    out[..., 1] = ys[:, None, None, None]
    out[..., 2] = zs[None, None, :, None]
    out[..., 3] = a.size[0]
    out[..., 4] = a.size[1]
    out[..., 5] = a.size[2]
    out[..., 6] = yaws[None, None, None, :]
    return out.reshape(h, w, L * R, 7).to(dtype=dtype, device=device)


def anchor_layer_index(cfg: Config) -> torch.Tensor:
    """(A,) layer of each anchor index a at a location."""
    r = len(cfg.anchors.rotations_deg)
    return torch.arange(cfg.num_anchors_per_location()) // r
