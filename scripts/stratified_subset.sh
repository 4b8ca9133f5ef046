#!/usr/bin/env bash
# The first N scenes of each interaction-intensity group of a split, in file order (the subsets of the level-k
# study, benchmarks/results/levelk-*.md):
#
#   scripts/stratified_subset.sh data/synthetic/test.jsonl data/synthetic/test.scores.csv 50 out/test-strat250.jsonl
#
# SCORES is the split's scores CSV (scripts/make_splits.sh; columns id, family, score, group, ...).
set -euo pipefail
[[ $# -eq 4 ]] || { sed -n '2,7p' "$0" >&2; exit 2; }
scenes="$1" scores="$2" n="$3" out="$4"
# The scores CSV lists the scenes in file order (one row per scene); each kept line is checked to hold its id.
awk -F, -v n="$n" 'NR == FNR { if (FNR > 1) { id[FNR - 1] = $1; if (++seen[$4] <= n) keep[FNR - 1] = 1 } next }
  FNR in keep { if (index($0, "\"id\":\"" id[FNR] "\"") == 0) { print "stratified_subset: line " FNR " of " FILENAME \
      " is not scene " id[FNR] " (scores and scenes out of step)" > "/dev/stderr"; exit 1 } print }' \
  "$scores" "$scenes" > "$out.tmp"
mv "$out.tmp" "$out"
echo "stratified_subset: $(grep -c . "$out") scenes -> $out" >&2
