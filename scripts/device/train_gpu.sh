#!/usr/bin/env bash
# Train the drone detector on the GPU machine (the device tool's `run`), from the repository root:
#
#   bash scripts/device/train_gpu.sh --twinset build-data/twinset [--max-minutes 8] [--nproc N]
#        [--init-weights FILE.safetensors] [--fit-epochs] [--val-every 2] [--workers 10]
#        [--run-dir build-train/run] [--resume] [--fake [--fake-preset tiny|default]]
#        [--log-every 10] [--no-cudnn-benchmark] [--snapshots K] [--cpu]
#        [--mine-hard-negatives T] [-- more ppdrone.train options, e.g. --amp]
#
# --twinset takes a directory or a gzipped tar of one (DIR.tgz / DIR.tar.gz holding one folder
# with backgrounds.safetensors and instances.safetensors): a twinset compresses ~4x (sky and
# water are runs of zero ranges), so 2,000 backgrounds (146 MB) travel in a 36 MB archive;
# it is unpacked into the run directory's twinset/ (build-train/run/twinset by default).
# --mine-hard-negatives T (needs --init-weights): before training, ppdrone.hard_negatives
# scores every training background of the twinset with the init weights on the GPU at score
# threshold T (no drone inserted: every detection is a false positive) and the run gets
# --hard-negatives of that file; give the share after --, e.g. --hard-negative-share 0.3
# (the trainer's split options after -- are passed to the scorer too, so the file fits).
#
# Interpreter: $PYTHON, else python3 if it imports torch, else /opt/torch/.venv/bin/python3
# (the GPU machine's torch 2.x with CUDA; no network there). The script prints
# `python3 -c 'import torch; print(torch.__version__, torch.cuda.is_available())'` first and
# stops (exit 2) when torch is missing or sees no GPU (--cpu: a smoke test of this script on
# a CPU machine, e.g. PYTHON=/usr/bin/python3 bash scripts/device/train_gpu.sh --cpu --fake
# --fake-preset tiny --workers 0 -- --tiny --epochs 1).
#
# What it does:
#   1. checks the twinset directory (backgrounds.safetensors + instances.safetensors) inside
#      the carried working tree; --fake instead writes a fake one there (ppdrone.twinset_fake,
#      preset default: the default config's range, Avia-like 24,000 rays) to test the pipeline;
#   2. trains with the paper's settings (ppdrone.train: Adam one-cycle lr 1e-3, batch 4 per
#      GPU, up to 128 epochs, early stopping on validation F1) for at most --max-minutes of
#      wall clock (the run stops before a step or validation would pass it, checkpointed),
#      validating every --val-every epochs (default 2; the last epoch always), with
#      ppdrone.train's --cudnn-benchmark (unless --no-cudnn-benchmark) and --workers data
#      processes (default 10); --nproc N runs N ranks under torchrun (DDP, NCCL, synchronized
#      BN; --nproc 1 is the single-GPU DDP run); without it, one plain process.
#      --init-weights FILE: start from an exported weights file (the model_last_fp16 /
#      model_best_fp16 of an earlier call, or models/ppdrone_drone.safetensors) with a fresh
#      optimizer and one-cycle schedule: how training goes on in a new call (a fresh machine
#      keeps nothing). The file must travel with the tree (tracked, untracked-not-ignored, or
#      named in the call's carry) and match the run's network config (same options, e.g.
#      --no-intensity); not together with --resume;
#   3. writes to $OUT at most 5 files (7 with --snapshots 3), each < 16 MiB (the device tool
#      brings back 8, so the rest stay free for another process's logs in the same call):
#        model_best_fp16.safetensors  the best validation epoch of this call, F16 (docs/weights.md)
#        model_last_fp16.safetensors  the last weights, F16 (--init-weights of the next call)
#        epochs.jsonl                 per epoch: mean losses, validation P/R/F1 and counts, seconds
#        log.jsonl                    per-iteration losses (every --log-every'th; tail kept if large)
#        snapshot_eEEE_fp16.safetensors  with --snapshots K (1-3): the last K of the trainer's
#                                     snapshots (OUT/snapshots, ppdrone.train --snapshot-every N,
#                                     which this adds as 1 unless given after --), F16, so that
#                                     the epoch can be chosen with the C++ detector on the
#                                     validation sequences afterwards (docs/training.md); log.jsonl
#                                     then stays in the run directory (8 files, 64 MiB come back)
#        train_summary.json           exit status, the trainer's final result line, versions,
#                                     device, file sizes, the run's config and the printed
#                                     output ("stdout": its last 3000 lines)
#      While the script runs, the printed output goes to $OUT/train_stdout.txt; at the end it
#      is folded into train_summary.json and removed (a call killed before that brings back
#      train_stdout.txt instead, still at most 5 files).
#   --fit-epochs: before training, a probe of 25 + 4 x workers iterations measures the seconds per
#   step over its second half (after the loaders' prefetched batches, 2 per worker, are used
#   up, so that a run bound by data loading is measured as such)
#   (training plus waiting for data); the run then gets --epochs = what fits --max-minutes
#   (a validation counted as 1.1 epochs of training, divided by --val-every: measured in session
#   9 with --val-frames 320 and --frames 1280 at batch 16; other ratios of validation to training
#   frames move it; the budget less the probe, the start-up the probe measured and 15 s), so
#   that the one-cycle schedule ends inside the budget instead of being cut.
#   The run directory (--run-dir, default build-train/run: git-ignored, so it stays on the
#   machine between calls while the machine is warm) keeps the fp32 checkpoints; --resume
#   goes on from its checkpoint_last.pt (same options); a run without --resume first removes
#   an earlier run's files from it (said in the output). A fresh machine starts bare.
set -uo pipefail

