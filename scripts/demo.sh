#!/usr/bin/env bash
# The main job on bundled data (until plan-and-refine lands): set up; import the bundled CommonRoad recordings into
# scenes; summarise them and the bundled synthetic sample; score the baseline planners (logged human, constant
# velocity, IDM, PDM-Closed) with the PDM Score on both; render pictures. Everything goes to out/demo/
# (open out/demo/index.html).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build_dir="${REWAM_BUILD_DIR:-$here/build}"
out="${REWAM_DEMO_OUT:-$here/out/demo}"
"$here/scripts/setup.sh"
rewam="$build_dir/bindings_cli/rewam"
mkdir -p "$out"
"$rewam" import commonroad "$here"/data/commonroad-fixtures/*.xml -o "$out/commonroad.jsonl"
cp "$here/data/synthetic/sample.jsonl" "$out/synthetic.jsonl"
{
  for set in commonroad synthetic; do
    "$rewam" info "$out/$set.jsonl"
    echo
    for planner in human constant_velocity idm pdm_closed; do
      "$rewam" eval "$out/$set.jsonl" --planner "$planner" -o "$out/eval/$set-$planner" > /dev/null
      printf '%-11s %-18s %s\n' "$set" "$planner" "$(grep -E '^all ' "$out/eval/$set-$planner/summary.md")"
    done
    echo
  done
} | tee "$out/summary.txt"
"$rewam" render "$out/commonroad.jsonl" --first 4 -o "$out/pictures/commonroad"
"$rewam" render "$out/synthetic.jsonl" --first 12 -o "$out/pictures/synthetic"
{
  echo '<!doctype html><meta charset="utf-8"><title>rewam demo</title><body style="font-family:sans-serif">'
  echo '<h1>rewam: bundled data, baseline planners, PDM Score</h1><pre>'
  sed 's/&/\&amp;/g; s/</\&lt;/g' "$out/summary.txt"
  echo '</pre><p><a href="pictures/commonroad/index.html">CommonRoad fixture scenes</a> |'
  echo '<a href="pictures/synthetic/index.html">synthetic scenes</a></p></body>'
} > "$out/index.html"
echo "demo: open $out/index.html"
