#!/usr/bin/env bash
# The model evaluation (docs/model.md, issue 7): scores a weights file with the C++ detector on
# the held-out test scenarios of the digital twin and writes the tables and pictures.
#
#   bash scripts/eval_model.sh [WEIGHTS] [OUTDIR] [EPOCHS]
#
# WEIGHTS  default models/ppdrone_drone.safetensors
# OUTDIR   default build/eval/<weights file name without .safetensors>
# EPOCHS   the training log for the curve (default $EVAL_EPOCHS, else WEIGHTS with .safetensors
#          replaced by .epochs.jsonl, else models/<name>.epochs.jsonl; no curve when none exists)
#
# Steps: builds drone_twin, drone_detect and drone_eval (cmake, in $EVAL_BUILD); makes the test
# dataset from examples/digital_twin/scenarios/test/*.json once (drone-twin dataset, then each
# LAS cropped to the network's range by examples/pointpillars_drone/demo/crop_las.py), cached
# under $EVAL_DATA/<hash of the scenario files and the twin's sources>; runs drone-detect on
# every sequence (CPU fp32; on a machine with a GPU and a CUDA build also CUDA fp32 and fp16);
# scores with drone-eval (3D IoU >= 0.3; drones with >= 10 returns, the paper's rule, and
# again with >= 3 returns) overall, by range bin, by altitude layer and by sequence; writes
# OUTDIR/report.md (markdown tables), OUTDIR/summary.json, the drone-eval JSON and tables of
# each run, a training-curve PNG and example frames with true and predicted boxes.
#
# Environment:
#   EVAL_BUILD     build folder (default build/release, the one scripts/test.sh and demo.sh use)
#   EVAL_JOBS      parallel build jobs (default: nproc)
#   EVAL_SPLIT     test (default: the held-out scenarios examples/digital_twin/scenarios/test,
#                  for reporting), val (examples/digital_twin/scenarios/val, for choosing
#                  detector settings without looking at the test set) or unseen
#                  (examples/digital_twin/scenarios/unseen: drone sizes the training never saw,
#                  other scenes and seeds; a robustness check that chooses nothing; its
#                  scenario files say "split": "test", the twin's name for held-out data)
#   EVAL_DATA      dataset cache root (default $EVAL_BUILD/eval_data)
#   EVAL_DATASET   a test dataset folder made earlier (DIR/test/NAME.las and .labels.jsonl), used
#                  as it is instead of the cache lookup (the GPU machine, where drone-twin
#                  cannot be built: model_eval/device_eval.sh)
#   EVAL_BIN       a folder holding drone-detect and eval/drone-eval already built (e.g. the
#                  GPU machine's superbuild, model_eval/device_eval.sh): no cmake step; the
#                  cached dataset must then exist (drone-twin is not built)
#   EVAL_EPOCHS    training log for the curve (see EPOCHS)
#   EVAL_DEVICES   detector runs, space separated, of cpu, cuda-fp32, cuda-fp16 (default: cpu,
#                  plus cuda-fp32 cuda-fp16 when nvidia-smi sees a GPU and drone-detect has a
#                  CUDA backend)
#   EVAL_DETECT_ARGS  more drone-detect options for every run (space separated), e.g.
#                  "--refine-altitude"; recorded in the report
#   EVAL_PLOTS     1 (default) draws the PNGs, 0 skips them (a machine without matplotlib)
#   EVAL_DEPS      1 (default) runs scripts/install_deps.sh first, 0 skips it
# Interpreter: the python3 first on PATH for the helper scripts (model_eval/*.py: standard
# library, plus matplotlib / numpy / laspy for the pictures and the crop; install_deps.sh
# pip-installs them for it).
set -euo pipefail
case "${1:-}" in
  -h|--help) sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
