#!/usr/bin/env python3
"""Tests of the model evaluation's helpers (CTest: model_eval_*; docs/model.md, "Tests").

Interpreter: the python3 first on PATH (standard library only).

    test_model_eval.py CASE --drone-eval PATH --work DIR [--seed N]

CASE:
  iou        matching.py's rotated IoU against closed forms (shifted and rotated boxes)
  matching   matching.py's TP / FP / FN / ignored against the drone-eval executable (the C++
             implementation, the independent reference) on random frames, >= 10 and >= 3 points
  merge      merge_sequences.py: frame offsets, a window past a sequence's end kept and
             reported by drone-eval as unlabelled, named errors on bad input
  report     make_report.py on a small run scored by drone-eval: its tables carry drone-eval's
             counts, every table header says the data is simulated, a time mismatch is an error
  cross_frame  cross_frame.py's height check across frames against a hand-worked sequence:
             which detections it drops, lines kept unchanged, named errors on bad input
  variants   compare_variants.py on two runs scored by drone-eval: each row carries that run's
             counts and the P / R / F1 they give, per range bin too; named errors on bad input

Randomized cases print their seed; outputs are poisoned before each run so that a stale file
cannot pass. Exit status 0 passed, 1 failed.
"""
import argparse
import json
import math
import os
import random
import shutil
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import matching  # noqa: E402

FAILURES = []


def check(cond, what):
    if not cond:
        FAILURES.append(what)
        print(f"FAILED: {what}")


def box(x, y, z, l=1.6, w=1.6, h=1.0, yaw=0.0, **extra):
    return {"x": x, "y": y, "z": z, "l": l, "w": w, "h": h, "yaw": yaw, **extra}


def det(frame, time, score, b):
    """A detection line as drone-detect writes it (docs/labels.md), layer from z."""
    return {"frame": frame, "time": time, "score": score, "layer": min(20, max(0, int(math.floor(b["z"] + 10.5)))), **b}


def poison(*paths):
    for p in paths:
        with open(p, "w") as f:
            f.write("poison: not written by the code under test\n")


def write_jsonl(path, rows):
    with open(path, "w") as f:
        for r in rows:
            f.write(json.dumps(r) + "\n")


def run(cmd, expect_ok=True):
    p = subprocess.run(cmd, capture_output=True, text=True)
    if expect_ok and p.returncode != 0:
        print(p.stdout, p.stderr)
        check(False, f"{' '.join(cmd[:3])}... exit status {p.returncode}")
        print(f"{len(FAILURES)} check(s) failed")
        sys.exit(1)
    return p


def case_iou(a):
    # Equal axis-aligned boxes shifted by d along x: IoU = (l - d) / (l + d); along z by e:
    # (h - e) / (h + e); a square box turned by 90 deg is itself.
    for d in (0.0, 0.3, 0.8615, 1.2, 1.7):
        want = max(0.0, (1.6 - d) / (1.6 + d)) if d < 1.6 else 0.0
        got = matching.iou3d(box(10, 0, 0), box(10 + d, 0, 0))
        check(abs(got - want) < 1e-9, f"iou3d shift {d}: {got} != {want}")
    for e in (0.0, 0.25, 0.5, 0.99, 1.5):
        want = max(0.0, (1.0 - e) / (1.0 + e))
        got = matching.iou3d(box(5, 2, 1), box(5, 2, 1 + e))
        check(abs(got - want) < 1e-9, f"iou3d z shift {e}: {got} != {want}")
    got = matching.iou3d(box(3, 4, 0, yaw=0.0), box(3, 4, 0, yaw=math.pi / 2))
    check(abs(got - 1.0) < 1e-9, f"iou3d of a square turned 90 deg: {got}")
    # A square of side s and the same square turned 45 deg about its centre intersect in a
    # regular octagon of area 2 (sqrt(2) - 1) s^2.
    s = 1.6
    inter = 2 * (math.sqrt(2) - 1) * s * s
    want = inter / (2 * s * s - inter)
    got = matching.bev_iou(box(0, 0, 0), box(0, 0, 0, yaw=math.pi / 4))
    check(abs(got - want) < 1e-9, f"bev_iou square vs 45 deg: {got} != {want}")
    check(matching.iou3d(box(0, 0, 0), box(5, 0, 0)) == 0.0, "disjoint boxes: IoU 0")


