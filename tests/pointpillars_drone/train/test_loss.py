"""Focal loss against the hand formula; the loss's bookkeeping of positives at inactive sites.

Interpreter: /usr/bin/python3 with Debian's python3-torch, or any python3 with torch >= 1.13.
"""
import math

import torch

from ppdrone.config import tiny_config
from ppdrone.loss import compute_loss, sigmoid_focal_loss, smooth_l1
from ppdrone.targets import Targets


def test_focal_loss_hand_formula():
    for x, t in ((2.0, 1.0), (2.0, 0.0), (-1.5, 1.0), (-1.5, 0.0), (0.0, 1.0), (30.0, 0.0)):
        p = 1 / (1 + math.exp(-x))
        if t == 1.0:
            hand = -0.25 * (1 - p) ** 2 * math.log(p)
        else:
            log_1mp = -(x + math.log1p(math.exp(-x)))  # log(1 - p), exact for large x too
            hand = -0.75 * p ** 2 * log_1mp
        got = float(sigmoid_focal_loss(torch.tensor([x], dtype=torch.float64), torch.tensor([t], dtype=torch.float64),
                                       0.25, 2.0))
        assert abs(got - hand) <= 1e-9 * max(1.0, abs(hand)), (x, t, got, hand)


def test_smooth_l1():
    d = torch.tensor([0.0, 0.05, -0.05, 1.0, -2.0], dtype=torch.float64)
    beta = 1 / 9
    expect = torch.tensor([0.0, 0.5 * 0.05 ** 2 / beta, 0.5 * 0.05 ** 2 / beta, 1 - 0.5 * beta, 2 - 0.5 * beta],
                          dtype=torch.float64)
    assert torch.allclose(smooth_l1(d, beta), expect)


def test_inactive_positives_are_counted_and_ignored():
    cfg = tiny_config()
    a = cfg.num_anchors_per_location()
    h, w = cfg.head_grid()
    n = h * w * a
    labels = torch.zeros(n, dtype=torch.int8)
    pos = torch.tensor([5 * a + 2, 9 * a + 3])  # cells 5 and 9
    labels[pos] = 1
    labels[7 * a] = -1
    tg = Targets(labels=labels, pos_index=pos, box_targets=torch.zeros(2, 7), dir_targets=torch.zeros(2, dtype=torch.long),
                 pos_gt=torch.tensor([0, 1]), stats={"gt": 2, "gt_with_positive": 2})
    sites = torch.tensor([[0, 0, 5], [0, 0, 7]])  # cell 9 is inactive
    logits = torch.zeros(2, a, dtype=torch.float64, requires_grad=True)
    out = {"sites": sites, "site_index": sites[:, 1] * w + sites[:, 2], "cls": logits,
           "box": torch.zeros(2, 7 * a, dtype=torch.float64), "dir": torch.zeros(2, 2 * a, dtype=torch.float64)}
    res = compute_loss(cfg, out, [tg])
    assert res["positives"] == 2 and res["positives_active"] == 1 and res["positives_lost_inactive"] == 1
    assert res["gt_lost_inactive"] == 1
    # cls: at 2 sites x A anchors, minus the one ignored, normalised by 1 positive.
    f_pos = 0.25 * 0.25 * math.log(2)
    f_neg = 0.75 * 0.25 * math.log(2)
    expect = f_pos + (2 * a - 2) * f_neg
    assert abs(float(res["cls_loss"]) - expect) < 1e-9
    assert abs(float(res["dir_loss"]) - math.log(2)) < 1e-9
