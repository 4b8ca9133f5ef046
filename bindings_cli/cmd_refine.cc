// rewam refine: refine every plan (the scored trajectory and its modes) of a plans file with the
// solver-backed refiner (refine/refiner.h) and write the refined plans in the same format.
//
//   rewam refine SCENES.jsonl --plans PLANS.jsonl --solver ipopt -o refined.jsonl [--report report.csv]
//        [--threads N] [--time-budget S] [--margin M] [--steps K --step DT] [--formulation auto|shooting|collocation]
// Every trajectory of a scene is refined against the scene's logged agents (plans carry no agent
// predictions), with the scene's drivable area; a refined plan with a lower NC or DAC than its input (scored
// by the PDMS evaluator) is replaced by the input (flagged). The report has one row per trajectory: what was
// returned (refined / enforced / stopping / input), whether it is feasible, the checks that failed before and
// after, displacement, iterations, deadline hits (RefineResult::deadline_hits: > 0 when the time budget cut the
// refinement short, the only way its result can depend on the machine's load), time and the reason for a fallback.
#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <set>
#include <sstream>

#include "commands.h"
#include "rewam/core/error.h"
#include "rewam/core/eval/pdms.h"
#include "rewam/core/eval/plans_io.h"
#include "rewam/core/scene_io.h"
#include "rewam/refine/refiner.h"

