#include "rewam/core/eval/simulator.h"

#include <gtest/gtest.h>

#include <cmath>

#include "rewam/core/angles.h"
#include "rewam/core/trajectory.h"

namespace rewam::eval {
namespace {

TEST(ReferenceProfiles, RecoverConstantSpeedAndCurvature) {
  // An arc of radius 50 m at 8 m/s: speed 8, curvature 0.02 everywhere.
  std::vector<Pose2> poses;
  const double v = 8.0, r = 50.0;
  for (int k = 0; k <= 40; ++k) {
    const double a = v * 0.1 * k / r;
    poses.push_back({r * std::sin(a), r * (1.0 - std::cos(a)), a});
  }
  const auto p = FitReferenceProfiles(poses);
  ASSERT_EQ(p.velocity.size(), 40u);
  for (int k = 0; k < 40; ++k) {
    // The chord of an arc is slightly shorter than the arc, and the heading at the segment start is used.
    EXPECT_NEAR(p.velocity[k], v, 0.01) << k;
    EXPECT_NEAR(p.curvature[k], 1.0 / r, 2e-4) << k;
  }
}

TEST(Simulator, TracksStraightConstantSpeedWithinOneCentimetre) {
  const double v = 10.0;
  std::vector<Pose2> ref;
  for (int k = 0; k <= 40; ++k) ref.push_back({v * 0.1 * k, 0.0, 0.0});
  EgoState init;
  init.vx = v;
  const auto states = SimulateProposal(init, ref);
  ASSERT_EQ(states.size(), 41u);
  double worst = 0.0;
  for (int k = 0; k <= 40; ++k)
    worst = std::max(worst, std::hypot(states[k].x - ref[k].x, states[k].y - ref[k].y));
  EXPECT_LT(worst, 0.01);
  EXPECT_NEAR(states.back().vx, v, 1e-6);
}

// Largest distance between the simulated and the reference rear axle on an arc of radius r at speed v,
// starting on the arc with the matching steering angle (a vehicle already in the turn).
double ArcTrackingError(double v, double r) {
  const double wheel_base = 3.089;
  std::vector<Pose2> ref;
  for (int k = 0; k <= 40; ++k) {
    const double a = v * 0.1 * k / r;
    ref.push_back({r * std::sin(a), r * (1.0 - std::cos(a)), WrapAngle(a)});
  }
  EgoState init;
  init.vx = v;
  init.steering = std::atan(wheel_base / r);
  init.yaw_rate = v / r;
  const auto states = SimulateProposal(init, ref);
  double worst = 0.0;
  for (int k = 0; k <= 40; ++k)
    worst = std::max(worst, std::hypot(states[k].x - ref[k].x, states[k].y - ref[k].y));
  return worst;
}

TEST(Simulator, TracksConstantCurvatureWithinAFewCentimetres) {
  // The explicit Euler step uses the heading at the start of the step, so each step drifts outwards by about
  // v dt * (v dt kappa / 2); NAVSIM's weak lateral weight (q = 1 on the offset) corrects it slowly. The
  // offset therefore grows with the lateral acceleration v^2 kappa: 4.7 cm at 0.64 m/s^2, 12 cm at 1.6 m/s^2.
  EXPECT_LT(ArcTrackingError(8.0, 100.0), 0.06);
  EXPECT_LT(ArcTrackingError(8.0, 200.0), 0.03);
  EXPECT_LT(ArcTrackingError(8.0, 40.0), 0.15);
  EXPECT_GT(ArcTrackingError(8.0, 40.0), ArcTrackingError(8.0, 100.0));
}

TEST(Simulator, StopsWhenTheReferenceStands) {
  std::vector<Pose2> ref(41, Pose2(0.0, 0.0, 0.0));
  EgoState init;
  init.vx = 0.1;
  const auto states = SimulateProposal(init, ref);
  EXPECT_LT(std::abs(states.back().vx), 0.1);
  EXPECT_LT(std::abs(states.back().y), 1e-9);
}

TEST(Bicycle, FollowsTheDocumentedUpdate) {
  EgoState s;
  s.vx = 5.0;
  s.ax = 1.0;
  s.steering = 0.1;
  s.heading = 0.3;
  const EgoState o = PropagateBicycle(s, 2.0, 0.5);
  const double a = 1.0 + 0.1 / 0.3 * (2.0 - 1.0);
  EXPECT_DOUBLE_EQ(o.ax, a);
  EXPECT_DOUBLE_EQ(o.vx, 5.0 + 0.1 * a);
  EXPECT_DOUBLE_EQ(o.x, 5.0 * std::cos(0.3) * 0.1);
  EXPECT_DOUBLE_EQ(o.y, 5.0 * std::sin(0.3) * 0.1);
  EXPECT_NEAR(o.heading, 0.3 + 5.0 * std::tan(0.1) / 3.089 * 0.1, 1e-15);
  const double delta = 0.1 + 0.1 / 0.15 * (0.1 * 0.5);
  EXPECT_NEAR(o.steering, delta, 1e-15);
  EXPECT_EQ(o.ay, 0.0);
  EXPECT_EQ(o.vy, 0.0);
}

TEST(ResampleLikeNavsim, InterpolatesLinearlyAndUnwrapsHeading) {
  std::vector<Pose2> poses;
  for (int k = 1; k <= 8; ++k) poses.push_back({1.0 * k, 0.5 * k, WrapAngle(3.0 + 0.1 * k)});  // crosses pi
  const auto r = ResampleLikeNavsim(Pose2(0, 0, 3.0), poses);
  ASSERT_EQ(r.size(), 41u);
  EXPECT_NEAR(r[1].x, 0.2, 1e-12);
  EXPECT_NEAR(r[5].x, 1.0, 1e-12);
  EXPECT_NEAR(r[40].y, 4.0, 1e-12);
  // Heading 3.0 + 0.1 * t / 0.5, wrapped (no jump through zero).
  for (int k = 0; k <= 40; ++k) EXPECT_NEAR(AngleDiff(r[k].heading, 3.0 + 0.02 * k), 0.0, 1e-9) << k;
}

}  // namespace
}  // namespace rewam::eval