def case_matching(a):
    seed = a.seed if a.seed is not None else random.SystemRandom().randrange(1 << 30)
    print(f"matching: seed {seed}")
    rng = random.Random(seed)
    labels, dets = [], []
    for f in range(120):
        t = 1000.0 + 0.1 * f
        boxes = []
        for k in range(rng.randrange(0, 5)):
            boxes.append(box(rng.uniform(2, 60), rng.uniform(-20, 20), rng.uniform(-9, 9),
                             yaw=rng.uniform(-math.pi, math.pi), track_id=k + 1, points=rng.choice([0, 2, 3, 5, 9, 10, 11, 40])))
        labels.append({"sequence": "t", "frame": f, "time": t, "boxes": boxes})
        for b in boxes:
            for _ in range(rng.choice([0, 1, 1, 2])):  # a miss, a hit, a duplicate
                dets.append(det(f, t, round(rng.uniform(0.1, 1.0), 2),
                                box(b["x"] + rng.gauss(0, 0.4), b["y"] + rng.gauss(0, 0.4), b["z"] + rng.gauss(0, 0.4),
                                    l=1.6 * rng.uniform(0.8, 1.2), w=1.6 * rng.uniform(0.8, 1.2), h=rng.uniform(0.8, 1.2),
                                    yaw=b["yaw"] + rng.gauss(0, 0.3))))
        if rng.random() < 0.3:  # a false alarm on nothing
            dets.append(det(f, t, 0.5, box(rng.uniform(2, 60), rng.uniform(-20, 20), 0)))
    # Frames whose outcome is certain, so that the coverage check below holds for every seed
    # (the random frames alone gave 20 TP at min_points 10 for 1 seed in 400, failing "> 20"):
    # 3 exact hits (TP), 3 false alarms on empty frames (FP), 3 countable drones missed (FN).
    for k in range(9):
        f, t = 120 + k, 1000.0 + 0.1 * (120 + k)
        b = box(10.0 + 4 * k, 0.0, 1.0, yaw=0.1 * k, track_id=1, points=40)
        labels.append({"sequence": "t", "frame": f, "time": t, "boxes": [b] if k < 3 or k >= 6 else []})
        if k < 3:
            dets.append(det(f, t, 0.9, box(b["x"], b["y"], b["z"], yaw=b["yaw"])))
        elif k < 6:
            dets.append(det(f, t, 0.6, box(30.0, 5.0, 2.0)))
    lp, dp = os.path.join(a.work, "m_labels.jsonl"), os.path.join(a.work, "m_dets.jsonl")
    write_jsonl(lp, labels)
    write_jsonl(dp, dets)
    by_frame = {}
    for d in dets:
        by_frame.setdefault(d["frame"], []).append(d)
    for mp in (10, 3):
        jp = os.path.join(a.work, f"m_eval{mp}.json")
        poison(jp)
        run([a.drone_eval, "--labels", lp, "--detections", dp, "--min-points", str(mp), "--json", jp])
        want = json.load(open(jp))["overall"]
        got = {"tp": 0, "fp": 0, "fn": 0, "ignored": 0}
        for fr in labels:
            outcomes, fns = matching.match_frame(fr["boxes"], by_frame.get(fr["frame"], []), min_points=mp)
            for _, what, _, _ in outcomes:
                got[what] += 1
            got["fn"] += len(fns)
        print(f"  min_points {mp}: drone-eval {[want[k] for k in got]}, matching.py {list(got.values())}")
        check(all(got[k] == want[k] for k in got), f"matching.py != drone-eval at min_points {mp} (seed {seed})")
        check(want["tp"] >= 3 and want["fp"] >= 3 and want["fn"] >= 3, f"the case exercises TP, FP and FN (seed {seed})")


