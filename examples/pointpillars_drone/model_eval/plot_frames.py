#!/usr/bin/env python3
"""Draws example frames of the model evaluation with true and predicted boxes (docs/model.md).

Interpreter: the python3 first on PATH (matplotlib, numpy, laspy: scripts/install_deps.sh).
Reuses the demo's box geometry and LAS windowing (examples/pointpillars_drone/demo/plot_demo.py).

Reads one run of scripts/eval_model.sh (OUT/runs/DEVICE: the merged labels and detections and
index.json) and the cached test dataset, and writes three PNGs to OUT, chosen by drone-eval's
matching rule (3D IoU >= 0.3, drones with >= 10 returns; matching.py repeats it):

  example_hit.png           the frame with the most true positives in which no drone of >= 10
                            returns is missed (tie: more drones with >= 3 returns, then earlier)
  example_miss.png          the frame whose missed drone (false negative) has the most returns
  example_false_alarm.png   the highest-scored false positive on no drone (bird's-eye IoU < 0.1
                            with every box), frames without drones first; when there is none:
  example_wrong_height.png  the highest-scored false positive, which then sits on a drone in
                            bird's-eye view at the wrong height

Each kind takes its best frame from a sequence the pictures before it did not use, when it has
a candidate there. A kind with no frame is not drawn (and said so).

    plot_frames.py --run OUT/runs/cpu --data DATA --out OUT [--weights W] [--dpi 80]
"""
import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "demo"))
import plot_demo  # noqa: E402  (box_corners, side_rect, frame_points, read_jsonl)
import matching  # noqa: E402
from splits import SPLITS  # noqa: E402


def fail(msg):
    sys.exit(f"plot_frames: {msg}")


def candidates(labels, dets_by_frame):
    """Candidate frames of each kind, best first, by drone-eval's matching (matching.py)."""
    hit, miss, fp = [], [], []
    for fr in labels:
        f = fr["frame"]
        boxes = fr["boxes"]
        outcomes, fns = matching.match_frame(boxes, dets_by_frame.get(f, []))
        tps = sum(1 for o in outcomes if o[1] == "tp")
        if tps and not fns:
            hit.append(((tps, sum(b["points"] >= 3 for b in boxes), -f), f))
        if fns:
            miss.append(((max(boxes[k]["points"] for k in fns), -f), f))
        for d, what, _, _ in outcomes:
            if what == "fp":
                on_nothing = all(matching.bev_iou(d, b) < 0.1 for b in boxes)
                fp.append(((on_nothing, not boxes, d["score"], -f), f))
    return [[f for _, f in sorted(c, reverse=True)] for c in (hit, miss, fp)]


def choose(labels, dets_by_frame, sequence_of):
    """The frames to draw: the best of each kind, from a sequence not yet drawn when the kind
    has a candidate there (so that the pictures show different scenes)."""
    hit, miss, fp = candidates(labels, dets_by_frame)
    used, picks = set(), {}
    for kind, cands in (("hit", hit), ("miss", miss), ("fp", fp)):
        if not cands:
            picks[kind] = None
            continue
        fresh = [f for f in cands if sequence_of(f) not in used]
        picks[kind] = (fresh or cands)[0]
        used.add(sequence_of(picks[kind]))
    third = None
    f = picks.pop("fp")
    if f is not None:
        boxes = next(fr["boxes"] for fr in labels if fr["frame"] == f)
        outcomes, _ = matching.match_frame(boxes, dets_by_frame.get(f, []))
        on_nothing = any(w == "fp" and all(matching.bev_iou(d, b) < 0.1 for b in boxes) for d, w, _, _ in outcomes)
        third = ("false_alarm" if on_nothing else "wrong_height", f)
    return picks, third


