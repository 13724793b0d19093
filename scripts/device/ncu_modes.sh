#!/usr/bin/env bash
# On the device machine (the `run` tool), carrying .devdeps and build-evaluator/eval_data.tgz:
# every kernel of the detector's frame timed by Nsight Compute in several modes of
# bench_detector_cuda, one after the other on one card, so that an option is seen kernel by
# kernel against its own "off" (e.g. 'sparse graph/fp16' against 'sparse graph, marked site
# passes/fp16'). Graph modes are profiled node by node (--graph-profiling node: the grid sizes
# the capped capacities give), clocks as they are (--clock-control none), the 10 timed frames.
#
#   bash scripts/device/ncu_modes.sh "MODE/PREC" "MODE/PREC"...
#
# NCU_CACHE=none: caches kept warm between the kernels as in the graph (ncu's default, all,
# flushes them before each kernel, so latency-bound kernels read longer than they run there).
# Builds bench_detector_cuda (run_all.sh configure, then ninja) unless /tmp/cudabuild has it.
# $OUT: ncu_mode<i>.csv per mode and kernels.md (kernels_md.py's tables, mode i under the
# heading "mode<i>"; the mode names are printed first).
set -uo pipefail
[ $# -ge 1 ] || { echo "usage: ncu_modes.sh MODE/PREC..." >&2; exit 2; }
source scripts/device/ncu_setup.sh ncu_modes.sh
tags=()
i=0
: > /tmp/ncu_modes_names.md
for mode in "$@"; do
  tag=mode$i
  tags+=("$tag")
  echo "- $tag: \`$mode\`" >> /tmp/ncu_modes_names.md
  gp=()
  case $mode in *graph*) gp=(--graph-profiling node) ;; esac
  rm -f /tmp/unfiltered_$tag
  timeout 120 "$ncu_bin" --clock-control none --cache-control "${NCU_CACHE:-all}" "${gp[@]}" --nvtx --nvtx-include "timed/" \
    --metrics gpu__time_duration.sum --csv --print-units base --log-file "$OUT/ncu_$tag.csv" \
    "$bench" --weights models/ppdrone_drone.safetensors --las "$las" --scenes 10 --frames 10 --mode "$mode" \
    > /tmp/ncu_$tag.txt 2>&1
  echo "ncu $tag ($mode) rc=$? ($(grep -c gpu__time_duration "$OUT/ncu_$tag.csv") kernels)"
  i=$((i + 1))
done
{ cat /tmp/ncu_modes_names.md; echo; python3 scripts/device/kernels_md.py "$OUT" "${tags[@]}"; } > "$OUT/kernels.md"
cat "$OUT/kernels.md"
