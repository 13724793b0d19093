"""Box coder.

Interpreter: /usr/bin/python3 with Debian's python3-torch, or any python3 with torch >= 1.13.
"""
import math

import torch

from ppdrone.box_coder import apply_direction, decode, direction_target, encode, limit_period
from ppdrone.config import default_config


def random_boxes(n, seed):
    g = torch.Generator().manual_seed(seed)
    r = lambda lo, hi: lo + (hi - lo) * torch.rand(n, generator=g, dtype=torch.float64)  # noqa: E731
    return torch.stack([r(0, 80), r(-40, 40), r(-10, 10), r(0.2, 3), r(0.2, 3), r(0.05, 2), r(-4, 4)], dim=1)


def test_encode_decode_round_trip():
    boxes, anchors = random_boxes(1000, 1), random_boxes(1000, 2)
    codes = encode(boxes, anchors)
    assert torch.allclose(decode(codes, anchors), boxes, rtol=0, atol=1e-12)
    # The residuals are the documented ones.
    diag = torch.sqrt(anchors[:, 3] ** 2 + anchors[:, 4] ** 2)
    assert torch.allclose(codes[:, 0], (boxes[:, 0] - anchors[:, 0]) / diag)
    assert torch.allclose(codes[:, 2], (boxes[:, 2] - anchors[:, 2]) / anchors[:, 5])
    assert torch.allclose(codes[:, 5], torch.log(boxes[:, 5] / anchors[:, 5]))


def test_direction_bin_recovers_yaw():
    cfg = default_config()
    yaw = torch.linspace(-6.5, 6.5, 1001, dtype=torch.float64)
    bins = direction_target(yaw, cfg)
    # A regressed yaw that is right only modulo pi (what the sin-difference trains).
    flipped = yaw + math.pi * (torch.arange(yaw.numel(), dtype=torch.float64) % 2)
    out = apply_direction(flipped, bins, cfg)
    assert torch.all(out >= -math.pi) and torch.all(out < math.pi)
    assert torch.allclose(torch.remainder(out - yaw + math.pi, 2 * math.pi) - math.pi,
                          torch.zeros_like(yaw), atol=1e-9)
    assert direction_target(torch.tensor([math.pi / 2]), cfg).item() == 0
    assert direction_target(torch.tensor([-math.pi / 2]), cfg).item() == 1


def test_limit_period():
    v = torch.tensor([-7.0, -0.1, 0.0, 3.0, 7.0], dtype=torch.float64)
    out = limit_period(v, 0.0, math.pi)
    assert torch.all(out >= 0) and torch.all(out < math.pi)
    k = (out - v) / math.pi
    assert torch.allclose(k, torch.round(k), atol=1e-12)
