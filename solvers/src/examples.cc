#include "rewam/solvers/examples.h"

#include <cmath>

#include "rewam/core/error.h"
#include "rewam/core/vehicle.h"

namespace rewam::solvers::examples {
namespace {

// ---- classic problems -------------------------------------------------------------------------------------
struct RosenbrockResiduals {
  template <typename T>
  bool operator()(const T* x, T* r) const {
    r[0] = std::sqrt(200.0) * (x[1] - x[0] * x[0]);
    r[1] = std::sqrt(2.0) * (1.0 - x[0]);
    return true;
  }
};

struct Hs006Residual {
  template <typename T>
  bool operator()(const T* x, T* r) const {
    r[0] = std::sqrt(2.0) * (1.0 - x[0]);
    return true;
  }
};
struct Hs006Constraint {
  template <typename T>
  bool operator()(const T* x, T* c) const {
    c[0] = 10.0 * (x[1] - x[0] * x[0]);
    return true;
  }
};

struct Hs035Cost {
  template <typename T>
  bool operator()(const T* x, T* f) const {
    f[0] = 9.0 - 8.0 * x[0] - 6.0 * x[1] - 4.0 * x[2] + 2.0 * x[0] * x[0] + 2.0 * x[1] * x[1] + x[2] * x[2] +
           2.0 * x[0] * x[1] + 2.0 * x[0] * x[2];
    return true;
  }
};
struct Hs035Constraint {
  template <typename T>
  bool operator()(const T* x, T* c) const {
    c[0] = x[0] + x[1] + 2.0 * x[2];
    return true;
  }
};

struct Hs040Cost {
  template <typename T>
  bool operator()(const T* x, T* f) const {
    f[0] = -x[0] * x[1] * x[2] * x[3];
    return true;
  }
};
struct Hs040Constraints {
  template <typename T>
  bool operator()(const T* x, T* c) const {
    c[0] = x[0] * x[0] * x[0] + x[1] * x[1];
    c[1] = x[0] * x[0] * x[3] - x[2];
    c[2] = x[3] * x[3] - x[1];
    return true;
  }
};

struct Hs071Cost {
  template <typename T>
  bool operator()(const T* x, T* f) const {
    f[0] = x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2];
    return true;
  }
};
struct Hs071Constraints {
  template <typename T>
  bool operator()(const T* x, T* c) const {
    c[0] = x[0] * x[1] * x[2] * x[3];
    c[1] = x[0] * x[0] + x[1] * x[1] + x[2] * x[2] + x[3] * x[3];
    return true;
  }
};

struct Offset3 {
  template <typename T>
  bool operator()(const T* x, T* r) const {
    r[0] = x[0] - 2.0;
    r[1] = x[1] + 3.0;
    r[2] = x[2] - 0.5;
    return true;
  }
};

struct Identity2 {
  template <typename T>
  bool operator()(const T* x, T* r) const {
    r[0] = x[0];
    r[1] = x[1];
    return true;
  }
};
struct DiskAndHalfPlane {
  template <typename T>
  bool operator()(const T* x, T* c) const {
    c[0] = x[0] * x[0] + x[1] * x[1];
    c[1] = x[0] + x[1];
    return true;
  }
};

Eigen::VectorXd Vec(std::initializer_list<double> v) {
  Eigen::VectorXd out(static_cast<Eigen::Index>(v.size()));
  int i = 0;
  for (double d : v) out[i++] = d;
  return out;
}

// ---- the kinematic bicycle --------------------------------------------------------------------------------
constexpr double kDt = 0.1;
constexpr double kWheelBase = 3.089;
constexpr double kV0 = 8.0;
constexpr double kLaneOffset = 3.5;
constexpr double kAccelMin = -3.6, kAccelMax = 2.1;
constexpr double kSteerRateMax = 0.5, kSteerMax = 0.5;
constexpr double kLatAccelMax = 4.4, kYawRateMax = 0.85;
constexpr double kWeightAccel = 0.3, kWeightSteerRate = 1.0, kWeightJerk = 0.1;

// One classical RK4 step of length dt with the control held.
template <typename T>
void Rk4(const T* s, const T* u, T* next) {
  KinematicBicycleRk4(s, u, kWheelBase, kDt, next);
}

double Reference(int k, double lane_change_s, double* y) {
  const double t = k * kDt;
  const double tau = std::min(1.0, t / lane_change_s);
  *y = kLaneOffset * tau * tau * (3.0 - 2.0 * tau);
  return kV0 * t;
}

// Dynamics from the fixed initial state: inputs (u_0, s_1).
struct FirstStep {
  template <typename T>
  bool operator()(const T* x, T* c) const {
    const T s0[5] = {T(0.0), T(0.0), T(0.0), T(kV0), T(0.0)};
    T next[5];
    Rk4(s0, x, next);
    for (int i = 0; i < 5; ++i) c[i] = x[2 + i] - next[i];
    return true;
  }
};
// Dynamics: inputs (s_k, u_k, s_{k+1}).
struct Step {
  template <typename T>
  bool operator()(const T* x, T* c) const {
    T next[5];
    Rk4(x, x + 5, next);
    for (int i = 0; i < 5; ++i) c[i] = x[7 + i] - next[i];
    return true;
  }
};
struct Tracking {
  double x_ref, y_ref;
  template <typename T>
  bool operator()(const T* p, T* r) const {
    r[0] = p[0] - x_ref;
    r[1] = p[1] - y_ref;
    return true;
  }
};
struct ControlEffort {
  template <typename T>
  bool operator()(const T* u, T* r) const {
    r[0] = kWeightAccel * u[0];
    r[1] = kWeightSteerRate * u[1];
    return true;
  }
};
struct Jerk {
  template <typename T>
  bool operator()(const T* a, T* r) const {
    r[0] = kWeightJerk * (a[1] - a[0]) / kDt;
    return true;
  }
};
// Inputs (v, delta): lateral acceleration and yaw rate.
struct Limits {
  template <typename T>
  bool operator()(const T* x, T* c) const {
    using std::tan;
    const T curvature = tan(x[1]) / kWheelBase;
    c[0] = x[0] * x[0] * curvature;
    c[1] = x[0] * curvature;
    return true;
  }
};

template <int Steps, typename T>
void RollOut(const T* u, T* states /* (Steps + 1) x 5 */) {
  states[0] = T(0.0);
  states[1] = T(0.0);
  states[2] = T(0.0);
  states[3] = T(kV0);
  states[4] = T(0.0);
  for (int k = 0; k < Steps; ++k) Rk4(states + 5 * k, u + 2 * k, states + 5 * (k + 1));
}

template <int Steps>
struct ShootingTracking {
  std::vector<double> x_ref, y_ref;  // k = 1..K
  template <typename T>
  bool operator()(const T* u, T* r) const {
    std::vector<T> s(5 * (Steps + 1));
    RollOut<Steps>(u, s.data());
    for (int k = 1; k <= Steps; ++k) {
      r[2 * (k - 1)] = s[5 * k] - x_ref[k - 1];
      r[2 * (k - 1) + 1] = s[5 * k + 1] - y_ref[k - 1];
    }
    return true;
  }
};
// Rows per step k = 1..K: lateral acceleration, yaw rate, steering, speed.
template <int Steps>
struct ShootingLimits {
  template <typename T>
  bool operator()(const T* u, T* c) const {
    using std::tan;
    std::vector<T> s(5 * (Steps + 1));
    RollOut<Steps>(u, s.data());
    for (int k = 1; k <= Steps; ++k) {
      const T* sk = s.data() + 5 * k;
      const T curvature = tan(sk[4]) / kWheelBase;
      c[4 * (k - 1)] = sk[3] * sk[3] * curvature;
      c[4 * (k - 1) + 1] = sk[3] * curvature;
      c[4 * (k - 1) + 2] = sk[4];
      c[4 * (k - 1) + 3] = sk[3];
    }
    return true;
  }
};

void AddControlTerms(Problem& p, const VariableBlock& u, int steps) {
  for (int k = 0; k < steps; ++k) {
    p.AddResidual<2, 2>("effort_" + std::to_string(k), ControlEffort{}, {u.Segment(2 * k, 2)});
    if (k > 0)
      p.AddResidual<2, 1>("jerk_" + std::to_string(k), Jerk{}, {u.Element(2 * (k - 1)), u.Element(2 * k)});
  }
}

VariableBlock AddControls(Problem& p, int steps) {
  Eigen::VectorXd lo(2 * steps), up(2 * steps);
  for (int k = 0; k < steps; ++k) {
    lo.segment<2>(2 * k) << kAccelMin, -kSteerRateMax;
    up.segment<2>(2 * k) << kAccelMax, kSteerRateMax;
  }
  return p.AddVariables("control", Eigen::VectorXd::Zero(2 * steps), lo, up);
}

}  // namespace

