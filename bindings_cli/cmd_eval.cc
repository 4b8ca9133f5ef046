// rewam eval: score a planner or a plans file on a scene dataset with NAVSIM's PDM Score (core/eval/pdms.h).
//
//   rewam eval SCENES.jsonl --planner NAME -o report/ [--extended] [--write-plans plans.jsonl]
//   rewam eval SCENES.jsonl --plans PLANS.jsonl -o report/
//   either with [--lqr-jerk navsim|intended] (the LQR velocity fit's jerk matrix: NAVSIM's executed one, the
//   default, or the intended first difference; simulator.h) and [--agent-rate 10|2] (every logged agent state,
//   the default, or NAVSIM's 2 Hz frames interpolated to 10 Hz; pdms.h LogReplayObservation).
// Writes report/scenes.csv (every sub-score of every scene, its family and interaction group),
// report/summary.csv and report/summary.md (means overall, per interaction group and per family), and prints
// the summary table.
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <set>

#include "commands.h"
#include "rewam/core/error.h"
#include "rewam/core/eval/pdms.h"
#include "rewam/core/eval/planner.h"
#include "rewam/core/eval/plans_io.h"
#include "rewam/core/eval/report.h"
#include "rewam/core/interaction.h"
#include "rewam/core/scene_io.h"

