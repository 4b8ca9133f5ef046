// Small statistics helpers shared by the reporting benchmark programs.
#pragma once

#include <algorithm>
#include <cmath>
#include <vector>

namespace rewam::bench {

// Linear-interpolated quantile q in [0, 1] of v (NaN when empty), as numpy's default.
inline double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  const double pos = q * static_cast<double>(v.size() - 1);
  const size_t lo = static_cast<size_t>(std::floor(pos));
  const size_t hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (pos - static_cast<double>(lo)) * (v[hi] - v[lo]);
}

}  // namespace rewam::bench
