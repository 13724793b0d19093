#!/usr/bin/env bash
# Fuzzes the LAS reader with libFuzzer (+ AddressSanitizer, LeakSanitizer, UBSan).
#
#   tests/pointpillars_drone/run_fuzz.sh SECONDS BUILD_DIR
#
# Builds BUILD_DIR/fuzz_las_reader with clang++ (clang 14; FUZZ_BINARY=path skips the build
# and uses a binary CMake made with SCATTERCONV_BUILD_FUZZERS=ON), then fuzzes for SECONDS from
# the shared LAS files (SCATTERCONV_SHARED_DATA_DIR, default ../shared/data beside the
# repository), the hand-made seeds and every input that once crashed the reader
# (fuzz_corpus/crashes/). New interesting inputs go to BUILD_DIR/corpus, never into the
# repository. Exits non-zero on any finding (crash, leak, hang > 5 s, RSS > 2 GiB, UB); the
# reproducer is in BUILD_DIR/artifacts/: fix the reader, then copy the file into
# fuzz_corpus/crashes/ so that it stays in the corpus and in the las_fuzz_corpus test.
set -euo pipefail

if [ $# -ne 2 ]; then
  echo "usage: $0 SECONDS BUILD_DIR" >&2
  exit 2
fi
seconds=$1
build=$2
here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
data=${SCATTERCONV_SHARED_DATA_DIR:-$repo/../shared/data}
las=$repo/examples/pointpillars_drone/las

if [ ! -d "$data/las" ]; then
  echo "run_fuzz.sh: no shared LAS files at $data/las (set SCATTERCONV_SHARED_DATA_DIR)" >&2
  exit 2
fi
mkdir -p "$build/corpus" "$build/artifacts"

bin=${FUZZ_BINARY:-}
if [ -z "$bin" ]; then
  cxx=${FUZZ_CXX:-}
  if [ -z "$cxx" ]; then
    if command -v clang++-14 >/dev/null; then cxx=clang++-14; else cxx=clang++; fi
  fi
  bin=$build/fuzz_las_reader
  echo "run_fuzz.sh: building $bin with $cxx"
  "$cxx" -std=c++17 -g -O1 -fno-omit-frame-pointer -Wall -Wextra \
    -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all \
    -I"$las/include" \
    "$here/fuzz_las_reader.cpp" "$las/src/types.cpp" "$las/src/reader.cpp" "$las/src/summary.cpp" \
    -o "$bin"
fi

echo "run_fuzz.sh: fuzzing for $seconds s"
set +e
# The first folder receives new inputs; the others are read-only seeds (read recursively).
"$bin" -max_total_time="$seconds" -timeout=5 -rss_limit_mb=2048 -print_final_stats=1 \
  -dict="$here/fuzz_corpus/las.dict" \
  -artifact_prefix="$build/artifacts/" \
  "$build/corpus" "$data/las" "$here/fuzz_corpus/seeds" "$here/fuzz_corpus/crashes"
rc=$?
set -e
if [ $rc -ne 0 ]; then
  echo "run_fuzz.sh: FAILED (exit $rc); reproducers:" >&2
  ls -l "$build/artifacts" >&2
  echo "replay one with: $bin FILE" >&2
  exit $rc
fi
echo "run_fuzz.sh: no findings in $seconds s"
