#!/usr/bin/env bash
# Per-level evaluation of plan-and-refine: for each level K (default 1..5) and with / without refinement
# (`--solver none` vs the solver), `rewam plan` + `rewam eval` on a scene file, then one Markdown table with PDMS and
# every sub-score per level x refinement x interaction group (out/plan-eval/table.md by default).
#
#   scripts/plan_eval.sh SCENES.jsonl MODEL.pt [OUT_DIR]
# Environment: LEVELS ("1 2 3 4 5"), SOLVER (default: the planner's, kDefaultPlanSolver in planner.h), MODES (the model's), THREADS (1),
# VARIANTS (default "none SOLVER": the refinement settings to run),
# SEED (0), EVERY (take every N-th scene of SCENES, 1 = all), EXTRA (more `rewam plan` options),
# REWAM_BUILD_DIR (build).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
[[ $# -ge 2 ]] || { sed -n '2,9p' "$0" >&2; exit 2; }
scenes="$1"
model="$2"
out="${3:-$here/out/plan-eval}"
rewam="${REWAM_BUILD_DIR:-$here/build}/bindings_cli/rewam"
levels="${LEVELS:-1 2 3 4 5}"
solver="${SOLVER:-}"
every="${EVERY:-1}"
plan_opts=(--threads "${THREADS:-1}" --seed "${SEED:-0}")
[[ -n "${MODES:-}" ]] && plan_opts+=(--modes "$MODES")
# shellcheck disable=SC2206
[[ -n "${EXTRA:-}" ]] && plan_opts+=(${EXTRA})
source "$here/scripts/blas_env.sh"

mkdir -p "$out"
subset="$out/scenes.jsonl"
awk -v n="$every" '(NR - 1) % n == 0' "$scenes" > "$subset.tmp" && mv "$subset.tmp" "$subset"
count=$(grep -c . "$subset")
[[ -n "$solver" ]] || solver=$("$rewam" plan --help | sed -n 's/.*or none; default \([a-z-]*\).*/\1/p' | head -1)
[[ -n "$solver" ]] || { echo "plan_eval: cannot tell the default solver; set SOLVER" >&2; exit 1; }

rows="$out/rows.tsv"
touch "$rows"  # rows of earlier runs into the same OUT_DIR are kept unless re-run below
for k in $levels; do
  for refine in ${VARIANTS:-none $solver}; do
    name="K$k-$refine"
    start=$(date +%s.%N)
    "$rewam" plan "$subset" --model "$model" --levels "$k" --solver "$refine" "${plan_opts[@]}" \
      -o "$out/$name.plans.jsonl" --details "$out/$name.details.jsonl" > "$out/$name.plan.log"
    secs=$(awk -v a="$start" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }')
    "$rewam" eval "$subset" --plans "$out/$name.plans.jsonl" -o "$out/$name.report" > /dev/null
    # summary.csv: by,value,scenes,invalid,share,nc,dac,ddc,ttc,ep,comfort,progress_m,pdms
    awk -F'\t' -v k="$k" -v r="$refine" '!($1 == k && $2 == r)' "$rows" > "$rows.tmp" && mv "$rows.tmp" "$rows"
    awk -F, -v k="$k" -v r="$refine" -v s="$secs" -v n="$count" \
      'NR > 1 && ($1 == "all" || $1 == "group") {
         printf "%s\t%s\t%s\t%s\t%.3f\t%.3f\t%.3f\t%.3f\t%.3f\t%.3f\t%.2f\t%.3f\n", k, r, $2, $3, $6, $7, $8, $9, $10, $11, 100 * $13, s / n
       }' "$out/$name.report/summary.csv" >> "$rows"
    echo "plan_eval: K=$k solver=$refine: $(grep -E '^all ' "$out/$name.report/summary.md" | awk '{print "PDMS", $NF}') ($secs s)" >&2
  done
done

{
  echo "# plan-and-refine per level ($(basename "$scenes"), $count scenes, model $(basename "$model"))"
  echo
  echo "Command: scripts/plan_eval.sh $* (LEVELS='$levels' SOLVER=$solver MODES=${MODES:-model} THREADS=${THREADS:-1} EVERY=$every)."
  echo "PDMS x100; sub-scores are means in [0, 1]; s/scene is the wall time of \`rewam plan\` per scene."
  echo
  echo "| K | refinement | group | scenes | NC | DAC | DDC | TTC | EP | C | PDMS | s/scene |"
  echo "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
  sort -t$'\t' -k3,3 -s "$rows" | awk -F'\t' '$3 == "all"' | awk -F'\t' '{printf "| %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s |\n", $1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12}'
  awk -F'\t' '$3 != "all"' "$rows" | sort -t$'\t' -k3,3 -k1,1n -s |
    awk -F'\t' '{printf "| %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s |\n", $1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12}'
  # Refined minus raw, scene by scene, with a bootstrap interval (scripts/paired_delta.py): which group differences
  # a split of this size can tell from chance.
  header=--header
  for k in $levels; do
    for refine in ${VARIANTS:-none $solver}; do
      [[ "$refine" == none || ! -f "$out/K$k-none.report/scenes.csv" ]] && continue
      if [[ -n "$header" ]]; then
        echo
        echo "PDMS of $refine minus none, paired over scenes (x100; 95% percentile bootstrap interval, 2000 resamples):"
        echo
      fi
      python3 "$here/scripts/paired_delta.py" "$out/K$k-none.report/scenes.csv" "$out/K$k-$refine.report/scenes.csv" \
        --label "$k ($refine)" $header
      header=
    done
  done
} > "$out/table.md"
cat "$out/table.md"