Example Rosenbrock() {
  Example e;
  e.name = "rosenbrock";
  VariableBlock x = e.problem.AddVariables("x", Vec({-1.2, 1.0}), Eigen::VectorXd::Constant(2, -kInfinity),
                                           Eigen::VectorXd::Constant(2, kInfinity));
  e.problem.AddResidual<2, 2>("rosenbrock", RosenbrockResiduals{}, {x});
  e.optimal_cost = 0.0;
  e.optimal_x = Vec({1.0, 1.0});
  return e;
}

Example Hs006() {
  Example e;
  e.name = "hs006";
  VariableBlock x = e.problem.AddVariables("x", Vec({-1.2, 1.0}), Eigen::VectorXd::Constant(2, -kInfinity),
                                           Eigen::VectorXd::Constant(2, kInfinity));
  e.problem.AddResidual<1, 1>("objective", Hs006Residual{}, {x.Element(0)});
  e.problem.AddConstraint<2, 1>("h1", Hs006Constraint{}, {x}, 0.0, 0.0);
  e.optimal_cost = 0.0;
  e.optimal_x = Vec({1.0, 1.0});
  return e;
}

Example Hs035() {
  Example e;
  e.name = "hs035";
  VariableBlock x = e.problem.AddVariables("x", 3, 0.0, kInfinity, 0.5);
  e.problem.AddCost<3>("objective", Hs035Cost{}, {x});
  e.problem.AddConstraint<3, 1>("g1", Hs035Constraint{}, {x}, -kInfinity, 3.0);
  e.optimal_cost = 1.0 / 9.0;
  e.optimal_x = Vec({4.0 / 3.0, 7.0 / 9.0, 4.0 / 9.0});
  return e;
}

