// Receding-horizon warm start of the refiner (issue 26): re-solves from the previous result, shifted warm starts,
// and the rules for rows that changed.
#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <tuple>
#include <vector>

#include "formulation.h"
#include "rewam/core/error.h"
#include "rewam/refine/refiner.h"

namespace rewam::refine {
namespace {

// 10 m/s along y = 0, bending left, past a car parked ahead on the left, in a 7 m corridor.
RefineInput Bend(double t0 = 0.0) {
  RefineInput in;
  in.initial.speed = 10.0;
  std::vector<TrajectoryPoint> pts;
  for (int i = 1; i <= 8; ++i) {
    const double t = t0 + 0.5 * i;
    pts.push_back({0.5 * i, {10.0 * t, 0.05 * t * t * t, std::atan(0.15 * t * t / 10.0)}});
  }
  in.trajectory = Trajectory(std::move(pts));
  Obstacle parked;
  parked.id = "parked";
  parked.length = 4.5;
  parked.width = 1.9;
  parked.center = Trajectory({{0.0, {22.0, 2.6, 0.0}}, {6.0, {22.0, 2.6, 0.0}}});
  in.obstacles.push_back(parked);
  return in;
}

SceneContext Corridor() {
  SceneContext c;
  c.map.drivable.push_back(Polygon({{-30, -3.5}, {150, -3.5}, {150, 9}, {-30, 9}}));
  Eigen::AlignedBox2d b(Vec2(-30, -3.5), Vec2(150, 9));
  c.field = DrivableField::Build(c.map.drivable, b, 0.25, 5.0);
  return c;
}

double MaxGap(const RefineResult& a, const RefineResult& b) {
  double d = 0.0;
  for (size_t k = 0; k < a.states.size() && k < b.states.size(); ++k)
    d = std::max(d, std::hypot(a.states[k].x - b.states[k].x, a.states[k].y - b.states[k].y));
  return d;
}

// Every backend that keeps multipliers, on both formulations (RefineOptions::formulation).
using WarmCase = std::tuple<std::string, Formulation>;
class RefineWarm : public ::testing::TestWithParam<WarmCase> {
 protected:
  [[nodiscard]] RefineOptions Options() const {
    RefineOptions o;
    o.backend = ParseBackend(std::get<0>(GetParam()));
    o.formulation = std::get<1>(GetParam());
    o.time_budget_s = 300.0;  // no deadline: the results must not depend on the machine's load
    return o;
  }
};
std::string WarmCaseName(const ::testing::TestParamInfo<WarmCase>& info) {
  return std::get<0>(info.param) + "_" + ToString(std::get<1>(info.param));
}

// The same problem again from its own solution and multipliers: no more iterations, the same verified result.
TEST_P(RefineWarm, ResolveOfTheSameProblemTakesNoMoreIterationsAndVerifiesTheSame) {
  const RefineOptions o = Options();
  const SceneContext ctx = Corridor();
  RefineInput in = Bend();
  const RefineResult cold = RefineTrajectory(in, &ctx, o);
  ASSERT_EQ(cold.source, Source::kRefined) << cold.reason;
  ASSERT_TRUE(cold.feasible) << cold.reason;
  EXPECT_EQ(cold.warm_start, solvers::WarmStartUse::kCold);
  ASSERT_FALSE(cold.duals.empty());
  EXPECT_EQ(cold.duals.backend, std::get<0>(GetParam()));
  EXPECT_EQ(cold.duals.formulation, o.formulation);
  in.warm_start = ShiftWarmStart(cold, 0);
  ASSERT_EQ(in.warm_start->controls.size(), static_cast<size_t>(kSteps));
  const RefineResult warm = RefineTrajectory(in, &ctx, o);
  EXPECT_EQ(warm.warm_start, solvers::WarmStartUse::kPrimalDual);
  EXPECT_EQ(warm.source, Source::kRefined) << warm.reason;
  EXPECT_EQ(warm.feasible, cold.feasible) << warm.reason;
  EXPECT_LE(warm.iterations, cold.iterations);
  if (cold.solve_status == solvers::SolveStatus::kIterationLimit) {
    // The cold solve did not converge (Ipopt's Gauss-Newton Hessian on the shooting problem, which leaves out the
    // constraints' curvature, crawls along the active limits: docs/solvers.md): the re-solve goes on from where it
    // stopped, to a cost no higher.
    EXPECT_LE(warm.cost, cold.cost + 1e-6 * std::max(1.0, cold.cost)) << warm.solver_message;
  } else {
    EXPECT_LT(MaxGap(warm, cold), 0.05);
    EXPECT_NEAR(warm.cost, cold.cost, 0.02 * std::max(1.0, cold.cost));
  }
}

// One cycle later (0.1 s): the shifted warm start solves the next problem as well as a cold solve does there, and an
// obstacle that is gone (its rows with it) or new (rows without multipliers) changes nothing of that.
TEST_P(RefineWarm, ShiftedWarmStartSolvesTheNextCycleLikeACold) {
  const RefineOptions o = Options();
  const SceneContext ctx = Corridor();
  const RefineResult first = RefineTrajectory(Bend(), &ctx, o);
  ASSERT_EQ(first.states.size(), 41u);
  RefineInput next = Bend(0.1);
  next.initial.pose = first.states[1].Pose();
  next.initial.speed = first.states[1].v;
  next.initial.steering = first.states[1].steering;
  next.initial.acceleration = first.controls[1].acceleration;
  const RefineResult cold = RefineTrajectory(next, &ctx, o);
  const RefineWarmStart shifted = ShiftWarmStart(first, 1);
  ASSERT_EQ(shifted.controls.size(), static_cast<size_t>(kSteps));
  EXPECT_DOUBLE_EQ(shifted.controls[0].acceleration, first.controls[1].acceleration);
  EXPECT_DOUBLE_EQ(shifted.controls[kSteps - 1].acceleration, first.controls[kSteps - 1].acceleration);
  EXPECT_DOUBLE_EQ(shifted.controls[kSteps - 2].steering_rate, first.controls[kSteps - 1].steering_rate);
  EXPECT_EQ(shifted.duals.last_step, kSteps - 1);
  next.warm_start = shifted;
  const RefineResult warm = RefineTrajectory(next, &ctx, o);
  EXPECT_EQ(warm.warm_start, solvers::WarmStartUse::kPrimalDual);
  EXPECT_EQ(warm.feasible, cold.feasible) << warm.reason << " / " << cold.reason;
  // Not necessarily the cold solve's point: from the shifted plan Ceres can end in a better local minimum (on this
  // case cost 1.18 in 8 iterations against 2.78 in 72 cold), never a worse one here.
  EXPECT_LE(warm.cost, 1.05 * cold.cost + 0.01) << warm.solver_message << " | " << cold.solver_message;

  // Row structure changed: the obstacle is gone (its rows and multipliers dropped), or a new one appears.
  RefineInput gone = next;
  gone.obstacles.clear();
  const RefineResult g = RefineTrajectory(gone, &ctx, o);
  EXPECT_EQ(g.warm_start, solvers::WarmStartUse::kPrimalDual);
  EXPECT_TRUE(g.feasible) << g.reason;
  RefineInput more = next;
  Obstacle other = next.obstacles[0];
  other.id = "new";
  other.center = Trajectory({{0.0, {40.0, -2.4, 0.0}}, {6.0, {40.0, -2.4, 0.0}}});
  more.obstacles.push_back(other);
  const RefineResult m = RefineTrajectory(more, &ctx, o);
  EXPECT_EQ(m.warm_start, solvers::WarmStartUse::kPrimalDual);
  EXPECT_EQ(m.after[Check::kCollision].steps, 0) << m.reason;
}

INSTANTIATE_TEST_SUITE_P(Backends, RefineWarm,
                         ::testing::Combine(::testing::Values("ipopt", "ceres"),
                                            ::testing::Values(Formulation::kShooting, Formulation::kCollocation)),
                         WarmCaseName);

TEST(RefineWarmStart, BadWarmStartsAreRefusedAndStepsChecked) {
  RefineOptions o;
  o.backend = Backend::kCeres;
  RefineInput in = Bend();
  in.warm_start = RefineWarmStart();
  in.warm_start->controls.resize(3);
  EXPECT_THROW((void)RefineTrajectory(in, nullptr, o), Error);
  const RefineResult r = RefineTrajectory(Bend(), nullptr, o);
  EXPECT_THROW((void)ShiftWarmStart(r, -1), Error);
  EXPECT_THROW((void)ShiftWarmStart(r, kSteps), Error);
  // Multipliers of another backend are dropped: the Ipopt solve is warm in x only.
  RefineOptions ipopt = o;
  ipopt.backend = Backend::kIpopt;
  RefineInput cross = Bend();
  cross.warm_start = ShiftWarmStart(r, 0);
  const RefineResult c = RefineTrajectory(cross, nullptr, ipopt);
  EXPECT_EQ(c.warm_start, solvers::WarmStartUse::kPrimal);
  // ... and so are those of the other formulation, whose rows and variables are other quantities.
  for (Backend b : {Backend::kCeres, Backend::kIpopt}) {
    RefineOptions shooting = o, collocation = o;
    shooting.backend = collocation.backend = b;
    shooting.formulation = Formulation::kShooting;
    collocation.formulation = Formulation::kCollocation;
    RefineInput other = Bend();
    other.warm_start = ShiftWarmStart(RefineTrajectory(Bend(), nullptr, shooting), 0);
    ASSERT_FALSE(other.warm_start->duals.empty());
    EXPECT_EQ(RefineTrajectory(other, nullptr, collocation).warm_start, solvers::WarmStartUse::kPrimal) << ToString(b);
    EXPECT_EQ(RefineTrajectory(other, nullptr, shooting).warm_start, solvers::WarmStartUse::kPrimalDual) << ToString(b);
  }
  // No warm start: cold, as before.
  EXPECT_EQ(RefineTrajectory(Bend(), nullptr, ipopt).warm_start, solvers::WarmStartUse::kCold);
}

}  // namespace
}  // namespace rewam::refine
