// rewam/core/eval/savgol.h: the Savitzky-Golay filter exactly as scipy.signal.savgol_filter(mode="interp")
// computes it (SciPy 1.10, the behaviour NAVSIM's comfort metric relies on; pdms.md section 4).
//
// For a window of w samples and polynomial order p, let pos = (w - 1) / 2 (3.5 for w = 8, 2 for w = 5).
// - Interior output i (w/2 <= i < n - w/2, integer division): fit the polynomial of order p by least squares
// to
//   the samples x[i - floor((w-1)/2) .. i - floor((w-1)/2) + w - 1] at abscissae 0..w-1 and evaluate its d-th
//   derivative at pos (for even w that is the point halfway between samples i and i+1).
// - Edge outputs i < w/2: the fit to the first w samples evaluated at abscissa i; outputs i >= n - w/2: the
// fit to
//   the last w samples evaluated at abscissa i - (n - w).
// - The d-th derivative is divided by delta^d.
// The filter is linear, y = S x, so SavgolMatrix builds S (n x n) once and filtering is a matrix-vector
// product. Hand-written because no installed C++ library reproduces SciPy's edge handling; the golden test
// (tests/core/eval/savgol_test.cc, data from scripts/make_savgol_golden.py) checks it against SciPy itself.
#pragma once

#include <Eigen/Core>
#include <vector>

namespace rewam::eval {

struct SavgolSpec {
  int window = 5;
  int poly_order = 2;
  int deriv = 0;
  double delta = 1.0;
};

// S such that S * x equals savgol_filter(x, window, poly_order, deriv, delta, mode="interp") for n samples.
// Throws rewam::Error when window > n, poly_order >= window, or a value is out of range.
[[nodiscard]] Eigen::MatrixXd SavgolMatrix(int n, const SavgolSpec& spec);
// The same matrix, built once per (n, spec) per process and shared (thread-safe; the reference stays valid):
// for callers that need it again and again (the comfort check, every refinement problem's fitted-acceleration
// rows). Building one costs a pseudo-inverse per edge row.
[[nodiscard]] const Eigen::MatrixXd& CachedSavgolMatrix(int n, const SavgolSpec& spec);
[[nodiscard]] std::vector<double> SavgolFilter(const std::vector<double>& x, const SavgolSpec& spec);

// numpy.round(x, decimals): scale, round half to even, unscale.
[[nodiscard]] double RoundDecimals(double x, int decimals);

}  // namespace rewam::eval
