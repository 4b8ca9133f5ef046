// rewam/core/eval/simulator.h: NAVSIM v1.1's proposal simulation, the batch LQR tracker and the kinematic
// bicycle model (pdms.md section 3;
// PDM/simulation/{pdm_simulator,batch_lqr,batch_lqr_utils,batch_kinematic_bicycle}.py).
//
// State (rear axle, all 11 fields of PDM's StateIndex): x, y, heading, vx, vy, ax, ay, steering angle delta,
// steering rate, yaw rate, yaw accel.
// Reference profiles from the 41 reference poses (dt = 0.1, M = 40 displacements):
//   velocity:  min_x |A x - dxy|^2 + 1e-4 |R x|^2, x = [v0, a_0..a_{M-2}], dxy_k = (v0 + dt sum_{j<k} a_j) dt
//              (cos h_k, sin h_k); v_k = v0 + dt sum_{j<k} a_j. R (M-2 rows, M columns; column 0 is v0's
//              and is zero) is the "jerk" matrix, in one of two forms (JerkPenaltyForm):
//     kNavsim (default): the matrix NAVSIM executes. batch_lqr_utils._make_banded_difference_matrix(r),
//       r = M-2, writes +I into columns 1..r and then -I into columns 0..r-1, which overwrites every +1
//       but the last row's: D = [-I_r | e_r]. So R x = (-a_0, ..., -a_{M-4}, a_{M-2} - a_{M-3}) and
//       |R x|^2 = sum_{j=0}^{M-4} a_j^2 + (a_{M-2} - a_{M-3})^2: a ridge on a_0..a_{M-4} plus one true
//       difference.
//     kIntended: the first difference the docstring describes, R x = (a_{j+1} - a_j)_{j=0..M-3},
//       |R x|^2 = sum_{j=0}^{M-3} (a_{j+1} - a_j)^2 (nuPlan's original loop builds this one).
//     The two coincide for M <= 3.
//   curvature: min_x |A x - dh|^2 + x' Q x, dh_k = wrap(h_{k+1} - h_k) = v_k dt (k0 + dt sum_{j<k} kd_j),
//              Q = diag(1e-10, 1e-2, ...); kappa_k = k0 + dt sum_{j<k} kd_j.
//   Both are x = pinv(A'A + P) A'y as NAVSIM computes them (the normal matrices are positive definite, so
//   pinv is the inverse; we solve with Cholesky).
// Tracker at step i (0..39): lateral errors against reference state i, e_lat = -dx sin h_r + dy cos h_r,
//   e_h = wrap(h - h_r); v_ref = v[min(i + 10, 39)]; kappa window kappa[i..i+9] padded with kappa[min(i+10,
//   39)]. Stopping (v_ref <= 0.2 and v <= 0.2): a = -0.5 (v - v_ref), delta_dot = 0. Else a = -(10/11)(v -
//   v_ref); lateral one-step LQR over 10 Euler steps of [e_lat, e_h, delta] with Phi_k = I + (v_k dt) e_0
//   e_1' + (v_k dt / L) e_1 e_2', input (0, 0, dt), affine (0, -v_k kappa_k dt, 0), v_k = v + k a dt;
//   delta_dot = -(B'Q(A x0 + g)) / (B'QB + R) with Q = diag(1, 10, 0), R = 1 and components 1, 2 of A x0 + g
//   wrapped.
// Bicycle (dt = 0.1): a' = a + dt/(dt + 0.2)(a_cmd - a); delta_f = delta + dt/(dt + 0.05) dt delta_dot_cmd;
//   delta_dot' = (delta_f - delta)/dt; x += v cos h dt; y += v sin h dt; h = wrap(h + v tan(delta)/L dt);
//   v += a' dt; vy = 0; delta = clip(delta + delta_dot' dt, +-pi/3); ax = a', ay = 0; yaw rate = v
//   tan(delta)/L; yaw accel = (yaw rate - old yaw rate)/dt.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "rewam/core/geometry.h"
#include "rewam/core/vehicle.h"

namespace rewam::eval {

struct EgoState {
  double x = 0.0, y = 0.0, heading = 0.0;
  double vx = 0.0, vy = 0.0;
  double ax = 0.0, ay = 0.0;
  double steering = 0.0, steering_rate = 0.0;
  double yaw_rate = 0.0, yaw_accel = 0.0;

  [[nodiscard]] Pose2 Pose() const { return {x, y, heading}; }
  [[nodiscard]] double Speed() const;
};

// Which matrix the velocity fit's jerk penalty uses (see the header comment).
enum class JerkPenaltyForm {
  kNavsim,    // the matrix NAVSIM v1.1 executes: a ridge on a_0..a_{M-4} plus (a_{M-2} - a_{M-3})^2
  kIntended,  // the first difference of a_0..a_{M-2}
};
// "navsim" / "intended".
[[nodiscard]] const char* ToString(JerkPenaltyForm form);
// Parses "navsim" or "intended"; throws rewam::Error naming the accepted values otherwise.
[[nodiscard]] JerkPenaltyForm ParseJerkPenaltyForm(const std::string& name);

struct TrackerParameters {
  double q_longitudinal = 10.0;
  double r_longitudinal = 1.0;
  std::array<double, 3> q_lateral = {1.0, 10.0, 0.0};
  double r_lateral = 1.0;
  int horizon = 10;
  double jerk_penalty = 1e-4;
  JerkPenaltyForm jerk_form = JerkPenaltyForm::kNavsim;
  double curvature_rate_penalty = 1e-2;
  double initial_curvature_penalty = 1e-10;
  double stopping_proportional_gain = 0.5;
  double stopping_velocity = 0.2;
};

struct BicycleParameters {
  double wheel_base = 3.089;
  double max_steering = 1.0471975511965976;  // pi / 3
  double accel_time_constant = 0.2;
  double steering_time_constant = 0.05;
};

struct ReferenceProfiles {
  std::vector<double> velocity;   // M values
  std::vector<double> curvature;  // M values
};

// The velocity and curvature profiles of `poses` (M + 1 poses every dt seconds; M >= 2).
[[nodiscard]] ReferenceProfiles FitReferenceProfiles(const std::vector<Pose2>& poses, double dt = 0.1,
                                                     const TrackerParameters& params = {});

// One tracker command (acceleration, steering rate) at step `i` for `state`.
[[nodiscard]] std::array<double, 2> TrackerCommand(const EgoState& state, const std::vector<Pose2>& reference,
                                                   const ReferenceProfiles& profiles, int i, double dt = 0.1,
                                                   const TrackerParameters& params = {},
                                                   double wheel_base = 3.089);

// One bicycle step with the given command.
[[nodiscard]] EgoState PropagateBicycle(const EgoState& state, double accel_cmd, double steering_rate_cmd,
                                        double dt = 0.1, const BicycleParameters& params = {});

// Tracks `reference` (num states poses every dt from t = 0; state 0 is replaced by `initial`) and returns
// reference.size() states: [initial, simulated 1..].
[[nodiscard]] std::vector<EgoState> SimulateProposal(const EgoState& initial,
                                                     const std::vector<Pose2>& reference, double dt = 0.1,
                                                     const TrackerParameters& tracker = {},
                                                     const BicycleParameters& bicycle = {});

}  // namespace rewam::eval