twinset=""
fake=0
fake_preset=default
cpu=0
max_minutes=8
nproc=0
run_dir=build-train/run
resume=""
fit_epochs=0
workers=10
log_every=10
val_every=2
init_weights=""
cudnn_benchmark=(--cudnn-benchmark)
snapshots=0
mine=""
extra=()
while [ $# -gt 0 ]; do
  case "$1" in
    --twinset) twinset=${2:?--twinset needs a directory}; shift 2 ;;
    --fake) fake=1; shift ;;
    --fake-preset) fake_preset=${2:?}; shift 2 ;;
    --cpu) cpu=1; shift ;;
    --max-minutes) max_minutes=${2:?}; shift 2 ;;
    --nproc) nproc=${2:?}; shift 2 ;;
    --run-dir) run_dir=${2:?}; shift 2 ;;
    --resume) resume="--resume"; shift ;;
    --fit-epochs) fit_epochs=1; shift ;;
    --workers) workers=${2:?}; shift 2 ;;
    --log-every) log_every=${2:?}; shift 2 ;;
    --val-every) val_every=${2:?}; shift 2 ;;
    --init-weights) init_weights=${2:?--init-weights needs a file}; shift 2 ;;
    --no-cudnn-benchmark) cudnn_benchmark=(); shift ;;
    --snapshots) snapshots=${2:?--snapshots needs a count}; shift 2 ;;
    --mine-hard-negatives) mine=${2:?--mine-hard-negatives needs a score threshold}; shift 2 ;;
    --) shift; extra=("$@"); break ;;
    -h|--help) sed -n '2,73p' "$0"; exit 0 ;;
    *) echo "train_gpu.sh: unknown option '$1' (see --help)" >&2; exit 2 ;;
  esac
done

case "$snapshots" in
  0|1|2|3) ;;
  *) echo "train_gpu.sh: --snapshots takes 0-3 (what comes back: 8 files, 64 MiB), got '$snapshots'" >&2; exit 2 ;;
esac
if [ "$snapshots" != 0 ] && [[ " ${extra[*]} " != *" --snapshot-every "* ]]; then
  extra+=(--snapshot-every 1)
