// rewam/core/angles.h: angle wrapping and unwrapping, written once and used everywhere.
//
//   WrapAngle(a)   = the angle equal to a modulo 2*pi in (-pi, pi]  (atan2(sin a, cos a), as nuPlan and NAVSIM do)
//   AngleDiff(a,b) = WrapAngle(a - b)
//   UnwrapAngles   = numpy.unwrap: consecutive differences larger than pi are shifted by multiples of 2*pi
//   UnwrapPhase    = NAVSIM's comfort-metric unwrap: h_k - 2*pi * cumsum(round(dh / 2pi))
#pragma once

#include <vector>

namespace rewam {

inline constexpr double kPi = 3.14159265358979323846;
inline constexpr double kTwoPi = 2.0 * kPi;

[[nodiscard]] double WrapAngle(double angle);
[[nodiscard]] double AngleDiff(double a, double b);
[[nodiscard]] std::vector<double> UnwrapAngles(const std::vector<double>& angles);
[[nodiscard]] std::vector<double> UnwrapPhase(const std::vector<double>& angles);
// Linear interpolation between two angles along the shorter arc, result wrapped.
[[nodiscard]] double InterpolateAngle(double a, double b, double fraction);

}  // namespace rewam
