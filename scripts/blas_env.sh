# Sourced by the scripts that run the model: use the serial OpenBLAS (Debian's default BLAS here is ATLAS, several
# times slower on the model's small products), and, on CPUs with AVX-512 that OpenBLAS 0.3.21 does not recognise
# (it then falls back to its generic kernels), its SkylakeX kernels (docs/model-config.md). An OPENBLAS_CORETYPE
# already set by the user is kept; without AVX-512 nothing is forced.
# The serial OpenBLAS is also preloaded: Debian's Ceres links ATLAS's libf77blas, whose sgemm_ otherwise wins the
# symbol lookup in every program that links both the solvers and the model (rewam, bench_plan, bench_hotpaths) and
# makes the model's products 2-3x slower (measured: a planning call 226 ms -> 74 ms). Ceres and Ipopt then use the
# same OpenBLAS, with the same BLAS/LAPACK interface.
# Known cost: OpenBLAS's dasum depends on how its input is aligned, and Ipopt's 1-norms call it, so with this
# preload an Ipopt refinement is not bit-for-bit repeatable from one call to the next (4-10 of 40 bench_refine
# trajectories differed between their first and second run; 0 without the preload, or with a plain-loop dasum
# preloaded in front of it; docs/solvers.md). Ceres is unaffected. Refiner-only runs (bench_refine, rewam refine)
# do not need this file.
export LD_LIBRARY_PATH="/usr/lib/x86_64-linux-gnu/openblas-serial${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
if [[ -z "${OPENBLAS_CORETYPE:-}" ]] && grep -qw avx512f /proc/cpuinfo 2>/dev/null; then
  export OPENBLAS_CORETYPE=SkylakeX
fi
openblas="/usr/lib/x86_64-linux-gnu/openblas-serial/libopenblas.so.0"
if [[ -e "$openblas" && ":${LD_PRELOAD:-}:" != *":$openblas:"* ]]; then
  export LD_PRELOAD="$openblas${LD_PRELOAD:+:$LD_PRELOAD}"
fi
