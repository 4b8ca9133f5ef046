// Collisions between the verification's 0.1 s samples (issue 26): the continuous check of the ego's and each
// obstacle's box (refine/src/swept_collision.h) against a brute-force reference (the same motion at 1000 sub-steps
// per interval, exact separating axes), and Verify / RefineTrajectory on a car crossing the ego's path between two
// samples.
#include "swept_collision.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "rewam/core/angles.h"
#include "rewam/core/eval/pdms.h"
#include "rewam/core/geometry.h"
#include "rewam/refine/refiner.h"

namespace rewam::refine {
namespace {

using internal::SweptBox;

OrientedBox BoxAt(const SweptBox& b, double s) {
  const Pose2 r(b.from.x + s * (b.to.x - b.from.x), b.from.y + s * (b.to.y - b.from.y),
                InterpolateAngle(b.from.heading, b.to.heading, s));
  return {r.Advanced(b.offset), b.length, b.width};
}

// Distance between two disjoint boxes (0 when they intersect).
double Gap(const OrientedBox& a, const OrientedBox& b) {
  const auto ca = a.Corners(), cb = b.Corners();
  if (eval::BoxesIntersect(ca, cb)) return 0.0;
  double d = 1e300;
  for (int i = 0; i < 4; ++i) {
    for (int j = 0; j < 4; ++j) {
      d = std::min(d, PointSegmentDistance(ca[i], cb[j], cb[(j + 1) % 4]));
      d = std::min(d, PointSegmentDistance(cb[i], ca[j], ca[(j + 1) % 4]));
    }
  }
  return d;
}

// The smallest gap over `steps` + 1 instants of the interval (0: they touch at one of them).
double SweptGap(const SweptBox& a, const SweptBox& b, int steps = 1000) {
  double g = 1e300;
  for (int i = 0; i <= steps; ++i) {
    const double s = static_cast<double>(i) / steps;
    g = std::min(g, Gap(BoxAt(a, s), BoxAt(b, s)));
  }
  return g;
}

// The check against the reference on random pairs whose end instants are clear: a car-sized ego on its rear axle (up to
// 30 m/s, turning up to 0.3 rad in the interval) and boxes from 0.5 m to 12 m (up to 40 m/s, 0.5 rad) placed so
// that many cross. Every contact the reference sees is found, and none is reported for a pair the reference keeps
// more than 1 mm apart; the cheap bound never rules out a contact.
TEST(VerifyBetweenSamples, SweptCheckMatchesBruteForce) {
  std::mt19937_64 rng(26);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const VehicleParameters car;
  int cases = 0, contacts = 0, clear = 0;
  while (cases < 1500) {
    SweptBox ego{{0.0, 0.0, kPi * u(rng)}, {}, car.length, car.width, car.RearAxleToCenter()};
    const double v = 1.5 * (1.0 + u(rng)), dh = 0.3 * u(rng), hm = ego.from.heading + 0.5 * dh;
    ego.to = {v * std::cos(hm), v * std::sin(hm), ego.from.heading + dh};
    SweptBox other;
    other.length = 0.5 + 5.75 * (1.0 + u(rng));
    other.width = 0.5 + 1.0 * (1.0 + u(rng));
    const double ov = 2.0 * (1.0 + u(rng)), dir = kPi * u(rng);
    const Vec2 mid(0.5 * v * std::cos(hm) + 6.0 * u(rng), 0.5 * v * std::sin(hm) + 6.0 * u(rng));
    other.from = {mid.x() - 0.5 * ov * std::cos(dir), mid.y() - 0.5 * ov * std::sin(dir), kPi * u(rng)};
    other.to = {other.from.x + ov * std::cos(dir), other.from.y + ov * std::sin(dir),
                other.from.heading + 0.5 * u(rng)};
    if (Gap(BoxAt(ego, 0.0), BoxAt(other, 0.0)) == 0.0 || Gap(BoxAt(ego, 1.0), BoxAt(other, 1.0)) == 0.0) continue;
    ++cases;
    const double gap = SweptGap(ego, other);
    double contact = -1.0;
    const bool meet = internal::SweptBoxesMeet(ego, other, &contact);
    if (gap == 0.0) {
      ++contacts;
      EXPECT_TRUE(internal::SweptBoxesMayMeet(ego, other)) << "case " << cases;
      EXPECT_TRUE(meet) << "case " << cases << ": a contact the reference sees is missed";
      if (meet) {
        EXPECT_GT(contact, 0.0);
        EXPECT_LT(contact, 1.0);
      }
    } else if (gap > 1e-3) {
      ++clear;
      EXPECT_FALSE(meet) << "case " << cases << ": a contact reported for boxes " << gap << " m apart";
    }
  }
  EXPECT_GT(contacts, 20);  // the generator does make crossings
  EXPECT_GT(clear, 1000);
}

// The ego at 10 m/s along y = 0 and a 4.5 m car crossing its path at 20 m/s (heading +y), centre (x, -0.2 m) at
// t = 2 s: with x = 26.3 m its rear clips the ego's front-left corner between t = 2.1 and 2.2 s (about 0.3 m deep)
// while every sample is at least 0.35 m clear; with x = 26.9 m it passes 0.13 m ahead of the corner.
std::vector<Pose2> StraightAt10() {
  std::vector<Pose2> dense;
  for (int k = 0; k <= kSteps; ++k) dense.push_back({1.0 * k, 0.0, 0.0});
  return dense;
}

Obstacle Crossing(double x) {
  Obstacle o;
  o.id = "crossing";
  o.length = 4.5;
  o.width = 1.8;
  o.center = Trajectory({{0.0, {x, -0.2 - 40.0, kPi / 2}}, {4.0, {x, -0.2 + 40.0, kPi / 2}}});
  return o;
}

InitialState At10() {
  InitialState s;
  s.speed = 10.0;
  return s;
}

TEST(VerifyBetweenSamples, AFastCarCrossingBetweenTwoSamplesIsACollision) {
  const VehicleParameters car;
  const std::vector<Pose2> dense = StraightAt10();
  const std::vector<Obstacle> obstacles = {Crossing(26.3)};
  RefineOptions sampled_only;
  sampled_only.swept_collision = false;
  const Verification before = Verify(dense, At10(), car, false, obstacles, nullptr, {}, sampled_only);
  EXPECT_TRUE(before[Check::kCollision].Holds()) << "the samples alone see no overlap";

  const Verification v = Verify(dense, At10(), car, false, obstacles, nullptr, {}, RefineOptions{});
  const CheckItem& c = v[Check::kCollision];
  EXPECT_EQ(c.steps, 1);
  EXPECT_NEAR(c.time, 2.1, 1e-9);  // the interval's start
  EXPECT_EQ(c.where, "agent 'crossing' between samples");
  EXPECT_FALSE(v.PlanHolds());
  EXPECT_FALSE(v.Feasible());
}

TEST(VerifyBetweenSamples, ACarPassingCloseButClearIsNoCollision) {
  const VehicleParameters car;
  const Verification v = Verify(StraightAt10(), At10(), car, false, {Crossing(26.9)}, nullptr, {}, RefineOptions{});
  EXPECT_TRUE(v[Check::kCollision].Holds()) << v[Check::kCollision].where << " at " << v[Check::kCollision].time;
  EXPECT_TRUE(v.PlanHolds()) << v.Summary();
}

// An obstacle's own knot between two samples splits the interval: a box that steps into the ego's path at 2.15 s
// and back out by 2.2 s (clear at every sample, and the straight line between its 2.1 and 2.2 s poses is clear).
TEST(VerifyBetweenSamples, AnObstaclesKnotBetweenTwoSamplesIsFollowed) {
  const VehicleParameters car;
  Obstacle o;
  o.id = "jumper";
  o.length = 1.0;
  o.width = 1.0;
  const double x = 21.5 + car.RearAxleToCenter();  // the ego's centre at 2.15 s
  o.center = Trajectory({{0.0, {x, -3.0, 0.0}},
                         {2.1, {x, -3.0, 0.0}},
                         {2.15, {x, 0.0, 0.0}},
                         {2.2, {x, -3.0, 0.0}},
                         {4.0, {x, -3.0, 0.0}}});
  const Verification v = Verify(StraightAt10(), At10(), car, false, {o}, nullptr, {}, RefineOptions{});
  EXPECT_EQ(v[Check::kCollision].steps, 1);
  EXPECT_NEAR(v[Check::kCollision].time, 2.1, 1e-9);
}

// The refiner on the crossing: its input is not feasible, and what it returns as feasible is clear between the
// samples too (the reference above on every interval of the returned trajectory).
TEST(VerifyBetweenSamples, TheRefinerDoesNotClaimFeasibleThroughACrossingBetweenSamples) {
  RefineInput in;
  in.initial = At10();
  std::vector<TrajectoryPoint> pts;
  for (int i = 1; i <= 8; ++i) pts.push_back({0.5 * i, {5.0 * i, 0.0, 0.0}});
  in.trajectory = Trajectory(std::move(pts));
  in.obstacles = {Crossing(26.3)};
  for (const Backend backend : {Backend::kCeres, Backend::kSmooth}) {
    RefineOptions options;
    options.backend = backend;
    const RefineResult r = RefineTrajectory(in, nullptr, options);
    EXPECT_FALSE(r.before[Check::kCollision].Holds()) << ToString(backend);
    EXPECT_FALSE(r.before.Feasible()) << ToString(backend);
    if (!r.feasible) continue;
    ASSERT_EQ(r.dense.Size(), static_cast<size_t>(kSteps + 1));
    const Obstacle& ob = in.obstacles[0];
    const VehicleParameters car;
    for (int k = 0; k < kSteps; ++k) {
      const double t0 = k * kDt, t1 = (k + 1) * kDt;
      const SweptBox ego{r.dense.PoseAt(t0), r.dense.PoseAt(t1), car.length, car.width, car.RearAxleToCenter()};
      const SweptBox other{ob.center.PoseAt(t0), ob.center.PoseAt(t1), ob.length, ob.width, 0.0};
      EXPECT_GT(SweptGap(ego, other, 200), 0.0) << ToString(backend) << ": claimed feasible, touches in step " << k;
    }
  }
}

}  // namespace
}  // namespace rewam::refine
