#!/usr/bin/env python3
"""Draws the demo's two pictures from drone-detect's output (docs/demo.md).

Interpreter: the python3 first on PATH (laspy, numpy, matplotlib; scripts/install_deps.sh
pip-installs them for it).

1. bev_frame_NNN.png: one frame seen from above (x forward to the right, y left up the page)
   and from the side (x-z), the frame's points coloured by height, the
   ground-truth label boxes of the twin (green) and the detector's boxes (red), with the
   tracker's boxes where it, not the detector, placed a drone (orange).
2. separation.png: the distance between the tracked drones over time, with the alert threshold
   and the clear distance, the true distance from the labels, and the alerts and clears.

Frames are the detector's: window k covers GPS time [t0 + k w, t0 + (k + 1) w) with t0 the
file's first point (drone-detect's rule); the label file numbers frames the same way.
"""
import argparse
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "model_eval"))
import jsonl  # noqa: E402


def fail(msg):
    sys.exit(f"plot_demo: {msg}")


def read_jsonl(path, what):
    return jsonl.read_jsonl(path, fail, what)


def box_corners(b):
    """The four bird's-eye corners of a box (x, y, l, w, yaw), closed for plotting."""
    c, s = math.cos(b["yaw"]), math.sin(b["yaw"])
    hl, hw = b["l"] / 2, b["w"] / 2
    pts = [(hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw), (hl, hw)]
    return [b["x"] + c * u - s * v for u, v in pts], [b["y"] + s * u + c * v for u, v in pts]


def side_rect(b):
    """The box's extent in x (its bird's-eye footprint along x) and z, closed for plotting."""
    xs, _ = box_corners(b)
    x0, x1 = min(xs), max(xs)
    z0, z1 = b["z"] - b["h"] / 2, b["z"] + b["h"] / 2
    return [x0, x1, x1, x0, x0], [z0, z0, z1, z1, z0]


