#!/usr/bin/env bash
# Here (the CPU machine), from the repository root: makes what scripts/device/verify_tree.sh
# needs to travel to the GPU machine, which has no network and no Embree, then prints the call.
#
#   bash scripts/device/prepare_verify.sh
#
# 1. .devdeps (scripts/device/devdeps.sh: Eigen, Catch2, Google Benchmark, nlohmann-json), unless
#    it has them already;
# 2. .baseline: the committed tree (git archive HEAD), to time the working tree's changes against
#    on the same card (compare_detector.sh); uncommitted changes (e.g. `git apply` of a patch)
#    are therefore what is measured;
# 3. build-evaluator/eval_data.tgz: the held-out test dataset (scripts/eval_model.sh makes it with
#    drone-twin, and scores the shipped weights on the CPU on the way: build-evaluator/eval/);
# 4. build-evaluator/bench_frames.tgz: the 50 frames of examples/digital_twin/scenarios/
#    bench_urban_pitched.json (a sensor pitched 30 deg down over the urban scene: ~22,600 returns
#    a frame, the Avia's 24,000 rays less the few that hit nothing), for check_detector.sh's frame
#    time at a full frame's point count (11 MB; carry it too);
# and keeps .baseline out of `git status` (.git/info/exclude), since it travels by `carry`.
# The three are ignored by git: a new checkout has none of them, so run this again there.
set -euo pipefail
cd "$(dirname "$0")/../.."
[ -f .devdeps/include/nlohmann/json.hpp ] && [ -d .devdeps/share/eigen3 ] || bash scripts/device/devdeps.sh
rm -rf .baseline && mkdir .baseline
git archive HEAD -- CMakeLists.txt cmake cuda include examples scripts tests bench | tar -x -C .baseline
exclude=$(git rev-parse --git-path info/exclude)
mkdir -p "$(dirname "$exclude")"
grep -qx '/.baseline/' "$exclude" 2>/dev/null || echo '/.baseline/' >> "$exclude"
data=build-evaluator/eval_data
if ! ls -d $data/test_* > /dev/null 2>&1; then
  EVAL_BUILD=${EVAL_BUILD:-build/release} EVAL_JOBS=${EVAL_JOBS:-$(nproc)} EVAL_DATA=$data EVAL_DEPS=0 \
    EVAL_PLOTS=0 bash scripts/eval_model.sh models/ppdrone_drone.safetensors build-evaluator/eval/ppdrone_drone
fi
key=$(basename "$(ls -d $data/test_* | tail -1)")
tar czf build-evaluator/eval_data.tgz -C $data "$key"
frames=build-evaluator/bench_frames
if [ ! -f $frames/test/bench_urban_pitched.las ]; then
  twin_build=${EVAL_BUILD:-build/release}
  [ -f "$twin_build/CMakeCache.txt" ] || cmake -S . -B "$twin_build" -DCMAKE_BUILD_TYPE=Release > /dev/null
  cmake --build "$twin_build" -j"$(nproc)" --target drone_twin > /dev/null
  rm -rf $frames && mkdir -p "$(dirname $frames)"  # drone-twin makes one folder level, not its parents
  "$twin_build"/examples/digital_twin/drone-twin dataset $frames \
    examples/digital_twin/scenarios/bench_urban_pitched.json --no-progress
fi
tar czf build-evaluator/bench_frames.tgz -C $frames test/bench_urban_pitched.las
du -sh .devdeps .baseline build-evaluator/eval_data.tgz build-evaluator/bench_frames.tgz
echo "prepare_verify.sh: ready; on the GPU machine (the device tool's run):"
echo "  run(command=\"bash scripts/device/verify_tree.sh\", carry=[\".devdeps\", \"build-evaluator/eval_data.tgz\", \".baseline\"])"
echo "  run(command=\"bash scripts/device/check_detector.sh\", carry=[\".devdeps\", \"build-evaluator/eval_data.tgz\", \"build-evaluator/bench_frames.tgz\"])"
