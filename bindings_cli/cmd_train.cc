// rewam train: staged training of the ReWAM model; rewam model-eval: per-level evaluation of a trained model.
//
// Data-parallel training: `rewam train` is one rank of a group when its world size (WORLD_SIZE or --world-size)
// is above 1, with the torchrun conventions (MASTER_ADDR, MASTER_PORT, WORLD_SIZE, RANK, LOCAL_RANK; flags
// override the environment). --nproc N starts N local ranks of itself on a free loopback port and waits for them:
// when one fails, the others get a grace period to report their own error, then SIGTERM (and SIGKILL after another
// grace period); the exit code is non-zero when any rank failed.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>
#include <string>
#include <thread>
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
  int nproc = 0;
  std::optional<std::string> master_addr;
  std::optional<int> master_port, world_size, rank, local_rank;
  double dist_timeout = model::DistributedOptions{}.timeout_seconds;
};

// An integer from the environment variable `name` when it is set; a clear error when it is not an integer.
std::optional<int> EnvInt(const char* name) {
  const char* v = std::getenv(name);
  if (!v || !*v) return std::nullopt;
  char* end = nullptr;
  errno = 0;
  const long x = std::strtol(v, &end, 10);
  if (*end != '\0' || errno != 0 || x < INT32_MIN || x > INT32_MAX)
    throw Error("environment variable " + std::string(name) + "='" + v + "' is not an integer");
  return static_cast<int>(x);
}

// Flags first, then the environment, then the defaults.
model::DistributedOptions DistributedFrom(const TrainArgs& a) {
  model::DistributedOptions d;
  const char* addr = std::getenv("MASTER_ADDR");
  d.master_addr = a.master_addr ? *a.master_addr : addr && *addr ? addr : d.master_addr;
  d.master_port = a.master_port ? *a.master_port : EnvInt("MASTER_PORT").value_or(d.master_port);
  d.world_size = a.world_size ? *a.world_size : EnvInt("WORLD_SIZE").value_or(d.world_size);
  d.rank = a.rank ? *a.rank : EnvInt("RANK").value_or(d.rank);
  d.local_rank = a.local_rank ? *a.local_rank : EnvInt("LOCAL_RANK").value_or(d.local_rank);
  d.timeout_seconds = a.dist_timeout;
  d.Validate();
  return d;
}

// A TCP port on 127.0.0.1 that was free a moment ago (the kernel's choice for port 0).
int FreeLoopbackPort() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) throw Error("--nproc: cannot open a socket: " + std::string(std::strerror(errno)));
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  socklen_t len = sizeof addr;
  const bool ok = bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0 &&
                  getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) == 0;
  close(fd);
  if (!ok) throw Error("--nproc: cannot find a free loopback port: " + std::string(std::strerror(errno)));
  return ntohs(addr.sin_port);
}

std::string DescribeStatus(int status) {
  if (WIFEXITED(status)) return "exited with code " + std::to_string(WEXITSTATUS(status));
  if (WIFSIGNALED(status)) return "was killed by signal " + std::to_string(WTERMSIG(status));
  return "stopped";
}

