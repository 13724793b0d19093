#!/usr/bin/env bash
# On the device machine (the `run` tool), carrying .devdeps and build-evaluator/eval_data.tgz:
# why a kernel of the detector's GPU frame takes the time it does. Nsight Compute's full set of
# sections for the first instance of each named kernel in the timed frames of the sparse graph
# (node by node), summarised per kernel: duration, throughputs, occupancy, registers, shared
# memory, bytes moved and the warp stall reasons that dominate.
#
#   bash scripts/device/ncu_kernels.sh [MODE] REGEX...     # MODE default 'sparse graph/fp16'
#   e.g. bash scripts/device/ncu_kernels.sh 'sparse graph/fp16' tiled_conv_f16 pfn_kernel
#
# Builds bench_detector_cuda (run_all.sh configure, then ninja) unless /tmp/cudabuild has it.
# $OUT: ncu_<i>.csv (raw metrics of kernel i) and ncu_kernels.md (the summary, also printed).
set -uo pipefail
mode="sparse graph/fp16"
case "${1:-}" in */fp16|*/fp32) mode=$1; shift ;; esac
[ $# -gt 0 ] || { echo "ncu_kernels.sh: name at least one kernel regex" >&2; exit 2; }
source scripts/device/ncu_setup.sh ncu_kernels.sh
gp=()
case $mode in *graph*) gp=(--graph-profiling node) ;; esac
i=0
for re in "$@"; do
  i=$((i + 1))
  timeout 150 "$ncu_bin" --clock-control none "${gp[@]}" --nvtx --nvtx-include "timed/" -k "regex:$re" -c 1 \
    --set full --csv --page raw --print-units base --log-file "$OUT/ncu_$i.csv" \
    "$bench" --weights models/ppdrone_drone.safetensors --las "$las" --scenes 10 --frames 10 --mode "$mode" > /tmp/ncu_k$i.txt 2>&1
  echo "ncu $re rc=$?"
done
python3 - "$OUT" "$@" <<'EOF' | tee "$OUT/ncu_kernels.md"
import csv, io, sys, re
out, regexes = sys.argv[1], sys.argv[2:]
keys = [
  ("gpu__time_duration.sum", "duration ns"),
  ("sm__throughput.avg.pct_of_peak_sustained_elapsed", "SM throughput %"),
  ("gpu__compute_memory_throughput.avg.pct_of_peak_sustained_elapsed", "memory throughput %"),
  ("sm__warps_active.avg.pct_of_peak_sustained_active", "achieved occupancy %"),
  ("sm__maximum_warps_per_active_cycle_pct", "theoretical occupancy %"),
  ("launch__registers_per_thread", "registers / thread"),
  ("launch__shared_mem_per_block_static", "static smem / block"),
  ("launch__shared_mem_per_block_dynamic", "dynamic smem / block"),
  ("launch__waves_per_multiprocessor", "waves / SM"),
  ("smsp__cycles_active.avg", "SMSP active cycles"),
  ("sm__cycles_elapsed.avg.per_second", "SM clock Hz"),
  ("smsp__inst_executed.sum", "instructions"),
  ("dram__bytes.sum", "DRAM bytes"),
  ("lts__t_bytes.sum", "L2 bytes"),
  ("smsp__average_warp_latency_per_inst_issued.ratio", "warp cycles / issued inst"),
]
for i, rx in enumerate(regexes, 1):
    try:
        text = open(f"{out}/ncu_{i}.csv").read()
    except OSError:
        print(f"## {rx}: no ncu output\n"); continue
    start = text.find('"ID"')
    if start < 0:
        print(f"## {rx}: no kernel profiled\n"); continue
    rows = list(csv.reader(io.StringIO(text[start:])))
    head, vals = rows[0], rows[2] if len(rows) > 2 else rows[-1]  # row 1: units
    m = dict(zip(head, vals))
    print(f"## {rx}: `{m.get('Kernel Name', '?')[:100]}` grid {m.get('Grid Size')} block {m.get('Block Size')}\n")
    print("| metric | value |\n|---|---:|")
    for k, name in keys:
        if k in m: print(f"| {name} (`{k}`) | {m[k]} |")
    stalls = []
    for k, v in m.items():
        s = re.match(r"smsp__average_warps_issue_stalled_(\w+)_per_issue_active\.ratio$", k)
        if s:
            try: stalls.append((float(v.replace(",", "")), s.group(1)))
            except ValueError: pass
    stalls.sort(reverse=True)
    if stalls:
        print("\nwarp stalls per issued instruction (top 8): " +
              ", ".join(f"{n} {v:.2f}" for v, n in stalls[:8]))
    print()
EOF