esac
cd "$(dirname "$0")/.."
t_start=$(date +%s)
weights=${1:-models/ppdrone_drone.safetensors}
wname=$(basename "$weights" .safetensors)
out=${2:-build/eval/$wname}
build=${EVAL_BUILD:-build/release}
jobs=${EVAL_JOBS:-$(nproc)}
data_root=${EVAL_DATA:-$build/eval_data}
plots=${EVAL_PLOTS:-1}
here=examples/pointpillars_drone/model_eval
split=${EVAL_SPLIT:-test}
case "$split" in test|val|unseen) ;; *) echo "eval_model: EVAL_SPLIT: '$split' is not test, val or unseen" >&2; exit 1 ;; esac
# The twin knows the splits train / val / test; the unseen scenarios are held out too ("test").
twin_split=$split
[ "$split" = unseen ] && twin_split=test
scen_dir=examples/digital_twin/scenarios/$split

die() { echo "eval_model: $*" >&2; exit 1; }
[ -f "$weights" ] || die "$weights: no such weights file"
shopt -s nullglob
scenarios=("$scen_dir"/*.json)
shopt -u nullglob
((${#scenarios[@]})) || die "$scen_dir: no scenario files"
epochs=${3:-${EVAL_EPOCHS:-}}
if [ -z "$epochs" ]; then
  epochs=${weights%.safetensors}.epochs.jsonl
  [ -f "$epochs" ] || epochs=models/$wname.epochs.jsonl
fi

[ "${EVAL_DEPS:-1}" = 1 ] && bash scripts/install_deps.sh

# --- which detector runs
if [ -n "${EVAL_DEVICES:-}" ]; then
  devices=$EVAL_DEVICES
else
  devices=cpu
  if command -v nvidia-smi >/dev/null 2>&1 && nvidia-smi -L >/dev/null 2>&1; then
    devices="cpu cuda-fp32 cuda-fp16"
  fi
fi
auto_devices=$([ -n "${EVAL_DEVICES:-}" ] && echo 0 || echo 1)

for dev in $devices; do
  case "$dev" in cpu|cuda-fp32|cuda-fp16) ;; *) die "EVAL_DEVICES: '$dev' is not cpu, cuda-fp32 or cuda-fp16" ;; esac
done

# --- the dataset's cache key: the scenarios (names and bytes) and the twin's code and the crop
key=$( (for f in "${scenarios[@]}"; do echo "== $f"; cat "$f"; done
        find examples/digital_twin/src examples/digital_twin/include examples/digital_twin/tools \
             examples/pointpillars_drone/demo/crop_las.py -type f | LC_ALL=C sort | xargs cat) | sha256sum | cut -c1-16)
data=${EVAL_DATASET:-$data_root/${split}_$key}

# --- build
if [ -n "${EVAL_BIN:-}" ]; then
  bin=$EVAL_BIN
  [ -d "$data" ] || die "EVAL_BIN is set but the test dataset $data does not exist (make it where drone-twin builds)"
else
  targets="drone_detect drone_eval"
  [ -d "$data" ] || targets="$targets drone_twin"
  echo "== eval_model: building $targets in $build"
  cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release >/dev/null
  cmake --build "$build" -j"$jobs" --target $targets >/dev/null
  bin=$build/examples/pointpillars_drone
fi
detect=$bin/drone-detect
evaluate=$bin/eval/drone-eval
[ -x "$detect" ] || die "$detect: not built"
[ -x "$evaluate" ] || die "$evaluate: not built"

# --- the test dataset, made once
if [ -n "${EVAL_DATASET:-}" ]; then
  [ -d "$data/$split" ] || die "EVAL_DATASET=$data: no $split/ folder in it"
  echo "== eval_model: $split dataset $data (EVAL_DATASET, not checked against the scenarios)"
elif [ -d "$data" ]; then
  echo "== eval_model: $split dataset cached in $data"
else
  echo "== eval_model: making the $split dataset ${#scenarios[@]} scenarios -> $data (simulated: digital twin)"
  tmp=$data.tmp.$$
  rm -rf "$tmp"; mkdir -p "$tmp"
  "$build"/examples/digital_twin/drone-twin dataset "$tmp/raw" "${scenarios[@]}" --no-progress
  mkdir -p "$tmp/$split"
  for s in "${scenarios[@]}"; do
    n=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["name"])' "$s")
    [ -f "$tmp/raw/$twin_split/$n.las" ] || die "$s: sequence $n is not in the $twin_split split (its \"split\" must be \"$twin_split\")"
    python3 examples/pointpillars_drone/demo/crop_las.py "$tmp/raw/$twin_split/$n.las" "$tmp/$split/$n.las" >/dev/null
    cp "$tmp/raw/$twin_split/$n.labels.jsonl" "$tmp/$split/"
  done
  cp "$tmp/raw/manifest.json" "$tmp/raw/hard_cases.jsonl" "$tmp/"
  rm -rf "$tmp/raw"
  mv "$tmp" "$data"
fi
names=()
for s in "${scenarios[@]}"; do
  names+=("$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["name"])' "$s")")
done

mkdir -p "$out"
rm -rf "$out/runs"
echo "== eval_model: weights $weights, output $out, runs: $devices"
for dev in $devices; do
  case "$dev" in
    cpu) args=(--device cpu) ;;
    cuda-fp32) args=(--device cuda --precision fp32) ;;
    cuda-fp16) args=(--device cuda --precision fp16) ;;
    *) die "EVAL_DEVICES: '$dev' is not cpu, cuda-fp32 or cuda-fp16" ;;
  esac
  rd=$out/runs/$dev
  mkdir -p "$rd/det"
  t0=$(date +%s.%N)
  specs=()
  for n in "${names[@]}"; do
    # shellcheck disable=SC2086
    if ! "$detect" --weights "$weights" "${args[@]}" ${EVAL_DETECT_ARGS:-} --timing --output "$rd/det/$n.jsonl" \
        "$data/$split/$n.las" 2> "$rd/det/$n.log"; then
      tail -5 "$rd/det/$n.log" >&2
      # A GPU that nvidia-smi sees but this build cannot use (no CUDA backend): the CPU run
      # still counts; a run that was asked for by name, or the CPU's, must not fail quietly.
      if [ "$auto_devices" = 1 ] && [ "$dev" != cpu ] && grep -q "^drone-detect: --device cuda" "$rd/det/$n.log"; then
        echo "eval_model: !! $dev unavailable (see above): only the CPU is scored" >&2
        rm -rf "$rd"; devices=cpu; continue 2
      fi
      die "drone-detect failed on $n ($dev)"
    fi
    specs+=("$n=$data/$split/$n.labels.jsonl,$rd/det/$n.jsonl")
  done
  t1=$(date +%s.%N)
  python3 "$here/merge_sequences.py" --out-labels "$rd/labels.jsonl" --out-detections "$rd/detections.jsonl" \
      --out-index "$rd/index.json" "${specs[@]}"
  for mp in 10 3; do
    "$evaluate" --labels "$rd/labels.jsonl" --detections "$rd/detections.jsonl" --min-points $mp \
        --json "$rd/eval_min$mp.json" > "$rd/eval_min$mp.txt"
    for n in "${names[@]}"; do
      "$evaluate" --labels "$data/$split/$n.labels.jsonl" --detections "$rd/det/$n.jsonl" --min-points $mp \
          --json "$rd/seq_${n}_min$mp.json" > /dev/null 2>> "$rd/eval_warnings.txt"
    done
  done
  python3 -c 'import sys; print(f"{float(sys.argv[2]) - float(sys.argv[1]):.1f}")' "$t0" "$t1" > "$rd/detect_seconds.txt"
  echo "   $dev: drone-detect $(cat "$rd/detect_seconds.txt") s for ${#names[@]} sequences"
done

python3 "$here/make_report.py" --out "$out" --weights "$weights" --data "$data" --devices $devices \
    --split "$split" --sequences "${names[@]}"
if [ "$plots" = 1 ]; then
  if [ -f "$epochs" ]; then
    python3 "$here/plot_curve.py" "$epochs" "$out/training_curve.png" >/dev/null
  else
    echo "eval_model: no training log $epochs: no curve (set EVAL_EPOCHS)"
  fi
  first=${devices%% *}
  python3 "$here/plot_frames.py" --run "$out/runs/$first" --data "$data" --split "$split" --out "$out" --weights "$weights"
fi
echo
cat "$out/report.md"
echo
echo "eval_model: done in $(( $(date +%s) - t_start )) s; outputs in $out (report.md, summary.json, runs/, *.png)"
