"""Anchors.

Interpreter: /usr/bin/python3 with Debian's python3-torch, or any python3 with torch >= 1.13.
"""
import math

import torch

from ppdrone.anchors import anchor_layer_index, anchor_layer_of_z, make_anchors
from ppdrone.config import default_config


def test_default_layers_heights_count_and_yaws():
    cfg = default_config()
    assert cfg.grid_size() == [504, 504]
    assert cfg.head_grid() == [252, 252]
    assert cfg.layer_centers() == [-10.0 + l for l in range(21)]
    a = make_anchors(cfg, dtype=torch.float64)
    assert a.shape == (252, 252, 42, 7)
    assert cfg.num_anchors_per_location() == 42
    assert a.reshape(-1, 7).shape[0] == 252 * 252 * 42
    z = a[0, 0, :, 2]
    for layer in range(21):
        assert z[2 * layer] == z[2 * layer + 1] == -10.0 + layer
    assert torch.allclose(a[0, 0, 0::2, 6], torch.zeros(21, dtype=torch.float64))
    assert torch.allclose(a[0, 0, 1::2, 6], torch.full((21,), math.pi / 2, dtype=torch.float64))
    assert torch.all(a[..., 3] == 1.6) and torch.all(a[..., 4] == 1.6) and torch.all(a[..., 5] == 1.0)
    # Cell centres of the stride-2 grid: x along columns, y along rows.
    assert math.isclose(float(a[0, 0, 0, 0]), 0.16) and math.isclose(float(a[0, 0, 0, 1]), -40.32 + 0.16)
    assert math.isclose(float(a[0, 5, 0, 0]), 0.16 + 5 * 0.32)
    assert math.isclose(float(a[7, 0, 0, 1]), -40.32 + 0.16 + 7 * 0.32)
    assert math.isclose(float(a[-1, -1, 0, 0]), 80.64 - 0.16)
    assert anchor_layer_index(cfg).tolist() == [a // 2 for a in range(42)]


def test_layer_of_z():
    cfg = default_config()
    z = torch.tensor([-10.5, -10.0, -9.5001, -9.5, -0.5, 0.0, 0.4999, 10.49, 10.5, -10.51, 50.0])
    assert anchor_layer_of_z(z, cfg).tolist() == [0, 0, 0, 1, 10, 10, 10, 20, -1, -1, -1]
