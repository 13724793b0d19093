"""Post-processing: decode the head outputs, score threshold, rotated BEV NMS.

Interpreter: any python3 with torch >= 1.13.

The exact rules (the C++ decoder must follow them for identical detections):
  1. At every active head site and anchor a: score = sigmoid(cls logit); box = decode(box
     residuals, anchor); direction bin = argmax of the 2 dir logits (a tie gives bin 0);
     yaw = apply_direction(yaw, bin), wrapped into [-pi, pi).
  2. Keep candidates with score >= score_threshold.
  3. Order by descending score, ties by ascending candidate index (candidate index = row
     of the site in raster order * A + a), i.e. a stable sort; keep the first nms_pre_max.
  4. Greedy NMS across all layers (class-agnostic, BEV): take the next unsuppressed box,
     suppress every later box whose rotated BEV IoU with it is > nms_iou_threshold.
  5. At most max_detections boxes, in that order.
Output rows: x, y, z, l, w, h, yaw, score, layer, anchor index a.
"""
from __future__ import annotations

from typing import Dict, List

import torch

from .box_coder import apply_direction, decode
from .config import Config
from .iou import bev_iou


def nms_bev(boxes: torch.Tensor, scores: torch.Tensor, iou_threshold: float) -> torch.Tensor:
    """Greedy rotated BEV NMS; returns kept indices into boxes, highest score first."""
    if boxes.shape[0] == 0:
        return torch.zeros(0, dtype=torch.long, device=boxes.device)
    order = torch.sort(scores, descending=True, stable=True).indices
    b = boxes[order]
    suppressed = torch.zeros(b.shape[0], dtype=torch.bool, device=boxes.device)
    keep: List[int] = []
    for i in range(b.shape[0]):
        if bool(suppressed[i]):
            continue
        keep.append(i)
        if i + 1 < b.shape[0]:
            iou = bev_iou(b[i].expand(b.shape[0] - i - 1, 7), b[i + 1:])
            suppressed[i + 1:] |= iou > iou_threshold
    return order[torch.tensor(keep, dtype=torch.long, device=boxes.device)]


def decode_sites(cfg: Config, out: Dict[str, torch.Tensor], anchors: torch.Tensor):
    """All anchors at the active sites: boxes (M A, 7), scores (M A,), layer (M A,), a (M A,),
    frame (M A,), in candidate-index order."""
    a = cfg.num_anchors_per_location()
    h, w = cfg.head_grid()
    r = len(cfg.anchors.rotations_deg)
    site_b = out["sites"][:, 0]
    cell = out["site_index"] - site_b * h * w
    anc = anchors.reshape(h * w, a, 7).to(out["box"].device, out["box"].dtype)[cell]  # (M, A, 7)
    boxes = decode(out["box"].reshape(-1, a, 7), anc)
    dir_logits = out["dir"].reshape(-1, a, cfg.box_coder.num_dir_bins)
    dir_label = (dir_logits[..., 1] > dir_logits[..., 0]).long()  # tie -> bin 0
    yaw = apply_direction(boxes[..., 6], dir_label, cfg)
    boxes = torch.cat([boxes[..., :6], yaw[..., None]], dim=-1)
    scores = torch.sigmoid(out["cls"])
    anchor_a = torch.arange(a, device=boxes.device).expand(boxes.shape[0], a)
    return (boxes.reshape(-1, 7), scores.reshape(-1), (anchor_a // r).reshape(-1), anchor_a.reshape(-1),
            site_b[:, None].expand(-1, a).reshape(-1))


def postprocess(cfg: Config, out: Dict[str, torch.Tensor], anchors: torch.Tensor, batch_size: int) -> List[torch.Tensor]:
    """Detections per frame: (K, 10) rows x, y, z, l, w, h, yaw, score, layer, a."""
    pc = cfg.post
    boxes, scores, layer, anchor_a, frame = decode_sites(cfg, out, anchors)
    result = []
    for b in range(batch_size):
        sel = torch.nonzero((frame == b) & (scores >= pc.score_threshold), as_tuple=False).squeeze(1)
        order = torch.sort(scores[sel], descending=True, stable=True).indices[: pc.nms_pre_max]
        sel = sel[order]
        keep = nms_bev(boxes[sel], scores[sel], pc.nms_iou_threshold)[: pc.max_detections]
        k = sel[keep]
        result.append(torch.cat([boxes[k], scores[k, None], layer[k, None].to(boxes.dtype),
                                 anchor_a[k, None].to(boxes.dtype)], dim=1))
    return result
