# Sourced by ncu_kernels.sh and ncu_modes.sh (on the device machine, from the repository root,
# carrying .devdeps and build-evaluator/eval_data.tgz): sets OUT (made), bench (this tree's
# bench_detector_cuda, built with run_all.sh configure + ninja unless /tmp/cudabuild has it),
# las (a test LAS file of the carried dataset, unpacked into /tmp/ed) and ncu_bin; exits with a
# message naming $1 (the calling script) when the build fails or the machine has no ncu.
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
[ -n "$ncu_bin" ] || { echo "$1: no ncu on this machine"; exit 1; }
