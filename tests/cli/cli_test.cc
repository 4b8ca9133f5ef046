// End-to-end tests of the `rewam` program: exit codes and messages for good and bad input.
#include <gtest/gtest.h>

#include "run_rewam.h"

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>
#include <sys/wait.h>

namespace {

namespace fs = std::filesystem;
const std::string kData = std::string(REWAM_SOURCE_DIR) + "/data/commonroad-fixtures/";

using rewam::testing::Rewam;
using rewam::testing::RunResult;

class Cli : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("rewam_cli_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  std::string Path(const std::string& name) const { return (dir_ / name).string(); }
  void Write(const std::string& name, const std::string& text) const { std::ofstream(Path(name)) << text; }
  fs::path dir_;
};

// Lines of a text file.
std::vector<std::string> ReadLines(const std::string& path) {
  std::ifstream in(path);
  std::vector<std::string> lines;
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  return lines;
}

// --groups writes exactly the scenes of the full run that are in those groups, unchanged (a stress split).
TEST_F(Cli, GenerateGroupsKeepsTheFullRunsScenesOfThoseGroups) {
  ASSERT_EQ(Rewam("generate -n 60 --seed 11 -q -o " + Path("all.jsonl") + " --scores-csv " + Path("all.csv")).code, 0);
  const RunResult some = Rewam("generate -n 60 --seed 11 -q --groups Strong,Critical -o " + Path("some.jsonl") +
                               " --scores-csv " + Path("some.csv"));
  ASSERT_EQ(some.code, 0) << some.output;
  const std::vector<std::string> all = ReadLines(Path("all.jsonl")), all_csv = ReadLines(Path("all.csv"));
  ASSERT_EQ(all_csv.size(), all.size() + 1);
  std::vector<std::string> expected, expected_csv = {all_csv[0]};
  for (size_t i = 0; i < all.size(); ++i) {
    const std::string& row = all_csv[i + 1];
    if (row.find(",Strong,") != std::string::npos || row.find(",Critical,") != std::string::npos) {
      expected.push_back(all[i]);
      expected_csv.push_back(row);
    }
  }
  ASSERT_FALSE(expected.empty());
  ASSERT_LT(expected.size(), all.size());
  EXPECT_EQ(ReadLines(Path("some.jsonl")), expected);
  EXPECT_EQ(ReadLines(Path("some.csv")), expected_csv);
  EXPECT_NE(some.output.find("kept " + std::to_string(expected.size()) + " of 60 scenes"), std::string::npos)
      << some.output;
  const RunResult bad = Rewam("generate -n 5 --groups Strong,Severe -o " + Path("bad.jsonl"));
  EXPECT_EQ(bad.code, 1);
  EXPECT_NE(bad.output.find("--groups: unknown interaction group 'Severe'"), std::string::npos) << bad.output;
  EXPECT_FALSE(fs::exists(Path("bad.jsonl")));
}

TEST_F(Cli, ImportInfoRender) {
  const RunResult imp = Rewam("import commonroad " + kData + "ZAM_Fixture-1_1_T-1.xml " + kData +
                        "ZAM_Fixture-3_1_T-1.xml -o " + Path("s.jsonl") + " --stride 4");
  ASSERT_EQ(imp.code, 0) << imp.output;
  EXPECT_NE(imp.output.find("CommonRoad 2018b"), std::string::npos) << imp.output;
  const RunResult info = Rewam("info " + Path("s.jsonl"));
  ASSERT_EQ(info.code, 0) << info.output;
  EXPECT_NE(info.output.find("scenes: "), std::string::npos);
  EXPECT_NE(info.output.find("box centres inside the drivable area"), std::string::npos);
  EXPECT_NE(info.output.find("interaction groups: None"), std::string::npos) << info.output;
  const RunResult r = Rewam("render " + Path("s.jsonl") + " --scene ZAM_Fixture-1_1_T-1/1000/15 -o " + Path("a.svg"));
  ASSERT_EQ(r.code, 0) << r.output;
  std::ifstream svg(Path("a.svg"));
  const std::string text((std::istreambuf_iterator<char>(svg)), std::istreambuf_iterator<char>());
  EXPECT_EQ(text.rfind("<svg", 0), 0u);
  EXPECT_NE(text.find("</svg>"), std::string::npos);
  EXPECT_NE(text.find("ZAM_Fixture-1_1_T-1/1000/15"), std::string::npos);
  const RunResult many = Rewam("render " + Path("s.jsonl") + " --first 3 -o " + Path("pics"));
  ASSERT_EQ(many.code, 0) << many.output;
  int svgs = 0;
  for (const auto& e : fs::directory_iterator(Path("pics"))) svgs += e.path().extension() == ".svg";
  EXPECT_EQ(svgs, 3);
  EXPECT_TRUE(fs::exists(Path("pics") + "/index.html"));
}

TEST_F(Cli, BadXmlGivesAClearErrorAndNoOutput) {
  std::ifstream in(kData + "ZAM_Fixture-2_1_T-1.xml");
  const std::string xml((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  Write("trunc.xml", xml.substr(0, xml.size() / 2));
  const RunResult r = Rewam("import commonroad " + Path("trunc.xml") + " -o " + Path("out.jsonl"));
  EXPECT_EQ(r.code, 1) << r.output;
  EXPECT_NE(r.output.find("rewam: error: " + Path("trunc.xml") + ": malformed XML"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(Path("out.jsonl")));  // nothing half-written
}

TEST_F(Cli, ABadFileInABatchIsNamedAndSkipInvalidImportsTheRest) {
  std::ifstream in(kData + "ZAM_Fixture-2_1_T-1.xml");
  const std::string xml((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  Write("trunc.xml", xml.substr(0, xml.size() / 2));
  const std::string good = kData + "ZAM_Fixture-3_1_T-1.xml";
  const RunResult strict = Rewam("import commonroad " + good + " " + Path("trunc.xml") + " -o " + Path("all.jsonl"));
  EXPECT_EQ(strict.code, 1) << strict.output;
  EXPECT_NE(strict.output.find("rewam: error: " + Path("trunc.xml") + ": malformed XML"), std::string::npos)
      << strict.output;
  EXPECT_FALSE(fs::exists(Path("all.jsonl")));
  const RunResult lenient = Rewam("import commonroad " + good + " " + Path("trunc.xml") + " -o " + Path("all.jsonl") +
                                  " --skip-invalid");
  ASSERT_EQ(lenient.code, 0) << lenient.output;
  EXPECT_NE(lenient.output.find("rewam: skipped 1 invalid file: " + Path("trunc.xml")), std::string::npos)
      << lenient.output;
  EXPECT_GT(ReadLines(Path("all.jsonl")).size(), 0u);
}

// The bundled real sample (data/ngsim-sample): every file imports, the short 2018b recording says why it gives no
// scene, and the recorded boxes of the other three lie in the imported drivable area.
TEST_F(Cli, BundledRealSampleImports) {
  const std::string dir = std::string(REWAM_SOURCE_DIR) + "/data/ngsim-sample/";
  const RunResult imp = Rewam("import commonroad " + dir + "USA_US101-16_1_T-1.xml " + dir + "USA_Lanker-2_19_T-1.xml " +
                              dir + "USA_Peach-4_2_T-1.xml " + dir + "USA_Lanker-1_1_T-1.2018b.xml -o " +
                              Path("real.jsonl"));
  ASSERT_EQ(imp.code, 0) << imp.output;
  EXPECT_NE(imp.output.find("USA_Lanker-1_1_T-1.2018b.xml: CommonRoad 2018b"), std::string::npos) << imp.output;
  EXPECT_NE(imp.output.find("0 scenes (no scene: the recording spans 4.0 s (steps 0..40), shorter than 1.5 s of "
                            "history + 4.0 s of future)"),
            std::string::npos)
      << imp.output;
  const auto scenes = ReadLines(Path("real.jsonl"));
  EXPECT_GT(scenes.size(), 100u);
  const RunResult info = Rewam("info " + Path("real.jsonl"));
  ASSERT_EQ(info.code, 0) << info.output;
  const auto at = info.output.find("box centres inside the drivable area: ");
  ASSERT_NE(at, std::string::npos) << info.output;
  EXPECT_GT(std::stod(info.output.substr(at + 38)), 99.0) << info.output;
  const RunResult ev = Rewam("eval " + Path("real.jsonl") + " --planner human -o " + Path("ev"));
  ASSERT_EQ(ev.code, 0) << ev.output;
}

TEST_F(Cli, BadSceneFileGivesAClearError) {
  Write("bad.jsonl", "{\"schema\":\"rewam.scene\",\"version\":99}\n");
  const RunResult r = Rewam("info " + Path("bad.jsonl"));
  EXPECT_EQ(r.code, 1) << r.output;
  EXPECT_NE(r.output.find("bad.jsonl:1: version: unknown schema version 99"), std::string::npos) << r.output;
  const RunResult m = Rewam("render " + Path("bad.jsonl") + " --scene x -o " + Path("x.svg"));
  EXPECT_EQ(m.code, 1) << m.output;
}

TEST_F(Cli, UnknownSceneAndMissingArguments) {
  ASSERT_EQ(Rewam("import commonroad " + kData + "ZAM_Fixture-3_1_T-1.xml -o " + Path("s.jsonl")).code, 0);
  const RunResult r = Rewam("render " + Path("s.jsonl") + " --scene nope -o " + Path("x.svg"));
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.output.find("no scene with id 'nope'"), std::string::npos) << r.output;
  EXPECT_NE(Rewam("import commonroad -o " + Path("s.jsonl")).code, 0);
  EXPECT_NE(Rewam("import commonroad /no/such/file.xml -o " + Path("s.jsonl")).code, 0);
  const RunResult bad_stride = Rewam("import commonroad " + kData + "ZAM_Fixture-3_1_T-1.xml -o " + Path("t.jsonl") + " --stride -1");
  EXPECT_EQ(bad_stride.code, 1) << bad_stride.output;
  EXPECT_NE(bad_stride.output.find("stride"), std::string::npos);
  EXPECT_NE(Rewam("frobnicate").code, 0);
}

}  // namespace
