// bindings_cli/python/py_planner.cc: ReWAM plan-and-refine (rewam/planner/planner.h): load a model once, plan scenes.
// The options and their defaults are those of `rewam plan` (bindings_cli/cmd_plan.cc), so a scene planned here and
// there with the same seed gets the same plan.
#include <limits>
#include <memory>

#include "bindings.h"
#include "rewam/core/error.h"
#include "rewam/core/model.h"
#include "rewam/planner/planner.h"

namespace rewam::py {
namespace {

pyb::dict StageDict(const refine::StageTime& s) {
  pyb::dict d;
  d["wall_ms"] = s.wall_ms;
  d["cpu_ms"] = s.cpu_ms;
  return d;
}

// poses[m][i][t] as an (M, P, T, 3) array.
pyb::array_t<double> LevelArray(const model::LevelPrediction& level) {
  const size_t M = level.poses.size(), P = M ? level.poses[0].size() : 0, T = P ? level.poses[0][0].size() : 0;
  pyb::array_t<double> a(std::vector<pyb::ssize_t>{static_cast<pyb::ssize_t>(M), static_cast<pyb::ssize_t>(P),
                                                    static_cast<pyb::ssize_t>(T), 3});
  double* d = a.mutable_data();
  for (const auto& mode : level.poses)
    for (const auto& participant : mode) d = WritePoses(d, participant);
  return a;
}

pyb::dict ResultDict(const refine::PlannerResult& r) {
  pyb::dict d;
  d["scene_id"] = r.scene_id;
  d["levels"] = r.levels;
  d["num_modes"] = r.modes;
  d["solver"] = r.solver;
  d["plan"] = PosesToArray(r.plan);
  d["chosen"] = r.chosen;
  d["reason"] = r.reason;
  const size_t M = r.candidates.size();
  pyb::array_t<double> candidates(std::vector<pyb::ssize_t>{static_cast<pyb::ssize_t>(M), kNavsimPoses, 3});
  double* cand = candidates.mutable_data();
  for (const auto& candidate : r.candidates) {
    if (candidate.size() != static_cast<size_t>(kNavsimPoses))
      throw Error("planner: scene '" + r.scene_id + "': a candidate of " + std::to_string(candidate.size()) + " poses");
    cand = WritePoses(cand, candidate);
  }
  d["candidates"] = candidates;
  d["ids"] = r.ids;
  d["valid"] = r.valid;
  d["modes"] = r.raw.empty() ? pyb::object(pyb::none()) : pyb::object(LevelArray(r.raw.back()));
  pyb::list raw;
  for (const auto& level : r.raw) raw.append(LevelArray(level));
  d["raw_levels"] = raw;
  pyb::list scores;
  for (const auto& c : r.scores) {
    pyb::dict s;
    s["mode"] = c.mode;
    s["score"] = c.score;
    s["expected_pdms"] = c.expected_pdms;
    s["worst_nc"] = c.worst_nc;
    s["mean_ttc"] = c.mean_ttc;
    s["worst_ttc"] = c.worst_ttc;
    s["dac"] = c.dac;
    s["ddc"] = c.ddc;
    s["ep"] = c.ep;
    s["comfort"] = c.comfort;
    s["progress_m"] = c.progress_m;
    pyb::list worlds;
    for (const auto& ws : c.worlds) {
      pyb::dict wd = SubScoresDict(ws.scores, false);
      wd["world"] = ws.world;
      worlds.append(wd);
    }
    s["worlds"] = worlds;
    s["constant_velocity"] = SubScoresDict(c.constant_velocity, false);
    pyb::dict features;
    for (size_t k = 0; k < c.features.size(); ++k) features[refine::SelectionFeatureNames()[k].c_str()] = c.features[k];
    s["features"] = features;
    scores.append(s);
  }
  d["scores"] = scores;
  pyb::list refined;
  for (size_t m = 0; m < r.refined.size(); ++m) {
    pyb::dict e = RefineResultDict(r.refined[m].ego);
    e["guarded"] = static_cast<bool>(r.guarded[m]);
    e["kept_raw"] = static_cast<bool>(r.kept_raw[m]);
    pyb::list agents;
    for (size_t a = 0; a < r.refined[m].agents.size(); ++a) {
      pyb::dict ad = RefineResultDict(r.refined[m].agents[a]);
      ad["id"] = r.ids[static_cast<size_t>(r.agent_slots[a])];
      agents.append(ad);
    }
    pyb::dict mode;
    mode["ego"] = e;
    mode["agents"] = agents;
    refined.append(mode);
  }
  d["refined"] = refined;
  pyb::list worlds;
  for (const auto& world : r.worlds) {
    pyb::dict agents;
    for (size_t a = 0; a < world.size(); ++a)
      agents[pyb::str(r.ids[static_cast<size_t>(r.agent_slots[a])])] = TrajectoryToArray(world[a]);
    worlds.append(agents);
  }
  d["worlds"] = worlds;
  pyb::dict timing;
  timing["features"] = StageDict(r.timing.features);
  timing["model"] = StageDict(r.timing.model);
  timing["refine"] = StageDict(r.timing.refine);
  timing["select"] = StageDict(r.timing.select);
  timing["total"] = StageDict(r.timing.total);
  timing["world_ms"] = r.timing.world_ms;
  timing["level_ms"] = r.timing.level_ms;
  d["timing"] = timing;
  return d;
}

class PyPlanner {
 public:
  PyPlanner(const std::string& model_path, int levels, int modes, int flow_steps, std::uint64_t seed,
            const std::string& solver, int threads, bool refine_agents, bool ego_clearance, double agent_refine_radius,
            const pyb::object& refine_options, double time_budget_s, const std::string& aggregation,
            const std::string& selector, const std::string& keep_raw, const std::string& worlds, int torch_threads) {
    refine::PlannerOptions o;
    o.levels = levels;
    o.modes = modes;
    o.flow_steps = flow_steps;
    o.seed = seed;
    o.solver = solver;
    o.threads = threads;
    o.refine_agents = refine_agents;
    o.ego_clearance = ego_clearance;
    o.agent_refine_radius = agent_refine_radius;
    if (!refine_options.is_none()) o.refine = refine_options.cast<refine::RefineOptions>();
    o.time_budget_s = time_budget_s;
    refine::ResolveSelection(aggregation, selector, model_path, &o.selection);
    o.selection.keep_raw = refine::ParseKeepRaw(keep_raw);
    if (worlds != "predicted" && worlds != "constant_velocity" && worlds != "predicted+constant_velocity")
      throw Error("worlds: expected predicted, predicted+constant_velocity or constant_velocity, got '" + worlds + "'");
    o.selection.predicted_worlds = worlds != "constant_velocity";
    o.selection.constant_velocity_world = worlds == "predicted+constant_velocity";
    o.Validate();  // options first: a typo is reported before the model is loaded
    if (torch_threads < 1) throw Error("torch_threads: must be >= 1, got " + std::to_string(torch_threads));
    pyb::gil_scoped_release release;
    model::SetThreads(torch_threads);
    planner_ = std::make_unique<refine::Planner>(model_path, o);
  }