fi
root=$(pwd)
if [ ! -d "$root/examples/pointpillars_drone/train/ppdrone" ]; then
  echo "train_gpu.sh: run me from the repository root (no examples/pointpillars_drone/train/ppdrone in $root)" >&2
  exit 2
fi
if [ -n "$mine" ] && [ -z "$init_weights" ]; then
  echo "train_gpu.sh: --mine-hard-negatives scores the backgrounds with the --init-weights model: give --init-weights" >&2
  exit 2
fi
if [ -n "$init_weights" ] && [ -n "$resume" ]; then
  echo "train_gpu.sh: --init-weights starts a new run, --resume goes on from the run directory: give one of them" >&2
  exit 2
fi
if [ -z "${PYTHON:-}" ]; then
  PYTHON=python3
  if ! python3 -c 'import torch' >/dev/null 2>&1 && [ -x /opt/torch/.venv/bin/python3 ]; then
    PYTHON=/opt/torch/.venv/bin/python3
  fi
fi
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT" "$run_dir"
run_dir=$(cd "$run_dir" && pwd)
# A new run starts from an empty run directory (the trainer refuses one that holds an earlier
# run); --resume keeps it. Only the trainer's own files are removed.
if [ -z "$resume" ]; then
  [ ! -e "$run_dir/checkpoint_last.pt" ] && [ ! -e "$run_dir/epochs.jsonl" ] ||
    echo "train_gpu.sh: a new run (no --resume): removing the earlier run's files from $run_dir"
  rm -rf "$run_dir/snapshots"
  rm -f "$run_dir"/checkpoint_last.pt "$run_dir"/checkpoint_best.pt "$run_dir"/epochs.jsonl "$run_dir"/log.jsonl \
        "$run_dir"/config.json "$run_dir"/model.safetensors "$run_dir"/model_best.safetensors "$run_dir"/profile.txt
fi
# Only the files this script writes are removed (never another process's in $OUT).
for f in model_best_fp16.safetensors model_last_fp16.safetensors epochs.jsonl log.jsonl train_summary.json \
         "$OUT"/snapshot_e[0-9][0-9][0-9]_fp16.safetensors; do
  rm -f "$OUT/${f##*/}"
done
log="$OUT/train_stdout.txt"
: > "$log"
say() { echo "$@" | tee -a "$log"; }

say "python3: $(command -v "$PYTHON" || echo "$PYTHON missing")"
if ! "$PYTHON" -c 'import torch; print(torch.__version__, torch.cuda.is_available())' 2>&1 | tee -a "$log"; then
  say "train_gpu.sh: python3 cannot import torch on this machine: nothing trained"
  exit 2
fi
if ! "$PYTHON" -c 'import numpy' >/dev/null 2>&1; then
  say "train_gpu.sh: python3 has torch but no numpy: nothing trained"
  exit 2
fi
device=cuda
if [ "$cpu" = 1 ]; then
  device=cpu
  say "--cpu: a smoke test of this script on the CPU"
elif [ "$("$PYTHON" -c 'import torch; print(int(torch.cuda.is_available()))' 2>/dev/null)" != "1" ]; then
  say "train_gpu.sh: torch sees no CUDA device: nothing trained (this script is for the GPU machine; --cpu for a smoke test)"
  exit 2
else
  nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader 2>&1 | tee -a "$log"
fi
say "cpu cores: $(nproc)"

if [ "$fake" = 1 ]; then
  twinset=${twinset:-build-train/fake_twinset}
  say "writing a fake twinset (ppdrone.twinset_fake --preset $fake_preset) to $twinset"
  (cd examples/pointpillars_drone/train && "$PYTHON" -m ppdrone.twinset_fake --out "$root/$twinset" --preset "$fake_preset" --seed 1) 2>&1 | tee -a "$log"
fi
if [ -z "$twinset" ]; then
  say "train_gpu.sh: give --twinset DIR (inside the repository; e.g. data/twinset) or --fake"
  exit 2
