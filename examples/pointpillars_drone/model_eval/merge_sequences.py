#!/usr/bin/env python3
"""Merges per-sequence labels and detections into one pair that drone-eval scores at once.

Interpreter: the python3 first on PATH (standard library only).

drone-eval matches detections to labels by frame number alone (docs/evaluation.md), and every
twin sequence numbers its frames from 0, so the frames of sequence k are shifted by the frames
of the sequences before it. Times are kept: drone-eval compares a detection's time with its
frame's, and both come from the same sequence.

    merge_sequences.py --out-labels L.jsonl --out-detections D.jsonl --out-index I.json \
        NAME=LABELS.jsonl,DETECTIONS.jsonl ...

I.json lists, per sequence, its name, frame offset and frame count (make_report.py and
plot_frames.py map merged frames back through it). Every error names the file and line.
"""
import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import jsonl  # noqa: E402


def fail(msg):
    sys.exit(f"merge_sequences: {msg}")


def read_jsonl(path, what):
    return jsonl.read_jsonl(path, fail, what, check=lambda r: None if isinstance(r, dict) and isinstance(
        r.get("frame"), int) else 'not an object with an integer "frame"')


def main(argv=None):
    ap = argparse.ArgumentParser(description="Merge per-sequence labels and detections for drone-eval.")
    ap.add_argument("--out-labels", required=True)
    ap.add_argument("--out-detections", required=True)
    ap.add_argument("--out-index", required=True)
    ap.add_argument("sequences", nargs="+", help="NAME=LABELS.jsonl,DETECTIONS.jsonl")
    a = ap.parse_args(argv)
    offset = 0
    index = []
    with open(a.out_labels, "w", encoding="utf-8") as lo, open(a.out_detections, "w", encoding="utf-8") as do:
        for spec in a.sequences:
            name, sep, files = spec.partition("=")
            lab, sep2, det = files.partition(",")
            if not sep or not sep2 or not name or not lab or not det:
                fail(f"{spec!r}: expected NAME=LABELS.jsonl,DETECTIONS.jsonl")
            labels = read_jsonl(lab, "labels")
            if not labels:
                fail(f"{lab}: no frames")
            frames = [r["frame"] for r in labels]
            if len(set(frames)) != len(frames) or min(frames) < 0:
                fail(f"{lab}: frame numbers must be unique and >= 0")
            count = max(frames) + 1
            dets = read_jsonl(det, "detections")
            for r in labels:
                r["frame"] += offset
                lo.write(json.dumps(r, separators=(",", ":")) + "\n")
            for n, r in enumerate(dets, 1):
                if r["frame"] >= count:
                    # A window after the last labelled frame (the detector's windows start a few
                    # microseconds after the twin's frames): kept, so drone-eval reports it as
                    # a detection of an unlabelled frame instead of losing it silently.
                    r["unlabelled_in_sequence"] = True
                r["frame"] += offset if r["frame"] < count else offset + 10**6
                do.write(json.dumps(r, separators=(",", ":")) + "\n")
            index.append({"name": name, "labels": lab, "detections": det, "frame_offset": offset,
                          "frames": count, "detection_count": len(dets)})
            offset += count
    with open(a.out_index, "w", encoding="utf-8") as f:
        json.dump({"sequences": index, "frames": offset}, f, indent=1)
        f.write("\n")


if __name__ == "__main__":
    main()
