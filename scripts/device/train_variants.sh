#!/usr/bin/env bash
# The paper's comparison of training data (issue 7), in one call of the GPU machine (the device
# tool's `run`), from the repository root: models trained from scratch, one after the other, at
# the same budget, differing only in their data or their input features:
#
#   bash scripts/device/train_variants.sh --twinset build-data/twinset60k [--minutes 2.2]
#        [--epochs N] [--variants "twin euclidean scenes intensity"] [--workers 14] [--cpu] [--fake]
#        [-- more ppdrone.train options for every variant, e.g. --amp --batch-size 16]
#
# Variants (docs/training.md, "Data modes"):
#   twin       drones ray-traced by the twin into real-pattern backgrounds, re-composed every
#              epoch (how the shipped model is trained), intensity off
#   euclidean  the same backgrounds and boxes, each drone a pooled cluster moved rigidly there
#              (the paper's Euclidean augmentation of extracted clusters), intensity off
#   scenes     the twin composition of epoch 0 only: fixed whole-scene frames, intensity off
#   intensity  twin, with the intensity feature on
#   euclidean_intensity, scenes_intensity   those two with the intensity feature on
# --epochs N: every variant trains exactly N epochs (the same steps for all: the fairer
# comparison, and no probe), --minutes then only a guard; without it, --fit-epochs per variant.
# Each runs scripts/device/train_gpu.sh --fit-epochs --max-minutes M with its own run directory
# (build-train/variants/NAME) and $OUT; its files are packed into $OUT/variant_NAME.tgz
# (model_best_fp16.safetensors, epochs.jsonl, train_summary.json: at most 8 files come back).
# Score each with scripts/eval_model.sh on the validation and test sequences afterwards
# (docs/model.md, "The paper's comparison").
# --cpu --fake: a smoke test of this script on a CPU machine (tiny fake twinset, see train_gpu.sh):
#   PYTHON=/usr/bin/python3 bash scripts/device/train_variants.sh --cpu --fake --minutes 0.4 --workers 0 -- --tiny
# (40 s on 2 cores; with --twinset build-data/twinset60k instead of --fake and `-- --tiny --frames 8
# --val-frames 4 --batch-size 2` it runs the real twinset's modes, 8 s a variant).
set -uo pipefail
twinset=""
minutes=2.2
variants="twin euclidean scenes intensity"
workers=14
epochs=""
pass=()
extra=()
while [ $# -gt 0 ]; do
  case "$1" in
    --twinset) twinset=${2:?--twinset needs a directory}; shift 2 ;;
    --minutes) minutes=${2:?}; shift 2 ;;
    --epochs) epochs=${2:?}; shift 2 ;;
    --variants) variants=${2:?}; shift 2 ;;
    --workers) workers=${2:?}; shift 2 ;;
    --cpu) pass+=(--cpu); shift ;;
    --fake) pass+=(--fake --fake-preset tiny); shift ;;
    --) shift; extra=("$@"); break ;;
    -h|--help) sed -n '2,28p' "$0"; exit 0 ;;
    *) echo "train_variants.sh: unknown option '$1' (see --help)" >&2; exit 2 ;;
  esac
done
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
[ -n "$twinset" ] || [[ " ${pass[*]} " == *" --fake "* ]] || { echo "train_variants.sh: give --twinset DIR" >&2; exit 2; }
ts=()
[ -n "$twinset" ] && ts=(--twinset "$twinset")
status=0
for v in $variants; do
  case $v in
    twin) opts=(--no-intensity --mode twin) ;;
    euclidean) opts=(--no-intensity --mode euclidean) ;;
    scenes) opts=(--no-intensity --mode scenes) ;;
    intensity) opts=(--mode twin) ;;
    euclidean_intensity) opts=(--mode euclidean) ;;
    scenes_intensity) opts=(--mode scenes) ;;
    *) echo "train_variants.sh: unknown variant '$v' (twin, euclidean, scenes, intensity, euclidean_intensity, scenes_intensity)" >&2
       exit 2 ;;
  esac
  vout=/tmp/variants_out/$v
  rm -rf "$vout" "build-train/variants/$v"
  mkdir -p "$vout"
  echo "== variant $v: ${opts[*]} ${extra[*]} for $minutes min"
  if [ -n "$epochs" ]; then fit=(); eopts=(--epochs "$epochs"); else fit=(--fit-epochs); eopts=(); fi
  OUT=$vout bash scripts/device/train_gpu.sh "${ts[@]}" "${pass[@]}" "${fit[@]}" --max-minutes "$minutes" \
    --workers "$workers" --run-dir "build-train/variants/$v" -- "${opts[@]}" "${eopts[@]}" "${extra[@]}" > "$vout/driver.txt" 2>&1
  rc=$?
  [ $rc = 0 ] || status=$rc
  tail -2 "$vout/driver.txt"
  files=()
  for f in model_best_fp16.safetensors epochs.jsonl train_summary.json train_stdout.txt; do
    [ -f "$vout/$f" ] && files+=("$f")
  done
  tar czf "$OUT/variant_$v.tgz" -C "$vout" "${files[@]}" driver.txt
  echo "variant $v: rc=$rc, $OUT/variant_$v.tgz ($(du -h "$OUT/variant_$v.tgz" | cut -f1): ${files[*]})"
done
exit $status
