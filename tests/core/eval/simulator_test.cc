#include "rewam/core/eval/simulator.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>

#include "rewam/core/angles.h"
#include "rewam/core/error.h"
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

// ---- the jerk matrix of the velocity fit --------------------------------------------------------------------

// M = 4 displacements 1, 2, 3, 4 m along a line at heading `h`, with dt = 1 and jerk_penalty = 1 so that the
// normal equations have small integer entries. Unknowns x = [v0, a0, a1, a2]; along the line the model is
// y_k = v0 + sum_{j<k} a_j, so A is the 4 x 4 lower-triangular matrix of ones and
//   A'A = [[4,3,2,1],[3,3,2,1],[2,2,2,1],[1,1,1,1]],  A'y = [10, 9, 7, 4].
// Intended R = [[0,-1,1,0],[0,0,-1,1]]: v0 = 1, a = 1 fits exactly with zero jerk, so x = [1, 1, 1, 1] and
//   v = [1, 2, 3, 4].
// NAVSIM's executed R: _make_banded_difference_matrix(2) writes [[0,1,0],[0,0,1]], then -I into columns 0..1,
// giving [[-1,0,0],[0,-1,1]]; R = [[0,-1,0,0],[0,0,-1,1]], |Rx|^2 = a0^2 + (a2 - a1)^2. The normal matrix is
//   [[4,3,2,1],[3,4,2,1],[2,2,3,0],[1,1,0,2]]; rows 1 - 2 give v0 = a0 + 1, row 4 a2 = (3 - 2 a0)/2, row 3
//   a1 = (5 - 4 a0)/3, and row 1 then 20 a0 = 7: x = [1.35, 0.35, 1.2, 1.15], v = [1.35, 1.7, 2.9, 4.05].
std::vector<Pose2> FourDisplacements(double h) {
  std::vector<Pose2> poses;
  double s = 0.0;
  for (int k = 0; k <= 4; ++k) {
    poses.push_back({s * std::cos(h), s * std::sin(h), h});
    s += k + 1.0;
  }
  return poses;
}

TEST(JerkPenalty, HandComputedFitsOnFourDisplacements) {
  TrackerParameters p;
  p.jerk_penalty = 1.0;
  for (double h : {0.0, 0.7, -2.5}) {
    p.jerk_form = JerkPenaltyForm::kIntended;
    const auto intended = FitReferenceProfiles(FourDisplacements(h), 1.0, p);
    p.jerk_form = JerkPenaltyForm::kNavsim;
    const auto navsim = FitReferenceProfiles(FourDisplacements(h), 1.0, p);
    const std::vector<double> v_intended = {1.0, 2.0, 3.0, 4.0}, v_navsim = {1.35, 1.7, 2.9, 4.05};
    ASSERT_EQ(intended.velocity.size(), 4u);
    ASSERT_EQ(navsim.velocity.size(), 4u);
    for (int k = 0; k < 4; ++k) {
      EXPECT_NEAR(intended.velocity[k], v_intended[k], 1e-12) << "h " << h << " k " << k;
      EXPECT_NEAR(navsim.velocity[k], v_navsim[k], 1e-12) << "h " << h << " k " << k;
      EXPECT_NEAR(navsim.curvature[k], 0.0, 1e-12);
    }
  }
}

TEST(JerkPenalty, NavsimIsTheDefault) {
  EXPECT_EQ(TrackerParameters{}.jerk_form, JerkPenaltyForm::kNavsim);
  const auto d = FitReferenceProfiles(FourDisplacements(0.0), 1.0, [] {
    TrackerParameters p;
    p.jerk_penalty = 1.0;
    return p;
  }());
  EXPECT_NEAR(d.velocity[0], 1.35, 1e-12);
}

TEST(JerkPenalty, FormsCoincideForThreeDisplacements) {
  // _make_banded_difference_matrix(1) = [[-1, 1]]: the only row keeps its +1.
  std::vector<Pose2> poses = {{0, 0, 0}, {1.0, 0, 0}, {3.0, 0.1, 0.05}, {6.5, 0.2, 0.1}};
  TrackerParameters p;
  p.jerk_penalty = 0.5;
  p.jerk_form = JerkPenaltyForm::kIntended;
  const auto a = FitReferenceProfiles(poses, 1.0, p);
  p.jerk_form = JerkPenaltyForm::kNavsim;
  const auto b = FitReferenceProfiles(poses, 1.0, p);
  for (int k = 0; k < 3; ++k) {
    EXPECT_EQ(a.velocity[k], b.velocity[k]);
    EXPECT_EQ(a.curvature[k], b.curvature[k]);
  }
}

