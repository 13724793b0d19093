#!/usr/bin/env python3
"""Replays a cross-frame height check over saved detections (docs/model.md, "The unseen set").

Interpreter: the python3 first on PATH (standard library only).

A drone does not change height by metres in one 100 ms frame, but a false positive on a thin
vertical structure does: the refinement picks a different compact cluster on it each frame.
The rule tried here, on detections drone-detect already wrote (it is not in the detector):
a detection of frame t is dropped when

  - frame t - 1 of the same sequence holds a detection within --radius R metres of it in
    bird's-eye view (its column was seen), and none of those is within --jump J metres of
    its z, and
  - no detection of frames t - 2 .. t - K (--history K) lies within R of it and within J of
    its z (a drone seen at this height shortly before; K = 1: the previous frame alone).

Detections of the first frame of a sequence, or in a column empty the frame before, are kept.
Frames are the merged frames of scripts/eval_model.sh's runs (OUT/runs/DEVICE/labels.jsonl,
whose "sequence" says which frames follow each other; merge_sequences.py).

    cross_frame.py --labels L.jsonl --detections D.jsonl --out KEPT.jsonl [--radius R]
                   [--jump J] [--history K]

Writes the kept detections (lines unchanged) to KEPT.jsonl, for drone-eval to score, and
prints how many were dropped per sequence. Every error names the file and line.
"""
import argparse
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import jsonl  # noqa: E402


def fail(msg):
    sys.exit(f"cross_frame: {msg}")


def read_rows(path, required):
    """(row, line) pairs of a JSON-lines file: rows parsed and checked by jsonl.read_jsonl, lines
    as written (blank ones skipped, as the reader skips them), so that kept ones go out unchanged."""
    def missing(row):
        absent = [k for k in required if k not in row]
        return "no " + ", ".join(absent) if absent else None

    rows = jsonl.read_jsonl(path, fail, check=missing)
    with open(path, encoding="utf-8") as f:
        lines = [l if l.endswith("\n") else l + "\n" for l in f if l.strip()]
    return list(zip(rows, lines))


def check_frames(labels, detections, radius, jump, history):
    """The kept detections' indices and the dropped count per sequence (the rule above)."""
    sequence = {row["frame"]: row.get("sequence", "") for row, _ in labels}
    by_frame = {}
    for i, (d, _) in enumerate(detections):
        by_frame.setdefault(d["frame"], []).append(i)

    def near(i, frame, consistent):
        d = detections[i][0]
        for j in by_frame.get(frame, []):
            p = detections[j][0]
            if math.hypot(p["x"] - d["x"], p["y"] - d["y"]) <= radius and \
                    (abs(p["z"] - d["z"]) <= jump) == consistent:
                yield p

    kept, dropped = [], {}
    for i, (d, _) in enumerate(detections):
        t = d["frame"]
        seq = sequence.get(t)
        same = [g for g in range(t - 1, t - history - 1, -1) if g in sequence and sequence[g] == seq]
        if seq is not None and same and same[0] == t - 1 and any(near(i, t - 1, False)) \
                and not any(near(i, t - 1, True)) and not any(any(near(i, g, True)) for g in same[1:]):
            dropped[seq] = dropped.get(seq, 0) + 1
            continue
        kept.append(i)
    return kept, dropped


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--labels", required=True, help="the run's merged labels (frame, sequence)")
    ap.add_argument("--detections", required=True, help="the run's detections (drone-detect's lines)")
    ap.add_argument("--out", required=True, help="the kept detections, JSON lines")
    ap.add_argument("--radius", type=float, default=1.0, help="bird's-eye radius of a column, m (default 1.0)")
    ap.add_argument("--jump", type=float, default=0.8, help="largest height change in one frame, m (default 0.8)")
    ap.add_argument("--history", type=int, default=2, help="frames looked back for the same height (default 2)")
    a = ap.parse_args(argv)
    if not (a.radius > 0 and math.isfinite(a.radius)):
        fail(f"--radius {a.radius}: needs a finite number of metres > 0")
    if not (a.jump >= 0 and math.isfinite(a.jump)):
        fail(f"--jump {a.jump}: needs a finite number of metres >= 0")
    if a.history < 1:
        fail(f"--history {a.history}: needs at least 1 frame")
    labels = read_rows(a.labels, ["frame"])
    detections = read_rows(a.detections, ["frame", "x", "y", "z"])
    kept, dropped = check_frames(labels, detections, a.radius, a.jump, a.history)
    with open(a.out, "w") as f:
        for i in kept:
            f.write(detections[i][1])
    total = sum(dropped.values())
    print(f"cross_frame: radius {a.radius:g} m, jump {a.jump:g} m, history {a.history}: kept {len(kept)}, "
          f"dropped {total} of {len(detections)} detections"
          + "".join(f"\n  {s}: {n}" for s, n in sorted(dropped.items())))


if __name__ == "__main__":
    main()
