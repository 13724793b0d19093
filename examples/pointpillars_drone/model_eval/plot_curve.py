#!/usr/bin/env python3
"""Draws a training curve PNG from the trainer's epochs.jsonl (docs/training.md).

Interpreter: the python3 first on PATH (matplotlib, numpy: scripts/install_deps.sh).

Left: the mean training losses per epoch (total, classification, box, direction). Right: the
validation precision, recall and F1 the trainer logged per epoch (PyTorch's own matching on
composed twin frames, not drone-eval), the best epoch marked, and the learning rate.

    plot_curve.py EPOCHS.jsonl OUT.png [--title TEXT] [--dpi 90]
"""
import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import jsonl  # noqa: E402


def fail(msg):
    sys.exit(f"plot_curve: {msg}")


def read_epochs(path):
    def numeric(r):
        for k in ("epoch", "loss"):
            if not isinstance(r.get(k), (int, float)):
                return f'missing or non-numeric "{k}"'
        return None
    rows = jsonl.read_jsonl(path, fail, check=numeric)
    if not rows:
        fail(f"{path}: no epochs")
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description="Training curve PNG from epochs.jsonl.")
    ap.add_argument("epochs")
    ap.add_argument("out")
    ap.add_argument("--title", default=None)
    ap.add_argument("--dpi", type=int, default=90)
    a = ap.parse_args(argv)
    rows = read_epochs(a.epochs)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [r["epoch"] for r in rows]
    fig, (al, ar) = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    for key, lab, style in (("loss", "total loss", "-"), ("cls_loss", "classification (focal)", "--"),
                            ("box_loss", "box (smooth L1)", "-."), ("dir_loss", "direction", ":")):
        ys = [r.get(key) for r in rows]
        if all(isinstance(y, (int, float)) for y in ys):
            al.plot(ep, ys, style, lw=1.8, label=lab)
    al.set_xlabel("epoch")
    al.set_ylabel("mean training loss")
    al.set_title("Training losses")
    al.grid(alpha=0.3)
    al.legend(fontsize=9)

    val = [r.get("val") or {} for r in rows]
    for key, lab, col in (("precision", "precision", "tab:blue"), ("recall", "recall", "tab:orange"),
                          ("f1", "F1", "tab:green")):
        pts = [(e, v.get(key)) for e, v in zip(ep, val) if isinstance(v.get(key), (int, float))]
        if pts:
            ar.plot([p[0] for p in pts], [p[1] for p in pts], "o-", ms=3.5, lw=1.5, color=col, label=lab)
    best = rows[-1].get("best_epoch")
    if isinstance(best, int):
        ar.axvline(best, color="grey", ls="--", lw=1, label=f"best epoch ({best}: the saved weights)")
    ar.set_ylim(0, 1)
    ar.set_xlabel("epoch")
    ar.set_ylabel("validation precision / recall / F1")
    ar.set_title("Validation during training\n(PyTorch, composed twin frames, >= 10 returns, 3D IoU >= 0.3)", fontsize=10)
    ar.grid(alpha=0.3)
    lrs = [r.get("lr") for r in rows]
    if all(isinstance(x, (int, float)) for x in lrs):
        a2 = ar.twinx()
        a2.plot(ep, lrs, color="black", lw=0.8, alpha=0.5, label="learning rate (right axis)")
        a2.set_ylabel("learning rate")
        a2.set_ylim(0, max(lrs) * 1.1)
        h1, l1 = ar.get_legend_handles_labels()
        h2, l2 = a2.get_legend_handles_labels()
        ar.legend(h1 + h2, l1 + l2, fontsize=8, loc="upper left")
    else:
        ar.legend(fontsize=8, loc="upper left")
    fig.suptitle(a.title or f"Training curve: {a.epochs} (simulated data: digital twin)", fontsize=12)
    fig.savefig(a.out, dpi=a.dpi)
    plt.close(fig)
    print(a.out)


if __name__ == "__main__":
    main()
