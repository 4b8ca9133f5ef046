#!/usr/bin/env bash
# The main job on bundled data: set up; import the bundled real recordings (data/ngsim-sample: NGSIM US-101,
# Lankershim and Peachtree in CommonRoad XML) into scenes; summarise them and the bundled synthetic sample; score the
# baseline planners (logged human, constant velocity, IDM, PDM-Closed) with the PDM Score on both; run ReWAM
# plan-and-refine with the shipped model (models/rewam-ngsim.pt) on a spread of scenes of both sets, raw
# (--solver none) and refined (the default solver), score the plans with `rewam eval` and draw the plans. Everything
# goes to out/demo/: open out/demo/index.html (the PDMS tables and bar charts, plan pictures of a few scenes).
#
# Environment: REWAM_MODEL (default models/rewam-ngsim.pt), REWAM_BUILD_DIR (build), REWAM_DEMO_OUT (out/demo),
# DEMO_MODES (8, the model's), DEMO_THREADS (2), DEMO_EVERY_REAL (3: every 3rd real scene for ReWAM),
# DEMO_EVERY_SYNTHETIC (1: every sample scene), DEMO_REAL (data/ngsim-sample: a folder of CommonRoad XML files).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build_dir="${REWAM_BUILD_DIR:-$here/build}"
out="${REWAM_DEMO_OUT:-$here/out/demo}"
model="${REWAM_MODEL:-$here/models/rewam-ngsim.pt}"
modes="${DEMO_MODES:-8}"
threads="${DEMO_THREADS:-2}"
"$here/scripts/setup.sh"
rewam="$build_dir/bindings_cli/rewam"
source "$here/scripts/blas_env.sh"
if [[ ! -f "$model" ]]; then
  echo "demo: no model at $model (the shipped model is models/rewam-ngsim.pt; set REWAM_MODEL to use another)" >&2
  exit 1
fi
mkdir -p "$out"
real="${DEMO_REAL:-$here/data/ngsim-sample}"
"$rewam" import commonroad "$real"/*.xml -o "$out/real.jsonl"
cp "$here/data/synthetic/sample.jsonl" "$out/synthetic.jsonl"
{
  for set in real synthetic; do
    "$rewam" info "$out/$set.jsonl"
    echo
    for planner in human constant_velocity idm pdm_closed; do
      "$rewam" eval "$out/$set.jsonl" --planner "$planner" -o "$out/eval/$set-$planner" > /dev/null
      printf '%-11s %-22s %s\n' "$set" "$planner" "$(grep -E '^all ' "$out/eval/$set-$planner/summary.md")"
    done
    echo
  done
} | tee "$out/summary.txt"
"$rewam" render "$out/real.jsonl" --first 6 -o "$out/pictures/real"
"$rewam" render "$out/synthetic.jsonl" --first 12 -o "$out/pictures/synthetic"

# ReWAM plan-and-refine on a spread of the scenes (every N-th), raw and refined; the same scenes for the baselines.
awk -v n="${DEMO_EVERY_REAL:-3}" '(NR - 1) % n == 0' "$out/real.jsonl" > "$out/plan-real.jsonl"
awk -v n="${DEMO_EVERY_SYNTHETIC:-1}" '(NR - 1) % n == 0' "$out/synthetic.jsonl" > "$out/plan-synthetic.jsonl"
mkdir -p "$out/plans"
{
  echo "ReWAM plan-and-refine, model $(basename "$model"), $modes modes (the model's levels); PDMS of the plans"
  printf '%-11s %-22s %-8s %-22s %6s %6s  %5s  %5s  %5s  %5s  %5s  %5s  %6s\n' set planner by value scenes share \
    NC DAC DDC TTC EP C PDMS
  for set in real synthetic; do
    scenes="$out/plan-$set.jsonl"
    echo
    echo "$set: $(grep -c . "$scenes") scenes"
    for planner in human constant_velocity idm pdm_closed; do
      "$rewam" eval "$scenes" --planner "$planner" -o "$out/eval/plan-$set-$planner" > /dev/null
      printf '%-11s %-22s %s\n' "$set" "$planner" "$(grep -E '^all ' "$out/eval/plan-$set-$planner/summary.md")"
    done
    for solver in none default; do
      opt=(); [[ $solver == none ]] && opt=(--solver none)
      name="rewam-$set-$solver"
      start=$(date +%s.%N)
      "$rewam" plan "$scenes" --model "$model" --modes "$modes" --threads "$threads" "${opt[@]}" \
        -o "$out/plans/$name.jsonl" --details "$out/plans/$name.details.jsonl" \
        --pictures "$out/pictures/$name" > "$out/plans/$name.log" 2>&1 ||
        { cat "$out/plans/$name.log" >&2; exit 1; }
      secs=$(awk -v a="$start" -v b="$(date +%s.%N)" 'BEGIN { printf "%.0f", b - a }')
      "$rewam" eval "$scenes" --plans "$out/plans/$name.jsonl" -o "$out/eval/$name" > /dev/null
      label="rewam (${solver/default/refined})"
      printf '%-11s %-22s %s   (%s s)\n' "$set" "$label" "$(grep -E '^all ' "$out/eval/$name/summary.md")" "$secs"
    done
  done
} | tee "$out/plan-summary.txt"

python3 "$here/scripts/demo_page.py" "$out" "real:Real traffic (NGSIM sample, $(grep -c . "$out/plan-real.jsonl") scenes)" \
  "synthetic:Synthetic interactive scenes ($(grep -c . "$out/plan-synthetic.jsonl") scenes)"
echo "demo: open $out/index.html"
