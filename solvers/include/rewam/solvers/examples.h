// rewam/solvers/examples.h: problems with known answers, run against every backend by the conformance tests
// and the benchmark (the "one set of example problems" of Drake's solver tests).
//
// Classic problems (Hock & Schittkowski numbering, f* from the collection):
//   rosenbrock  min 100 (x2 - x1^2)^2 + (1 - x1)^2 as two residuals; x0 = (-1.2, 1); f* = 0 at (1, 1)
//   hs006       min (1 - x1)^2 (residual) s.t. 10 (x2 - x1^2) = 0; x0 = (-1.2, 1); f* = 0 at (1, 1)
//   hs035       min 9 - 8x1 - 6x2 - 4x3 + 2x1^2 + 2x2^2 + x3^2 + 2x1x2 + 2x1x3  s.t. x1 + x2 + 2x3 <= 3, x >=
//               0; x0 = (0.5, 0.5, 0.5); f* = 1/9 at (4/3, 7/9, 4/9)
//   hs040       min -x1x2x3x4 s.t. x1^3 + x2^2 = 1, x1^2 x4 - x3 = 0, x4^2 - x2 = 0; x0 = 0.8; f* = -0.25
//   hs071       min x1x4(x1 + x2 + x3) + x3 s.t. x1x2x3x4 >= 25, sum x^2 = 40, 1 <= x <= 5; x0 = (1, 5, 5,
//               1); f* = 17.0140173
//   bounds      min 1/2 ||x - (2, -3, 0.5)||^2 s.t. -1 <= x <= 1 (residuals, bounds only); f* = 2.5 at (1,
//               -1, 0.5)
//   infeasible  min 1/2 ||x||^2 s.t. x1^2 + x2^2 <= 1 and x1 + x2 >= 3 (disjoint); no solution
//
// The 40-step kinematic-bicycle problem (refiner.md section 2 in small): dt = 0.1 s, state s = (x, y, h, v,
// delta) at the rear axle, controls u = (a, delta_dot) held over each step, one RK4 step per interval, wheel
// base 3.089, s_0 = (0, 0, 0, 8 m/s, 0) fixed. It tracks a 3.5 m lane change
// y_ref(t) = 3.5 * smoothstep(min(1, t / T_lc)) at x_ref = 8 t (T_lc = lane_change_s, default 1.5 s). Cost
// (residuals): (x_k - x_ref, y_k - y_ref) for k = 1..K, (0.3 a_k, 1.0 delta_dot_k), 0.1 (a_k - a_{k-1}) / dt.
// Limits: a in [-3.6, 2.1], delta_dot in [-0.5, 0.5], |delta| <= 0.5, v >= 0, |v^2 tan(delta) / L| <= 4.4
// (lateral acceleration), |v tan(delta) / L| <= 0.85 (yaw rate).
//   BicycleCollocation: variables s_1..s_K and u_0..u_{K-1}; dynamics as equalities s_{k+1} = RK4(s_k, u_k)
//                       (for Ipopt, SLSQP, AUGLAG); banded Jacobian and Hessian.
//   BicycleShooting:    variables u only (bounds on them); states rolled out inside the terms; the state
//                       limits are inequality constraints (Ceres turns them into penalties). Same optimum as
//                       collocation.
#pragma once

#include <Eigen/Core>
#include <limits>
#include <string>
#include <vector>

#include "rewam/solvers/problem.h"

namespace rewam::solvers::examples {

struct Example {
  std::string name;
  Problem problem;
  double optimal_cost = std::numeric_limits<double>::quiet_NaN();  // NaN when not known
  Eigen::VectorXd optimal_x;                                       // empty when not known
  bool feasible = true;
};

[[nodiscard]] Example Rosenbrock();
[[nodiscard]] Example Hs006();
[[nodiscard]] Example Hs035();
[[nodiscard]] Example Hs040();
[[nodiscard]] Example Hs071();
[[nodiscard]] Example BoundsOnly();
[[nodiscard]] Example Infeasible();
// All the classic problems above, in that order.
[[nodiscard]] std::vector<Example> Classic();

// The lane change takes lane_change_s; the default, 1.5 s, asks for ~9 m/s^2 of lateral acceleration, so the
// lateral-acceleration and yaw-rate limits are active at the optimum (a lane change over the whole 4 s is
// not).
inline constexpr double kDefaultLaneChangeSeconds = 1.5;
[[nodiscard]] Example BicycleCollocation(int steps = 40, double lane_change_s = kDefaultLaneChangeSeconds);
// steps is 10, 15, 20, 40 or 80 (the terms' sizes are compiled in); anything else throws rewam::Error.
[[nodiscard]] Example BicycleShooting(int steps = 40, double lane_change_s = kDefaultLaneChangeSeconds);

// The states (K + 1 rows of x, y, h, v, delta) a control sequence (K rows of a, delta_dot) produces.
[[nodiscard]] Eigen::MatrixXd BicycleRollout(const Eigen::MatrixXd& controls);

}  // namespace rewam::solvers::examples