fi
case "$twinset" in /*) ts_abs=$twinset ;; *) ts_abs=$root/$twinset ;; esac
case "$ts_abs" in
  *.tgz|*.tar.gz)
    if [ ! -f "$ts_abs" ]; then
      say "train_gpu.sh: $ts_abs not found (did the archive travel? name it in the call's carry)"
      exit 2
    fi
    unpack=$run_dir/twinset  # inside the run directory: no folder of the user's is touched
    rm -rf "$unpack" && mkdir -p "$unpack"
    if ! tar xzf "$ts_abs" -C "$unpack"; then
      say "train_gpu.sh: $ts_abs: not a gzipped tar (tar xzf failed)"
      exit 2
    fi
    inner=$(find "$unpack" -name backgrounds.safetensors -printf '%h\n' | head -2)
    if [ "$(printf '%s\n' "$inner" | grep -c .)" != 1 ]; then
      say "train_gpu.sh: $ts_abs must hold exactly one folder with backgrounds.safetensors (found: ${inner:-none})"
      exit 2
    fi
    say "twinset archive $ts_abs unpacked into $inner"
    ts_abs=$inner ;;
esac
for f in backgrounds.safetensors instances.safetensors; do
  if [ ! -f "$ts_abs/$f" ]; then
    say "train_gpu.sh: $ts_abs/$f not found (did the twinset travel? it must be tracked or untracked-not-ignored, or carried)"
    exit 2
  fi
done
say "twinset: $ts_abs ($(du -sh "$ts_abs" | cut -f1))"
init_args=()
if [ -n "$init_weights" ]; then
  case "$init_weights" in /*) iw_abs=$init_weights ;; *) iw_abs=$root/$init_weights ;; esac
  if [ ! -f "$iw_abs" ]; then
    say "train_gpu.sh: --init-weights $iw_abs not found (did it travel? tracked, untracked-not-ignored, or carried)"
    exit 2
  fi
  say "init weights: $iw_abs ($(stat -c %s "$iw_abs") bytes)"
  init_args=(--init-weights "$iw_abs")
fi

common=(--twinset "$ts_abs" --device "$device" --workers "$workers" "${cudnn_benchmark[@]}")
cd examples/pointpillars_drone/train
start=$(date +%s)
if [ -n "$mine" ]; then
  # The scorer must take the same training split as the run: pass the trainer's split options.
  split_args=()
  for ((i = 0; i < ${#extra[@]}; ++i)); do
    case "${extra[i]}" in
      --val-fraction|--split-by) split_args+=("${extra[i]}" "${extra[i+1]}"); i=$((i + 1)) ;;
      --val-scenes)
        split_args+=(--val-scenes)
        while ((i + 1 < ${#extra[@]})) && [[ "${extra[i+1]}" != --* ]]; do split_args+=("${extra[i+1]}"); i=$((i + 1)); done ;;
    esac
  done
  hn=$run_dir/hard_negatives.json
  say "mining hard negatives: every training background scored by $iw_abs at $mine on $device"
  # (its per-10-backgrounds progress lines are dropped from the log; the summary line stays)
  "$PYTHON" -m ppdrone.hard_negatives --twinset "$ts_abs" --weights "$iw_abs" --threshold "$mine" \
    --device "$device" --out "$hn" "${split_args[@]}" 2>&1 | { grep -v '^[0-9]*/[0-9]* backgrounds' || true; } | tee -a "$log"
  if [ "${PIPESTATUS[0]}" != 0 ]; then
    say "train_gpu.sh: hard-negative mining failed (above): nothing trained"
    exit 2
  fi
  [ -f "$hn" ] || { say "train_gpu.sh: the scorer wrote no $hn: nothing trained"; exit 2; }
  extra+=(--hard-negatives "$hn")
