#!/usr/bin/env python3
"""Writes the model evaluation's markdown tables and summary JSON (docs/model.md).

Interpreter: the python3 first on PATH (standard library only).

Reads what scripts/eval_model.sh left in OUT/runs/DEVICE/ (drone-eval's JSON of the merged
test set and of each sequence, with >= 10 and >= 3 returns; drone-detect's logs) and the
cached test dataset (labels, manifest), and writes OUT/report.md and OUT/summary.json.

    make_report.py --out OUT --weights W --data DATA --devices cpu [cuda-fp32 cuda-fp16] \
        --sequences NAME... [--split test|val|unseen] [--scenarios DIR]

Every table says that its data is simulated. Nothing is computed here that drone-eval did not
count, except the summaries of the labels (boxes per sequence and by number of returns) and
the fp32 / fp16 F1 difference.
"""
import argparse
import hashlib
import json
import os
import re
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import jsonl  # noqa: E402
import matching  # noqa: E402
from splits import SPLITS  # noqa: E402

SIM = "simulated data: digital twin"
TARGET_RECALL, TARGET_PRECISION = 0.90, 0.97   # issue 7, drones with >= 10 returns, 3D IoU >= 0.3
PAPER_RECALL, PAPER_PRECISION = 0.80, 0.96     # what the paper measured on its real data
F1_AGREEMENT_POINTS = 0.5                       # fp32 vs fp16, issue 7


def fail(msg):
    sys.exit(f"make_report: {msg}")


def load_json(path):
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except OSError as e:
        fail(f"{path}: {e.strerror}")
    except json.JSONDecodeError as e:
        fail(f"{path}: not JSON ({e.msg})")


def read_jsonl(path):
    return jsonl.read_jsonl(path, fail)


def fmt(v, digits=3):
    return "n/a" if v is None else f"{v:.{digits}f}"


def counts_cells(c):
    return [str(c["tp"]), str(c["fp"]), str(c["fn"]), str(c["hard"]), str(c["ignored"]),
            fmt(c["precision"]), fmt(c["recall"]), fmt(c["f1"]), fmt(c["mean_iou"], 2)]


METRIC_HEAD = ["TP", "FP", "FN", "hard", "ignored", "precision", "recall", "F1", "mean IoU"]


