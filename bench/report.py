#!/usr/bin/env python3
"""Turns bench_conv_cpu's JSON output into the Markdown tables of docs/benchmarks.md.

Interpreter: any python3 (standard library only).
Usage: bench_conv_cpu --benchmark_repetitions=3 --benchmark_report_aggregates_only=true \
           --benchmark_out=cpu.json --benchmark_out_format=json
       python3 bench/report.py cpu.json
Every ratio is taken from one run of the binary: sparse and dense on the same data and weights.
"""
import json
import re
import sys


def load(path):
    with open(path) as f:
        data = json.load(f)
    rows = {}
    for b in data["benchmarks"]:
        # With --benchmark_repetitions the median is used; single runs are taken as they are.
        if b.get("run_type") == "aggregate" and b.get("aggregate_name") != "median":
            continue
        m = re.match(r"BM_(\w+)/layout:(\d)(?:/channels:(\d+))?", b["name"])
        if not m:
            continue
        kind, layout, channels = m.group(1), int(m.group(2)), int(m.group(3) or 0)
        unit = {"ms": 1.0, "us": 1e-3, "ns": 1e-6, "s": 1e3}[b["time_unit"]]
        rows[(kind, layout, channels)] = dict(ms=b["real_time"] * unit, **{k: v for k, v in b.items() if k in ("GFLOP/s", "sites", "out_sites", "concat_sites")})
    return data["context"], rows


def main(path):
    context, rows = load(path)
    layouts = {0: "uniform", 1: "LiDAR-like"}
    print(f"Machine: {context.get('num_cpus')} CPUs at {context.get('mhz_per_cpu')} MHz, "
          f"caches {', '.join(str(c['size'] // 1024) + ' KiB L' + str(c['level']) for c in context.get('caches', []))}; "
          f"run {context.get('date')}.\n")
    print("| sites | channels | submanifold ms | sparse ms | dense im2col ms | dense / submanifold | dense / sparse | GEMM part GFLOP/s | Eigen GEMM GFLOP/s | GEMM part / Eigen |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for layout in (0, 1):
        for c in (16, 32, 64, 128, 256):
            try:
                sm, sp, de = (rows[(k, layout, c)] for k in ("Submanifold", "Sparse", "DenseIm2col"))
                gc, ge = rows[("GemmScatterChunks", layout, c)], rows[("GemmEigen", layout, c)]
            except KeyError:
                continue
            print(f"| {layouts[layout]} | {c} | {sm['ms']:.3f} | {sp['ms']:.3f} | {de['ms']:.1f} | "
                  f"{de['ms'] / sm['ms']:.1f}x | {de['ms'] / sp['ms']:.1f}x | {gc['GFLOP/s']:.0f} | "
                  f"{ge['GFLOP/s']:.0f} | {gc['GFLOP/s'] / ge['GFLOP/s']:.2f} |")
    print()
    print("| sites | backbone sparse ms | backbone dense ms | dense / sparse | concat sites (of 63,504) | head sparse ms | head dense ms | dense / sparse |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for layout in (0, 1):
        try:
            bs, bd = rows[("BackboneSparse", layout, 0)], rows[("BackboneDense", layout, 0)]
            hs, hd = rows[("HeadSparse", layout, 0)], rows[("HeadDense", layout, 0)]
        except KeyError:
            continue
        print(f"| {layouts[layout]} | {bs['ms']:.1f} | {bd['ms']:.1f} | {bd['ms'] / bs['ms']:.2f}x | "
              f"{int(bs.get('concat_sites', 0)):,} | {hs['ms']:.1f} | {hd['ms']:.1f} | {hd['ms'] / hs['ms']:.2f}x |")


if __name__ == "__main__":
    main(sys.argv[1])
