#include "rewam/core/angles.h"

#include <cmath>

namespace rewam {

double WrapAngle(double angle) {
  const double wrapped = std::atan2(std::sin(angle), std::cos(angle));
  // atan2 returns [-pi, pi]; map -pi to pi so the range is (-pi, pi].
  return wrapped <= -kPi ? wrapped + kTwoPi : wrapped;
}

double AngleDiff(double a, double b) { return WrapAngle(a - b); }

std::vector<double> UnwrapAngles(const std::vector<double>& angles) {
  std::vector<double> out(angles);
  double offset = 0.0;
  for (size_t i = 1; i < angles.size(); ++i) {
    const double d = angles[i] - angles[i - 1];
    // numpy.unwrap: ddmod = mod(d + pi, 2pi) - pi, with ddmod = pi kept where d > 0.
    double dd = std::fmod(d + kPi, kTwoPi);
    if (dd < 0) dd += kTwoPi;
    dd -= kPi;
    if (dd == -kPi && d > 0) dd = kPi;
    if (std::abs(d) >= kPi) offset += dd - d;
    out[i] = angles[i] + offset;
  }
  return out;
}

std::vector<double> UnwrapPhase(const std::vector<double>& angles) {
  std::vector<double> out(angles);
  double shift = 0.0;
  for (size_t i = 1; i < angles.size(); ++i) {
    shift += std::nearbyint((angles[i] - angles[i - 1]) / kTwoPi);  // numpy round: half to even
    out[i] = angles[i] - kTwoPi * shift;
  }
  return out;
}

double InterpolateAngle(double a, double b, double fraction) {
  return WrapAngle(a + fraction * AngleDiff(b, a));
}

}  // namespace rewam
