#!/usr/bin/env bash
# On the device machine (the `run` tool), from the repository root, carrying .devdeps,
# build-evaluator/eval_data.tgz and .baseline (compare_detector.sh's header): a kernel change
# checked and measured in one call, the steps ordered so that a call cut short still brings
# back the first ones:
#
#   bash scripts/device/verify_tree.sh ["BENCH FILTER"]
#
# 1. configures /tmp/cudabuild and builds this tree's tests and benchmarks while the baseline's
#    bench_detector_cuda builds beside it (/tmp/basebuild);
# 2. the CUDA tests: test_cuda_ops, test_scan (when built), test_pillarizer_cuda and
#    test_network_cuda "[cuda]" (tests.log; the summary lines printed);
# 3. compare_detector.sh: the detector's frame time, this tree against the baseline, three
#    rounds (compare.log);
# 4. bench_conv_cuda rows matching the filter (default: the fp16 tiled and gather_gemm rows at
#    64-256 channels, the capped backbone and cuDNN's, and the lt/ rows: cuBLASLt's offers for
#    gather_gemm's GEMM shapes, each timed; bench.log, their summary lines printed).
# VERIFY_QUICK=1: steps 1 and 2 only (no baseline, no benchmarks), for a short budget.
# VERIFY_SANITIZE=1: after step 2, compute-sanitizer's racecheck and synccheck on test_scan and
#   memcheck on test_cuda_ops' randomized half case (sanitize.log; 150 s each at most).
# VERIFY_JOBS (default 12) / VERIFY_BASELINE_JOBS (default 8): build jobs of the two builds.
# $OUT: build.log, tests.log, compare.log, bench.log (and sanitize.log).
set -uo pipefail
filter=${1:-'(submanifold|sparse)/fp16/(tiled|tiled-1group|tiled-2group|gather_gemm|automatic)/(64|128|256)/|graph-capped|backbone/cudnn/fp(16|32)/graph|lt/'}
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
root=$(pwd)
[ -d .baseline ] || [ "${VERIFY_QUICK:-0}" = 1 ] || { echo "verify_tree.sh: carry .baseline (see compare_detector.sh)" >&2; exit 1; }
[ -f build-evaluator/eval_data.tgz ] || { echo "verify_tree.sh: carry build-evaluator/eval_data.tgz" >&2; exit 1; }
export LD_LIBRARY_PATH=$root/.devdeps/lib/x86_64-linux-gnu:${LD_LIBRARY_PATH:-}
build=/tmp/cudabuild
t0=$(date +%s)
quick=${VERIFY_QUICK:-0}
basepid=
if [ "$quick" != 1 ]; then  # the baseline builds beside this tree (compare_detector.sh's own build)
  BASELINE_JOBS=${VERIFY_BASELINE_JOBS:-8} bash scripts/device/compare_detector.sh --baseline-only > /tmp/base_ahead.log 2>&1 &
  basepid=$!
fi
OUT=/tmp/ra bash scripts/device/run_all.sh configure > /tmp/ra_cfg.txt 2>&1 || { tail -20 /tmp/ra/build.log; exit 1; }
targets="test_cuda_ops test_pillarizer_cuda test_network_cuda"
[ "$quick" = 1 ] || targets="$targets bench_detector_cuda bench_conv_cuda"
ninja -C $build -t targets all 2>/dev/null | grep -q '^test_scan:' && targets="$targets test_scan"
ninja -C $build -j"${VERIFY_JOBS:-12}" $targets > "$OUT/build.log" 2>&1 || { echo "build failed"; grep -B2 -A12 error "$OUT/build.log" | head -60; }
[ -z "$basepid" ] || wait $basepid || echo "the baseline did not build: $(tail -5 /tmp/base_ahead.log)"
echo "build: $(( $(date +%s) - t0 )) s"
: > "$OUT/tests.log"
run_test() {  # NAME TIMEOUT BINARY [ARGS]
  local name=$1 limit=$2; shift 2
  [ -x "$1" ] || { echo "$name: not built"; return; }
  timeout "$limit" "$@" > /tmp/t_$name.log 2>&1
  echo "$name rc=$?: $(grep -E 'All tests passed|test cases' /tmp/t_$name.log | tail -1)"
  { echo "## $name"; cat /tmp/t_$name.log; } >> "$OUT/tests.log"
}
run_test test_cuda_ops 150 $build/tests_cuda/test_cuda_ops
run_test test_scan 60 $build/tests_cuda/test_scan
run_test test_pillarizer_cuda 60 $build/test_pillarizer_cuda
run_test test_network_cuda 240 $build/test_network_cuda "[cuda]"
grep -E "FAILED|failed" "$OUT/tests.log" | head -20
if [ "${VERIFY_SANITIZE:-0}" = 1 ]; then  # races a test may pass by luck (a cp.async wait, a look-back)
  cs=$(command -v compute-sanitizer || echo /usr/local/cuda/bin/compute-sanitizer)
  if [ -x "$cs" ]; then
    : > "$OUT/sanitize.log"
    for tool in racecheck synccheck; do
      timeout 150 "$cs" --tool $tool --error-exitcode 99 $build/tests_cuda/test_scan >> "$OUT/sanitize.log" 2>&1
      echo "compute-sanitizer $tool test_scan rc=$?"
    done
    timeout 150 "$cs" --tool memcheck --error-exitcode 99 $build/tests_cuda/test_cuda_ops \
      "cuda operators match the CPU backend on random configurations (half)" >> "$OUT/sanitize.log" 2>&1
    echo "compute-sanitizer memcheck test_cuda_ops half rc=$?"
  else
    echo "VERIFY_SANITIZE: no compute-sanitizer on this machine"
  fi
fi
[ "$quick" = 1 ] && { echo "verify_tree.sh (quick): $(( $(date +%s) - t0 )) s"; exit 0; }
bash scripts/device/compare_detector.sh | tail -6
timeout 150 $build/bench_cuda/bench_conv_cuda --benchmark_filter="$filter" > "$OUT/bench.log" 2>&1
echo "bench_conv_cuda rc=$?"
grep -E "^device|^measured|sparse backbone|^lt offers" "$OUT/bench.log" | head -20
sed -n '/^| case/,$p' "$OUT/bench.log" | head -70
echo "verify_tree.sh: $(( $(date +%s) - t0 )) s"
