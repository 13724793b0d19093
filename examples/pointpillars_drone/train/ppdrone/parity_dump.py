#!/usr/bin/env python3
"""Writes a parity fixture for the C++ detector: random-weight model, frames, reference outputs.

Interpreter: any python3 with torch >= 1.13 (/usr/bin/python3 with Debian's python3-torch in CI).

  python3 -m ppdrone.parity_dump --out DIR [--tiny] [--frames 3] [--seed 7] [--config cfg.json]

DIR/model.safetensors       the model (F32), config in its metadata
DIR/frame{i}.bin            frame i's points: N x 4 little-endian float32 (x, y, z, intensity)
DIR/reference.safetensors   per frame i (metadata "frames" = count):
  frame{i}.points          (N, 4) F32, the same points
  frame{i}.pillar_coords   (P, 2) I32 (iy, ix), raster order    frame{i}.pillar_counts (P,) I32
  frame{i}.pillar_stats    (7,) I64 points_in, points_out_of_range, points_over_pillar_limit,
                           pillars_over_limit, points_in_dropped_pillars, points_used, pillars
  frame{i}.pfn             (P, C) F32 pillar features after the PFN (max over real points)
  frame{i}.sites           (M, 2) I32 (y, x) active head sites, raster order
  frame{i}.cls / .box / .dir  (M, A) / (M, 7 A) / (M, 2 A) F32 raw head outputs at those sites
  frame{i}.detections      (K, 10) F32 after decode + threshold + NMS (nms.py's rules)
The reference is computed in float64 (the model cast to double) and stored as float32, so
it is as exact as float32 allows; compare the C++ float outputs with
|cpp - ref| <= 1e-4 * max(|ref|, 1).
"""
from __future__ import annotations

import argparse
import json
import os
from typing import List

import numpy as np
import torch

from . import safetensors_io
from .anchors import make_anchors
from .config import Config, default_config, tiny_config
from .data_synthetic import frame_rng, make_frame
from .export import export_model, random_model
from .nms import postprocess
from .pillars import pillarize

STATS_ORDER = ["points_in", "points_out_of_range", "points_over_pillar_limit", "pillars_over_limit",
               "points_in_dropped_pillars", "points_used", "pillars"]


def reference_outputs(model, cfg: Config, points: np.ndarray):
    """Runs one frame through the model in float64; returns a dict of numpy arrays."""
    pil = pillarize(points, cfg)
    m64 = model.double().eval()
    feats = torch.from_numpy(pil.features).double()
    nums = torch.from_numpy(pil.num_points.astype(np.int64))
    coords = torch.cat([torch.zeros(pil.num_pillars, 1, dtype=torch.long),
                        torch.from_numpy(pil.coords.astype(np.int64))], dim=1)
    with torch.no_grad():
        pfn = m64.pfn(feats, nums)
        out = m64(feats, nums, coords, 1)
        dets = postprocess(cfg, out, make_anchors(cfg, dtype=torch.float64), 1)[0]
    model.float()
    return {
        "pillar_coords": pil.coords.astype(np.int32),
        "pillar_counts": pil.num_points.astype(np.int32),
        "pillar_stats": np.array([pil.stats[k] for k in STATS_ORDER], dtype=np.int64),
        "pfn": pfn.float().numpy(),
        "sites": out["sites"][:, 1:].to(torch.int32).numpy(),
        "cls": out["cls"].float().numpy(),
        "box": out["box"].float().numpy(),
        "dir": out["dir"].float().numpy(),
        "detections": dets.float().numpy().reshape(-1, 10),
    }


def dump(out_dir: str, cfg: Config, frames: int, seed: int) -> dict:
    os.makedirs(out_dir, exist_ok=True)
    model = random_model(cfg, seed)
    export_model(model, os.path.join(out_dir, "model.safetensors"), extra_metadata={"seed": str(seed)})
    tensors = {}
    sparse_cfg = Config.from_dict(cfg.to_dict())
    sparse_cfg.synthetic.ground_points = 0  # frame 0: drones and a little clutter only, so
    sparse_cfg.synthetic.clutter_points = 5  # most of the head grid is inactive
    for i in range(frames):
        frame = make_frame(sparse_cfg if i == 0 else cfg, frame_rng(seed + 1000, i))
        pts = frame.points.astype("<f4")
        pts.tofile(os.path.join(out_dir, f"frame{i}.bin"))
        tensors[f"frame{i}.points"] = pts
        for k, v in reference_outputs(model, cfg, pts).items():
            tensors[f"frame{i}.{k}"] = v
    meta = {"frames": str(frames), "config": cfg.to_json(), "stats_order": ",".join(STATS_ORDER),
            "detection_columns": "x,y,z,l,w,h,yaw,score,layer,anchor",
            "compare": "abs(cpp - ref) <= 1e-4 * max(abs(ref), 1)"}
    safetensors_io.save_file(os.path.join(out_dir, "reference.safetensors"), tensors, meta)
    return {"out": out_dir, "frames": frames,
            "sites": [int(tensors[f"frame{i}.sites"].shape[0]) for i in range(frames)],
            "detections": [int(tensors[f"frame{i}.detections"].shape[0]) for i in range(frames)]}


def main(argv: List[str] = None) -> int:
    ap = argparse.ArgumentParser(description="write the C++ parity fixture")
    ap.add_argument("--out", required=True)
    ap.add_argument("--config")
    ap.add_argument("--tiny", action="store_true", help="the small test config (fast; CI)")
    ap.add_argument("--frames", type=int, default=3)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args(argv)
    cfg = Config.load(args.config) if args.config else (tiny_config() if args.tiny else default_config())
    print(json.dumps(dump(args.out, cfg, args.frames, args.seed)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
