// End-to-end tests of data-parallel `rewam train` (ranks as processes on loopback): --nproc 2 trains the same
// model as one process (to float rounding, see tests/core/model/distributed_test.cc for what is equal); a rank
// killed mid-run stops the other with a clear error, a non-zero exit code and an intact checkpoint, from which
// two ranks resume; a rank that never joins and bad torchrun variables are clear errors.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <regex>
#include <string>
#include <thread>
#include <vector>

#include "rewam/core/model.h"
#include "rewam/core/scene_io.h"
#include "../free_port.h"
#include "run_rewam.h"

namespace {

namespace fs = std::filesystem;
using rewam::testing::Rewam;
using rewam::testing::RunResult;

std::string Read(const fs::path& path) {
  std::ifstream f(path);
  return {std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
}

// A `rewam` process in its own process group, stdout and stderr to `log`.
struct Process {
  pid_t pid = -1;
  fs::path log;
  Process(const std::vector<std::string>& args, const fs::path& log_path) : log(log_path) {
    std::vector<std::string> a = {REWAM_CLI};
    a.insert(a.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (auto& s : a) argv.push_back(s.data());
    argv.push_back(nullptr);
    const std::string log_name = log.string();
    pid = fork();
    if (pid == 0) {
      setpgid(0, 0);
      FILE* f = std::freopen(log_name.c_str(), "w", stderr);
      if (!f || dup2(fileno(stderr), STDOUT_FILENO) < 0) _exit(126);
      execv(argv[0], argv.data());
      _exit(127);
    }
  }
  // Exit code, 128 + signal when killed.
  int Wait() {
    int st = 0;
    if (waitpid(pid, &st, 0) != pid) return -1;
    pid = -1;
    return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
  }
  void KillGroup() { kill(-pid, SIGKILL); }
  ~Process() {
    if (pid > 0) {
      KillGroup();
      waitpid(pid, nullptr, 0);
    }
  }
};

// Polls `ready` every 50 ms for at most `seconds`.
bool WaitFor(const std::function<bool()>& ready, double seconds) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  while (std::chrono::steady_clock::now() < end) {
    if (ready()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return ready();
}

class TrainDistCli : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = fs::temp_directory_path() / ("rewam_train_dist_cli_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    const std::string model = R"("model": {"d_model": 16, "heads": 2, "dit_blocks": 1, "world_blocks": 1,
        "ffn_mult": 2, "max_agents": 2, "max_lane_chunks": 6, "lane_points": 4, "levels": 2, "modes": 2,
        "flow_steps": 2})";
    std::ofstream(dir_ / "short.json") << "{" << model << R"(, "train": {"world_steps": 3, "level1_steps": 3,
        "levelk_steps": 3, "k_train": 2, "batch_size": 6, "teacher_forcing": 0.5, "warmup_steps": 0,
        "threads": 1, "log_every": 1, "checkpoint_every": 2}})";
    std::ofstream(dir_ / "zero.json") << "{" << model << R"(, "train": {"world_steps": 0, "level1_steps": 0,
        "levelk_steps": 0, "batch_size": 6, "threads": 1}})";
    // Far more steps than any test waits for: stopped by a kill.
    std::ofstream(dir_ / "long.json") << "{" << model << R"(, "train": {"world_steps": 10000000, "batch_size": 6,
        "threads": 1, "log_every": 1, "checkpoint_every": 3}})";
    ASSERT_EQ(Rewam("generate --family all --count 8 --seed 5 -o " + Path("scenes.jsonl")).code, 0);
  }
  static void TearDownTestSuite() { fs::remove_all(dir_); }
  static std::string Path(const std::string& name) { return (dir_ / name).string(); }
  static std::vector<std::string> Train(const std::string& config, const std::string& out) {
    return {"train", "--config", Path(config), "--train", Path("scenes.jsonl"), "-o", Path(out)};
  }
  static std::vector<rewam::model::SceneFeatures> Features(const rewam::model::ModelConfig& c) {
    std::vector<rewam::model::SceneFeatures> f;
    rewam::ForEachScene(Path("scenes.jsonl"), [&](rewam::Scene&& s) {
      f.push_back(rewam::model::ExtractFeatures(s, c));
      return true;
    });
    return f;
  }
  static fs::path dir_;
};
fs::path TrainDistCli::dir_;

