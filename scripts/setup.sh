#!/usr/bin/env bash
# Fresh-machine setup for rewam: installs every Debian package the project needs and builds it in Release.
# Idempotent: re-running skips what is installed and rebuilds incrementally.
#
#   scripts/setup.sh            install packages, configure and build into build/
#   REWAM_SKIP_APT=1 ...        skip the package step (packages already present)
#   REWAM_BUILD_DIR=dir ...     build somewhere else (default: build)
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build_dir="${REWAM_BUILD_DIR:-$here/build}"

packages=(
  build-essential cmake ninja-build ccache pkg-config git
  libeigen3-dev libceres-dev coinor-libipopt-dev libnlopt-dev libnlopt-cxx-dev
  libtorch-dev libgloo-dev libzip-dev zlib1g-dev libopenblas0-serial
  libboost-dev libpugixml-dev nlohmann-json3-dev libcli11-dev
  libgtest-dev libgmock-dev googletest libbenchmark-dev
  python3-scipy python3-numpy
  python3-dev pybind11-dev python3-pytest python3-matplotlib
  clang-16 libclang-rt-16-dev clang-format
)

if [[ "${REWAM_SKIP_APT:-0}" != "1" ]]; then
  missing=()
  for p in "${packages[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  if ((${#missing[@]})); then
    echo "setup: installing ${missing[*]}"
    sudo_cmd=()
    [[ $(id -u) -ne 0 ]] && sudo_cmd=(sudo)
    "${sudo_cmd[@]}" apt-get update -qq
    DEBIAN_FRONTEND=noninteractive "${sudo_cmd[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}"
  else
    echo "setup: all Debian packages present"
  fi
fi

launcher=()
if command -v ccache >/dev/null 2>&1; then
  # Paths below the project become relative, so checkouts in other folders share cache entries.
  export CCACHE_BASEDIR="${CCACHE_BASEDIR:-$here}"
  launcher=(-DCMAKE_C_COMPILER_LAUNCHER=ccache -DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
fi
generator=()
if command -v ninja >/dev/null 2>&1 && [[ ! -f "$build_dir/Makefile" ]]; then generator=(-G Ninja); fi

cmake -S "$here" -B "$build_dir" "${generator[@]}" -DCMAKE_BUILD_TYPE=Release "${launcher[@]}" \
  -DCMAKE_INSTALL_PREFIX="$build_dir/install" ${REWAM_CMAKE_ARGS:-}
cmake --build "$build_dir" --parallel "$(nproc)"
