// End-to-end tests of `rewam plan`: a tiny model trained in a few steps by `rewam train`, generated scenes, the plans
// scored by `rewam eval`, details and pictures; bad input gets a clear error, exit code 1 and no output.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include "run_rewam.h"

namespace {

namespace fs = std::filesystem;
using rewam::testing::Rewam;
using rewam::testing::Lines;
using rewam::testing::RunResult;

std::string Read(const fs::path& path) {
  std::ifstream f(path);
  return {std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
}

class PlanCli : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = fs::temp_directory_path() / ("rewam_plan_cli_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    std::ofstream(dir_ / "tiny.json")
        << R"({"model": {"d_model": 16, "heads": 2, "dit_blocks": 1, "world_blocks": 1, "ffn_mult": 2,
                        "max_agents": 2, "max_lane_chunks": 6, "lane_points": 4, "levels": 2, "modes": 2,
                        "flow_steps": 2},
              "train": {"world_steps": 2, "level1_steps": 2, "levelk_steps": 2, "k_train": 2, "batch_size": 4,
                        "threads": 1, "log_every": 100, "checkpoint_every": 100, "val_scenes": 4,
                        "val_modes": 2}})";
    ASSERT_EQ(Rewam("generate --family all --count 4 --seed 5 -o " + (dir_ / "scenes.jsonl").string()).code, 0);
    const RunResult t = Rewam("train --config " + (dir_ / "tiny.json").string() + " --train " +
                              (dir_ / "scenes.jsonl").string() + " -o " + (dir_ / "tiny.pt").string());
    ASSERT_EQ(t.code, 0) << t.output;
  }
  static void TearDownTestSuite() { fs::remove_all(dir_); }

  static std::string Path(const std::string& name) { return (dir_ / name).string(); }
  // Runs `rewam plan` with bad input and checks: exit code 1, the message, and no output file.
  static void ExpectRejected(const std::string& args, const std::string& message) {
    const fs::path out = dir_ / "rejected.jsonl";
    fs::remove(out);
    const RunResult r = Rewam("plan " + args + " -o " + out.string() + " --details " + Path("rejected-d.jsonl"));
    EXPECT_EQ(r.code, 1) << r.output;
    EXPECT_NE(r.output.find("rewam: error: "), std::string::npos) << r.output;
    EXPECT_NE(r.output.find(message), std::string::npos) << r.output;
    EXPECT_FALSE(fs::exists(out));
    EXPECT_FALSE(fs::exists(Path("rejected-d.jsonl")));
  }
  static fs::path dir_;
};
fs::path PlanCli::dir_;

TEST_F(PlanCli, PlansAreScoredByEvalWithDetailsAndPictures) {
  const RunResult r = Rewam("plan " + Path("scenes.jsonl") + " --model " + Path("tiny.pt") +
                            " --solver smooth --levels 1 --modes 3 --seed 4 -o " + Path("plans.jsonl") +
                            " --details " + Path("details.jsonl") + " --pictures " + Path("pictures"));
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_EQ(Lines((dir_ / "plans.jsonl").string()), 4);
  EXPECT_EQ(Lines((dir_ / "details.jsonl").string()), 4);
  const std::string plans = Read(dir_ / "plans.jsonl");
  EXPECT_NE(plans.find("\"planner\":\"rewam-K1-M3-smooth\""), std::string::npos) << plans.substr(0, 300);
  const std::string details = Read(dir_ / "details.jsonl");
  for (const char* key : {"\"schema\":\"rewam.plan_details\"", "\"raw\"", "\"refined\"", "\"worlds\"",
                          "\"candidates\"", "\"scores\"", "\"chosen\"", "\"reason\"", "\"timing_ms\"",
                          "\"solve_status\"", "\"after\""})
    EXPECT_NE(details.find(key), std::string::npos) << key;
  EXPECT_TRUE(fs::exists(dir_ / "pictures" / "index.html"));
  int svgs = 0;
  for (const auto& e : fs::directory_iterator(dir_ / "pictures")) svgs += e.path().extension() == ".svg";
  EXPECT_EQ(svgs, 4);
  const RunResult e = Rewam("eval " + Path("scenes.jsonl") + " --plans " + Path("plans.jsonl") + " -o " +
                            Path("report"));
  ASSERT_EQ(e.code, 0) << e.output;
  const std::string summary = Read(dir_ / "report" / "summary.csv");
  EXPECT_NE(summary.find("all"), std::string::npos) << summary;
  EXPECT_EQ(Read(dir_ / "report" / "scenes.csv").find("no plan for this scene"), std::string::npos);
}

