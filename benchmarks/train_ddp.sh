#!/usr/bin/env bash
# Data-parallel training throughput (issue 24): `rewam train` on a real training set with configs/model-small.json
# cut to a few steps of one stage, as 1 rank x 1 thread, 1 rank x 2 threads and 2 ranks x 1 thread (--nproc 2),
# interleaved over ROUNDS rounds. Prints one line per run: round, stage, layout, the stage's samples/s (global
# batch, from rank 0's last progress line), wall seconds and CPU seconds (user + sys of the process and the ranks
# it waited for), and the load average before the run. A run with zero steps gives the CPU time of reading the
# scenes and extracting features, which the report subtracts.
#
#   [STAGES="world level1"] [LAYOUTS="1x1 2x1"] [WORLD_STEPS=40] [LEVEL1_STEPS=16] [LEVELK_STEPS=8] [BATCH=32] \
#     benchmarks/train_ddp.sh BUILD_DIR TRAIN.jsonl [ROUNDS]
set -euo pipefail
build="${1:?build dir}"
train="${2:?training scenes}"
rounds="${3:-3}"
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$here/scripts/blas_env.sh"
rewam="$build/bindings_cli/rewam"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

# One stage of configs/model-small.json with `steps` steps, logged once at the end, no checkpoint before the end;
# BATCH (when set) is the global batch (split over the ranks).
config() {  # stage steps
  python3 - "$here/configs/model-small.json" "$1" "$2" "${BATCH:-0}" > "$work/$1.json" <<'EOF'
import json, sys
c = json.load(open(sys.argv[1]))
t = c["train"]
for s in ("world", "level1", "levelk"):
    t[s + "_steps"] = int(sys.argv[3]) if s == sys.argv[2] else 0
t["log_every"] = max(1, int(sys.argv[3]))
t["checkpoint_every"] = 0
t["warmup_steps"] = 0
if int(sys.argv[4]) > 0:
    t["batch_size"] = int(sys.argv[4])
print(json.dumps(c))
EOF
}
config world "${WORLD_STEPS:-40}"
config level1 "${LEVEL1_STEPS:-16}"
config levelk "${LEVELK_STEPS:-8}"
config none 0

run() {  # round stage layout args...
  local round="$1" stage="$2" layout="$3"
  shift 3
  local load
  load="$(cut -d' ' -f1 /proc/loadavg)"
  /usr/bin/time -f "%e %U %S" -o "$work/time" "$rewam" train --config "$work/$stage.json" --train "$train" \
    -o "$work/out.pt" "$@" 2> "$work/log" || { cat "$work/log" >&2; exit 1; }
  local sps
  sps="$(grep -o '[0-9.]* samples/s' "$work/log" | tail -1 | cut -d' ' -f1 || true)"
  read -r wall user sys < "$work/time"
  echo "$round $stage $layout samples/s ${sps:-0} wall $wall cpu $(echo "$user + $sys" | bc) load $load"
  rm -f "$work/out.pt"
}

# STAGES and LAYOUTS (environment) select a subset; the "none" runs (reading only) happen in round 1.
for round in $(seq 1 "$rounds"); do
  for stage in ${STAGES:-$(if [[ $round == 1 ]]; then echo none; fi) world level1 levelk}; do
    for layout in ${LAYOUTS:-1x1 1x2 2x1}; do
      case "$layout" in
        1x1) run "$round" "$stage" 1x1 --threads 1 ;;
        1x2) run "$round" "$stage" 1x2 --threads 2 ;;
        2x1) run "$round" "$stage" 2x1 --threads 1 --nproc 2 ;;
      esac
    done
  done
done
