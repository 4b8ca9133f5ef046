// End-to-end test of `rewam refine`: generate scenes, write the human plans, refine them, read the result
// back.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

#include "run_rewam.h"

namespace {

namespace fs = std::filesystem;

using rewam::testing::Rewam;
using rewam::testing::Lines;
using rewam::testing::RunResult;

TEST(RefineCli, RefinesAPlansFileAndReportsEveryTrajectory) {
  const fs::path dir = fs::temp_directory_path() / "rewam_refine_cli";
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string scenes = (dir / "s.jsonl").string(), plans = (dir / "p.jsonl").string();
  const std::string out = (dir / "r.jsonl").string(), report = (dir / "r.csv").string();
  ASSERT_EQ(Rewam("generate -n 3 --seed 5 -q -o " + scenes).code, 0);
  const RunResult ev = Rewam("eval " + scenes + " --planner constant_velocity -o " + (dir / "ev").string() +
                             " --write-plans " + plans);
  ASSERT_EQ(ev.code, 0) << ev.output;
  const RunResult r =
      Rewam("refine " + scenes + " --plans " + plans + " --solver smooth -o " + out + " --report " + report);
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_NE(r.output.find("3 scenes"), std::string::npos) << r.output;
  EXPECT_EQ(Lines(out), 3);
  EXPECT_EQ(Lines(report), 4);  // header + one trajectory per scene
  const RunResult again = Rewam("eval " + scenes + " --plans " + out + " -o " + (dir / "ev2").string());
  EXPECT_EQ(again.code, 0) << again.output;
  const RunResult bad = Rewam("refine " + scenes + " --plans " + plans + " --solver gurobi -o " + out);
  EXPECT_EQ(bad.code, 1);
  EXPECT_NE(bad.output.find("unknown backend 'gurobi'"), std::string::npos) << bad.output;
  const RunResult weight = Rewam("refine " + scenes + " --plans " + plans + " --solver smooth --weight lead -o " + out);
  EXPECT_EQ(weight.code, 1);
  EXPECT_NE(weight.output.find("weight 'lead': expected NAME=VALUE"), std::string::npos) << weight.output;

  // A plan for a scene the dataset does not have is not dropped in silence: the others are refined and written,
  // and the run fails naming it.
  ASSERT_TRUE(rewam::testing::AppendPlanForScene(plans, "not-in-the-dataset"));
  fs::remove(out);
  const RunResult extra = Rewam("refine " + scenes + " --plans " + plans + " --solver smooth -o " + out);
  EXPECT_EQ(extra.code, 1) << extra.output;
  EXPECT_NE(extra.output.find("1 of 4 plans"), std::string::npos) << extra.output;
  EXPECT_NE(extra.output.find("'not-in-the-dataset'"), std::string::npos) << extra.output;
  EXPECT_EQ(Lines(out), 3);  // the three refined plans are still written
}

// --steps / --step: another grid (8 s at 0.1 s, 4 s at 0.05 s) refines the plans and keeps their 8 poses; a grid
// shorter than the plans' 4 s and a bad grid are refused naming the option or the field.
TEST(RefineCli, OtherGrids) {
  const fs::path dir = fs::temp_directory_path() / "rewam_refine_cli_grid";
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string scenes = (dir / "s.jsonl").string(), plans = (dir / "p.jsonl").string();
  const std::string out = (dir / "r.jsonl").string();
  ASSERT_EQ(Rewam("generate -n 2 --seed 7 -q -o " + scenes).code, 0);
  const RunResult ev =
      Rewam("eval " + scenes + " --planner constant_velocity -o " + (dir / "ev").string() + " --write-plans " + plans);
  ASSERT_EQ(ev.code, 0) << ev.output;
  for (const std::string grid : {"--steps 80", "--steps 80 --step 0.05"}) {
    fs::remove(out);
    const RunResult r =
        Rewam("refine " + scenes + " --plans " + plans + " --solver ceres --time-budget 60 " + grid + " -o " + out);
    ASSERT_EQ(r.code, 0) << grid << ": " << r.output;
    EXPECT_NE(r.output.find("2 scenes"), std::string::npos) << r.output;
    EXPECT_EQ(Lines(out), 2);
    const RunResult again = Rewam("eval " + scenes + " --plans " + out + " -o " + (dir / "ev2").string());
    EXPECT_EQ(again.code, 0) << grid << ": " << again.output;  // 8 poses at 0.5 s each
  }
  const RunResult short_grid = Rewam("refine " + scenes + " --plans " + plans + " --solver ceres --steps 20 -o " + out);
  EXPECT_EQ(short_grid.code, 1);
  EXPECT_NE(short_grid.output.find("--steps x --step must cover the plans' 4 s"), std::string::npos)
      << short_grid.output;
  const RunResult bad = Rewam("refine " + scenes + " --plans " + plans + " --solver ceres --step 0 -o " + out);
  EXPECT_EQ(bad.code, 1);
  EXPECT_NE(bad.output.find("refine options: step must be"), std::string::npos) << bad.output;
}

// --formulation: auto writes the same plans as naming the backend's own formulation, the other one is accepted on
// every backend, and a bad value is refused naming the option's field.
TEST(RefineCli, Formulation) {
  const fs::path dir = fs::temp_directory_path() / "rewam_refine_cli_formulation";
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string scenes = (dir / "s.jsonl").string(), plans = (dir / "p.jsonl").string();
  ASSERT_EQ(Rewam("generate -n 2 --seed 9 -q -o " + scenes).code, 0);
  const RunResult ev =
      Rewam("eval " + scenes + " --planner constant_velocity -o " + (dir / "ev").string() + " --write-plans " + plans);
  ASSERT_EQ(ev.code, 0) << ev.output;
  const auto read = [](const std::string& path) {
    std::ifstream f(path);
    return std::string(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
  };
  const auto refine = [&](const std::string& solver, const std::string& formulation) {
    const std::string out = (dir / (solver + "-" + formulation + ".jsonl")).string();
    const RunResult r = Rewam("refine " + scenes + " --plans " + plans + " --solver " + solver +
                              " --time-budget 60 --formulation " + formulation + " -o " + out);
    EXPECT_EQ(r.code, 0) << solver << " " << formulation << ": " << r.output;
    EXPECT_EQ(Lines(out), 2) << solver << " " << formulation;
    return read(out);
  };
  EXPECT_EQ(refine("ceres", "auto"), refine("ceres", "shooting"));
  EXPECT_EQ(refine("ipopt", "auto"), refine("ipopt", "collocation"));
  EXPECT_NE(refine("ceres", "collocation"), "");
  EXPECT_NE(refine("ipopt", "shooting"), "");
  const RunResult bad = Rewam("refine " + scenes + " --plans " + plans + " --solver ceres --formulation direct -o " +
                              (dir / "bad.jsonl").string());
  EXPECT_EQ(bad.code, 1);
  EXPECT_NE(bad.output.find("unknown formulation 'direct'"), std::string::npos) << bad.output;
}

}  // namespace
