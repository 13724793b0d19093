"""Rewrite the config a weights file carries, tensors untouched: the operating point chosen on
the validation sequences (post.score_threshold) and the twinset path as the repository names it
(data.twinset), and the hard-negatives file's name (data.hard_negatives: a GPU call's run directory
holds it, so the exporter wrote that machine's path). How models/ppdrone_drone.safetensors is made from a GPU call's
model_best_fp16.safetensors (docs/training.md, "Shipping a model"):

    python3 -m ppdrone.retag model_best_fp16.safetensors models/ppdrone_drone.safetensors \
        --score-threshold 0.3 --twinset build-data/twinset60k \
        [--hard-negatives build-train/run/hard_negatives.json]

Interpreter: any python3 with numpy (the file is read and written by ppdrone.safetensors_io;
torch is not needed). Refuses a threshold outside (0, 1), a file without the exporter's config,
and leaves a file whose config still holds an absolute path (say --twinset) unwritten.
"""
import argparse
import json
import os
import sys

from ppdrone import safetensors_io
from ppdrone.config import Config


def absolute_paths(node, where="config"):
    """The entries of a JSON config whose string value is an absolute path (a machine's own)."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield from absolute_paths(v, f"{where}.{k}")
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from absolute_paths(v, f"{where}[{i}]")
    elif isinstance(node, str) and os.path.isabs(node):
        yield f"{where} = {node!r}"


def retag(src: str, dst: str, score_threshold=None, twinset=None, hard_negatives=None) -> dict:
    tensors, meta = safetensors_io.load_file(src)
    if "config" not in meta:
        raise ValueError(f"{src}: no 'config' in the metadata (not a ppdrone.export file)")
    cfg = Config.from_json(meta["config"])
    if score_threshold is not None:
        if not (0.0 < score_threshold < 1.0):
            raise ValueError(f"--score-threshold {score_threshold}: must lie in (0, 1)")
        cfg.post.score_threshold = float(score_threshold)
    if twinset is not None:
        cfg.data.twinset = twinset
    if hard_negatives is not None:
        # Only the name changes: an empty one would silently disown a share the run trained with.
        if not hard_negatives:
            raise ValueError("--hard-negatives: give the file's name as the repository names it, not ''")
        cfg.data.hard_negatives = hard_negatives
    cfg.validate()
    meta = dict(meta)
    meta["config"] = cfg.to_json()
    absolute = sorted(absolute_paths(json.loads(meta["config"])))
    if absolute:
        raise ValueError(f"{src}: the config still names absolute paths ({', '.join(absolute)}): "
                         f"give --twinset / --hard-negatives as the repository names them")
    tmp = dst + ".tmp"
    safetensors_io.save_file(tmp, tensors, meta)
    os.replace(tmp, dst)
    return {"out": dst, "tensors": len(tensors), "score_threshold": cfg.post.score_threshold,
            "twinset": cfg.data.twinset, "hard_negatives": cfg.data.hard_negatives}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Rewrite a weights file's config (operating point, twinset path).")
    ap.add_argument("src")
    ap.add_argument("dst")
    ap.add_argument("--score-threshold", type=float, default=None)
    ap.add_argument("--twinset", default=None, help="data.twinset as the repository names it, e.g. build-data/twinset60k")
    ap.add_argument("--hard-negatives", default=None,
                    help="data.hard_negatives as the repository names it, e.g. build-train/run/hard_negatives.json")
    a = ap.parse_args(argv)
    try:
        print(json.dumps(retag(a.src, a.dst, a.score_threshold, a.twinset, a.hard_negatives)))
    except (OSError, ValueError) as e:
        print(f"ppdrone.retag: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