def choose_frame(labels, threshold):
    """The moment an alert is due: the first labelled frame where two labelled drones are
    closer than the threshold and each has returns (so both can be seen); else the frame where
    they are closest; else the middle frame."""
    first, best, best_d = None, None, math.inf
    for fr in labels:
        bs = fr["boxes"]
        if len(bs) < 2 or any(b["points"] < 1 for b in bs):
            continue
        d = min(math.dist((a["x"], a["y"], a["z"]), (b["x"], b["y"], b["z"]))
                for i, a in enumerate(bs) for b in bs[i + 1:])
        if d < threshold and first is None:
            first = fr["frame"]
        if d < best_d:
            best, best_d = fr["frame"], d
    if first is not None:
        return first
    if best is not None:
        return best
    return labels[len(labels) // 2]["frame"] if labels else 0


def frame_points(las_path, frame, window_s):
    import laspy
    try:
        f = laspy.read(las_path)
    except Exception as e:  # laspy raises several types for bad files
        fail(f"{las_path}: cannot read the LAS file ({e})")
    if len(f.points) == 0:
        fail(f"{las_path}: no points")
    t = np.asarray(f.gps_time, dtype=np.float64)
    t0 = t[0]
    k = np.floor((t - t0) / window_s).astype(np.int64)
    sel = k == frame
    return (np.asarray(f.x)[sel], np.asarray(f.y)[sel], np.asarray(f.z)[sel],
            np.asarray(f.classification)[sel], t0)


def draw_bev(a, labels_by_frame, dets, tracks, out_path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x, y, z, cls, t0 = frame_points(a.las, a.frame, a.window / 1000.0)
    gt = labels_by_frame.get(a.frame, {"boxes": []})["boxes"]
    fd = [d for d in dets if d["frame"] == a.frame]
    ft = [t for t in tracks if t["type"] == "track" and t["frame"] == a.frame and t["source"] != "detection"]

    xmin, xmax, ymin, ymax = a.view
    fig, (ax, axs) = plt.subplots(2, 1, figsize=(11, 11.5), height_ratios=[2.2, 1], constrained_layout=True)
    inview = (x >= xmin) & (x <= xmax) & (y >= ymin) & (y <= ymax)
    sc = ax.scatter(x[inview], y[inview], c=z[inview], s=3, cmap="viridis", vmin=-6.5, vmax=4.5, linewidths=0)
    cb = fig.colorbar(sc, ax=ax, shrink=0.8, pad=0.01)
    cb.set_label("point height z (m, sensor at 0)")
    # The twin marks returns on a drone with class 64 (docs/twin.md): drawn larger so that the
    # handful of returns a small drone gives at 10-25 m can be seen.
    drone = inview & (cls == 64)
    ax.scatter(x[drone], y[drone], s=16, color="magenta", edgecolors="black", linewidths=0.4, zorder=5)
    for b in gt:
        bx, by = box_corners(b)
        ax.plot(bx, by, color="limegreen", lw=2.2, ls="--")
        ax.annotate(f"truth: drone {b['track_id']}, {b['points']} returns", (b["x"], b["y"]),
                    xytext=(8, -26 if b["y"] < 0 else 16), textcoords="offset points",
                    color="darkgreen", fontsize=10, fontweight="bold")
        sx, sz = side_rect(b)
        axs.plot(sx, sz, color="limegreen", lw=2.2, ls="--")
    shown = [d for d in fd if xmin <= d["x"] <= xmax and ymin <= d["y"] <= ymax]
    for d in shown:
        bx, by = box_corners(d)
        ax.plot(bx, by, color="red", lw=1.6)
        sx, sz = side_rect(d)
        axs.plot(sx, sz, color="red", lw=1.6)
        if len(shown) <= 6:
            ax.annotate(f"{d['score']:.2f}", (d["x"], d["y"]), xytext=(-36, 10), textcoords="offset points",
                        color="red", fontsize=9)
    for t in ft:
        bx, by = box_corners(t)
        ax.plot(bx, by, color="darkorange", lw=1.6, ls="-.")
        sx, sz = side_rect(t)
        axs.plot(sx, sz, color="darkorange", lw=1.6, ls="-.")
    ax.plot([0], [0], marker="^", color="black", ms=10, ls="none")
    ax.annotate("monitoring drone (sensor)", (0, 0), xytext=(6, 6), textcoords="offset points", fontsize=9)
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_xlabel("x forward (m)")
    ax.set_ylabel("y left (m)")
    ax.grid(alpha=0.3)
    # Legend entries drawn once, whatever was present in the frame.
    ax.scatter([], [], s=16, color="magenta", edgecolors="black", linewidths=0.4,
               label=f"returns on the drones (twin class 64), {int(drone.sum())}")
    ax.plot([], [], color="limegreen", lw=2.2, ls="--", label=f"ground truth (twin label), {len(gt)}")
    ax.plot([], [], color="red", lw=1.6, label=f"detector, {len(fd)} in frame" +
            ("" if len(shown) == len(fd) else f" ({len(shown)} in view)"))
    ax.plot([], [], color="darkorange", lw=1.6, ls="-.", label=f"tracker (re-centred), {len(ft)}")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=2, fontsize=10, framealpha=0.9)
    title = f"Bird's-eye view, frame {a.frame} (100 ms, {int(inview.sum())} points in view)"
    if a.untrained:
        title += "\nUNTRAINED RANDOM WEIGHTS: the red boxes are meaningless"
    fig.suptitle(title, fontsize=13, color="crimson" if a.untrained else "black")

    side = (x >= xmin) & (x <= xmax) & (np.abs(y) <= a.side_half_width)
    axs.scatter(x[side], z[side], c=z[side], s=3, cmap="viridis", vmin=-6.5, vmax=4.5, linewidths=0)
    sd = side & (cls == 64)
    axs.scatter(x[sd], z[sd], s=16, color="magenta", edgecolors="black", linewidths=0.4, zorder=5)
    axs.plot([0], [0], marker=">", color="black", ms=9, ls="none")
    axs.set_xlim(xmin, xmax)
    axs.set_ylim(-7, 6)
    axs.set_aspect("equal")
    axs.set_xlabel("x forward (m)")
    axs.set_ylabel("z up (m)")
    axs.grid(alpha=0.3)
    axs.set_title(f"Side view of the same frame (points with |y| <= {a.side_half_width:g} m; all boxes)", fontsize=11)
    fig.savefig(out_path, dpi=a.dpi)
    plt.close(fig)
    return t0


def draw_separation(a, labels, tracks, alerts, t0, out_path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    w = a.window / 1000.0
    fig, ax = plt.subplots(figsize=(13, 5.5), constrained_layout=True)

    # The truth: the twin's label centres (frame mid-time), every pair of labelled drones.
    truth = {}
    for fr in labels:
        bs = sorted(fr["boxes"], key=lambda b: b["track_id"])
        for i, p in enumerate(bs):
            for q in bs[i + 1:]:
                d = math.dist((p["x"], p["y"], p["z"]), (q["x"], q["y"], q["z"]))
                truth.setdefault((p["track_id"], q["track_id"]), []).append((fr["frame"], d))
    for (ia, ib), series in sorted(truth.items()):
        fs, ds = zip(*series)
        ax.plot([(f + 0.5) * w for f in fs], ds, color="black", lw=1.5, ls="--",
                label=f"true distance, drones {ia} and {ib} (twin labels)")

    # What the system reported: the separation lines of drone-detect --tracks.
    source = {(t["frame"], t["id"]): t["source"] for t in tracks if t.get("type") == "track"}
    pairs = {}
    for s in tracks:
        if s.get("type") == "separation":
            pairs.setdefault((s["track_a"], s["track_b"]), []).append(s)
    # The pairs drawn first are those whose two tracks sit on two different labelled drones in
    # the most frames (what an operator would call "the two survey drones"), then the longest.
    centre = {(t["frame"], t["id"]): (t["x"], t["y"], t["z"]) for t in tracks if t.get("type") == "track"}
    by_frame = {fr["frame"]: fr["boxes"] for fr in labels}

    def on_truth(s):
        bs = by_frame.get(s["frame"], [])
        hit = []
        for tid in (s["track_a"], s["track_b"]):
            c = centre.get((s["frame"], tid))
            near = [b["track_id"] for b in bs if c and math.dist(c, (b["x"], b["y"], b["z"])) <= a.match_distance]
            hit.append(near[0] if near else None)
        return hit[0] is not None and hit[1] is not None and hit[0] != hit[1]

    ranked = sorted(pairs.items(), key=lambda kv: (-sum(on_truth(s) for s in kv[1]), -len(kv[1]), kv[0]))
    drawn = ranked[:a.max_pairs]
    colours = ["tab:blue", "tab:purple", "tab:brown", "tab:cyan", "tab:olive"]
    for n, ((ia, ib), series) in enumerate(drawn):
        col = colours[n % len(colours)]
        ts = np.array([s["time"] - t0 + w / 2 for s in series])
        ds = np.array([s["distance"] for s in series])
        by_det = np.array([source.get((s["frame"], ia)) == "detection" and
                           source.get((s["frame"], ib)) == "detection" for s in series])
        ax.plot(ts, ds, color=col, lw=1.2, alpha=0.8)
        ax.plot(ts[by_det], ds[by_det], "o", color=col, ms=6,
                label=f"reported, tracks {ia} and {ib}: both by detection")
        if (~by_det).any():
            ax.plot(ts[~by_det], ds[~by_det], "o", mfc="white", mec=col, ms=6, mew=1.6,
                    label=f"reported, tracks {ia} and {ib}: with the tracker")
    if len(ranked) > len(drawn):
        ax.plot([], [], " ", label=f"({len(ranked) - len(drawn)} more track pairs not drawn)")

    ax.axhline(a.threshold, color="red", lw=1.8, label=f"alert threshold {a.threshold:g} m")
    ax.axhline(a.threshold + a.margin, color="red", lw=1.0, ls=":",
               label=f"clear distance {a.threshold + a.margin:g} m (hysteresis)")
    drawn_ids = {p for p, _ in drawn}
    marks = {"separation_alert": ("v", "red", "alert"), "separation_clear": ("^", "green", "clear"),
             "separation_lost": ("x", "grey", "lost")}
    seen = set()
    for e in alerts:
        if (e["track_a"], e["track_b"]) not in drawn_ids or e["type"] not in marks:
            continue
        m, col, name = marks[e["type"]]
        ax.plot(e["time"] - t0 + w / 2, e["distance"], m, color=col, ms=12, mec="black",
                label=None if name in seen else f"{name} event")
        seen.add(name)
    n_frames = max([fr["frame"] for fr in labels] + [0]) + 1
    ax.set_xlim(0, n_frames * w)
    top = max([a.threshold + a.margin + 6] + [d for ser in truth.values() for _, d in ser])
    ax.set_ylim(0, min(top + 2, 60))
    ax.set_xlabel("time since the start of the recording (s)")
    ax.set_ylabel("separation between drones (m)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9, framealpha=0.9)
    title = "Separation between the two survey drones (simulated lock inspection)"
    if a.untrained:
        title += "\nUNTRAINED RANDOM WEIGHTS: the reported tracks and alerts are meaningless"
    ax.set_title(title, fontsize=13, color="crimson" if a.untrained else "black")
    fig.savefig(out_path, dpi=a.dpi)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description="Draws the demo's bird's-eye view and separation pictures.")
    ap.add_argument("--las", required=True, help="the recording drone-detect read")
    ap.add_argument("--labels", required=True, help="its labels JSONL (docs/labels.md)")
    ap.add_argument("--detections", required=True, help="drone-detect's detection lines")
    ap.add_argument("--tracks", required=True, help="drone-detect --tracks output")
    ap.add_argument("--alerts", required=True, help="drone-detect --alerts output")
    ap.add_argument("--out", required=True, help="folder for the PNGs")
    ap.add_argument("--frame", type=int, default=None,
                    help="frame of the bird's-eye view (default: the first frame the drones are truly closer than --threshold)")
    ap.add_argument("--window", type=float, default=100.0, help="frame length in ms (drone-detect's --window)")
    ap.add_argument("--threshold", type=float, default=15.0, help="drone-detect's --separation")
    ap.add_argument("--margin", type=float, default=2.0, help="drone-detect's --separation-margin")
    ap.add_argument("--view", default="0,-12,36,12", help="bird's-eye extent x0,y0,x1,y1 (m)")
    ap.add_argument("--side-half-width", type=float, default=12.0, help="|y| of the side view's points")
    ap.add_argument("--max-pairs", type=int, default=3, help="reported track pairs drawn (longest first)")
    ap.add_argument("--match-distance", type=float, default=2.0,
                    help="a track within this many metres of a labelled drone is on it (choosing the pairs drawn)")
    ap.add_argument("--untrained", action="store_true", help="label the pictures as from random weights")
    ap.add_argument("--dpi", type=int, default=110)
    a = ap.parse_args(argv)
    try:
        v = [float(s) for s in a.view.split(",")]
    except ValueError:
        v = []
    if len(v) != 4 or not (v[0] < v[2] and v[1] < v[3]):
        fail(f"--view {a.view!r}: expected x0,y0,x1,y1 with x0 < x1 and y0 < y1")
    a.view = (v[0], v[2], v[1], v[3])
    if not a.window > 0:
        fail("--window must be > 0")

    labels = read_jsonl(a.labels, "labels")
    dets = [d for d in read_jsonl(a.detections, "detections") if "frame" in d]
    tracks = read_jsonl(a.tracks, "tracks")
    alerts = read_jsonl(a.alerts, "alerts")
    for what, rows, keys in (("labels", labels, ("frame", "boxes")),
                             ("detections", dets, ("x", "y", "z", "l", "w", "h", "yaw", "score")),
                             ("tracks", tracks, ("type", "frame", "time")),
                             ("alerts", alerts, ("type", "time", "track_a", "track_b", "distance"))):
        for n, r in enumerate(rows, 1):
            missing = [k for k in keys if k not in r]
            if missing:
                fail(f"{what} record {n}: missing key(s) {', '.join(missing)}")
    labels_by_frame = {fr["frame"]: fr for fr in labels}
    if a.frame is None:
        a.frame = choose_frame(labels, a.threshold)

    os.makedirs(a.out, exist_ok=True)
    bev = os.path.join(a.out, f"bev_frame_{a.frame:03d}.png")
    sep = os.path.join(a.out, "separation.png")
    t0 = draw_bev(a, labels_by_frame, dets, tracks, bev)
    draw_separation(a, labels, tracks, alerts, t0, sep)
    print(bev)
    print(sep)


if __name__ == "__main__":
    main()
