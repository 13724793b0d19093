"""Target assignment: ground-truth boxes -> anchor labels, box residuals and direction bins.

Interpreter: any python3 with torch >= 1.13.

A GT box belongs to the layer holding its centre z (anchors.anchor_layer_of_z) and is matched
only to that layer's anchors (the paper's per-layer classes drone_0 .. drone_{L-1}): to the
anchors of every other layer it is simply not there. For an anchor, IoU is the rotated BEV
IoU with the GTs of its own layer:
  positive   max IoU >= matched_threshold (0.4), or it is (one of) a GT's best anchor(s)
             (highest IoU over that GT's layer, IoU > 0) when force_best_anchor is set;
  negative   max IoU <  unmatched_threshold (0.35) and not forced;
  ignored    otherwise.
A GT whose centre is outside all layers cannot be matched; it is counted
(gt_out_of_layers), never silently lost.

Hard cases (drones with fewer than data.min_points returns, e.g. mostly occluded) are passed
as ignore boxes: they make no positives, but every anchor of their layer that would not be a
negative for them as a GT (BEV IoU >= unmatched_threshold, or their best anchor) is ignored
instead of negative, unless a real GT makes it positive. So the network is neither rewarded
nor punished for firing on them, as the evaluation neither counts nor charges them.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict

import torch

from .anchors import anchor_layer_of_z
from .box_coder import direction_target, encode
from .config import Config
from .iou import bev_iou


@dataclass
class Targets:
    labels: torch.Tensor  # (N,) int8: 1 positive, 0 negative, -1 ignored; N = H W A
    pos_index: torch.Tensor  # (K,) long flat anchor indices of the positives
    box_targets: torch.Tensor  # (K, 7) encoded residuals
    dir_targets: torch.Tensor  # (K,) long direction bins
    pos_gt: torch.Tensor  # (K,) long GT of each positive
    stats: Dict[str, int] = field(default_factory=dict)

    _TENSORS = ("labels", "pos_index", "box_targets", "dir_targets", "pos_gt")

    def pin_memory(self) -> "Targets":
        """Page-locked copies (DataLoader(pin_memory=True) calls this), so that the copy to
        the GPU can be asynchronous instead of a stream synchronisation."""
        return Targets(**{k: getattr(self, k).pin_memory() for k in self._TENSORS}, stats=self.stats)

    def to(self, device, non_blocking: bool = False) -> "Targets":
        return Targets(**{k: getattr(self, k).to(device, non_blocking=non_blocking) for k in self._TENSORS},
                       stats=self.stats)


class TargetAssigner:
    def __init__(self, cfg: Config, anchors: torch.Tensor):
        """anchors: (H, W, A, 7) from anchors.make_anchors."""
        self.cfg = cfg
        h, w, a, _ = anchors.shape
        self.shape = (h, w, a)
        self.anchors = anchors.reshape(-1, 7).to(torch.float64)
        r = len(cfg.anchors.rotations_deg)
        self.num_layers = a // r
        la, wa = cfg.anchors.size[0], cfg.anchors.size[1]
        self.anchor_radius = 0.5 * (la * la + wa * wa) ** 0.5
        # The anchor centres' columns (x) and rows (y): make_anchors puts every anchor of a
        # cell at the cell centre, so a box's candidates are a window of cells found by
        # searchsorted instead of a distance test over all H W R anchors of its layer.
        grid = anchors.to(torch.float64).reshape(h, w, a, 7)
        self.col_x = grid[0, :, 0, 0].contiguous()
        self.row_y = grid[:, 0, 0, 1].contiguous()
        self.num_rotations = r
        self.a = a
        self.w = w

    def _candidates(self, box: torch.Tensor, layer: int):
        """Flat indices (ascending) and BEV IoU of the anchors of `layer` that can overlap box:
        those whose bounding circle meets the box's (the same test, on the same float64 values,
        as over the whole layer; the cells outside the window fail it)."""
        reach = self.anchor_radius + 0.5 * float(torch.sqrt(box[3] ** 2 + box[4] ** 2))
        bx, by = float(box[0]), float(box[1])
        c0 = int(torch.searchsorted(self.col_x, torch.tensor(bx - reach, dtype=torch.float64)))
        c1 = int(torch.searchsorted(self.col_x, torch.tensor(bx + reach, dtype=torch.float64), right=True))
        r0 = int(torch.searchsorted(self.row_y, torch.tensor(by - reach, dtype=torch.float64)))
        r1 = int(torch.searchsorted(self.row_y, torch.tensor(by + reach, dtype=torch.float64), right=True))
        # One more cell each side: the circle test below decides, whatever the rounding of
        # the window's bounds.
        c0, c1 = max(0, c0 - 1), min(self.col_x.numel(), c1 + 1)
        r0, r1 = max(0, r0 - 1), min(self.row_y.numel(), r1 + 1)
        if c1 <= c0 or r1 <= r0:
            return torch.zeros(0, dtype=torch.long), torch.zeros(0, dtype=torch.float64)
        xs, ys = self.col_x[c0:c1], self.row_y[r0:r1]
        near = (xs[None, :] - box[0]) ** 2 + (ys[:, None] - box[1]) ** 2 < reach * reach  # (rows, cols)
        yy, xx = torch.nonzero(near, as_tuple=True)  # raster order
        cells = (yy + r0) * self.w + (xx + c0)
        rot = torch.arange(self.num_rotations)
        cand = (cells[:, None] * self.a + layer * self.num_rotations + rot[None, :]).reshape(-1)
        if cand.numel() == 0:
            return cand, torch.zeros(0, dtype=torch.float64)
        anc = self.anchors[cand]
        return cand, bev_iou(anc, box.expand_as(anc))

    def assign(self, gt_boxes: torch.Tensor, ignore_boxes: torch.Tensor = None) -> Targets:
        """Only anchors near a box can be anything but negative, so the matching runs on the
        union U of the boxes' candidates; every other anchor is a negative (max IoU 0)."""
        cfg = self.cfg.anchors
        n = self.anchors.shape[0]
        gt = gt_boxes.to(torch.float64).reshape(-1, 7)
        ign = ignore_boxes.to(torch.float64).reshape(-1, 7) if ignore_boxes is not None else gt.new_zeros(0, 7)
        layers = anchor_layer_of_z(gt[:, 2], self.cfg) if len(gt) else torch.zeros(0, dtype=torch.long)
        ign_layers = anchor_layer_of_z(ign[:, 2], self.cfg) if len(ign) else torch.zeros(0, dtype=torch.long)
        gt_cands = [self._candidates(gt[g], int(layers[g])) if int(layers[g]) >= 0 else None
                    for g in range(gt.shape[0])]
        ign_cands = [self._candidates(ign[g], int(ign_layers[g])) if int(ign_layers[g]) >= 0 else None
                     for g in range(ign.shape[0])]
        parts = [c[0] for c in gt_cands + ign_cands if c is not None]
        U = torch.unique(torch.cat(parts)) if parts else torch.zeros(0, dtype=torch.long)  # sorted
        m = U.numel()
        max_iou = torch.zeros(m, dtype=torch.float64)
        best_gt = torch.full((m,), -1, dtype=torch.long)
        forced = torch.zeros(m, dtype=torch.bool)
        forced_gt = torch.full((m,), -1, dtype=torch.long)
        gt_without_overlap = 0
        for g, c in enumerate(gt_cands):
            if c is None:
                continue
            cand, iou = c
            if cand.numel() == 0:
                gt_without_overlap += 1
                continue
            at = torch.searchsorted(U, cand)
            better = iou > max_iou[at]
            max_iou[at[better]] = iou[better]
            best_gt[at[better]] = g
            top = iou.max()
            if top <= 0:
                gt_without_overlap += 1
                continue
            if cfg.force_best_anchor:
                winners = at[iou == top]
                forced[winners] = True
                forced_gt[winners] = g
        label_u = torch.full((m,), -1, dtype=torch.int8)
        label_u[max_iou < cfg.unmatched_threshold] = 0
        ignored_by_hard = torch.zeros(m, dtype=torch.bool)
        for c in ign_cands:
            if c is None:
                continue
            cand, iou = c
            if cand.numel() == 0 or float(iou.max()) <= 0:
                continue
            hit = (iou >= cfg.unmatched_threshold) | ((iou == iou.max()) if cfg.force_best_anchor else False)
            ignored_by_hard[torch.searchsorted(U, cand[hit])] = True
        label_u[ignored_by_hard & (label_u == 0)] = -1
        pos_u = (max_iou >= cfg.matched_threshold) | forced
        label_u[pos_u] = 1
        labels = torch.zeros(n, dtype=torch.int8)  # negative: no box reaches these anchors
        labels[U] = label_u
        sel = torch.nonzero(pos_u, as_tuple=False).squeeze(1)
        pos_index = U[sel]
        pos_gt = torch.where(forced[sel] & (max_iou[sel] < cfg.matched_threshold), forced_gt[sel], best_gt[sel])
        matched = gt[pos_gt] if len(pos_gt) else torch.zeros(0, 7, dtype=torch.float64)
        box_targets = encode(matched, self.anchors[pos_index]).to(torch.float32)
        dir_targets = direction_target(matched[:, 6], self.cfg)
        gt_with_pos = int(torch.unique(pos_gt).numel())
        stats = {
            "gt": int(gt.shape[0]),
            "gt_out_of_layers": int((layers < 0).sum()) if len(gt) else 0,
            "gt_without_overlap": gt_without_overlap,
            "gt_with_positive": gt_with_pos,
            "positives": int(pos_index.numel()),
            "forced_positives": int((forced & (max_iou < cfg.matched_threshold)).sum()),
            "negatives": int(n - m + int((label_u == 0).sum())),
            "hard_boxes": int(ign.shape[0]),
            "ignored_by_hard": int((ignored_by_hard & (label_u == -1)).sum()),
        }
        return Targets(labels=labels, pos_index=pos_index, box_targets=box_targets,
                       dir_targets=dir_targets, pos_gt=pos_gt, stats=stats)