TEST_F(PlanCli, SameSeedSamePlans) {
  for (const char* name : {"a.jsonl", "b.jsonl"})
    ASSERT_EQ(Rewam("plan " + Path("scenes.jsonl") + " --model " + Path("tiny.pt") + " --solver none --seed 9 -o " +
                    Path(name))
                  .code,
              0);
  EXPECT_EQ(Read(dir_ / "a.jsonl"), Read(dir_ / "b.jsonl"));
}

TEST_F(PlanCli, MissingOrUnreadableModel) {
  ExpectRejected(Path("scenes.jsonl") + " --model " + Path("no-such-model.pt"),
                 "model file '" + Path("no-such-model.pt") + "' does not exist");
  // Not a model at all, and a truncated model file: Model::Load's messages reach the user.
  ExpectRejected(Path("scenes.jsonl") + " --model " + Path("scenes.jsonl"), "cannot read model '" + Path("scenes.jsonl"));
  {
    const std::string model = Read(dir_ / "tiny.pt");
    std::ofstream(dir_ / "truncated.pt", std::ios::binary) << model.substr(0, model.size() / 2);
  }
  ExpectRejected(Path("scenes.jsonl") + " --model " + Path("truncated.pt"), "cannot read model '" + Path("truncated.pt"));
}

TEST_F(PlanCli, BadOptions) {
  const std::string base = Path("scenes.jsonl") + " --model " + Path("tiny.pt");
  ExpectRejected(base + " --solver lbfgs", "unknown solver 'lbfgs' (known: ipopt, ceres");
  ExpectRejected(base + " --levels 6", "levels must be in 0..5 (got 6)");
  ExpectRejected(base + " --levels -2", "levels must be in 0..5 (got -2)");
  ExpectRejected(base + " --modes 0", "modes must be in 1..256");
  ExpectRejected(base + " --aggregation best", "unknown aggregation 'best'");
  ExpectRejected(base + " --aggregation learned", "'" + Path("tiny.selector.json") + "' (the model's companion file)");
  ExpectRejected(base + " --aggregation worst --selector " + Path("scenes.jsonl"), "only by the learned aggregation");
  std::ofstream(dir_ / "other.json") << R"({"schema": "rewam.plans", "version": 1})";
  ExpectRejected(base + " --aggregation learned --selector " + Path("other.json"),
                 Path("other.json") + ": not a selector file");
  ExpectRejected(base + " --keep-raw always", "unknown keep-raw rule 'always' (known: never, feasible, metric)");
  ExpectRejected(base + " --weight leed=3", "weight 'leed=3': expected NAME=VALUE with NAME one of position");
  ExpectRejected(base + " --weight lead=-1", "weight 'lead=-1': the value must be a finite number >= 0");
}

TEST_F(PlanCli, SceneWithoutEgoHistory) {
  // The first scene with its ego history removed (the reader's validation names the scene and the field).
  std::string line;
  {
    std::ifstream f(dir_ / "scenes.jsonl");
    std::getline(f, line);
  }
  const size_t ego = line.find("\"ego\":{");
  ASSERT_NE(ego, std::string::npos);
  const size_t at = line.find("\"history\":[[", ego);  // an array of [t, x, y, heading, ...] rows
  ASSERT_NE(at, std::string::npos);
  const size_t end = line.find("]]", at);
  ASSERT_NE(end, std::string::npos);
  std::ofstream(dir_ / "nohistory.jsonl") << line.substr(0, at) << "\"history\":[]" << line.substr(end + 2) << "\n";
  ExpectRejected(Path("nohistory.jsonl") + " --model " + Path("tiny.pt"), "ego.history");
}

TEST_F(PlanCli, ABadSceneAfterGoodOnesLeavesNoOutput) {
  // Everything is planned before anything is written: the good first scene must not reach a half-written file.
  std::string first;
  {
    std::ifstream f(dir_ / "scenes.jsonl");
    std::getline(f, first);
  }
  std::ofstream(dir_ / "mixed.jsonl") << first << "\n{\"schema\": \"rewam.scene\", \"version\": 1, \"id\": \"broken\"}\n";
  ExpectRejected(Path("mixed.jsonl") + " --model " + Path("tiny.pt") + " --solver none --pictures " + Path("mixed-pics"),
                 "mixed.jsonl:2");
  EXPECT_FALSE(fs::exists(dir_ / "mixed-pics"));
}

