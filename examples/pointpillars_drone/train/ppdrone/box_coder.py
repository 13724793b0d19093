"""Box coder: SECOND / PointPillars residuals between boxes and anchors, and the direction bins.

Interpreter: any python3 with torch >= 1.13.

Boxes are [x, y, z, l, w, h, yaw]: (x, y, z) the centre, l the extent along the heading,
w across it, h vertical; yaw in radians, counter-clockwise about +z from +x.

  diag = sqrt(l_a^2 + w_a^2)
  t_x = (x - x_a) / diag    t_y = (y - y_a) / diag    t_z = (z - z_a) / h_a
  t_l = log(l / l_a)        t_w = log(w / w_a)        t_h = log(h / h_a)
  t_yaw = yaw - yaw_a

The yaw residual is trained with the sin-difference (loss.py), which cannot tell yaw from
yaw + pi; the direction classifier picks the half-turn. Its target bin for a box is
floor(limit_period(yaw - dir_offset, 0, 2 pi) / pi); decoding puts the regressed yaw into
[dir_offset + dir_limit_offset * pi, ... + pi) and adds pi * bin.
"""
from __future__ import annotations

import math

import torch

from .config import Config


def limit_period(v: torch.Tensor, offset: float, period: float) -> torch.Tensor:
    """v shifted by whole periods into [-offset * period, (1 - offset) * period)."""
    return v - torch.floor(v / period + offset) * period


def encode(boxes: torch.Tensor, anchors: torch.Tensor) -> torch.Tensor:
    xa, ya, za, la, wa, ha, ra = anchors.unbind(-1)
    xg, yg, zg, lg, wg, hg, rg = boxes.unbind(-1)
    diag = torch.sqrt(la * la + wa * wa)
    return torch.stack([(xg - xa) / diag, (yg - ya) / diag, (zg - za) / ha,
                        torch.log(lg / la), torch.log(wg / wa), torch.log(hg / ha), rg - ra], dim=-1)


def decode(codes: torch.Tensor, anchors: torch.Tensor) -> torch.Tensor:
    xa, ya, za, la, wa, ha, ra = anchors.unbind(-1)
    tx, ty, tz, tl, tw, th, tr = codes.unbind(-1)
    diag = torch.sqrt(la * la + wa * wa)
    return torch.stack([tx * diag + xa, ty * diag + ya, tz * ha + za,
                        torch.exp(tl) * la, torch.exp(tw) * wa, torch.exp(th) * ha, tr + ra], dim=-1)


def direction_target(yaw: torch.Tensor, cfg: Config) -> torch.Tensor:
    bc = cfg.box_coder
    period = 2 * math.pi / bc.num_dir_bins
    rot = limit_period(yaw - bc.dir_offset, 0.0, 2 * math.pi)
    return torch.clamp(torch.floor(rot / period).long(), 0, bc.num_dir_bins - 1)


def apply_direction(yaw: torch.Tensor, dir_label: torch.Tensor, cfg: Config) -> torch.Tensor:
    """Final yaw from the regressed yaw and the direction bin, wrapped into [-pi, pi)."""
    bc = cfg.box_coder
    period = 2 * math.pi / bc.num_dir_bins
    rot = limit_period(yaw - bc.dir_offset, bc.dir_limit_offset, period)
    out = rot + bc.dir_offset + period * dir_label.to(yaw.dtype)
    return limit_period(out, 0.5, 2 * math.pi)