TEST_F(TrainDistCli, TwoLocalRanksTrainTheModelOfOneProcess) {
  const RunResult one = Rewam("train --config " + Path("short.json") + " --train " + Path("scenes.jsonl") +
                              " -o " + Path("one.pt"));
  ASSERT_EQ(one.code, 0) << one.output;
  const RunResult two = Rewam("train --nproc 2 --config " + Path("short.json") + " --train " +
                              Path("scenes.jsonl") + " -o " + Path("two.pt"));
  ASSERT_EQ(two.code, 0) << two.output;
  EXPECT_NE(two.output.find("started 2 local ranks on 127.0.0.1:"), std::string::npos) << two.output;
  EXPECT_NE(two.output.find("rank 0 of 2"), std::string::npos) << two.output;
  // Rank 0 alone logs: one line per step of each stage.
  EXPECT_EQ(std::count(two.output.begin(), two.output.end(), '['), 9) << two.output;
  const RunResult zero = Rewam("train --config " + Path("zero.json") + " --train " + Path("scenes.jsonl") +
                               " -o " + Path("zero.pt"));
  ASSERT_EQ(zero.code, 0) << zero.output;
  // As in distributed_test.cc: equal to float rounding, except where Adam amplifies the rounding noise of exactly
  // zero gradients (by up to about lr per step), so the measure is the L2 difference against the L2 movement.
  const auto a = rewam::model::Model::Load(Path("one.pt")).FlatParameters();
  const auto b = rewam::model::Model::Load(Path("two.pt")).FlatParameters();
  const auto z = rewam::model::Model::Load(Path("zero.pt")).FlatParameters();
  ASSERT_EQ(a.size(), b.size());
  ASSERT_EQ(a.size(), z.size());
  double worst = 0, diff2 = 0, moved2 = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    worst = std::max(worst, static_cast<double>(std::abs(a[i] - b[i])));
    diff2 += (a[i] - b[i]) * static_cast<double>(a[i] - b[i]);
    moved2 += (a[i] - z[i]) * static_cast<double>(a[i] - z[i]);
  }
  std::printf("one process vs two ranks: L2 parameter difference %.3g (largest %.3g), L2 movement %.3g\n",
              std::sqrt(diff2), worst, std::sqrt(moved2));
  EXPECT_GT(std::sqrt(moved2), 1e-2);
  EXPECT_LT(std::sqrt(diff2), 2e-3 * std::sqrt(moved2));
}