// Batch jobs as shards (a Slurm array, a Kubernetes indexed job): plan, refine and eval --write-plans on shards
// 0..2 of 3, merged with `rewam merge plans`, give the bytes of one unsharded run.
TEST_F(PlanCli, ShardedRunsMergeToTheUnshardedBytes) {
  const std::string scenes = Path("scenes.jsonl"), model = " --model " + Path("tiny.pt");
  ASSERT_EQ(Rewam("plan " + scenes + model + " -o " + Path("all.jsonl")).code, 0);
  std::string parts, refined, idm;
  for (int i = 0; i < 3; ++i) {
    const std::string shard = " --shard " + std::to_string(i) + "/3";
    const std::string p = Path("part" + std::to_string(i) + ".jsonl");
    const RunResult r = Rewam("plan " + scenes + model + shard + " -o " + p);
    ASSERT_EQ(r.code, 0) << r.output;
    parts += " " + p;
    const std::string q = Path("refined" + std::to_string(i) + ".jsonl");
    ASSERT_EQ(Rewam("refine " + scenes + " --plans " + Path("all.jsonl") + " --solver ceres" + shard + " -o " + q).code,
              0);
    refined += " " + q;
    const std::string e = Path("idm" + std::to_string(i) + ".jsonl");
    ASSERT_EQ(Rewam("eval " + scenes + " --planner idm" + shard + " -o " + Path("ev" + std::to_string(i)) +
                    " --write-plans " + e)
                  .code,
              0);
    idm += " " + e;
  }
  EXPECT_NE(Read(dir_ / "part0.jsonl"), Read(dir_ / "all.jsonl"));  // a shard is a part
  const RunResult m = Rewam("merge plans" + parts + " -o " + Path("merged.jsonl"));
  ASSERT_EQ(m.code, 0) << m.output;
  EXPECT_EQ(Read(dir_ / "merged.jsonl"), Read(dir_ / "all.jsonl"));
  ASSERT_EQ(Rewam("refine " + scenes + " --plans " + Path("all.jsonl") + " --solver ceres -o " + Path("refined.jsonl"))
                .code,
            0);
  ASSERT_EQ(Rewam("merge plans" + refined + " -o " + Path("refined-merged.jsonl")).code, 0);
  EXPECT_EQ(Read(dir_ / "refined-merged.jsonl"), Read(dir_ / "refined.jsonl"));
  ASSERT_EQ(Rewam("eval " + scenes + " --planner idm -o " + Path("ev") + " --write-plans " + Path("idm.jsonl")).code, 0);
  ASSERT_EQ(Rewam("merge plans" + idm + " -o " + Path("idm-merged.jsonl")).code, 0);
  EXPECT_EQ(Read(dir_ / "idm-merged.jsonl"), Read(dir_ / "idm.jsonl"));
  // Bad shards are refused naming the option; shards out of order are refused by merge.
  const RunResult bad = Rewam("plan " + scenes + model + " --shard 3/3 -o " + Path("x.jsonl"));
  EXPECT_EQ(bad.code, 1) << bad.output;
  EXPECT_NE(bad.output.find("--shard: '3/3' is not I/N with integers 0 <= I < N"), std::string::npos) << bad.output;
  const RunResult swapped =
      Rewam("merge plans " + Path("part2.jsonl") + " " + Path("part0.jsonl") + " -o " + Path("y.jsonl"));
  EXPECT_EQ(swapped.code, 1) << swapped.output;
  EXPECT_NE(swapped.output.find("not the shards 0..N-1 of one --shard run"), std::string::npos) << swapped.output;
  EXPECT_FALSE(fs::exists(Path("y.jsonl")));
}

// A shard run killed before it finishes leaves no file under its output names (every file is written at the end,
// atomically: a temporary file renamed into place), so a scheduler can simply re-run the shard.
TEST_F(PlanCli, AKilledShardRunLeavesNoOutput) {
  const std::string scenes = Path("many.jsonl");
  ASSERT_EQ(Rewam("generate --family all --count 600 --seed 9 -o " + scenes).code, 0);
  const fs::path out = dir_ / "killed.jsonl", details = dir_ / "killed-details.jsonl";
  const std::string cmd = "timeout -s KILL 1 " + std::string(REWAM_CLI) + " plan " + scenes + " --model " +
                          Path("tiny.pt") + " --solver ceres --shard 0/2 -o " + out.string() + " --details " +
                          details.string() + " > /dev/null 2>&1";
  const int status = std::system(cmd.c_str());
  ASSERT_TRUE(WIFEXITED(status));
  if (WEXITSTATUS(status) == 0) GTEST_SKIP() << "the shard finished within the 1 s before the kill";
  ASSERT_EQ(WEXITSTATUS(status), 137) << "timeout's exit code for a run it killed";
  EXPECT_FALSE(fs::exists(out));
  EXPECT_FALSE(fs::exists(details));
}

}  // namespace
