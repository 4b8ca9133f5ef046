#!/usr/bin/env bash
# The baseline table: `rewam eval` of the four baseline planners (human, constant_velocity, idm, pdm_closed) on one
# scene file, then one Markdown table with every sub-score and PDMS per planner x interaction group
# (OUT_DIR/table.md; each planner's report in OUT_DIR/<planner>/).
#
#   scripts/baseline_table.sh SCENES.jsonl [OUT_DIR]
# Environment: PLANNERS ("human constant_velocity idm pdm_closed"), EVAL_OPTS (more `rewam eval` options),
# REWAM_BUILD_DIR (build).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
[[ $# -ge 1 ]] || { sed -n '2,8p' "$0" >&2; exit 2; }
scenes="$1"
out="${2:-$here/out/baselines}"
rewam="${REWAM_BUILD_DIR:-$here/build}/bindings_cli/rewam"
planners="${PLANNERS:-human constant_velocity idm pdm_closed}"
# shellcheck disable=SC2206
eval_opts=(${EVAL_OPTS:-})
mkdir -p "$out"
rows="$out/rows.tsv"
: > "$rows"
for p in $planners; do
  start=$(date +%s.%N)
  "$rewam" eval "$scenes" --planner "$p" "${eval_opts[@]}" -o "$out/$p" > "$out/$p.log"
  secs=$(awk -v a="$start" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }')
  # summary.csv: by,value,scenes,invalid,share,nc,dac,ddc,ttc,ep,comfort,progress_m,pdms
  awk -F, -v p="$p" 'NR > 1 && ($1 == "all" || $1 == "group") {
       printf "%s\t%s\t%s\t%s\t%.1f\t%.4f\t%.4f\t%.4f\t%.4f\t%.4f\t%.4f\t%.2f\n", p, $2, $3, $4, 100 * $5, $6, $7, $8, $9, $10, $11, 100 * $13
     }' "$out/$p/summary.csv" >> "$rows"
  echo "baseline_table: $p: $(awk -F'\t' -v p="$p" '$1 == p && $2 == "all" { print "PDMS", $12 }' "$rows") ($secs s)" >&2
done
order="all None Weak Medium Strong Critical unknown"
{
  echo "# baseline planners per interaction group ($(basename "$scenes"), $(grep -c . "$scenes") scenes)"
  echo
  echo "Command: scripts/baseline_table.sh $* (PLANNERS='$planners' EVAL_OPTS='${EVAL_OPTS:-}')."
  echo "PDMS x100; sub-scores are means in [0, 1] over the valid scenes; share = the group's share of the scenes (%)."
  echo
  echo "| planner | group | scenes | invalid | share % | NC | DAC | DDC | TTC | EP | C | PDMS |"
  echo "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
  for g in $order; do
    for p in $planners; do
      awk -F'\t' -v p="$p" -v g="$g" '$1 == p && $2 == g {
        printf "| %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s |\n", $1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12 }' "$rows"
    done
  done
} > "$out/table.md"
cat "$out/table.md"
