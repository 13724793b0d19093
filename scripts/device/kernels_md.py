"""Per-kernel times of the detector's frame from Nsight Compute CSV logs (standard library only).

    python3 scripts/device/kernels_md.py OUT TAG...

Reads OUT/ncu_<TAG>.csv (ncu --metrics gpu__time_duration.sum --csv --print-units base over the
10 timed frames of bench_detector_cuda, the NVTX range "timed"; where /tmp/unfiltered_<TAG>
exists the log holds all kernels of 20 frames and the sizing pass instead) and prints, per tag,
a markdown table of the kernels summed by name per frame and the first frame's kernels in
launch order. Used by profile_detector.sh and ncu_modes.sh.
"""
import collections
import csv
import io
import os
import re
import sys


def kernel_rows(path):
    text = open(path).read()
    start = text.find('"ID"')
    if start < 0:
        return None
    return [r for r in csv.DictReader(io.StringIO(text[start:]))
            if r["Metric Name"] == "gpu__time_duration.sum"]


def short_name(r, width):
    return re.sub(r"\(.*", "", r["Kernel Name"]).strip()[:width]


def ns_of(r):
    return float(r["Metric Value"].replace(",", ""))


def main(out, tags):
    for p in tags:
        if not os.path.exists(f"{out}/ncu_{p}.csv"):
            continue
        frames = 20 if os.path.exists(f"/tmp/unfiltered_{p}") else 10
        if frames == 20:
            print(f"({p}: NVTX filter found nothing; all kernels of 20 frames + the sizing pass)")
        rows = kernel_rows(f"{out}/ncu_{p}.csv")
        if rows is None:
            print(f"## {p}: no ncu rows\n")
            continue
        total = collections.Counter()
        count = collections.Counter()
        grids = {}
        for r in rows:
            name = short_name(r, 160)
            total[name] += ns_of(r)
            count[name] += 1
            grids.setdefault(name, r["Grid Size"] + " x " + r["Block Size"])
        all_ns = sum(total.values())
        print(f"## {p}: {len(rows)} kernels in {frames} frames = {len(rows)/frames:.1f} per frame, "
              f"{all_ns/frames/1000:.1f} us of kernel time per frame\n")
        print("| kernel | per frame | us per frame | us each | share | a grid x block |\n"
              "|---|---:|---:|---:|---:|---|")
        for name, ns in total.most_common(40):
            print(f"| `{name}` | {count[name]/frames:.1f} | {ns/frames/1000:.2f} | "
                  f"{ns/count[name]/1000:.2f} | {100*ns/all_ns:.1f}% | {grids[name]} |")
        print()
        per = len(rows) // frames  # one frame's kernels in launch order (the frames repeat them)
        print(f"### {p}: the first frame's {per} kernels in order\n")
        print("| # | kernel | grid x block | us |\n|---:|---|---|---:|")
        for i, r in enumerate(rows[:per]):
            print(f"| {i} | `{short_name(r, 70)}` | {r['Grid Size']} x {r['Block Size']} | "
                  f"{ns_of(r) / 1000:.2f} |")
        print()


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit("usage: kernels_md.py OUT TAG...")
    main(sys.argv[1], sys.argv[2:])