  pyb::dict Plan(const Scene& scene) const {
    refine::PlannerResult r;
    {
      pyb::gil_scoped_release release;
      r = planner_->Plan(scene);
    }
    return ResultDict(r);
  }

  [[nodiscard]] pyb::dict Options() const {
    const refine::PlannerOptions& o = planner_->Options();
    const model::ModelConfig& c = planner_->GetModel().Config();
    pyb::dict d;
    d["levels"] = o.levels < 0 ? c.levels : o.levels;
    d["modes"] = o.modes < 0 ? c.modes : o.modes;
    d["flow_steps"] = o.flow_steps < 0 ? c.flow_steps : o.flow_steps;
    d["seed"] = o.seed;
    d["solver"] = o.solver;
    d["threads"] = o.threads;
    d["refine_agents"] = o.refine_agents;
    d["ego_clearance"] = o.ego_clearance;
    d["agent_refine_radius"] = o.agent_refine_radius;
    d["aggregation"] = refine::ToString(o.selection.aggregation);
    d["keep_raw"] = refine::ToString(o.selection.keep_raw);
    d["max_agents"] = c.max_agents;
    return d;
  }

 private:
  std::unique_ptr<refine::Planner> planner_;
};

}  // namespace

void BindPlanner(pyb::module_& m) {
  const refine::PlannerOptions d;
  pyb::class_<PyPlanner>(
      m, "Planner",
      "ReWAM plan-and-refine (rewam/planner/planner.h): the model is loaded once; plan(scene) samples "
      "level-k joint modes, refines them and selects an ego plan using only what is known at "
      "t = 0. plan() may be called from several threads (the GIL is released).")
      .def(pyb::init<const std::string&, int, int, int, std::uint64_t, const std::string&, int, bool, bool, double,
                     const pyb::object&, double, const std::string&, const std::string&, const std::string&,
                     const std::string&, int>(),
           pyb::arg("model_path"), pyb::kw_only(), pyb::arg("levels") = d.levels, pyb::arg("modes") = d.modes,
           pyb::arg("flow_steps") = d.flow_steps, pyb::arg("seed") = d.seed, pyb::arg("solver") = d.solver,
           pyb::arg("threads") = d.threads, pyb::arg("refine_agents") = d.refine_agents,
           pyb::arg("ego_clearance") = d.ego_clearance, pyb::arg("agent_refine_radius") = d.agent_refine_radius,
           pyb::arg("refine_options") = pyb::none(), pyb::arg("time_budget_s") = d.time_budget_s,
           pyb::arg("aggregation") = "auto", pyb::arg("selector") = "", pyb::arg("keep_raw") = "metric",
           pyb::arg("worlds") = "predicted", pyb::arg("torch_threads") = 1,
           R"doc(Loads a model file (`rewam train`); the options are `rewam plan`'s, with its defaults.

levels, modes, flow_steps: K, M and the flow steps (-1: the model's config). seed: sampling seed. solver: a refiner
backend or 'none' (keep the raw samples). threads: refinement worker threads. refine_agents, ego_clearance: as
`rewam plan --no-refine-agents / --ego-clearance`. agent_refine_radius: `--agent-radius` (metres; only agents
that come this near some ego sample are refined; math.inf: every agent). refine_options: a rewam.RefineOptions (its time_budget_s is per
trajectory; the backend is set from solver). time_budget_s: refinement budget of one plan() call. aggregation:
'auto' (default: 'learned' when the model has a companion selector file MODEL.selector.json, else 'worst'),
'learned', 'worst', 'worst_nc' or 'expected'; selector: the learned rule's file (default: the companion file).
keep_raw: 'never', 'feasible' or 'metric'. worlds: 'predicted',
'predicted+constant_velocity' or 'constant_velocity'. torch_threads: the model's intra-op threads (process-wide).)doc")
      .def("plan", &PyPlanner::Plan, pyb::arg("scene"),
           R"doc(Plans one scene. Returns a dict: plan (8, 3) the chosen plan (x, y, heading at t = 0.5 .. 4.0 s);
chosen (index into candidates); reason; candidates (M, 8, 3); modes (M, P, 8, 3) the last level's raw samples
(participant 0 the ego, then ids[1:]; valid marks real participants); raw_levels (one (M, P, 8, 3) per level 0..K);
scores (per candidate: score, expected_pdms, worst_nc, mean_ttc, worst_ttc, dac, ddc, ep, comfort, progress_m, worlds,
constant_velocity, features {name: value});
refined (per mode: ego and agents refinement results, with guarded and kept_raw); worlds (per mode: {agent id:
(N, 4) t, x, y, heading}); timing ({features, model, refine, select, total}: {wall_ms, cpu_ms}, world_ms,
level_ms).)doc")
      .def_property_readonly("options", &PyPlanner::Options, "The effective options (the model's config filled in).");
}

}  // namespace rewam::py
