// RefineOptions::formulation (issue 26, "one problem, every backend"): every backend solves both the shooting and
// the collocation formulation and the result verifies feasible; auto is the per-backend choice it always was; a bad
// value is refused naming the field.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <string>
#include <tuple>
#include <vector>

#include "formulation.h"
#include "rewam/core/error.h"
#include "rewam/refine/refiner.h"

namespace rewam::refine {
namespace {

SceneContext Corridor() {
  SceneContext c;
  c.map.drivable.push_back(Polygon({{-30, -3.5}, {150, -3.5}, {150, 7}, {-30, 7}}));
  Eigen::AlignedBox2d b(Vec2(-30, -3.5), Vec2(150, 7));
  c.field = DrivableField::Build(c.map.drivable, b, 0.25, 5.0);
  return c;
}

// 10 m/s along y = 0 with a lane change to y = 3.5 m between 1 and 3 s, its along-track position wobbling by
// 0.6 m from pose to pose (a jerk far above the limit), past a car parked at x = 22 m on the right.
RefineInput JerkyLaneChange() {
  RefineInput in;
  in.initial.speed = 10.0;
  std::vector<TrajectoryPoint> pts;
  for (int i = 1; i <= 8; ++i) {
    const double t = 0.5 * i;
    const double s = std::clamp((t - 1.0) / 2.0, 0.0, 1.0);
    const double y = 3.5 * s * s * (3.0 - 2.0 * s);
    const double dy = 3.5 * 6.0 * s * (1.0 - s) / 2.0;  // dy/dt
    pts.push_back({t, {10.0 * t + (i % 2 == 0 ? 0.6 : -0.6), y, std::atan2(dy, 10.0)}});
  }
  in.trajectory = Trajectory(std::move(pts));
  Obstacle parked;
  parked.id = "parked";
  parked.length = 4.5;
  parked.width = 1.9;
  parked.center = Trajectory({{0.0, {22.0, -1.9, 0.0}}, {6.0, {22.0, -1.9, 0.0}}});
  in.obstacles.push_back(parked);
  return in;
}

std::vector<Pose2> PosesOfStates(const std::vector<BicycleState>& states) {
  std::vector<Pose2> poses;
  for (const BicycleState& s : states) poses.push_back(s.Pose());
  return poses;
}

// Whether this build has the backend (REWAM_WITH_NLOPT=OFF and the like leave a stub that reports false).
bool Built(Backend b) {
  const solvers::BackendKind kind = b == Backend::kIpopt   ? solvers::BackendKind::kIpopt
                                    : b == Backend::kCeres ? solvers::BackendKind::kCeres
                                                           : solvers::BackendKind::kNlopt;
  return solvers::MakeSolver(kind)->available();
}

using Combo = std::tuple<std::string, Formulation>;
std::string ComboName(const ::testing::TestParamInfo<Combo>& info) {
  std::string n = std::get<0>(info.param) + "_" + ToString(std::get<1>(info.param));
  for (char& ch : n) ch = ch == '-' ? '_' : ch;
  return n;
}

class EveryBackendEveryFormulation : public ::testing::TestWithParam<Combo> {};

TEST_P(EveryBackendEveryFormulation, SolvesTheSameProblemAndTheResultVerifiesFeasible) {
  RefineOptions o;
  o.backend = ParseBackend(std::get<0>(GetParam()));
  o.formulation = std::get<1>(GetParam());
  o.time_budget_s = 300.0;  // no deadline in tests: the result must not depend on the machine's load
  if (!Built(o.backend)) GTEST_SKIP() << ToString(o.backend) << " is not built";
  const SceneContext ctx = Corridor();
  const RefineInput in = JerkyLaneChange();
  const RefineResult r = RefineTrajectory(in, &ctx, o);
  EXPECT_EQ(r.formulation, o.formulation);
  EXPECT_FALSE(r.before.Feasible()) << "the input should break a limit: " << r.before.Summary();
  ASSERT_EQ(r.source, Source::kRefined) << r.reason << " / " << r.solver_message;
  EXPECT_TRUE(r.feasible) << r.reason << " / " << r.solver_message;
  EXPECT_EQ(r.deadline_hits, 0);
  // The refiner's verification once more, independently of the result's own verdict: the returned controls
  // re-integrated from the initial state must be the returned states, and Verify on them must hold.
  ASSERT_EQ(r.controls.size(), static_cast<size_t>(kSteps));
  const std::vector<BicycleState> again = internal::RollOut(in.initial, r.controls, in.vehicle.wheel_base, kDt);
  ASSERT_EQ(again.size(), r.states.size());
  for (size_t k = 0; k < again.size(); ++k) {
    EXPECT_NEAR(again[k].x, r.states[k].x, 1e-9) << k;
    EXPECT_NEAR(again[k].y, r.states[k].y, 1e-9) << k;
    EXPECT_NEAR(again[k].heading, r.states[k].heading, 1e-9) << k;
  }
  const Verification v = Verify(PosesOfStates(again), in.initial, in.vehicle, false, in.obstacles, &ctx, r.resampled, o,
                                &again, &r.controls);
  EXPECT_TRUE(v.metric_computed);
  EXPECT_TRUE(v.Feasible()) << v.Summary();
  EXPECT_EQ(v[Check::kCollision].steps, 0);
  EXPECT_EQ(v[Check::kDrivable].steps, 0);
}

INSTANTIATE_TEST_SUITE_P(Combos, EveryBackendEveryFormulation,
                         ::testing::Combine(::testing::Values("ipopt", "ceres", "nlopt-slsqp", "nlopt-auglag"),
                                            ::testing::Values(Formulation::kShooting, Formulation::kCollocation)),
                         ComboName);

double MaxGap(const RefineResult& a, const RefineResult& b) {
  double d = 0.0;
  for (size_t k = 0; k < a.states.size() && k < b.states.size(); ++k)
    d = std::max(d, std::hypot(a.states[k].x - b.states[k].x, a.states[k].y - b.states[k].y));
  return a.states.size() == b.states.size() ? d : 1e9;
}

// auto is the choice the refiner made before the option existed: shooting for Ceres, collocation for the others;
// the same bits as naming that formulation, and not those of the other one. smooth ignores the option.
TEST(Formulations, AutoIsTodaysPerBackendChoice) {
  const Backend backends[] = {Backend::kIpopt, Backend::kCeres, Backend::kNloptSlsqp, Backend::kNloptAuglag,
                              Backend::kSmooth};
  for (Backend b : backends) {
    RefineOptions o;
    o.backend = b;
    EXPECT_EQ(o.formulation, Formulation::kAuto);
    EXPECT_EQ(o.SolvedFormulation(), b == Backend::kCeres ? Formulation::kShooting : Formulation::kCollocation)
        << ToString(b);
  }
  const SceneContext ctx = Corridor();
  const RefineInput in = JerkyLaneChange();
  for (Backend b : {Backend::kIpopt, Backend::kCeres}) {
    RefineOptions o;
    o.backend = b;
    o.time_budget_s = 300.0;
    const RefineResult automatic = RefineTrajectory(in, &ctx, o);
    RefineOptions named = o, other = o;
    named.formulation = b == Backend::kCeres ? Formulation::kShooting : Formulation::kCollocation;
    other.formulation = b == Backend::kCeres ? Formulation::kCollocation : Formulation::kShooting;
    const RefineResult same = RefineTrajectory(in, &ctx, named);
    const RefineResult different = RefineTrajectory(in, &ctx, other);
    EXPECT_EQ(automatic.formulation, named.formulation) << ToString(b);
    EXPECT_EQ(MaxGap(automatic, same), 0.0) << ToString(b);
    EXPECT_EQ(automatic.cost, same.cost) << ToString(b);
    EXPECT_EQ(automatic.iterations, same.iterations) << ToString(b);
    EXPECT_EQ(different.formulation, other.formulation) << ToString(b);
    EXPECT_GT(MaxGap(automatic, different), 0.0) << ToString(b) << ": the other formulation gave the same bits";
  }
  RefineOptions smooth;
  smooth.backend = Backend::kSmooth;
  RefineOptions smooth_shooting = smooth;
  smooth_shooting.formulation = Formulation::kShooting;
  EXPECT_EQ(smooth_shooting.SolvedFormulation(), Formulation::kCollocation);
  const RefineResult a = RefineTrajectory(in, &ctx, smooth), s = RefineTrajectory(in, &ctx, smooth_shooting);
  EXPECT_EQ(MaxGap(a, s), 0.0);
  EXPECT_EQ(a.cost, s.cost);
}

TEST(Formulations, NamesRoundTripAndBadValuesAreRefusedNamingTheField) {
  for (const std::string& name : FormulationNames()) EXPECT_EQ(ToString(ParseFormulation(name)), name);
  EXPECT_EQ(FormulationNames().size(), 3u);
  for (const char* bad : {"", "Shooting", "multiple-shooting", "direct"}) {
    try {
      (void)ParseFormulation(bad);
      ADD_FAILURE() << "'" << bad << "' accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("formulation '" + std::string(bad) + "'"), std::string::npos) << e.what();
    }
  }
  RefineOptions o;
  o.formulation = static_cast<Formulation>(7);
  try {
    o.Validate();
    ADD_FAILURE() << "an out-of-range formulation was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("formulation"), std::string::npos) << e.what();
  }
  EXPECT_THROW((void)RefineTrajectory(JerkyLaneChange(), nullptr, o), Error);
}

// NLopt keeps no multipliers: its warm start is the previous controls (x only), on either formulation.
TEST(Formulations, NloptIsWarmInXOnlyOnBothFormulations) {
  if (!Built(Backend::kNloptSlsqp)) GTEST_SKIP() << "NLopt is not built";
  for (Formulation f : {Formulation::kShooting, Formulation::kCollocation}) {
    RefineOptions o;
    o.backend = Backend::kNloptSlsqp;
    o.formulation = f;
    o.time_budget_s = 300.0;
    const SceneContext ctx = Corridor();
    RefineInput in = JerkyLaneChange();
    const RefineResult cold = RefineTrajectory(in, &ctx, o);
    ASSERT_TRUE(cold.feasible) << ToString(f) << ": " << cold.reason;
    EXPECT_TRUE(cold.duals.empty());
    in.warm_start = ShiftWarmStart(cold, 0);
    const RefineResult warm = RefineTrajectory(in, &ctx, o);
    EXPECT_EQ(warm.warm_start, solvers::WarmStartUse::kPrimal) << ToString(f);
    EXPECT_TRUE(warm.feasible) << ToString(f) << ": " << warm.reason;
    EXPECT_LT(MaxGap(warm, cold), 0.05) << ToString(f);
  }
}

}  // namespace
}  // namespace rewam::refine
