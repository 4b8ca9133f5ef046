// End-to-end tests of `rewam eval`: planners and plans files on generated synthetic scenes.
#include <gtest/gtest.h>

#include "run_rewam.h"
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

namespace {

namespace fs = std::filesystem;

using rewam::testing::Rewam;
using rewam::testing::RunResult;

std::string Slurp(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

class EvalCli : public ::testing::Test {
 protected:
  void SetUp() override {
    // One directory per test and process: ctest runs the tests in parallel.
    dir_ = fs::temp_directory_path() /
           ("rewam_eval_cli_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()) +
            "_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    scenes_ = (dir_ / "scenes.jsonl").string();
    const auto g = Rewam("generate -n 12 --seed 3 -q -o " + scenes_);
    ASSERT_EQ(g.code, 0) << g.output;
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
  std::string scenes_;
};

TEST_F(EvalCli, PlannerWritesReportsAndPlansThatScoreTheSame) {
  const std::string out1 = (dir_ / "r1").string(), plans = (dir_ / "plans.jsonl").string();
  const auto a = Rewam("eval " + scenes_ + " --planner idm -o " + out1 + " --write-plans " + plans);
  ASSERT_EQ(a.code, 0) << a.output;
  EXPECT_NE(a.output.find("PDMS"), std::string::npos);
  const std::string csv = Slurp(fs::path(out1) / "scenes.csv");
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 13);  // header + 12 scenes
  EXPECT_NE(Slurp(fs::path(out1) / "summary.csv").find("family,"), std::string::npos);
  // The same plans through --plans give the same per-scene scores.
  const std::string out2 = (dir_ / "r2").string();
  const auto b = Rewam("eval " + scenes_ + " --plans " + plans + " -o " + out2);
  ASSERT_EQ(b.code, 0) << b.output;
  EXPECT_EQ(Slurp(fs::path(out2) / "scenes.csv"), csv);
}

TEST_F(EvalCli, RefusesBadArguments) {
  const auto none = Rewam("eval " + scenes_ + " -o " + (dir_ / "x").string());
  EXPECT_EQ(none.code, 1);
  EXPECT_NE(none.output.find("exactly one of --planner and --plans"), std::string::npos) << none.output;
  const auto unknown = Rewam("eval " + scenes_ + " --planner nope -o " + (dir_ / "x").string());
  EXPECT_EQ(unknown.code, 1);
  EXPECT_NE(unknown.output.find("unknown name 'nope'"), std::string::npos) << unknown.output;
  std::ofstream(dir_ / "bad.jsonl")
      << "{\"schema\":\"rewam.plans\",\"version\":1,\"scene_id\":\"a\",\"poses\":[]}\n";
  const auto bad =
      Rewam("eval " + scenes_ + " --plans " + (dir_ / "bad.jsonl").string() + " -o " + (dir_ / "x").string());
  EXPECT_EQ(bad.code, 1);
  EXPECT_NE(bad.output.find("bad.jsonl:1 (scene 'a').poses"), std::string::npos) << bad.output;
}

TEST_F(EvalCli, LqrJerkAndAgentRateOptions) {
  const std::string x = (dir_ / "x").string();
  const auto jerk = Rewam("eval " + scenes_ + " --planner idm --lqr-jerk navsimm -o " + x);
  EXPECT_EQ(jerk.code, 1);
  EXPECT_NE(jerk.output.find("rewam: error: eval: LQR jerk penalty: unknown form 'navsimm' (expected navsim or "
                             "intended)"),
            std::string::npos)
      << jerk.output;
  const auto rate = Rewam("eval " + scenes_ + " --planner idm --agent-rate 5 -o " + x);
  EXPECT_EQ(rate.code, 1);
  EXPECT_NE(rate.output.find("rewam: error: eval: agent rate: unknown value '5' (expected 10 or 2, in Hz)"),
            std::string::npos)
      << rate.output;
  EXPECT_FALSE(fs::exists(x));
  // The defaults are the named ones; the options change the scores and are recorded in summary.md.
  const std::string d = (dir_ / "default").string(), n = (dir_ / "navsim").string(),
                    i = (dir_ / "intended").string(), t = (dir_ / "two").string();
  ASSERT_EQ(Rewam("eval " + scenes_ + " --planner idm -o " + d).code, 0);
  ASSERT_EQ(Rewam("eval " + scenes_ + " --planner idm --lqr-jerk navsim --agent-rate 10 -o " + n).code, 0);
  ASSERT_EQ(Rewam("eval " + scenes_ + " --planner idm --lqr-jerk intended -o " + i).code, 0);
  ASSERT_EQ(Rewam("eval " + scenes_ + " --planner idm --agent-rate 2 -o " + t).code, 0);
  const std::string csv = Slurp(fs::path(d) / "scenes.csv");
  EXPECT_EQ(Slurp(fs::path(n) / "scenes.csv"), csv);
  EXPECT_NE(Slurp(fs::path(i) / "scenes.csv"), csv);
  // (The generated agents move at nearly constant speed, so their 2 Hz frames interpolate to about the same
  // boxes; pdms_test checks the 2 Hz observation itself.)
  const std::string two_csv = Slurp(fs::path(t) / "scenes.csv");
  EXPECT_EQ(std::count(two_csv.begin(), two_csv.end(), '\n'), 13);
  EXPECT_NE(Slurp(fs::path(d) / "summary.md").find("lqr jerk: navsim\nagent rate: 10 Hz"), std::string::npos);
  EXPECT_NE(Slurp(fs::path(i) / "summary.md").find("lqr jerk: intended"), std::string::npos);
  EXPECT_NE(Slurp(fs::path(t) / "summary.md").find("agent rate: 2 Hz"), std::string::npos);
}

TEST_F(EvalCli, MissingPlansMakeInvalidScenes) {
  // Plans for 4 of the 12 scenes: the other 8 are reported invalid, the 4 are scored.
  const std::string all = (dir_ / "all.jsonl").string();
  ASSERT_EQ(Rewam("eval " + scenes_ + " --planner idm -o " + (dir_ / "x").string() + " --write-plans " + all).code, 0);
  std::istringstream lines(Slurp(all));
  std::ofstream four(dir_ / "four.jsonl");
  std::string line;
  for (int i = 0; i < 4 && std::getline(lines, line); ++i) four << line << "\n";
  four.close();
  const auto r =
      Rewam("eval " + scenes_ + " --plans " + (dir_ / "four.jsonl").string() + " -o " + (dir_ / "y").string());
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_NE(r.output.find("(8 invalid)"), std::string::npos) << r.output;
  EXPECT_NE(Slurp(dir_ / "y" / "scenes.csv").find("no plan for this scene"), std::string::npos);
}

TEST_F(EvalCli, PlansForScenesNotScoredAreNamed) {
  const std::string plans = (dir_ / "plans.jsonl").string();
  ASSERT_EQ(Rewam("eval " + scenes_ + " --planner idm -o " + (dir_ / "r").string() + " --write-plans " + plans).code,
            0);
  ASSERT_TRUE(rewam::testing::AppendPlanForScene(plans, "elsewhere"));
  const auto r = Rewam("eval " + scenes_ + " --plans " + plans + " -o " + (dir_ / "s").string());
  ASSERT_EQ(r.code, 0) << r.output;  // the report stands
  EXPECT_NE(r.output.find("warning: 1 of 13 plans"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("'elsewhere'"), std::string::npos) << r.output;
  const auto limited = Rewam("eval " + scenes_ + " --plans " + plans + " --limit 10 -o " + (dir_ / "t").string());
  ASSERT_EQ(limited.code, 0) << limited.output;
  EXPECT_NE(limited.output.find("warning: 3 of 13 plans"), std::string::npos) << limited.output;
  EXPECT_NE(limited.output.find("or past --limit"), std::string::npos) << limited.output;
}

TEST_F(EvalCli, NothingScoredIsAnErrorNotNaNMeans) {
  const std::string empty = (dir_ / "empty.jsonl").string();
  { std::ofstream(empty) << ""; }
  const auto e = Rewam("eval " + empty + " --planner human -o " + (dir_ / "e").string());
  EXPECT_EQ(e.code, 1) << e.output;
  EXPECT_NE(e.output.find("eval: no scenes scored: " + empty + " holds no scene"), std::string::npos) << e.output;
  EXPECT_FALSE(fs::exists(dir_ / "e" / "summary.csv"));
  // A plans file for other scenes: every scene lacks its plan.
  const std::string plans = (dir_ / "other.jsonl").string();
  { std::ofstream(plans) << ""; }
  const auto p = Rewam("eval " + scenes_ + " --plans " + plans + " -o " + (dir_ / "p").string());
  EXPECT_EQ(p.code, 1) << p.output;
  EXPECT_NE(p.output.find("eval: no scenes scored: all 12 scenes failed"), std::string::npos) << p.output;
  EXPECT_NE(p.output.find("no plan for this scene"), std::string::npos) << p.output;
}

}  // namespace