TEST_F(TrainDistCli, AKilledRankStopsTheOtherAndTwoRanksResumeFromTheIntactCheckpoint) {
  const std::string ckpt = Path("killed.pt");
  const int port = rewam::testing::FreeLoopbackPort();
  ASSERT_GT(port, 0);
  auto rank = [&](int r) {
    auto args = Train("long.json", "killed.pt");
    args.insert(args.end(), {"--world-size", "2", "--rank", std::to_string(r), "--master-port", std::to_string(port),
                             "--dist-timeout", "60"});
    return args;
  };
  Process r0(rank(0), dir_ / "rank0.log"), r1(rank(1), dir_ / "rank1.log");
  ASSERT_TRUE(WaitFor([&] { return fs::exists(ckpt); }, 300)) << Read(r0.log) << Read(r1.log);
  r1.KillGroup();
  EXPECT_EQ(r1.Wait(), 128 + SIGKILL);
  EXPECT_EQ(r0.Wait(), 1);  // well within the 60 s timeout: the closed connection is seen at once
  const std::string log0 = Read(r0.log);
  EXPECT_NE(log0.find("rewam: error: distributed training: rank 0"), std::string::npos) << log0;
  EXPECT_NE(log0.find("a peer died or did not answer"), std::string::npos) << log0;
  EXPECT_EQ(Read(r1.log).find("[world]"), std::string::npos) << "rank 1 logged";
  // The checkpoint on disk is whole: the model loads (its weights match their checksum), so does the trainer.
  EXPECT_FALSE(fs::exists(ckpt + ".tmp"));
  const auto cfg = rewam::model::ParseTrainConfig(Read(dir_ / "long.json"));
  int step = -1;
  {
    EXPECT_NO_THROW((void)rewam::model::Model::Load(ckpt));
    const rewam::model::Trainer t = rewam::model::Trainer::Resume(ckpt, Features(cfg.model));
    EXPECT_EQ(t.stage(), "world");
    step = t.step();
    EXPECT_GT(step, 0);
    EXPECT_EQ(step % 3, 0);
  }
  // Two ranks resume at that step and go on (then are stopped: the schedule is endless).
  auto args = Train("long.json", "killed.pt");
  args.insert(args.end(), {"--nproc", "2", "--resume"});
  Process resumed(args, dir_ / "resumed.log");
  const std::regex progress(R"(\[world\] step (\d+)/)");
  int last = -1;
  ASSERT_TRUE(WaitFor(
      [&] {
        const std::string log = Read(resumed.log);
        for (auto it = std::sregex_iterator(log.begin(), log.end(), progress); it != std::sregex_iterator(); ++it)
          last = std::stoi((*it)[1]);
        return last >= step + 2;
      },
      300))
      << Read(resumed.log);
  resumed.KillGroup();
  (void)resumed.Wait();
  const std::string log = Read(resumed.log);
  EXPECT_NE(log.find("train: resumed '" + ckpt + "' at stage world step " + std::to_string(step) + "\n"),
            std::string::npos)
      << log;
  EXPECT_NE(log.find("[world] step " + std::to_string(step + 1) + "/"), std::string::npos) << log;
  EXPECT_NO_THROW((void)rewam::model::Model::Load(ckpt));
}

TEST_F(TrainDistCli, ARankThatNeverJoinsFailsAfterTheTimeout) {
  Process r0([&] {
    auto a = Train("short.json", "alone.pt");
    a.insert(a.end(), {"--world-size", "2", "--rank", "0", "--master-port", std::to_string(rewam::testing::FreeLoopbackPort()),
                       "--dist-timeout", "2"});
    return a;
  }(), dir_ / "alone.log");
  EXPECT_EQ(r0.Wait(), 1);
  const std::string log = Read(r0.log);
  EXPECT_NE(log.find("rank 0 of 2"), std::string::npos) << log;
  EXPECT_NE(log.find("the group did not assemble"), std::string::npos) << log;
  EXPECT_FALSE(fs::exists(Path("alone.pt")));
}

TEST_F(TrainDistCli, BadTorchrunVariablesAreClearErrors) {
  auto run = [&](const std::string& env) {
    RunResult r;
    const std::string cmd = "env " + env + " " + std::string(REWAM_CLI) + " train --config " + Path("short.json") +
                            " --train " + Path("scenes.jsonl") + " -o " + Path("bad.pt") + " 2>&1";
    FILE* p = popen(cmd.c_str(), "r");
    char buf[4096];
    size_t n;
    while (p && (n = fread(buf, 1, sizeof buf, p)) > 0) r.output.append(buf, n);
    const int st = p ? pclose(p) : -1;
    r.code = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
    return r;
  };
  RunResult r = run("WORLD_SIZE=two");
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.output.find("environment variable WORLD_SIZE='two' is not an integer"), std::string::npos) << r.output;
  r = run("WORLD_SIZE=2 RANK=2");
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.output.find("rank (RANK, --rank): must be in 0..1"), std::string::npos) << r.output;
  const RunResult both = Rewam("train --nproc 2 --rank 1 --config " + Path("short.json") + " --train " +
                               Path("scenes.jsonl") + " -o " + Path("bad.pt"));
  EXPECT_EQ(both.code, 1);
  EXPECT_NE(both.output.find("--nproc starts its own ranks"), std::string::npos) << both.output;
  EXPECT_FALSE(fs::exists(Path("bad.pt")));
}

}  // namespace
