"""Where a model's scores sit: validation P/R/F1 at several score thresholds, and the best
score of the anchors near each drone (its own altitude layer, and any layer).

Interpreter: any python3 with torch >= 1.13 (Debian's /usr/bin/python3 works on the CPU).

    python3 -m ppdrone.score_diagnostics --weights W.safetensors --twinset DIR [--val-frames 80]
        [--thresholds 0.05 0.1 0.15 0.2 0.3 0.5] [--no-intensity]

The validation frames are those of training (ppdrone.train's split of the twinset, epoch-0
composition); the network config comes from the weights file. "Near" a drone: an anchor
centre within 0.5 m of the box centre in bird's-eye view (and, for its own layer, within 0.5 m
in z), counted only for drones with >= data.min_points returns whose box lies inside the point
cloud range. A model whose best own-layer score is below its best any-layer score puts drones
in the wrong altitude layer (BEV NMS then keeps the wrong one).
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np
import torch

from .anchors import make_anchors
from .config import Config
from .data_synthetic import collate
from .export import load_model
from .metrics import summarize
from .nms import postprocess
from .safetensors_io import load_file
from .train import EVAL_KEYS, add_threshold_counts, at_threshold, make_datasets


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--weights", required=True)
    ap.add_argument("--twinset", required=True)
    ap.add_argument("--val-frames", type=int, default=0, help="0: one per validation background")
    ap.add_argument("--thresholds", type=float, nargs="+", default=[0.05, 0.1, 0.15, 0.2, 0.3, 0.5])
    args = ap.parse_args(argv)
    _, meta = load_file(args.weights)
    cfg = Config.from_json(meta["config"])
    cfg.data.twinset, cfg.data.val_frames = args.twinset, args.val_frames
    cfg.data.hard_negatives, cfg.data.hard_negative_share = "", 0.0  # the weights' training option, not needed here
    model = load_model(args.weights)
    _, val, _ = make_datasets(cfg, 4)
    if val is None:
        print(f"{args.twinset}: no validation split", file=sys.stderr)
        return 2
    val.with_targets = False
    anchors = make_anchors(cfg, dtype=torch.float32)
    ts = sorted(args.thresholds)
    low = at_threshold(cfg, ts[0])
    counts = {t: {k: 0 for k in EVAL_KEYS} for t in ts}
    own, anyl = [], []
    r = cfg.pillars.point_cloud_range
    with torch.no_grad():
        for i in range(len(val)):
            batch = collate([val[i]])
            out = model(batch["features"], batch["num_points"], batch["coords"], batch["batch_size"])
            add_threshold_counts(counts, postprocess(low, out, anchors, 1)[0], batch["boxes"][0],
                                 batch["gt_points"][0], cfg)
            sc = torch.sigmoid(out["cls"])
            h, w = int(out["head_grid"][0]), int(out["head_grid"][1])
            ctr = anchors.reshape(h, w, sc.shape[1], 7)[out["sites"][:, 1], out["sites"][:, 2]]
            for g, box in enumerate(batch["boxes"][0]):
                if batch["gt_points"][0][g] < cfg.data.min_points:
                    continue
                if not (r[0] + 0.8 < box[0] < r[3] - 0.8 and r[1] + 0.8 < box[1] < r[4] - 0.8
                        and r[2] + 0.5 < box[2] < r[5] - 0.5):
                    continue
                bev = (ctr[..., :2] - box[:2]).norm(dim=-1) < 0.5
                same = bev & ((ctr[..., 2] - box[2]).abs() < 0.5)
                own.append(float(sc[same].max()) if same.any() else 0.0)
                anyl.append(float(sc[bev].max()) if bev.any() else 0.0)
    rows = []
    for t in ts:
        s = summarize(counts[t])
        rows.append({"threshold": t, **{k: counts[t][k] for k in ("tp", "fp", "fn")},
                     **{k: (round(v, 3) if v is not None else None) for k, v in s.items()}})
        print(json.dumps(rows[-1]))
    q = [10, 25, 50, 75, 90]
    summary = {"drones": len(own),
               "own_layer_best_score_percentiles": dict(zip(map(str, q), np.percentile(own, q).round(3).tolist())) if own else None,
               "any_layer_best_score_percentiles": dict(zip(map(str, q), np.percentile(anyl, q).round(3).tolist())) if anyl else None,
               "share_where_another_layer_scores_higher": round(float(np.mean(np.asarray(anyl) > np.asarray(own))), 3) if own else None}
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
