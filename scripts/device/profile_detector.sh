#!/usr/bin/env bash
# On the device machine (the `run` tool), from the repository root, carrying .devdeps and
# build-evaluator/eval_data.tgz (docs/status.md): where the detector's GPU frame time goes.
#
#   bash scripts/device/profile_detector.sh [WEIGHTS]
#   PROFILE_QUICK=1 bash scripts/device/profile_detector.sh   # steps 0 and 2 only (~3 min)
#
# 0. builds the benchmarks (run_all.sh build), test_cuda_ops, test_pillarizer_cuda and
#    test_network_cuda, and runs them (the network's "[cuda]" cases; tests.log); then, in this order (each step under a
#    timeout, so that a call cut short still brings back the first ones): 2, 3 (graph fp16),
#    1, 3 (graph fp32, eager fp16);
# 1. bench_conv_cuda's backbone cases (bench.log: the whole backbone + head, bounds vs capped,
#    sparse vs cuDNN) and its fp16 single-layer rows of the tiled kernels (32 or 64 input
#    channels per step), gather_gemm and automatic;
# 2. bench_detector_cuda on the 100 ms frames of a simulated test LAS file: sparse graph (split
#    and whole head), eager and dense graph in both precisions, with the graph's node count
#    (detector.log, after the GPU's name, driver and clocks);
# 3. Nsight Compute (ncu, --clock-control none: the clocks stay as they are) times every kernel
#    of the sparse network (graph fp16 and fp32, node by node; eager fp16) in the 10 timed frames (the NVTX range "timed": not the
#    warm-up, not the constructor's sizing pass; the file's first 10 frames), per precision;
#    kernels.md sums them per kernel name per frame, to set against the eager and graph
#    network times of step 2 (what is left is launch and dependency gaps).
# $OUT (8 files): build.log, tests.log, bench.log, detector.log, ncu_graph_fp16.csv,
# ncu_eager_fp16.csv, ncu_graph_fp32.csv, kernels.md.
set -uo pipefail
weights=${1:-models/ppdrone_drone.safetensors}
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
[ -f build-evaluator/eval_data.tgz ] || { echo "profile_detector.sh: carry build-evaluator/eval_data.tgz" >&2; exit 1; }
quick=${PROFILE_QUICK:-0}
build=/tmp/cudabuild
if [ "$quick" = 1 ]; then  # configure, then only the tests and the detector's benchmark
  OUT=/tmp/ra bash scripts/device/run_all.sh configure > /tmp/ra_build.txt 2>&1
  ninja -C $build -j16 test_network_cuda test_cuda_ops test_scan test_pillarizer_cuda bench_detector_cuda >> /tmp/ra/build.log 2>&1 \
    || echo "profile_detector.sh: the tests or the benchmark did not build"
else
  OUT=/tmp/ra bash scripts/device/run_all.sh build > /tmp/ra_build.txt 2>&1
  ninja -C $build -j16 test_network_cuda test_cuda_ops test_scan test_pillarizer_cuda >> /tmp/ra/build.log 2>&1 || echo "profile_detector.sh: the tests did not build"