def table(head, rows):
    out = ["| " + " | ".join(head) + " |", "|" + "|".join("---" if i == 0 else "---:" for i in range(len(head))) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def timing_of(log_path):
    """drone-detect --timing's mean backbone + head time per frame (ms), or None."""
    try:
        text = open(log_path, encoding="utf-8", errors="replace").read()
    except OSError:
        return None, None
    m = re.search(r"backbone \+ head\s+mean\s+([0-9.]+) ms", text)
    frames = re.search(r"drone-detect: (\d+) frames", text)
    return (float(m.group(1)) if m else None), (int(frames.group(1)) if frames else None)


def scenario_summary(path):
    s = load_json(path)
    sc = s.get("scene", {"kind": "field", "height": 10})
    scene = sc.get("kind", "field") + (f", ground {sc.get('height', 10):g} m below" if sc.get("kind") != "las" else "")
    mon = s.get("monitor", {"type": "station"})
    monitor = "station-keeping" if mon.get("type", "station") == "station" else f"moving ({mon['type']})"
    if "yaw_deg" in mon:
        monitor += f", heading {mon['yaw_deg']:g} deg"
    # A drone mesh other than the Iris at scale 1 (what the training saw) is named with its flight.
    kinds = [t["trajectory"]["type"]
             + (f" ({t.get('mesh', 'iris')} x{t.get('mesh_scale', 1):g})"
                if t.get("mesh", "iris") != "iris" or t.get("mesh_scale", 1) != 1 else "")
             for t in s["targets"]]
    return {"scene": scene, "monitor": monitor, "drones": len(kinds), "flights": ", ".join(kinds),
            "seed": s.get("seed", 1), "duration_s": s.get("duration_s", 10)}


def main(argv=None):
    ap = argparse.ArgumentParser(description="Markdown tables and summary JSON of scripts/eval_model.sh.")
    ap.add_argument("--out", required=True)
    ap.add_argument("--weights", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--devices", nargs="+", required=True)
    ap.add_argument("--sequences", nargs="+", required=True)
    ap.add_argument("--split", default="test", choices=sorted(SPLITS),
                    help="the dataset's folder DATA/SPLIT and the scenarios' folder (default test)")
    ap.add_argument("--scenarios", default=None, help="default examples/digital_twin/scenarios/SPLIT")
    a = ap.parse_args(argv)
    if a.scenarios is None:
        a.scenarios = f"examples/digital_twin/scenarios/{a.split}"

    with open(a.weights, "rb") as f:
        wbytes = f.read()
    wsha = hashlib.sha256(wbytes).hexdigest()

    # --- the test set, from the labels themselves
    seq_rows, totals = [], {"frames": 0, "empty": 0, "boxes": 0, "p10": 0, "p3": 0, "p0": 0}
    scen_by_name = {}
    if os.path.isdir(a.scenarios):
        for fn in sorted(os.listdir(a.scenarios)):
            if fn.endswith(".json"):
                j = load_json(os.path.join(a.scenarios, fn))
                scen_by_name[j.get("name")] = os.path.join(a.scenarios, fn)
    for n in a.sequences:
        labels = read_jsonl(os.path.join(a.data, a.split, f"{n}.labels.jsonl"))
        boxes = [b for r in labels for b in r["boxes"]]
        st = {"frames": len(labels), "empty": sum(1 for r in labels if not r["boxes"]), "boxes": len(boxes),
              "p10": sum(b["points"] >= 10 for b in boxes), "p3": sum(b["points"] >= 3 for b in boxes),
              "p0": sum(b["points"] == 0 for b in boxes)}
        for k in totals:
            totals[k] += st[k]
        sc = scenario_summary(scen_by_name[n]) if n in scen_by_name else {}
        seq_rows.append((n, sc, st))

    lines = [f"# Model evaluation: `{a.weights}`", "",
             f"**All data here is simulated (the digital twin)**: "
             + SPLITS[a.split][1]
             + f"(`{a.scenarios}/*.json`, dataset `{a.data}`). The model has never been scored on a real LiDAR frame.", "",
             f"weights: `{a.weights}` ({len(wbytes):,} bytes, sha256 `{wsha[:16]}...`); detector: `drone-detect` "
             f"(C++), runs: {', '.join(a.devices)}; evaluation: `drone-eval`, 3D IoU >= 0.3.", ""]

    lines += [f"## {SPLITS[a.split][0]} (" + SIM + ")", ""]
    rows = []
    for n, sc, st in seq_rows:
        rows.append([f"`{n}`", sc.get("scene", "?"), sc.get("monitor", "?"), f"{sc.get('drones', '?')}: {sc.get('flights', '?')}",
                     str(st["frames"]), str(st["empty"]), str(st["boxes"]), str(st["p10"]), str(st["p3"]), str(st["p0"])])
    rows.append(["**all**", "", "", "", str(totals["frames"]), str(totals["empty"]), str(totals["boxes"]),
                 str(totals["p10"]), str(totals["p3"]), str(totals["p0"])])
    lines += [table(["sequence (simulated)", "scene", "monitor", "drones: flights", "frames", "frames without drone",
                     "boxes", ">= 10 returns", ">= 3 returns", "0 returns"], rows), ""]

    # --- results per device
    results = {}
    for dev in a.devices:
        rd = os.path.join(a.out, "runs", dev)
        results[dev] = {mp: load_json(os.path.join(rd, f"eval_min{mp}.json")) for mp in (10, 3)}
        results[dev]["seq"] = {mp: {n: load_json(os.path.join(rd, f"seq_{n}_min{mp}.json")) for n in a.sequences}
                               for mp in (10, 3)}
        ms, frames = [], 0
        for n in a.sequences:
            t, f = timing_of(os.path.join(rd, "det", f"{n}.log"))
            if t is not None and f:
                ms.append((t, f))
                frames += f
        results[dev]["backbone_ms"] = sum(t * f for t, f in ms) / frames if frames else None
        try:
            results[dev]["detect_seconds"] = float(open(os.path.join(rd, "detect_seconds.txt")).read())
        except (OSError, ValueError):
            results[dev]["detect_seconds"] = None
        c = results[dev][10]["counts"]
        if c["time_mismatches"]:
            fail(f"{rd}: {c['time_mismatches']} detections whose time differs from their frame's by > 1 ms: "
                 "the detector's frame windows are not the twin's frames (docs/twin.md, \"Dataset layout\")")

    main_dev = a.devices[0]
    o10 = results[main_dev][10]["overall"]

    def meets(v, t):
        return "n/a" if v is None else ("**yes**" if v >= t else "no")

    lines += [f"## Against the targets ({SIM}; `{main_dev}`; drones with >= 10 returns, 3D IoU >= 0.3)", "",
              table(["metric (simulated data)", "measured", "issue 7 target", "met", "paper, real data"],
                    [["recall", fmt(o10["recall"]), f">= {TARGET_RECALL:.2f}", meets(o10["recall"], TARGET_RECALL), f"{PAPER_RECALL:.2f}"],
                     ["precision", fmt(o10["precision"]), f">= {TARGET_PRECISION:.2f}", meets(o10["precision"], TARGET_PRECISION), f"{PAPER_PRECISION:.2f}"],
                     ["F1", fmt(o10["f1"]), "", "", ""]]), ""]

    def section(mp, rule):
        r = results[main_dev][mp]
        out = [f"## {rule} ({SIM})", ""]
        out += [f"Overall, every run (frames {r['counts']['frames']}, {r['counts']['frames_with_gt']} with drones, "
                f"{r['counts']['gt_boxes']} boxes, detections of unlabelled frames: {r['counts']['unlabelled_detections']}):", ""]
        rows = [[f"{d}"] + counts_cells(results[d][mp]["overall"]) for d in a.devices]
        out += [table(["run (simulated data)"] + METRIC_HEAD, rows), ""]
        out += [f"By range bin (`{main_dev}`; range = distance of the box centre from the sensor):", ""]
        rows = [[b["bin"] + " m"] + counts_cells(b) for b in r["by_range"]]
        out += [table(["range (simulated data)"] + METRIC_HEAD, rows), ""]
        out += [f"By altitude layer (`{main_dev}`; the detector's 1 m layers from z = -10.5 m, layers with anything in them):", ""]
        rows = [[f"{b['layer']} [{b['z_min']:+.1f}, {b['z_max']:+.1f})"] + counts_cells(b) for b in r["by_layer"]
                if b["tp"] + b["fp"] + b["fn"] + b["hard"] + b["ignored"] > 0]
        out += [table(["layer, z (m) (simulated data)"] + METRIC_HEAD, rows), ""]
        out += [f"By sequence (`{main_dev}`):", ""]
        rows = [[f"`{n}`"] + counts_cells(results[main_dev]["seq"][mp][n]["overall"]) for n in a.sequences]
        out += [table(["sequence (simulated data)"] + METRIC_HEAD, rows), ""]
        return out

    lines += section(10, "Drones with >= 10 returns (the paper's rule)")
    lines += section(3, "Drones with >= 3 returns (secondary: NOT the paper's rule)")

    # --- precision agreement
    agreement = None
    if "cuda-fp32" in results and "cuda-fp16" in results:
        rows, agreement = [], {}
        for mp in (10, 3):
            f32 = results["cuda-fp32"][mp]["overall"]["f1"]
            f16 = results["cuda-fp16"][mp]["overall"]["f1"]
            fc = results["cpu"][mp]["overall"]["f1"] if "cpu" in results else None
            d = None if f32 is None or f16 is None else abs(f32 - f16) * 100
            agreement[f"min{mp}"] = {"cpu_f1": fc, "cuda_fp32_f1": f32, "cuda_fp16_f1": f16, "fp32_fp16_points": d,
                                     "within": None if d is None else d <= F1_AGREEMENT_POINTS}
            rows.append([f">= {mp} returns", fmt(fc, 4), fmt(f32, 4), fmt(f16, 4), fmt(d, 2),
                         "n/a" if d is None else ("**yes**" if d <= F1_AGREEMENT_POINTS else "no")])
        lines += [f"## fp32 against fp16 ({SIM})", "",
                  table(["rule (simulated data)", "F1 CPU fp32", "F1 CUDA fp32", "F1 CUDA fp16", "|fp32 - fp16| (F1 points)",
                         f"within {F1_AGREEMENT_POINTS} points"], rows), ""]

    # --- where the errors are: the Python copy of the matching (matching.py), checked against
    # drone-eval's counts first, then asked what drone-eval does not report
    rd = os.path.join(a.out, "runs", main_dev)
    mlabels = read_jsonl(os.path.join(rd, "labels.jsonl"))
    mdets = {}
    for d in read_jsonl(os.path.join(rd, "detections.jsonl")):
        mdets.setdefault(d["frame"], []).append(d)
    tot = {"tp": 0, "fp": 0, "fn": 0, "ignored": 0}
    bev = {"tp": 0, "fp": 0, "fn": 0}
    fp_on_drone = fp_nothing = fp_partial = 0
    dz = []
    for fr in mlabels:
        boxes, ds = fr["boxes"], mdets.get(fr["frame"], [])
        outcomes, fns = matching.match_frame(boxes, ds)
        for d, what, _, _ in outcomes:
            tot[what] += 1
            if what == "fp":
                best = max([matching.bev_iou(d, b) for b in boxes] + [0.0])
                if best >= 0.3:
                    fp_on_drone += 1
                elif best < 0.1:
                    fp_nothing += 1
                else:
                    fp_partial += 1
        tot["fn"] += len(fns)
        bo, bfns = matching.match_frame(boxes, ds, iou=matching.bev_iou)
        for d, what, k, _ in bo:
            if what in bev:
                bev[what] += 1
            if k is not None:
                dz.append(d["z"] - boxes[k]["z"])
        bev["fn"] += len(bfns)
    de = results[main_dev][10]["overall"]
    if any(tot[k] != de[k] for k in tot):
        fail(f"matching.py counts {tot} differ from drone-eval's {{tp: {de['tp']}, fp: {de['fp']}, fn: {de['fn']}, "
             f"ignored: {de['ignored']}}} on {rd}: the Python copy of the matching rule has drifted")
    bp = bev["tp"] / (bev["tp"] + bev["fp"]) if bev["tp"] + bev["fp"] else None
    br = bev["tp"] / (bev["tp"] + bev["fn"]) if bev["tp"] + bev["fn"] else None
    bf = 2 * bev["tp"] / (2 * bev["tp"] + bev["fp"] + bev["fn"]) if bev["tp"] + bev["fp"] + bev["fn"] else None
    dz.sort()
    q = (lambda p: dz[min(len(dz) - 1, int(p * len(dz)))]) if dz else (lambda p: None)
    layers = {}
    for ds in mdets.values():
        for d in ds:
            layers[d.get("layer")] = layers.get(d.get("layer"), 0) + 1
    top = sorted(layers.items(), key=lambda kv: -kv[1])[:3]
    ndet = sum(layers.values())
    lines += [f"## Where the errors are ({SIM}; `{main_dev}`; a diagnostic, not the paper's metric)", "",
              f"`matching.py` repeats drone-eval's matching in Python; its counts on this run equal drone-eval's "
              f"(TP {tot['tp']}, FP {tot['fp']}, FN {tot['fn']}, ignored {tot['ignored']}: checked by make_report.py).", "",
              table(["question (simulated data, drones with >= 10 returns)", "answer"],
                    [["false positives on a drone in bird's-eye view (BEV IoU >= 0.3 with a box), wrong height",
                      f"{fp_on_drone} of {tot['fp']}"],
                     ["false positives partly on a drone (0.1 <= BEV IoU < 0.3)", f"{fp_partial} of {tot['fp']}"],
                     ["false positives on no drone (BEV IoU < 0.1 with every box)", f"{fp_nothing} of {tot['fp']}"],
                     ["if height were ignored (BEV IoU >= 0.3): TP / FP / FN",
                      f"{bev['tp']} / {bev['fp']} / {bev['fn']}: precision {fmt(bp)}, recall {fmt(br)}, F1 {fmt(bf)}"],
                     ["height error of BEV-matched detections, z_det - z_true (m): 10th / 50th / 90th percentile",
                      " / ".join(fmt(q(p), 2) for p in (0.1, 0.5, 0.9)) + f" ({len(dz)} detections)"],
                     ["anchor layers of the detections (most used)",
                      ", ".join(f"layer {k}: {v}" for k, v in top) + f" (of {ndet})"]]), ""]

    rows = []
    for d in a.devices:
        rows.append([d, fmt(results[d]["backbone_ms"], 1), fmt(results[d]["detect_seconds"], 1)])
    lines += [f"## Time ({SIM} frames, {totals['frames']} in all)", "",
              table(["run (simulated data)", "backbone + head, mean ms per frame", "drone-detect wall s, all sequences"], rows), ""]

    with open(os.path.join(a.out, "report.md"), "w", encoding="utf-8") as f:
        f.write("\n".join(lines).rstrip() + "\n")
    summary = {"data": SIM, "weights": a.weights, "weights_sha256": wsha, "dataset": a.data,
               "test_set": {"sequences": a.sequences, **totals}, "devices": a.devices,
               "targets": {"recall": TARGET_RECALL, "precision": TARGET_PRECISION, "min_points": 10, "iou": 0.3},
               "results": {d: {"min10": {"overall": results[d][10]["overall"], "by_range": results[d][10]["by_range"],
                                         "counts": results[d][10]["counts"]},
                               "min3": {"overall": results[d][3]["overall"], "by_range": results[d][3]["by_range"]},
                               "backbone_ms_per_frame": results[d]["backbone_ms"],
                               "detect_seconds": results[d]["detect_seconds"]} for d in a.devices},
               "fp32_fp16": agreement,
               "diagnostic": {"fp_on_drone_wrong_height": fp_on_drone, "fp_partial": fp_partial, "fp_on_nothing": fp_nothing,
                              "bev_only": {**bev, "precision": bp, "recall": br, "f1": bf},
                              "dz_percentiles_10_50_90": [q(0.1), q(0.5), q(0.9)]}}
    with open(os.path.join(a.out, "summary.json"), "w", encoding="utf-8") as f:
        json.dump(summary, f, indent=1)
        f.write("\n")


if __name__ == "__main__":
    main()
