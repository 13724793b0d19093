#!/usr/bin/env bash
# Run on the device machine (the `run` tool), from the repository root, with .devdeps carried:
#   bash scripts/device/run_all.sh [tests|bench|all|network|build|configure] [benchmark filter]
# Builds the CUDA tests and benchmarks (scripts/device/superbuild, sm_90), runs the tests, then
# the benchmarks; logs go to $OUT (or /tmp/out), a short summary is printed last. `network`:
# only the detector's CUDA network (test_network_cuda, bench_detector_cuda). `build`: only builds
# the two benchmarks (for scripts that run them their own way); `configure`: only configures.
# .devdeps (Eigen, Catch2, Google Benchmark, nlohmann-json) is made here: bash scripts/device/devdeps.sh
# $OUT holds at most 8 files (what the device tool brings back): env.txt, build.log (configure
# and build), tests.log (test_cuda_ops and test_scan, their whole output), tests_pillarizer.log,
# bench.json, bench.log, network.log (the network test and the detector benchmark),
# bench_detector_cuda.json. Each test binary runs under `timeout` and its exit status is printed
# (124: timed out) and in the summary.
set -uo pipefail
what=${1:-all}
filter=${2:-.}
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
root=$(pwd)
deps=$root/.devdeps
export LD_LIBRARY_PATH=$deps/lib/x86_64-linux-gnu:${LD_LIBRARY_PATH:-}
{
  nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.sm,clocks.max.sm --format=csv
  nvcc --version | tail -2
  cmake --version | head -1
} > "$OUT/env.txt" 2>&1
cat "$OUT/env.txt"
# cuDNN for the benchmark's dense rows: the toolkit's, else PyTorch's wheel.
if [ -z "${CUDNN_ROOT:-}" ]; then
  h=$(ls /usr/local/cuda/include/cudnn.h /usr/include/cudnn.h 2>/dev/null | head -1)
  if [ -z "$h" ]; then
    h=$(python3 -c "import nvidia.cudnn, os; print(os.path.join(list(nvidia.cudnn.__path__)[0], 'include', 'cudnn.h'))" 2>/dev/null)
    [ -f "$h" ] || h=""
  fi
  if [ -n "$h" ]; then
    export CUDNN_ROOT=$(dirname "$(dirname "$h")")
    # The wheel ships libcudnn.so.9 only: give the linker its unversioned name.
    if [ ! -e "$CUDNN_ROOT/lib/libcudnn.so" ] && [ -e "$CUDNN_ROOT/lib/libcudnn.so.9" ]; then
      mkdir -p /tmp/cudnnlib && ln -sf "$CUDNN_ROOT/lib/libcudnn.so.9" /tmp/cudnnlib/libcudnn.so
      export CUDNN_ROOT=/tmp/cudnnroot && mkdir -p $CUDNN_ROOT && ln -sfn "$(dirname "$h")" $CUDNN_ROOT/include && ln -sfn /tmp/cudnnlib $CUDNN_ROOT/lib
    fi
    export LD_LIBRARY_PATH=$(dirname "$(readlink -f "$(dirname "$h")")")/lib:$LD_LIBRARY_PATH
  fi
fi
echo "CUDNN_ROOT=${CUDNN_ROOT:-none}"
build=/tmp/cudabuild
t0=$(date +%s)
[ -f "$deps/include/nlohmann/json.hpp" ] || echo "run_all.sh: $deps has no nlohmann-json (run scripts/device/devdeps.sh before carrying it); the configure step will fail"
cmake -S scripts/device/superbuild -B $build -G Ninja -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_CUDA_ARCHITECTURES=90 -DCMAKE_PREFIX_PATH="$deps" > "$OUT/build.log" 2>&1 \
  || { tail -30 "$OUT/build.log"; exit 1; }
grep -i cudnn "$OUT/build.log"
case "$what" in
  tests) targets="test_cuda_ops test_scan test_pillarizer_cuda test_network_cuda" ;;
  bench) targets="bench_conv_cuda bench_detector_cuda" ;;
  network) targets="test_network_cuda bench_detector_cuda" ;;
  build) targets="bench_conv_cuda bench_detector_cuda" ;;
  configure) echo "configured $build"; exit 0 ;;
  *) targets="test_cuda_ops test_scan test_pillarizer_cuda test_network_cuda bench_conv_cuda bench_detector_cuda" ;;