fi
tail -3 /tmp/ra_build.txt
cp /tmp/ra/build.log "$OUT/" 2>/dev/null
[ -x $build/pointpillars_drone/detector/bench_detector_cuda ] || { echo "profile_detector.sh: build failed"; tail -30 /tmp/ra/build.log; exit 1; }
export LD_LIBRARY_PATH=$(pwd)/.devdeps/lib/x86_64-linux-gnu:${LD_LIBRARY_PATH:-}
# The CUDA tests first (they check what the timings below run): operators, then the network.
timeout 120 $build/tests_cuda/test_cuda_ops > /tmp/ops.log 2>&1
echo "test_cuda_ops rc=$?: $(grep -E 'All tests passed|test cases' /tmp/ops.log | tail -1)"
timeout 60 $build/tests_cuda/test_scan > /tmp/scan.log 2>&1
echo "test_scan rc=$?: $(grep -E 'All tests passed|test cases' /tmp/scan.log | tail -1)"
timeout 60 $build/test_pillarizer_cuda > /tmp/pil.log 2>&1
echo "test_pillarizer_cuda rc=$?: $(grep -E 'All tests passed|test cases' /tmp/pil.log | tail -1)"
timeout 240 $build/test_network_cuda "[cuda]" > /tmp/net.log 2>&1
echo "test_network_cuda rc=$?: $(grep -E 'All tests passed|test cases' /tmp/net.log | tail -1)"
cat /tmp/ops.log /tmp/scan.log /tmp/pil.log /tmp/net.log > "$OUT/tests.log"
grep -E "FAILED|failed" "$OUT/tests.log" | head -20
mkdir -p /tmp/ed && tar xzf build-evaluator/eval_data.tgz -C /tmp/ed
las=$(ls /tmp/ed/*/test/test_field_enter_late.las | head -1)
bench=$build/pointpillars_drone/detector/bench_detector_cuda
modes=(--mode "sparse graph/fp16" --mode "sparse graph, whole head/fp16" --mode "sparse graph, overlapped upsamples/fp16"
       --mode "sparse eager/fp16" --mode "sparse graph/fp32" --mode "sparse graph, overlapped upsamples/fp32"
       --mode "sparse graph, whole head/fp32" --mode "sparse eager/fp32" --mode "dense graph/fp16" --mode "dense graph/fp32")
{ cat /tmp/ra/env.txt; timeout 150 "$bench" --weights "$weights" --las "$las" "${modes[@]}"; } > "$OUT/detector.log" 2>&1
echo "bench_detector_cuda rc=$?"
grep -E "^bench_detector_cuda:|^\|" "$OUT/detector.log"
ncu_bin=$(command -v ncu || ls /opt/nvidia/nsight-compute/*/ncu /usr/local/cuda/bin/ncu 2>/dev/null | head -1)
[ -n "$ncu_bin" ] || echo "profile_detector.sh: no ncu on this machine"
# Graph modes with --graph-profiling node: each kernel node of the replayed graph is timed, at
# the grid sizes the capped capacities give it (what the frame really runs).
profile() {  # TAG MODE
  local tag=$1 mode=$2 gp=()
  [ -n "$ncu_bin" ] || return
  case $tag in graph_*) gp=(--graph-profiling node) ;; esac
  timeout 100 "$ncu_bin" --clock-control none "${gp[@]}" --nvtx --nvtx-include "timed/" \
    --metrics gpu__time_duration.sum --csv --print-units base --log-file "$OUT/ncu_$tag.csv" \
    "$bench" --weights "$weights" --las "$las" --scenes 10 --frames 10 --mode "$mode" > /tmp/ncu_$tag.txt 2>&1
  echo "ncu $tag rc=$? ($(grep -c gpu__time_duration "$OUT/ncu_$tag.csv") kernels)"
  tail -3 /tmp/ncu_$tag.txt
  if [ "$(grep -c gpu__time_duration "$OUT/ncu_$tag.csv")" = 0 ]; then  # the NVTX filter found nothing
    timeout 100 "$ncu_bin" --clock-control none "${gp[@]}" --metrics gpu__time_duration.sum --csv \
      --print-units base --log-file "$OUT/ncu_$tag.csv" "$bench" --weights "$weights" --las "$las" --scenes 10 \
      --frames 10 --mode "$mode" > /tmp/ncu_$tag.txt 2>&1
    echo "ncu $tag without the NVTX filter rc=$? ($(grep -c gpu__time_duration "$OUT/ncu_$tag.csv") kernels)"
    touch /tmp/unfiltered_$tag
  fi
  python3 scripts/device/kernels_md.py "$OUT" graph_fp16 eager_fp16 graph_fp32 > "$OUT/kernels.md"
}
[ "$quick" = 1 ] && exit 0
profile graph_fp16 "sparse graph/fp16"
cat "$OUT/kernels.md"
timeout 150 $build/bench_cuda/bench_conv_cuda \
  --benchmark_filter='backbone|fp16/tiled/|fp16/tiled-k32|fp16/tiled-2stage|fp16/gather_gemm|fp16/automatic' > "$OUT/bench.log" 2>&1
echo "bench_conv_cuda rc=$?"
grep -E "^device|^measured|sparse backbone" "$OUT/bench.log" | head -20
sed -n '/^| case/,$p' "$OUT/bench.log" | head -80
profile graph_fp32 "sparse graph/fp32"
profile eager_fp16 "sparse eager/fp16"
sed -n '/^## graph_fp32/,$p' "$OUT/kernels.md" | head -30
