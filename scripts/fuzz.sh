#!/usr/bin/env bash
# Builds the libFuzzer harnesses (clang, ASan + UBSan; own build dir) and runs one of them.
#
#   scripts/fuzz.sh NAME SECONDS [libFuzzer flags...]   NAME: scene, plans, commonroad or model
#   scripts/fuzz.sh build                               only build every harness
#   REWAM_FUZZ_BUILD_DIR=dir ...                        build somewhere else (default: build-fuzz)
#   REWAM_FUZZ_CXX=compiler ...                         the clang to build with (default: clang++-16, Debian's
#                                                       clang-16 and libclang-rt-16-dev from scripts/setup.sh)
#   REWAM_FUZZ_WORK=dir ...                             where the growing corpus and crash files go
#                                                       (default: build-fuzz/fuzz-NAME)
#
# The run starts from the committed seeds (tests/fuzz/corpus/NAME/) plus what earlier runs added to the work
# corpus, stops after SECONDS, and exits non-zero when libFuzzer found a crash, a sanitizer report, an uncaught
# exception other than rewam::Error, a timeout (-timeout, 10 s per input) or a memory blow-up (-rss_limit_mb);
# the offending input is written to the work dir as crash-*, timeout-*, leak-* or oom-*.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build_dir="${REWAM_FUZZ_BUILD_DIR:-$here/build-fuzz}"
name="${1:?usage: scripts/fuzz.sh NAME SECONDS [libFuzzer flags] (NAME: scene plans commonroad model) or build}"
names=(scene plans commonroad model)

launcher=()
if command -v ccache >/dev/null 2>&1; then
  export CCACHE_BASEDIR="${CCACHE_BASEDIR:-$here}"
  launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
fi
cxx="${REWAM_FUZZ_CXX:-clang++-16}"
command -v "$cxx" >/dev/null 2>&1 ||
  { echo "fuzz.sh: no $cxx (scripts/setup.sh installs clang-16; or set REWAM_FUZZ_CXX)" >&2; exit 2; }
cxx="$(command -v "$cxx")"
# A build dir configured with another compiler is configured afresh (CMake cannot switch compilers in place).
if [[ -f "$build_dir/CMakeCache.txt" ]] &&
   ! grep -qx "CMAKE_CXX_COMPILER:[A-Z]*=$cxx" "$build_dir/CMakeCache.txt"; then
  echo "fuzz.sh: $build_dir was configured with another compiler; configuring it afresh with $cxx" >&2
  rm -rf "$build_dir/CMakeCache.txt" "$build_dir/CMakeFiles"
fi
# Static libraries: one instrumented binary per harness. Only the harnesses and what they link get built.
cmake -S "$here" -B "$build_dir" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo "${launcher[@]}" \
  -DCMAKE_CXX_COMPILER="$cxx" -DBUILD_SHARED_LIBS=OFF \
  -DREWAM_BUILD_FUZZERS=ON -DREWAM_BUILD_TESTS=OFF -DREWAM_BUILD_BENCHMARKS=OFF >/dev/null
if [[ "$name" == build ]]; then
  cmake --build "$build_dir" --parallel "$(nproc)" --target "${names[@]/#/fuzz_}"
  exit 0
fi
[[ " ${names[*]} " == *" $name "* ]] || { echo "fuzz.sh: unknown harness '$name' (${names[*]})" >&2; exit 2; }
seconds="${2:?usage: scripts/fuzz.sh NAME SECONDS}"
shift 2
cmake --build "$build_dir" --parallel "$(nproc)" --target "fuzz_$name"

work="${REWAM_FUZZ_WORK:-$build_dir/fuzz-$name}"
mkdir -p "$work/corpus"
# libtorch and OpenBLAS keep process-lifetime allocations; LeakSanitizer skips those (scripts/lsan.supp).
export ASAN_OPTIONS="${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1}"
export LSAN_OPTIONS="${LSAN_OPTIONS:-suppressions=$here/scripts/lsan.supp:print_suppressions=0}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}"
if [[ "$name" == model ]]; then source "$here/scripts/blas_env.sh"; fi
cd "$work"
exec "$build_dir/tests/fuzz/fuzz_$name" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=4096 \
  -artifact_prefix="$work/" -print_final_stats=1 "$@" "$work/corpus" "$here/tests/fuzz/corpus/$name"
