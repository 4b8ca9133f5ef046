#include "rewam/core/trajectory.h"

#include <gtest/gtest.h>

#include <cmath>

#include "rewam/core/angles.h"
#include "rewam/core/error.h"
#include "rewam/core/vehicle.h"

namespace rewam {
namespace {

TEST(ResampleLikeNavsim, FortyOneStatesAtTenHertz) {
  std::vector<Pose2> poses;
  for (int k = 1; k <= 8; ++k) poses.push_back({5.0 * k, 0.25 * k * k, 0.05 * k});
  const auto out = ResampleLikeNavsim(Pose2(), poses);
  ASSERT_EQ(out.size(), 41u);
  EXPECT_DOUBLE_EQ(out[0].x, 0.0);
  for (int k = 1; k <= 8; ++k) {
    EXPECT_NEAR(out[5 * k].x, poses[k - 1].x, 1e-9) << k;
    EXPECT_NEAR(out[5 * k].y, poses[k - 1].y, 1e-9) << k;
  }
  // State 7 = 0.7 s lies 2/5 of the way from pose 1 (0.5 s) to pose 2 (1.0 s); int(0.1 * 7 * 1e6) = 700000 us
  // exactly (for every k = 0..40 NumPy's truncation gives the rounded microsecond, checked with Python).
  const double f = 0.4;
  EXPECT_NEAR(out[7].x, poses[0].x + f * (poses[1].x - poses[0].x), 1e-12);
  EXPECT_NEAR(out[7].heading, poses[0].heading + f * (poses[1].heading - poses[0].heading), 1e-12);
}

TEST(ResampleLikeNavsim, HeadingUnwrapsAcrossPi) {
  std::vector<Pose2> poses;
  for (int k = 1; k <= 8; ++k) poses.push_back({static_cast<double>(k), 0.0, WrapAngle(3.0 + 0.1 * k)});
  const auto out = ResampleLikeNavsim(Pose2(0, 0, 3.0), poses);
  for (size_t i = 1; i < out.size(); ++i) {
    EXPECT_LT(std::abs(AngleDiff(out[i].heading, out[i - 1].heading)), 0.03) << i;
    EXPECT_LE(out[i].heading, kPi);
    EXPECT_GT(out[i].heading, -kPi);
  }
}

TEST(Trajectory, InterpolationAndFrames) {
  const auto traj = Trajectory::FromPoses({{0, 0, 0}, {1, 0, 0}, {2, 1, kPi / 2}}, 0.5);
  const Pose2 p = traj.PoseAt(0.25);
  EXPECT_DOUBLE_EQ(p.x, 0.5);
  EXPECT_DOUBLE_EQ(traj.PoseAt(10).x, 2.0);  // clamped
  EXPECT_NEAR(traj.PoseAt(0.75).heading, kPi / 4, 1e-12);
  const Pose2 frame(3, 4, 1.0);
  const auto back = traj.ToGlobal(frame).ToLocal(frame);
  for (size_t i = 0; i < traj.Size(); ++i) {
    EXPECT_NEAR(back[i].pose.x, traj[i].pose.x, 1e-12);
    EXPECT_NEAR(back[i].pose.y, traj[i].pose.y, 1e-12);
  }
  using Points = std::vector<TrajectoryPoint>;
  EXPECT_THROW(Trajectory(Points{{0.0, Pose2()}, {0.0, Pose2()}}), Error);
  EXPECT_THROW(Trajectory(Points{{0.0, Pose2(NAN, 0, 0)}}), Error);
}

TEST(Trajectory, NavsimPoses) {
  std::vector<TrajectoryPoint> pts;
  for (int k = 0; k <= 50; ++k) pts.push_back({0.1 * k, Pose2(2.0 * k, 0, 0)});
  const auto poses = ToNavsimPoses(Trajectory(pts));
  ASSERT_EQ(poses.size(), 8u);
  EXPECT_NEAR(poses[0].x, 10.0, 1e-9);
  EXPECT_NEAR(poses[7].x, 80.0, 1e-9);
}

TEST(Bicycle, StraightAndCircle) {
  const double L = VehicleParameters().wheel_base;
  BicycleState s{0, 0, 0, 10, 0};
  for (int i = 0; i < 10; ++i) s = StepRk4(s, {0, 0}, L, 0.1);
  EXPECT_NEAR(s.x, 10.0, 1e-12);
  EXPECT_NEAR(s.y, 0.0, 1e-12);
  // Constant steering: a circle of radius L / tan(delta).
  const double delta = 0.1, radius = L / std::tan(delta);
  BicycleState c{0, 0, 0, 5, delta};
  for (int i = 0; i < 100; ++i) c = StepRk4(c, {0, 0}, L, 0.05);
  EXPECT_NEAR(std::hypot(c.x, c.y - radius), radius, 1e-6);
  BicycleState e{0, 0, 0, 5, delta};
  e = StepEuler(e, {1.0, 0.2}, L, 0.1);  // Euler uses the old v and delta
  EXPECT_DOUBLE_EQ(e.x, 0.5);
  EXPECT_DOUBLE_EQ(e.v, 5.1);
  EXPECT_NEAR(e.steering, 0.12, 1e-15);
  EXPECT_NEAR(e.heading, 0.5 * std::tan(delta) / L, 1e-15);
}

TEST(Vehicle, PacificaDefaultsAndValidation) {
  const VehicleParameters v;
  EXPECT_DOUBLE_EQ(v.RearAxleToCenter(), 1.461);
  EXPECT_DOUBLE_EQ(v.FrontLength(), 4.049);
  const auto box = v.BoxAt(Pose2());
  EXPECT_NEAR(box.Corners()[0].x(), 4.049, 1e-12);   // front bumper
  EXPECT_NEAR(box.Corners()[1].x(), -1.127, 1e-12);  // rear bumper
  EXPECT_NEAR(box.Corners()[0].y(), 1.1485, 1e-12);
  VehicleParameters bad;
  bad.width = -2;
  EXPECT_THROW(bad.Validate(), Error);
  const auto truck = VehicleParameters::FromBox(12.0, 2.5);
  EXPECT_NEAR(truck.rear_length, 1.127 / 5.176 * 12.0, 1e-12);
}

}  // namespace
}  // namespace rewam
