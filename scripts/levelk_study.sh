#!/usr/bin/env bash
# The level-k study (issue 9; the paper's Tables 2, 3 and 4 on our data): PDMS and every sub-score of ReWAM
# plan-and-refine per reasoning level 0..5, with and without refinement, per interaction-intensity group, next to
# the ego-only ablation and the baseline planners, on one scene file. One Markdown report.
#
#   scripts/levelk_study.sh SCENES.jsonl MODEL.pt OUT_DIR [TITLE]
#
# Runs (all with the same seed):
#   - ReWAM, K = 0..5 (level 0: no interaction), raw samples (`--solver none`) and refined (SOLVER, the planner's
#     default), through scripts/plan_eval.sh (its rows.tsv are kept in OUT_DIR/levels);
#   - ego-only: level 0 and `--worlds constant_velocity` (no sampled agents in refinement or selection),
#     raw and refined (OUT_DIR/ego-only);
#   - baselines through `rewam eval --planner`: constant_velocity, idm, pdm_closed, and the logged human trajectory.
# Writes OUT_DIR/report.md. Environment as plan_eval.sh (SOLVER, MODES, THREADS, SEED, EVERY, REWAM_BUILD_DIR),
# plus SKIP_RUNS=1 to only rebuild the report from the rows already in OUT_DIR.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
[[ $# -ge 3 ]] || { sed -n '2,16p' "$0" >&2; exit 2; }
scenes="$1" model="$2" out="$3" title="${4:-$(basename "$1")}"
rewam="${REWAM_BUILD_DIR:-$here/build}/bindings_cli/rewam"
solver="${SOLVER:-$("$rewam" plan --help | sed -n 's/.*or none; default \([a-z-]*\).*/\1/p' | head -1)}"
[[ -n "$solver" ]] || { echo "levelk_study: cannot tell the default solver; set SOLVER" >&2; exit 1; }
mkdir -p "$out"
if [[ -z "${SKIP_RUNS:-}" ]]; then
  LEVELS="0 1 2 3 4 5" VARIANTS="none $solver" SOLVER="$solver" "$here/scripts/plan_eval.sh" "$scenes" "$model" "$out/levels"
  LEVELS=0 VARIANTS="none $solver" SOLVER="$solver" EXTRA="--worlds constant_velocity" \
    "$here/scripts/plan_eval.sh" "$scenes" "$model" "$out/ego-only"
  for p in constant_velocity idm pdm_closed human; do
    "$rewam" eval "$out/levels/scenes.jsonl" --planner "$p" -o "$out/baseline-$p" > /dev/null
  done
fi

# Every result as one row: method, group, scenes, NC, DAC, DDC, TTC, EP, C, PDMS (x100).
all="$out/all.tsv"
{
  awk -F'\t' -v s="$solver" '{ r = ($2 == "none") ? "raw" : "refined (" s ")";
    printf "ReWAM level %s, %s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\n", $1, r, $3, $4, $5, $6, $7, $8, $9, $10, $11 }' \
    "$out/levels/rows.tsv"
  awk -F'\t' -v s="$solver" '{ r = ($2 == "none") ? "raw" : "refined (" s ")";
    printf "ego-only (level 0, constant-velocity agents), %s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\n", r, $3, $4, $5, $6, $7, $8, $9, $10, $11 }' \
    "$out/ego-only/rows.tsv"
  for p in constant_velocity idm pdm_closed human; do
    awk -F, -v p="$p" 'NR > 1 && ($1 == "all" || $1 == "group") {
      printf "%s\t%s\t%s\t%.3f\t%.3f\t%.3f\t%.3f\t%.3f\t%.3f\t%.2f\n", p, $2, $3, $6, $7, $8, $9, $10, $11, 100 * $13 }' \
      "$out/baseline-$p/summary.csv"
  done
} > "$all"

