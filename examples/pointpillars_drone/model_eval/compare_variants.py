#!/usr/bin/env python3
"""The paper's comparison of training data as one markdown table (docs/model.md, issue 7).

Interpreter: the python3 first on PATH (standard library; matplotlib only for --png).

Each variant is NAME=EVAL_DIR[,EPOCHS.jsonl]: EVAL_DIR is what scripts/eval_model.sh wrote
for that variant's weights (its summary.json, from drone-eval's counts); EPOCHS the trainer's
epochs.jsonl of that variant (optional: the table's epoch and seconds columns, the curves).

    compare_variants.py [--device cpu] [--min-points 10] [--md OUT.md] [--png OUT.png]
                        [--title TEXT] NAME=EVAL_DIR[,EPOCHS] ...

The table: per variant TP, FP, FN, precision, recall, F1 overall and F1 per range bin, for
drones with >= --min-points returns (10: the paper's rule; 3 also in summary.json), from the
`--device` run. Every header says the data is simulated. --png draws each variant's training
loss and its validation F1 (the trainer's PyTorch matching on composed frames) per epoch.
A missing or malformed summary, an unknown device or rule, or a repeated name is an error that
names the file (exit status 1); nothing is written then.
"""
import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import jsonl  # noqa: E402


def fail(msg):
    sys.exit(f"compare_variants: {msg}")


def fmt(x, digits=3):
    return "n/a" if x is None else f"{x:.{digits}f}"


def load_variant(spec, device, rule):
    if "=" not in spec:
        fail(f"'{spec}': expected NAME=EVAL_DIR[,EPOCHS.jsonl]")
    name, rest = spec.split("=", 1)
    parts = rest.split(",")
    if not name or not parts[0] or len(parts) > 2:
        fail(f"'{spec}': expected NAME=EVAL_DIR[,EPOCHS.jsonl]")
    path = os.path.join(parts[0], "summary.json")
    try:
        with open(path) as f:
            summary = json.load(f)
    except (OSError, ValueError) as e:
        fail(f"{path}: {e}")
    try:
        res = summary["results"][device]
    except (KeyError, TypeError):
        fail(f"{path}: no results for device '{device}' (has: {', '.join(summary.get('results', {}))})")
    key = f"min{rule}"
    if key not in res:
        fail(f"{path}: no '{key}' results for device '{device}'")
    try:
        overall = res[key]["overall"]
        bins = res[key]["by_range"]
        counts = {k: int(overall[k]) for k in ("tp", "fp", "fn")}
    except (KeyError, TypeError, ValueError) as e:
        fail(f"{path}: malformed '{key}' results ({e})")
    epochs = None
    if len(parts) == 2:
        def numeric(r):
            return None if isinstance(r.get("epoch"), int) and isinstance(r.get("loss"), (int, float)) \
                else 'missing "epoch" or "loss"'
        epochs = jsonl.read_jsonl(parts[1], fail, check=numeric)
        if not epochs:
            fail(f"{parts[1]}: no epochs")
    return {"name": name, "counts": counts, "overall": overall, "bins": bins, "epochs": epochs,
            "weights": summary.get("weights", {})}


def prf(c):
    """Precision, recall, F1 recomputed from the counts (None where undefined)."""
    tp, fp, fn = c["tp"], c["fp"], c["fn"]
    p = tp / (tp + fp) if tp + fp else None
    r = tp / (tp + fn) if tp + fn else None
    f = 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else None
    return p, r, f


def table(variants, device, rule):
    bin_names = [b["bin"] for b in variants[0]["bins"] if b.get("bin") != ">68"]
    head = (f"| variant (simulated data: digital twin; {device}; drones with >= {rule} returns, 3D IoU >= 0.3) "
            "| epochs | train s | TP | FP | FN | precision | recall | F1 | "
            + " | ".join(f"F1 {b} m" for b in bin_names) + " |")
    lines = [head, "|---|" + "---:|" * (8 + len(bin_names))]
    for v in variants:
        p, r, f = prf(v["counts"])
        ep = v["epochs"]
        n_ep = str(len(ep)) if ep else "n/a"
        secs = ep[-1].get("elapsed_seconds") if ep else None
        by = {b.get("bin"): b for b in v["bins"]}
        cells = []
        for b in bin_names:
            c = by.get(b)
            cells.append(fmt(prf({k: int(c[k]) for k in ("tp", "fp", "fn")})[2]) if c else "n/a")
        c = v["counts"]
        lines.append(f"| {v['name']} | {n_ep} | {fmt(secs, 0) if secs is not None else 'n/a'} | {c['tp']} | {c['fp']} | "
                     f"{c['fn']} | {fmt(p)} | {fmt(r)} | {fmt(f)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot(variants, out, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (al, ar) = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    for v in variants:
        if not v["epochs"]:
            continue
        ep = [r["epoch"] for r in v["epochs"]]
        al.plot(ep, [r["loss"] for r in v["epochs"]], "-", lw=1.6, label=v["name"])
        pts = [(r["epoch"], (r.get("val") or {}).get("f1")) for r in v["epochs"]]
        pts = [p for p in pts if isinstance(p[1], (int, float))]
        ar.plot([p[0] for p in pts], [p[1] for p in pts], "o-", ms=3.5, lw=1.4, label=v["name"])
    al.set_xlabel("epoch")
    al.set_ylabel("mean training loss")
    al.set_title("Training loss")
    al.grid(alpha=0.3)
    al.legend(fontsize=9)
    ar.set_xlabel("epoch")
    ar.set_ylabel("validation F1")
    ar.set_title("Validation F1 during training\n(PyTorch, composed twin frames, >= 10 returns, 3D IoU >= 0.3)",
                 fontsize=10)
    ar.grid(alpha=0.3)
    ar.legend(fontsize=9)
    fig.suptitle(title or "Training-data variants (simulated data: digital twin)", fontsize=12)
    fig.savefig(out, dpi=90)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description="The training-data comparison as a markdown table.")
    ap.add_argument("variants", nargs="+", metavar="NAME=EVAL_DIR[,EPOCHS]")
    ap.add_argument("--device", default="cpu", help="which detector run of summary.json (default cpu)")
    ap.add_argument("--min-points", type=int, default=10, choices=[3, 10])
    ap.add_argument("--md", help="write the table here (default: stdout only)")
    ap.add_argument("--png", help="draw the training curves here (matplotlib)")
    ap.add_argument("--title")
    a = ap.parse_args(argv)
    variants = [load_variant(s, a.device, a.min_points) for s in a.variants]
    names = [v["name"] for v in variants]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        fail(f"variant name(s) given twice: {', '.join(dup)}")
    if a.png and not any(v["epochs"] for v in variants):
        fail("--png needs at least one variant with its EPOCHS.jsonl")
    md = table(variants, a.device, a.min_points)
    if a.md:
        with open(a.md, "w") as f:
            f.write(md)
    if a.png:
        plot(variants, a.png, a.title)
    sys.stdout.write(md)


if __name__ == "__main__":
    main()
