// rewam plan: ReWAM plan-and-refine (refine/planner/include/rewam/planner/planner.h) on a scene dataset.
//
//   rewam plan SCENES.jsonl --model FILE [--levels K] [--modes M] [--solver NAME|none] [--threads N] [--seed S]
//        -o plans.jsonl [--details details.jsonl] [--pictures DIR] [--max-scenes N]
// plans.jsonl is a plans file (docs/plans-format.md): the chosen plan as "poses", the other candidates as "modes"
// with their selection scores. The details file (docs/planning.md) records everything per scene. Every scene is
// planned before anything is written, and every file is written atomically: a bad scene or model leaves no output.
#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>

#include "commands.h"
#include "rewam/core/error.h"
#include "rewam/core/eval/plans_io.h"
#include "rewam/core/plan_render.h"
#include "rewam/core/scene_io.h"
#include "rewam/planner/planner.h"

namespace rewam::cli {
namespace {

using nlohmann::json;

struct PlanArgs {
  std::string scenes, model, solver = refine::kDefaultPlanSolver, output, details, pictures, selector;
  std::string aggregation = "auto", keep_raw = "metric", worlds = "predicted";
  bool ego_clearance = false;
  int levels = -1, modes = -1, flow_steps = -1, intermediate_steps = -1, threads = 1, max_scenes = -1;
  std::uint64_t seed = 0;
  bool no_refine_agents = false;
  double agent_radius = refine::PlannerOptions{}.agent_refine_radius;
  double time_budget = 1.0;
  double noise_scale = 1.0;
  std::vector<std::string> weights;
  std::string shard;
};

json PosesJson(const std::vector<Pose2>& poses) {
  json a = json::array();
  for (const auto& p : poses) a.push_back({p.x, p.y, p.heading});
  return a;
}

json TrajectoryJson(const Trajectory& t) {
  json a = json::array();
  for (const auto& p : t.Points()) a.push_back({p.t, p.pose.x, p.pose.y, p.pose.heading});
  return a;
}

json RefineJson(const refine::RefineResult& r) {
  return {{"source", refine::ToString(r.source)},
          {"feasible", r.feasible},
          {"fallback", r.fallback},
          {"reason", r.reason},
          {"backend", r.backend},
          {"solve_status", solvers::ToString(r.solve_status)},
          {"solver_message", r.solver_message},
          {"drivable_checked", r.drivable_checked},
          {"iterations", r.iterations},
          {"deadline_hits", r.deadline_hits},
          {"seconds", r.seconds},
          {"mean_displacement", r.mean_displacement},
          {"max_displacement", r.max_displacement},
          {"before", r.before.Summary()},
          {"after", r.after.Summary()},
          {"resampled", PosesJson(r.resampled)}};
}

json StageJson(const refine::StageTime& s) { return {{"wall", s.wall_ms}, {"cpu", s.cpu_ms}}; }

json SubScoresJson(const eval::SubScores& s) {
  return {{"nc", s.nc}, {"dac", s.dac}, {"ddc", s.ddc}, {"ttc", s.ttc}, {"ep", s.ep},
          {"comfort", s.comfort}, {"progress_m", s.progress}, {"pdms", s.pdms}};
}

json DetailsJson(const refine::PlannerResult& r, const refine::PlannerOptions& o) {
  json d;
  d["schema"] = "rewam.plan_details";
  d["version"] = 1;
  d["scene_id"] = r.scene_id;
  d["levels"] = r.levels;
  d["modes"] = r.modes;
  d["solver"] = r.solver;
  d["seed"] = o.seed;
  d["refine_agents"] = o.refine_agents;
  d["ego_clearance"] = o.ego_clearance;
  d["agent_refine_radius"] = std::isfinite(o.agent_refine_radius) ? json(o.agent_refine_radius) : json(nullptr);
  d["aggregation"] = refine::ToString(o.selection.aggregation);
  d["keep_raw"] = refine::ToString(o.selection.keep_raw);
  d["worlds"] = !o.selection.predicted_worlds         ? "constant_velocity"
               : o.selection.constant_velocity_world ? "predicted+constant_velocity"
                                                     : "predicted";
  json participants = json::array();
  for (size_t i = 0; i < r.ids.size(); ++i)
    if (r.valid[i]) participants.push_back({{"slot", i}, {"id", r.ids[i]}});
  d["participants"] = participants;
  json raw = json::array();
  for (size_t k = 0; k < r.raw.size(); ++k) {
    json modes = json::array();
    for (const auto& mode : r.raw[k].poses) {
      json agents = json::object();
      for (size_t i = 1; i < mode.size(); ++i)
        if (r.valid[i]) agents[r.ids[i]] = PosesJson(mode[i]);
      modes.push_back({{"ego", PosesJson(mode[0])}, {"agents", agents}});
    }
    raw.push_back({{"level", k}, {"modes", modes}});
  }
  d["raw"] = raw;
  json refined = json::array();
  for (size_t m = 0; m < r.refined.size(); ++m) {
    json agents = json::array();
    for (size_t a = 0; a < r.refined[m].agents.size(); ++a) {
      json j = RefineJson(r.refined[m].agents[a]);
      j["id"] = r.ids[static_cast<size_t>(r.agent_slots[a])];
      agents.push_back(j);
    }
    json ego = RefineJson(r.refined[m].ego);
    ego["guarded"] = static_cast<bool>(r.guarded[m]);
    ego["kept_raw"] = static_cast<bool>(r.kept_raw[m]);
    refined.push_back({{"mode", m}, {"ego", ego}, {"agents", agents}});
  }
  d["refined"] = refined;
  json worlds = json::array();
  for (const auto& w : r.worlds) {
    json agents = json::object();
    for (size_t a = 0; a < w.size(); ++a) agents[r.ids[static_cast<size_t>(r.agent_slots[a])]] = TrajectoryJson(w[a]);
    worlds.push_back(agents);
  }
  d["worlds"] = worlds;
  json candidates = json::array();
  for (const auto& c : r.candidates) candidates.push_back(PosesJson(c));
  d["candidates"] = candidates;
  json scores = json::array();
  for (const auto& c : r.scores) {
    json per_world = json::array();
    for (const auto& w : c.worlds) {
      json j = SubScoresJson(w.scores);
      j["world"] = w.world;
      per_world.push_back(j);
    }
    scores.push_back({{"mode", c.mode},
                      {"score", c.score},
                      {"expected_pdms", c.expected_pdms},
                      {"worst_nc", c.worst_nc},
                      {"mean_ttc", c.mean_ttc},
                      {"worst_ttc", c.worst_ttc},
                      {"dac", c.dac},
                      {"ddc", c.ddc},
                      {"ep", c.ep},
                      {"comfort", c.comfort},
                      {"progress_m", c.progress_m},
                      {"worlds", per_world},
                      {"constant_velocity", SubScoresJson(c.constant_velocity)},
                      {"features", c.features}});
  }
  d["scores"] = scores;
  d["feature_names"] = refine::SelectionFeatureNames();
  if (o.selection.selector) d["selector"] = o.selection.selector->description;
  d["chosen"] = r.chosen;
  d["plan"] = PosesJson(r.plan);
  d["reason"] = r.reason;
  d["timing_ms"] = {{"features", StageJson(r.timing.features)}, {"model", StageJson(r.timing.model)},
                    {"world", r.timing.world_ms}, {"levels", r.timing.level_ms},
                    {"refine", StageJson(r.timing.refine)}, {"select", StageJson(r.timing.select)},
                    {"total", StageJson(r.timing.total)}};
  return d;
}

// The ego's trajectory from its pose at t = 0 through 8 NAVSIM poses.
Trajectory EgoTrajectory(const Scene& scene, const std::vector<Pose2>& poses) {
  std::vector<TrajectoryPoint> pts{{0.0, scene.ego.Current().pose}};
  for (size_t i = 0; i < poses.size(); ++i) pts.push_back({kNavsimInterval * static_cast<double>(i + 1), poses[i]});
  return Trajectory(std::move(pts), "ego plan");
}

std::string PictureSvg(const Scene& scene, const refine::PlannerResult& r) {
  PlanPicture pic;
  pic.scene = &scene;
  const auto& last = r.raw.back().poses;
  for (const auto& mode : last) pic.ego_modes.push_back(EgoTrajectory(scene, mode[0]));
  pic.raw_plan = EgoTrajectory(scene, last[static_cast<size_t>(r.chosen)][0]);
  if (!r.refined.empty()) {
    const refine::RefineResult& e = r.refined[static_cast<size_t>(r.chosen)].ego;
    pic.refined_plan = e.dense.Empty() ? EgoTrajectory(scene, r.plan) : e.dense;
  }
  pic.agent_predictions.assign(scene.agents.size(), {});
  for (size_t a = 0; a < r.agent_slots.size(); ++a) {
    const std::string& id = r.ids[static_cast<size_t>(r.agent_slots[a])];
    for (size_t s = 0; s < scene.agents.size(); ++s)
      if (scene.agents[s].id == id) pic.agent_predictions[s].push_back(r.worlds[static_cast<size_t>(r.chosen)][a]);
  }
  const refine::Limits limits;
  pic.limits = ProfileLimits{limits.lon_accel_min, limits.lon_accel_max, limits.lon_jerk};
  std::ostringstream title;
  title << scene.id << ": mode " << r.chosen << " of " << r.modes << ", K = " << r.levels << ", solver " << r.solver;
  if (!r.kept_raw.empty() && r.kept_raw[static_cast<size_t>(r.chosen)]) title << " (plan: the raw sample)";
  pic.title = title.str();
  return RenderPlanSvg(pic);
}

std::string FileName(size_t index, const std::string& id) {
  std::string s;
  for (char c : id) s += (std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_') ? c : '_';
  char prefix[16];
  std::snprintf(prefix, sizeof(prefix), "%04zu-", index);
  return prefix + s + ".svg";
}

int RunPlan(const PlanArgs& a) {
  refine::PlannerOptions o;
  o.levels = a.levels;
  o.modes = a.modes;
  o.flow_steps = a.flow_steps;
  o.intermediate_flow_steps = a.intermediate_steps;
  o.noise_scale = a.noise_scale;
  o.seed = a.seed;
  o.solver = a.solver;
  o.threads = a.threads;
  o.refine_agents = !a.no_refine_agents;
  o.refine.time_budget_s = a.time_budget;
  for (const std::string& w : a.weights) refine::SetWeight(&o.refine.weights, w);
  refine::ResolveSelection(a.aggregation, a.selector, a.model, &o.selection);
  o.selection.keep_raw = refine::ParseKeepRaw(a.keep_raw);
  if (a.worlds != "predicted" && a.worlds != "constant_velocity" && a.worlds != "predicted+constant_velocity")
    throw Error("--worlds: expected predicted, predicted+constant_velocity or constant_velocity, got '" + a.worlds +
                "'");
  o.selection.predicted_worlds = a.worlds != "constant_velocity";
  o.selection.constant_velocity_world = a.worlds == "predicted+constant_velocity";
  o.ego_clearance = a.ego_clearance;
  o.agent_refine_radius = a.agent_radius;  // PlannerOptions::Validate refuses a negative or NaN radius
  o.Validate();  // options first: a typo is reported before the model is loaded
  const Shard shard = a.shard.empty() ? Shard{} : ParseShard(a.shard);
  model::SetThreads(1);  // one torch intra-op thread; --threads is for the refinement
  const refine::Planner planner(a.model, o);

  std::vector<eval::PlanRecord> records;
  std::string details;
  std::vector<std::pair<std::string, std::string>> pictures;  // file name, svg
  std::vector<IndexEntry> entries;
  std::vector<double> totals;
  int count = 0;
  long long deadline_hits = 0;  // refinements cut short by --time-budget (RefineResult::deadline_hits)
  std::size_t position = 0;
  ForEachScene(a.scenes, [&](Scene&& scene) {
    if (a.max_scenes >= 0 && count >= a.max_scenes) return false;
    if (!shard.Takes(position++)) return true;
    ++count;
    const refine::PlannerResult r = planner.Plan(scene);
    totals.push_back(r.timing.total.wall_ms);
    for (const refine::ModeResult& m : r.refined) {
      deadline_hits += m.ego.deadline_hits;
      for (const refine::RefineResult& ag : m.agents) deadline_hits += ag.deadline_hits;
    }
    eval::PlanRecord rec;
    rec.scene_id = scene.id;
    rec.planner = "rewam-K" + std::to_string(r.levels) + "-M" + std::to_string(r.modes) + "-" + r.solver;
    rec.plan.poses = r.plan;
    for (size_t m = 0; m < r.candidates.size(); ++m)
      if (static_cast<int>(m) != r.chosen) rec.plan.modes.push_back({r.candidates[m], r.scores[m].score});
    records.push_back(std::move(rec));
    if (!a.details.empty()) details += DetailsJson(r, o).dump() + "\n";
    if (!a.pictures.empty()) {
      const std::string name = FileName(pictures.size(), scene.id);
      pictures.emplace_back(name, PictureSvg(scene, r));
      IndexEntry e;
      e.title = scene.id;
      e.picture = name;
      const auto& best = r.scores[static_cast<size_t>(r.chosen)];
      e.facts = {{"chosen", r.reason},
                 {"selection score", std::to_string(best.score)},
                 {"expected PDMS over worlds", std::to_string(best.expected_pdms)},
                 {"time (ms, wall)", std::to_string(r.timing.total.wall_ms)}};
      if (!r.refined.empty()) {
        const auto& eg = r.refined[static_cast<size_t>(r.chosen)].ego;
        e.facts.push_back({"refinement", std::string(refine::ToString(eg.source)) +
                                             (eg.feasible ? ", feasible" : ", not feasible") +
                                             (eg.reason.empty() ? "" : ": " + eg.reason)});
        e.facts.push_back({"verification after", eg.after.Summary()});
        e.facts.push_back({"plan", r.kept_raw[static_cast<size_t>(r.chosen)]
                                       ? "the raw sample (usable and scored higher than its refinement)"
                                   : r.guarded[static_cast<size_t>(r.chosen)] ? "the raw sample (metric guard)"
                                                                              : "the refinement"});
      }
      entries.push_back(std::move(e));
    }
    return true;
  });
  if (records.empty())
    throw Error(a.scenes + ": no scenes to plan" + (a.shard.empty() ? "" : " in shard " + a.shard));

  // Everything is planned: now write (each file atomically).
  eval::WritePlans(a.output, records);
  if (!a.details.empty()) WriteFileAtomically(a.details, details);
  if (!a.pictures.empty()) {
    std::filesystem::create_directories(a.pictures);
    for (const auto& [name, svg] : pictures) WriteFileAtomically(a.pictures + "/" + name, svg);
    WriteFileAtomically(a.pictures + "/index.html",
                        HtmlIndex("rewam plan: " + std::filesystem::path(a.scenes).filename().string(), entries,
                                  "<p>Bird's-eye view: sampled ego modes (thin blue), the chosen raw sample "
                                  "(dotted), the refined plan (bold), the human trajectory (dashed), agents' "
                                  "predictions of the chosen mode (orange). Right: longitudinal speed, acceleration "
                                  "and jerk against the comfort limits.</p>"));
  }
  std::sort(totals.begin(), totals.end());
  std::cout << "plan (K " << (o.levels < 0 ? planner.GetModel().Config().levels : o.levels) << ", solver "
            << a.solver << "): " << records.size() << " scenes, median " << totals[totals.size() / 2]
            << " ms per scene (wall); refinement deadline hits " << deadline_hits
            << (deadline_hits == 0 ? " (the plans do not depend on the machine's load)" : " (see --details)") << "\n";
  return 0;
}

}  // namespace

void AddPlanCommands(CLI::App& app, Action& run) {
  auto args = std::make_shared<PlanArgs>();
  CLI::App* cmd = app.add_subcommand("plan", "ReWAM plan-and-refine: sample, refine and select an ego plan per scene");
  cmd->add_option("scenes", args->scenes, "Scene dataset (JSON Lines)")->required()->check(CLI::ExistingFile);
  cmd->add_option("--model", args->model, "Model file (rewam train)")->required();
  cmd->add_option("--levels", args->levels, "Reasoning levels K (0..5; default: the model's)");
  cmd->add_option("--modes", args->modes, "Joint modes M (default: the model's)");
  cmd->add_option("--flow-steps", args->flow_steps, "Flow-matching steps at the last level (default: the model's)");
  cmd->add_option("--intermediate-steps", args->intermediate_steps,
                  "Flow-matching steps at levels < K (default: the model's)");
  cmd->add_option("--noise-scale", args->noise_scale,
                  "Scale of the sampler's initial noise, in (0, 1] (below 1: fewer, more typical samples)");
  cmd->add_option("--solver", args->solver,
                  std::string("Refiner backend (ipopt, ceres, nlopt-slsqp, nlopt-auglag, smooth) or none; default ") +
                      refine::kDefaultPlanSolver);
  cmd->add_option("--threads", args->threads, "Refinement worker threads");
  cmd->add_option("--seed", args->seed, "Sampling seed");
  cmd->add_flag("--no-refine-agents", args->no_refine_agents, "Keep the agents' samples unrefined");
  cmd->add_option("--time-budget", args->time_budget, "Refinement seconds per trajectory");
  cmd->add_option("--weight", args->weights, "Refinement cost weight NAME=VALUE (refiner.h RefineWeights; repeatable)");
  cmd->add_option("--aggregation", args->aggregation,
                  "Selection over the predicted worlds: auto (default: learned when the model has a companion "
                  "selector MODEL.selector.json, else worst), learned (a fitted ranker of the candidates' features), "
                  "worst (NC and TTC worst-case), worst_nc (NC worst-case, TTC mean) or expected");
  cmd->add_option("--selector", args->selector,
                  "Selector file of the learned aggregation (scripts/fit_selector.py; default: the model's "
                  "companion file)");
  cmd->add_option("--agent-radius", args->agent_radius,
                  "Refine only the agents whose sample comes within this many metres of some ego sample (boxes, "
                  "the TTC look-ahead included); the others stay as sampled. 'inf': every agent")
      ->capture_default_str();
  cmd->add_flag("--ego-clearance", args->ego_clearance,
               "Also keep the refined ego clear of its mode's refined agents (default: limits and drivable area only)");
  cmd->add_option("--worlds", args->worlds,
                  "Agents the ego is refined against and scored in: predicted (the model's samples), "
                  "predicted+constant_velocity (also scored in a constant-velocity world) or constant_velocity "
                  "(the ego-only ablation)");
  cmd->add_option("--keep-raw", args->keep_raw,
                  "When a raw sample that scores higher replaces its refinement: never, feasible (the refiner's "
                  "verification) or metric (comfortable, drivable, no at-fault collision as the score sees it)");
  cmd->add_option("-o,--output", args->output, "Plans file (docs/plans-format.md)")->required();
  cmd->add_option("--details", args->details, "Details file (docs/planning.md)");
  cmd->add_option("--pictures", args->pictures, "Folder for SVG pictures and index.html");
  cmd->add_option("--max-scenes", args->max_scenes, "Plan only the first N scenes (of the shard)");
  AddShardOption(cmd, &args->shard);
  cmd->callback([args, &run] { run = [args] { return RunPlan(*args); }; });
}

}  // namespace rewam::cli