def case_merge(a):
    merge = os.path.join(HERE, "merge_sequences.py")
    la = [{"sequence": "a", "frame": f, "time": 10 + 0.1 * f, "boxes": [box(8, 0, 0, track_id=1, points=20)]} for f in range(3)]
    lb = [{"sequence": "b", "frame": f, "time": 50 + 0.1 * f, "boxes": []} for f in range(2)]
    da = [det(1, 10.1, 0.9, box(8, 0, 0)),
          det(3, 10.3, 0.8, box(8, 0, 0))]   # a window past a's last frame
    db = [det(0, 50.0, 0.7, box(20, 3, 1))]
    paths = {n: os.path.join(a.work, n) for n in ("la.jsonl", "lb.jsonl", "da.jsonl", "db.jsonl",
                                                  "ml.jsonl", "md.jsonl", "mi.json", "me.json")}
    for n, rows in (("la.jsonl", la), ("lb.jsonl", lb), ("da.jsonl", da), ("db.jsonl", db)):
        write_jsonl(paths[n], rows)
    poison(paths["ml.jsonl"], paths["md.jsonl"], paths["mi.json"], paths["me.json"])
    run([sys.executable, merge, "--out-labels", paths["ml.jsonl"], "--out-detections", paths["md.jsonl"],
         "--out-index", paths["mi.json"], f"a={paths['la.jsonl']},{paths['da.jsonl']}", f"b={paths['lb.jsonl']},{paths['db.jsonl']}"])
    ml = [json.loads(l) for l in open(paths["ml.jsonl"])]
    md = [json.loads(l) for l in open(paths["md.jsonl"])]
    idx = json.load(open(paths["mi.json"]))
    check([r["frame"] for r in ml] == [0, 1, 2, 3, 4], f"merged label frames {[r['frame'] for r in ml]}")
    check([s["frame_offset"] for s in idx["sequences"]] == [0, 3] and idx["frames"] == 5, f"index {idx}")
    check(md[0]["frame"] == 1 and md[2]["frame"] == 3 and md[1]["frame"] >= 10**6, f"merged detection frames {[d['frame'] for d in md]}")
    run([a.drone_eval, "--labels", paths["ml.jsonl"], "--detections", paths["md.jsonl"], "--json", paths["me.json"]])
    e = json.load(open(paths["me.json"]))
    check(e["overall"]["tp"] == 1 and e["overall"]["fp"] == 1 and e["overall"]["fn"] == 2, f"merged eval {e['overall']}")
    check(e["counts"]["unlabelled_detections"] == 1 and e["counts"]["time_mismatches"] == 0, f"merged counts {e['counts']}")
    # Bad input: named, non-zero.
    with open(paths["lb.jsonl"], "a") as f:
        f.write("{not json\n")
    p = run([sys.executable, merge, "--out-labels", paths["ml.jsonl"], "--out-detections", paths["md.jsonl"],
             "--out-index", paths["mi.json"], f"b={paths['lb.jsonl']},{paths['db.jsonl']}"], expect_ok=False)
    check(p.returncode != 0 and f"{paths['lb.jsonl']}:3:" in p.stderr, f"bad labels line named: {p.stderr.strip()}")
    p = run([sys.executable, merge, "--out-labels", paths["ml.jsonl"], "--out-detections", paths["md.jsonl"],
             "--out-index", paths["mi.json"], "just_a_name"], expect_ok=False)
    check(p.returncode != 0 and "expected NAME=LABELS.jsonl,DETECTIONS.jsonl" in p.stderr, f"bad spec named: {p.stderr.strip()}")


