# Sourced by the scripts that run the model: use the serial OpenBLAS (Debian's default BLAS here is ATLAS, several
# times slower on the model's small products), and, on CPUs with AVX-512 that OpenBLAS 0.3.21 does not recognise
# (it then falls back to its generic kernels), its SkylakeX kernels (docs/model-config.md). An OPENBLAS_CORETYPE
# already set by the user is kept; without AVX-512 nothing is forced.
export LD_LIBRARY_PATH="/usr/lib/x86_64-linux-gnu/openblas-serial${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
if [[ -z "${OPENBLAS_CORETYPE:-}" ]] && grep -qw avx512f /proc/cpuinfo 2>/dev/null; then
  export OPENBLAS_CORETYPE=SkylakeX
fi