def draw(kind, frame, seq, local, las, gt, dets, out_path, weights, dpi):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x, y, z, cls, _ = plot_demo.frame_points(las, local, 0.1)
    things = gt + dets
    # The view: the sensor, every box of the frame and some background around them.
    xmax = max([30.0] + [t["x"] + 5 for t in things])
    yhalf = max([15.0] + [abs(t["y"]) + 4 for t in things])
    zlo = min([-8.0] + [t["z"] - 2 for t in things])
    zhi = max([6.0] + [t["z"] + 2 for t in things])
    fig, (ax, axs) = plt.subplots(2, 1, figsize=(10, 9.2), height_ratios=[2.0, 1], constrained_layout=True)
    inview = (x >= 0) & (x <= xmax) & (np.abs(y) <= yhalf)
    sc = ax.scatter(x[inview], y[inview], c=z[inview], s=2, cmap="viridis", vmin=zlo, vmax=zhi, linewidths=0)
    fig.colorbar(sc, ax=ax, shrink=0.8, pad=0.01).set_label("point height z (m, sensor at 0)")
    drone = inview & (cls == 64)
    ax.scatter(x[drone], y[drone], s=14, color="magenta", edgecolors="black", linewidths=0.4, zorder=5)
    for n, b in enumerate(gt):
        bx, by = plot_demo.box_corners(b)
        col = "limegreen" if b["points"] >= 10 else "darkgrey"
        ax.plot(bx, by, color=col, lw=2.0, ls="--")
        ax.annotate(f"drone {b['track_id']}: {b['points']} returns", (b["x"], b["y"]), xytext=(8, 12 if n % 2 == 0 else -20),
                    textcoords="offset points", color="darkgreen" if b["points"] >= 10 else "dimgrey",
                    fontsize=9, fontweight="bold")
        sx, sz = plot_demo.side_rect(b)
        axs.plot(sx, sz, color=col, lw=2.0, ls="--")
    for n, d in enumerate(dets):
        bx, by = plot_demo.box_corners(d)
        ax.plot(bx, by, color="red", lw=1.5)
        ax.annotate(f"{d['score']:.2f}", (d["x"], d["y"]), xytext=(-32, -16 if n % 2 == 0 else 8),
                    textcoords="offset points", color="red", fontsize=9)
        sx, sz = plot_demo.side_rect(d)
        axs.plot(sx, sz, color="red", lw=1.5)
        axs.annotate(f"z {d['z']:+.1f}", (d["x"], d["z"] - d["h"] / 2), xytext=(-14, -12), textcoords="offset points",
                     color="red", fontsize=8)
    for b in gt:
        axs.annotate(f"z {b['z']:+.1f}", (b["x"], b["z"] + b["h"] / 2), xytext=(-14, 4), textcoords="offset points",
                     color="darkgreen" if b["points"] >= 10 else "dimgrey", fontsize=8)
    ax.plot([0], [0], marker="^", color="black", ms=9, ls="none")
    ax.set_xlim(0, xmax)
    ax.set_ylim(-yhalf, yhalf)
    ax.set_aspect("equal")
    ax.set_xlabel("x forward (m)")
    ax.set_ylabel("y left (m)")
    ax.grid(alpha=0.3)
    ax.scatter([], [], s=14, color="magenta", edgecolors="black", linewidths=0.4,
               label=f"returns on drones, {int(drone.sum())}")
    ax.plot([], [], color="limegreen", lw=2, ls="--", label="truth, >= 10 returns (scored)")
    ax.plot([], [], color="darkgrey", lw=2, ls="--", label="truth, < 10 returns (hard case)")
    ax.plot([], [], color="red", lw=1.5, label=f"detector, {len(dets)} (score)")
    ax.legend(loc="upper right", fontsize=8.5, framealpha=0.9)
    what = {"hit": "drones found (TP)", "miss": "a drone missed (FN)", "false_alarm": "a false alarm on no drone (FP)",
            "wrong_height": "on a drone in bird's-eye view, wrong height (FP)"}[kind]
    fig.suptitle(f"SIMULATED (digital twin) test frame: {seq}, frame {local} -- {what}\n"
                 f"weights {os.path.basename(weights)}; {int(inview.sum())} points in view", fontsize=11)
    side = (x >= 0) & (x <= xmax) & (np.abs(y) <= 4)
    axs.scatter(x[side], z[side], c=z[side], s=2, cmap="viridis", vmin=zlo, vmax=zhi, linewidths=0)
    axs.scatter(x[side & (cls == 64)], z[side & (cls == 64)], s=14, color="magenta", edgecolors="black",
                linewidths=0.4, zorder=5)
    axs.plot([0], [0], marker=">", color="black", ms=8, ls="none")
    axs.set_xlim(0, xmax)
    axs.set_ylim(zlo, zhi)
    axs.set_xlabel("x forward (m)")
    axs.set_ylabel("z up (m)")
    axs.grid(alpha=0.3)
    axs.set_title("side view (points with |y| <= 4 m; every box of the frame)", fontsize=10)
    fig.savefig(out_path, dpi=dpi)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description="Example frames with true and predicted boxes.")
    ap.add_argument("--run", required=True, help="OUT/runs/DEVICE of scripts/eval_model.sh")
    ap.add_argument("--data", required=True, help="the cached dataset (DATA/SPLIT/NAME.las)")
    ap.add_argument("--split", default="test", choices=sorted(SPLITS))
    ap.add_argument("--out", required=True)
    ap.add_argument("--weights", default="")
    ap.add_argument("--dpi", type=int, default=80)
    a = ap.parse_args(argv)
    index = json.load(open(os.path.join(a.run, "index.json"), encoding="utf-8"))
    labels = plot_demo.read_jsonl(os.path.join(a.run, "labels.jsonl"), "labels")
    dets = plot_demo.read_jsonl(os.path.join(a.run, "detections.jsonl"), "detections")
    by_frame = {}
    for d in dets:
        by_frame.setdefault(d["frame"], []).append(d)
    labels_by_frame = {fr["frame"]: fr for fr in labels}
    def sequence_of(f):
        return next(s["name"] for s in index["sequences"] if s["frame_offset"] <= f < s["frame_offset"] + s["frames"])

    picks, third = choose(labels, by_frame, sequence_of)
    for kind in ("false_alarm", "wrong_height"):
        stale = os.path.join(a.out, f"example_{kind}.png")
        if os.path.exists(stale):
            os.remove(stale)
    if third is not None:
        picks[third[0]] = third[1]
    else:
        print("plot_frames: no false positive: no third picture")
    for kind, f in picks.items():
        out_path = os.path.join(a.out, f"example_{kind}.png")
        if f is None:
            print(f"plot_frames: no frame of the kind '{kind}': not drawn")
            if os.path.exists(out_path):
                os.remove(out_path)
            continue
        seq = next(s for s in index["sequences"] if s["frame_offset"] <= f < s["frame_offset"] + s["frames"])
        local = f - seq["frame_offset"]
        las = os.path.join(a.data, a.split, seq["name"] + ".las")
        draw(kind, f, seq["name"], local, las, labels_by_frame[f]["boxes"], by_frame.get(f, []), out_path,
             a.weights, a.dpi)
        print(f"{out_path}: {seq['name']} frame {local}")


if __name__ == "__main__":
    main()
