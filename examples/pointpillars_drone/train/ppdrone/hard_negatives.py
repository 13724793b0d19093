#!/usr/bin/env python3
"""Hard-negative mining by background: score the twinset's training backgrounds with a model.

Interpreter: any python3 with torch >= 1.13 and numpy (/usr/bin/python3 with Debian's
python3-torch on the CPU).

  cd examples/pointpillars_drone/train
  /usr/bin/python3 -m ppdrone.hard_negatives --twinset ../../../build-data/twinset60k \\
      --weights ../../../models/ppdrone_drone.safetensors --out hard_negatives.json --threads 1
  python3 -m ppdrone.train ... --hard-negatives hard_negatives.json --hard-negative-share 0.3

Step 1 (this module's CLI): every background frame of the split (default: the training split,
computed by the trainer's own code, TwinsetFrames, with the trainer's default split options
unless --val-fraction / --split-by / --val-scenes say otherwise) is composed with no drone
inserted, pillarized with the weights' config, run through the PyTorch reference (CPU) and
post-processed (nms.postprocess) at --threshold (default: the weights' post.score_threshold).
A twinset's backgrounds carry no labels (backgrounds.safetensors holds ranges, intensities and
phases only; drones exist only as instances), so every detection there is a false positive by
construction. The JSON written to --out:

  {"format": "ppdrone-hard-negatives-1", "twinset": DIR as given, "weights": FILE as given,
   "threshold": S, "num_backgrounds": B (the whole twinset), "backgrounds_sha256": ...,
   "split": {"name", "val_fraction", "split_by", "val_scenes", "backgrounds": n},
   "complete": true unless --max-backgrounds cut the list, "seconds": ..., "summary": {...},
   "backgrounds": [{"index": i, "detections": n, "max_score": s or null, "scene": name,
                    "max_anchor_score": best anchor score anywhere, "boxes": [[x, y, z, l, w, h,
                    yaw, score], ...]}, ...]}

(detections are capped at post.max_detections, 100, per frame.)

Step 2 (ppdrone.train --hard-negatives FILE --hard-negative-share P): load_for_training()
checks the file against the loaded twinset and the run's split and gives the backgrounds with
detections >= 1 and their counts; TwinsetFrames.set_hard_negatives then draws a training
frame's background from them (probability proportional to the count) with probability P.
Validation backgrounds are never weighted: a file naming any, or not covering exactly the
run's training backgrounds, is refused.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

FILE_FORMAT = "ppdrone-hard-negatives-1"


class HardNegativesError(ValueError):
    """A hard-negatives file that does not fit the run (the message names the file and why)."""


def backgrounds_fingerprint(ts) -> str:
    """sha256 of the twinset's background tensors (phase, range_cm, intensity): a file scored
    on another twinset of the same size is recognised."""
    h = hashlib.sha256()
    for a in (ts.bg_phase, ts.range_cm, ts.bg_intensity):
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def split_backgrounds(ts, data_cfg, split: str = "train") -> np.ndarray:
    """The split's backgrounds exactly as the trainer takes them (TwinsetFrames, the code
    TwinsetDataset uses)."""
    from .twinset import TwinsetFrames
    return np.asarray(TwinsetFrames(ts, data_cfg, split, seed=0).backgrounds, dtype=np.int64)


def _file_sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


# ---- step 2: the trainer's side -------------------------------------------------------------
def load_for_training(path: str, ts, train_backgrounds: Sequence[int], share: float
                      ) -> Tuple[np.ndarray, np.ndarray, Dict]:
    """Checks a scorer file against the loaded twinset `ts` and the run's training backgrounds.
    Returns (backgrounds with detections >= 1, their detection counts, a summary for the run's
    records). Raises HardNegativesError naming the file and the problem: not found / not JSON /
    not the scorer's format; another twinset (size or content); another split than train;
    indices out of range, repeated, validation backgrounds, or not every training background;
    bad counts; and, for share > 0, no background with a detection."""
    where = f"--hard-negatives {path}"
    if not 0.0 <= share <= 1.0:
        raise HardNegativesError(f"{where}: --hard-negative-share {share} must be in [0, 1]")
    if not os.path.isfile(path):
        raise HardNegativesError(f"{where}: no such file")
    try:
        with open(path, "r", encoding="utf-8") as f:
            doc = json.load(f)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise HardNegativesError(f"{where}: not a JSON file ({e})") from None
    if not isinstance(doc, dict) or doc.get("format") != FILE_FORMAT or not isinstance(doc.get("backgrounds"), list):
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise HardNegativesError(f"{where}: not a ppdrone.hard_negatives file (format {got!r}, expected "
                                 f"{FILE_FORMAT!r} with a 'backgrounds' list)")
    nb = doc.get("num_backgrounds")
    if nb != ts.num_backgrounds:
        raise HardNegativesError(f"{where}: twinset size does not match: the file scored a twinset of {nb} "
                                 f"backgrounds ({doc.get('twinset')!r}), the loaded twinset {ts.directory} has "
                                 f"{ts.num_backgrounds}")
    fp = backgrounds_fingerprint(ts)
    if doc.get("backgrounds_sha256") != fp:
        raise HardNegativesError(f"{where}: scored another twinset of the same size ({doc.get('twinset')!r}): its "
                                 f"backgrounds_sha256 {doc.get('backgrounds_sha256')!r} is not {ts.directory}'s {fp}")
    split = doc.get("split") or {}
    if split.get("name") != "train":
        raise HardNegativesError(f"{where}: scored the {split.get('name')!r} split; only training backgrounds may be "
                                 f"weighted (score with --split train)")
    idx, counts = [], []
    for k, e in enumerate(doc["backgrounds"]):
        i, n = (e.get("index"), e.get("detections")) if isinstance(e, dict) else (None, None)
        if not isinstance(i, int) or isinstance(i, bool) or not isinstance(n, int) or isinstance(n, bool) or n < 0:
            raise HardNegativesError(f"{where}: backgrounds[{k}] = {e!r} needs an integer 'index' and an integer "
                                     f"'detections' >= 0")
        idx.append(i)
        counts.append(n)
    idx_a, counts_a = np.asarray(idx, dtype=np.int64), np.asarray(counts, dtype=np.int64)
    bad = sorted({i for i in idx if not 0 <= i < ts.num_backgrounds})
    if bad:
        raise HardNegativesError(f"{where}: background indices {bad[:10]} are outside the twinset's "
                                 f"0..{ts.num_backgrounds - 1}")
    uniq, cnt = np.unique(idx_a, return_counts=True)
    if np.any(cnt > 1):
        raise HardNegativesError(f"{where}: background indices {uniq[cnt > 1][:10].tolist()} appear more than once")
    train = set(int(b) for b in train_backgrounds)
    extra = sorted(set(idx) - train)
    if extra:
        raise HardNegativesError(f"{where}: background indices {extra[:10]}{' ...' if len(extra) > 10 else ''} "
                                 f"({len(extra)}) are not training backgrounds of this run's split (validation "
                                 f"backgrounds must never be weighted: the file was scored with another split "
                                 f"than this run's --val-fraction / --split-by)")
    missing = sorted(train - set(idx))
    if missing:
        raise HardNegativesError(f"{where}: background indices do not match: the file covers {len(idx)} of the "
                                 f"{len(train)} training backgrounds (missing {missing[:10]}"
                                 f"{' ...' if len(missing) > 10 else ''}; scored with --max-backgrounds or another "
                                 f"split?): score every training background")
    hard = counts_a >= 1
    if share > 0 and not hard.any():
        raise HardNegativesError(f"{where}: no background has a detection (threshold {doc.get('threshold')}): "
                                 f"nothing to draw for --hard-negative-share {share}")
    summary = {"file": path, "sha256": _file_sha256(path), "share": float(share), "weights": doc.get("weights"),
               "threshold": doc.get("threshold"), "backgrounds": int(idx_a.size),
               "with_detections": int(hard.sum()), "detections": int(counts_a.sum())}
    return idx_a[hard], counts_a[hard], summary


# ---- step 1: the scorer ----------------------------------------------------------------------
def score_backgrounds(model, cfg, ts, backgrounds: Sequence[int], threshold: float, log=None,
                      device: str = "cpu") -> List[Dict]:
    """Per background: the detections of `model` (eval mode, its config `cfg`) on the frame
    with no drone inserted, at score >= threshold. `device` "cuda" runs the network on the GPU
    (the device tool's machine mines a whole twinset within a training call; the CPU takes
    ~4 s a background)."""
    import torch
    from .anchors import make_anchors
    from .train import to_device
    from .config import Config
    from .data_synthetic import collate
    from .nms import postprocess
    from .pillars import pillarize
    pcfg = Config.from_json(cfg.to_json())
    pcfg.post.score_threshold = float(threshold)
    anchors = make_anchors(cfg, dtype=torch.float32).to(device)
    rows = []
    t0 = time.time()
    model.to(device)
    model.eval()
    with torch.no_grad():
        for k, b in enumerate(backgrounds):
            b = int(b)
            frame = ts.compose(b, [])
            # A background frame has no label: drones exist only as instances in a twinset.
            assert frame.boxes.shape[0] == 0
            pillars = pillarize(frame.points, cfg)
            row = {"index": b, "detections": 0, "max_score": None, "scene": ts.scenes[b],
                   "max_anchor_score": None, "boxes": []}
            if pillars.num_pillars > 0:
                batch = to_device(collate([{"frame": frame, "pillars": pillars, "targets": None}]), device)
                out = model(batch["features"], batch["num_points"], batch["coords"], 1)
                dets = postprocess(pcfg, out, anchors, 1)[0]
                row["detections"] = int(dets.shape[0])
                if dets.shape[0]:
                    row["max_score"] = round(float(dets[:, 7].max()), 6)
                    row["boxes"] = [[round(float(v), 3) for v in d[:7]] + [round(float(d[7]), 6)] for d in dets]
                if out["cls"].numel():
                    row["max_anchor_score"] = round(float(torch.sigmoid(out["cls"]).max()), 6)
            rows.append(row)
            if log and ((k + 1) % 10 == 0 or k + 1 == len(backgrounds)):
                log(f"{k + 1}/{len(backgrounds)} backgrounds, {time.time() - t0:.1f} s; background {b} "
                    f"({row['scene']}): {row['detections']} detections, max score {row['max_score']}")
    return rows


def summarize_rows(rows: List[Dict]) -> Dict:
    n = np.asarray([r["detections"] for r in rows], dtype=np.int64)
    hist = {str(int(v)): int(c) for v, c in zip(*np.unique(n, return_counts=True))} if n.size else {}
    by_scene: Dict[str, Dict[str, int]] = {}
    for r in rows:
        s = by_scene.setdefault(r["scene"], {"backgrounds": 0, "with_detections": 0, "detections": 0})
        s["backgrounds"] += 1
        s["with_detections"] += int(r["detections"] >= 1)
        s["detections"] += int(r["detections"])
    return {"scored": int(n.size), "with_detections": int((n >= 1).sum()), "detections": int(n.sum()),
            "detections_histogram": hist, "by_scene": by_scene}


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(description="Score a twinset's training backgrounds (no drone inserted) with a "
                                             "model: false positives per background, for ppdrone.train "
                                             "--hard-negatives")
    ap.add_argument("--twinset", required=True, help="twinset directory")
    ap.add_argument("--weights", required=True, help="exported weights (ppdrone.export; F16 or F32 safetensors)")
    ap.add_argument("--out", required=True, help="JSON file to write")
    ap.add_argument("--threshold", type=float, help="score threshold (default: the weights' post.score_threshold)")
    ap.add_argument("--split", choices=["train", "val", "all"], default="train",
                    help="which backgrounds (default train; ppdrone.train accepts only a train file)")
    ap.add_argument("--val-fraction", type=float, help="the trainer's --val-fraction (default: the trainer's, 0.2)")
    ap.add_argument("--split-by", choices=["sequence", "scene"], help="the trainer's --split-by (default sequence)")
    ap.add_argument("--val-scenes", nargs="+", default=None, help="data.val_scenes of the run (default none)")
    ap.add_argument("--max-backgrounds", type=int, help="score only the split's first N backgrounds (a sample: "
                                                        "the trainer refuses such a file)")
    ap.add_argument("--threads", type=int, help="torch CPU threads")
    ap.add_argument("--device", default="cpu", help="torch device of the network: cpu (default) or cuda")
    args = ap.parse_args(argv)
    import torch
    from .config import Config, DataConfig
    from .export import load_model
    from .safetensors_io import load_file
    from .twinset import Twinset, TwinsetError
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.max_backgrounds is not None and args.max_backgrounds < 1:
        ap.error(f"--max-backgrounds must be >= 1, got {args.max_backgrounds}")
    if args.device not in ("cpu", "cuda") and not args.device.startswith("cuda:"):
        ap.error(f"--device must be cpu or cuda[:N], got {args.device!r}")
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        print(f"ppdrone.hard_negatives: error: --device {args.device}: torch sees no CUDA device", file=sys.stderr)
        return 2
    try:
        ts = Twinset(args.twinset)
        _, meta = load_file(args.weights)
        if "config" not in meta:
            raise ValueError(f"{args.weights}: no config in its metadata (not a ppdrone.export file)")
        cfg = Config.from_json(meta["config"])
        model = load_model(args.weights)
    except (OSError, ValueError, TwinsetError) as e:
        print(f"ppdrone.hard_negatives: error: {e}", file=sys.stderr)
        return 2
    threshold = float(cfg.post.score_threshold if args.threshold is None else args.threshold)
    if not 0.0 < threshold < 1.0:
        ap.error(f"--threshold {threshold} must lie in (0, 1)")
    dc = DataConfig()  # the trainer's defaults, then its split options as given here
    if args.val_fraction is not None:
        dc.val_fraction = args.val_fraction
    if args.split_by is not None:
        dc.split_by = args.split_by
    if args.val_scenes is not None:
        dc.val_scenes = list(args.val_scenes)
    bgs = split_backgrounds(ts, dc, args.split)
    todo = bgs[: args.max_backgrounds] if args.max_backgrounds else bgs
    log = lambda s: print(s, file=sys.stderr, flush=True)  # noqa: E731
    log(f"scoring {todo.size} of the {bgs.size} {args.split} backgrounds of {args.twinset} with {args.weights} "
        f"({meta.get('dtype')}) at threshold {threshold:g}, {torch.get_num_threads()} torch threads")
    t0 = time.time()
    rows = score_backgrounds(model, cfg, ts, todo, threshold, log, device=args.device)
    seconds = time.time() - t0
    doc = {"format": FILE_FORMAT, "twinset": args.twinset, "weights": args.weights, "threshold": threshold,
           "num_backgrounds": ts.num_backgrounds, "backgrounds_sha256": backgrounds_fingerprint(ts),
           "split": {"name": args.split, "val_fraction": dc.val_fraction, "split_by": dc.split_by,
                     "val_scenes": list(dc.val_scenes), "backgrounds": int(bgs.size)},
           "complete": bool(todo.size == bgs.size), "post": dict(vars(cfg.post), score_threshold=threshold),
           "torch_threads": torch.get_num_threads(), "device": args.device, "seconds": round(seconds, 3),
           "seconds_per_background": round(seconds / max(1, todo.size), 4),
           "summary": summarize_rows(rows), "backgrounds": rows}
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    tmp = args.out + ".tmp"
    head = json.dumps({k: v for k, v in doc.items() if k != "backgrounds"}, indent=1)
    with open(tmp, "w", encoding="utf-8") as f:  # one line per background
        f.write(head[:-2] + ',\n "backgrounds": [\n' + ",\n".join("  " + json.dumps(r) for r in rows) + "\n ]\n}\n")
    os.replace(tmp, args.out)
    print(json.dumps({"out": args.out, "seconds": doc["seconds"], **{k: v for k, v in doc["summary"].items()
                                                                   if k != "by_scene"}}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