esac
ninja -C $build -j 16 $targets >> "$OUT/build.log" 2>&1 || { grep -B2 -A10 error "$OUT/build.log" | head -60; exit 1; }
echo "build: $(( $(date +%s) - t0 )) s"
summary=""
# run_test LABEL LOG LIMIT BINARY [ARGS]: a test binary under `timeout` (a kernel that waits on
# other blocks, as scan.cuh's look-back does, hangs when it is wrong: the limit keeps one hang
# from eating the whole device call and its logs). Its whole output is appended to LOG (a
# failure's report can be long, and the seed and device lines come first), its exit status
# (124: timed out) is printed and joins the summary. The output stays in /tmp/t_LABEL.log for
# the caller to show.
run_test() {
  local label=$1 log=$2 limit=$3 rc
  shift 3
  timeout -k 10 "$limit" "$@" > "/tmp/t_$label.log" 2>&1
  rc=$?
  { echo "## $label: $* (rc=$rc)"; cat "/tmp/t_$label.log"; } >> "$log"
  if [ "$rc" = 124 ] || [ "$rc" = 137 ]; then
    echo "$label rc=$rc: timed out after $limit s" | tee -a "$log"
  else
    echo "$label rc=$rc"
  fi
  summary="${summary:+$summary; }$label rc=$rc: $(grep -E 'All tests passed|test cases' "/tmp/t_$label.log" | tail -1)"
}
if [ "$what" = tests ] || [ "$what" = all ]; then
  : > "$OUT/tests.log"
  : > "$OUT/tests_pillarizer.log"
  run_test test_cuda_ops "$OUT/tests.log" 150 $build/tests_cuda/test_cuda_ops
  tail -40 /tmp/t_test_cuda_ops.log
  run_test test_scan "$OUT/tests.log" 60 $build/tests_cuda/test_scan
  tail -20 /tmp/t_test_scan.log
  run_test test_pillarizer_cuda "$OUT/tests_pillarizer.log" 60 $build/test_pillarizer_cuda
  tail -20 /tmp/t_test_pillarizer_cuda.log
fi
if [ "$what" != bench ] && [ "$what" != build ]; then
  # The CUDA network against the CPU one; the PyTorch parity fixture too when this machine's
  # torch can write it (ppdrone, examples/pointpillars_drone/train).
  parity=/tmp/parity_fixture
  if (cd examples/pointpillars_drone/train && PYTHONDONTWRITEBYTECODE=1 python3 -m ppdrone.parity_dump \
        --out $parity --tiny --frames 3 --seed 7) > /tmp/parity_dump.log 2>&1; then
    export NETWORK_PARITY_DIR=$parity
  else
    echo "parity fixture not written (python3 -m ppdrone.parity_dump failed): $(tail -1 /tmp/parity_dump.log)"
  fi
  : > "$OUT/network.log"
  run_test test_network_cuda "$OUT/network.log" 240 $build/test_network_cuda "[cuda]"
  grep -E "^(fp32|fp16|detections|parity|device|CUDA)|passed|failed|FAILED" /tmp/t_test_network_cuda.log | tail -60
fi
if [ "$what" = bench ] || [ "$what" = all ] || [ "$what" = network ]; then
  $build/pointpillars_drone/detector/bench_detector_cuda --json "$OUT/bench_detector_cuda.json" \
    > /tmp/bench_detector_cuda.log 2>&1
  rc=$?
  echo "bench_detector_cuda rc=$rc"
  if [ $rc = 0 ]; then
    sed -n '/^bench_detector_cuda:/,$p' /tmp/bench_detector_cuda.log | tee -a "$OUT/network.log"
  else
    tail -20 /tmp/bench_detector_cuda.log | tee -a "$OUT/network.log"
  fi
  summary="$summary; bench_detector_cuda rc=$rc"
fi
if [ "$what" = bench ] || [ "$what" = all ]; then
  $build/bench_cuda/bench_conv_cuda --benchmark_filter="$filter" \
    --benchmark_out="$OUT/bench.json" --benchmark_out_format=json > "$OUT/bench.log" 2>&1
  echo "bench rc=$?"
  grep -E "^device|^measured|^cuDNN|sparse backbone|per-layer" "$OUT/bench.log"
  sed -n '/^| case/,$p' "$OUT/bench.log"
fi
echo "$summary"