// Starts a.nproc ranks of this program (same arguments, --nproc replaced by the rank's environment) and waits.
int LaunchLocalRanks(const TrainArgs& a) {
  const int port = FreeLoopbackPort();
  std::vector<std::string> args = {"rewam", "train", "--config", a.config, "-o", a.output,
                                   "--dist-timeout", std::to_string(a.dist_timeout)};
  for (const auto& t : a.train) args.insert(args.end(), {"--train", t});
  for (const auto& v : a.val) args.insert(args.end(), {"--val", v});
  if (a.resume) args.push_back("--resume");
  if (a.threads > 0) args.insert(args.end(), {"--threads", std::to_string(a.threads)});
  std::vector<char*> argv;
  for (auto& s : args) argv.push_back(s.data());
  argv.push_back(nullptr);
  std::vector<pid_t> pids;
  for (int r = 0; r < a.nproc; ++r) {
    // The environment is built before fork: the child only calls execve.
    std::vector<std::string> env;
    for (char** e = environ; *e; ++e) {
      const std::string kv = *e;
      const std::string key = kv.substr(0, kv.find('='));
      if (key != "MASTER_ADDR" && key != "MASTER_PORT" && key != "WORLD_SIZE" && key != "RANK" &&
          key != "LOCAL_RANK")
        env.push_back(kv);
    }
    env.insert(env.end(), {"MASTER_ADDR=127.0.0.1", "MASTER_PORT=" + std::to_string(port),
                           "WORLD_SIZE=" + std::to_string(a.nproc), "RANK=" + std::to_string(r),
                           "LOCAL_RANK=" + std::to_string(r)});
    std::vector<char*> envp;
    for (auto& s : env) envp.push_back(s.data());
    envp.push_back(nullptr);
    const pid_t pid = fork();
    if (pid < 0) {
      for (const pid_t p : pids) kill(p, SIGTERM);
      throw Error("--nproc: cannot start rank " + std::to_string(r) + ": " + std::strerror(errno));
    }
    if (pid == 0) {
      execve("/proc/self/exe", argv.data(), envp.data());
      _exit(127);
    }
    pids.push_back(pid);
  }
  std::cerr << "train: started " << a.nproc << " local ranks on 127.0.0.1:" << port << "\n";
  std::vector<int> status(pids.size(), -1);
  std::vector<bool> done(pids.size(), false);
  std::optional<std::chrono::steady_clock::time_point> failed_at;
  std::string first_failure;
  const auto grace = std::chrono::seconds(10);
  size_t running = pids.size();
  int signals_sent = 0;  // SIGTERM after the grace period, SIGKILL after another
  while (running > 0) {
    int st = 0;
    const pid_t p = waitpid(-1, &st, failed_at ? WNOHANG : 0);
    if (p > 0) {
      for (size_t r = 0; r < pids.size(); ++r)
        if (pids[r] == p && !done[r]) {
          done[r] = true;
          status[r] = st;
          --running;
          const bool ok = WIFEXITED(st) && WEXITSTATUS(st) == 0;
          if (!ok && !failed_at) {
            failed_at = std::chrono::steady_clock::now();
            first_failure = "rank " + std::to_string(r) + " " + DescribeStatus(st);
          }
        }
      continue;
    }
    if (p < 0 && errno != EINTR) break;
    if (failed_at && signals_sent < 2 && std::chrono::steady_clock::now() - *failed_at > (signals_sent + 1) * grace) {
      for (size_t r = 0; r < pids.size(); ++r)
        if (!done[r]) kill(pids[r], signals_sent == 0 ? SIGTERM : SIGKILL);
      ++signals_sent;
    }
    if (p == 0) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  if (!failed_at) return 0;
  std::string all;
  for (size_t r = 0; r < pids.size(); ++r)
    all += (r ? ", " : "") + std::string("rank ") + std::to_string(r) + " " + DescribeStatus(status[r]);
  throw Error("train --nproc " + std::to_string(a.nproc) + ": " + first_failure + " (" + all + ")");
}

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
  if (a.nproc > 1) {
    if (a.world_size || a.rank || a.master_addr || a.master_port || a.local_rank)
      throw Error("--nproc starts its own ranks: it cannot be combined with --world-size, --rank, --local-rank, "
                  "--master-addr or --master-port");
    return LaunchLocalRanks(a);
  }
  const model::DistributedOptions dist = a.nproc == 1 ? model::DistributedOptions{} : DistributedFrom(a);
  // Gloo writes to its peers' sockets without MSG_NOSIGNAL: a peer that died would end this rank by SIGPIPE
  // (exit 141, no message). Ignored, the write fails with EPIPE and the all-reduce raises the error reported below.
  if (dist.world_size > 1) std::signal(SIGPIPE, SIG_IGN);
  const bool lead = dist.rank == 0;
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
  if (lead)
    std::cerr << "train: " << train_scenes.size() << " training scenes, " << val_scenes.size()
              << " validation scenes, " << config.threads << " threads"
              << (dist.world_size > 1 ? ", rank 0 of " + std::to_string(dist.world_size) : std::string()) << "\n";

  std::unique_ptr<model::Trainer> trainer;
  if (a.resume && std::filesystem::exists(a.output)) {
    trainer = std::make_unique<model::Trainer>(model::Trainer::Resume(a.output, std::move(features), dist));
    if (lead)
      std::cerr << "train: resumed '" << a.output << "' at stage " << trainer->stage() << " step "
                << trainer->step() << "\n";
  } else {
    trainer = std::make_unique<model::Trainer>(config, std::move(features), dist);
    if (!a.init.empty()) {
      const std::vector<std::string> kept = trainer->InitialiseFrom(model::Model::Load(a.init));
      if (lead) {
        std::cerr << "train: initialised from '" << a.init << "'";
        if (!kept.empty()) {
          std::cerr << "; not in it, left at their initial values:";
          for (const std::string& k : kept) std::cerr << " " << k;
        }
        std::cerr << "\n";
      }
    }
  }
  if (lead) std::cerr << "train: " << trainer->model().ParameterCount() << " parameters\n";

  auto progress = [last_stage = std::string()](const model::TrainProgress& p) mutable {
    if (p.stage != last_stage)
      std::cerr << "train: stage " << p.stage << " trains " << p.trained_parameters << " parameters\n";
    last_stage = p.stage;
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
  if (lead) std::cerr << "train: wrote '" << a.output << "'\n";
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
  train->add_option("--nproc", targs->nproc, "start this many local data-parallel ranks (127.0.0.1, a free port)")
      ->check(CLI::Range(1, 256));
  train->add_option("--master-addr", targs->master_addr, "address of rank 0's rendezvous store (env MASTER_ADDR)");
  train->add_option("--master-port", targs->master_port, "port of rank 0's rendezvous store (env MASTER_PORT)");
  train->add_option("--world-size", targs->world_size, "number of ranks (env WORLD_SIZE; 1 = one process)");
  train->add_option("--rank", targs->rank, "this process's rank, 0..world size - 1 (env RANK)");
  train->add_option("--local-rank", targs->local_rank, "this process's rank on its host (env LOCAL_RANK)");
  train->add_option("--dist-timeout", targs->dist_timeout,
                    "seconds a rank waits for its peers (rendezvous, every all-reduce, rank 0's validation) "
                    "before it stops with an error");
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
