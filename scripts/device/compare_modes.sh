#!/usr/bin/env bash
# On the device machine (the `run` tool), after verify_tree.sh, profile_detector.sh or
# run_all.sh has built /tmp/cudabuild: modes of this tree's bench_detector_cuda against each
# other, so that an option (e.g. PDL) is measured against its own "off" in the same run. Each
# mode runs in a process of its own (one bench_detector_cuda process runs its modes in the
# benchmark's table order, and the mode that ran first was seen to differ: docs/network.md run
# 7), three rounds, the order of the modes rotated from round to round. Carry
# build-evaluator/eval_data.tgz.
#
#   bash scripts/device/compare_modes.sh "MODE/PREC" "MODE/PREC"...   # e.g. "sparse graph/fp16"
#
# $OUT/modes.log gets every table; the last lines print each mode's network and frame medians
# of the three rounds.
set -uo pipefail
[ $# -ge 1 ] || { echo "usage: compare_modes.sh MODE/PREC..." >&2; exit 2; }
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
root=$(pwd)
export LD_LIBRARY_PATH=$root/.devdeps/lib/x86_64-linux-gnu:${LD_LIBRARY_PATH:-}
bin=/tmp/cudabuild/pointpillars_drone/detector/bench_detector_cuda
[ -x $bin ] || { echo "compare_modes.sh: build $bin first (verify_tree.sh)" >&2; exit 1; }
mkdir -p /tmp/ed && [ -n "$(ls /tmp/ed 2>/dev/null)" ] || tar xzf build-evaluator/eval_data.tgz -C /tmp/ed
las=$(ls /tmp/ed/*/test/test_field_enter_late.las | head -1)
modes=("$@")
n=${#modes[@]}
: > "$OUT/modes.log"
for round in 0 1 2; do
  for ((i = 0; i < n; ++i)); do
    m=${modes[$(( (i + round) % n ))]}
    echo "## round $((round + 1)): $m" >> "$OUT/modes.log"
    timeout 100 $bin --weights models/ppdrone_drone.safetensors --las "$las" --mode "$m" >> "$OUT/modes.log" 2>&1
    echo "rc=$?" >> "$OUT/modes.log"
  done
done
python3 - "$OUT/modes.log" <<'EOF'
import collections, sys
rows = collections.defaultdict(list)
for line in open(sys.argv[1]):
    if line.startswith("| sparse") or line.startswith("| dense"):
        c = [x.strip() for x in line.strip().strip("|").split("|")]
        rows[(c[0], c[1])].append((float(c[4].split("(")[0]), float(c[7].split("(")[0]), c[-1]))
for (mode, prec), v in rows.items():
    print(f"{mode:36s} {prec}: network {' '.join(f'{n:.3f}' for n, _, _ in v)} ms; "
          f"frame {' '.join(f'{f:.3f}' for _, f, _ in v)} ms; graph nodes {v[-1][2]}")
EOF
