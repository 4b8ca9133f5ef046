#!/usr/bin/env bash
# AddressSanitizer + UndefinedBehaviorSanitizer build of the whole project and its test suite (gcc, like the
# Debian libtorch it links), in its own build directory, then the full CTest suite under the sanitizers.
#
#   scripts/sanitize.sh                 configure + build build-asan/, run every test
#   scripts/sanitize.sh -R Scene        extra arguments go to ctest
#   REWAM_BUILD_DIR=dir ...             build somewhere else (default: build-asan)
#
# Any ASan report (heap/stack overflow, use after free, leak) or UBSan report (signed overflow, misaligned or null
# access, bad shift, ...) aborts the test that triggered it, so the suite fails. Leaks: LeakSanitizer runs with the
# suppressions in scripts/lsan.supp (allocations libtorch and OpenBLAS keep for the whole process).
# install_and_consume is excluded: it builds an outside, unsanitized program against the installed libraries,
# which cannot load the ASan runtime late; so are the Python tests (below).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build_dir="${REWAM_BUILD_DIR:-$here/build-asan}"

launcher=()
if command -v ccache >/dev/null 2>&1; then
  export CCACHE_BASEDIR="${CCACHE_BASEDIR:-$here}"
  launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
fi
san="-fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer"
# -O1 -g1: line numbers in the reports, a build about as fast as Release; assertions stay on (no NDEBUG).
# -Wno-maybe-uninitialized: with -fsanitize GCC's flow analysis reports false positives in libstdc++ (std::regex's
# std::function members, GCC 12), which -Werror would turn into a failed build (GCC's manual, Instrumentation
# Options: sanitizers raise the rate of false -Wmaybe-uninitialized warnings). The Release build keeps it.
cmake -S "$here" -B "$build_dir" -G Ninja -DCMAKE_BUILD_TYPE=Sanitize "${launcher[@]}" \
  -DCMAKE_CXX_COMPILER=g++ \
  -DCMAKE_CXX_FLAGS_SANITIZE="-O1 -g1 $san -Wno-maybe-uninitialized" \
  -DCMAKE_EXE_LINKER_FLAGS_SANITIZE="$san" -DCMAKE_SHARED_LINKER_FLAGS_SANITIZE="$san" \
  -DCMAKE_MODULE_LINKER_FLAGS_SANITIZE="$san" -DREWAM_WERROR=ON ${REWAM_CMAKE_ARGS:-}
cmake --build "$build_dir" --parallel "$(nproc)"

export ASAN_OPTIONS="${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1:strict_string_checks=1:detect_stack_use_after_return=1:check_initialization_order=1}"
export LSAN_OPTIONS="${LSAN_OPTIONS:-suppressions=$here/scripts/lsan.supp:print_suppressions=0}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}"
cd "$build_dir"
# python_test_*: the interpreter is not instrumented, so the ASan-built module cannot be loaded into it (the ASan
# runtime must come first in the process); the module's C++ is the libraries the rest of the suite runs.
# tls_scan_crash: in these two Ipopt tests LeakSanitizer's exit-time tracer crashes (signal 11) in the sanitizer
# runtime's __tls_get_addr interceptor, a bug of GCC <= 13 and LLVM <= 16: it takes a dynamic TLS block that happens
# to start at the offset of glibc 2.19's TLS header within its page for such a header and reads a bogus range from
# it (Mudlet's PR #9930 describes the mechanism; the two tests load the dlopen'ed LDL^T module, which has
# thread-local storage, i.e. a dynamic TLS block; with intercept_tls_get_addr=0 both finish their leak check with no
# report, with the default they crash, every run). They run again below with intercept_tls_get_addr=0: LeakSanitizer then scans the
# static TLS and the stacks but not dynamic TLS blocks, which can only add leak reports, so that check is stricter.
tls_scan_crash='Backends/(ComfortRepair.EveryLimitBreakingInputComesBackComfortable|LeadWeight.KeepsAnAbruptStopFromBeingOverrun)/ipopt'
status=0
ctest --output-on-failure --timeout 3600 -j "$(nproc)" -E "^(install_and_consume|python_test_.*|$tls_scan_crash)( |\$)" \
  "$@" || status=$?
if [[ $# -eq 0 ]]; then  # (with a selection of tests of their own, the caller's arguments decide alone)
  LSAN_OPTIONS="$LSAN_OPTIONS:intercept_tls_get_addr=0" ctest --output-on-failure --timeout 3600 -R "^($tls_scan_crash)( |\$)" ||
    status=$?
fi
exit "$status"