Example Hs040() {
  Example e;
  e.name = "hs040";
  VariableBlock x = e.problem.AddVariables("x", 4, -kInfinity, kInfinity, 0.8);
  e.problem.AddCost<4>("objective", Hs040Cost{}, {x});
  e.problem.AddConstraint<4, 3>("h", Hs040Constraints{}, {x}, Vec({1.0, 0.0, 0.0}), Vec({1.0, 0.0, 0.0}));
  e.optimal_cost = -0.25;
  e.optimal_x = Vec(
      {std::pow(2.0, -1.0 / 3.0), std::pow(2.0, -0.5), std::pow(2.0, -11.0 / 12.0), std::pow(2.0, -0.25)});
  return e;
}

Example Hs071() {
  Example e;
  e.name = "hs071";
  VariableBlock x = e.problem.AddVariables("x", Vec({1.0, 5.0, 5.0, 1.0}), Eigen::VectorXd::Constant(4, 1.0),
                                           Eigen::VectorXd::Constant(4, 5.0));
  e.problem.AddCost<4>("objective", Hs071Cost{}, {x});
  e.problem.AddConstraint<4, 2>("g", Hs071Constraints{}, {x}, Vec({25.0, 40.0}), Vec({kInfinity, 40.0}));
  e.optimal_cost = 17.0140173;
  e.optimal_x = Vec({1.0, 4.74299963, 3.82114998, 1.37940829});
  return e;
}

Example BoundsOnly() {
  Example e;
  e.name = "bounds";
  VariableBlock x = e.problem.AddVariables("x", 3, -1.0, 1.0, 0.0);
  e.problem.AddResidual<3, 3>("offset", Offset3{}, {x});
  e.optimal_cost = 2.5;
  e.optimal_x = Vec({1.0, -1.0, 0.5});
  return e;
}

Example Infeasible() {
  Example e;
  e.name = "infeasible";
  VariableBlock x = e.problem.AddVariables("x", Vec({0.5, 0.5}), Eigen::VectorXd::Constant(2, -kInfinity),
                                           Eigen::VectorXd::Constant(2, kInfinity));
  e.problem.AddResidual<2, 2>("norm", Identity2{}, {x});
  e.problem.AddConstraint<2, 2>("disk_and_halfplane", DiskAndHalfPlane{}, {x}, Vec({-kInfinity, 3.0}),
                                Vec({1.0, kInfinity}));
  e.feasible = false;
  return e;
}

std::vector<Example> Classic() {
  std::vector<Example> all;
  all.push_back(Rosenbrock());
  all.push_back(Hs006());
  all.push_back(Hs035());
  all.push_back(Hs040());
  all.push_back(Hs071());
  all.push_back(BoundsOnly());
  all.push_back(Infeasible());
  return all;
}

