#!/usr/bin/env bash
# The test command: installs what is missing, builds everything (CUDA code too, where nvcc is
# found; its tests skip without a GPU), runs all tests, then builds and runs them again under
# AddressSanitizer and UndefinedBehaviorSanitizer, failing on any report.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install_deps.sh
jobs=$(nproc)

echo "== release build and tests"
cmake -S . -B build/release -DCMAKE_BUILD_TYPE=Release
cmake --build build/release -j"$jobs"
(cd build/release && ctest --output-on-failure -j"$jobs")

echo "== ASan + UBSan build and tests"
cmake -S . -B build/sanitize -DCMAKE_BUILD_TYPE=RelWithDebInfo -DSCATTERCONV_SANITIZE=ON \
      -DSCATTERCONV_ENABLE_CUDA=OFF -DSCATTERCONV_BUILD_BENCHMARKS=OFF -DSCATTERCONV_BUILD_UNTESTED_PROGRAMS=OFF
cmake --build build/sanitize -j"$jobs"
# halt_on_error makes a sanitizer report fail the test that triggered it.
export ASAN_OPTIONS=halt_on_error=1:detect_leaks=1 UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1
# Not run again here: packaging (the consumer projects, checked by the release run) and
# python_only (the training reference's pytest suites, which run no C++ of this build).
(cd build/sanitize && ctest --output-on-failure -j"$jobs" -LE 'packaging|python_only')
echo "== fuzzing the LAS reader (libFuzzer + ASan/UBSan, 60 s)"
bash tests/pointpillars_drone/run_fuzz.sh "${SCATTERCONV_FUZZ_SECONDS:-60}" build/fuzz
echo "== all tests passed"
