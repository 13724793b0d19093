"""Rotated BEV / 3D IoU: hand-computed cases and the vectorised form against Sutherland-Hodgman.

Interpreter: /usr/bin/python3 with Debian's python3-torch, or any python3 with torch >= 1.13.
"""
import math
import random

import pytest
import torch

from ppdrone.iou import (bev_intersection, bev_iou, bev_iou_matrix, iou3d, reference_bev_intersection,
                         reference_bev_iou, reference_iou3d)


def B(x, y, z, l, w, h, yaw):
    return torch.tensor([x, y, z, l, w, h, yaw], dtype=torch.float64)


def close(a, b, tol=1e-12):
    return abs(float(a) - float(b)) <= tol


def test_identical_boxes():
    for yaw in (0.0, 0.3, math.pi / 2, 2.0):
        a = B(1, 2, 0, 2.0, 1.0, 1, yaw)
        assert close(bev_iou(a, a), 1.0)
        assert close(iou3d(a, a), 1.0)


def test_disjoint_and_touching():
    a = B(0, 0, 0, 2, 2, 1, 0)
    assert float(bev_iou(a, B(5, 0, 0, 2, 2, 1, 0.4))) == 0.0
    assert float(bev_iou(a, B(2, 0, 0, 2, 2, 1, 0))) == 0.0  # shares an edge only
    assert float(bev_iou(a, B(2, 2, 0, 2, 2, 1, 0))) == 0.0  # shares a corner only


def test_square_rotated_90_degrees_is_itself():
    a = B(0, 0, 0, 2, 2, 1, 0)
    assert close(bev_iou(a, B(0, 0, 0, 2, 2, 1, math.pi / 2)), 1.0)
    # A 2 x 1 rectangle and the same rotated by 90 degrees: a 1 x 1 overlap, union 3.
    assert close(bev_iou(B(0, 0, 0, 2, 1, 1, 0), B(0, 0, 0, 2, 1, 1, math.pi / 2)), 1.0 / 3.0)


def test_half_overlap():
    # [-1, 1]^2 and [0, 2] x [-1, 1]: intersection 2, union 6.
    assert close(bev_iou(B(0, 0, 0, 2, 2, 1, 0), B(1, 0, 0, 2, 2, 1, 0)), 2.0 / 6.0)
    # Half overlap along y with both rotated by 90 degrees together.
    assert close(bev_iou(B(0, 0, 0, 2, 2, 1, math.pi / 2), B(0, 1, 0, 2, 2, 1, math.pi / 2)), 1.0 / 3.0)


def test_45_degrees_by_hand():
    # Square of side 2 and the same rotated by 45 degrees about its centre: the intersection is
    # a regular octagon with inradius 1, area 8 (sqrt 2 - 1); union = 8 - that.
    octagon = 8 * (math.sqrt(2) - 1)
    a, b = B(0, 0, 0, 2, 2, 1, 0), B(0, 0, 0, 2, 2, 1, math.pi / 4)
    assert close(bev_intersection(a, b), octagon)
    assert close(bev_iou(a, b), octagon / (8 - octagon))
    # Unit-diagonal diamond on a corner: square [0,2]^2 (centre (1,1)) vs a square of side
    # sqrt 2 rotated 45 degrees centred at (0, 0): the overlap is the triangle (0,0),(1,0),(0,1),
    # area 1/2; union = 4 + 2 - 1/2.
    tri = bev_iou(B(1, 1, 0, 2, 2, 1, 0), B(0, 0, 0, math.sqrt(2), math.sqrt(2), 1, math.pi / 4))
    assert close(tri, 0.5 / 5.5)


def test_contained_box():
    assert close(bev_iou(B(0, 0, 0, 4, 4, 1, 0), B(0.5, 0.2, 0, 1, 2, 1, 0.7)), 2.0 / 16.0)


def test_3d_with_z_overlap():
    a = B(0, 0, 0, 2, 2, 2, 0)  # z in [-1, 1]
    b = B(1, 0, 0.5, 2, 2, 2, 0)  # BEV overlap 2, z in [-0.5, 1.5]: overlap 1.5
    inter = 2 * 1.5
    assert close(iou3d(a, b), inter / (8 + 8 - inter))
    assert float(iou3d(a, B(0, 0, 2.0, 2, 2, 2, 0))) == 0.0  # touching in z
    assert close(iou3d(a, B(0, 0, 0, 2, 2, 1, math.pi / 2)), 4.0 / 8.0)
    assert close(reference_iou3d(a.tolist(), b.tolist()), inter / (16 - inter))


def test_vectorised_matches_sutherland_hodgman():
    rnd = random.Random(0)
    a, b = [], []
    for _ in range(3000):
        a.append([rnd.uniform(-2, 2), rnd.uniform(-2, 2), 0, rnd.uniform(0.1, 3), rnd.uniform(0.1, 3), 1,
                  rnd.uniform(-4, 4)])
        b.append([rnd.uniform(-2, 2), rnd.uniform(-2, 2), 0, rnd.uniform(0.1, 3), rnd.uniform(0.1, 3), 1,
                  rnd.uniform(-4, 4)])
    # Degenerate alignments too: equal yaws, 90-degree multiples, shared centres.
    for i in range(300):
        a[i][6] = b[i][6] = rnd.choice([0.0, math.pi / 2, math.pi, 0.5])
        if i % 3 == 0:
            b[i][0], b[i][1] = a[i][0], a[i][1]
    ta, tb = torch.tensor(a, dtype=torch.float64), torch.tensor(b, dtype=torch.float64)
    v = bev_iou(ta, tb)
    ref = torch.tensor([reference_bev_iou(x, y) for x, y in zip(a, b)], dtype=torch.float64)
    assert (ref > 0).sum() > 1000
    assert torch.max(torch.abs(v - ref)) < 1e-12
    m = bev_iou_matrix(ta[:20], tb[:30])
    assert m.shape == (20, 30)
    assert close(m[3, 7], reference_bev_iou(a[3], b[7]))


def test_float32_is_close():
    a, b = B(0, 0, 0, 2, 2, 1, 0.3), B(0.7, 0.2, 0, 1.5, 2.5, 1, -0.4)
    assert abs(float(bev_iou(a.float(), b.float())) - reference_bev_iou(a.tolist(), b.tolist())) < 1e-6
    assert reference_bev_intersection(a.tolist(), b.tolist()) > 0
