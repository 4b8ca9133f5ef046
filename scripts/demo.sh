#!/usr/bin/env bash
# The main job on bundled data: set up, import the bundled CommonRoad recordings into scenes, summarise them and
# render a few as SVG into out/demo/ (open out/demo/index.html).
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
{
  echo '<!doctype html><meta charset="utf-8"><title>rewam demo</title><h1>rewam: imported scenes</h1><pre>'
  sed 's/&/\&amp;/g; s/</\&lt;/g' "$out/info.txt"
  echo '</pre>'
  for f in "$out"/pictures/*.svg; do echo "<p><img src=\"pictures/$(basename "$f")\" width=\"900\"></p>"; done
} > "$out/index.html"
echo "demo: wrote $out/index.html"
