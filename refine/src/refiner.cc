#include "rewam/refine/refiner.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <map>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <tuple>

#include "formulation.h"
#include "refine_parts.h"
#include "rewam/core/angles.h"
#include "rewam/core/error.h"
#include "rewam/core/eval/savgol.h"
#include "rewam/core/eval/simulator.h"
#include "swept_collision.h"

namespace rewam::refine {

using internal::Reference;

const char* ToString(Backend backend) {
  switch (backend) {
    case Backend::kIpopt:
      return "ipopt";
    case Backend::kCeres:
      return "ceres";
    case Backend::kNloptSlsqp:
      return "nlopt-slsqp";
    case Backend::kNloptAuglag:
      return "nlopt-auglag";
    case Backend::kSmooth:
      return "smooth";
  }
  return "?";
}

std::vector<std::string> BackendNames() {
  return {"ipopt", "ceres", "nlopt-slsqp", "nlopt-auglag", "smooth"};
}

Backend ParseBackend(const std::string& name) {
  for (Backend b :
       {Backend::kIpopt, Backend::kCeres, Backend::kNloptSlsqp, Backend::kNloptAuglag, Backend::kSmooth}) {
    if (name == ToString(b)) return b;
  }
  throw Error("solver: unknown backend '" + name +
              "' (known: ipopt, ceres, nlopt-slsqp, nlopt-auglag, smooth)");
}

const char* ToString(Formulation formulation) {
  switch (formulation) {
    case Formulation::kAuto:
      return "auto";
    case Formulation::kShooting:
      return "shooting";
    case Formulation::kCollocation:
      return "collocation";
  }
  return "?";
}

std::vector<std::string> FormulationNames() { return {"auto", "shooting", "collocation"}; }

Formulation ParseFormulation(const std::string& name) {
  for (Formulation f : {Formulation::kAuto, Formulation::kShooting, Formulation::kCollocation}) {
    if (name == ToString(f)) return f;
  }
  throw Error("refine options: unknown formulation '" + name + "' (known: auto, shooting, collocation)");
}

Formulation RefineOptions::SolvedFormulation() const {
  if (backend == Backend::kSmooth) return Formulation::kCollocation;  // smooth ignores it (the cost's problem)
  if (formulation == Formulation::kAuto)
    return backend == Backend::kCeres ? Formulation::kShooting : Formulation::kCollocation;
  return formulation;
}

void SetWeight(RefineWeights* weights, const std::string& assignment) {
  const size_t eq = assignment.find('=');
  const std::string name = assignment.substr(0, eq);
  std::pair<const char*, double*> fields[] = {
      {"position", &weights->position}, {"heading", &weights->heading},   {"progress", &weights->progress},
      {"lead", &weights->lead},         {"accel", &weights->accel},       {"jerk", &weights->jerk},
      {"steering_rate", &weights->steering_rate}, {"yaw_accel", &weights->yaw_accel}};
  double* field = nullptr;
  std::string names;
  for (const auto& [n, f] : fields) {
    if (name == n) field = f;
    names += (names.empty() ? "" : ", ") + std::string(n);
  }
  if (eq == std::string::npos || field == nullptr) {
    throw Error("weight '" + assignment + "': expected NAME=VALUE with NAME one of " + names);
  }
  const std::string text = assignment.substr(eq + 1);
  size_t used = 0;
  double value = 0.0;
  try {
    value = std::stod(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (text.empty() || used != text.size() || !std::isfinite(value) || value < 0.0) {
    throw Error("weight '" + assignment + "': the value must be a finite number >= 0");
  }
  *field = value;
}

const char* ToString(Check check) {
  switch (check) {
    case Check::kLonAccel:
      return "lon_accel";
    case Check::kLatAccel:
      return "lat_accel";
    case Check::kLonJerk:
      return "lon_jerk";
    case Check::kJerk:
      return "jerk";
    case Check::kYawRate:
      return "yaw_rate";
    case Check::kYawAccel:
      return "yaw_accel";
    case Check::kSpeed:
      return "speed";
    case Check::kDrivable:
      return "drivable";
    case Check::kCollision:
      return "collision";
    case Check::kDynamics:
      return "dynamics";
  }
  return "?";
}

const char* ToString(Source source) {
  switch (source) {
    case Source::kRefined:
      return "refined";
    case Source::kEnforced:
      return "enforced";
    case Source::kStopping:
      return "stopping";
    case Source::kInput:
      return "input";
  }
  return "?";
}

namespace {
constexpr double kStaticUntil = 1e4;  // s: the end of a static object's trajectory (SceneObstacles)
constexpr int kIpoptAcceptance = 15;  // Ipopt's default acceptable_iter
// The drivable-margin retry (RefineTrajectory): step and deepest margin, m.
constexpr double kDrivableMarginStep = 0.25;
constexpr double kMaxDrivableMargin = 0.6 + 1e-9;
}  // namespace

solvers::SolverOptions RefinerSolverDefaults() {
  solvers::SolverOptions s;
  s.tolerance = 1e-6;
  s.constraint_tolerance = 1e-4;
  // Stop at the first acceptable iterate (NLP error <= 1e-2, violation <= 1e-4): the verification decides, and a
  // result that fails it is solved again with Ipopt's own acceptance (RefineTrajectory). 3 in a row cost 15% more
  // time (test sets 338 -> 299 ms, docs/solvers.md). 1e-2 rather than 1e-3: median iterations 10 -> 8, sets 11%
  // faster, the same results returned refined and PDMS, mean displacement +0.003 m (docs/solvers.md).
  s.ipopt.acceptable_tolerance = 1e-2;
  s.ipopt.acceptable_iterations = 1;
  // Gauss-Newton: with the exact Hessian Ipopt needed 60-190 iterations and repeated inertia corrections on
  // most trajectories, with Gauss-Newton 12-50 (docs/solvers.md).
  s.ipopt.hessian = solvers::IpoptOptions::Hessian::kGaussNewton;
  // Adaptive barrier update: 9-13 iterations instead of 100-300 on the freeway fixtures (docs/solvers.md).
  s.ipopt.mu_strategy = "adaptive";
  // ... with the barrier parameter capped at 1e-2: the adaptive update otherwise sometimes jumped from 1e-6 back to
  // 0.2 near the solution and wandered for 300 iterations (freeway fixtures: p95 783 -> 64 ms, docs/solvers.md).
  // ... with the LOQO rule for the next barrier parameter: the default quality-function oracle spent about 45% of
  // Ipopt's time in extra linear solves (golden-section search); LOQO takes none (docs/solvers.md).
  // The bound multipliers start at mu_init / slack with mu_init = 1e-4 ("mu-based") instead of at 1: the initial
  // point (the input through the kinematic enforcer) is already close to the optimum, and a small start keeps
  // Ipopt from first walking the complementarity down from about 1. Median iterations 8 -> 3, and the returned
  // cost the same or lower on all 200 test trajectories and on 195 of 196 fixtures (docs/solvers.md).
  s.ipopt.numeric_options = {{"mu_max", 1e-2}, {"mu_init", 1e-4}};
  s.ipopt.string_options = {{"mu_oracle", "loqo"}, {"bound_mult_init_method", "mu-based"}};
  // When MUMPS is chosen (ipopt.linear_solver = "mumps"): its scaling costs more than it helps on these systems.
  // min_refinement_steps 0: Ipopt checks the residual of each search direction and refines only when it is too
  // large (its default is one refinement step always: a second back-solve and residual per direction); 5-10%
  // less time per trajectory, same feasibility (interleaved A/B, docs/solvers.md).
  s.ipopt.integer_options = {{"mumps_scaling", 0}, {"mumps_permuting_scaling", 0}, {"min_refinement_steps", 0}};
  s.ceres.initial_penalty = 1e3;
  s.ceres.function_tolerance = 1e-4;
  s.ceres.penalty_rows_per_residual = 4;
  s.ceres.parameter_tolerance = 1e-8;
  s.ceres.max_iterations_per_round = 50;
  // A stalled violation (agents boxed in by their own logged future, tight freeway manoeuvres) went on to
  // mu = 1e21 over 100-150 iterations before failing anyway; 3 stalled rounds end it (docs/solvers.md).
  s.ceres.max_stalled_rounds = 3;
  s.ceres.linear_solver = solvers::CeresOptions::LinearSolver::kDenseNormalCholesky;
  // The bounds line search on costs only: Ceres' cubic interpolation evaluated the whole Jacobian at every trial
  // step, about 45% of a refinement (docs/solvers.md).
  s.ceres.bounds_line_search = solvers::CeresOptions::BoundsLineSearch::kBisection;
  return s;
}

void RefineOptions::Validate() const {
  const auto positive = [](double v, const char* field) {
    if (!(v > 0.0) || !std::isfinite(v))
      throw Error(std::string("refine options: ") + field + " must be positive");
  };
  if (formulation != Formulation::kAuto && formulation != Formulation::kShooting &&
      formulation != Formulation::kCollocation) {
    throw Error("refine options: formulation must be auto, shooting or collocation (got the value " +
                std::to_string(static_cast<int>(formulation)) + ")");
  }
  if (!(margin > 0.0 && margin <= 1.0)) throw Error("refine options: margin must be in (0, 1]");
  positive(steering_rate_limit, "steering_rate_limit");
  if (!(drivable_margin >= 0.0)) throw Error("refine options: drivable_margin must be >= 0");
  if (!(clearance_margin >= 0.0)) throw Error("refine options: clearance_margin must be >= 0");
  positive(obstacle_radius, "obstacle_radius");
  positive(clearance_screen, "clearance_screen");
  if (!(time_budget_s > 0.0)) throw Error("refine options: time_budget_s must be positive");
  if (max_iterations < 1) throw Error("refine options: max_iterations must be >= 1");
  positive(limit_tolerance, "limit_tolerance");
  positive(dynamics_tolerance, "dynamics_tolerance");
  if (steps < kMinSteps || steps > kMaxSteps) {
    throw Error("refine options: steps must be in [" + std::to_string(kMinSteps) + ", " + std::to_string(kMaxSteps) +
                "], got " + std::to_string(steps));
  }
  if (!(step > 0.0 && step <= 1.0)) throw Error("refine options: step must be in (0, 1] s");
  (void)internal::KnotRatio(*this);  // names shooting_knot_interval unless a whole multiple of step within the horizon
  positive(limits.lon_accel_max, "limits.lon_accel_max");
  if (!(limits.lon_accel_min < 0.0)) throw Error("refine options: limits.lon_accel_min must be negative");
  positive(limits.lat_accel, "limits.lat_accel");
  positive(limits.lon_jerk, "limits.lon_jerk");
  positive(limits.jerk, "limits.jerk");
  positive(limits.yaw_rate, "limits.yaw_rate");
  positive(limits.yaw_accel, "limits.yaw_accel");
  for (double w : {weights.position, weights.heading, weights.progress, weights.lead, weights.accel, weights.jerk,
                   weights.steering_rate, weights.yaw_accel}) {
    if (!(w >= 0.0) || !std::isfinite(w)) throw Error("refine options: weights must be finite and >= 0");
  }
  solver.Validate();
}

InitialState EgoInitialState(const Scene& scene) {
  InitialState s;
  s.pose = scene.ego.history.empty() ? Pose2() : scene.ego.Current().pose;
  s.speed = std::max(0.0, scene.ego.speed);
  s.acceleration = std::isfinite(scene.ego.acceleration) ? scene.ego.acceleration : 0.0;
  const double L = scene.ego.vehicle.wheel_base;
  if (std::isfinite(scene.ego.yaw_rate) && s.speed > 0.5) {
    s.steering = std::atan(scene.ego.yaw_rate * L / s.speed);
  }
  return s;
}

InitialState AgentInitialState(const Obstacle& agent, const Pose2& center, double speed) {
  InitialState s;
  if (agent.type == AgentType::kPedestrian) {
    s.pose = center;
  } else {
    s.pose = VehicleParameters::FromBox(agent.length, agent.width).RearAxleFromCenter(center);
  }
  s.speed = std::max(0.0, speed);
  return s;
}

std::vector<Obstacle> SceneObstacles(const Scene& scene) {
  std::vector<Obstacle> out;
  for (const Agent& a : scene.agents) {
    std::vector<TrajectoryPoint> pts;
    for (const auto& h : a.history) {
      if (std::abs(h.t) < 1e-9) pts.push_back({0.0, h.pose});
    }
    for (const auto& f : a.future) {
      if (f.t > 1e-9 && (pts.empty() || f.t > pts.back().t)) pts.push_back({f.t, f.pose});
    }
    if (pts.empty()) continue;
    Obstacle o;
    o.id = a.id;
    o.type = a.type;
    o.length = a.length;
    o.width = a.width;
    // A static object seen only at t = 0 stays where it is for the whole horizon (any: up to kStaticUntil).
    if (pts.size() == 1) pts.push_back({kStaticUntil, pts.front().pose});
    o.center = Trajectory(std::move(pts), "agent " + a.id);
    out.push_back(std::move(o));
  }
  return out;
}

SceneContext SceneContext::FromScene(const Scene& scene, double radius, double cell, double horizon) {
  SceneContext c;
  if (!(horizon > 0.0) || !std::isfinite(horizon)) throw Error("SceneContext::FromScene: horizon must be positive");
  if (!(radius > 0.0)) {
    const Vec2 ego = scene.ego.history.empty() ? Vec2(0, 0) : scene.ego.Current().pose.Position();
    double reach = std::max(0.0, scene.ego.speed) * horizon + 25.0;
    for (const Agent& a : scene.agents) {
      if (!a.PresentAtZero() || a.type == AgentType::kStaticObject) continue;
      const double d = (a.history.back().pose.Position() - ego).norm();
      if (d > 60.0) continue;
      reach = std::max(reach, d + std::max(0.0, a.history.back().Speed()) * horizon + 25.0);
    }
    radius = std::clamp(reach, 40.0, 200.0);
  }
  c.map = eval::DrivableMap::FromScene(scene, radius);
  if (!c.map.drivable.empty()) {
    const Vec2 o = scene.ego.history.empty() ? Vec2(0, 0) : scene.ego.Current().pose.Position();
    Eigen::AlignedBox2d window(o - Vec2(radius, radius), o + Vec2(radius, radius));
    Eigen::AlignedBox2d bounds;
    for (const auto& p : c.map.drivable) bounds.extend(p.Bounds());
    window = window.intersection(bounds);
    c.known = window;
    if (!window.isEmpty()) c.field = DrivableField::Build(c.map.drivable, window, cell, 5.0);
  }
  return c;
}

bool SceneContext::Leaves(const Trajectory& trajectory, double length, double width, double margin) const {
  if (known.isEmpty()) return false;
  const Vec2 lo = known.min() + Vec2(margin, margin), hi = known.max() - Vec2(margin, margin);
  const double hl = 0.5 * std::max(length, 0.0), hw = 0.5 * std::max(width, 0.0);
  return std::any_of(trajectory.Points().begin(), trajectory.Points().end(), [&](const TrajectoryPoint& p) {
    const double c = std::cos(p.pose.heading), s = std::sin(p.pose.heading);
    for (const double a : {-hl, hl}) {
      for (const double b : {-hw, hw}) {
        const Vec2 corner(p.pose.x + a * c - b * s, p.pose.y + a * s + b * c);
        if ((corner.array() < lo.array()).any() || (corner.array() > hi.array()).any()) return true;
      }
    }
    return false;
  });
}

// ---- verification
// ------------------------------------------------------------------------------------------------
bool Verification::LimitsHold() const {
  for (Check c : {Check::kLonAccel, Check::kLatAccel, Check::kLonJerk, Check::kJerk, Check::kYawRate,
                  Check::kYawAccel, Check::kSpeed, Check::kDynamics}) {
    if (!(*this)[c].Holds()) return false;
  }
  return comfort_direct.Comfortable();
}
bool Verification::PlanHolds() const {
  return LimitsHold() && (*this)[Check::kDrivable].Holds() && (*this)[Check::kCollision].Holds();
}
bool Verification::MetricHolds() const {
  return !metric_computed ||
         (comfort_metric.Comfortable() && metric_off_drivable_steps == 0 && metric_collision_steps == 0);
}
bool Verification::Feasible() const { return PlanHolds() && MetricHolds(); }
int Verification::FailedLimits() const {
  int n = 0;
  for (Check c : {Check::kLonAccel, Check::kLatAccel, Check::kLonJerk, Check::kJerk, Check::kYawRate,
                  Check::kYawAccel, Check::kSpeed, Check::kDynamics}) {
    n += (*this)[c].Holds() ? 0 : 1;
  }
  for (bool p : comfort_direct.pass) n += p ? 0 : 1;
  return n;
}
std::string Verification::Summary() const {
  std::ostringstream os;
  bool any = false;
  for (int i = 0; i < kNumChecks; ++i) {
    if (items[i].Holds()) continue;
    os << (any ? "; " : "") << ToString(static_cast<Check>(i)) << " worst " << items[i].worst
       << " at t=" << items[i].time << "s";
    if (!items[i].where.empty()) os << " (" << items[i].where << ")";
    os << ", " << items[i].steps << " steps";
    any = true;
  }
  for (int i = 0; i < eval::kNumComfortChecks; ++i) {
    if (comfort_direct.pass[i]) continue;
    os << (any ? "; " : "") << "comfort " << eval::ToString(static_cast<eval::ComfortCheck>(i)) << " "
       << comfort_direct.extreme[i];
    any = true;
  }
  if (metric_computed && !comfort_metric.Comfortable()) {
    os << (any ? "; " : "") << "metric comfort fails";
    any = true;
  }
  if (metric_off_drivable_steps > 0) {
    os << (any ? "; " : "") << "metric leaves the drivable area (" << metric_off_drivable_steps << " steps)";
    any = true;
  }
  if (metric_collision_steps > 0) {
    os << (any ? "; " : "") << "metric collides (" << metric_collision_steps << " steps)";
    any = true;
  }
  if (!any) return "all checks hold";
  return os.str();
}

namespace {

void Record(CheckItem& item, double excess, double t, const std::string& where = "") {
  if (!(excess > 0.0)) return;
  ++item.steps;
  if (excess > item.worst) {
    item.worst = excess;
    item.time = t;
    item.where = where;
  }
}

}  // namespace

namespace {
// The box an obstacle's box stays inside over its trajectory: its centres' bounding box grown by its half-diagonal.
Eigen::AlignedBox2d PathBox(const Obstacle& ob) {
  Eigen::AlignedBox2d path;
  for (const TrajectoryPoint& p : ob.center.Points()) path.extend(p.pose.Position());
  const double half = 0.5 * std::hypot(ob.length, ob.width);
  path.min() -= Vec2(half, half);
  path.max() += Vec2(half, half);
  return path;
}
}  // namespace

Verification Verify(const std::vector<Pose2>& dense, const InitialState& initial,
                    const VehicleParameters& vehicle, bool point_mass, const std::vector<Obstacle>& obstacles,
                    const SceneContext* context, const std::vector<Pose2>& metric_poses,
                    const RefineOptions& o, const std::vector<BicycleState>* model_states,
                    const std::vector<BicycleControl>* controls) {
  const int K = o.steps;  // the options' grid
  const double dt = o.step;
  if (dense.size() != static_cast<size_t>(K + 1)) {
    throw Error("Verify: dense must hold steps + 1 = " + std::to_string(K + 1) + " poses (the options' grid), got " +
                std::to_string(dense.size()));
  }
  const bool model = controls != nullptr && model_states != nullptr && controls->size() == static_cast<size_t>(K) &&
                     model_states->size() == static_cast<size_t>(K + 1);
  Verification v;
  const int n = K + 1;
  const double tol = o.limit_tolerance;
  const Limits& lim = o.limits;
  std::vector<double> h(n), x(n), y(n);
  for (int k = 0; k < n; ++k) {
    h[k] = dense[k].heading;
    x[k] = dense[k].x;
    y[k] = dense[k].y;
  }
  h = UnwrapAngles(h);
  const double L = vehicle.wheel_base;
  std::vector<double> speed(n), accel(n), lat(n), yaw_rate(n), yaw_accel(n), lon_jerk(n), jerk(n);
  if (model) {
    for (int k = 0; k < n; ++k) {
      const BicycleState& s = (*model_states)[static_cast<size_t>(k)];
      const BicycleControl& u = (*controls)[static_cast<size_t>(std::min(k, K - 1))];
      const double a_prev =
          k == 0 ? initial.acceleration : (*controls)[static_cast<size_t>(std::min(k, K) - 1)].acceleration;
      const double tn = std::tan(s.steering), c2 = std::cos(s.steering) * std::cos(s.steering);
      speed[k] = s.v;
      accel[k] = u.acceleration;
      yaw_rate[k] = s.v * tn / L;
      lat[k] = s.v * yaw_rate[k];
      yaw_accel[k] = (u.acceleration * tn + s.v * u.steering_rate / c2) / L;
      lon_jerk[k] = k < K ? (u.acceleration - a_prev) / dt : 0.0;
      const double j_lat = (2.0 * s.v * u.acceleration * tn + s.v * s.v * u.steering_rate / c2) / L;
      jerk[k] = std::hypot(lon_jerk[k], j_lat);
    }
  } else {
    // Velocity vectors at mid-steps (t = k + 1/2) and, at t = 0, the initial state's (its speed along its
    // heading). The acceleration at sample k is the change of the velocity vector around it: from t = 0 to the
    // first mid-step (half a step) at k = 0, between mid-steps k - 1/2 and k + 1/2 after; lon / lat are its
    // components along / across the heading at k. So a plan that does not continue the initial speed, or moves
    // sideways (which a bicycle's rear axle cannot), breaks the acceleration bounds where it does.
    std::vector<Vec2> vel(n - 1);
    std::vector<double> mid(n - 1);
    for (int k = 0; k + 1 < n; ++k) {
      vel[k] = Vec2((x[k + 1] - x[k]) / dt, (y[k + 1] - y[k]) / dt);
      const double hm = 0.5 * (h[k] + h[k + 1]);
      mid[k] = point_mass ? vel[k].norm() : vel[k].x() * std::cos(hm) + vel[k].y() * std::sin(hm);
    }
    const Vec2 v0 = initial.speed * Vec2(std::cos(initial.pose.heading), std::sin(initial.pose.heading));
    speed[0] = initial.speed;
    for (int k = 1; k < n; ++k) speed[k] = k + 1 < n ? 0.5 * (mid[k - 1] + mid[k]) : mid[k - 1];
    yaw_rate[0] = point_mass ? 0.0 : initial.speed * std::tan(initial.steering) / L;
    for (int k = 1; k < n; ++k) yaw_rate[k] = (h[k] - h[k - 1]) / dt;
    for (int k = 0; k < n; ++k) {
      if (point_mass) {
        // Pedestrians: the rate of the speed (no heading to resolve it along), checked from the first step.
        accel[k] = k == 0 ? initial.acceleration : (k + 1 < n ? (mid[k] - mid[k - 1]) / dt : accel[k - 1]);
        lat[k] = speed[k] * yaw_rate[k];
        continue;
      }
      const Vec2 a_vec =
          k == 0 ? Vec2((vel[0] - v0) / (0.5 * dt)) : (k + 1 < n ? Vec2((vel[k] - vel[k - 1]) / dt) : Vec2(0.0, 0.0));
      const Vec2 along(std::cos(h[k]), std::sin(h[k]));
      accel[k] = k + 1 < n ? a_vec.dot(along) : accel[k - 1];
      lat[k] = k + 1 < n ? along.x() * a_vec.y() - along.y() * a_vec.x() : lat[k - 1];
    }
    yaw_accel[0] = 0.0;
    lon_jerk[0] = 0.0;
    jerk[0] = 0.0;
    for (int k = 1; k < n; ++k) {
      yaw_accel[k] = (yaw_rate[k] - yaw_rate[k - 1]) / dt;
      lon_jerk[k] = (accel[k] - accel[k - 1]) / dt;
      jerk[k] = (std::hypot(accel[k], lat[k]) - std::hypot(accel[k - 1], lat[k - 1])) / dt;
    }
  }
  for (int k = 0; k < n; ++k) {
    const double t = k * dt;
    if (!point_mass) {
      Record(v[Check::kLonAccel], std::max(accel[k] - lim.lon_accel_max, lim.lon_accel_min - accel[k]) - tol,
             t);
      Record(v[Check::kLatAccel], std::abs(lat[k]) - lim.lat_accel - tol, t);
      Record(v[Check::kLonJerk], std::abs(lon_jerk[k]) - lim.lon_jerk - tol, t);
      Record(v[Check::kJerk], std::abs(jerk[k]) - lim.jerk - tol, t);
      Record(v[Check::kYawRate], std::abs(yaw_rate[k]) - lim.yaw_rate - tol, t);
      Record(v[Check::kYawAccel], std::abs(yaw_accel[k]) - lim.yaw_accel - tol, t);
      Record(v[Check::kSpeed], -speed[k] - tol, t);
    } else {
      // Pedestrians (point masses): speed below 3 m/s and acceleration magnitude below 3 m/s^2.
      Record(v[Check::kSpeed], speed[k] - 3.0 - tol, t);
      if (k >= 1) Record(v[Check::kLonAccel], std::abs(accel[k]) - 3.0 - tol, t);
    }
  }
  // Drivable area by corners (exact containment, as DAC). A corner the smooth field puts deeper than 3 cells is
  // inside without the exact polygon test (the field is within a cell of the exact depth: DrivableFieldTest).
  const auto inside = [&](const Vec2& c) {
    if (!context->field.Empty() && context->field.Depth(c) > 3.0 * context->field.cell()) return true;
    return context->map.InDrivable(c);
  };
  if (context != nullptr && context->HasMap() && !point_mass) {
    static const char* kCorner[4] = {"corner FL", "corner RL", "corner RR", "corner FR"};
    for (int k = 0; k < n; ++k) {
      const auto corners = vehicle.BoxAt(dense[k]).Corners();
      double worst = 0.0;
      int worst_i = -1;
      for (int i = 0; i < 4; ++i) {
        if (inside(corners[i])) continue;
        const double depth = context->field.Empty() ? 0.0 : context->field.Depth(corners[i]);
        const double excess = std::max(1e-3, -depth);
        if (excess > worst) {
          worst = excess;
          worst_i = i;
        }
      }
      if (worst_i >= 0) Record(v[Check::kDrivable], worst, k * dt, kCorner[worst_i]);
    }
  }
  // Collisions by oriented boxes (exact), at every step from t = 0: an obstacle already overlapping at t = 0
  // counts (nothing can fix it, but the score sees it; the problem leaves it out, formulation.cc).
  const auto box_at = [&](int k) {
    return point_mass ? OrientedBox{dense[k], vehicle.length, vehicle.width} : vehicle.BoxAt(dense[k]);
  };
  // Steps k (boxes `box(k)` at t = k dt) at which some obstacle overlaps; `record` is called for each overlap. An
  // obstacle whose path (its poses' bounding box, grown by its half-diagonal) stays clear of the bounding box of
  // all the ego's boxes cannot overlap and is not looked at step by step.
  const auto overlaps = [&](const auto& box, const auto& record) {
    Eigen::AlignedBox2d reach;
    for (int k = 0; k < n; ++k) {
      for (const Vec2& c : box(k).Corners()) reach.extend(c);
    }
    for (const Obstacle& ob : obstacles) {
      if (ob.center.Empty()) continue;
      if (!PathBox(ob).intersects(reach)) continue;
      for (int k = 0; k < n; ++k) {
        const double t = k * dt;
        if (t < ob.center.StartTime() - 1e-9 || t > ob.center.EndTime() + 1e-9) continue;
        const OrientedBox other{ob.center.PoseAt(t), ob.length, ob.width};
        if (eval::BoxesIntersect(box(k).Corners(), other.Corners())) record(k, ob);
      }
    }
  };
  // sampled[i][k]: obstacle i's box overlaps the ego's at sample k.
  std::vector<std::vector<bool>> sampled(obstacles.size(), std::vector<bool>(static_cast<size_t>(n), false));
  overlaps(box_at, [&](int k, const Obstacle& ob) {
    Record(v[Check::kCollision], 1.0, k * dt, "agent '" + ob.id + "'");
    sampled[static_cast<size_t>(&ob - obstacles.data())][static_cast<size_t>(k)] = true;
  });
  // Between the samples (continuous motion, swept_collision.h): the ego and each obstacle move from one
  // sample to the next as their trajectories interpolate (position linear, heading linear the shorter way; an
  // obstacle's own knots inside an interval split it). A contact during an interval whose end samples do not
  // overlap (those are counted above) is a collision step at the interval's start. An obstacle whose path box stays
  // clear of the ego's reach (its sample corners' bounding box, grown by how far a corner can leave the straight
  // line between two samples while the box turns: rho dh^2 / 8, rho the corner's distance from the reference
  // point) is not looked at; of the others, only the intervals SweptBoxesMayMeet cannot rule out reach SweptBoxesMeet.
  if (o.swept_collision) {
    const double offset = point_mass ? 0.0 : vehicle.RearAxleToCenter();
    const double rho = std::hypot(std::abs(offset) + 0.5 * vehicle.length, 0.5 * vehicle.width);
    Eigen::AlignedBox2d reach;
    double turn = 0.0;
    for (int k = 0; k < n; ++k) {
      for (const Vec2& c : box_at(k).Corners()) reach.extend(c);
      if (k + 1 < n) turn = std::max(turn, std::abs(AngleDiff(dense[k + 1].heading, dense[k].heading)));
    }
    const double bulge = rho * turn * turn / 8.0 + 1e-6;
    reach.min() -= Vec2(bulge, bulge);
    reach.max() += Vec2(bulge, bulge);
    const auto ego_at = [&](double t) {  // the dense poses interpolated as Trajectory::PoseAt does
      const int k = std::clamp(static_cast<int>(std::floor(t / dt + 1e-9)), 0, n - 2);
      const double f = std::clamp(t / dt - k, 0.0, 1.0);
      const Pose2& a = dense[static_cast<size_t>(k)];
      const Pose2& b = dense[static_cast<size_t>(k + 1)];
      return Pose2(a.x + f * (b.x - a.x), a.y + f * (b.y - a.y), InterpolateAngle(a.heading, b.heading, f));
    };
    for (size_t i = 0; i < obstacles.size(); ++i) {
      const Obstacle& ob = obstacles[i];
      if (ob.center.Empty()) continue;
      if (!PathBox(ob).intersects(reach)) continue;
      const double start = ob.center.StartTime(), end = ob.center.EndTime();
      const std::vector<TrajectoryPoint>& knots = ob.center.Points();
      size_t next = 0;  // the first knot after the current step's start
      Pose2 pose_end = ob.center.PoseAt(std::max(0.0, start));
      for (int k = 0; k + 1 < n; ++k) {
        const double t0 = std::max(k * dt, start), t1 = std::min((k + 1) * dt, end);
        const Pose2 pose_start = pose_end;
        if (t1 > t0) pose_end = ob.center.PoseAt(t1);
        if (t1 - t0 < 1e-9 || sampled[i][static_cast<size_t>(k)] || sampled[i][static_cast<size_t>(k + 1)]) continue;
        while (next < knots.size() && knots[next].t <= t0 + 1e-9) ++next;
        Pose2 from = k * dt >= start ? pose_start : ob.center.PoseAt(t0);
        double from_t = t0;
        for (size_t j = next;; ++j) {
          const bool last = j >= knots.size() || knots[j].t >= t1 - 1e-9;
          const double to_t = last ? t1 : knots[j].t;
          const Pose2 to = last ? pose_end : knots[j].pose;
          const internal::SweptBox ego{ego_at(from_t), ego_at(to_t), vehicle.length, vehicle.width, offset};
          const internal::SweptBox other{from, to, ob.length, ob.width, 0.0};
          if (internal::SweptBoxesMayMeet(ego, other) && internal::SweptBoxesMeet(ego, other)) {
            Record(v[Check::kCollision], 1.0, k * dt, "agent '" + ob.id + "' between samples");
            break;
          }
          if (last) break;
          from = to;
          from_t = to_t;
        }
      }
    }
  }
  // NAVSIM comfort on the states directly.
  std::vector<eval::EgoState> states(n);
  for (int k = 0; k < n; ++k) {
    eval::EgoState& s = states[k];
    s.x = x[k];
    s.y = y[k];
    s.heading = dense[k].heading;
    s.vx = speed[k];
    s.ax = accel[k];
    s.ay = 0.0;
    s.yaw_rate = yaw_rate[k];
    s.yaw_accel = yaw_accel[k];
  }
  if (!point_mass) {
    v.comfort_direct = eval::EvaluateComfort(states, dt);
  } else {
    v.comfort_direct.pass.fill(true);
  }
  // The metric pipeline (8 poses at 0.5 s, ResampleLikeNavsim to 41 states at 0.1 s) exists on NAVSIM's grid only.
  if (!point_mass && o.metric_comfort && o.NavsimGrid() && metric_poses.size() == static_cast<size_t>(kNavsimPoses)) {
    // Started as the score starts its simulation (eval::InitialEgoState: pose, speed and acceleration; steering
    // and yaw rate 0), so that this check sees what the PDMS sees.
    eval::EgoState init;
    init.x = initial.pose.x;
    init.y = initial.pose.y;
    init.heading = initial.pose.heading;
    init.vx = initial.speed;
    init.ax = initial.acceleration;
    const std::vector<Pose2> reference = ResampleLikeNavsim(initial.pose, metric_poses);
    const std::vector<eval::EgoState> simulated = eval::SimulateProposal(init, reference);
    v.comfort_metric = eval::EvaluateComfort(simulated, kDt);
    v.metric_computed = true;
    if (context != nullptr && context->HasMap()) {
      for (const eval::EgoState& e : simulated) {
        const auto corners = vehicle.BoxAt({e.x, e.y, e.heading}).Corners();
        v.metric_off_drivable_steps += std::all_of(corners.begin(), corners.end(), inside) ? 0 : 1;
      }
    }
    std::vector<bool> hit(static_cast<size_t>(n), false);
    if (simulated.size() != hit.size()) throw Error("Verify: the metric's simulation must hold 41 states");
    overlaps([&](int k) { return vehicle.BoxAt({simulated[static_cast<size_t>(k)].x, simulated[static_cast<size_t>(k)].y,
                                                simulated[static_cast<size_t>(k)].heading}); },
             [&](int k, const Obstacle&) { hit[static_cast<size_t>(k)] = true; });
    v.metric_collision_steps = static_cast<int>(std::count(hit.begin(), hit.end(), true));
  } else {
    v.comfort_metric.pass.fill(true);
  }
  return v;
}

// ---- refinement
// --------------------------------------------------------------------------------------------------
namespace {

using internal::Candidate;

std::vector<Pose2> PosesOf(const std::vector<BicycleState>& states) {
  std::vector<Pose2> p;
  p.reserve(states.size());
  for (const auto& s : states) p.push_back(s.Pose());
  return p;
}

Trajectory DenseTrajectory(const std::vector<Pose2>& dense, const std::vector<BicycleState>* states,
                           const std::vector<BicycleControl>* controls, double dt) {
  std::vector<TrajectoryPoint> pts;
  for (size_t k = 0; k < dense.size(); ++k) {
    TrajectoryPoint p{k * dt, {dense[k].x, dense[k].y, WrapAngle(dense[k].heading)}};
    if (states != nullptr && !states->empty()) p.v = (*states)[k].v;
    if (controls != nullptr && k < controls->size()) p.a = (*controls)[k].acceleration;
    pts.push_back(p);
  }
  return Trajectory(std::move(pts), "refined");
}

// A candidate as the result carries it, and that trajectory made the result's (source and reason apart).
RefineResult::Fallback FallbackOf(const Candidate& c, double dt) {
  RefineResult::Fallback f;
  f.states = c.states;
  f.controls = c.controls;
  f.dense = DenseTrajectory(c.dense, &c.states, &c.controls, dt);
  f.resampled = c.resampled;
  f.verification = c.verification;
  f.mean_displacement = c.mean_displacement;
  f.max_displacement = c.max_displacement;
  return f;
}
void ReturnTrajectory(RefineResult::Fallback f, RefineResult* r) {
  r->feasible = f.verification.Feasible();
  r->after = std::move(f.verification);
  r->states = std::move(f.states);
  r->controls = std::move(f.controls);
  r->dense = std::move(f.dense);
  r->resampled = std::move(f.resampled);
  r->mean_displacement = f.mean_displacement;
  r->max_displacement = f.max_displacement;
}

void Displacement(Candidate& c, const Reference& ref, double dt) {
  const Trajectory t = DenseTrajectory(c.dense, nullptr, nullptr, dt);
  c.resampled.clear();
  double sum = 0.0, worst = 0.0;
  for (size_t i = 0; i < ref.t.size(); ++i) {
    const Pose2 p = t.PoseAt(ref.t[i]);
    c.resampled.push_back(p);
    const double d = std::hypot(p.x - ref.poses[i].x, p.y - ref.poses[i].y);
    sum += d;
    worst = std::max(worst, d);
  }
  c.mean_displacement = sum / static_cast<double>(ref.t.size());
  c.max_displacement = worst;
}

// The 8 poses at 0.5 s the PDMS would score; none off NAVSIM's grid (no metric checks there).
std::vector<Pose2> MetricPoses(const std::vector<Pose2>& dense, const RefineOptions& o) {
  std::vector<Pose2> p;
  if (!o.NavsimGrid()) return p;
  for (int i = 1; i <= kNavsimPoses; ++i) {
    const Pose2& d = dense[static_cast<size_t>(i * 5)];
    p.push_back({d.x, d.y, WrapAngle(d.heading)});
  }
  return p;
}

// Cost of each residual group ("position", "progress", "effort", "jerk", "yaw_accel") at x.
std::vector<std::pair<std::string, double>> CostTerms(const solvers::Problem& p, const Eigen::VectorXd& x,
                                                      double* total) {
  std::vector<std::pair<std::string, double>> groups;
  *total = 0.0;
  std::vector<double> in, out;
  for (const auto& term : p.terms()) {
    if (term.kind != solvers::TermKind::kResidual) continue;
    in.resize(term.inputs.size());
    out.resize(static_cast<size_t>(term.num_outputs));
    for (size_t i = 0; i < term.inputs.size(); ++i) in[i] = x[term.inputs[i]];
    if (!term.evaluator->Evaluate(in.data(), out.data(), nullptr, nullptr)) continue;
    double c = 0.0;
    for (double r : out) c += 0.5 * r * r;
    std::string g = term.name;
    const size_t us = g.rfind('_');
    if (us != std::string::npos && us + 1 < g.size() &&
        std::all_of(g.begin() + static_cast<long>(us) + 1, g.end(),
                    [](char ch) { return ch >= '0' && ch <= '9'; })) {
      g = g.substr(0, us);
    }
    auto it = std::find_if(groups.begin(), groups.end(), [&](const auto& e) { return e.first == g; });
    if (it == groups.end()) {
      groups.emplace_back(g, c);
    } else {
      it->second += c;
    }
    *total += c;
  }
  return groups;
}

Eigen::VectorXd PackVariables(const internal::Formulation& f, const std::vector<BicycleState>& states,
                              const std::vector<BicycleControl>& controls) {
  Eigen::VectorXd x = f.problem.initial();
  for (int k = 1; k <= f.steps && !f.shooting; ++k) {
    const BicycleState& s = states[static_cast<size_t>(k)];
    const int o = f.states.offset + 5 * (k - 1);
    x[o] = s.x;
    x[o + 1] = s.y;
    x[o + 2] = s.heading;
    x[o + 3] = s.v;
    x[o + 4] = s.steering;
  }
  if (f.shooting && f.knot_ratio != 1) {
    // Knots: the least-squares fit (exact for the refined result, whose controls come from knots).
    x.segment(f.controls.offset, f.controls.size) = internal::FitKnots(controls, f.knot_ratio);
    return x;
  }
  for (int k = 0; k < f.steps; ++k) {
    x[f.controls.offset + 2 * k] = controls[static_cast<size_t>(k)].acceleration;
    x[f.controls.offset + 2 * k + 1] = controls[static_cast<size_t>(k)].steering_rate;
  }
  return x;
}

solvers::SolverOptions BackendOptions(const RefineOptions& o, Backend b, double budget) {
  solvers::SolverOptions s = o.solver;
  s.time_budget_s = budget;
  s.max_iterations = o.max_iterations;
  // Ceres on collocation: one constraint row per penalty residual (a grouped residual, the norm of its rows, has
  // no derivative where they vanish, and the dynamics equalities vanish at every feasible point: the penalty rounds
  // stall there) and sparse normal Cholesky (280 variables, banded normal equations; the dense one formed them in
  // about 17 times the time). refiner.h RefineOptions::solver.
  if (b == Backend::kCeres && o.SolvedFormulation() == Formulation::kCollocation) {
    s.ceres.penalty_rows_per_residual = 1;
    s.ceres.linear_solver = solvers::CeresOptions::LinearSolver::kSparseNormalCholesky;
  }
  if (b == Backend::kNloptSlsqp) s.nlopt.algorithm = solvers::NloptOptions::Algorithm::kSlsqp;
  if (b == Backend::kNloptAuglag) {
    s.nlopt.algorithm = solvers::NloptOptions::Algorithm::kAuglagLbfgs;
    s.max_iterations = o.max_iterations * 50;  // NLopt counts evaluations
  }
  if (b == Backend::kNloptSlsqp) s.max_iterations = o.max_iterations * 5;
  // NLopt's collocation states must match the roll-out closely (a looser tolerance breaks the metric comfort).
  if (b == Backend::kNloptSlsqp || b == Backend::kNloptAuglag)
    s.constraint_tolerance = std::min(s.constraint_tolerance, 1e-6);
  return s;
}

// Pedestrians: a point mass. The smoothed input (Savitzky-Golay, window 7, order 2) with the speed clamped to
// 3 m/s by shrinking each step's displacement; heading along the motion. Not an NLP (documented in
// refiner.h).
std::vector<Pose2> PointMassSmooth(const std::vector<Pose2>& dense, const InitialState& initial, double dt) {
  std::vector<double> x(dense.size()), y(dense.size());
  for (size_t k = 0; k < dense.size(); ++k) {
    x[k] = dense[k].x;
    y[k] = dense[k].y;
  }
  const eval::SavgolSpec spec{7, 2, 0, 1.0};
  x = eval::SavgolFilter(x, spec);
  y = eval::SavgolFilter(y, spec);
  std::vector<Pose2> out(dense.size());
  out[0] = initial.pose;
  double v_prev = initial.speed;
  for (size_t k = 1; k < dense.size(); ++k) {
    double dx = x[k] - x[k - 1], dy = y[k] - y[k - 1];
    double v = std::hypot(dx, dy) / dt;
    const double v_target = std::clamp(v, std::max(0.0, v_prev - 2.5 * dt), std::min(3.0 * 0.95, v_prev + 2.5 * dt));
    const double scale = v > 1e-9 ? v_target / v : 0.0;
    const double heading = v > 1e-6 ? std::atan2(dy, dx) : out[k - 1].heading;
    out[k] = {out[k - 1].x + dx * scale, out[k - 1].y + dy * scale, heading};
    v_prev = v_target;
  }
  return out;
}

// ---- warm start: keyed multipliers ----
// A key as one integer: group, obstacle (+1), step (+256) and row; kNoObstacle-free keys for the held lookups.
std::uint64_t PackKey(int group, int obstacle, int step, int index) {
  return (static_cast<std::uint64_t>(group & 0xff) << 56) |
         (static_cast<std::uint64_t>((obstacle + 1) & 0xffff) << 40) |
         (static_cast<std::uint64_t>((step + 256) & 0xffff) << 24) | static_cast<std::uint64_t>(index & 0xffffff);
}

// The previous keyed values (`keys`, obstacle indices into `ids`) looked up for the new keys (obstacles into
// `new_ids`); a vector per new key of `values`' entries, 0 where nothing matches (rules: RefineWarmStart).
class KeyMatcher {
 public:
  KeyMatcher(const std::vector<DualKey>& keys, const std::vector<std::string>& ids,
             const std::vector<std::string>& new_ids, int last_step)
      : last_step_(last_step) {
    std::vector<int> to_new(ids.size(), -2);
    for (size_t i = 0; i < ids.size(); ++i) {
      for (size_t j = 0; j < new_ids.size(); ++j) {
        if (ids[i] == new_ids[j]) to_new[i] = static_cast<int>(j);
      }
    }
    exact_.reserve(keys.size());
    for (size_t r = 0; r < keys.size(); ++r) {
      const DualKey& k = keys[r];
      if (k.group == internal::kGroupPadding) continue;
      const int obstacle = k.obstacle < 0 ? -1 : to_new[static_cast<size_t>(k.obstacle)];
      if (obstacle == -2) continue;  // an obstacle the new problem does not have
      exact_.emplace_back(PackKey(k.group, obstacle, k.step, k.index), static_cast<int>(r));
      // The row's last step (for the held lookup past the previous horizon).
      const std::uint64_t row = PackKey(k.group, obstacle, 0, k.index);
      const auto [it, inserted] = last_.emplace(row, std::make_pair(k.step, static_cast<int>(r)));
      if (!inserted && k.step > it->second.first) it->second = {k.step, static_cast<int>(r)};
    }
    std::sort(exact_.begin(), exact_.end());
  }
  // The previous entry for a new key, or -1.
  [[nodiscard]] int Find(const DualKey& k) const {
    if (k.group == internal::kGroupPadding) return -1;
    const std::uint64_t key = PackKey(k.group, k.obstacle, k.step, k.index);
    const auto it = std::lower_bound(exact_.begin(), exact_.end(), std::make_pair(key, -1));
    if (it != exact_.end() && it->first == key) return it->second;
    if (k.step <= last_step_ || k.group == internal::kGroupAccelFit) return -1;
    const auto held = last_.find(PackKey(k.group, k.obstacle, 0, k.index));
    if (held == last_.end() || held->second.first < last_step_ - 1) return -1;
    return held->second.second;
  }

 private:
  int last_step_;
  std::vector<std::pair<std::uint64_t, int>> exact_;
  std::map<std::uint64_t, std::pair<int, int>> last_;  // row -> (its last step, its entry)
};

Eigen::VectorXd Gather(const KeyMatcher& m, const std::vector<DualKey>& keys, const Eigen::VectorXd& values) {
  Eigen::VectorXd out = Eigen::VectorXd::Zero(static_cast<Eigen::Index>(keys.size()));
  for (size_t r = 0; r < keys.size(); ++r) {
    const int at = m.Find(keys[r]);
    if (at >= 0 && at < values.size()) out[static_cast<Eigen::Index>(r)] = values[at];
  }
  return out;
}

// The multipliers of `previous` for the problem `f` (the rules of RefineWarmStart), for `backend`.
solvers::Duals MatchDuals(const RefineDuals& previous, const internal::Formulation& f, const std::string& backend) {
  solvers::Duals out;
  if (previous.empty() || previous.backend != backend ||
      previous.formulation != (f.shooting ? Formulation::kShooting : Formulation::kCollocation))
    return out;
  const KeyMatcher rows(previous.rows, previous.obstacle_ids, f.obstacle_ids, previous.last_step);
  if (const auto& d = previous.duals.ipopt) {
    const KeyMatcher vars(previous.variables, {}, {}, previous.last_step);
    solvers::IpoptMultipliers m;
    m.lambda = Gather(rows, f.row_keys, d->lambda);
    m.z_lower = Gather(vars, f.variable_keys, d->z_lower);
    m.z_upper = Gather(vars, f.variable_keys, d->z_upper);
    out.ipopt = std::move(m);
  }
  if (const auto& d = previous.duals.ceres) {
    solvers::CeresMultipliers m;
    m.upper = Gather(rows, f.row_keys, d->upper);
    m.lower = Gather(rows, f.row_keys, d->lower);
    m.mu = d->mu;
    out.ceres = std::move(m);
  }
  return out;
}

}  // namespace

// ---- the parts of a refinement (refine_parts.h) --------------------------------------------------------------
namespace internal {

solvers::Solver& SolverSet::Get(solvers::BackendKind kind) {
  std::unique_ptr<solvers::Solver>& solver = solvers_[kind == solvers::BackendKind::kIpopt   ? 0
                                                      : kind == solvers::BackendKind::kCeres ? 1
                                                                                             : 2];
  if (solver == nullptr) solver = solvers::MakeSolver(kind);
  return *solver;
}

Verifier::Verifier(const RefineInput& input, const SceneContext* context, const RefineOptions& options,
                   const Reference& reference)
    : input_(input), map_context_(input.point_mass ? nullptr : context), options_(options), reference_(reference) {}

Verification Verifier::OfPoses(const std::vector<Pose2>& dense) const {
  return Verify(dense, input_.initial, input_.vehicle, input_.point_mass, input_.obstacles, map_context_,
                MetricPoses(dense, options_), options_);
}

Verification Verifier::OfModel(const Candidate& c) const {
  Verification v = Verify(c.dense, input_.initial, input_.vehicle, input_.point_mass, input_.obstacles, map_context_,
                          MetricPoses(c.dense, options_), options_, &c.states, &c.controls);
  // Dynamic consistency of the trajectory that would be returned: its poses re-integrated from its controls here
  // (independently of how they were made). The backend's own states are not returned; their gap to the roll-out
  // only says how far the solver was from converged (Candidate::dynamics_gap).
  const double dt = options_.step;
  const std::vector<BicycleState> again = RollOut(input_.initial, c.controls, input_.vehicle.wheel_base, dt);
  for (size_t k = 0; k < again.size(); ++k) {
    const double d = std::max({std::abs(again[k].x - c.dense[k].x), std::abs(again[k].y - c.dense[k].y),
                               std::abs(again[k].heading - c.dense[k].heading)});
    Record(v[refine::Check::kDynamics], d - options_.dynamics_tolerance, static_cast<double>(k) * dt,
           "poses vs re-integrated controls");
  }
  return v;
}

void Verifier::Displace(Candidate& c) const { Displacement(c, reference_, options_.step); }

void Verifier::Check(Candidate& c) const {
  c.verification = c.controls.empty() ? OfPoses(c.dense) : OfModel(c);
  Displace(c);
}

Rank CandidateRank(const Candidate& c) {
  const Verification& v = c.verification;
  return {v[Check::kCollision].steps, v[Check::kDrivable].steps, v.FailedLimits(), c.source == Source::kRefined ? 0 : 1,
          c.mean_displacement};
}

const Candidate& ChooseCandidate(const std::vector<Candidate>& candidates, const Verification& input) {
  const int in_collision = input[Check::kCollision].steps;
  const int in_off_drivable = input[Check::kDrivable].steps;
  const Candidate* best = nullptr;
  for (const Candidate& c : candidates) {
    if (c.verification[Check::kCollision].steps > in_collision ||
        c.verification[Check::kDrivable].steps > in_off_drivable)
      continue;
    if (best == nullptr || CandidateRank(c) < CandidateRank(*best)) best = &c;
  }
  if (best == nullptr) {
    throw std::logic_error("refine: no candidate collides and leaves the drivable area no more than the input");
  }
  return *best;
}

std::string ChoiceReason(const Candidate& chosen, const std::vector<Candidate>& candidates, bool feasible,
                         const std::string& solver_message) {
  if (chosen.source == Source::kRefined) {
    return feasible ? std::string()
                    : "returned refined (the best candidate) although it fails: " + chosen.verification.Summary();
  }
  const Candidate* refined = nullptr;
  for (const Candidate& c : candidates) {
    if (c.source == Source::kRefined) refined = &c;
  }
  return std::string("returned ") + ToString(chosen.source) + ": refined " +
         (refined == nullptr ? std::string("result missing (") + solver_message + ")"
                             : "result fails: " + refined->verification.Summary());
}

const Candidate& ChoosePointMass(const Candidate& smoothed, const Candidate& input) {
  return smoothed.verification[Check::kCollision].steps > input.verification[Check::kCollision].steps ? input
                                                                                                      : smoothed;
}

namespace {
// The returned result keeps its own checks, and it is the refined one (the metric retries mend only that).
bool RefinedPlanHolds(const RefineResult& r) { return r.source == Source::kRefined && r.after.PlanHolds(); }
// The every-pair retry's rank of a result (CandidateRank without the displacement).
std::tuple<int, int, int, int> ResultRank(const RefineResult& r) {
  return {r.after[Check::kCollision].steps, r.after[Check::kDrivable].steps, r.after.FailedLimits(),
          r.source == Source::kRefined ? 0 : 1};
}
}  // namespace

std::optional<RefineOptions> RetryOptions(Retry which, const RefineOptions& options, const RefineResult& first,
                                          const SolveFacts& facts) {
  switch (which) {
    case Retry::kEveryPair: {
      // The screened problem leaves out disc pairs the refined trajectory can still meet (and Ceres' penalty rounds
      // can stall on it where they converge on the whole one), and Ipopt stops at its first acceptable iterate
      // (RefinerSolverDefaults). Always when the result collides (by boxes) and pairs were left out; otherwise
      // not after the iteration or time limit (an infeasible problem would only take as long again).
      if (!((facts.refined_collides && facts.screened) ||
            (facts.refined_fails && !facts.at_limit && (facts.screened || facts.accepted_early)))) {
        return std::nullopt;
      }
      RefineOptions every = options;
      every.clearance_screen = kEveryDiscPair;
      every.solver.ipopt.acceptable_iterations = std::max(every.solver.ipopt.acceptable_iterations, kIpoptAcceptance);
      return every;
    }
    case Retry::kTighterMargin: {
      // The metric's own pipeline (0.5 s poses -> LQR tracker) can still break a limit the refined states keep
      // (tight turns).
      if (!(RefinedPlanHolds(first) && first.after.metric_computed && !first.after.comfort_metric.Comfortable() &&
            options.margin * 0.85 >= 0.6)) {
        return std::nullopt;
      }
      RefineOptions tighter = options;
      tighter.margin = options.margin * 0.85;
      return tighter;
    }
    case Retry::kDeeperDrivable: {
      // ... and can cut a corner of the drivable area that the refined trajectory keeps (DAC sees the simulation,
      // which lags the plan in turns); also when the input's simulation left too (a model sample cutting the turn):
      // its DAC is 0 either way, and the deeper solve can make it 1.
      if (!(RefinedPlanHolds(first) && first.after.metric_off_drivable_steps > 0 &&
            options.drivable_margin + kDrivableMarginStep <= kMaxDrivableMargin)) {
        return std::nullopt;
      }
      RefineOptions deeper = options;
      deeper.drivable_margin = options.drivable_margin + kDrivableMarginStep;
      return deeper;
    }
  }
  return std::nullopt;
}

bool RetryReplaces(Retry which, const RefineResult& retry, const RefineResult& first) {
  switch (which) {
    case Retry::kEveryPair:
      return ResultRank(retry) <= ResultRank(first);
    case Retry::kTighterMargin:
      return RefinedPlanHolds(retry) && retry.after.comfort_metric.Comfortable();
    case Retry::kDeeperDrivable:
      return RefinedPlanHolds(retry) && retry.after.metric_off_drivable_steps == 0;
  }
  return false;
}

std::string RetryWhy(Retry which, const RefineOptions& options, const RefineOptions& again) {
  switch (which) {
    case Retry::kEveryPair:
      return "second solve, every disc pair and full acceptance (the first result failed)";
    case Retry::kTighterMargin:
      return "margin " + std::to_string(again.margin) + " (metric comfort failed at " + std::to_string(options.margin) +
             ")";
    case Retry::kDeeperDrivable:
      return "drivable margin " + std::to_string(again.drivable_margin) + " (the metric's simulation left the " +
             "drivable area at " + std::to_string(options.drivable_margin) + ")";
  }
  return "?";
}

bool TimeLeftForRetry(double budget, double elapsed, double backend_seconds) {
  return budget - elapsed > elapsed - backend_seconds;
}

}  // namespace internal

RefineWarmStart ShiftWarmStart(const RefineResult& previous, int steps) {
  // The previous grid's step count (its controls'; the default grid's when it has none).
  const int K = previous.controls.empty() ? kSteps : static_cast<int>(previous.controls.size());
  if (steps < 0 || steps >= K) {
    throw Error("ShiftWarmStart: steps must be in [0, " + std::to_string(K) + "), got " + std::to_string(steps));
  }
  RefineWarmStart w;
  if (!previous.controls.empty()) {
    w.controls.assign(previous.controls.begin() + steps, previous.controls.end());
    while (w.controls.size() < static_cast<size_t>(K)) w.controls.push_back(previous.controls.back());
  }
  if (previous.source == Source::kRefined && !previous.duals.empty()) {
    w.duals = previous.duals;
    for (std::vector<DualKey>* keys : {&w.duals.rows, &w.duals.variables}) {
      for (DualKey& k : *keys) {
        if (k.group != internal::kGroupAccelFit) k.step -= steps;
      }
    }
    w.duals.last_step -= steps;
  }
  return w;
}

RefineResult internal::Refine(SolverSet& backends, const RefineInput& input, const SceneContext* context,
                              const RefineOptions& options) {
  using Clock = std::chrono::steady_clock;
  const Clock::time_point start = Clock::now();
  const auto elapsed = [&] { return std::chrono::duration<double>(Clock::now() - start).count(); };
  options.Validate();
  if (!input.point_mass) input.vehicle.Validate(input.label + ".vehicle");
  const InitialState& init = input.initial;
  for (double v :
       {init.pose.x, init.pose.y, init.pose.heading, init.speed, init.acceleration, init.steering}) {
    if (!std::isfinite(v)) throw Error("refine: " + input.label + ".initial: values must be finite");
  }
  const Reference ref = internal::MakeReference(input.trajectory, init, options);
  const std::vector<Pose2> dense_ref = internal::DenseReference(ref, init, options);
  const double dt = options.step;
  const internal::Verifier verifier(input, context, options, ref);
  const SceneContext* map_context = verifier.map_context();

  RefineResult result;
  double backend_seconds = 0.0;  // inside the backend's Solve
  result.backend = ToString(options.backend);
  result.drivable_checked = map_context != nullptr && map_context->HasMap();
  Candidate in;
  in.source = Source::kInput;
  in.dense = dense_ref;
  const Clock::time_point verify_start = Clock::now();
  in.verification = verifier.OfPoses(in.dense);
  // What one verification costs here: the backend's deadline leaves room for the (up to 3) verifications after it,
  // at most a quarter of the time left, so that the whole call, not only the backend, keeps time_budget_s.
  const double verify_seconds = std::chrono::duration<double>(Clock::now() - verify_start).count();
  verifier.Displace(in);
  result.before = in.verification;

  std::vector<Candidate> candidates;
  if (input.point_mass) {
    // Not an NLP (refiner.h): the smoothed path, unless it collides more than the input; no retries.
    Candidate smoothed;
    smoothed.source = Source::kRefined;
    smoothed.dense = PointMassSmooth(dense_ref, init, dt);
    verifier.Check(smoothed);
    result.solve_status = solvers::SolveStatus::kNotSet;
    result.solver_message = "point mass: smoothed and speed-clamped";
    const Candidate& best = internal::ChoosePointMass(smoothed, in);
    result.source = best.source;
    result.after = best.verification;
    result.dense = DenseTrajectory(best.dense, nullptr, nullptr, dt);
    result.resampled = best.resampled;
    result.mean_displacement = best.mean_displacement;
    result.max_displacement = best.max_displacement;
    result.feasible = best.verification.Feasible();
    result.fallback = best.source != Source::kRefined;
    if (result.fallback) result.reason = "returned input: the smoothed point mass collides more";
    result.seconds = elapsed();
    return result;
  } else {
    const double L = input.vehicle.wheel_base;
    const auto make = [&](Source source, std::vector<BicycleControl> u) {
      Candidate c;
      c.source = source;
      c.controls = std::move(u);
      c.states = internal::RollOut(init, c.controls, L, dt);
      c.dense = PosesOf(c.states);
      return c;
    };
    Candidate enforced = make(Source::kEnforced, internal::Enforce(dense_ref, init, input.vehicle, options));
    const DrivableField* field =
        (map_context != nullptr && !map_context->field.Empty()) ? &map_context->field : nullptr;
    // The initial point: the warm start's controls when it has them, else the enforced input.
    const std::vector<BicycleControl>* start_controls = &enforced.controls;
    if (input.warm_start && !input.warm_start->controls.empty()) {
      const std::vector<BicycleControl>& u = input.warm_start->controls;
      if (u.size() != static_cast<size_t>(options.steps)) {
        throw Error("refine: " + input.label + ".warm_start.controls must hold " + std::to_string(options.steps) +
                    " controls, got " + std::to_string(u.size()));
      }
      for (const BicycleControl& c : u) {
        if (!std::isfinite(c.acceleration) || !std::isfinite(c.steering_rate))
          throw Error("refine: " + input.label + ".warm_start.controls must be finite");
      }
      start_controls = &u;
    }
    result.formulation = options.SolvedFormulation();
    internal::Formulation form =
        result.formulation == rewam::refine::Formulation::kShooting
            ? internal::BuildShootingFormulation(ref, init, input.vehicle, input.obstacles, field, *start_controls,
                                                 options)
            : internal::BuildFormulation(ref, init, input.vehicle, input.obstacles, field, *start_controls, options);
    if (form.row_keys.size() != static_cast<size_t>(form.problem.num_constraints()) ||
        form.variable_keys.size() != static_cast<size_t>(form.problem.num_variables())) {
      throw std::logic_error("refine: the formulation's keys do not match its rows or variables");
    }
    if (options.backend == Backend::kSmooth) {
      std::vector<double> x(dense_ref.size()), y(dense_ref.size()), h(dense_ref.size());
      for (size_t k = 0; k < dense_ref.size(); ++k) {
        x[k] = dense_ref[k].x;
        y[k] = dense_ref[k].y;
        h[k] = dense_ref[k].heading;
      }
      const eval::SavgolSpec spec{7, 2, 0, 1.0};
      x = eval::SavgolFilter(x, spec);
      y = eval::SavgolFilter(y, spec);
      h = eval::SavgolFilter(h, spec);
      std::vector<Pose2> smoothed(dense_ref.size());
      for (size_t k = 0; k < dense_ref.size(); ++k) smoothed[k] = {x[k], y[k], h[k]};
      smoothed[0] = init.pose;
      candidates.push_back(make(Source::kRefined, internal::Enforce(smoothed, init, input.vehicle, options)));
      result.solve_status = solvers::SolveStatus::kNotSet;
      result.solver_message = "smooth: Savitzky-Golay(7, 2) + kinematic enforcer (no optimisation)";
    } else {
      const solvers::BackendKind kind = options.backend == Backend::kIpopt   ? solvers::BackendKind::kIpopt
                                        : options.backend == Backend::kCeres ? solvers::BackendKind::kCeres
                                                                             : solvers::BackendKind::kNlopt;
      // The worker's solver of this backend (SolverSet: made once, reused by its later refinements).
      solvers::Solver& solver = backends.Get(kind);
      const double used = std::chrono::duration<double>(Clock::now() - start).count();
      const double left = options.time_budget_s - used;
      const double reserve = std::min(3.0 * verify_seconds, 0.25 * left);  // never most of what is left
      const solvers::SolverOptions backend_options =
          BackendOptions(options, options.backend, std::max(1e-4, left - reserve));
      solvers::Result r;
      if (input.warm_start) {
        solvers::WarmStart warm;
        warm.x = form.problem.initial();
        warm.duals = MatchDuals(input.warm_start->duals, form, solvers::ToString(kind));
        r = solver.Solve(form.problem, warm, backend_options);
      } else {
        r = solver.Solve(form.problem, backend_options);
      }
      result.warm_start = r.warm_start;
      if (!r.duals.empty()) {
        result.duals.backend = solvers::ToString(kind);
        result.duals.formulation = result.formulation;
        result.duals.obstacle_ids = form.obstacle_ids;
        result.duals.rows = form.row_keys;
        result.duals.variables = form.variable_keys;
        result.duals.duals = r.duals;
        result.duals.last_step = options.steps;
      }
      backend_seconds = r.setup_seconds + r.solve_seconds;
      result.solve_status = r.status;
      result.solver_message = r.Brief();
      result.iterations = r.iterations;
      result.deadline_hits += r.status == solvers::SolveStatus::kTimeLimit ? 1 : 0;
      bool finite = r.x.size() == form.problem.num_variables() && r.x.allFinite();
      if (finite) {
        Candidate c = make(Source::kRefined, internal::SolutionControls(form, r.x));
        double gap = 0.0;
        for (int k = 1; k <= form.steps && !form.shooting; ++k) {
          const BicycleState& s = c.states[static_cast<size_t>(k)];
          const int o = form.states.offset + 5 * (k - 1);
          gap = std::max({gap, std::abs(r.x[o] - s.x), std::abs(r.x[o + 1] - s.y),
                          std::abs(r.x[o + 2] - s.heading), std::abs(r.x[o + 3] - s.v),
                          std::abs(r.x[o + 4] - s.steering)});
        }
        c.dynamics_gap = gap;
        candidates.push_back(std::move(c));
      }
    }
    // The verifier on every candidate (the dynamics gap of a collocation solve is reported, not checked: the
    // roll-out is what is returned and verified).
    const auto check = [&](Candidate& c) {
      verifier.Check(c);
      if (c.source == Source::kRefined && c.dynamics_gap > options.dynamics_tolerance) {
        result.solver_message += "; solver states vs roll-out gap " + std::to_string(c.dynamics_gap);
      }
    };
    for (Candidate& c : candidates) check(c);
    // The enforced input and the stopping profile can only be returned when the refined result fails (a feasible
    // refined result ranks first below), so they are verified only then; the enforced input also when it is
    // offered to GuardWithMetric (RefineOptions::offer_enforced).
    // (PlanHolds: a refined result failing only the metric's checks still ranks first; the metric retries below
    // try to mend it.)
    const bool refined_ok = !candidates.empty() && candidates.front().source == Source::kRefined &&
                            candidates.front().verification.PlanHolds();
    if (!refined_ok || options.offer_enforced) {
      candidates.push_back(std::move(enforced));
      check(candidates.back());
    }
    if (!refined_ok) {
      candidates.push_back(make(Source::kStopping, internal::StoppingProfile(init, input.vehicle, options)));
      check(candidates.back());
    }
    candidates.push_back(in);

    // The ranking: what is returned, its cost terms (the problem's at its controls) and the reason.
    const Candidate& chosen = internal::ChooseCandidate(candidates, in.verification);
    if (chosen.source != Source::kInput) {
      double total = 0.0;
      result.cost_terms = CostTerms(form.problem, PackVariables(form, chosen.states, chosen.controls), &total);
      result.cost = total;
    }
    result.source = chosen.source;
    ReturnTrajectory(FallbackOf(chosen, dt), &result);
    // The fallback chain is used whenever the refined result does not verify; `source` says what was returned.
    result.fallback = chosen.source != Source::kRefined || !result.feasible;
    result.reason = internal::ChoiceReason(chosen, candidates, result.feasible, result.solver_message);
    for (const Candidate& c : candidates) {
      if (c.source == Source::kEnforced && &c != &chosen && c.verification.PlanHolds())
        result.enforced = FallbackOf(c, dt);
    }
    result.seconds = elapsed();

    // The retry policy (refine_parts.h): second solves in kRetryOrder; the first one that replaces the result is
    // returned (its message saying why, with the iterations, deadline hits and time of both).
    internal::SolveFacts facts;
    for (const Candidate& c : candidates) {
      if (c.source != Source::kRefined) continue;
      facts.refined_fails = !c.verification.PlanHolds();
      facts.refined_collides = !c.verification[Check::kCollision].Holds();
    }
    facts.at_limit = result.solve_status == solvers::SolveStatus::kIterationLimit ||
                     result.solve_status == solvers::SolveStatus::kTimeLimit;
    facts.screened = form.screened_pairs > 0;
    facts.accepted_early = options.backend == Backend::kIpopt &&
                           result.solve_status == solvers::SolveStatus::kAcceptable &&
                           options.solver.ipopt.acceptable_iterations < kIpoptAcceptance;
    for (const internal::Retry which : internal::kRetryOrder) {
      std::optional<RefineOptions> again = internal::RetryOptions(which, options, result, facts);
      if (!again) continue;
      result.seconds = elapsed();
      if (!internal::TimeLeftForRetry(options.time_budget_s, result.seconds, backend_seconds)) {
        ++result.deadline_hits;
        continue;
      }
      again->time_budget_s = options.time_budget_s - result.seconds;
      RefineResult retry = internal::Refine(backends, input, context, *again);
      if (!internal::RetryReplaces(which, retry, result)) {
        result.deadline_hits += retry.deadline_hits;
        result.seconds = elapsed();
        continue;
      }
      retry.solver_message = internal::RetryWhy(which, options, *again) + ": " + retry.solver_message;
      retry.iterations += result.iterations;
      retry.deadline_hits += result.deadline_hits;
      retry.seconds = elapsed();
      return retry;
    }
    return result;
  }
}

// ---- Refiner ---------------------------------------------------------------------------------------------------
Refiner::Refiner(int workers) {
  if (workers < 1) throw Error("Refiner: workers must be >= 1 (got " + std::to_string(workers) + ")");
  workers_.reserve(static_cast<size_t>(workers));
  for (int w = 0; w < workers; ++w) workers_.push_back(std::make_unique<internal::SolverSet>());
}
Refiner::~Refiner() = default;
Refiner::Refiner(Refiner&&) noexcept = default;
Refiner& Refiner::operator=(Refiner&&) noexcept = default;

int Refiner::workers() const { return static_cast<int>(workers_.size()); }

internal::SolverSet& Refiner::Worker(int worker) {
  if (worker < 0 || worker >= workers()) {
    throw Error("Refiner: worker " + std::to_string(worker) + " is not in [0, " + std::to_string(workers()) + ")");
  }
  return *workers_[static_cast<size_t>(worker)];
}

RefineResult Refiner::Refine(const RefineInput& input, const SceneContext* context, const RefineOptions& options,
                             int worker) {
  return internal::Refine(Worker(worker), input, context, options);
}

RefineResult RefineTrajectory(const RefineInput& input, const SceneContext* context, const RefineOptions& options) {
  Refiner refiner;
  return refiner.Refine(input, context, options);
}

bool GuardWithMetric(const eval::SceneEvaluator& evaluator, const std::vector<Pose2>& input, RefineResult* r,
                     eval::SubScores* before, eval::SubScores* after) {
  if (r == nullptr) throw Error("GuardWithMetric: result is null");
  if (input.size() != static_cast<size_t>(kNavsimPoses) || r->resampled.size() != input.size()) {
    throw Error("GuardWithMetric: input and result must be 8 NAVSIM poses");
  }
  const eval::SubScores b = evaluator.Evaluate(input);
  eval::SubScores a = evaluator.Evaluate(r->resampled);
  bool replaced = false;
  if (a.nc < b.nc || a.dac < b.dac) {
    std::ostringstream os;
    os << "metric guard: " << ToString(r->source) << " NC " << a.nc << " DAC " << a.dac
       << " worse than the input's NC " << b.nc << " DAC " << b.dac;
    const bool has_enforced = r->enforced && r->enforced->resampled.size() == input.size();
    const eval::SubScores e = has_enforced ? evaluator.Evaluate(r->enforced->resampled) : eval::SubScores{};
    if (has_enforced && e.nc >= b.nc && e.dac >= b.dac) {
      os << "; returned enforced (NC " << e.nc << " DAC " << e.dac << ")";
      r->source = Source::kEnforced;
      ReturnTrajectory(*std::move(r->enforced), r);
      a = e;
    } else {
      if (r->enforced) os << "; enforced NC " << e.nc << " DAC " << e.dac << " worse too";
      os << "; returned input";
      r->source = Source::kInput;
      r->feasible = r->before.Feasible();
      r->after = r->before;
      r->resampled = input;
      r->states.clear();  // the input has no model trajectory; the refined one is no longer what is returned
      r->controls.clear();
      r->dense = Trajectory();
      r->mean_displacement = r->max_displacement = 0.0;
      a = b;
    }
    r->enforced.reset();
    r->cost = 0.0;  // the cost terms were those of the refined plan
    r->cost_terms.clear();
    r->reason = os.str() + (r->reason.empty() ? "" : " (" + r->reason + ")");
    r->fallback = true;
    replaced = true;
  }
  if (before != nullptr) *before = b;
  if (after != nullptr) *after = a;
  return replaced;
}

}  // namespace rewam::refine
