"""The matcher: a GT matches only its own layer's anchors, by BEV IoU, 0.4 / 0.35, best anchor forced.

Interpreter: /usr/bin/python3 with Debian's python3-torch, or any python3 with torch >= 1.13.
"""
import torch

from ppdrone.anchors import make_anchors
from ppdrone.config import tiny_config
from ppdrone.targets import TargetAssigner


def setup():
    cfg = tiny_config()
    anchors = make_anchors(cfg, dtype=torch.float64)
    return cfg, anchors, TargetAssigner(cfg, anchors)


def layer_of_flat(cfg, idx):
    return (idx % cfg.num_anchors_per_location()) // 2


def test_box_matches_only_its_own_layer():
    cfg, anchors, assigner = setup()
    h, w, a, _ = anchors.shape
    # A GT exactly equal to the yaw-0 anchor of layer 2 at cell (10, 20).
    gt = anchors[10, 20, 2 * 2].clone()[None]
    t = assigner.assign(gt)
    pos = t.pos_index
    assert pos.numel() >= 1
    assert torch.all(layer_of_flat(cfg, pos) == 2)
    exact = (10 * w + 20) * a + 4
    assert exact in pos.tolist()
    # The yaw-90 anchor of the same square cell overlaps completely too (1.6 x 1.6).
    assert exact + 1 in pos.tolist()
    # Anchors of other layers at the same cell are negatives, not ignored.
    for other in range(cfg.anchors.num_layers):
        if other != 2:
            assert int(t.labels[(10 * w + 20) * a + 2 * other]) == 0
    # The residuals of the exact anchor are zero.
    k = pos.tolist().index(exact)
    assert torch.allclose(t.box_targets[k], torch.zeros(7), atol=1e-6)


def test_thresholds_and_ignore_band():
    cfg, anchors, assigner = setup()
    h, w, a, _ = anchors.shape
    base = anchors[30, 30, 0].clone()
    # Shift along x so that IoU with the anchor at (30, 30) is in the ignore band [0.35, 0.4).
    # 1.6 x 1.6 squares shifted by d: IoU = (1.6 - d) / (1.6 + d); 0.375 -> d = 0.7273.
    d = 1.6 * (1 - 0.375) / (1 + 0.375)
    gt = base.clone()
    gt[0] += d
    t = assigner.assign(gt[None])
    idx = (30 * w + 30) * a
    # That anchor is not the best one (the cells to the right overlap more).
    assert int(t.labels[idx]) == -1
    # IoU >= 0.4: shift by 0.2 -> (1.4 / 1.8) = 0.78: positive.
    gt2 = base.clone()
    gt2[0] += 0.2
    t2 = assigner.assign(gt2[None])
    assert int(t2.labels[idx]) == 1
    # Far anchors of the same layer are negative.
    assert int(t2.labels[(0 * w + 0) * a]) == 0