fi
if [ "$fit_epochs" = 1 ] && [ -z "$resume" ]; then
  probe=$run_dir/../probe
  rm -rf "$probe"
  probe_iters=$((25 + 4 * workers))
  say "probe: $probe_iters iterations to measure the step time"
  probe_t0=$(date +%s.%N)
  "$PYTHON" -m ppdrone.train --out "$probe" "${common[@]}" --max-iters "$probe_iters" \
    --patience 0 --val-every 1000 "${extra[@]}" > "$probe.out" 2>&1
  probe_t1=$(date +%s.%N)
  cat "$probe.out" >> "$log"
  fit=$("$PYTHON" - "$probe/log.jsonl" "$max_minutes" "$start" "$probe.out" "$val_every" "$probe_t0" "$probe_t1" <<'PY'
import json, sys, time
recs = [json.loads(l) for l in open(sys.argv[1])]
# Wall time per step: the step itself plus any wait for the data loader.
all_steps = [r["seconds"] + r.get("data_seconds", 0.0) for r in recs if "seconds" in r and "iteration" in r]
steps = sorted(all_steps[len(all_steps) // 2:])  # past the prefetched batches
head = next(json.loads(l[l.index("{"):]) for l in open(sys.argv[4]) if '"steps_per_epoch"' in l)
step_s = steps[len(steps) // 2]
# The real run repeats the probe's start-up (imports, data set, workers, the first step): its
# wall time less the steps at the median rate. Then 15 s for the export and copies (session 9,
# H200: about 7 s of start-up, a few seconds after the last epoch). The old flat 45 s margin,
# with the probe's own time, left a 1.6-minute budget 2 epochs (session 9).
startup = max(0.0, float(sys.argv[7]) - float(sys.argv[6]) - len(all_steps) * step_s)
left = float(sys.argv[2]) * 60 - (time.time() - float(sys.argv[3])) - startup - 15
# A validation costs about 1.1 epochs of training (session 9, H200: 5.8-7.0 s for 320 frames
# against 5.5-6.4 s for an 80-step epoch of batch 16; session 4 saw 1.4, an untrained model
# 0.5); it runs every --val-every epochs.
epoch_s = head["steps_per_epoch"] * step_s * (1 + 1.1 / max(1, int(sys.argv[5])))
print(max(1, int(left // epoch_s)), round(step_s, 4), head["steps_per_epoch"])
PY
)
  if [ -z "$fit" ]; then
    say "train_gpu.sh: the probe failed (its output is above); training with the given --epochs"
  else
    say "probe: epochs that fit, median step seconds, steps per epoch = $fit"
    extra+=(--epochs "${fit%% *}")
  fi
  max_minutes=$(awk -v m="$max_minutes" -v s="$start" -v n="$(date +%s)" 'BEGIN{printf "%.2f", m - (n - s) / 60.0}')
fi
args=(--out "$run_dir" "${common[@]}" --max-minutes "$max_minutes" --log-every "$log_every"
      --val-every "$val_every" $resume "${init_args[@]}" "${extra[@]}")
if [ "$nproc" -ge 1 ]; then
  say "torchrun --standalone --nproc_per_node $nproc -m ppdrone.train ${args[*]}"
  "$PYTHON" -m torch.distributed.run --standalone --nproc_per_node "$nproc" -m ppdrone.train "${args[@]}" 2>&1 | tee -a "$log"
else
  say "$PYTHON -m ppdrone.train ${args[*]}"
  "$PYTHON" -m ppdrone.train "${args[@]}" 2>&1 | tee -a "$log"
fi
status=${PIPESTATUS[0]}
say "training exit status $status after $(( $(date +%s) - start )) s"

# Weights back as F16 (the fp32 checkpoints stay in the run directory).
for which in best last; do
  ck="$run_dir/checkpoint_$which.pt"
  if [ -f "$ck" ]; then
    "$PYTHON" -m ppdrone.export --checkpoint "$ck" --out "$OUT/model_${which}_fp16.safetensors" --fp16 2>&1 | tee -a "$log"
  elif [ "$which" = best ]; then
    say "no $ck (no validation finished)"
  else
    say "no $ck (training wrote no checkpoint: see its output above)"
  fi
done
if [ "$snapshots" != 0 ]; then
  mapfile -t snaps < <(ls "$run_dir"/snapshots/epoch_[0-9][0-9][0-9].pt 2>/dev/null | tail -n "$snapshots")
  [ ${#snaps[@]} -gt 0 ] || say "--snapshots $snapshots: the trainer wrote no snapshot (no validation finished)"
  for ck in "${snaps[@]}"; do
    e=$(basename "$ck" .pt); e=${e#epoch_}
    "$PYTHON" -m ppdrone.export --checkpoint "$ck" --out "$OUT/snapshot_e${e}_fp16.safetensors" --fp16 2>&1 | tee -a "$log"
  done
fi
cd "$root"
if [ -f "$run_dir/epochs.jsonl" ]; then cp "$run_dir/epochs.jsonl" "$OUT/epochs.jsonl"; fi
if [ "$snapshots" != 0 ]; then
  say "log.jsonl stays in $run_dir (--snapshots: room for the snapshots in what comes back)"
elif [ -f "$run_dir/log.jsonl" ]; then
  # Keep the newest lines when the log outgrows what comes back (16 MiB a file).
  if [ "$(stat -c %s "$run_dir/log.jsonl")" -gt 15000000 ]; then
    tail -c 15000000 "$run_dir/log.jsonl" | tail -n +2 > "$OUT/log.jsonl"
    say "log.jsonl was larger than 15 MB: its tail came back"
  else
    cp "$run_dir/log.jsonl" "$OUT/log.jsonl"
  fi
fi
# The summary with the printed output folded in (one file instead of two); printed, not
# appended to the output file it removes.
"$PYTHON" - "$OUT" "$run_dir" "$status" "$log" <<'EOF'
import json, os, sys
import torch
out, run_dir, status, log = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
ours = ["model_best_fp16.safetensors", "model_last_fp16.safetensors", "epochs.jsonl", "log.jsonl"] + \
    sorted(f for f in os.listdir(out) if f.startswith("snapshot_e") and f.endswith("_fp16.safetensors"))
ep_path = os.path.join(run_dir, "epochs.jsonl")
epochs = [json.loads(l) for l in open(ep_path)] if os.path.exists(ep_path) else []
lines = open(log, encoding="utf-8", errors="replace").read().splitlines()
result = None
for l in lines:  # the trainer's last line: iterations, epoch, best, stopped, seconds
    if l.startswith('{"iterations"'):
        try:
            result = json.loads(l)
        except ValueError:
            pass
cfg_path = os.path.join(run_dir, "config.json")
s = {"exit_status": status, "result": result, "torch": torch.__version__, "cuda": torch.version.cuda,
     "device": torch.cuda.get_device_name(0) if torch.cuda.is_available() else "cpu",
     "epochs_done": len(epochs), "last_epoch": epochs[-1] if epochs else None,
     "best_f1": epochs[-1]["best_f1"] if epochs else None, "best_epoch": epochs[-1]["best_epoch"] if epochs else None,
     "files": {f: os.path.getsize(os.path.join(out, f)) for f in ours if os.path.exists(os.path.join(out, f))},
     "config": json.load(open(cfg_path)) if os.path.exists(cfg_path) else None,
     "stdout_lines": len(lines), "stdout": lines[-3000:]}
big = [f for f, n in s["files"].items() if n >= 16 * 1024 * 1024]
if big:
    s["stdout"].append(f"WARNING: too large to come back: {big}")
    print("WARNING: too large to come back:", big)
tmp = os.path.join(out, "train_summary.json.tmp")
with open(tmp, "w") as f:
    json.dump(s, f, indent=1)
os.replace(tmp, os.path.join(out, "train_summary.json"))
os.remove(log)
print(json.dumps({k: s[k] for k in ("exit_status", "torch", "device", "epochs_done", "best_f1", "best_epoch", "files")}))
EOF
exit "$status"