namespace rewam::cli {
namespace {

struct RefineArgs {
  std::string scenes, plans, solver = "ipopt", output, report, formulation = "auto";
  int threads = 1;
  double time_budget = 1.0;
  double margin = 0.9;
  int steps = refine::kSteps;
  double step = refine::kDt;
  std::vector<std::string> weights;
  std::string shard;
};

std::string Csv(std::string s) {
  for (char& c : s) {
    if (c == ',' || c == '\n' || c == '"') c = ' ';
  }
  return s;
}

int RunRefine(const RefineArgs& a) {
  refine::SetOptions options;
  options.refine.backend = refine::ParseBackend(a.solver);
  options.refine.formulation = refine::ParseFormulation(a.formulation);
  options.refine.time_budget_s = a.time_budget;
  options.refine.margin = a.margin;
  options.refine.steps = a.steps;
  options.refine.step = a.step;
  for (const std::string& w : a.weights) refine::SetWeight(&options.refine.weights, w);
  options.threads = a.threads;
  options.refine_agents = false;
  options.refine.Validate();
  // Plans are NAVSIM's 8 poses at 0.5 s: the grid must cover their 4 s (and then every plan keeps its 8 poses).
  if (options.refine.Horizon() < kNavsimPoses * kNavsimInterval - 1e-9) {
    throw Error("refine: --steps x --step must cover the plans' 4 s (got " + std::to_string(a.steps) + " x " +
                std::to_string(a.step) + " s)");
  }
  const Shard shard = a.shard.empty() ? Shard{} : ParseShard(a.shard);
  std::map<std::string, eval::PlanRecord> plans;
  for (auto& r : eval::ReadPlans(a.plans)) {
    const std::string id = r.scene_id;
    plans.emplace(id, std::move(r));
  }
  std::vector<eval::PlanRecord> out;
  std::ostringstream report;
  report
      << "scene_id,mode,source,feasible,fallback,before,after,mean_displacement,max_displacement,iterations,"
         "deadline_hits,seconds,reason\n";
  int trajectories = 0, feasible = 0, fallbacks = 0, before_ok = 0, deadline_hits = 0, cut = 0;
  const auto start = std::chrono::steady_clock::now();
  std::set<std::string> matched;
  std::size_t position = 0;
  if (options.threads < 1) throw Error("refine: --threads must be >= 1 (got " + std::to_string(a.threads) + ")");
  refine::Refiner refiner(options.threads);  // its solvers serve every scene's set
  ForEachScene(a.scenes, [&](Scene&& scene) {
    const auto it = plans.find(scene.id);
    const bool mine = shard.Takes(position++);
    if (it == plans.end()) return true;
    matched.insert(scene.id);  // another shard's scene is in the dataset too
    if (!mine) return true;
    const eval::Plan& plan = it->second.plan;
    const refine::SceneContext context = refine::SceneContext::FromScene(scene, 0.0, 0.25, options.refine.Horizon());
    std::vector<refine::ModeInput> modes;
    const auto add = [&](const std::vector<Pose2>& poses) {
      refine::ModeInput m;
      m.ego = Trajectory::FromPoses(poses, kNavsimInterval, kNavsimInterval);
      modes.push_back(std::move(m));
    };
    add(plan.poses);
    for (const auto& m : plan.modes) add(m.poses);
    refine::SetResult result = refiner.RefineSet(modes, refine::EgoInitialState(scene), scene.ego.vehicle,
                                                 refine::SceneObstacles(scene), &context, options);
    eval::PlanRecord record = it->second;
    record.planner = (record.planner.empty() ? std::string("plans") : record.planner) + "+refine-" + a.solver;
    const eval::SceneEvaluator evaluator(scene);
    for (size_t m = 0; m < result.modes.size(); ++m) {
      refine::RefineResult& r = result.modes[m].ego;
      // The NC/DAC rule on the metric itself (refiner.h GuardWithMetric).
      (void)refine::GuardWithMetric(evaluator, m == 0 ? plan.poses : plan.modes[m - 1].poses, &r);
      if (m == 0) {
        record.plan.poses = r.resampled;
      } else {
        record.plan.modes[m - 1].poses = r.resampled;
      }
      ++trajectories;
      feasible += r.feasible ? 1 : 0;
      fallbacks += r.fallback ? 1 : 0;
      before_ok += r.before.Feasible() ? 1 : 0;
      deadline_hits += r.deadline_hits;
      cut += r.deadline_hits > 0 ? 1 : 0;
      report << Csv(scene.id) << ',' << m << ',' << refine::ToString(r.source) << ',' << r.feasible << ','
             << r.fallback << ',' << Csv(r.before.Summary()) << ',' << Csv(r.after.Summary()) << ','
             << r.mean_displacement << ',' << r.max_displacement << ',' << r.iterations << ',' << r.deadline_hits
             << ',' << r.seconds
             << ',' << Csv(r.reason) << '\n';
    }
    out.push_back(std::move(record));
    return true;
  });
  eval::WritePlans(a.output, out);
  if (!a.report.empty()) {
    std::ofstream f(a.report);
    if (!f) throw Error("refine: cannot write --report " + a.report);
    f << report.str();
  }
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::cout << "refine (" << a.solver << "): " << out.size() << " scenes, " << trajectories
            << " trajectories in " << secs << " s; feasible before " << before_ok << ", after " << feasible
            << "; fallbacks " << fallbacks << "; deadline hits " << deadline_hits << " (" << cut
            << " trajectories cut short by --time-budget, the others are independent of the machine's load)\n";
  // A plan whose scene is not in the dataset cannot be refined (no map, agents or initial state). It is not
  // dropped in silence: the refined plans are written, and the run fails naming the others.
  if (matched.size() < plans.size()) {
    throw Error("refine: " + std::to_string(plans.size() - matched.size()) + " of " +
                std::to_string(plans.size()) + " plans in " + a.plans + " name scenes that are not in " + a.scenes +
                " (" + UnseenSceneIds(plans, matched) + "); they were not refined and are not in " + a.output +
                ", which holds the " + std::to_string(out.size()) + " refined");
  }
  return 0;
}

}  // namespace

void AddRefineCommands(CLI::App& app, Action& run) {
  auto args = std::make_shared<RefineArgs>();
  CLI::App* cmd =
      app.add_subcommand("refine", "Refine a plans file's trajectories with the solver-backed refiner");
  cmd->add_option("scenes", args->scenes, "Scene dataset (JSON Lines)")->required()->check(CLI::ExistingFile);
  cmd->add_option("--plans", args->plans, "Plans file (docs/plans-format.md)")
      ->required()
      ->check(CLI::ExistingFile);
  cmd->add_option("--solver", args->solver, "ipopt, ceres, nlopt-slsqp, nlopt-auglag or smooth");
  cmd->add_option("-o,--output", args->output, "Refined plans file")->required();
  cmd->add_option("--report", args->report, "Per-trajectory CSV report");
  cmd->add_option("--threads", args->threads, "Worker threads");
  cmd->add_option("--time-budget", args->time_budget, "Seconds per trajectory");
  cmd->add_option("--margin", args->margin, "Fraction of each comfort bound used as the hard limit");
  cmd->add_option("--steps", args->steps,
                  "Refinement grid: number of steps (default 40; with --step, the horizon; NAVSIM's metric checks only "
                  "on 40 x 0.1 s)");
  cmd->add_option("--step", args->step, "Refinement grid: step in seconds (default 0.1)");
  cmd->add_option("--formulation", args->formulation,
                  "auto (shooting for ceres, collocation otherwise), shooting or collocation (refiner.h; smooth "
                  "ignores it)");
  cmd->add_option("--weight", args->weights, "Cost weight NAME=VALUE (refiner.h RefineWeights; repeatable)");
  AddShardOption(cmd, &args->shard);
  cmd->callback([args, &run] { run = [args] { return RunRefine(*args); }; });
}

}  // namespace rewam::cli
