#!/usr/bin/env bash
# Opens an HTML report page in a real browser (Debian's headless Chromium) and takes a screenshot, to check that the
# page and its SVG pictures render. Installs chromium when it is missing (root or sudo).
#
#   scripts/check_page_in_browser.sh out/demo/pictures/index.html [screenshot.png]
set -euo pipefail
page="$(realpath "$1")"
shot="${2:-${page%.html}.png}"
if ! command -v chromium >/dev/null 2>&1; then
  sudo_cmd=(); [[ $(id -u) -ne 0 ]] && sudo_cmd=(sudo)
  "${sudo_cmd[@]}" apt-get update -qq
  DEBIAN_FRONTEND=noninteractive "${sudo_cmd[@]}" apt-get install -y -qq --no-install-recommends chromium
fi
profile="$(mktemp -d)"
trap 'rm -rf "$profile"' EXIT
timeout 120 chromium --headless --no-sandbox --disable-gpu --disable-quic --no-first-run \
  --disable-background-networking --disable-component-update --disable-sync --user-data-dir="$profile" \
  --window-size=1400,2000 --screenshot="$shot" "file://$page" >/dev/null 2>&1
size=$(stat -c %s "$shot")
if (( size < 20000 )); then
  echo "check_page_in_browser: $shot is only $size bytes: the page did not render" >&2
  exit 1
fi
echo "check_page_in_browser: $page rendered ($shot, $size bytes)"