// NAVSIM's velocity fit written out densely (batch_lqr_utils._fit_initial_velocity_and_acceleration_profile):
// y = [dx_0, dy_0, dx_1, ...]; A[2k + c, 0] = (cos, sin)(h_k) dt, A[2k + c, j] = (cos, sin)(h_k) dt^2 for
// 1 <= j <= k, 0 for j > k; R = [0 | D] with D built by the same two slice assignments (executed) or as the
// true difference (intended); x = pinv(A'A + lambda R'R) A'y.
std::vector<double> DenseVelocityFit(const std::vector<Pose2>& poses, double dt, double lambda, bool executed) {
  const int m = static_cast<int>(poses.size()) - 1;
  Eigen::VectorXd y(2 * m);
  Eigen::MatrixXd a = Eigen::MatrixXd::Zero(2 * m, m);
  for (int k = 0; k < m; ++k) {
    y(2 * k) = poses[k + 1].x - poses[k].x;
    y(2 * k + 1) = poses[k + 1].y - poses[k].y;
    const double c[2] = {std::cos(poses[k].heading), std::sin(poses[k].heading)};
    for (int r = 0; r < 2; ++r) {
      a(2 * k + r, 0) = c[r] * dt;
      for (int j = 1; j <= k; ++j) a(2 * k + r, j) = c[r] * dt * dt;
    }
  }
  const int rows = m - 2;
  Eigen::MatrixXd d = Eigen::MatrixXd::Zero(rows, rows + 1);
  if (executed) {
    d.rightCols(rows) = Eigen::MatrixXd::Identity(rows, rows);  // banded_matrix[:, 1:] = eye
    d.leftCols(rows) = -Eigen::MatrixXd::Identity(rows, rows);  // banded_matrix[:, :-1] = -eye
  } else {
    for (int i = 0; i < rows; ++i) d(i, i) = -1.0, d(i, i + 1) = 1.0;
  }
  Eigen::MatrixXd r = Eigen::MatrixXd::Zero(rows, m);
  r.rightCols(rows + 1) = d;
  const Eigen::MatrixXd n = a.transpose() * a + lambda * r.transpose() * r;
  const Eigen::VectorXd x = n.completeOrthogonalDecomposition().pseudoInverse() * (a.transpose() * y);
  std::vector<double> v(static_cast<size_t>(m));
  double vk = x(0);
  for (int k = 0; k < m; ++k) {
    v[k] = vk;
    if (k + 1 < m) vk += dt * x(k + 1);
  }
  return v;
}

TEST(JerkPenalty, MatchesNavsimsDenseFitAtFortyDisplacements) {
  // A curving, accelerating and braking reference at NAVSIM's dt = 0.1 and lambda = 1e-4.
  std::vector<Pose2> poses;
  for (int k = 0; k <= 40; ++k) {
    const double t = 0.1 * k;
    const double x = 6.0 * t + 0.9 * t * t - 0.25 * t * t * t + 0.05 * std::sin(7.0 * t);
    const double y = 0.15 * t * t;
    const double dx = 6.0 + 1.8 * t - 0.75 * t * t + 0.35 * std::cos(7.0 * t), dy = 0.3 * t;
    poses.push_back({x, y, std::atan2(dy, dx)});
  }
  double largest_difference = 0.0;
  TrackerParameters p;
  p.jerk_form = JerkPenaltyForm::kNavsim;
  const auto navsim = FitReferenceProfiles(poses, 0.1, p);
  p.jerk_form = JerkPenaltyForm::kIntended;
  const auto intended = FitReferenceProfiles(poses, 0.1, p);
  const auto dense_navsim = DenseVelocityFit(poses, 0.1, 1e-4, true);
  const auto dense_intended = DenseVelocityFit(poses, 0.1, 1e-4, false);
  for (int k = 0; k < 40; ++k) {
    EXPECT_NEAR(navsim.velocity[k], dense_navsim[k], 1e-8) << k;
    EXPECT_NEAR(intended.velocity[k], dense_intended[k], 1e-8) << k;
    largest_difference = std::max(largest_difference, std::abs(navsim.velocity[k] - intended.velocity[k]));
  }
  // The two matrices give different profiles on such a reference.
  EXPECT_GT(largest_difference, 1e-3);
}

TEST(JerkPenalty, ParsesItsNamesAndRefusesOthers) {
  EXPECT_EQ(ParseJerkPenaltyForm("navsim"), JerkPenaltyForm::kNavsim);
  EXPECT_EQ(ParseJerkPenaltyForm("intended"), JerkPenaltyForm::kIntended);
  EXPECT_STREQ(ToString(JerkPenaltyForm::kNavsim), "navsim");
  EXPECT_STREQ(ToString(JerkPenaltyForm::kIntended), "intended");
  try {
    (void)ParseJerkPenaltyForm("Navsim");
    FAIL() << "no throw";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("expected navsim or intended"), std::string::npos) << e.what();
  }
  EXPECT_THROW((void)ParseJerkPenaltyForm(""), Error);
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
