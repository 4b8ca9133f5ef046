// rewam/core/eval/comfort.h: NAVSIM's comfort checks (pdms.md section 4,
// PDM/scoring/pdm_comfort_metrics.py@v1.1).
//
// Given n states at a uniform dt (41 at 0.1 s in v1.1), each signal is filtered with SciPy's savgol_filter
// (see savgol.h) and rounded to 8 decimals, then checked with strict bounds lo < value < hi at every sample:
//   lon accel    SG(n, 2)(ax)                                 (-4.05, 2.40) m/s^2
//   lat accel    SG(n, 2)(ay)                                 (-4.89, 4.89) m/s^2
//   jerk         SG(n, 2, d1)(round(SG(8, 2)(hypot(ax, ay)))) (-8.37, 8.37) m/s^3
//   lon jerk     SG(n, 2, d1)(round(SG(8, 2)(ax)))            (-4.13, 4.13) m/s^3
//   yaw rate     SG(5, 2, d1)(unwrap_phase(h))                (-0.95, 0.95) rad/s
//   yaw accel    SG(5, 3, d2)(unwrap_phase(h))                (-1.93, 1.93) rad/s^2
// (the windows actually executed in v1.1: the 8 of the inner accel smoothing and the default 5 for the yaw
// signals). Windows are min(window, n). v2 (history comfort) uses SG(8, 2) for the accelerations, on the
// centre-shifted longitudinal accel ax + d (yaw_rate^2 + yaw_accel) with d = 1.461, and SG(min(15, n), 2, d1)
// for the jerks.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "rewam/core/eval/simulator.h"

namespace rewam::eval {

enum class ComfortCheck { kLonAccel, kLatAccel, kJerk, kLonJerk, kYawRate, kYawAccel };
inline constexpr int kNumComfortChecks = 6;
[[nodiscard]] const char* ToString(ComfortCheck check);

struct ComfortResult {
  std::array<bool, kNumComfortChecks> pass{};       // indexed by ComfortCheck
  std::array<double, kNumComfortChecks> extreme{};  // the filtered value farthest from zero (signed)
  [[nodiscard]] bool Comfortable() const;
};

enum class ComfortVersion { kV1, kV2 };

// Throws rewam::Error when fewer than 5 states are given or dt is not positive.
[[nodiscard]] ComfortResult EvaluateComfort(const std::vector<EgoState>& states, double dt = 0.1,
                                            ComfortVersion version = ComfortVersion::kV1,
                                            double rear_axle_to_center = 1.461);

}  // namespace rewam::eval
