#!/usr/bin/env bash
# Sets up a fresh machine (Debian packages, Release build) and runs the whole test suite with CTest, including the
# test that installs rewam and builds an outside project against the installed package.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build_dir="${REWAM_BUILD_DIR:-$here/build}"
REWAM_CMAKE_ARGS="${REWAM_CMAKE_ARGS:-} -DREWAM_WERROR=ON" "$here/scripts/setup.sh"
cd "$build_dir"
ctest --output-on-failure --timeout 900 -j "$(nproc)"