def test_small_box_gets_its_best_anchor_forced():
    cfg, anchors, assigner = setup()
    gt = torch.tensor([[5.0, 1.0, 0.2, 0.5, 0.7, 0.1, 0.3]], dtype=torch.float64)  # IoU < 0.35 everywhere
    t = assigner.assign(gt)
    assert t.stats["positives"] >= 1 and t.stats["forced_positives"] == t.stats["positives"]
    layer = int((0.2 - cfg.layer_bottom()) // 1.0)
    assert torch.all(layer_of_flat(cfg, t.pos_index) == layer)


def test_out_of_layer_box_is_counted():
    cfg, anchors, assigner = setup()
    gt = torch.tensor([[5.0, 1.0, 3.6, 1.6, 1.6, 1.0, 0.0], [5.0, 1.0, 0.0, 1.6, 1.6, 1.0, 0.0]], dtype=torch.float64)
    t = assigner.assign(gt)
    assert t.stats["gt_out_of_layers"] == 1
    assert t.stats["gt_with_positive"] == 1
    assert torch.all(t.pos_gt == 1)


def test_hard_boxes_turn_negatives_into_ignored_but_keep_real_positives():
    cfg, anchors, assigner = setup()
    h, w, a, _ = anchors.shape
    real = anchors[10, 20, 2 * 2].clone()[None]  # layer 2 at cell (10, 20)
    hard = anchors[30, 40, 3 * 2].clone()[None]  # layer 3 at cell (30, 40)
    hard[0, 0] += 0.1
    plain = assigner.assign(real)
    t = assigner.assign(real, ignore_boxes=hard)
    assert torch.equal(t.pos_index, plain.pos_index)  # no positives from the hard box
    as_gt = assigner.assign(torch.cat([real, hard]))
    hard_pos = [k for k in as_gt.pos_index.tolist() if k not in set(plain.pos_index.tolist())]
    assert hard_pos and all(int(t.labels[k]) == -1 for k in hard_pos)
    # Exactly the anchors a GT there would not make negative are ignored: compare label by label.
    changed = torch.nonzero(t.labels != plain.labels).squeeze(1)
    assert set(changed.tolist()) == set(torch.nonzero((as_gt.labels != 0) & (plain.labels == 0)).squeeze(1).tolist())
    assert all(int(plain.labels[k]) == 0 and int(t.labels[k]) == -1 for k in changed.tolist())
    assert t.stats["hard_boxes"] == 1 and t.stats["ignored_by_hard"] == changed.numel()
    # A hard box on top of a real GT does not remove the real GT's positives.
    both = assigner.assign(real, ignore_boxes=real.clone())
    assert torch.equal(both.pos_index, plain.pos_index)


def dense_reference(cfg, anchors, gt, ign):
    """Brute force: every GT (and hard box) against every anchor of its layer, no candidate
    window; the rules of the module docstring written out on the full anchor set."""
    from ppdrone.anchors import anchor_layer_of_z
    from ppdrone.iou import bev_iou
    ac = cfg.anchors
    flat = anchors.reshape(-1, 7)
    n = flat.shape[0]
    layer_of = (torch.arange(n) % cfg.num_anchors_per_location()) // len(ac.rotations_deg)
    max_iou = torch.zeros(n, dtype=torch.float64)
    best = torch.full((n,), -1, dtype=torch.long)
    forced = torch.zeros(n, dtype=torch.bool)
    forced_gt = torch.full((n,), -1, dtype=torch.long)

    def layer_ious(box):
        """(every anchor of box's layer, their BEV IoU with it), or None out of the layers."""
        layer = int(anchor_layer_of_z(box[None, 2], cfg)[0])
        if layer < 0:
            return None
        idx = torch.nonzero(layer_of == layer).squeeze(1)
        return idx, bev_iou(flat[idx], box.expand(idx.numel(), 7))

    for g in range(gt.shape[0]):
        hit = layer_ious(gt[g])
        if hit is None:
            continue
        idx, iou = hit
        better = iou > max_iou[idx]
        max_iou[idx[better]] = iou[better]
        best[idx[better]] = g
        if iou.max() > 0 and ac.force_best_anchor:
            w = idx[iou == iou.max()]
            forced[w] = True
            forced_gt[w] = g
    labels = torch.full((n,), -1, dtype=torch.int8)
    labels[max_iou < ac.unmatched_threshold] = 0
    hard = torch.zeros(n, dtype=torch.bool)
    for g in range(ign.shape[0]):
        hit = layer_ious(ign[g])
        if hit is None:
            continue
        idx, iou = hit
        if iou.max() <= 0:
            continue
        hard[idx[(iou >= ac.unmatched_threshold) | (iou == iou.max())]] = True
    labels[hard & (labels == 0)] = -1
    pos = (max_iou >= ac.matched_threshold) | forced
    labels[pos] = 1
    pi = torch.nonzero(pos).squeeze(1)
    pg = torch.where(forced[pi] & (max_iou[pi] < ac.matched_threshold), forced_gt[pi], best[pi])
    return labels, pi, pg


def test_windowed_matching_equals_the_brute_force_over_every_anchor():
    """The assigner looks only at a window of cells around each box; on random scenes (boxes
    anywhere, partly outside the grid, out of the layers, overlapping, tiny and large, hard
    cases among them) its labels, positives and their GTs equal a brute-force match against every
    anchor of the box's layer. Seed printed."""
    import random
    seed = random.randrange(2 ** 31)
    print(f"seed {seed}")
    rng = torch.Generator().manual_seed(seed)
    cfg, anchors, assigner = setup()
    r = cfg.pillars.point_cloud_range
    total_pos = 0
    for scene in range(12):
        def boxes(k):
            b = torch.empty(k, 7, dtype=torch.float64)
            b[:, 0] = r[0] - 2 + torch.rand(k, generator=rng, dtype=torch.float64) * (r[3] - r[0] + 4)
            b[:, 1] = r[1] - 2 + torch.rand(k, generator=rng, dtype=torch.float64) * (r[4] - r[1] + 4)
            b[:, 2] = r[2] - 1 + torch.rand(k, generator=rng, dtype=torch.float64) * (r[5] - r[2] + 2)
            b[:, 3:5] = 0.3 + torch.rand(k, 2, generator=rng, dtype=torch.float64) * 2.5
            b[:, 5] = 1.0
            b[:, 6] = (torch.rand(k, generator=rng, dtype=torch.float64) - 0.5) * 6.3
            return b
        gt, ign = boxes(1 + scene % 5), boxes(scene % 3)
        if scene % 4 == 0 and gt.shape[0] > 1:
            gt[1, :3] = gt[0, :3] + 0.2  # two GTs competing for the same anchors
        t = assigner.assign(gt.float(), ignore_boxes=ign.float())
        labels, pi, pg = dense_reference(cfg, anchors, gt.float().double(), ign.float().double())
        assert torch.equal(t.labels, labels), scene
        assert torch.equal(t.pos_index, pi), scene
        assert torch.equal(t.pos_gt, pg), scene
        assert t.stats["negatives"] == int((labels == 0).sum())
        assert t.stats["positives"] == int(pi.numel())
        total_pos += int(pi.numel())
    assert total_pos > 0  # the scenes do make positives to compare
