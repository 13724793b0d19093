"""Rotated BEV NMS against a brute-force reference built on the Sutherland-Hodgman IoU.

Interpreter: /usr/bin/python3 with Debian's python3-torch, or any python3 with torch >= 1.13.
"""
import random

import torch

from ppdrone.iou import reference_bev_iou
from ppdrone.nms import nms_bev


def brute_force_nms(boxes, scores, thr):
    order = sorted(range(len(boxes)), key=lambda i: (-scores[i], i))
    keep = []
    for i in order:
        if all(reference_bev_iou(boxes[i], boxes[k]) <= thr for k in keep):
            keep.append(i)
    return keep


def test_nms_matches_brute_force():
    rnd = random.Random(1)
    for trial in range(6):
        n = 80
        centres = [(rnd.uniform(0, 10), rnd.uniform(-5, 5)) for _ in range(8)]
        boxes, scores = [], []
        for i in range(n):
            cx, cy = rnd.choice(centres)
            boxes.append([cx + rnd.gauss(0, 0.4), cy + rnd.gauss(0, 0.4), rnd.uniform(-2, 2),
                          rnd.uniform(0.5, 2), rnd.uniform(0.5, 2), 1.0, rnd.uniform(-3.2, 3.2)])
            scores.append(round(rnd.random(), 2))  # rounding makes ties: order by index
        for thr in (0.0, 0.1, 0.3, 0.6):
            got = nms_bev(torch.tensor(boxes, dtype=torch.float64), torch.tensor(scores, dtype=torch.float64), thr)
            assert got.tolist() == brute_force_nms(boxes, scores, thr), (trial, thr)


def test_nms_empty_and_single():
    assert nms_bev(torch.zeros(0, 7), torch.zeros(0), 0.1).numel() == 0
    assert nms_bev(torch.tensor([[0, 0, 0, 1, 1, 1, 0.0]]), torch.tensor([0.5]), 0.1).tolist() == [0]
