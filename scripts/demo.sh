#!/usr/bin/env bash
# The main job on bundled data: set up, import the bundled CommonRoad recordings into scenes, summarise them and
# render a few as SVG into out/demo/ (open out/demo/pictures/index.html).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build_dir="${REWAM_BUILD_DIR:-$here/build}"
out="${REWAM_DEMO_OUT:-$here/out/demo}"
"$here/scripts/setup.sh"
rewam="$build_dir/bindings_cli/rewam"
mkdir -p "$out"
"$rewam" import commonroad "$here"/data/commonroad-fixtures/*.xml -o "$out/scenes.jsonl"
"$rewam" info "$out/scenes.jsonl" | tee "$out/info.txt"
"$rewam" render "$out/scenes.jsonl" --first 6 -o "$out/pictures"
echo "demo: open $out/pictures/index.html"