def case_cross_frame(a):
    """cross_frame.py against a hand-worked sequence: a structure whose height jumps, two drones
    stacked in one column and detected in turn, a slow climber, a sequence boundary."""
    tool = os.path.join(HERE, "cross_frame.py")
    labels = [{"sequence": "a" if f < 6 else "b", "frame": f, "time": 0.1 * f, "boxes": []} for f in range(7)]
    dets = []
    for f, z in enumerate([-2.0, -3.8, -2.5, -4.3, -2.0, -4.0]):      # the structure at (14, -9)
        dets.append(det(f, 0.1 * f, 0.4, box(14, -9, z)) | {"id": f"pole{f}"})
    for f in range(4):                                                 # stacked: 0.81 m apart in BEV
        dets.append(det(f, 0.1 * f, 0.5, box(9, 0, 1.0) if f % 2 == 0 else box(9.1, -0.8, -0.5)) | {"id": f"stack{f}"})
    for f in range(6):                                                 # climbing 0.3 m a frame
        dets.append(det(f, 0.1 * f, 0.6, box(20, 5, 0.3 * f)) | {"id": f"climb{f}"})
    dets.append(det(6, 0.6, 0.4, box(14, -9, -2.0)) | {"id": "pole_b6"})  # first frame of sequence b
    lp, dp, kp = (os.path.join(a.work, n) for n in ("cf_labels.jsonl", "cf_dets.jsonl", "cf_kept.jsonl"))
    write_jsonl(lp, labels)
    write_jsonl(dp, dets)
    every = {d["id"] for d in dets}
    # Worked by hand: K = 1 drops every jump from the frame before; K = 2 keeps a height seen
    # two frames back (the structure's f2-f5, the stacked pair's f2-f3).
    for history, dropped in ((1, {"pole1", "pole2", "pole3", "pole4", "pole5", "stack1", "stack2", "stack3"}),
                             (2, {"pole1", "stack1"})):
        poison(kp)
        run([sys.executable, tool, "--labels", lp, "--detections", dp, "--out", kp, "--history", str(history)])
        kept_lines = open(kp).read().splitlines()
        kept = {json.loads(l)["id"] for l in kept_lines}
        check(kept == every - dropped, f"history {history}: dropped {sorted(every - kept)}, expected {sorted(dropped)}")
        original = {json.loads(l)["id"]: l for l in open(dp).read().splitlines()}
        check(all(original[json.loads(l)["id"]] == l for l in kept_lines), f"history {history}: kept lines changed")
    # A larger jump allowance keeps everything; bad input is named.
    poison(kp)
    run([sys.executable, tool, "--labels", lp, "--detections", dp, "--out", kp, "--jump", "3"])
    check(len(open(kp).read().splitlines()) == len(dets), "--jump 3 keeps every detection")
    p = run([sys.executable, tool, "--labels", lp, "--detections", dp, "--out", kp, "--history", "0"], expect_ok=False)
    check(p.returncode != 0 and "--history 0" in p.stderr, f"--history 0 refused: {p.stderr.strip()}")
    with open(dp, "a") as f:
        f.write('{"frame": 1, "x": 0}\n')
    p = run([sys.executable, tool, "--labels", lp, "--detections", dp, "--out", kp], expect_ok=False)
    check(p.returncode != 0 and f"{dp}:{len(dets) + 1}: no y, z" in p.stderr, f"bad line named: {p.stderr.strip()}")


