#include "rewam/core/eval/simulator.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>

#include "rewam/core/angles.h"
#include "rewam/core/error.h"

namespace rewam::eval {

double EgoState::Speed() const { return std::hypot(vx, vy); }

const char* ToString(JerkPenaltyForm form) {
  return form == JerkPenaltyForm::kIntended ? "intended" : "navsim";
}

JerkPenaltyForm ParseJerkPenaltyForm(const std::string& name) {
  if (name == "navsim") return JerkPenaltyForm::kNavsim;
  if (name == "intended") return JerkPenaltyForm::kIntended;
  throw Error("LQR jerk penalty: unknown form '" + name + "' (expected navsim or intended)");
}

namespace {

// x = pinv(N) b for the symmetric positive semi-definite normal matrix N. NAVSIM uses numpy's pinv; the
// matrices here are positive definite (the penalties make them so), where pinv is the inverse. Cholesky
// first, the pseudo-inverse only if it fails.
Eigen::VectorXd SolveNormal(const Eigen::MatrixXd& n, const Eigen::VectorXd& b) {
  Eigen::LLT<Eigen::MatrixXd> llt(n);
  if (llt.info() == Eigen::Success) return llt.solve(b);
  return n.completeOrthogonalDecomposition().pseudoInverse() * b;
}

// Normal matrix of the model y_k = c_k (x_0 + dt * sum_{j<k} x_{j+1}) for k = 0..M-1 (unknowns x_0..x_{M-1}):
// row k of A is c_k [1, dt*1{0<k}, dt*1{1<k}, ...]. `c2` holds c_k^2 (for the velocity fit, where a row pair
// (cos, sin) contributes dt^2, c2 = dt^2 for all k).
Eigen::MatrixXd CumulativeNormal(const std::vector<double>& c2, double dt) {
  const int m = static_cast<int>(c2.size());
  std::vector<double> suffix(static_cast<size_t>(m) + 1, 0.0);  // suffix[k] = sum_{k' >= k} c2[k']
  for (int k = m - 1; k >= 0; --k) suffix[k] = suffix[k + 1] + c2[k];
  Eigen::MatrixXd n(m, m);
  n(0, 0) = suffix[0];
  for (int j = 0; j + 1 < m; ++j) {
    // Column j+1 is non-zero for rows k > j.
    n(0, j + 1) = n(j + 1, 0) = dt * suffix[j + 1];
    for (int i = 0; i <= j; ++i) n(i + 1, j + 1) = n(j + 1, i + 1) = dt * dt * suffix[j + 1];
  }
  return n;
}

// The velocity fit's normal matrix (below) depends only on M, dt and the jerk penalty (weight and form), not
// on the poses: the same for every proposal of a scene and every scene. Its factorisation is kept per thread
// for the last such key; solving with a kept factor gives the very numbers a fresh factorisation of the same
// matrix gives.
struct VelocityNormal {
  int m = -1;
  double dt = 0.0, lambda = 0.0;
  JerkPenaltyForm form = JerkPenaltyForm::kNavsim;
  Eigen::MatrixXd n;
  Eigen::LLT<Eigen::MatrixXd> llt;
  [[nodiscard]] Eigen::VectorXd Solve(const Eigen::VectorXd& b) const {
    if (llt.info() == Eigen::Success) return llt.solve(b);
    return n.completeOrthogonalDecomposition().pseudoInverse() * b;
  }
};

}  // namespace

ReferenceProfiles FitReferenceProfiles(const std::vector<Pose2>& poses, double dt,
                                       const TrackerParameters& params) {
  const int m = static_cast<int>(poses.size()) - 1;
  if (m < 2) throw Error("FitReferenceProfiles: need at least 3 poses");
  // Velocity: rows (cos h_k, sin h_k) * dt * [1, dt 1{j<k}]. A'A depends on the headings only through
  // cos^2 + sin^2 = 1.
  std::vector<double> c2(static_cast<size_t>(m), dt * dt);
  const double lambda = params.jerk_penalty;
  thread_local VelocityNormal velocity_normal;
  VelocityNormal& vn = velocity_normal;
  if (vn.m != m || vn.dt != dt || vn.lambda != lambda || vn.form != params.jerk_form) {
    Eigen::MatrixXd n = CumulativeNormal(c2, dt);
    // Jerk penalty lambda R'R (unknown j + 1 is a_j). A row e_p' - e_q' of R adds lambda to (p, p) and (q, q)
    // and -lambda to (p, q) and (q, p); a row -e_p' adds lambda to (p, p).
    const auto add_difference = [&](int p, int q) {
      n(p, p) += lambda;
      n(q, q) += lambda;
      n(p, q) -= lambda;
      n(q, p) -= lambda;
    };
    if (params.jerk_form == JerkPenaltyForm::kIntended) {
      // Rows a_{j+1} - a_j for j = 0..M-3: unknown pairs (j + 1, j + 2).
      for (int j = 1; j + 1 < m; ++j) add_difference(j + 1, j);
    } else {
      // NAVSIM's executed matrix: rows -a_j for j = 0..M-4 (unknowns 1..M-3), then a_{M-2} - a_{M-3}
      // (unknowns M-1, M-2). For M = 3 this is the single difference a_1 - a_0; for M = 2 there is no row.
      for (int j = 1; j <= m - 3; ++j) n(j, j) += lambda;
      if (m >= 3) add_difference(m - 1, m - 2);
    }
    vn.m = -1;  // invalid until the factorisation is done
    vn.llt.compute(n);
    vn.n = std::move(n);
    vn.m = m;
    vn.dt = dt;
    vn.lambda = lambda;
    vn.form = params.jerk_form;
  }
  std::vector<double> proj(static_cast<size_t>(m));
  for (int k = 0; k < m; ++k) {
    const double h = poses[k].heading;
    proj[k] = std::cos(h) * (poses[k + 1].x - poses[k].x) + std::sin(h) * (poses[k + 1].y - poses[k].y);
  }
  Eigen::VectorXd b(m);
  {
    double suffix = 0.0;
    for (int k = m - 1; k >= 1; --k) {
      suffix += proj[k];
      b(k) = dt * dt * suffix;  // unknown k = a_{k-1}, non-zero for rows k' > k - 1
    }
    b(0) = dt * (suffix + proj[0]);
  }
  const Eigen::VectorXd xv = vn.Solve(b);
  ReferenceProfiles out;
  out.velocity.resize(static_cast<size_t>(m));
  double v = xv(0);
  for (int k = 0; k < m; ++k) {
    out.velocity[k] = v;
    if (k + 1 < m) v += dt * xv(k + 1);
  }
  // Curvature: row k = v_k dt [1, dt 1{j<k}].
  for (int k = 0; k < m; ++k) c2[k] = out.velocity[k] * out.velocity[k] * dt * dt;
  Eigen::MatrixXd n = CumulativeNormal(c2, dt);
  n(0, 0) += params.initial_curvature_penalty;
  for (int j = 1; j < m; ++j) n(j, j) += params.curvature_rate_penalty;
  Eigen::VectorXd bh(m);
  {
    double suffix = 0.0;
    for (int k = m - 1; k >= 0; --k) {
      const double dh = WrapAngle(poses[k + 1].heading - poses[k].heading);
      const double term = out.velocity[k] * dt * dh;
      if (k >= 1) {
        suffix += term;
        bh(k) = dt * suffix;
      } else {
        bh(0) = suffix + term;
      }
    }
  }
  const Eigen::VectorXd xk = SolveNormal(n, bh);
  out.curvature.resize(static_cast<size_t>(m));
  double kappa = xk(0);
  for (int k = 0; k < m; ++k) {
    out.curvature[k] = kappa;
    if (k + 1 < m) kappa += dt * xk(k + 1);
  }
  return out;
}

std::array<double, 2> TrackerCommand(const EgoState& state, const std::vector<Pose2>& reference,
                                     const ReferenceProfiles& profiles, int i, double dt,
                                     const TrackerParameters& params, double wheel_base) {
  const int m = static_cast<int>(profiles.velocity.size());
  const int n_h = params.horizon;
  const int ref_index = std::min(i + n_h, m - 1);
  const double v_ref = profiles.velocity[ref_index];
  const double v = state.vx;  // NAVSIM uses VELOCITY_X
  if (v_ref <= params.stopping_velocity && v <= params.stopping_velocity) {
    return {-params.stopping_proportional_gain * (v - v_ref), 0.0};
  }
  const double b_lon = n_h * dt;
  const double accel = -(b_lon * params.q_longitudinal * (v - v_ref)) /
                       (b_lon * params.q_longitudinal * b_lon + params.r_longitudinal);

  const Pose2& r = reference[static_cast<size_t>(i)];
  const double dx = state.x - r.x, dy = state.y - r.y;
  const Eigen::Vector3d x0(-dx * std::sin(r.heading) + dy * std::cos(r.heading),
                           WrapAngle(state.heading - r.heading), state.steering);
  Eigen::Matrix3d a_acc = Eigen::Matrix3d::Identity();
  Eigen::Vector3d b_acc = Eigen::Vector3d::Zero();
  Eigen::Vector3d g_acc = Eigen::Vector3d::Zero();
  for (int k = 0; k < n_h; ++k) {
    const int idx = i + k;
    const double kappa = idx < m ? profiles.curvature[idx] : profiles.curvature[ref_index];
    const double vk = v + k * accel * dt;
    Eigen::Matrix3d phi = Eigen::Matrix3d::Identity();
    phi(0, 1) = vk * dt;
    phi(1, 2) = vk * dt / wheel_base;
    a_acc = phi * a_acc;
    b_acc = phi * b_acc + Eigen::Vector3d(0.0, 0.0, dt);
    g_acc = phi * g_acc + Eigen::Vector3d(0.0, -vk * kappa * dt, 0.0);
  }
  Eigen::Vector3d e = a_acc * x0 + g_acc;
  e(1) = std::atan2(std::sin(e(1)), std::cos(e(1)));
  e(2) = std::atan2(std::sin(e(2)), std::cos(e(2)));
  const Eigen::Vector3d q(params.q_lateral[0], params.q_lateral[1], params.q_lateral[2]);
  const double num = b_acc.dot(q.cwiseProduct(e));
  const double den = b_acc.dot(q.cwiseProduct(b_acc)) + params.r_lateral;
  return {accel, -num / den};
}

EgoState PropagateBicycle(const EgoState& s, double accel_cmd, double steering_rate_cmd, double dt,
                          const BicycleParameters& p) {
  const double accel = s.ax + dt / (dt + p.accel_time_constant) * (accel_cmd - s.ax);
  const double ideal_steering = s.steering + dt * steering_rate_cmd;
  const double filtered = s.steering + dt / (dt + p.steering_time_constant) * (ideal_steering - s.steering);
  const double steering_rate = (filtered - s.steering) / dt;
  EgoState o = s;
  o.x = s.x + s.vx * std::cos(s.heading) * dt;
  o.y = s.y + s.vx * std::sin(s.heading) * dt;
  o.heading = WrapAngle(s.heading + s.vx * std::tan(s.steering) / p.wheel_base * dt);
  o.vx = s.vx + accel * dt;
  o.vy = 0.0;
  o.steering = std::clamp(s.steering + steering_rate * dt, -p.max_steering, p.max_steering);
  o.ax = accel;
  o.ay = 0.0;
  o.steering_rate = steering_rate;
  o.yaw_rate = o.vx * std::tan(o.steering) / p.wheel_base;
  o.yaw_accel = (o.yaw_rate - s.yaw_rate) / dt;
  return o;
}

std::vector<EgoState> SimulateProposal(const EgoState& initial, const std::vector<Pose2>& reference,
                                       double dt, const TrackerParameters& tracker,
                                       const BicycleParameters& bicycle) {
  const ReferenceProfiles profiles = FitReferenceProfiles(reference, dt, tracker);
  std::vector<EgoState> out;
  out.reserve(reference.size());
  out.push_back(initial);
  for (size_t i = 0; i + 1 < reference.size(); ++i) {
    const auto cmd =
        TrackerCommand(out.back(), reference, profiles, static_cast<int>(i), dt, tracker, bicycle.wheel_base);
    out.push_back(PropagateBicycle(out.back(), cmd[0], cmd[1], dt, bicycle));
  }
  return out;
}

}  // namespace rewam::eval
