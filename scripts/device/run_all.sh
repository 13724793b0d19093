#!/usr/bin/env bash
# Run on the device machine (the `run` tool), from the repository root, with .devdeps carried:
#   bash scripts/device/run_all.sh [tests|bench|all] [benchmark filter]
# Builds the CUDA tests and benchmark (scripts/device/superbuild, sm_90), runs the tests, then
# the benchmark; logs go to $OUT (or /tmp/out), a short summary is printed last.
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
cmake -S scripts/device/superbuild -B $build -G Ninja -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_CUDA_ARCHITECTURES=90 -DCMAKE_PREFIX_PATH="$deps" > "$OUT/configure.log" 2>&1 \
  || { tail -30 "$OUT/configure.log"; exit 1; }
grep -i cudnn "$OUT/configure.log"
targets="test_cuda_ops test_pillarizer_cuda"
[ "$what" != tests ] && targets="$targets bench_conv_cuda"
ninja -C $build -j 16 $targets > "$OUT/build.log" 2>&1 || { grep -B2 -A10 error "$OUT/build.log" | head -60; exit 1; }
echo "build: $(( $(date +%s) - t0 )) s"
summary=""
if [ "$what" != bench ]; then
  $build/tests_cuda/test_cuda_ops 2>&1 | tee "$OUT/tests.log" | tail -40
  summary="tests: $(grep -E 'All tests passed|test cases' "$OUT/tests.log" | tail -1)"
  $build/test_pillarizer_cuda 2>&1 | tee "$OUT/tests_pillarizer.log" | tail -20
  summary="$summary; pillarizer: $(grep -E 'All tests passed|test cases' "$OUT/tests_pillarizer.log" | tail -1)"
fi
if [ "$what" != tests ]; then
  $build/bench_cuda/bench_conv_cuda --benchmark_filter="$filter" \
    --benchmark_out="$OUT/bench.json" --benchmark_out_format=json > "$OUT/bench.log" 2>&1
  echo "bench rc=$?"
  grep -E "^device|^measured|^cuDNN|sparse backbone|per-layer" "$OUT/bench.log"
  sed -n '/^| case/,$p' "$OUT/bench.log"
fi
echo "$summary"
