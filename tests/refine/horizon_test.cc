// The refiner on grids other than NAVSIM's (issue 26): RefineOptions::steps and step, their validation, the
// shooting formulation with run-time sizes, and the checks made off NAVSIM's grid.
#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <tuple>
#include <vector>

#include "formulation.h"
#include "rewam/core/angles.h"
#include "rewam/core/error.h"
#include "rewam/refine/refiner.h"
#include "rewam/solvers/problem.h"

namespace rewam::refine {
namespace {

// A lane change (2 m to the left over 3 s) at 8 m/s in a corridor, poses every 0.5 s to t_end, the headings
// alternately 0.15 rad off (so that the input breaks the yaw-rate and yaw-acceleration limits).
Trajectory LaneChange(double t_end) {
  std::vector<TrajectoryPoint> pts;
  const auto p = [](double t) { return Vec2(8 * t, 2.0 * 0.5 * (1 - std::cos(kPi * std::min(1.0, t / 3.0)))); };
  for (int i = 1; 0.5 * i <= t_end + 1e-9; ++i) {
    const double t = 0.5 * i;
    const Vec2 a = p(t - 0.05), b = p(t + 0.05), c = p(t);
    pts.push_back({t, {c.x(), c.y(), std::atan2(b.y() - a.y(), b.x() - a.x()) + (i % 2 ? 0.15 : -0.15)}});
  }
  return Trajectory(std::move(pts));
}

SceneContext Corridor() {
  SceneContext c;
  c.map.drivable.push_back(Polygon({{-30, -3.0}, {150, -3.0}, {150, 5.0}, {-30, 5.0}}));
  const Eigen::AlignedBox2d b(Vec2(-30, -3.0), Vec2(150, 5.0));
  c.field = DrivableField::Build(c.map.drivable, b, 0.25, 5.0);
  return c;
}

RefineInput LaneChangeInput(double t_end) {
  RefineInput in;
  in.trajectory = LaneChange(t_end);
  in.initial.speed = 8.0;
  return in;
}

RefineOptions Grid(int steps, double step, const std::string& backend) {
  RefineOptions o;
  o.steps = steps;
  o.step = step;
  o.backend = ParseBackend(backend);
  o.time_budget_s = 300.0;  // no deadline in tests
  return o;
}

// The returned model trajectory, checked here on its own states and controls against the full limits.
void ExpectWithinLimits(const RefineResult& r, const RefineOptions& o, const VehicleParameters& vehicle,
                        const std::string& what) {
  const Limits& lim = o.limits;
  const double tol = 1e-3, L = vehicle.wheel_base;
  for (size_t k = 0; k < r.controls.size(); ++k) {
    const BicycleControl& u = r.controls[k];
    const BicycleState& s = r.states[k + 1];
    EXPECT_GE(u.acceleration, lim.lon_accel_min - tol) << what << " step " << k;
    EXPECT_LE(u.acceleration, lim.lon_accel_max + tol) << what << " step " << k;
    const double a_prev = k == 0 ? 0.0 : r.controls[k - 1].acceleration;
    EXPECT_LE(std::abs(u.acceleration - a_prev) / o.step, lim.lon_jerk + tol) << what << " step " << k;
    EXPECT_LE(std::abs(s.v * s.v * std::tan(s.steering) / L), lim.lat_accel + tol) << what << " step " << k;
    EXPECT_LE(std::abs(s.v * std::tan(s.steering) / L), lim.yaw_rate + tol) << what << " step " << k;
    EXPECT_GE(s.v, -tol) << what << " step " << k;
  }
}

using GridCase = std::tuple<std::string, int, double>;  // backend, steps, step

class OtherHorizon : public ::testing::TestWithParam<GridCase> {};

TEST_P(OtherHorizon, RefinesOnTheOptionsGrid) {
  const auto& [backend, steps, step] = GetParam();
  const RefineOptions o = Grid(steps, step, backend);
  const double horizon = steps * step;
  RefineInput in = LaneChangeInput(horizon);
  const SceneContext ctx = Corridor();
  const RefineResult r = RefineTrajectory(in, &ctx, o);
  const std::string what = backend + " " + std::to_string(steps) + " x " + std::to_string(step);
  ASSERT_EQ(r.states.size(), static_cast<size_t>(steps + 1)) << what;
  ASSERT_EQ(r.controls.size(), static_cast<size_t>(steps)) << what;
  ASSERT_EQ(r.dense.Size(), static_cast<size_t>(steps + 1)) << what;
  EXPECT_NEAR(r.dense.EndTime(), horizon, 1e-9) << what;
  EXPECT_NEAR(r.dense.Points()[1].t, step, 1e-12) << what;
  // The input's own timestamps: every 0.5 s to the horizon.
  EXPECT_EQ(r.resampled.size(), in.trajectory.Size()) << what;
  EXPECT_FALSE(r.before.Feasible()) << what << ": the input should break a limit";
  EXPECT_EQ(r.source, Source::kRefined) << what << ": " << r.reason;
  EXPECT_TRUE(r.feasible) << what << ": " << r.after.Summary();
  EXPECT_TRUE(r.after.comfort_direct.Comfortable()) << what;
  EXPECT_TRUE(r.drivable_checked) << what;
  // Off NAVSIM's grid the metric pipeline (8 poses at 0.5 s, LQR tracker) is not run.
  EXPECT_FALSE(r.after.metric_computed) << what;
  EXPECT_FALSE(r.before.metric_computed) << what;
  ExpectWithinLimits(r, o, in.vehicle, what);
  EXPECT_LT(r.mean_displacement, 0.3) << what;
  EXPECT_LT(r.max_displacement, 0.8) << what;
  // The returned trajectory is the roll-out of its controls on the options' grid.
  const std::vector<BicycleState> again = internal::RollOut(in.initial, r.controls, in.vehicle.wheel_base, step);
  for (size_t k = 0; k < again.size(); ++k) {
    EXPECT_NEAR(again[k].x, r.states[k].x, 1e-9) << what;
    EXPECT_NEAR(again[k].y, r.states[k].y, 1e-9) << what;
  }
}

std::string GridName(const ::testing::TestParamInfo<GridCase>& info) {
  std::string n = std::get<0>(info.param) + "_" + std::to_string(std::get<1>(info.param)) + "x" +
                  std::to_string(static_cast<int>(std::lround(std::get<2>(info.param) * 1000))) + "ms";
  for (char& ch : n) ch = ch == '-' ? '_' : ch;
  return n;
}

INSTANTIATE_TEST_SUITE_P(Grids, OtherHorizon,
                         ::testing::Values(GridCase{"ipopt", 20, 0.1}, GridCase{"ipopt", 80, 0.1},
                                           GridCase{"ipopt", 80, 0.05}, GridCase{"ceres", 20, 0.1},
                                           GridCase{"ceres", 80, 0.1}, GridCase{"ceres", 80, 0.05},
                                           GridCase{"nlopt-slsqp", 20, 0.1}, GridCase{"smooth", 20, 0.1},
                                           GridCase{"smooth", 80, 0.05}),
                         GridName);

TEST(OtherHorizonTest, CeresWithEveryControlFreeOnAnotherGrid) {
  RefineOptions o = Grid(30, 0.1, "ceres");
  o.shooting_knot_interval = 0.1;  // 60 variables
  const RefineResult r = RefineTrajectory(LaneChangeInput(3.0), nullptr, o);
  ASSERT_EQ(r.controls.size(), 30u);
  EXPECT_EQ(r.source, Source::kRefined) << r.reason;
  EXPECT_TRUE(r.feasible) << r.after.Summary();
}

TEST(OtherHorizonTest, InputBeyondTheHorizonIsTrackedInsideItOnly) {
  // An 8 s input on a 2 s horizon: the poses after 2 s are left out, resampled holds the 4 within.
  const RefineResult r = RefineTrajectory(LaneChangeInput(8.0), nullptr, Grid(20, 0.1, "ceres"));
  EXPECT_EQ(r.resampled.size(), 4u);
  EXPECT_EQ(r.controls.size(), 20u);
  EXPECT_TRUE(r.feasible) << r.after.Summary();
}

TEST(OtherHorizonTest, InputShorterThanTheHorizonContinuesAtItsLastVelocity) {
  // A 4 s input (NAVSIM's 8 poses) on an 8 s horizon: the reference goes on at the last segment's velocity.
  const RefineInput in = LaneChangeInput(4.0);
  const RefineResult r = RefineTrajectory(in, nullptr, Grid(80, 0.1, "ipopt"));
  EXPECT_EQ(r.resampled.size(), 8u);
  ASSERT_EQ(r.states.size(), 81u);
  EXPECT_TRUE(r.feasible) << r.after.Summary();
  EXPECT_NEAR(r.states.back().x, 8.0 * 8.0, 3.0);  // about 8 m/s for 8 s
  EXPECT_NEAR(r.states.back().v, 8.0, 1.0);
}

TEST(OtherHorizonTest, TooFewPosesInTheHorizonNameIt) {
  // 2 s horizon: only the pose at 0.5 s... and 1.0 s lie inside a 1 s horizon of 10 steps; at 0.6 s only one.
  try {
    (void)RefineTrajectory(LaneChangeInput(4.0), nullptr, Grid(6, 0.1, "ceres"));
    FAIL() << "expected rewam::Error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("(0, 0.6] s"), std::string::npos) << e.what();
  }
}

TEST(OtherHorizonTest, VerifyTakesTheOptionsGrid) {
  const RefineOptions o = Grid(20, 0.1, "ipopt");
  const InitialState init;
  std::vector<Pose2> dense(41);
  EXPECT_THROW((void)Verify(dense, init, VehicleParameters(), false, {}, nullptr, {}, o), Error);
  dense.resize(21);
  for (size_t k = 0; k < dense.size(); ++k) dense[k] = {0.0, 0.0, 0.0};
  const Verification v = Verify(dense, init, VehicleParameters(), false, {}, nullptr, {}, o);
  EXPECT_TRUE(v.Feasible()) << v.Summary();
  EXPECT_FALSE(v.metric_computed);
}

TEST(OtherHorizonTest, TheDefaultsAreNavsimsGrid) {
  const RefineOptions o;
  EXPECT_EQ(o.steps, 40);
  EXPECT_DOUBLE_EQ(o.step, 0.1);
  EXPECT_DOUBLE_EQ(o.Horizon(), 4.0);
  EXPECT_TRUE(o.NavsimGrid());
  EXPECT_FALSE(Grid(80, 0.05, "ipopt").NavsimGrid());
}

TEST(OtherHorizonTest, BadGridOptionsNameTheField) {
  const auto error_of = [](const RefineOptions& o) {
    try {
      o.Validate();
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  struct Bad {
    int steps;
    double step, knots;
    const char* field;
  };
  for (const Bad& b :
       {Bad{3, 0.1, 0.1, "steps"}, Bad{1001, 0.1, 0.5, "steps"}, Bad{-5, 0.1, 0.5, "steps"}, Bad{40, 0.0, 0.5, "step"},
        Bad{40, -0.1, 0.5, "step"}, Bad{40, std::nan(""), 0.5, "step"}, Bad{40, 2.0, 2.0, "step"},
        Bad{40, INFINITY, 0.5, "step"}, Bad{40, 0.1, 0.3 + 0.05, "shooting_knot_interval"},
        Bad{40, 0.1, 0.05, "shooting_knot_interval"}, Bad{20, 0.1, 2.5, "shooting_knot_interval"},
        Bad{40, 0.1, 0.0, "shooting_knot_interval"}, Bad{40, 0.1, -0.5, "shooting_knot_interval"},
        Bad{40, 0.1, std::nan(""), "shooting_knot_interval"}}) {
    RefineOptions o;
    o.steps = b.steps;
    o.step = b.step;
    o.shooting_knot_interval = b.knots;
    const std::string e = error_of(o);
    EXPECT_NE(e.find(std::string("refine options: ") + b.field + " "), std::string::npos)
        << b.steps << " x " << b.step << " knots " << b.knots << ": '" << e << "'";
  }
  // Good ones: a knot interval that is a multiple of another step, the whole horizon, the bounds of the range.
  for (const Bad& g : {Bad{80, 0.05, 0.5, ""}, Bad{20, 0.1, 2.0, ""}, Bad{4, 0.1, 0.1, ""}, Bad{1000, 0.01, 0.05, ""},
                       Bad{40, 1.0, 1.0, ""}}) {
    RefineOptions o;
    o.steps = g.steps;
    o.step = g.step;
    o.shooting_knot_interval = g.knots;
    EXPECT_EQ(error_of(o), "") << g.steps << " x " << g.step << " knots " << g.knots;
  }
  // A bad grid is refused by the refiner too.
  RefineOptions o;
  o.steps = 2;
  EXPECT_THROW((void)RefineTrajectory(LaneChangeInput(4.0), nullptr, o), Error);
}

// The shooting formulation's run-time-size terms (DynamicAutoDiffTerm) on grids other than NAVSIM's: derivatives
// against finite differences, and knots that divide the horizon or not.
class ShootingOtherGrid : public ::testing::TestWithParam<std::tuple<int, double, double>> {};

TEST_P(ShootingOtherGrid, DerivativesMatchFiniteDifferences) {
  const auto& [steps, step, knots] = GetParam();
  RefineOptions o = Grid(steps, step, "ceres");
  o.shooting_knot_interval = knots;
  o.weights.lead = 3.0;
  InitialState init;
  init.speed = 8.0;
  init.acceleration = -0.2;
  init.steering = -0.01;
  const SceneContext ctx = Corridor();
  Obstacle other;
  other.id = "other";
  other.length = 4.5;
  other.width = 1.9;
  other.center = Trajectory({{0.0, {20.0, 3.0, 0.1}}, {10.0, {60.0, 3.0, 0.1}}});
  const VehicleParameters vehicle;
  const internal::Reference ref = internal::MakeReference(LaneChange(steps * step), init, o);
  const std::vector<BicycleControl> u0 = internal::Enforce(internal::DenseReference(ref, init, o), init, vehicle, o);
  ASSERT_EQ(u0.size(), static_cast<size_t>(steps));
  const internal::Formulation f = internal::BuildShootingFormulation(ref, init, vehicle, {other}, &ctx.field, u0, o);
  const int ratio = static_cast<int>(std::lround(knots / step));
  ASSERT_EQ(f.knot_ratio, ratio);
  ASSERT_EQ(f.steps, steps);
  ASSERT_EQ(f.problem.num_variables(), 2 * internal::KnotCount(steps, ratio));
  ASSERT_GE(f.problem.terms().size(), 3u);  // cost, limits, drivable (and clearance chunks when near)
  Eigen::VectorXd x = f.problem.initial();
  for (int i = 0; i < x.size(); ++i) x[i] += 0.01 * std::sin(1.3 * i);
  const solvers::DerivativeCheck check = solvers::CheckDerivatives(f.problem, x, 1e-6);
  EXPECT_LT(check.gradient_error, 1e-5) << check.worst;
  EXPECT_LT(check.jacobian_error, 1e-5) << check.worst;
  const std::vector<BicycleControl> u = internal::SolutionControls(f, x);
  ASSERT_EQ(u.size(), static_cast<size_t>(steps));
  EXPECT_LT((internal::FitKnots(u, f.knot_ratio) - x).cwiseAbs().maxCoeff(), 1e-9);
}
INSTANTIATE_TEST_SUITE_P(Grids, ShootingOtherGrid,
                         ::testing::Values(std::make_tuple(20, 0.1, 0.5),    // 5 knots
                                           std::make_tuple(42, 0.1, 0.5),    // 10 knots, the last after the horizon
                                           std::make_tuple(80, 0.05, 0.5),   // 9 knots
                                           std::make_tuple(40, 0.05, 0.1),   // 2 s, ratio 2
                                           std::make_tuple(40, 0.1, 0.2),    // NAVSIM's steps, another ratio
                                           std::make_tuple(45, 0.1, 0.1)));  // 90 variables: heap duals

// The collocation formulation on another grid: derivatives (Ipopt's exact Hessians included).
TEST(OtherHorizonTest, CollocationDerivativesMatchFiniteDifferences) {
  const RefineOptions o = Grid(24, 0.05, "ipopt");
  InitialState init;
  init.speed = 8.0;
  init.acceleration = 0.3;
  init.steering = 0.02;
  const SceneContext ctx = Corridor();
  const VehicleParameters vehicle;
  const internal::Reference ref = internal::MakeReference(LaneChange(1.2), init, o);
  const auto u0 = internal::Enforce(internal::DenseReference(ref, init, o), init, vehicle, o);
  const internal::Formulation f = internal::BuildFormulation(ref, init, vehicle, {}, &ctx.field, u0, o);
  EXPECT_EQ(f.problem.num_variables(), 24 * 7);
  Eigen::VectorXd x = f.problem.initial();
  for (int i = 0; i < x.size(); ++i) x[i] += 0.01 * std::sin(0.7 * i);
  Eigen::VectorXd lambda(f.problem.num_constraints());
  for (int i = 0; i < lambda.size(); ++i) lambda[i] = std::cos(0.3 * i);
  const solvers::DerivativeCheck check = solvers::CheckDerivatives(f.problem, x, 1e-6, 1.0, lambda);
  EXPECT_LT(check.gradient_error, 1e-5) << check.worst;
  EXPECT_LT(check.jacobian_error, 1e-5) << check.worst;
  EXPECT_LT(check.hessian_error, 1e-4) << check.worst;
}

}  // namespace
}  // namespace rewam::refine
