// bindings_cli/python/py_refine.cc: the refiner (refine/refiner.h) from NumPy: one trajectory, a set of modes x
// participants, or the verification alone. The single-trajectory path is the one `rewam refine` runs (RefineSet with
// the scene's logged agents as obstacles and its drivable area, then GuardWithMetric), so the numbers agree.
#include <chrono>
#include <cstdio>
#include <limits>
#include <map>
#include <optional>

#include "bindings.h"
#include "rewam/core/error.h"
#include "rewam/refine/refiner.h"

namespace rewam::py {
namespace {

using refine::RefineOptions;

struct LimitField {
  const char* name;
  double refine::Limits::*member;
};
constexpr LimitField kLimitFields[] = {
    {"lon_accel_min", &refine::Limits::lon_accel_min}, {"lon_accel_max", &refine::Limits::lon_accel_max},
    {"lat_accel", &refine::Limits::lat_accel},         {"lon_jerk", &refine::Limits::lon_jerk},
    {"jerk", &refine::Limits::jerk},                   {"yaw_rate", &refine::Limits::yaw_rate},
    {"yaw_accel", &refine::Limits::yaw_accel}};

pyb::dict LimitsDict(const refine::Limits& l) {
  pyb::dict d;
  for (const LimitField& f : kLimitFields) d[f.name] = l.*f.member;
  return d;
}

void SetLimits(refine::Limits* l, const pyb::dict& values) {
  for (const auto& [key, value] : values) {
    const std::string name = pyb::str(key);
    bool known = false;
    for (const LimitField& f : kLimitFields)
      if (name == f.name) {
        l->*f.member = FiniteValue(value, "limits['" + name + "']");
        known = true;
      }
    if (!known) {
      std::string names;
      for (const LimitField& f : kLimitFields) names += (names.empty() ? "" : ", ") + std::string(f.name);
      throw Error("limits: unknown limit '" + name + "' (known: " + names + ")");
    }
  }
}

pyb::dict WeightsDict(const refine::RefineWeights& w) {
  pyb::dict d;
  d["position"] = w.position;
  d["heading"] = w.heading;
  d["progress"] = w.progress;
  d["lead"] = w.lead;
  d["accel"] = w.accel;
  d["jerk"] = w.jerk;
  d["steering_rate"] = w.steering_rate;
  d["yaw_accel"] = w.yaw_accel;
  return d;
}

// Through refine::SetWeight, so names and values are checked as `rewam refine --weight` checks them.
void SetWeights(refine::RefineWeights* w, const pyb::dict& values) {
  for (const auto& [key, value] : values) {
    const std::string name = pyb::str(key);
    char text[64];
    std::snprintf(text, sizeof(text), "%.17g", FiniteValue(value, "weights['" + name + "']"));
    refine::SetWeight(w, name + "=" + text);
  }
}

VehicleParameters VehicleFrom(const pyb::object& obj, const VehicleParameters& fallback) {
  if (obj.is_none()) return fallback;
  VehicleParameters v = fallback;
  if (!pyb::isinstance<pyb::dict>(obj)) throw Error("vehicle: expected a dict (length, width, rear_length, wheel_base, max_steering)");
  for (const auto& [key, value] : obj.cast<pyb::dict>()) {
    const std::string name = pyb::str(key);
    const double x = FiniteValue(value, "vehicle['" + name + "']");
    if (name == "length") v.length = x;
    else if (name == "width") v.width = x;
    else if (name == "rear_length") v.rear_length = x;
    else if (name == "wheel_base") v.wheel_base = x;
    else if (name == "max_steering") v.max_steering = x;
    else throw Error("vehicle: unknown field '" + name + "' (known: length, width, rear_length, wheel_base, max_steering)");
  }
  v.Validate("vehicle");
  return v;
}

pyb::dict CheckDict(const refine::CheckItem& c) {
  pyb::dict d;
  d["holds"] = c.Holds();
  d["worst"] = c.worst;
  d["time"] = c.time;
  d["where"] = c.where;
  d["steps"] = c.steps;
  return d;
}

pyb::dict VerificationDict(const refine::Verification& v) {
  pyb::dict d;
  d["feasible"] = v.Feasible();
  d["limits_hold"] = v.LimitsHold();
  d["failed_limits"] = v.FailedLimits();
  d["summary"] = v.Summary();
  pyb::dict checks;
  for (int c = 0; c < refine::kNumChecks; ++c)
    checks[refine::ToString(static_cast<refine::Check>(c))] = CheckDict(v.items[static_cast<size_t>(c)]);
  d["checks"] = checks;
  d["comfort_direct"] = ComfortDict(v.comfort_direct);
  d["metric_computed"] = v.metric_computed;
  d["comfort_metric"] = ComfortDict(v.comfort_metric);
  d["metric_off_drivable_steps"] = v.metric_off_drivable_steps;
  return d;
}

pyb::array_t<double> StatesArray(const std::vector<BicycleState>& states) {
  return RowsToArray<5>(states, [](const BicycleState& s) {
    return std::array<double, 5>{s.x, s.y, s.heading, s.v, s.steering};
  });
}

pyb::array_t<double> ControlsArray(const std::vector<BicycleControl>& controls) {
  return RowsToArray<2>(controls, [](const BicycleControl& u) {
    return std::array<double, 2>{u.acceleration, u.steering_rate};
  });
}

}  // namespace

pyb::dict RefineResultDict(const refine::RefineResult& r) {
  pyb::dict d;
  d["poses"] = PosesToArray(r.resampled);
  d["dense"] = TrajectoryToArray(r.dense);
  d["states"] = StatesArray(r.states);
  d["controls"] = ControlsArray(r.controls);
  d["source"] = refine::ToString(r.source);
  d["feasible"] = r.feasible;
  d["fallback"] = r.fallback;
  d["reason"] = r.reason;
  d["backend"] = r.backend;
  d["formulation"] = std::string(refine::ToString(r.formulation));
  d["solve_status"] = solvers::ToString(r.solve_status);
  d["solver_message"] = r.solver_message;
  d["drivable_checked"] = r.drivable_checked;
  d["cost"] = r.cost;
  pyb::dict terms;
  for (const auto& [name, value] : r.cost_terms) terms[pyb::str(name)] = value;
  d["cost_terms"] = terms;
  d["iterations"] = r.iterations;
  d["seconds"] = r.seconds;
  d["mean_displacement"] = r.mean_displacement;
  d["max_displacement"] = r.max_displacement;
  d["before"] = VerificationDict(r.before);
  d["after"] = VerificationDict(r.after);
  return d;
}

namespace {

// Options: a copy of `base` (default RefineOptions()) with `backend` and every keyword of `overrides` set as the
// attribute of that name (TypeError for a name RefineOptions does not have), then validated.
RefineOptions OptionsFrom(const pyb::object& base, const pyb::object& backend, const pyb::kwargs& overrides) {
  RefineOptions o = base.is_none() ? RefineOptions() : base.cast<RefineOptions>();
  pyb::object obj = pyb::cast(o);
  if (!backend.is_none()) obj.attr("backend") = backend;
  for (const auto& [key, value] : overrides) {
    const std::string name = pyb::str(key);
    if (name.empty() || name[0] == '_' || !pyb::hasattr(obj, name.c_str()) ||
        pyb::isinstance<pyb::function>(obj.attr(name.c_str())) || name == "validate")
      throw pyb::type_error("unknown refiner option '" + name + "' (the fields of rewam.RefineOptions)");
    obj.attr(name.c_str()) = value;
  }
  o = obj.cast<RefineOptions>();
  o.Validate();
  return o;
}

// Times of an input's rows: dt (1..N); dt None: 0.5 s for 8 rows (NAVSIM), else the refiner's step.
double RowInterval(const pyb::object& dt, size_t rows, const RefineOptions& options) {
  if (dt.is_none()) return rows == static_cast<size_t>(kNavsimPoses) ? kNavsimInterval : options.step;
  const double v = FiniteValue(dt, "dt");
  if (!(v > 0.0)) throw Error("dt: must be positive, got " + std::to_string(v));
  return v;
}

bool IsNavsim(size_t rows, double dt) { return rows == static_cast<size_t>(kNavsimPoses) && dt == kNavsimInterval; }

// The metric guard scores the 8 NAVSIM poses of the input and of the result: it needs NAVSIM's plan and a grid whose
// horizon covers its 4 s.
bool GuardWanted(const pyb::object& guard, const Scene* scene, size_t rows, double dt, const RefineOptions& options) {
  const bool covers = options.Horizon() >= kNavsimPoses * kNavsimInterval - 1e-9;
  if (guard.is_none()) return scene != nullptr && IsNavsim(rows, dt) && covers;
  const bool g = guard.cast<bool>();
  if (g && scene == nullptr) throw Error("guard: the metric guard scores plans on a scene; pass scene=");
  if (g && !IsNavsim(rows, dt)) throw Error("guard: the metric guard needs 8 poses at 0.5 s (NAVSIM's plan)");
  if (g && !covers) throw Error("guard: the metric guard needs a horizon (steps x step) of at least 4 s");
  return g;
}

refine::InitialState InitialFrom(const pyb::object& initial, const Scene* scene) {
  if (!initial.is_none()) return initial.cast<refine::InitialState>();
  if (scene == nullptr) throw Error("initial: required without a scene (rewam.InitialState(speed=...))");
  return refine::EgoInitialState(*scene);
}

pyb::dict Refine(const pyb::object& trajectory, const Scene* scene, const pyb::object& dt_arg,
                 const pyb::object& initial_arg, const pyb::object& vehicle_arg, const pyb::object& backend,
                 const pyb::object& options_arg, const pyb::object& guard_arg, bool scene_obstacles,
                 const pyb::kwargs& overrides) {
  const std::vector<Pose2> poses = PosesFromArray(trajectory, "trajectory");
  refine::SetOptions set;
  set.refine = OptionsFrom(options_arg, backend, overrides);
  set.refine_agents = false;
  const double dt = RowInterval(dt_arg, poses.size(), set.refine);
  const bool guard = GuardWanted(guard_arg, scene, poses.size(), dt, set.refine);
  const refine::InitialState initial = InitialFrom(initial_arg, scene);
  const VehicleParameters vehicle =
      VehicleFrom(vehicle_arg, scene ? scene->ego.vehicle : VehicleParameters::Pacifica());
  refine::RefineResult r;
  eval::SubScores before, after;
  bool replaced = false;
  double call_seconds = 0.0;
  {
    pyb::gil_scoped_release release;
    const auto start = std::chrono::steady_clock::now();
    std::vector<refine::ModeInput> modes(1);
    modes[0].ego = Trajectory::FromPoses(poses, dt, dt);
    std::optional<refine::SceneContext> context;
    std::vector<refine::Obstacle> obstacles;
    if (scene != nullptr) {
      context = refine::SceneContext::FromScene(*scene, 0.0, 0.25, set.refine.Horizon());
      if (scene_obstacles) obstacles = refine::SceneObstacles(*scene);
    }
    refine::SetResult result =
        refine::RefineSet(modes, initial, vehicle, obstacles, context ? &*context : nullptr, set);
    r = std::move(result.modes[0].ego);
    if (guard) replaced = refine::GuardWithMetric(eval::SceneEvaluator(*scene), poses, &r, &before, &after);
    call_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  }
  pyb::dict d = RefineResultDict(r);
  d["guarded"] = replaced;
  d["call_seconds"] = call_seconds;
  if (guard) {
    d["score_before"] = SubScoresDict(before, false);
    d["score_after"] = SubScoresDict(after, false);
  }
  return d;
}

// (M, P, T, 3) as poses[m][p][t].
std::vector<std::vector<std::vector<Pose2>>> SetPoses(const pyb::object& obj) {
  Array a = Array::ensure(obj);
  if (!a) {
    PyErr_Clear();
    throw Error("poses: expected an (M, P, T, 3) float64 array (modes x participants x times x (x, y, heading))");
  }
  if (a.ndim() != 4 || a.shape(3) != 3 || a.shape(0) < 1 || a.shape(1) < 1 || a.shape(2) < 1) {
    std::string shape;
    for (pyb::ssize_t i = 0; i < a.ndim(); ++i) shape += (i ? ", " : "") + std::to_string(a.shape(i));
    throw Error("poses: expected an (M, P, T, 3) float64 array (modes x participants x times x (x, y, heading)), got "
                "shape (" + shape + ")");
  }
  const pyb::ssize_t M = a.shape(0), P = a.shape(1), T = a.shape(2);
  std::vector<std::vector<std::vector<Pose2>>> out(static_cast<size_t>(M));
  const double* d = a.data();
  for (pyb::ssize_t m = 0; m < M; ++m) {
    out[static_cast<size_t>(m)].resize(static_cast<size_t>(P));
    for (pyb::ssize_t p = 0; p < P; ++p)
      for (pyb::ssize_t t = 0; t < T; ++t) {
        const double* v = d + ((m * P + p) * T + t) * 3;
        for (int c = 0; c < 3; ++c)
          if (!std::isfinite(v[c]))
            throw Error("poses: mode " + std::to_string(m) + ", participant " + std::to_string(p) + ", row " +
                        std::to_string(t) + ", column " + std::to_string(c) + " is not finite");
        out[static_cast<size_t>(m)][static_cast<size_t>(p)].emplace_back(v[0], v[1], v[2]);
      }
  }
  return out;
}

pyb::dict RefineSetPy(const pyb::object& poses_arg, const Scene& scene, const std::vector<std::string>& ids,
                      const pyb::object& dt_arg, const pyb::object& backend, const pyb::object& options_arg,
                      int threads, bool refine_agents, bool ego_clearance, double time_budget_s,
                      bool scene_obstacles, const pyb::object& guard_arg, const pyb::kwargs& overrides) {
  const auto poses = SetPoses(poses_arg);
  const size_t M = poses.size(), P = poses[0].size(), T = poses[0][0].size();
  if (ids.size() + 1 != P)
    throw Error("ids: " + std::to_string(ids.size()) + " agent ids for " + std::to_string(P) +
                " participants (participant 0 is the ego, the others are ids[0..P-2])");
  refine::SetOptions set;
  set.refine = OptionsFrom(options_arg, backend, overrides);
  const double dt = RowInterval(dt_arg, T, set.refine);
  const bool guard = GuardWanted(guard_arg, &scene, T, dt, set.refine);
  set.threads = threads;
  set.refine_agents = refine_agents;
  set.ego_clearance = ego_clearance;
  set.time_budget_s = time_budget_s;
  std::vector<const Agent*> agents;
  for (const std::string& id : ids) {
    const Agent* found = nullptr;
    for (const Agent& a : scene.agents)
      if (a.id == id) found = &a;
    if (found == nullptr) throw Error("ids: agent '" + id + "' is not in scene '" + scene.id + "'");
    if (!found->PresentAtZero())
      throw Error("ids: agent '" + id + "' of scene '" + scene.id + "' has no state at t = 0");
    agents.push_back(found);
  }
  std::vector<refine::ModeInput> modes(M);
  for (size_t m = 0; m < M; ++m) {
    modes[m].ego = Trajectory::FromPoses(poses[m][0], dt, dt);
    for (size_t a = 0; a < agents.size(); ++a) {
      const ObjectState& s0 = agents[a]->history.back();
      refine::AgentTrack track;
      track.agent.id = agents[a]->id;
      track.agent.type = agents[a]->type;
      track.agent.length = agents[a]->length;
      track.agent.width = agents[a]->width;
      std::vector<TrajectoryPoint> pts{{0.0, s0.pose}};
      for (size_t t = 0; t < T; ++t) pts.push_back({dt * static_cast<double>(t + 1), poses[m][a + 1][t]});
      track.agent.center = Trajectory(std::move(pts), "poses: mode " + std::to_string(m) + ", agent '" + track.agent.id + "'");
      track.initial = refine::AgentInitialState(track.agent, s0.pose, s0.Speed());
      modes[m].agents.push_back(std::move(track));
    }
  }
  refine::SetResult result;
  std::vector<bool> replaced(M, false);
  std::vector<eval::SubScores> before(M), after(M);
  {
    pyb::gil_scoped_release release;
    const refine::SceneContext context = refine::SceneContext::FromScene(scene, 0.0, 0.25, set.refine.Horizon());
    const std::vector<refine::Obstacle> obstacles =
        scene_obstacles ? refine::SceneObstacles(scene) : std::vector<refine::Obstacle>{};
    result = refine::RefineSet(modes, refine::EgoInitialState(scene), scene.ego.vehicle, obstacles, &context, set);
    if (guard) {
      const eval::SceneEvaluator evaluator(scene);
      for (size_t m = 0; m < M; ++m)
        replaced[m] = refine::GuardWithMetric(evaluator, poses[m][0], &result.modes[m].ego, &before[m], &after[m]);
    }
  }
  pyb::list out_modes;
  auto stacked = pyb::array_t<double>(std::vector<pyb::ssize_t>{static_cast<pyb::ssize_t>(M),
                                                                 static_cast<pyb::ssize_t>(P),
                                                                 static_cast<pyb::ssize_t>(T), 3});
  double* out = stacked.mutable_data();
  for (size_t m = 0; m < M; ++m) {
    const refine::ModeResult& mr = result.modes[m];
    pyb::dict mode;
    pyb::dict ego = RefineResultDict(mr.ego);
    ego["guarded"] = static_cast<bool>(replaced[m]);
    if (guard) {
      ego["score_before"] = SubScoresDict(before[m], false);
      ego["score_after"] = SubScoresDict(after[m], false);
    }
    mode["ego"] = ego;
    // Rows of (m, p): the ego's result (its input when the result holds no poses), then each agent's.
    const auto row = [&](size_t p) { return out + ((m * P + p) * T) * 3; };
    WritePoses(row(0), mr.ego.resampled.size() == T ? mr.ego.resampled : poses[m][0]);
    pyb::list agent_list;
    for (size_t a = 0; a < agents.size(); ++a) {
      const refine::AgentTrack& track = modes[m].agents[a];
      const refine::Obstacle refined =
          refine_agents ? refine::RefinedObstacle(track, mr.agents[a]) : track.agent;
      std::vector<Pose2> at_times;
      for (size_t t = 0; t < T; ++t) at_times.push_back(refined.center.PoseAt(dt * static_cast<double>(t + 1)));
      WritePoses(row(a + 1), at_times);
      pyb::dict ad = refine_agents ? RefineResultDict(mr.agents[a]) : pyb::dict();
      ad["id"] = track.agent.id;
      ad["center"] = TrajectoryToArray(refined.center);
      agent_list.append(ad);
    }
    mode["agents"] = agent_list;
    out_modes.append(mode);
  }
  pyb::dict d;
  d["modes"] = out_modes;
  d["poses"] = stacked;
  d["ids"] = ids;
  d["seconds"] = result.seconds;
  return d;
}

pyb::dict VerifyPy(const pyb::object& dense_arg, const pyb::object& initial_arg, const Scene* scene,
                   const pyb::object& vehicle_arg, const pyb::object& metric_arg, bool point_mass,
                   bool scene_obstacles, const pyb::object& options_arg, const pyb::kwargs& overrides) {
  const refine::RefineOptions o = OptionsFrom(options_arg, pyb::none(), overrides);
  const std::vector<Pose2> dense = PosesFromArray(dense_arg, "dense", static_cast<pyb::ssize_t>(o.steps) + 1);
  const std::vector<Pose2> metric =
      metric_arg.is_none() ? std::vector<Pose2>{} : PosesFromArray(metric_arg, "metric_poses", kNavsimPoses);
  const refine::InitialState initial = InitialFrom(initial_arg, scene);
  const VehicleParameters vehicle =
      VehicleFrom(vehicle_arg, scene ? scene->ego.vehicle : VehicleParameters::Pacifica());
  refine::Verification v;
  {
    pyb::gil_scoped_release release;
    std::optional<refine::SceneContext> context;
    std::vector<refine::Obstacle> obstacles;
    if (scene != nullptr) {
      context = refine::SceneContext::FromScene(*scene, 0.0, 0.25, o.Horizon());
      if (scene_obstacles) obstacles = refine::SceneObstacles(*scene);
    }
    v = refine::Verify(dense, initial, vehicle, point_mass, obstacles, context ? &*context : nullptr, metric, o);
  }
  return VerificationDict(v);
}

// An optional argument as the object the functions above take (None when absent).
template <class T>
pyb::object Obj(const std::optional<T>& value) {
  return value ? pyb::cast(*value) : pyb::none();
}
using WeightMap = std::optional<std::map<std::string, double>>;

constexpr const char* kOptionsDoc =
    "Refiner options (refine/refiner.h RefineOptions; every default is the C++ one). backend: 'ipopt', 'ceres', "
    "'nlopt-slsqp', 'nlopt-auglag' or 'smooth'. formulation: 'auto' (shooting for ceres, collocation otherwise), "
    "'shooting' or 'collocation' (smooth ignores it). steps, step s: the grid (NAVSIM's 40 x 0.1 s; steps in 4..1000, "
    "step in (0, 1]; NAVSIM's metric checks only on its grid). margin: fraction of each comfort bound used as the "
    "problem's hard limit. steering_rate_limit rad/s. drivable_margin, clearance_margin m. obstacle_radius m: "
    "obstacles farther from the input are ignored at that step. clearance_screen m. time_budget_s: per trajectory. "
    "max_iterations. limit_tolerance: slack on the full bounds in the verification. dynamics_tolerance m or rad. "
    "metric_comfort: also run the PDMS pipeline's comfort check. offer_enforced. shooting_knot_interval s (the "
    "shooting formulation; a whole multiple of step). swept_collision: also check the boxes between the samples. "
    "weights: {name: value} of position, heading, progress, lead, accel, jerk, steering_rate, yaw_accel. limits: "
    "{name: value} of "
    "lon_accel_min, lon_accel_max, lat_accel, lon_jerk, jerk, "
    "yaw_rate, yaw_accel (NAVSIM's bounds).";

}  // namespace

void BindRefiner(pyb::module_& m) {
  const RefineOptions d;
  pyb::class_<RefineOptions>(m, "RefineOptions", kOptionsDoc)
      .def(pyb::init([](const std::string& backend, const std::string& formulation, int steps, double step,
                        double margin, double steering_rate_limit, double drivable_margin, double clearance_margin,
                        double obstacle_radius, double clearance_screen, double time_budget_s, int max_iterations,
                        double limit_tolerance, double dynamics_tolerance, bool metric_comfort, bool offer_enforced,
                        double shooting_knot_interval, bool swept_collision, const WeightMap& weights,
                        const WeightMap& limits) {
             RefineOptions o;
             o.backend = refine::ParseBackend(backend);
             o.formulation = refine::ParseFormulation(formulation);
             o.steps = steps;
             o.step = step;
             o.margin = margin;
             o.steering_rate_limit = steering_rate_limit;
             o.drivable_margin = drivable_margin;
             o.clearance_margin = clearance_margin;
             o.obstacle_radius = obstacle_radius;
             o.clearance_screen = clearance_screen;
             o.time_budget_s = time_budget_s;
             o.max_iterations = max_iterations;
             o.limit_tolerance = limit_tolerance;
             o.dynamics_tolerance = dynamics_tolerance;
             o.metric_comfort = metric_comfort;
             o.offer_enforced = offer_enforced;
             o.shooting_knot_interval = shooting_knot_interval;
             o.swept_collision = swept_collision;
             if (weights) SetWeights(&o.weights, Obj(weights).cast<pyb::dict>());
             if (limits) SetLimits(&o.limits, Obj(limits).cast<pyb::dict>());
             o.Validate();
             return o;
           }),
           pyb::kw_only(), pyb::arg("backend") = std::string(refine::ToString(d.backend)),
           pyb::arg("formulation") = std::string(refine::ToString(d.formulation)), pyb::arg("steps") = d.steps,
           pyb::arg("step") = d.step, pyb::arg("margin") = d.margin,
           pyb::arg("steering_rate_limit") = d.steering_rate_limit, pyb::arg("drivable_margin") = d.drivable_margin,
           pyb::arg("clearance_margin") = d.clearance_margin, pyb::arg("obstacle_radius") = d.obstacle_radius,
           pyb::arg("clearance_screen") = d.clearance_screen, pyb::arg("time_budget_s") = d.time_budget_s,
           pyb::arg("max_iterations") = d.max_iterations, pyb::arg("limit_tolerance") = d.limit_tolerance,
           pyb::arg("dynamics_tolerance") = d.dynamics_tolerance, pyb::arg("metric_comfort") = d.metric_comfort,
           pyb::arg("offer_enforced") = d.offer_enforced, pyb::arg("shooting_knot_interval") = d.shooting_knot_interval,
           pyb::arg("swept_collision") = d.swept_collision, pyb::arg("weights") = pyb::none(),
           pyb::arg("limits") = pyb::none())
      .def_property(
          "backend", [](const RefineOptions& o) { return std::string(refine::ToString(o.backend)); },
          [](RefineOptions& o, const std::string& name) { o.backend = refine::ParseBackend(name); })
      .def_property(
          "formulation", [](const RefineOptions& o) { return std::string(refine::ToString(o.formulation)); },
          [](RefineOptions& o, const std::string& name) { o.formulation = refine::ParseFormulation(name); })
      .def_readwrite("steps", &RefineOptions::steps)
      .def_readwrite("step", &RefineOptions::step)
      .def_readwrite("margin", &RefineOptions::margin)
      .def_readwrite("steering_rate_limit", &RefineOptions::steering_rate_limit)
      .def_readwrite("drivable_margin", &RefineOptions::drivable_margin)
      .def_readwrite("clearance_margin", &RefineOptions::clearance_margin)
      .def_readwrite("obstacle_radius", &RefineOptions::obstacle_radius)
      .def_readwrite("clearance_screen", &RefineOptions::clearance_screen)
      .def_readwrite("time_budget_s", &RefineOptions::time_budget_s)
      .def_readwrite("max_iterations", &RefineOptions::max_iterations)
      .def_readwrite("limit_tolerance", &RefineOptions::limit_tolerance)
      .def_readwrite("dynamics_tolerance", &RefineOptions::dynamics_tolerance)
      .def_readwrite("metric_comfort", &RefineOptions::metric_comfort)
      .def_readwrite("offer_enforced", &RefineOptions::offer_enforced)
      .def_readwrite("shooting_knot_interval", &RefineOptions::shooting_knot_interval)
      .def_readwrite("swept_collision", &RefineOptions::swept_collision)
      .def_property(
          "weights", [](const RefineOptions& o) { return WeightsDict(o.weights); },
          [](RefineOptions& o, const pyb::dict& w) { SetWeights(&o.weights, w); },
          "Cost weights as a dict (a copy); assign a dict to change some of them.")
      .def_property(
          "limits", [](const RefineOptions& o) { return LimitsDict(o.limits); },
          [](RefineOptions& o, const pyb::dict& l) { SetLimits(&o.limits, l); },
          "NAVSIM's comfort bounds as a dict (a copy); assign a dict to change some of them.")
      .def("validate", &RefineOptions::Validate, "Raises rewam.Error naming the first bad field.")
      .def("__repr__", [](const RefineOptions& o) {
        char s[256];
        std::snprintf(s, sizeof(s), "<rewam.RefineOptions backend='%s' margin=%g time_budget_s=%g max_iterations=%d>",
                      refine::ToString(o.backend), o.margin, o.time_budget_s, o.max_iterations);
        return std::string(s);
      });

  pyb::class_<refine::InitialState>(m, "InitialState",
                                    "The state a trajectory starts from at t = 0: pose (rear axle), speed m/s, "
                                    "acceleration m/s^2, steering angle rad.")
      .def(pyb::init([](double x, double y, double heading, double speed, double acceleration, double steering) {
             refine::InitialState s;
             s.pose = Pose2(x, y, heading);
             s.speed = speed;
             s.acceleration = acceleration;
             s.steering = steering;
             return s;
           }),
           pyb::kw_only(), pyb::arg("x") = 0.0, pyb::arg("y") = 0.0, pyb::arg("heading") = 0.0,
           pyb::arg("speed") = 0.0, pyb::arg("acceleration") = 0.0, pyb::arg("steering") = 0.0)
      .def_static("from_scene", &refine::EgoInitialState, pyb::arg("scene"),
                  "The ego's initial state of a scene (speed, acceleration, steering from the yaw rate).")
      .def_property_readonly("pose", [](const refine::InitialState& s) {
        return pyb::make_tuple(s.pose.x, s.pose.y, s.pose.heading);
      })
      .def_readwrite("speed", &refine::InitialState::speed)
      .def_readwrite("acceleration", &refine::InitialState::acceleration)
      .def_readwrite("steering", &refine::InitialState::steering)
      .def("__repr__", [](const refine::InitialState& s) {
        char t[200];
        std::snprintf(t, sizeof(t), "<rewam.InitialState pose=(%g, %g, %g) speed=%g acceleration=%g steering=%g>",
                      s.pose.x, s.pose.y, s.pose.heading, s.speed, s.acceleration, s.steering);
        return std::string(t);
      });

  m.def("backends", &refine::BackendNames, "The refiner backends built into this module.");

  using Vehicle = std::optional<std::map<std::string, double>>;
  m.def(
      "refine",
      [](const pyb::object& trajectory, const Scene* scene, std::optional<double> dt,
         std::optional<refine::InitialState> initial, const Vehicle& vehicle, std::optional<std::string> backend,
         std::optional<RefineOptions> options, std::optional<bool> guard, bool scene_obstacles,
         const pyb::kwargs& overrides) {
        return Refine(trajectory, scene, Obj(dt), Obj(initial), Obj(vehicle), Obj(backend), Obj(options), Obj(guard),
                      scene_obstacles, overrides);
      },
      pyb::arg("trajectory"), pyb::arg("scene") = pyb::none(), pyb::kw_only(),
        pyb::arg("dt") = pyb::none(), pyb::arg("initial") = pyb::none(), pyb::arg("vehicle") = pyb::none(),
        pyb::arg("backend") = pyb::none(), pyb::arg("options") = pyb::none(), pyb::arg("guard") = pyb::none(),
        pyb::arg("scene_obstacles") = true,
        R"doc(Refines one ego trajectory with the solver-backed refiner (the path `rewam refine` runs).

trajectory: (N, 3) float64 rows (x, y, heading), rear axle, scene frame, at t = dt * (1..N); dt None: 0.5 s for
    8 rows (NAVSIM's plan), else 0.1 s (dense states: 40 rows up to 4 s).
scene: a rewam.Scene: its drivable area is a constraint and a check, its logged agents are obstacles
    (scene_obstacles=False: none), its ego gives the initial state and the vehicle. None: no map, no obstacles,
    `initial` required.
initial: rewam.InitialState (default: the scene's ego). vehicle: dict of VehicleParameters fields.
backend, options: a rewam.RefineOptions (default RefineOptions()), backend overriding its backend; any further
    keyword (margin=0.8, time_budget_s=2, weights={...}) sets that RefineOptions field.
guard: apply the NC/DAC rule on the PDM Score (GuardWithMetric, as the CLI does); default: on when a scene is
    given and the trajectory is 8 poses at 0.5 s.

Returns a dict: poses (N, 3) the refined trajectory at the input's times; dense (41, 4) t, x, y, heading at 0.1 s;
states (41, 5) x, y, heading, v, steering; controls (40, 2) acceleration, steering rate; source ('refined',
'enforced', 'stopping', 'input'); feasible; fallback; reason; backend; solve_status; solver_message; iterations;
seconds (the solve); call_seconds (wall time of all the C++ work of this call: the scene's drivable field, the
refinement and the guard, with the GIL released); cost; cost_terms; mean_displacement, max_displacement (m); before and after: the verification report
of the input and of the result (feasible, summary, checks {name: {holds, worst, time, where, steps}},
comfort_direct, comfort_metric); guarded, and with the guard score_before / score_after (PDM sub-scores).
The GIL is released while refining. Bad input raises rewam.Error (a ValueError) naming the field.)doc");

  m.def(
      "refine_set",
      [](const pyb::object& poses, const Scene& scene, const std::vector<std::string>& ids, std::optional<double> dt,
         std::optional<std::string> backend, std::optional<RefineOptions> options, int threads, bool refine_agents,
         bool ego_clearance, double time_budget_s, bool scene_obstacles, std::optional<bool> guard,
         const pyb::kwargs& overrides) {
        return RefineSetPy(poses, scene, ids, Obj(dt), Obj(backend), Obj(options), threads, refine_agents,
                           ego_clearance, time_budget_s, scene_obstacles, Obj(guard), overrides);
      },
      pyb::arg("poses"), pyb::arg("scene"), pyb::kw_only(),
        pyb::arg("ids") = std::vector<std::string>{}, pyb::arg("dt") = pyb::none(), pyb::arg("backend") = pyb::none(),
        pyb::arg("options") = pyb::none(), pyb::arg("threads") = 1, pyb::arg("refine_agents") = true,
        pyb::arg("ego_clearance") = true, pyb::arg("time_budget_s") = std::numeric_limits<double>::infinity(),
        pyb::arg("scene_obstacles") = true, pyb::arg("guard") = pyb::none(),
        R"doc(Refines a set of joint modes (refine::RefineSet): every mode's agents first, then its ego against them.

poses: (M, P, T, 3) float64: mode m, participant p, row t at t = dt * (t + 1); participant 0 is the ego (rear axle),
    participant p >= 1 the scene agent ids[p - 1] (box centre; it must have a state at t = 0).
threads: worker threads; refine_agents False: agents are obstacles as given; ego_clearance False: the ego is refined
    for the limits and the drivable area only; time_budget_s: for the whole set; scene_obstacles: the scene's logged
    agents not among ids are obstacles too; guard: as in refine(), per mode. backend, options and keywords as in
    refine().
Returns {'modes': [{'ego': result, 'agents': [result + 'id' + 'center' (N, 4)]}], 'poses': (M, P, T, 3) the refined
    poses (agents as box centres), 'ids', 'seconds'}; each result as refine() returns it.)doc");

  m.def(
      "verify",
      [](const pyb::object& dense, std::optional<refine::InitialState> initial, const Scene* scene,
         const Vehicle& vehicle, const pyb::object& metric_poses, bool point_mass, bool scene_obstacles,
         std::optional<RefineOptions> options, const pyb::kwargs& overrides) {
        return VerifyPy(dense, Obj(initial), scene, Obj(vehicle), metric_poses, point_mass, scene_obstacles,
                        Obj(options), overrides);
      },
      pyb::arg("dense"), pyb::kw_only(), pyb::arg("initial") = pyb::none(), pyb::arg("scene") = pyb::none(),
      pyb::arg("vehicle") = pyb::none(), pyb::arg("metric_poses") = pyb::none(), pyb::arg("point_mass") = false,
      pyb::arg("scene_obstacles") = true, pyb::arg("options") = pyb::none(),
      R"doc(The refiner's verification alone (refine::Verify, by finite differences of the poses) of any trajectory.

dense: (41, 3) float64 poses at t = 0, 0.1, ..., 4.0 s (rear axle). metric_poses: (8, 3) NAVSIM poses for the
PDM pipeline's comfort check (None: skipped). initial, scene, vehicle, options and keywords as in refine().
Returns the verification report dict (feasible, limits_hold, summary, checks, comfort_direct, comfort_metric).)doc");
}

}  // namespace rewam::py
