// Refiner behaviour: comfort repair per limit and backend, kerb, agent, impossible corridor, derivatives,
// threads.
#include "rewam/refine/refiner.h"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "formulation.h"
#include "refine_fixtures.h"
#include "rewam/core/angles.h"
#include "rewam/core/commonroad.h"
#include "rewam/core/error.h"
#include "rewam/core/eval/pdms.h"
#include "rewam/core/scene_io.h"
#include "rewam/core/synthetic.h"
#include "rewam/refine/drivable_field.h"

namespace rewam::refine {
namespace {

using fixtures::Corridor;
using fixtures::JunctionTurn;
using fixtures::NavsimFrom;
using fixtures::Start;
using fixtures::StraightPastAParkedCar;

struct ComfortCase {
  std::string name;
  eval::ComfortCheck check;
  double v0;
  std::function<Vec2(double)> path;
  std::function<double(int)> jitter;
};

std::vector<ComfortCase> ComfortCases() {
  return {
      {"lon_accel", eval::ComfortCheck::kLonAccel, 12.0,
       [](double t) { return Vec2(t < 1.2 ? 12 * t - 0.5 * 10 * t * t : 7.2, 0.0); }, nullptr},
      {"lat_accel", eval::ComfortCheck::kLatAccel, 15.0,
       [](double t) { return Vec2(30 * std::sin(15 * t / 30), 30 * (1 - std::cos(15 * t / 30))); }, nullptr},
      {"jerk", eval::ComfortCheck::kJerk, 10.0,
       [](double t) { return Vec2(10 * t + ((static_cast<int>(t / 0.5 + 0.5) % 2) ? 1.2 : -1.2), 0.0); },
       nullptr},
      {"lon_jerk", eval::ComfortCheck::kLonJerk, 10.0,
       [](double t) { return Vec2(10 * t + 1.0 * std::sin(kPi * t), 0.0); }, nullptr},
      {"yaw_rate", eval::ComfortCheck::kYawRate, 7.0,
       [](double t) { return Vec2(6.5 * std::sin(7 * t / 6.5), 6.5 * (1 - std::cos(7 * t / 6.5))); },
       nullptr},
      {"yaw_accel", eval::ComfortCheck::kYawAccel, 10.0, [](double t) { return Vec2(10 * t, 0.0); },
       [](int i) { return (i % 2) ? 0.15 : -0.15; }},
  };
}

std::string BackendTestName(const ::testing::TestParamInfo<std::string>& param_info) {
  std::string n = param_info.param;
  for (char& ch : n) ch = ch == '-' ? '_' : ch;
  return n;
}

class ComfortRepair : public ::testing::TestWithParam<std::string> {};

TEST_P(ComfortRepair, EveryLimitBreakingInputComesBackComfortable) {
  RefineOptions options;
  options.backend = ParseBackend(GetParam());
  // No deadline in tests: results must not depend on the machine's speed (SLSQP needs ~15 s per case on a
  // loaded 2-core machine, so 20 s was a deadline there and made the margin re-solve depend on the load).
  options.time_budget_s = 300.0;
  for (const ComfortCase& c : ComfortCases()) {
    RefineInput in;
    in.trajectory = NavsimFrom(c.path, c.jitter);
    in.initial = Start(c.v0);
    const RefineResult r = RefineTrajectory(in, nullptr, options);
    const int ci = static_cast<int>(c.check);
    // NAVSIM's own check cannot see every limit (its simulation sets ay = 0 and its SG(41, 2) fits are
    // lenient), so the input breaks the limit in the evaluator's check or in the pointwise hard-limit check.
    static const Check kHard[6] = {Check::kLonAccel, Check::kLatAccel, Check::kJerk,
                                   Check::kLonJerk,  Check::kYawRate,  Check::kYawAccel};
    EXPECT_FALSE(r.before.comfort_metric.pass[ci] && r.before.comfort_direct.pass[ci] &&
                 r.before[kHard[ci]].Holds())
        << c.name << ": the input should break this limit";
    EXPECT_TRUE(r.after.comfort_direct.Comfortable()) << c.name << ": " << r.after.Summary();
    EXPECT_TRUE(r.after.comfort_metric.Comfortable())
        << c.name << ": " << r.after.Summary() << " " << r.after.comfort_metric.extreme[0] << " "
        << r.after.comfort_metric.extreme[1] << " " << r.after.comfort_metric.extreme[2] << " "
        << r.after.comfort_metric.extreme[3] << " " << r.after.comfort_metric.extreme[4] << " "
        << r.after.comfort_metric.extreme[5];
    EXPECT_TRUE(r.feasible) << c.name << ": " << r.reason << " / " << r.solver_message;
    EXPECT_EQ(r.resampled.size(), 8u);
    // Known limitations (measured, see the refiner's README figures): Ceres' single shooting with penalty rows
    // reaches its iteration limit on the tight-curve cases. On the emergency stop (lon_accel) its penalty rounds
    // stall at a braking profile with abrupt jerk changes that the metric's filtered jerk sees as 4.40 > 4.13
    // (cost 804; with Ceres' cubic bounds line search it reached cost 734 and passed, but the bisection line search
    // the refiner uses is as good or better on 491 of 500 test trajectories, docs/solvers.md). The refiner must
    // then return a flagged fallback that is still comfortable (checked above), never a silent failure.
    const bool ceres_known = options.backend == Backend::kCeres &&
                             (c.check == eval::ComfortCheck::kLatAccel || c.check == eval::ComfortCheck::kYawRate ||
                              c.check == eval::ComfortCheck::kLonAccel);
    if (ceres_known && r.source != Source::kRefined) {
      EXPECT_FALSE(r.reason.empty()) << c.name << ": a fallback must say why";
      std::cout << "known limitation: ceres on " << c.name << " returned a flagged fallback: " << r.reason << "\n";
    } else if (options.backend != Backend::kSmooth) {
      EXPECT_EQ(r.source, Source::kRefined) << c.name << ": " << r.reason << " / " << r.solver_message;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Backends, ComfortRepair,
                         ::testing::Values("ipopt", "ceres", "nlopt-slsqp", "nlopt-auglag", "smooth"),
                         BackendTestName);

class Geometry : public ::testing::TestWithParam<std::string> {};

TEST_P(Geometry, KerbClippingTrajectoryComesBackInside) {
  const SceneContext ctx = Corridor(-3.0, 3.5);
  RefineOptions options;
  options.backend = ParseBackend(GetParam());
  options.time_budget_s = 20.0;
  RefineInput in;
  in.initial = Start(8.0);
  in.trajectory = NavsimFrom([](double t) { return Vec2(8 * t, 2.8 * std::min(1.0, t / 3.0)); });
  const RefineResult r = RefineTrajectory(in, &ctx, options);
  EXPECT_FALSE(r.before[Check::kDrivable].Holds());
  EXPECT_TRUE(r.after[Check::kDrivable].Holds()) << r.after.Summary();
  EXPECT_TRUE(r.after.PlanHolds()) << r.reason;
  EXPECT_EQ(r.feasible, r.after.Feasible());
  // SLSQP runs into the 20 s deadline here (1,500 evaluations cost more), and on a slow build (the sanitizers)
  // AUGLAG can too; such a plan keeps the corridor, the metric's simulation of it does not, so it is not called
  // feasible. Only a result cut by the deadline may be infeasible here, and it must say so (deadline_hits).
  const bool slow_backend = options.backend == Backend::kNloptSlsqp || options.backend == Backend::kNloptAuglag;
  if (slow_backend && !r.feasible) {
    EXPECT_GE(r.deadline_hits, 1) << r.reason;
    std::cout << "known limitation: " << ToString(options.backend) << ": " << r.reason << "\n";
  } else {
    EXPECT_TRUE(r.feasible) << r.reason;
  }
  EXPECT_EQ(r.source, Source::kRefined) << r.reason;
  for (const auto& p : r.dense.Points()) {
    for (const Vec2& c : in.vehicle.BoxAt(p.pose).Corners()) EXPECT_TRUE(ctx.map.InDrivable(c));
  }
}

TEST_P(Geometry, TrajectoryOverlappingAnAgentComesBackClear) {
  const SceneContext ctx = Corridor(-6.0, 6.0);
  RefineOptions options;
  options.backend = ParseBackend(GetParam());
  options.time_budget_s = 20.0;
  const RefineInput in = StraightPastAParkedCar();
  const RefineResult r = RefineTrajectory(in, &ctx, options);
  EXPECT_FALSE(r.before[Check::kCollision].Holds());
  EXPECT_TRUE(r.after[Check::kCollision].Holds()) << r.after.Summary();
  EXPECT_TRUE(r.feasible) << r.reason;
  // Known limitation (measured in solvers/ too): NLopt's AUGLAG stalls when the clearance constraints are active;
  // the refiner must then return a flagged fallback that is clear of the agent (checked above).
  if (options.backend == Backend::kNloptAuglag && r.source != Source::kRefined) {
    EXPECT_FALSE(r.reason.empty());
    std::cout << "known limitation: nlopt-auglag returned a flagged fallback: " << r.reason << "\n";
  } else {
    EXPECT_EQ(r.source, Source::kRefined) << r.reason;
  }
}

TEST_P(Geometry, CorridorNarrowerThanTheCarGivesAFlaggedFallback) {
  const SceneContext ctx = Corridor(-1.0, 1.0);  // 2.0 m < 2.297 m
  RefineOptions options;
  options.backend = ParseBackend(GetParam());
  options.time_budget_s = 20.0;
  RefineInput in;
  in.initial = Start(8.0);
  in.trajectory = NavsimFrom([](double t) { return Vec2(8 * t, 0.0); });
  const RefineResult r = RefineTrajectory(in, &ctx, options);
  EXPECT_FALSE(r.feasible);
  EXPECT_TRUE(r.fallback);
  EXPECT_FALSE(r.reason.empty());
  EXPECT_FALSE(r.after[Check::kDrivable].Holds());
  // never worse than the input on the drivable area
  EXPECT_LE(r.after[Check::kDrivable].steps, r.before[Check::kDrivable].steps);
}

// The largest lead of `r` over the input along the input's heading, at the input's own timestamps.
double MaxLead(const RefineInput& in, const RefineResult& r) {
  double lead = -1e9;
  for (size_t i = 0; i < r.resampled.size(); ++i) {
    const Pose2& p = in.trajectory.Points()[i].pose;
    lead = std::max(lead, (r.resampled[i].x - p.x) * std::cos(p.heading) + (r.resampled[i].y - p.y) * std::sin(p.heading));
  }
  return lead;
}

// A sample that stops more abruptly than the limits allow (10 m/s until 3 s, standing at 32.5 m from 3.5 s). The
// refined plan must brake earlier; with the lead weight it stops where the sample stops instead of overrunning
// the stop (the overrun is what turned a sample's stop before a pedestrian into a TTC failure, docs/planning.md).
class LeadWeight : public ::testing::TestWithParam<std::string> {};

// Ipopt and Ceres only: SLSQP needs 30 s here (the same numbers as Ipopt when it was run).
TEST_P(LeadWeight, KeepsAnAbruptStopFromBeingOverrun) {
  RefineOptions options;
  options.backend = ParseBackend(GetParam());
  options.time_budget_s = 20.0;
  RefineInput in;
  in.initial = Start(10.0);
  in.trajectory = NavsimFrom([](double t) {
    return Vec2(t < 3.0 ? 10 * t : t < 3.5 ? 30 + 10 * (t - 3) - 10 * (t - 3) * (t - 3) : 32.5, 0.0);
  });
  options.weights.lead = 0.0;
  const RefineResult free_lead = RefineTrajectory(in, nullptr, options);
  options.weights.lead = 10.0;
  const RefineResult held = RefineTrajectory(in, nullptr, options);
  ASSERT_TRUE(free_lead.feasible) << free_lead.reason;
  ASSERT_TRUE(held.feasible) << held.reason;
  EXPECT_EQ(held.source, Source::kRefined) << held.reason;
  std::cout << GetParam() << ": lead over the sample " << MaxLead(in, free_lead) << " m (weight 0), "
            << MaxLead(in, held) << " m (weight 10)\n";
  EXPECT_GT(MaxLead(in, free_lead), 1.0);
  EXPECT_LT(MaxLead(in, held), 0.3);
}
INSTANTIATE_TEST_SUITE_P(Backends, LeadWeight, ::testing::Values("ipopt", "ceres"), BackendTestName);

INSTANTIATE_TEST_SUITE_P(Backends, Geometry,
                         ::testing::Values("ipopt", "ceres", "nlopt-slsqp", "nlopt-auglag"), BackendTestName);

// Near the boundary (where the refiner's drivable rows bind) the field is exact up to its interpolation error,
// wherever the boundary falls between cell centres: edges at offsets from the grid and at an angle, a
// notch (concave and convex corners), an acute tip, and a seam between two polygons that is not boundary.
TEST(DrivableFieldTest, IsExactNearTheBoundary) {
  for (const double offset : {0.0, 0.01, 0.05, 0.11, 0.124, 0.126, 0.19, 0.24}) {
    // Two lanes sharing the seam y = offset + 3.5 (not a boundary), a slanted end, and an L-shaped notch.
    const double y0 = offset, y1 = offset + 3.5, y2 = offset + 7.0;
    const Polygon lower({{0, y0}, {30, y0}, {34, y1}, {0, y1}});
    const Polygon upper({{0, y1}, {34, y1}, {38, y2}, {12, y2}, {12, y2 - 1.5}, {6, y2 - 1.5}, {6, y2}, {0, y2}});
    const std::vector<Polygon> lanes{lower, upper};
    const DrivableField f =
        DrivableField::Build(lanes, Eigen::AlignedBox2d(Vec2(0, 0), Vec2(38, 7)), 0.25, 3.0);  // a fixed grid
    // Their union, drawn by hand: its boundary has no seam.
    const Polygon both({{0, y0}, {30, y0}, {38, y2}, {12, y2}, {12, y2 - 1.5}, {6, y2 - 1.5}, {6, y2}, {0, y2}});
    const auto exact = [&](const Vec2& p) { return -both.SignedDistance(p); };
    // worst |error| and worst overestimate within 1 m of the boundary, and |error| away from the corners
    double worst = 0.0, over = 0.0, straight = 0.0;
    for (double x = -1.0; x <= 39.0; x += 0.173) {
      for (double y = y0 - 1.0; y <= y2 + 1.0; y += 0.137) {
        const Vec2 p(x, y);
        const double e = exact(p);
        if (std::abs(e) > 1.0) continue;
        const double err = f.Depth(p) - e;
        worst = std::max(worst, std::abs(err));
        over = std::max(over, err);
        // away from the medial axis (where two edges are about as near), the field has no ridge to interpolate
        std::vector<double> to_edge;
        const auto& r = both.Ring();
        for (size_t k = 0; k < r.size(); ++k) to_edge.push_back(PointSegmentDistance(p, r[k], r[(k + 1) % r.size()]));
        std::sort(to_edge.begin(), to_edge.end());
        if (to_edge[1] - to_edge[0] > 1.0) straight = std::max(straight, std::abs(err));
      }
    }
    EXPECT_LT(over, 0.05) << "offset " << offset;  // the refiner's default drivable margin is 0.1 m
    EXPECT_LT(worst, 0.1) << "offset " << offset;
    EXPECT_LT(straight, 0.01) << "offset " << offset;
  }
}

TEST(DrivableFieldTest, MatchesExactSignedDistanceWithinACell) {
  const Polygon poly({{0, 0}, {20, 0}, {20, 10}, {10, 16}, {0, 10}});
  const DrivableField f = DrivableField::Build({poly}, poly.Bounds(), 0.2, 4.0);
  double worst = 0.0;
  for (double x = -2; x <= 22; x += 0.37) {
    for (double y = -2; y <= 17; y += 0.41) {
      worst = std::max(worst, std::abs(f.Depth(Vec2(x, y)) + poly.SignedDistance(Vec2(x, y))));
    }
  }
  EXPECT_LT(worst, 0.2);
  // gradient of the smooth field matches its own finite differences
  Vec2 g;
  const Vec2 p(3.33, 4.71);
  (void)f.Depth(p, &g);
  const double h = 1e-5;
  EXPECT_NEAR(g.x(), (f.Depth(p + Vec2(h, 0)) - f.Depth(p - Vec2(h, 0))) / (2 * h), 1e-5);
  EXPECT_NEAR(g.y(), (f.Depth(p + Vec2(0, h)) - f.Depth(p - Vec2(0, h))) / (2 * h), 1e-5);
}

// The derivative checks' problem: a lane change at 8 m/s in a corridor, next to a slower car in the target lane.
struct DerivativeCase {
  SceneContext ctx = Corridor(-3.0, 3.5);
  Obstacle other;
  internal::Reference ref;
  VehicleParameters vehicle;
  std::vector<BicycleControl> u0;
  DerivativeCase(const InitialState& init, const RefineOptions& options) {
    other.id = "other";
    other.length = 4.5;
    other.width = 1.9;
    other.center = Trajectory({{0.0, {20.0, 3.0, 0.1}}, {5.0, {40.0, 3.0, 0.1}}});
    ref = internal::MakeReference(NavsimFrom([](double t) { return Vec2(8 * t, 2.0 * std::min(1.0, t / 3.0)); }), init,
                                  options);
    u0 = internal::Enforce(internal::DenseReference(ref, init, options), init, vehicle, options);
  }
};

TEST(FormulationTest, DerivativesOfEveryTermMatchFiniteDifferences) {
  RefineOptions options;
  options.weights.lead = 3.0;  // its rows are 0 otherwise
  InitialState init = Start(8.0);
  init.acceleration = 0.3;
  init.steering = 0.02;
  const DerivativeCase c(init, options);
  const internal::Formulation f =
      internal::BuildFormulation(c.ref, init, c.vehicle, {c.other}, &c.ctx.field, c.u0, options);
  bool has_clearance = false, has_drivable = false;
  for (const auto& t : f.problem.terms()) {
    has_clearance |= t.name.rfind("clearance", 0) == 0;
    has_drivable |= t.name.rfind("drivable", 0) == 0;
  }
  ASSERT_TRUE(has_clearance);
  ASSERT_TRUE(has_drivable);
  Eigen::VectorXd x = f.problem.initial();
  for (int i = 0; i < x.size(); ++i) x[i] += 0.01 * std::sin(1.7 * i);  // off the roll-out, off grid nodes
  Eigen::VectorXd lambda(f.problem.num_constraints());
  for (int i = 0; i < lambda.size(); ++i) lambda[i] = std::cos(0.3 * i);
  const solvers::DerivativeCheck check = solvers::CheckDerivatives(f.problem, x, 1e-6, 1.0, lambda);
  EXPECT_LT(check.gradient_error, 1e-5) << check.worst;
  EXPECT_LT(check.jacobian_error, 1e-5) << check.worst;
  EXPECT_LT(check.hessian_error, 1e-3) << check.worst;
}

// Clearance rows per step k (terms "clearance_<id>_d<i>_<k>").
std::map<int, int> ClearanceRowsPerStep(const solvers::Problem& problem) {
  std::map<int, int> rows;
  for (const auto& t : problem.terms()) {
    if (t.name.rfind("clearance", 0) != 0) continue;
    rows[std::stoi(t.name.substr(t.name.rfind('_') + 1))] += t.num_outputs;
  }
  return rows;
}

// Disc-pair screening (RefineOptions::clearance_screen): pairs far apart at the input leave the problem, the
// near ones stay (some steps keep only part of the 3 x 3), and the refined trajectory is the one of the
// unscreened problem, since the screened pairs are inactive at its optimum.
TEST(FormulationTest, ClearanceScreenDropsOnlyFarDiscPairs) {
  RefineOptions screened;
  RefineOptions all = screened;
  all.clearance_screen = kEveryDiscPair;
  InitialState init = Start(8.0);
  const DerivativeCase c(init, screened);
  ASSERT_EQ(internal::DiscCover(c.vehicle.length, c.vehicle.width, false).offsets.size(), 3u);
  ASSERT_EQ(internal::DiscCover(c.other.length, c.other.width, false).offsets.size(), 3u);
  const std::map<int, int> rows_screened = ClearanceRowsPerStep(
      internal::BuildFormulation(c.ref, init, c.vehicle, {c.other}, &c.ctx.field, c.u0, screened).problem);
  const std::map<int, int> rows_all = ClearanceRowsPerStep(
      internal::BuildFormulation(c.ref, init, c.vehicle, {c.other}, &c.ctx.field, c.u0, all).problem);
  int total_screened = 0, total_all = 0, partial = 0;
  for (const auto& [k, n] : rows_all) {
    EXPECT_EQ(n, 9) << "step " << k;
    total_all += n;
  }
  for (const auto& [k, n] : rows_screened) {
    total_screened += n;
    partial += n < 9 ? 1 : 0;
  }
  EXPECT_GT(total_screened, 0);
  EXPECT_GT(partial, 0);
  EXPECT_LT(total_screened, total_all);

  const SceneContext ctx = Corridor(-6.0, 6.0);
  const RefineInput in = StraightPastAParkedCar();
  for (const Backend b : {Backend::kIpopt, Backend::kCeres}) {
    screened.backend = all.backend = b;
    screened.time_budget_s = all.time_budget_s = 20.0;
    // Solved tighter than the refiner's default early stop (NLP error 1e-2), so that "the same optimum" below is a
    // statement about the two problems, not about where two runs happened to stop.
    screened.solver.ipopt.acceptable_tolerance = all.solver.ipopt.acceptable_tolerance = 1e-4;
    const RefineResult a = RefineTrajectory(in, &ctx, screened);
    const RefineResult u = RefineTrajectory(in, &ctx, all);
    ASSERT_EQ(a.source, Source::kRefined) << ToString(b) << ": " << a.reason;
    ASSERT_EQ(u.source, Source::kRefined) << ToString(b) << ": " << u.reason;
    EXPECT_TRUE(a.after[Check::kCollision].Holds()) << ToString(b) << ": " << a.after.Summary();
    EXPECT_TRUE(u.after[Check::kCollision].Holds()) << ToString(b) << ": " << u.after.Summary();
    // Ipopt solves both to the same optimum. Ceres' penalty rounds end where they stall, which depends on the
    // path and the rows (here 0.001 short of the disc bound, clear by boxes): its results are only checked clear.
    if (b != Backend::kIpopt) continue;
    double gap = 0.0;
    for (size_t k = 0; k < a.states.size(); ++k)
      gap = std::max(gap, std::hypot(a.states[k].x - u.states[k].x, a.states[k].y - u.states[k].y));
    EXPECT_LT(gap, 1e-3) << a.solver_message << " | " << u.solver_message;
  }
}

// The screen judges pairs at the input's poses; a refined trajectory that falls far behind its input (here an
// input accelerating at 6 m/s^2, 2.5 times the limit) meets a car crossing where the input had long passed.
// The screened solve collides there, and the refiner solves again with every pair. (Neither backend then finds
// a clear refinement from this start, 7 m inside the crossing car's path: both return the flagged stopping
// profile, which is clear. The clear refinements are TrajectoryOverlappingAnAgentComesBackClear's.)
TEST(RefineTrajectory, ACollisionThePairScreenMissedIsSolvedAgainWithEveryPair) {
  const SceneContext ctx = Corridor(-6.0, 6.0);
  RefineInput in;
  in.initial = Start(8.0);
  in.trajectory = NavsimFrom([](double t) { return Vec2(8 * t + 3 * t * t, 0.0); });
  Obstacle crossing;  // crosses x = 36 m at 3.2 s, at 10 m/s
  crossing.id = "crossing";
  crossing.length = 4.5;
  crossing.width = 1.9;
  crossing.center = Trajectory({{0.0, {36.0, -32.0, kPi / 2}}, {5.0, {36.0, 18.0, kPi / 2}}});
  in.obstacles.push_back(crossing);
  // The retry is the refiner's, not a backend's: the two fast backends show it.
  for (const Backend b : {Backend::kIpopt, Backend::kCeres}) {
    RefineOptions options;
    options.backend = b;
    options.time_budget_s = 20.0;
    const RefineResult r = RefineTrajectory(in, &ctx, options);
    EXPECT_TRUE(r.before[Check::kCollision].Holds());  // the input is far ahead of the crossing car
    EXPECT_EQ(r.solver_message.rfind("second solve", 0), 0u) << r.solver_message;
    EXPECT_TRUE(r.after[Check::kCollision].Holds()) << ToString(b) << ": " << r.after.Summary();
    if (r.source != Source::kRefined) {
      EXPECT_TRUE(r.fallback);
      EXPECT_FALSE(r.reason.empty());
    }
  }
}

// The disc cover holds the whole box and sticks out of its long sides by at most kDiscExcess: a car keeps
// 3 discs, a 12 m truck gets 7 (3 would reach 1.1 m past its sides, into the next lane).
TEST(FormulationTest, DiscCoverHoldsTheBoxAndHugsItsSides) {
  struct Box {
    double l, w;
    size_t discs;
  };
  for (const Box& b : {Box{4.5, 1.9, 3}, Box{5.3, 1.8, 4}, Box{12.0, 2.5, 7}, Box{1.5, 2.0, 1}}) {
    const internal::Discs d = internal::DiscCover(b.l, b.w, false);
    EXPECT_EQ(d.offsets.size(), b.discs) << b.l << " x " << b.w;
    if (b.l > b.w) {
      EXPECT_LE(d.radius - 0.5 * b.w, internal::kDiscExcess + 1e-9) << b.l << " x " << b.w;
    }
    double worst = -1e9;  // max over box points of (distance to the nearest centre - radius)
    for (double x = -0.5 * b.l; x <= 0.5 * b.l + 1e-9; x += b.l / 97) {
      for (double y : {-0.5 * b.w, 0.0, 0.5 * b.w}) {
        double nearest = 1e9;
        for (double o : d.offsets) nearest = std::min(nearest, std::hypot(x - o, y));
        worst = std::max(worst, nearest - d.radius);
      }
    }
    EXPECT_LE(worst, 1e-9) << b.l << " x " << b.w;
  }
  EXPECT_EQ(internal::DiscCover(0.5, 0.5, true).offsets.size(), 1u);
}

class ShootingDerivatives : public ::testing::TestWithParam<double> {};

TEST_P(ShootingDerivatives, MatchFiniteDifferences) {
  RefineOptions options;
  options.shooting_knot_interval = GetParam();
  options.weights.lead = 3.0;
  InitialState init = Start(8.0);
  init.acceleration = -0.2;
  init.steering = -0.01;
  const DerivativeCase c(init, options);
  const internal::Formulation f =
      internal::BuildShootingFormulation(c.ref, init, c.vehicle, {c.other}, &c.ctx.field, c.u0, options);
  ASSERT_TRUE(f.shooting);
  // 0.1 s: the 80 controls; 0.5 s: 9 knots of (acceleration, steering rate).
  ASSERT_EQ(f.problem.num_variables(), GetParam() < 0.2 ? 2 * kSteps : 18);
  ASSERT_GE(f.problem.terms().size(), 4u);  // cost, limits, drivable, clearance chunk(s)
  EXPECT_EQ(f.problem.terms()[3].name.rfind("shooting_clearance_other", 0), 0u) << f.problem.terms()[3].name;
  Eigen::VectorXd x = f.problem.initial();
  for (int i = 0; i < x.size(); ++i) x[i] += 0.01 * std::sin(1.3 * i);
  const solvers::DerivativeCheck check = solvers::CheckDerivatives(f.problem, x, 1e-6);
  EXPECT_LT(check.gradient_error, 1e-5) << check.worst;
  EXPECT_LT(check.jacobian_error, 1e-5) << check.worst;
  // The knots stand for the controls they interpolate: the solution's 40 controls are linear between knots,
  // and fitting knots to them gives the knots back.
  const std::vector<BicycleControl> u = internal::SolutionControls(f, x);
  ASSERT_EQ(u.size(), static_cast<size_t>(kSteps));
  const Eigen::VectorXd back = internal::FitKnots(u, f.knot_ratio);
  EXPECT_LT((back - x).cwiseAbs().maxCoeff(), 1e-9);
  if (f.knot_ratio == 5) {
    EXPECT_NEAR(u[2].acceleration, 0.6 * x[0] + 0.4 * x[2], 1e-12);  // step 2: 2/5 of the way to knot 1
    EXPECT_NEAR(u[5].steering_rate, x[3], 1e-12);                    // step 5 is knot 1
  }
}
INSTANTIATE_TEST_SUITE_P(KnotIntervals, ShootingDerivatives, ::testing::Values(0.1, 0.5));

TEST(RefineOptionsTest, ShootingKnotIntervalIsChecked) {
  RefineOptions options;
  options.shooting_knot_interval = 0.25;  // not a whole multiple of the 0.1 s step
  try {
    options.Validate();
    FAIL() << "0.25 s accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("shooting_knot_interval"), std::string::npos) << e.what();
  }
  options.shooting_knot_interval = 0.3;  // any whole multiple is (issue 26)
  EXPECT_NO_THROW(options.Validate());
}

// A 4.6 x 1.9 m car driving along y = 0 from x0 at a constant speed (8 poses at 0.5 s).
AgentTrack StraightAgent(const std::string& id, double x0, double speed) {
  AgentTrack track;
  track.agent.id = id;
  track.agent.length = 4.6;
  track.agent.width = 1.9;
  std::vector<TrajectoryPoint> pts;
  for (int i = 1; i <= 8; ++i) pts.push_back({0.5 * i, {x0 + speed * 0.5 * i, 0.0, 0.0}});
  track.agent.center = Trajectory(std::move(pts));
  track.initial = AgentInitialState(track.agent, Pose2(x0, 0.0, 0.0), speed);
  return track;
}

// Without ego clearance the agents are still refined, and each mode's ego is exactly the refinement of its trajectory
// with no obstacles at all (even when it drives through an agent).
TEST(RefineSet, WithoutEgoClearanceTheEgoIgnoresEveryAgent) {
  const SceneContext ctx = Corridor(-6.0, 6.0);
  ModeInput mode;
  mode.ego = NavsimFrom([](double t) { return Vec2(9 * t, 0.0); });
  const AgentTrack track = StraightAgent("slow", 12.0, 2.0);  // in the ego's way
  mode.agents.push_back(track);
  SetOptions options;
  options.refine.backend = Backend::kSmooth;
  options.ego_clearance = false;
  const SetResult set = RefineSet({mode}, Start(9.0), VehicleParameters(), {}, &ctx, options);
  ASSERT_EQ(set.modes.size(), 1u);
  EXPECT_EQ(set.modes[0].agents.size(), 1u);  // the agent is still refined
  RefineInput alone;
  alone.trajectory = mode.ego;
  alone.initial = Start(9.0);
  alone.label = "ego mode 0";
  const RefineResult expected = RefineTrajectory(alone, &ctx, options.refine);
  ASSERT_EQ(set.modes[0].ego.dense.Size(), expected.dense.Size());
  for (size_t k = 0; k < expected.dense.Size(); ++k) {
    EXPECT_EQ(set.modes[0].ego.dense[k].pose.x, expected.dense[k].pose.x) << k;
    EXPECT_EQ(set.modes[0].ego.dense[k].pose.y, expected.dense[k].pose.y) << k;
  }
  options.ego_clearance = true;  // with clearance the same ego is flagged or moved: it would hit the agent
  const SetResult cleared = RefineSet({mode}, Start(9.0), VehicleParameters(), {}, &ctx, options);
  EXPECT_TRUE(cleared.modes[0].ego.fallback || !cleared.modes[0].ego.before[Check::kCollision].Holds());
}

// An agent flagged refine = false is left as given: no solve, its slot says so, and RefinedObstacle gives the agent as
// it came; the other agent of the mode is refined exactly as if it were alone.
TEST(RefineSet, AnAgentNotToRefineIsLeftAsGiven) {
  const SceneContext ctx = Corridor(-6.0, 6.0);
  ModeInput mode;
  mode.ego = NavsimFrom([](double t) { return Vec2(9 * t, 0.0); });
  mode.agents.push_back(StraightAgent("near", 30.0, 6.0));
  AgentTrack far = StraightAgent("far", 90.0, 6.0);
  far.refine = false;
  mode.agents.push_back(far);
  SetOptions options;
  options.refine.backend = Backend::kCeres;
  const SetResult set = RefineSet({mode}, Start(9.0), VehicleParameters(), {}, &ctx, options);
  ASSERT_EQ(set.modes[0].agents.size(), 2u);
  const RefineResult& skipped = set.modes[0].agents[1];
  EXPECT_EQ(skipped.backend, "none");
  EXPECT_EQ(skipped.reason, kNotRefinedReason);
  EXPECT_FALSE(skipped.feasible);  // nothing was verified
  EXPECT_EQ(skipped.iterations, 0);
  EXPECT_TRUE(skipped.dense.Empty());
  const Obstacle as_given = RefinedObstacle(far, skipped);
  ASSERT_EQ(as_given.center.Size(), far.agent.center.Size());
  for (size_t k = 0; k < as_given.center.Size(); ++k) EXPECT_EQ(as_given.center[k].pose.x, far.agent.center[k].pose.x);
  ModeInput alone = mode;
  alone.agents.pop_back();
  const SetResult single = RefineSet({alone}, Start(9.0), VehicleParameters(), {}, &ctx, options);
  const RefineResult& near = set.modes[0].agents[0];
  EXPECT_EQ(near.backend, "ceres");
  ASSERT_EQ(near.dense.Size(), single.modes[0].agents[0].dense.Size());
  for (size_t k = 0; k < near.dense.Size(); ++k)
    EXPECT_EQ(near.dense[k].pose.x, single.modes[0].agents[0].dense[k].pose.x) << k;
}

// An agent that drives off the end of the known map is refined without the map: the lanes missing beyond it are
// not off-road.
TEST(RefineSet, AnAgentDrivingOffTheKnownMapIsRefinedWithoutIt) {
  SceneContext ctx = Corridor(-6.0, 6.0);  // ends at x = 150
  ModeInput mode;
  mode.ego = NavsimFrom([](double t) { return Vec2(9 * t, 0.0); });
  const AgentTrack track = StraightAgent("fast", 110.0, 15.0);  // to x = 170
  mode.agents.push_back(track);
  SetOptions options;
  options.refine.backend = Backend::kCeres;
  EXPECT_FALSE(ctx.Leaves(track.agent.center));  // a context built by hand: the map is known everywhere
  const SetResult known = RefineSet({mode}, Start(9.0), VehicleParameters(), {}, &ctx, options);
  EXPECT_FALSE(known.modes[0].agents[0].before[Check::kDrivable].Holds()) << "the corridor ends at x = 150";
  // With the map known to its end, the drivable rows hold the agent on it: it brakes short of x = 150.
  const RefineResult& held = known.modes[0].agents[0];
  EXPECT_TRUE(held.after[Check::kDrivable].Holds()) << held.reason;
  EXPECT_TRUE(held.feasible) << held.reason;
  EXPECT_LT(held.dense[held.dense.Size() - 1].pose.x, 150.0 - 2.0);  // its centre, half a length short of the end
  EXPECT_TRUE(known.modes[0].agents[0].drivable_checked);
  ctx.known = Eigen::AlignedBox2d(Vec2(-30.0, -6.0), Vec2(150.0, 6.0));  // what FromScene would record
  EXPECT_TRUE(ctx.Leaves(track.agent.center));
  EXPECT_FALSE(ctx.Leaves(mode.ego));
  const SetResult beyond = RefineSet({mode}, Start(9.0), VehicleParameters(), {}, &ctx, options);
  const RefineResult& agent = beyond.modes[0].agents[0];
  EXPECT_FALSE(agent.drivable_checked);  // the map does not reach there
  EXPECT_TRUE(agent.before[Check::kDrivable].Holds());
  EXPECT_TRUE(agent.feasible) << agent.reason << " / " << agent.solver_message;
  EXPECT_GT(agent.dense[agent.dense.Size() - 1].pose.x, 160.0);  // not held back by a map that ends
  // The ego, inside the known map, is refined with it as before.
  ASSERT_EQ(beyond.modes[0].ego.dense.Size(), known.modes[0].ego.dense.Size());
  for (size_t k = 0; k < known.modes[0].ego.dense.Size(); ++k)
    EXPECT_EQ(beyond.modes[0].ego.dense[k].pose.x, known.modes[0].ego.dense[k].pose.x) << k;
}

// ... and so is one whose centre stays on it but whose front reaches its end (within the drivable margin): a
// drivable constraint would push it back in vain. One that stays clear of the end keeps the map.
TEST(RefineSet, AnAgentWhoseFrontReachesTheMapsEndIsRefinedWithoutIt) {
  SceneContext ctx = Corridor(-6.0, 6.0);
  ctx.known = Eigen::AlignedBox2d(Vec2(-30.0, -6.0), Vec2(150.0, 6.0));
  ModeInput mode;
  mode.ego = NavsimFrom([](double t) { return Vec2(9 * t, 0.0); });
  const AgentTrack reaching = StraightAgent("reaching", 110.0, 9.6);  // centre to x = 148.4, front to 150.7
  const AgentTrack short_of_it = StraightAgent("short", 100.0, 9.6);  // front to 140.7
  mode.agents = {reaching, short_of_it};
  SetOptions options;
  options.refine.backend = Backend::kCeres;
  EXPECT_FALSE(ctx.Leaves(reaching.agent.center));
  EXPECT_TRUE(ctx.Leaves(reaching.agent.center, 4.6, 1.9, options.refine.drivable_margin));
  EXPECT_FALSE(ctx.Leaves(short_of_it.agent.center, 4.6, 1.9, options.refine.drivable_margin));
  const SetResult set = RefineSet({mode}, Start(9.0), VehicleParameters(), {}, &ctx, options);
  const RefineResult& a = set.modes[0].agents[0];
  EXPECT_FALSE(a.drivable_checked);
  EXPECT_TRUE(a.feasible) << a.reason << " / " << a.solver_message;
  EXPECT_TRUE(set.modes[0].agents[1].drivable_checked);
  EXPECT_TRUE(set.modes[0].agents[1].feasible) << set.modes[0].agents[1].reason;
}

class RefineSetThreads : public ::testing::TestWithParam<std::string> {};

TEST_P(RefineSetThreads, SameResultForOneAndTwoThreads) {
  const SceneContext ctx = Corridor(-6.0, 6.0);
  std::vector<ModeInput> modes;
  for (int m = 0; m < 2; ++m) {
    ModeInput mode;
    const double lateral = 0.8 * m;
    mode.ego =
        NavsimFrom([lateral](double t) { return Vec2(9 * t + 0.4 * std::sin(3 * t), lateral * t / 4); });
    for (int a = 0; a < 2; ++a) {
      AgentTrack track;
      track.agent.id = "a" + std::to_string(a);
      track.agent.type = a == 0 ? AgentType::kVehicle : AgentType::kPedestrian;
      track.agent.length = a == 0 ? 4.6 : 0.6;
      track.agent.width = a == 0 ? 1.9 : 0.6;
      const double y = a == 0 ? 3.5 : -4.5;
      const double v = a == 0 ? 7.0 + m : 1.2;
      std::vector<TrajectoryPoint> pts;
      for (int i = 1; i <= 8; ++i) {
        const double t = 0.5 * i;
        pts.push_back({t, {15.0 + v * t + 0.3 * std::sin(7 * t), y + 0.1 * std::cos(5 * t), 0.0}});
      }
      track.agent.center = Trajectory(std::move(pts));
      track.initial = AgentInitialState(track.agent, Pose2(15.0, y, 0.0), v);
      mode.agents.push_back(track);
    }
    modes.push_back(mode);
  }
  SetOptions options;
  options.refine.time_budget_s = 20.0;
  options.refine.backend = ParseBackend(GetParam());
  options.threads = 1;
  const SetResult one = RefineSet(modes, Start(9.0), VehicleParameters(), {}, &ctx, options);
  options.threads = 2;
  const SetResult two = RefineSet(modes, Start(9.0), VehicleParameters(), {}, &ctx, options);
  ASSERT_EQ(one.modes.size(), two.modes.size());
  for (size_t m = 0; m < one.modes.size(); ++m) {
    const auto same = [](const RefineResult& a, const RefineResult& b) {
      ASSERT_EQ(a.dense.Size(), b.dense.Size());
      for (size_t k = 0; k < a.dense.Size(); ++k) {
        EXPECT_EQ(a.dense[k].pose.x, b.dense[k].pose.x);
        EXPECT_EQ(a.dense[k].pose.y, b.dense[k].pose.y);
        EXPECT_EQ(a.dense[k].pose.heading, b.dense[k].pose.heading);
      }
      EXPECT_EQ(a.source, b.source);
      EXPECT_EQ(a.iterations, b.iterations);
    };
    same(one.modes[m].ego, two.modes[m].ego);
    ASSERT_EQ(one.modes[m].agents.size(), 2u);
    for (size_t a = 0; a < 2; ++a) same(one.modes[m].agents[a], two.modes[m].agents[a]);
    EXPECT_EQ(one.modes[m].ego.source, Source::kRefined) << one.modes[m].ego.reason;
  }
}


// ceres also exercises the per-thread roll-out cache of the shooting terms.
INSTANTIATE_TEST_SUITE_P(Backends, RefineSetThreads, ::testing::Values("ipopt", "ceres"), BackendTestName);

// Shooting terms of different formulations keep apart in the roll-out cache (keyed by formulation, not by the
// variables' values alone), also when a problem is copied or stacked.
TEST(FormulationTest, ShootingTermsOfDifferentProblemsDoNotShareRollOuts) {
  RefineOptions options;
  const InitialState init = Start(8.0);
  VehicleParameters vehicle;
  const auto make = [&](double lateral) {
    const auto traj = NavsimFrom([lateral](double t) { return Vec2(8 * t, lateral * t / 4); });
    const internal::Reference ref = internal::MakeReference(traj, init, options);
    const auto u0 = internal::Enforce(internal::DenseReference(ref, init, options), init, vehicle, options);
    return internal::BuildShootingFormulation(ref, init, vehicle, {}, nullptr, u0, options);
  };
  const internal::Formulation a = make(0.0), b = make(3.0);
  const Eigen::VectorXd x = a.problem.initial();
  double ca = 0, cb = 0, ca2 = 0;
  ASSERT_TRUE(a.problem.EvalCost(x.data(), &ca));
  ASSERT_TRUE(b.problem.EvalCost(x.data(), &cb));  // the same point, another reference
  ASSERT_TRUE(a.problem.EvalCost(x.data(), &ca2));
  EXPECT_GT(std::abs(ca - cb), 1.0);
  EXPECT_EQ(ca, ca2);
  solvers::Problem stacked = a.problem;
  stacked.Append(b.problem, "b/");
  Eigen::VectorXd xx(2 * x.size());
  xx << x, x;
  double cs = 0;
  ASSERT_TRUE(stacked.EvalCost(xx.data(), &cs));
  EXPECT_NEAR(cs, ca + cb, 1e-9 * (1 + std::abs(cs)));
}

// The scene's field covers what a freeway ego reaches in 4 s: the logged future at t = 4 s, inside the map's
// polygons, is inside the field too (a fixed 70 m window read it as off-road).
TEST(SceneContextTest, FieldCoversTheHorizonOfAFastEgo) {
  const auto scenes =
      CutScenes(ReadCommonRoad(std::string(REWAM_SOURCE_DIR) + "/data/commonroad-fixtures/ZAM_Fixture-1_1_T-1.xml"));
  int checked = 0;
  for (const Scene& sc : scenes) {
    if (sc.ego.speed < 25.0 || !sc.ego.HasFuture() || sc.ego.future.back().t < 4.0 - 1e-6) continue;
    const SceneContext ctx = SceneContext::FromScene(sc);
    const Pose2 end = sc.ego.FutureTrajectory().PoseAt(4.0);
    const Vec2 centre = sc.ego.vehicle.CenterFromRearAxle(end).Position();
    const Vec2 d = centre - sc.ego.Current().pose.Position();
    if (d.cwiseAbs().maxCoeff() < 80.0) continue;  // outside the old window (70 m + 5 m padding)
    if (!ctx.map.InDrivable(centre)) continue;
    EXPECT_GT(ctx.field.Depth(centre), 0.0) << sc.id;
    // The point the test is about: a 70 m window reads the same point as off-road.
    EXPECT_LT(SceneContext::FromScene(sc, 70.0).field.Depth(centre), 0.0) << sc.id;
    if (++checked >= 3) break;
  }
  EXPECT_GT(checked, 0) << "no fast fixture scene found";
}

// The verification also runs the metric's own simulation (the LQR-tracked bicycle DAC sees) through the drivable
// check: a plan inside a corridor stays inside, one that runs past the corridor's end leaves it at the steps
// where the box has crossed, and the summary says so.
TEST(Verify, CountsTheStepsAtWhichTheMetricsSimulationLeavesTheDrivableArea) {
  const VehicleParameters car;
  const InitialState start = Start(8.0);
  std::vector<Pose2> dense, navsim;
  for (int k = 0; k <= 40; ++k) dense.push_back({0.8 * k, 0.0, 0.0});
  for (int i = 1; i <= 8; ++i) navsim.push_back({4.0 * i, 0.0, 0.0});
  const RefineOptions options;
  SceneContext open = Corridor(-2.5, 2.5);
  const Verification inside = Verify(dense, start, car, false, {}, &open, navsim, options);
  ASSERT_TRUE(inside.metric_computed);
  EXPECT_EQ(inside.metric_off_drivable_steps, 0);
  EXPECT_TRUE(inside[Check::kDrivable].Holds());

  SceneContext short_road;  // the road ends at x = 20 m: the front leaves it at about x = 16 m (rear axle)
  short_road.map.drivable.push_back(Polygon({{-30, -2.5}, {20, -2.5}, {20, 2.5}, {-30, 2.5}}));
  short_road.field =
      DrivableField::Build(short_road.map.drivable, Eigen::AlignedBox2d(Vec2(-30, -2.5), Vec2(20, 2.5)), 0.25, 5.0);
  const Verification past = Verify(dense, start, car, false, {}, &short_road, navsim, options);
  EXPECT_GT(past.metric_off_drivable_steps, 15);
  EXPECT_LT(past.metric_off_drivable_steps, 30);
  EXPECT_FALSE(past[Check::kDrivable].Holds());
  EXPECT_NE(past.Summary().find("metric leaves the drivable area"), std::string::npos) << past.Summary();
}

// A model sample that cuts a left turn at a four-way junction (the shipped model's level-4 ego of mode 3 in test
// scene syn-four_way-3003-0000010): its own simulation leaves the drivable area, and so does that of its
// refinement at the default 0.1 m drivable margin. The refiner solves it again 0.25 m deeper, where the simulation
// stays inside, although the input's did not (DAC 0 either way before the deeper solve).
TEST(RefineTrajectory, SolvesAgainDeeperWhenTheMetricsSimulationLeavesTheRoadEvenIfTheInputsDid) {
  GeneratorOptions g;
  g.seed = 3003;
  const Scene scene = SceneGenerator(g).Generate(10);
  ASSERT_EQ(scene.id, "syn-four_way-3003-0000010");
  const SceneContext ctx = SceneContext::FromScene(scene);
  RefineInput in;
  in.trajectory = JunctionTurn();
  in.initial = EgoInitialState(scene);
  in.vehicle = scene.ego.vehicle;
  RefineOptions o;
  o.backend = Backend::kCeres;
  const RefineResult r = RefineTrajectory(in, &ctx, o);
  EXPECT_GT(r.before.metric_off_drivable_steps, 0) << r.before.Summary();
  EXPECT_EQ(r.source, Source::kRefined) << r.reason;
  EXPECT_TRUE(r.feasible) << r.after.Summary();
  EXPECT_EQ(r.after.metric_off_drivable_steps, 0) << r.after.Summary();
  EXPECT_NE(r.solver_message.find("drivable margin 0.35"), std::string::npos) << r.solver_message;
}

// The metric guard (the NC/DAC rule on the PDMS itself): a plan the metric finds off the road where the input is
// on it goes back to the enforced input when that one is no worse, else to the input; a plan no worse stays.
TEST(GuardWithMetric, AWorsePlanFallsBackToTheEnforcedInputThenToTheInput) {
  GeneratorOptions g;
  g.seed = 5;
  const Scene scene = SceneGenerator(g).Generate(0);
  const eval::SceneEvaluator evaluator(scene);
  const std::vector<Pose2> input = ToNavsimPoses(scene.ego.FutureTrajectory());
  ASSERT_EQ(input.size(), 8u);
  const eval::SubScores in = evaluator.Evaluate(input);
  ASSERT_EQ(in.dac, 1.0) << "the expert stays on the road";
  std::vector<Pose2> off_road = input;
  for (size_t i = 2; i < off_road.size(); ++i) off_road[i] = Compose(off_road[i], Pose2{0.0, 40.0, 0.0});
  ASSERT_LT(evaluator.Evaluate(off_road).dac, 1.0);
  const auto refined_off_road = [&] {
    RefineResult r;
    r.source = Source::kRefined;
    r.feasible = true;
    r.resampled = off_road;
    r.dense = Trajectory::FromPoses(off_road, 0.5, 0.5);
    r.states.resize(41);
    return r;
  };
  RefineResult::Fallback enforced;
  enforced.resampled = input;
  enforced.resampled.back() = Compose(input.back(), Pose2{-0.2, 0.0, 0.0});  // a little short of the input, on the road
  enforced.dense = Trajectory::FromPoses(enforced.resampled, 0.5, 0.5);
  enforced.max_displacement = 0.2;

  RefineResult a = refined_off_road();
  a.enforced = enforced;
  eval::SubScores before, after;
  EXPECT_TRUE(GuardWithMetric(evaluator, input, &a, &before, &after));
  EXPECT_EQ(a.source, Source::kEnforced);
  EXPECT_TRUE(a.fallback);
  EXPECT_EQ(a.resampled.back().x, enforced.resampled.back().x);
  EXPECT_EQ(a.max_displacement, 0.2);
  EXPECT_EQ(a.feasible, enforced.verification.Feasible());
  EXPECT_FALSE(a.enforced.has_value());
  EXPECT_EQ(after.dac, 1.0);
  EXPECT_NE(a.reason.find("returned enforced"), std::string::npos) << a.reason;

  RefineResult b = refined_off_road();  // no enforced fallback: the input
  EXPECT_TRUE(GuardWithMetric(evaluator, input, &b));
  EXPECT_EQ(b.source, Source::kInput);
  EXPECT_EQ(b.resampled.back().x, input.back().x);
  EXPECT_TRUE(b.dense.Empty());
  EXPECT_TRUE(b.states.empty());
  EXPECT_NE(b.reason.find("returned input"), std::string::npos) << b.reason;

  RefineResult c = refined_off_road();  // an enforced fallback that leaves the road too: the input
  c.enforced = enforced;
  c.enforced->resampled = off_road;
  EXPECT_TRUE(GuardWithMetric(evaluator, input, &c));
  EXPECT_EQ(c.source, Source::kInput);
  EXPECT_NE(c.reason.find("worse too"), std::string::npos) << c.reason;

  RefineResult d = refined_off_road();  // no worse than the input: kept
  d.resampled = input;
  EXPECT_FALSE(GuardWithMetric(evaluator, input, &d));
  EXPECT_EQ(d.source, Source::kRefined);
  EXPECT_FALSE(d.fallback);
}

// offer_enforced = false (RefineSet's agents) skips verifying the enforced input when the refined result holds:
// the returned trajectory is the same bits, only the fallback offered to GuardWithMetric is missing.
TEST(RefineTrajectory, NotOfferingTheEnforcedInputChangesNothingElse) {
  const SceneContext ctx = Corridor(-6.0, 6.0);
  for (const char* backend : {"ipopt", "ceres"}) {
    RefineOptions options;
    options.backend = ParseBackend(backend);
    options.time_budget_s = 20.0;
    RefineInput in;
    in.initial = Start(8.0);
    in.trajectory = NavsimFrom([](double t) { return Vec2(8 * t + 0.2 * std::sin(3 * t), 0.3 * std::sin(t)); });
    const RefineResult offered = RefineTrajectory(in, &ctx, options);
    options.offer_enforced = false;
    const RefineResult not_offered = RefineTrajectory(in, &ctx, options);
    ASSERT_EQ(offered.source, Source::kRefined) << backend << ": " << offered.reason;
    EXPECT_TRUE(offered.enforced.has_value()) << backend << ": a smooth input's enforced version verifies";
    EXPECT_FALSE(not_offered.enforced.has_value()) << backend;
    ASSERT_EQ(offered.resampled.size(), not_offered.resampled.size());
    for (size_t i = 0; i < offered.resampled.size(); ++i) {
      EXPECT_EQ(offered.resampled[i].x, not_offered.resampled[i].x) << backend << " " << i;
      EXPECT_EQ(offered.resampled[i].y, not_offered.resampled[i].y) << backend << " " << i;
      EXPECT_EQ(offered.resampled[i].heading, not_offered.resampled[i].heading) << backend << " " << i;
    }
    EXPECT_EQ(offered.after.Summary(), not_offered.after.Summary());
  }
}

TEST(RefineOptionsTest, BadOptionsNameTheField) {
  RefineOptions o;
  o.margin = 1.5;
  try {
    o.Validate();
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("margin"), std::string::npos);
  }
  EXPECT_THROW((void)ParseBackend("gurobi"), Error);
  RefineWeights w;
  SetWeight(&w, "lead=2.5");
  EXPECT_EQ(w.lead, 2.5);
  for (const char* bad : {"lead", "leed=1", "lead=", "lead=-1", "lead=1x", "lead=nan", "=3"}) {
    try {
      SetWeight(&w, bad);
      FAIL() << bad << " accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(bad), std::string::npos) << e.what();
    }
  }
  EXPECT_EQ(w.lead, 2.5);
}

// ---- issue 28 item 1: "feasible" is what the verification says, for every source ---------------------------------
// Each case below returned its input with feasible = 1 (`rewam refine`, every backend) while the report's `before`
// said "metric comfort fails" or "metric leaves the drivable area": the input's finite differences ignored the
// initial state and motion across the heading, and the metric's checks did not count in the status.

// 8 poses at 0.5 .. 4 s.
Trajectory Poses8(const std::function<Pose2(double)>& p) {
  std::vector<TrajectoryPoint> pts;
  for (int i = 1; i <= 8; ++i) pts.push_back({0.5 * i, p(0.5 * i)});
  return Trajectory(std::move(pts));
}

// The claim holds as the verification states it, and the input is never returned "feasible" when its own
// verification fails.
void ExpectHonest(const RefineResult& r, const std::string& what) {
  EXPECT_EQ(r.feasible, r.after.Feasible()) << what;
  if (r.feasible) {
    EXPECT_TRUE(r.after.MetricHolds()) << what << ": " << r.after.Summary();
    EXPECT_TRUE(r.after.comfort_metric.Comfortable()) << what;
  }
  if (r.source == Source::kInput) {
    EXPECT_EQ(r.feasible, r.before.Feasible()) << what;
  }
}

TEST(Issue28, AStandingStillPlanAt40MetresPerSecondIsNotFeasibleOnAnyBackend) {
  for (const std::string& name : BackendNames()) {
    RefineInput in;
    in.initial = Start(40.0);
    in.trajectory = Poses8([](double) { return Pose2(); });
    RefineOptions o;
    o.backend = ParseBackend(name);
    const RefineResult r = RefineTrajectory(in, nullptr, o);
    EXPECT_FALSE(r.before.Feasible()) << name << ": " << r.before.Summary();
    EXPECT_FALSE(r.before[Check::kLonAccel].Holds()) << name;
    EXPECT_NEAR(r.before[Check::kLonAccel].time, 0.0, 1e-9) << name;  // it fails from the start
    EXPECT_FALSE(r.source == Source::kInput && r.feasible) << name;
    ExpectHonest(r, name);
  }
}

TEST(Issue28, ASidewaysJumpAt40MetresPerSecondIsNotFeasibleOnAnyBackend) {
  for (const std::string& name : BackendNames()) {
    RefineInput in;
    in.initial = Start(40.0);
    in.trajectory = Poses8([](double t) { return Pose2(40.0 * t, 3.5, 0.0); });
    RefineOptions o;
    o.backend = ParseBackend(name);
    const RefineResult r = RefineTrajectory(in, nullptr, o);
    EXPECT_FALSE(r.before.Feasible()) << name;
    EXPECT_FALSE(r.before[Check::kLatAccel].Holds()) << name << ": " << r.before.Summary();
    EXPECT_FALSE(r.source == Source::kInput && r.feasible) << name;
    ExpectHonest(r, name);
  }
}

TEST(Issue28, AStandingStillPlanAt10MetresPerSecondIsNotFeasible) {
  RefineInput in;
  in.initial = Start(10.0);
  in.trajectory = Poses8([](double) { return Pose2(); });
  for (const char* name : {"ceres", "ipopt", "smooth"}) {
    RefineOptions o;
    o.backend = ParseBackend(name);
    const RefineResult r = RefineTrajectory(in, nullptr, o);
    EXPECT_FALSE(r.before.Feasible()) << name;
    EXPECT_FALSE(r.source == Source::kInput && r.feasible) << name;
    ExpectHonest(r, name);
  }
}

// The synthetic sample's syn-car_following-0-0000000 (ego at 10 m/s) with 8 poses at the origin, with Ceres: the
// input came back feasible = 1 although its metric comfort failed. Whatever is returned now, its claim holds for the
// scene's own PDMS evaluator.
TEST(Issue28, TheSyntheticCarFollowingSceneStandingStillWithCeres) {
  const Scene scene =
      ReadScene(std::string(REWAM_SOURCE_DIR) + "/data/synthetic/sample.jsonl", "syn-car_following-0-0000000");
  const SceneContext context = SceneContext::FromScene(scene);
  const eval::SceneEvaluator evaluator(scene);
  RefineInput in;
  in.initial = EgoInitialState(scene);
  in.vehicle = scene.ego.vehicle;
  in.obstacles = SceneObstacles(scene);
  const std::vector<Pose2> still(8, Pose2());
  in.trajectory = Trajectory::FromPoses(still, kNavsimInterval, kNavsimInterval);
  RefineOptions o;
  o.backend = Backend::kCeres;
  RefineResult r = RefineTrajectory(in, &context, o);
  (void)GuardWithMetric(evaluator, still, &r);
  EXPECT_FALSE(r.before.Feasible()) << r.before.Summary();
  EXPECT_FALSE(r.source == Source::kInput && r.feasible);
  ExpectHonest(r, "ceres");
  if (r.feasible) {
    const eval::SubScores s = evaluator.Evaluate(r.resampled);
    EXPECT_EQ(s.comfort, 1.0);
    EXPECT_EQ(s.dac, 1.0);
  }
}

// A car overlapping the ego at t = 0 was skipped for the whole horizon, so plans through it were "feasible".
TEST(Issue28, AnAgentOverlappingAtTimeZeroCountsAsACollision) {
  RefineInput in;
  in.initial = Start(10.0);
  in.trajectory = Poses8([](double t) { return Pose2(10.0 * t, 0.0, 0.0); });
  Obstacle beside;
  beside.id = "beside";
  beside.length = 4.5;
  beside.width = 1.8;
  beside.center = Trajectory({{0.0, {1.5, 0.0, 0.0}}, {5.0, {51.5, 0.0, 0.0}}});  // alongside, at the ego's speed
  in.obstacles.push_back(beside);
  const RefineResult r = RefineTrajectory(in, nullptr, RefineOptions{});
  EXPECT_FALSE(r.before[Check::kCollision].Holds());
  EXPECT_EQ(r.before[Check::kCollision].steps, 41);
  EXPECT_NEAR(r.before[Check::kCollision].time, 0.0, 1e-9);
  EXPECT_EQ(r.before.metric_collision_steps, 41);
  EXPECT_FALSE(r.feasible) << ToString(r.source) << ": " << r.after.Summary();
  ExpectHonest(r, "ipopt");
}

// A consistent input (the initial speed held, no motion across the heading) still verifies: the stricter finite
// differences reject only what the bounds reject.
TEST(Issue28, AConsistentInputStillVerifies) {
  RefineInput in;
  in.initial = Start(10.0);
  in.trajectory = Poses8([](double t) { return Pose2(10.0 * t, 0.0, 0.0); });
  const RefineResult r = RefineTrajectory(in, nullptr, RefineOptions{});
  EXPECT_TRUE(r.before.Feasible()) << r.before.Summary();
  EXPECT_TRUE(r.feasible);
}

// ---- issue 28 item 6: the deadline is a safety net, counted ------------------------------------------------------
TEST(Issue28, DeadlineHitsAreCountedAndNoneAtTheDefaultsOnAnEasyPlan) {
  const RefineInput in = StraightPastAParkedCar();
  for (const char* name : {"ceres", "ipopt", "nlopt-slsqp"}) {
    RefineOptions o;
    o.backend = ParseBackend(name);
    o.time_budget_s = 1e-7;  // no solve fits in 0.1 microsecond
    const RefineResult cut = RefineTrajectory(in, nullptr, o);
    EXPECT_GE(cut.deadline_hits, 1) << name << ": " << cut.solver_message;
    o.time_budget_s = 1e6;
    const RefineResult a = RefineTrajectory(in, nullptr, o), b = RefineTrajectory(in, nullptr, o);
    EXPECT_EQ(a.deadline_hits, 0) << name;
    ASSERT_EQ(a.controls.size(), b.controls.size()) << name;
    for (size_t k = 0; k < a.controls.size(); ++k) {
      EXPECT_EQ(a.controls[k].acceleration, b.controls[k].acceleration) << name << " step " << k;
      EXPECT_EQ(a.controls[k].steering_rate, b.controls[k].steering_rate) << name << " step " << k;
    }
  }
}

}  // namespace
}  // namespace rewam::refine
