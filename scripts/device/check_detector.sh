#!/usr/bin/env bash
# On the device machine (the `run` tool), from the repository root, carrying .devdeps and
# build-evaluator/eval_data.tgz (docs/status.md): the CUDA tests, the detector's frame time on the
# 100 ms frames of a simulated test LAS file and on the synthetic frames (bundled weights), and
# the fp32 / fp16 evaluation on the test dataset, and, when build-evaluator/bench_frames.tgz is
# carried too (prepare_verify.sh makes it), the frame time on bench_urban_pitched's frames
# (~22,600 returns each: a full Avia frame's point count), in one call (about 250 s of wall time on an
# H100 in session 4, when this was one command line):
#
#   bash scripts/device/check_detector.sh [WEIGHTS]
#
# $OUT gets 8 files (the device tool's limit): tests.log, network.log, build.log (run_all.sh's),
# bench.log (both bench_detector_cuda runs), and device_eval.sh's report.md, summary.json,
# eval.log, runs.tgz.
set -uo pipefail
weights=${1:-models/ppdrone_drone.safetensors}
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
[ -f build-evaluator/eval_data.tgz ] || { echo "check_detector.sh: carry build-evaluator/eval_data.tgz" >&2; exit 1; }
OUT=/tmp/ra bash scripts/device/run_all.sh tests > /tmp/ra_tests.txt 2>&1
tail -4 /tmp/ra_tests.txt
cp /tmp/ra/tests.log /tmp/ra/network.log /tmp/ra/build.log "$OUT/" 2>/dev/null
ninja -C /tmp/cudabuild -j16 bench_detector_cuda drone_detect drone_eval > /tmp/check_build.log 2>&1 \
  || { tail -20 /tmp/check_build.log; exit 1; }
mkdir -p /tmp/ed && tar xzf build-evaluator/eval_data.tgz -C /tmp/ed
bench=/tmp/cudabuild/pointpillars_drone/detector/bench_detector_cuda
las=$(ls /tmp/ed/*/test/test_field_enter_late.las | head -1)
{
  "$bench" --weights "$weights" --las "$las"; echo "rc=$?"
  "$bench" --weights "$weights"; echo "rc=$?"
  if [ -f build-evaluator/bench_frames.tgz ]; then
    mkdir -p /tmp/bf && tar xzf build-evaluator/bench_frames.tgz -C /tmp/bf
    "$bench" --weights "$weights" --las /tmp/bf/test/bench_urban_pitched.las; echo "rc=$?"
  else
    echo "check_detector.sh: build-evaluator/bench_frames.tgz not carried: no full-frame run"
  fi
} > "$OUT/bench.log" 2>&1
grep -E "^bench_detector_cuda:|^\||rc=" "$OUT/bench.log"
EVAL_CUDA_BUILD=/tmp/cudabuild bash examples/pointpillars_drone/model_eval/device_eval.sh \
  build-evaluator/eval_data.tgz "$weights" > /tmp/de.log 2>&1
echo "device_eval rc=$?"
grep -A8 "fp32 against fp16" /tmp/de.log | head -12
tail -3 /tmp/de.log
