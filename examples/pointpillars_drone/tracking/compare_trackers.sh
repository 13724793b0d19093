#!/usr/bin/env bash
# Both trackers on labelled recordings (docs/tracking.md, "Measured: paper vs Kalman"):
#
#   bash examples/pointpillars_drone/tracking/compare_trackers.sh BIN OUTDIR RUN.las...
#
# BIN: the folder with drone-detect and tracking/drone-track-eval (e.g.
# build/release/examples/pointpillars_drone); each RUN.las needs RUN.labels.jsonl beside it.
# For every file: drone-detect (default weights, CPU) with --tracker paper and --tracker kalman,
# then drone-track-eval --json on both; OUTDIR/NAME.json holds the two result lines. Exit 1 on
# the first failure, naming the file.
set -euo pipefail
[ $# -ge 3 ] || { echo "usage: compare_trackers.sh BIN OUTDIR RUN.las..." >&2; exit 2; }
bin=$1 out=$2
shift 2
mkdir -p "$out"
for las in "$@"; do
  base=${las%.las}
  name=$(basename "$base")
  [ -f "$base.labels.jsonl" ] || { echo "compare_trackers.sh: $base.labels.jsonl not found" >&2; exit 1; }
  for t in paper kalman; do
    "$bin/drone-detect" --tracker "$t" --tracks "$out/${name}_$t.jsonl" --output /dev/null "$las" \
      2> "$out/${name}_$t.log" || { echo "compare_trackers.sh: drone-detect failed on $las ($t), see $out/${name}_$t.log" >&2; exit 1; }
  done
  "$bin/tracking/drone-track-eval" --labels "$base.labels.jsonl" --json \
    paper="$out/${name}_paper.jsonl" kalman="$out/${name}_kalman.jsonl" > "$out/$name.json"
  echo "$out/$name.json"
done