Example BicycleCollocation(int steps, double lane_change_s) {
  if (steps < 2) throw Error("BicycleCollocation: steps must be at least 2");
  if (!(lane_change_s > 0.0)) throw Error("BicycleCollocation: lane_change_s must be positive");
  Example e;
  e.name = "bicycle_collocation_" + std::to_string(steps);
  Problem& p = e.problem;
  // Initial guess: constant speed straight ahead (the roll-out of zero controls).
  Eigen::VectorXd s_init(5 * steps), s_lo(5 * steps), s_up(5 * steps);
  for (int k = 0; k < steps; ++k) {
    s_init.segment<5>(5 * k) << kV0 * kDt * (k + 1), 0.0, 0.0, kV0, 0.0;
    s_lo.segment<5>(5 * k) << -kInfinity, -kInfinity, -kInfinity, 0.0, -kSteerMax;
    s_up.segment<5>(5 * k) << kInfinity, kInfinity, kInfinity, kInfinity, kSteerMax;
  }
  // Interleave nothing: states first, then controls, both banded in k.
  VariableBlock s = p.AddVariables("state", s_init, s_lo, s_up);
  VariableBlock u = AddControls(p, steps);
  auto state = [&](int k) { return s.Segment(5 * (k - 1), 5); };  // k = 1..K
  p.AddConstraint<7, 5>("dynamics_0", FirstStep{}, {u.Segment(0, 2), state(1)}, 0.0, 0.0);
  for (int k = 1; k < steps; ++k) {
    p.AddConstraint<12, 5>("dynamics_" + std::to_string(k), Step{},
                           {state(k), u.Segment(2 * k, 2), state(k + 1)}, 0.0, 0.0);
  }
  for (int k = 1; k <= steps; ++k) {
    double y_ref = 0.0;
    const double x_ref = Reference(k, lane_change_s, &y_ref);
    p.AddResidual<2, 2>("tracking_" + std::to_string(k), Tracking{x_ref, y_ref}, {state(k).Segment(0, 2)});
    p.AddConstraint<2, 2>("limits_" + std::to_string(k), Limits{}, {state(k).Segment(3, 2)},
                          Vec({-kLatAccelMax, -kYawRateMax}), Vec({kLatAccelMax, kYawRateMax}));
  }
  AddControlTerms(p, u, steps);
  return e;
}

namespace {

template <int Steps>
Example MakeShooting(double lane_change_s) {
  Example e;
  e.name = "bicycle_shooting_" + std::to_string(Steps);
  Problem& p = e.problem;
  VariableBlock u = AddControls(p, Steps);
  ShootingTracking<Steps> tracking;
  for (int k = 1; k <= Steps; ++k) {
    double y_ref = 0.0;
    tracking.x_ref.push_back(Reference(k, lane_change_s, &y_ref));
    tracking.y_ref.push_back(y_ref);
  }
  p.AddResidual<2 * Steps, 2 * Steps>("tracking", tracking, {u});
  Eigen::VectorXd lo(4 * Steps), up(4 * Steps);
  for (int k = 0; k < Steps; ++k) {
    lo.segment<4>(4 * k) << -kLatAccelMax, -kYawRateMax, -kSteerMax, 0.0;
    up.segment<4>(4 * k) << kLatAccelMax, kYawRateMax, kSteerMax, kInfinity;
  }
  p.AddConstraint<2 * Steps, 4 * Steps>("state_limits", ShootingLimits<Steps>{}, {u}, lo, up);
  AddControlTerms(p, u, Steps);
  return e;
}

}  // namespace

Example BicycleShooting(int steps, double lane_change_s) {
  if (!(lane_change_s > 0.0)) throw Error("BicycleShooting: lane_change_s must be positive");
  // The shooting terms take all controls as inputs, so their size is a compile-time constant.
  if (steps == 10) return MakeShooting<10>(lane_change_s);
  if (steps == 15) return MakeShooting<15>(lane_change_s);
  if (steps == 20) return MakeShooting<20>(lane_change_s);
  if (steps == 40) return MakeShooting<40>(lane_change_s);
  if (steps == 80) return MakeShooting<80>(lane_change_s);
  throw Error("BicycleShooting: steps must be 10, 15, 20, 40 or 80 (compiled sizes), not " + std::to_string(steps));
}

Eigen::MatrixXd BicycleRollout(const Eigen::MatrixXd& controls) {
  if (controls.cols() != 2) throw Error("BicycleRollout: controls must have two columns (a, delta_dot)");
  const int steps = static_cast<int>(controls.rows());
  Eigen::MatrixXd states(steps + 1, 5);
  double s[5] = {0.0, 0.0, 0.0, kV0, 0.0};
  for (int i = 0; i < 5; ++i) states(0, i) = s[i];
  for (int k = 0; k < steps; ++k) {
    const double u[2] = {controls(k, 0), controls(k, 1)};
    double next[5];
    Rk4(s, u, next);
    for (int i = 0; i < 5; ++i) states(k + 1, i) = s[i] = next[i];
  }
  return states;
}

}  // namespace rewam::solvers::examples
