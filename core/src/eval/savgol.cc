#include "rewam/core/eval/savgol.h"

#include <Eigen/Dense>
#include <cmath>
#include <map>
#include <mutex>
#include <string>
#include <tuple>

#include "rewam/core/error.h"

namespace rewam::eval {
namespace {

// Row vector c (length w) such that c . window_samples = d-th derivative at abscissa `at` of the
// least-squares polynomial of order p fitted to the samples at abscissae 0..w-1.
Eigen::RowVectorXd FitWeights(int w, int p, int d, double at) {
  // Centre the abscissae on `at` for conditioning: the derivative at 0 of a polynomial in (t - at) is d! *
  // c_d.
  Eigen::MatrixXd v(w, p + 1);
  for (int j = 0; j < w; ++j) {
    const double t = static_cast<double>(j) - at;
    double tk = 1.0;
    for (int k = 0; k <= p; ++k) {
      v(j, k) = tk;
      tk *= t;
    }
  }
  // Least squares coefficients a = pinv(V) y; row d of pinv(V) times d!.
  const Eigen::MatrixXd pinv = v.completeOrthogonalDecomposition().pseudoInverse();
  double factorial = 1.0;
  for (int k = 2; k <= d; ++k) factorial *= k;
  if (d > p) return Eigen::RowVectorXd::Zero(w);
  return factorial * pinv.row(d);
}

}  // namespace

Eigen::MatrixXd SavgolMatrix(int n, const SavgolSpec& spec) {
  const int w = spec.window, p = spec.poly_order, d = spec.deriv;
  if (w < 1 || w > n)
    throw Error("savgol: window " + std::to_string(w) + " must be in [1, n = " + std::to_string(n) + "]");
  if (p < 0 || p >= w) throw Error("savgol: poly_order must be in [0, window)");
  if (d < 0) throw Error("savgol: deriv must be >= 0");
  if (!(spec.delta > 0.0) || !std::isfinite(spec.delta))
    throw Error("savgol: delta must be positive and finite");
  const double scale = 1.0 / std::pow(spec.delta, d);
  Eigen::MatrixXd s = Eigen::MatrixXd::Zero(n, n);
  const int half = w / 2;
  const int left = (w - 1) / 2;
  const Eigen::RowVectorXd interior = FitWeights(w, p, d, 0.5 * (w - 1)) * scale;
  for (int i = 0; i < n; ++i) {
    if (i < half) {
      s.block(i, 0, 1, w) = FitWeights(w, p, d, i) * scale;
    } else if (i >= n - half) {
      s.block(i, n - w, 1, w) = FitWeights(w, p, d, i - (n - w)) * scale;
    } else {
      s.block(i, i - left, 1, w) = interior;
    }
  }
  return s;
}

const Eigen::MatrixXd& CachedSavgolMatrix(int n, const SavgolSpec& spec) {
  using Key = std::tuple<int, int, int, int, double>;
  static std::map<Key, Eigen::MatrixXd> cache;
  static std::mutex mutex;
  const Key key{n, spec.window, spec.poly_order, spec.deriv, spec.delta};
  std::lock_guard<std::mutex> lock(mutex);
  auto it = cache.find(key);
  if (it == cache.end()) it = cache.emplace(key, SavgolMatrix(n, spec)).first;
  return it->second;  // std::map never moves its nodes
}

std::vector<double> SavgolFilter(const std::vector<double>& x, const SavgolSpec& spec) {
  const int n = static_cast<int>(x.size());
  const Eigen::MatrixXd s = SavgolMatrix(n, spec);
  const Eigen::VectorXd y = s * Eigen::Map<const Eigen::VectorXd>(x.data(), n);
  return {y.data(), y.data() + n};
}

double RoundDecimals(double x, int decimals) {
  // 10^d for d <= 22 is exact in a double, the value std::pow returns; a table spares the pow call (about a tenth
  // of the comfort check, which the refiner's verification runs several times per trajectory).
  static constexpr double kPow10[] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,  1e8,  1e9,  1e10, 1e11,
                                      1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};
  const double f = decimals >= 0 && decimals <= 22 ? kPow10[decimals] : std::pow(10.0, decimals);
  return std::nearbyint(x * f) / f;
}

}  // namespace rewam::eval
