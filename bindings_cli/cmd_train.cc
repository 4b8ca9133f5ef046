// rewam train: staged training of the ReWAM model; rewam model-eval: per-level evaluation of a trained model.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "commands.h"
#include "rewam/core/error.h"
#include "rewam/core/model.h"
#include "rewam/core/scene_io.h"

namespace rewam::cli {
namespace {

std::string Duration(double seconds) {
  char buf[64];
  const int s = static_cast<int>(std::lround(seconds));
  if (s >= 3600)
    std::snprintf(buf, sizeof buf, "%dh%02dm", s / 3600, (s / 60) % 60);
  else if (s >= 60)
    std::snprintf(buf, sizeof buf, "%dm%02ds", s / 60, s % 60);
  else
    std::snprintf(buf, sizeof buf, "%ds", s);
  return buf;
}

std::vector<Scene> ReadAll(const std::vector<std::string>& paths, size_t limit = 0) {
  std::vector<Scene> out;
  for (const std::string& p : paths) {
    ForEachScene(p, [&out, limit](Scene&& s) {
      out.push_back(std::move(s));
      return limit == 0 || out.size() < limit;
    });
    if (limit && out.size() >= limit) break;
  }
  return out;
}

struct TrainArgs {
  std::string config;
  std::vector<std::string> train, val;
  std::string output, init;
  bool resume = false;
  int threads = 0;
};

struct EvalArgs {
  std::string model, group_tag = "interaction";
  std::vector<std::string> scenes;
  int modes = -1, levels = -1, flow_steps = -1, intermediate_steps = -1, threads = 2, limit = 0;
  std::uint64_t seed = 0;
  bool no_interaction = false, oracle_strategies = false;
  double truncate_at = 0.0;
  std::string solver;
};

int RunTrain(const TrainArgs& a) {
  model::TrainConfig config = model::ParseTrainConfig(ReadFile(a.config), a.config);
  if (a.threads > 0) config.threads = a.threads;
  model::SetThreads(config.threads);
  const std::vector<Scene> train_scenes = ReadAll(a.train);
  if (train_scenes.empty()) throw Error("--train: no scenes");
  const std::vector<Scene> val_scenes =
      ReadAll(a.val, config.val_scenes > 0 ? static_cast<size_t>(config.val_scenes) : 0);
  std::vector<model::SceneFeatures> features;
  features.reserve(train_scenes.size());
  for (const Scene& s : train_scenes) features.push_back(model::ExtractFeatures(s, config.model));
  std::cerr << "train: " << train_scenes.size() << " training scenes, " << val_scenes.size()
            << " validation scenes, " << config.threads << " threads\n";

  std::unique_ptr<model::Trainer> trainer;
  if (a.resume && std::filesystem::exists(a.output)) {
    trainer = std::make_unique<model::Trainer>(model::Trainer::Resume(a.output, std::move(features)));
    std::cerr << "train: resumed '" << a.output << "' at stage " << trainer->stage() << " step " << trainer->step()
              << "\n";
  } else {
    trainer = std::make_unique<model::Trainer>(config, std::move(features));
    if (!a.init.empty()) {
      const std::vector<std::string> kept = trainer->InitialiseFrom(model::Model::Load(a.init));
      std::cerr << "train: initialised from '" << a.init << "'";
      if (!kept.empty()) {
        std::cerr << "; not in it, left at their initial values:";
        for (const std::string& k : kept) std::cerr << " " << k;
      }
      std::cerr << "\n";
    }
  }
  std::cerr << "train: " << trainer->model().ParameterCount() << " parameters\n";

  auto progress = [](const model::TrainProgress& p) {
    char line[256];
    std::snprintf(line, sizeof line, "[%s] step %d/%d  loss %.5f  lr %.2e  %.1f samples/s  ETA %s\n",
                  p.stage.c_str(), p.step, p.total, p.loss, p.lr, p.samples_per_second,
                  Duration(p.eta_seconds).c_str());
    std::cerr << line << std::flush;
  };
  auto validate = [&](const std::string& stage, const model::Model& m) {
    if (val_scenes.empty() || stage == "world") return;  // action levels are untrained after stage (a)
    model::PlanOptions o;
    o.modes = config.val_modes;
    o.seed = config.seed;
    const model::EvalReport r = model::Evaluate(m, val_scenes, o, config.group_tag);
    std::cerr << "validation after stage " << stage << ":\n" << model::FormatReport(r) << std::flush;
  };
  trainer->Run(progress, validate, a.output);
  std::cerr << "train: wrote '" << a.output << "'\n";
  return 0;
}

int RunEval(const EvalArgs& a) {
  model::SetThreads(a.threads);
  const model::Model m = model::Model::Load(a.model);
  const std::vector<Scene> scenes = ReadAll(a.scenes, a.limit > 0 ? static_cast<size_t>(a.limit) : 0);
  model::PlanOptions o;
  o.modes = a.modes;
  o.levels = a.levels;
  o.flow_steps = a.flow_steps;
  o.intermediate_flow_steps = a.intermediate_steps;
  o.seed = a.seed;
  o.interaction = !a.no_interaction;
  o.oracle_strategies = a.oracle_strategies;
  o.truncate_at = a.truncate_at;
  if (!a.solver.empty()) o.solver = static_cast<int>(model::ParseSolver(a.solver, "--solver"));
  std::cout << model::FormatReport(model::Evaluate(m, scenes, o, a.group_tag));
  return 0;
}

}  // namespace

void AddTrainCommands(CLI::App& app, Action& run) {
  auto targs = std::make_shared<TrainArgs>();
  CLI::App* train = app.add_subcommand("train", "Train the ReWAM model (world encoder, level 1, level K)");
  train->add_option("--config", targs->config, "JSON training config (docs/model-config.md)")
      ->required()
      ->check(CLI::ExistingFile);
  train->add_option("--train", targs->train, "training scenes (JSON Lines), one or more files")
      ->required()
      ->check(CLI::ExistingFile);
  train->add_option("--val", targs->val, "validation scenes (JSON Lines)")->check(CLI::ExistingFile);
  train->add_option("-o,--output", targs->output, "model / checkpoint file (written during and after training)")
      ->required();
  train->add_flag("--resume", targs->resume, "continue from the checkpoint at --output when it exists");
  train->add_option("--init", targs->init,
                    "start from this model's weights (fine-tuning; set the stages to run in the config); "
                    "parameters it lacks keep their initial values; ignored when --resume continues a checkpoint")
      ->check(CLI::ExistingFile);
  train->add_option("--threads", targs->threads, "torch threads (overrides the config)");
  train->callback([targs, &run]() { run = [targs]() { return RunTrain(*targs); }; });

  auto eargs = std::make_shared<EvalArgs>();
  CLI::App* ev = app.add_subcommand("model-eval", "Per-level ADE/FDE/collision of a trained model on scenes");
  ev->add_option("--model", eargs->model, "model file")->required()->check(CLI::ExistingFile);
  ev->add_option("--scenes", eargs->scenes, "scenes (JSON Lines)")->required()->check(CLI::ExistingFile);
  ev->add_option("--modes", eargs->modes, "joint modes M (default: the model's)");
  ev->add_option("--levels", eargs->levels, "deepest level K, 0..5 (default: the model's)");
  ev->add_option("--flow-steps", eargs->flow_steps, "flow steps at the last level");
  ev->add_option("--intermediate-steps", eargs->intermediate_steps, "flow steps at levels < K");
  ev->add_option("--solver", eargs->solver, "euler or heun");
  ev->add_option("--seed", eargs->seed, "sampling seed");
  ev->add_option("--limit", eargs->limit, "evaluate at most this many scenes");
  ev->add_option("--group-tag", eargs->group_tag, "provenance tag that names a scene's group");
  ev->add_option("--threads", eargs->threads, "torch threads");
  ev->add_flag("--no-interaction", eargs->no_interaction, "every level without cross-agent attention");
  ev->add_flag("--oracle-strategies", eargs->oracle_strategies,
               "diagnostic: levels >= 1 respond to the logged futures of the others (where they cover 4 s) instead "
               "of their level k-1 samples");
  ev->add_option("--truncate-at", eargs->truncate_at,
                 "truncated schedule: levels >= 1 start from the previous level re-noised at this flow time (0 = off)");
  ev->callback([eargs, &run]() { run = [eargs]() { return RunEval(*eargs); }; });
}

}  // namespace rewam::cli
