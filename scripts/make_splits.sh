#!/usr/bin/env bash
# Makes the standard synthetic splits (issue 3, data.md section 3) with `rewam generate`, by separate seeds:
#
#   train  20000 scenes  seed 1001   data/synthetic/train.jsonl
#   val     2000 scenes  seed 2002   data/synthetic/val.jsonl
#   test    2000 scenes  seed 3003   data/synthetic/test.jsonl
#
# each with the default family mix, plus <split>.scores.csv (interaction score and group of every scene) and
# <split>.log (counts, drops, group shares). The test split is checked to hold every family and every
# interaction-intensity group. The same seeds give the same bytes on every machine.
#
#   scripts/make_splits.sh                 uses build/bindings_cli/rewam
#   REWAM=path/to/rewam scripts/make_splits.sh
#   REWAM_JOBS=2 scripts/make_splits.sh    generate each split in 2 processes (--first/--count parts, joined in
#                                          order: the output is byte-identical to one process)
#   OUT=dir TRAIN=n VAL=n TEST=n ...       other place or sizes (the standard sizes are the defaults; 0 skips a
#                                          split; the test split, when OUT has one, is always checked)
#   STRESS=n ...                           also the stress split: the Strong and Critical scenes of n generated
#                                          with seed 4004 (`rewam generate --groups Strong,Critical`; n = 20000
#                                          gives 3178 scenes: 2477 Strong, 701 Critical; 3180 = 2330 + 850 before
#                                          the 2026-12-22 recalibration), stress.jsonl: enough of the rare groups
#                                          to tell refined from raw PDMS per group (docs/planning.md); not made by
#                                          default
# The outputs are large (about 40 kB a scene) and are not committed.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
rewam="${REWAM:-$here/build/bindings_cli/rewam}"
out="${OUT:-$here/data/synthetic}"
jobs="${REWAM_JOBS:-1}"
[[ -x "$rewam" ]] || { echo "make_splits: no rewam binary at $rewam (build first, or set REWAM)" >&2; exit 1; }
mkdir -p "$out"

split() {  # name count seed [more rewam generate options]
  local name=$1 count=$2 seed=$3
  shift 3
  local per=$(((count + jobs - 1) / jobs)) pids=() parts=() csvs=()
  if ((count <= 0)); then
    echo "make_splits: $name: skipped (0 scenes asked)"
    return
  fi
  echo "make_splits: $name: $count scenes, seed $seed, $jobs process(es)"
  for ((j = 0; j < jobs; j++)); do
    local first=$((j * per)) n=$per
    ((first >= count)) && break
    ((first + n > count)) && n=$((count - first))
    "$rewam" generate --count "$n" --first "$first" --seed "$seed" -o "$out/$name.part$j.jsonl" \
      --scores-csv "$out/$name.part$j.csv" "$@" > "$out/$name.part$j.log" &
    pids+=($!)
    parts+=("$out/$name.part$j.jsonl")
    csvs+=("$out/$name.part$j.csv")
  done
  for p in "${pids[@]}"; do wait "$p"; done
  cat "${parts[@]}" > "$out/$name.jsonl.tmp" && mv "$out/$name.jsonl.tmp" "$out/$name.jsonl"
  { head -n 1 "${csvs[0]}"; for c in "${csvs[@]}"; do tail -n +2 "$c"; done; } > "$out/$name.scores.csv"
  cat "$out/$name".part*.log > "$out/$name.log"
  rm -f "${parts[@]}" "${csvs[@]}" "$out/$name".part*.log
  # Group shares over the whole split (the per-part logs have their own).
  awk -F, 'NR > 1 { n++; g[$4]++ } END { printf "make_splits: %s: %d scenes:", FILENAME, n;
           split("None Weak Medium Strong Critical", names, " ");
           for (i = 1; i <= 5; i++) printf " %s %.1f%%", names[i], 100 * g[names[i]] / (n ? n : 1); print "" }' \
    "$out/$name.scores.csv" | tee -a "$out/$name.log"
}

split train "${TRAIN:-20000}" 1001
split val "${VAL:-2000}" 2002
split test "${TEST:-2000}" 3003
split stress "${STRESS:-0}" 4004 --groups Strong,Critical

# Every family and every group must be present in the test split (when there is one: TEST=0 with no earlier test
# split in OUT skips the check).
if [[ ! -f "$out/test.scores.csv" ]]; then
  echo "make_splits: done; no test split in $out (TEST=0), so the family and group check is skipped"
  exit 0
fi
missing=$(awk -F, 'NR > 1 { f[$2]++; g[$4]++ } END {
  n = split("car_following narrow_road unprotected_left four_way merge pedestrian_crossing", fs, " ");
  for (i = 1; i <= n; i++) if (!(fs[i] in f)) print "family " fs[i];
  n = split("None Weak Medium Strong Critical", gs, " ");
  for (i = 1; i <= n; i++) if (!(gs[i] in g)) print "group " gs[i] }' "$out/test.scores.csv")
if [[ -n "$missing" ]]; then
  echo "make_splits: the test split lacks: $missing" >&2
  exit 1
fi
echo "make_splits: done; test split has every family and group"