def case_report(a):
    out = os.path.join(a.work, "report_out")
    data = os.path.join(a.work, "report_data")
    scen = os.path.join(a.work, "report_scen")
    for d in (out, data, scen):
        shutil.rmtree(d, ignore_errors=True)
    rd = os.path.join(out, "runs", "cpu")
    os.makedirs(os.path.join(rd, "det"))
    os.makedirs(os.path.join(data, "test"))
    os.makedirs(scen)
    json.dump({"name": "s1", "seed": 3, "scene": {"kind": "lock", "height": 7}, "monitor": {"type": "station", "position": [0, 0, 0]},
               "targets": [{"track_id": 1, "mesh_scale": 0.6, "trajectory": {"type": "line", "start": [8, 0, 0], "velocity": [1, 0, 0]}}]},
              open(os.path.join(scen, "s1.json"), "w"))
    labels = [{"sequence": "s1", "frame": 0, "time": 5.0, "boxes": [box(8, 0, 0.5, track_id=1, points=25)]},
              {"sequence": "s1", "frame": 1, "time": 5.1, "boxes": [box(8.1, 0, 0.5, track_id=1, points=4)]},
              {"sequence": "s1", "frame": 2, "time": 5.2, "boxes": []}]
    # frame 0: on the drone in BEV, 0.6 m low (3D IoU 0.25: FP + FN; BEV IoU 1); frame 2: a
    # false alarm on nothing; frame 1: a hard case found (ignored at >= 10, TP at >= 3).
    dets = [det(0, 5.0, 0.9, box(8, 0, -0.1)),
            det(1, 5.1, 0.8, box(8.1, 0, 0.5)),
            det(2, 5.2, 0.6, box(30, 5, 0))]
    lp = os.path.join(data, "test", "s1.labels.jsonl")
    write_jsonl(lp, labels)
    write_jsonl(os.path.join(rd, "det", "s1.jsonl"), dets)
    with open(os.path.join(rd, "det", "s1.log"), "w") as f:
        f.write("drone-detect: 3 frames, 3 detections\n  backbone + head              mean   120.500 ms  median 1 ms  max 1 ms\n")
    with open(os.path.join(rd, "detect_seconds.txt"), "w") as f:
        f.write("1.5\n")
    wpath = os.path.join(a.work, "w.safetensors")
    with open(wpath, "wb") as f:
        f.write(b"12345678")
    run([sys.executable, os.path.join(HERE, "merge_sequences.py"), "--out-labels", os.path.join(rd, "labels.jsonl"),
         "--out-detections", os.path.join(rd, "detections.jsonl"), "--out-index", os.path.join(rd, "index.json"),
         f"s1={lp},{os.path.join(rd, 'det', 's1.jsonl')}"])
    for mp in (10, 3):
        for src, dst in ((os.path.join(rd, "detections.jsonl"), f"eval_min{mp}.json"),
                         (os.path.join(rd, "det", "s1.jsonl"), f"seq_s1_min{mp}.json")):
            run([a.drone_eval, "--labels", lp, "--detections", src, "--min-points", str(mp), "--json", os.path.join(rd, dst)])
    poison(os.path.join(out, "report.md"), os.path.join(out, "summary.json"))
    cmd = [sys.executable, os.path.join(HERE, "make_report.py"), "--out", out, "--weights", wpath, "--data", data,
           "--devices", "cpu", "--sequences", "s1", "--scenarios", scen]
    run(cmd)
    rep = open(os.path.join(out, "report.md")).read()
    summ = json.load(open(os.path.join(out, "summary.json")))
    o10 = summ["results"]["cpu"]["min10"]["overall"]
    o3 = summ["results"]["cpu"]["min3"]["overall"]
    check((o10["tp"], o10["fp"], o10["fn"], o10["ignored"]) == (0, 2, 1, 1), f"min10 overall {o10}")
    check((o3["tp"], o3["fp"], o3["fn"]) == (1, 2, 1), f"min3 overall {o3}")
    check("| cpu | 0 | 2 | 1 | 1 | 1 | 0.000 | 0.000 | 0.000 | n/a |" in rep, "the >= 10 overall row in report.md")
    check("| cpu | 1 | 2 | 1 | 0 | 0 | 0.333 | 0.500 | 0.400 | 1.00 |" in rep, "the >= 3 overall row in report.md")
    dg = summ["diagnostic"]
    check(dg["fp_on_drone_wrong_height"] == 1 and dg["fp_on_nothing"] == 1, f"diagnostic {dg}")
    check(abs(summ["results"]["cpu"]["backbone_ms_per_frame"] - 120.5) < 1e-9, "timing parsed from the log")
    heads = [l for i, l in enumerate(rep.splitlines()) if l.startswith("| ") and i + 1 < len(rep.splitlines())
             and rep.splitlines()[i + 1].startswith("|---")]
    check(len(heads) >= 10, f"{len(heads)} tables")
    for h in heads:
        check("simulated" in h or "(simulated data" in h, f"table header without 'simulated': {h}")
    for l in rep.splitlines():
        if l.startswith("## "):
            check("simulated" in l, f"section without 'simulated': {l}")
    check("NOT the paper's rule" in rep, "the >= 3 table is labelled as not the paper's rule")
    check("| 1: line (iris x0.6) |" in rep, "a drone mesh scale the training never saw is named with its flight")
    check("## Test set (" in rep and "held-out test scenarios" in rep, "the test split's title")
    # The unseen split: the same run read from DATA/unseen, titled as the robustness check it is.
    os.makedirs(os.path.join(data, "unseen"))
    shutil.copy(lp, os.path.join(data, "unseen", "s1.labels.jsonl"))
    poison(os.path.join(out, "report.md"), os.path.join(out, "summary.json"))
    run(cmd + ["--split", "unseen"])
    rep_u = open(os.path.join(out, "report.md")).read()
    check("## Unseen set (" in rep_u and "it chooses nothing" in rep_u and "## Test set (" not in rep_u,
          "the unseen split's title and purpose")
    check("| cpu | 0 | 2 | 1 | 1 | 1 | 0.000 | 0.000 | 0.000 | n/a |" in rep_u, "the unseen split's >= 10 overall row")
    # A detection whose time is 50 ms off its frame's: drone-eval counts it, the report refuses.
    bad = json.load(open(os.path.join(rd, "eval_min10.json")))
    bad["counts"]["time_mismatches"] = 1
    json.dump(bad, open(os.path.join(rd, "eval_min10.json"), "w"))
    p = run(cmd, expect_ok=False)
    check(p.returncode != 0 and "time differs" in p.stderr, f"time mismatch refused: {p.stderr.strip()}")


