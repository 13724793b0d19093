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
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
build=/tmp/cudabuild
bench=$build/pointpillars_drone/detector/bench_detector_cuda
export LD_LIBRARY_PATH=$(pwd)/.devdeps/lib/x86_64-linux-gnu:${LD_LIBRARY_PATH:-}
if [ ! -x "$bench" ]; then
  OUT=/tmp/ra bash scripts/device/run_all.sh configure > /tmp/ra_cfg.txt 2>&1
  ninja -C $build -j16 bench_detector_cuda > /tmp/ncu_build.log 2>&1 || { tail -20 /tmp/ncu_build.log; exit 1; }
fi
mkdir -p /tmp/ed && [ -n "$(ls /tmp/ed 2>/dev/null)" ] || tar xzf build-evaluator/eval_data.tgz -C /tmp/ed
las=$(ls /tmp/ed/*/test/test_field_enter_late.las | head -1)
ncu_bin=$(command -v ncu || ls /opt/nvidia/nsight-compute/*/ncu /usr/local/cuda/bin/ncu 2>/dev/null | head -1)
[ -n "$ncu_bin" ] || { echo "ncu_modes.sh: no ncu on this machine"; exit 1; }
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