namespace rewam::cli {
namespace {

struct EvalArgs {
  std::string scenes;
  std::string planner;
  std::string plans;
  std::string out_dir;
  std::string write_plans;
  bool extended = false;
  int limit = 0;
  std::string shard;
  std::string lqr_jerk = "navsim";
  std::string agent_rate = "10";
};

// The interaction group of a scene (rewam/core/interaction.h, from the synthetic-scenes branch); empty when
// it cannot be computed (for example a scene without a logged ego future).
std::string InteractionGroupOf(const Scene& scene) {
  try {
    return ToString(ScoreInteraction(scene).group);
  } catch (const Error&) {
    return "";
  }
}

int RunEval(const EvalArgs& a) {
  if (a.planner.empty() == a.plans.empty()) throw Error("eval: give exactly one of --planner and --plans");
  eval::PdmsOptions options;
  options.extended = a.extended;
  try {
    options.tracker.jerk_form = eval::ParseJerkPenaltyForm(a.lqr_jerk);
    options.agent_rate = eval::ParseAgentRate(a.agent_rate);
  } catch (const Error& e) {
    throw Error(std::string("eval: ") + e.what());
  }
  const Shard shard = a.shard.empty() ? Shard{} : ParseShard(a.shard);
  std::unique_ptr<eval::Planner> planner;
  std::map<std::string, eval::Plan> plans;
  if (!a.planner.empty())
    planner = eval::MakePlanner(a.planner, options.tracker);
  else
    for (auto& r : eval::ReadPlans(a.plans)) plans.emplace(r.scene_id, std::move(r.plan));

  std::vector<eval::SceneRow> rows;
  std::vector<eval::PlanRecord> written;
  std::set<std::string> used;  // the plans' scene ids that a scored scene had
  const bool tty = isatty(STDERR_FILENO) != 0;
  const auto start = std::chrono::steady_clock::now();
  std::size_t position = 0;
  ForEachScene(a.scenes, [&](Scene&& scene) {
    if (!shard.Takes(position++)) {
      if (plans.count(scene.id)) used.insert(scene.id);  // another shard scores it
      return true;
    }
    eval::SceneRow row;
    row.scene_id = scene.id;
    row.family = scene.provenance.family;
    row.interaction_group = InteractionGroupOf(scene);
    try {
      eval::Plan plan;
      if (planner) {
        plan = planner->PlanScene(scene);
      } else {
        const auto it = plans.find(scene.id);
        if (it == plans.end()) throw Error("no plan for this scene in " + a.plans);
        plan = it->second;
        used.insert(scene.id);
      }
      if (!a.write_plans.empty()) written.push_back({scene.id, a.planner, plan});
      const eval::SceneEvaluator evaluator(scene, options);
      row.scores = evaluator.Evaluate(plan.poses);
    } catch (const Error& e) {
      row.valid = false;
      row.error = e.what();
    }
    rows.push_back(std::move(row));
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (tty) {
      std::fprintf(stderr, "\reval: %zu scenes, %.1f scenes/s", rows.size(),
                   rows.size() / std::max(secs, 1e-9));
    } else if (rows.size() % 500 == 0) {
      std::fprintf(stderr, "eval: %zu scenes, %.1f scenes/s\n", rows.size(),
                   rows.size() / std::max(secs, 1e-9));
    }
    return a.limit <= 0 || static_cast<int>(rows.size()) < a.limit;
  });
  if (tty) std::fprintf(stderr, "\n");
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  // Nothing scored is an error, not a report of NaN means.
  if (rows.empty())
    throw Error("eval: no scenes scored: " + a.scenes + " holds no scene" + (a.shard.empty() ? "" : " in shard " + a.shard));
  if (std::none_of(rows.begin(), rows.end(), [](const eval::SceneRow& r) { return r.valid; }))
    throw Error("eval: no scenes scored: all " + std::to_string(rows.size()) + " scenes failed, the first: " +
                rows.front().scene_id + ": " + rows.front().error);

  std::filesystem::create_directories(a.out_dir);
  const auto summary = eval::Summarize(rows);
  const std::string name = planner ? planner->Name() : a.plans;
  WriteFileAtomically(a.out_dir + "/scenes.csv", eval::ScenesCsv(rows, a.extended));
  WriteFileAtomically(a.out_dir + "/summary.csv", eval::SummaryCsv(summary, a.extended));
  const std::string table = eval::SummaryTable(summary, a.extended);
  WriteFileAtomically(a.out_dir + "/summary.md", "# rewam eval\n\nscenes: " + a.scenes +
                                                     "\nplanner: " + name + "\nscore: NAVSIM v1.1 PDMS" +
                                                     (a.extended ? " and v2 EPDMS" : "") + "\nlqr jerk: " +
                                                     a.lqr_jerk + "\nagent rate: " + a.agent_rate +
                                                     " Hz\n\n```\n" +
                                                     table + "```\n");
  if (!a.write_plans.empty()) eval::WritePlans(a.write_plans, written);
  std::cout << "planner: " << name << "  (" << rows.size() << " scenes in " << secs << " s)\n" << table;
  // Plans no scored scene had are not silently lost: they are named (a plans file for another dataset, or scenes
  // past --limit). The report stands, so this is a warning, not a failure.
  if (!a.plans.empty() && used.size() < plans.size()) {
    std::fprintf(stderr, "eval: warning: %zu of %zu plans in %s are for scenes that were not scored (not in %s%s): %s\n",
                 plans.size() - used.size(), plans.size(), a.plans.c_str(), a.scenes.c_str(),
                 a.limit > 0 ? ", or past --limit" : "", UnseenSceneIds(plans, used).c_str());
  }
  return 0;
}

}  // namespace

void AddEvalCommands(CLI::App& app, Action& run) {
  auto args = std::make_shared<EvalArgs>();
  CLI::App* cmd = app.add_subcommand("eval", "Score a planner or a plans file with NAVSIM's PDM Score");
  cmd->add_option("scenes", args->scenes, "Scene dataset (JSON Lines)")->required()->check(CLI::ExistingFile);
  std::string known;
  for (const auto& n : eval::BaselinePlannerNames()) known += (known.empty() ? "" : ", ") + n;
  cmd->add_option("--planner", args->planner, "Planner to run: " + known);
  cmd->add_option("--plans", args->plans, "Plans file (docs/plans-format.md)")->check(CLI::ExistingFile);
  cmd->add_option("-o,--output", args->out_dir, "Report directory")->required();
  cmd->add_flag("--extended", args->extended, "Also compute NAVSIM v2's EPDMS");
  cmd->add_option("--write-plans", args->write_plans, "Also write the planner's plans to this file");
  cmd->add_option("--limit", args->limit, "Score at most this many scenes (0: all)");
  AddShardOption(cmd, &args->shard);
  cmd->add_option("--lqr-jerk", args->lqr_jerk,
                  "Jerk matrix of the LQR velocity fit: navsim (the one NAVSIM executes, default) or intended "
                  "(the first difference it documents)");
  cmd->add_option("--agent-rate", args->agent_rate,
                  "Agent states of the metric observation, in Hz: 10 (every logged state, default) or 2 "
                  "(NAVSIM's 2 Hz frames, interpolated to 10 Hz)");
  cmd->callback([args, &run] { run = [args] { return RunEval(*args); }; });
}

}  // namespace rewam::cli