def case_variants(a):
    """Two variants scored by drone-eval through make_report.py's summary layout: a frame with
    one found drone and one false alarm (variant A), the same frame with the drone missed
    (variant B). compare_variants.py must carry drone-eval's counts into each row."""
    lp = os.path.join(a.work, "v_labels.jsonl")
    labels = [{"sequence": "s", "frame": 0, "time": 0.0, "boxes": [box(12, 0, 0.5, track_id=1, points=40)]},
              {"sequence": "s", "frame": 1, "time": 0.1, "boxes": [box(35, 4, 1.5, track_id=2, points=30)]}]
    write_jsonl(lp, labels)
    runs = {"A": [det(0, 0.0, 0.9, box(12, 0, 0.5)), det(1, 0.1, 0.7, box(35, 4, 1.5)), det(1, 0.1, 0.5, box(50, -3, 0))],
            "B": [det(1, 0.1, 0.6, box(35.05, 4, 1.5))]}
    specs = []
    for name, dets in runs.items():
        d = os.path.join(a.work, f"v_{name}")
        os.makedirs(d, exist_ok=True)
        dp = os.path.join(d, "det.jsonl")
        write_jsonl(dp, dets)
        ej = os.path.join(d, "eval.json")
        poison(ej)
        run([a.drone_eval, "--labels", lp, "--detections", dp, "--min-points", "10", "--json", ej])
        ev = json.load(open(ej))
        json.dump({"results": {"cpu": {"min10": {"overall": ev["overall"], "by_range": ev["by_range"]}}}},
                  open(os.path.join(d, "summary.json"), "w"))
        ep = os.path.join(d, "epochs.jsonl")
        write_jsonl(ep, [{"epoch": 0, "loss": 2.0, "elapsed_seconds": 10.0},
                         {"epoch": 1, "loss": 1.5, "elapsed_seconds": 21.0, "val": {"f1": 0.4}}])
        specs.append(f"{name}={d},{ep}" if name == "A" else f"{name}={d}")
    md = os.path.join(a.work, "variants.md")
    poison(md)
    tool = os.path.join(HERE, "compare_variants.py")
    run([sys.executable, tool, "--md", md] + specs)
    rows = {l.split("|")[1].strip(): [c.strip() for c in l.split("|")[2:-1]]
            for l in open(md).read().splitlines()[2:]}
    head = open(md).read().splitlines()[0]
    check("simulated" in head and ">= 10 returns" in head, f"header: {head}")
    bins = [c.strip() for c in head.split("|")[1:-1]][9:]
    check(bins[:3] == ["F1 0-20 m", "F1 20-40 m", "F1 40-68 m"], f"bin columns {bins}")
    # A: frame 0 TP, frame 1 TP + FP at 50 m -> TP 2 FP 1 FN 0; B: frame 1 TP, frame 0 FN.
    check(rows.get("A", [])[:8] == ["2", "21", "2", "1", "0", "0.667", "1.000", "0.800"], f"row A {rows.get('A')}")
    check(rows.get("B", [])[:8] == ["n/a", "n/a", "1", "0", "1", "1.000", "0.500", "0.667"], f"row B {rows.get('B')}")
    check(rows.get("A", [])[8:11] == ["1.000", "1.000", "0.000"], f"row A by range {rows.get('A')}")
    check(rows.get("B", [])[8:11] == ["0.000", "1.000", "n/a"], f"row B by range {rows.get('B')}")
    for bad, why in (([f"A={a.work}/nowhere"], "summary.json"), (specs + [specs[0]], "given twice"),
                     (["--device", "cuda-fp16"] + specs, "no results for device"), (["A"], "expected NAME=")):
        poison(md)
        p = run([sys.executable, tool, "--md", md] + bad, expect_ok=False)
        check(p.returncode != 0 and why in p.stderr, f"{bad}: {p.stderr.strip()}")
        check(open(md).read().startswith("poison"), f"{bad}: table written despite the error")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("case", choices=["iou", "matching", "merge", "report", "variants", "cross_frame"])
    ap.add_argument("--drone-eval", required=True)
    ap.add_argument("--work", required=True)
    ap.add_argument("--seed", type=int, default=None)
    a = ap.parse_args()
    os.makedirs(a.work, exist_ok=True)
    {"iou": case_iou, "matching": case_matching, "merge": case_merge, "report": case_report,
     "variants": case_variants, "cross_frame": case_cross_frame}[a.case](a)
    if FAILURES:
        print(f"{len(FAILURES)} check(s) failed")
        sys.exit(1)
    print("passed")


if __name__ == "__main__":
    main()