row() {  # group, then methods in order: "| method | NC | DAC | TTC | C | EP | DDC | PDMS |" (the paper's column order)
  local g="$1"; shift
  for m in "$@"; do
    awk -F'\t' -v m="$m" -v g="$g" '$1 == m && $2 == g {
      printf "| %s | %.2f | %.2f | %.2f | %.2f | %.2f | %.2f | %.2f |\n", m, 100*$4, 100*$5, 100*$7, 100*$9, 100*$8, 100*$6, $10 }' "$all"
  done
}
methods_levels=()
for k in 0 1 2 3 4 5; do methods_levels+=("ReWAM level $k, raw" "ReWAM level $k, refined ($solver)"); done
methods_base=("ego-only (level 0, constant-velocity agents), raw" "ego-only (level 0, constant-velocity agents), refined ($solver)"
  constant_velocity idm pdm_closed human)
count=$(grep -c . "$out/levels/scenes.jsonl")
{
  echo "# Level-k study: $title"
  echo
  echo "Command: \`SOLVER=$solver MODES=${MODES:-model} THREADS=${THREADS:-1} SEED=${SEED:-0} EVERY=${EVERY:-1} scripts/levelk_study.sh $*\`"
  echo
  echo "$count scenes; model $(basename "$model"); rewam commit $(git -C "$here" rev-parse --short=12 HEAD 2>/dev/null || echo unknown);"
  echo "host $(hostname), $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ //'); written $(date -u +%Y-%m-%dT%H:%MZ)."
  echo "NAVSIM v1.1 PDMS (x100) and sub-scores (% of scenes, EP and TTC as means), in the columns of the paper's tables."
  echo
  echo "## Per reasoning level (paper Table 2), all scenes"
  echo
  echo "| method | NC | DAC | TTC | Comfort | EP | DDC | PDMS |"
  echo "|---|---|---|---|---|---|---|---|"
  row all "${methods_levels[@]}" "${methods_base[@]}"
  echo
  echo "## PDMS per interaction-intensity group (paper Table 3)"
  echo
  echo "| group | scenes | ReWAM K=4 refined | ReWAM K=4 raw | ReWAM level 0 refined | ego-only refined | PDM-Closed | IDM | constant velocity | human |"
  echo "|---|---|---|---|---|---|---|---|---|---|"
  for g in None Weak Medium Strong Critical all; do
    awk -F'\t' -v g="$g" -v s="$solver" '
      $2 == g { v[$1] = $10; n = $3 }
      END {
        if (n == "") exit;
        split("ReWAM level 4, refined (" s ")|ReWAM level 4, raw|ReWAM level 0, refined (" s ")|" \
              "ego-only (level 0, constant-velocity agents), refined (" s ")|pdm_closed|idm|constant_velocity|human", c, "|");
        line = "| " g " | " n;
        for (i = 1; i <= 8; ++i) line = line " | " ((c[i] in v) ? sprintf("%.2f", v[c[i]]) : "-");
        print line " |" }' "$all"
  done
  echo
  echo "## Critical-interaction scenes (paper Table 4)"
  echo
  echo "| method | NC | DAC | TTC | Comfort | EP | DDC | PDMS |"
  echo "|---|---|---|---|---|---|---|---|"
  row Critical "ReWAM level 4, refined ($solver)" "ReWAM level 4, raw" "ReWAM level 1, refined ($solver)" \
    "ReWAM level 0, refined ($solver)" "${methods_base[@]}"
  echo
  echo "## Every group and level"
  echo
  echo "| method | group | scenes | NC | DAC | DDC | TTC | EP | C | PDMS |"
  echo "|---|---|---|---|---|---|---|---|---|---|"
  awk -F'\t' '$2 != "all" { printf "| %s | %s | %s | %s | %s | %s | %s | %s | %s | %s |\n", $1, $2, $3, $4, $5, $6, $7, $8, $9, $10 }' "$all" |
    sort -t'|' -k3,3 -s
} > "$out/report.md.tmp"
mv "$out/report.md.tmp" "$out/report.md"
echo "levelk_study: wrote $out/report.md" >&2
