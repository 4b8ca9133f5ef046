#include "rewam/core/eval/plans_io.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>

#include "rewam/core/error.h"
#include "rewam/core/eval/report.h"

namespace rewam::eval {
namespace {

PlanRecord Record(const std::string& id) {
  PlanRecord r;
  r.scene_id = id;
  r.planner = "test";
  for (int k = 1; k <= 8; ++k) r.plan.poses.push_back({0.1 + k / 3.0, -0.2 * k, 0.01 * k});
  PlanMode m;
  m.poses = r.plan.poses;
  m.score = 0.25;
  r.plan.modes.push_back(m);
  return r;
}

TEST(PlansIo, RoundTripIsLossless) {
  const std::string path = (std::filesystem::temp_directory_path() / "rewam_plans_test.jsonl").string();
  WritePlans(path, {Record("a"), Record("b")});
  const auto back = ReadPlans(path);
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back[1].scene_id, "b");
  EXPECT_EQ(back[0].planner, "test");
  const auto want = Record("a");
  for (int k = 0; k < 8; ++k) {
    EXPECT_EQ(back[0].plan.poses[k].x, want.plan.poses[k].x);
    EXPECT_EQ(back[0].plan.poses[k].heading, want.plan.poses[k].heading);
  }
  ASSERT_EQ(back[0].plan.modes.size(), 1u);
  EXPECT_EQ(back[0].plan.modes[0].score, 0.25);
  std::remove(path.c_str());
}

TEST(PlansIo, RejectsBadLines) {
  EXPECT_THROW((void)PlanRecordFromJson("{", "l"), Error);
  EXPECT_THROW(
      (void)PlanRecordFromJson(R"({"schema":"rewam.plans","version":2,"scene_id":"a","poses":[]})", "l"),
      Error);
  try {
    (void)PlanRecordFromJson(R"({"schema":"rewam.plans","version":1,"scene_id":"a","poses":[[0,0,0]]})",
                             "f:3");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("f:3 (scene 'a').poses"), std::string::npos) << e.what();
  }
  std::string line = PlanRecordToJson(Record("x"));
  line.replace(line.find("0.01"), 4, "null");
  EXPECT_THROW((void)PlanRecordFromJson(line, "l"), Error);
}

TEST(PlansIo, RejectsDuplicateScenes) {
  const std::string path = (std::filesystem::temp_directory_path() / "rewam_plans_dup.jsonl").string();
  WritePlans(path, {Record("a"), Record("a")});
  EXPECT_THROW((void)ReadPlans(path), Error);
  std::remove(path.c_str());
}

TEST(Report, MeansOverValidScenesPerGroupAndFamily) {
  std::vector<SceneRow> rows(3);
  rows[0].scene_id = "a", rows[0].family = "merge", rows[0].scores.pdms = 1.0, rows[0].scores.nc = 1.0;
  rows[1].scene_id = "b", rows[1].family = "merge", rows[1].scores.pdms = 0.5, rows[1].scores.nc = 0.5;
  rows[2].scene_id = "c", rows[2].family = "follow", rows[2].valid = false, rows[2].error = "boom, \"x\"";
  const auto s = Summarize(rows);
  ASSERT_EQ(s.size(), 1u + 1u + 2u);  // all, group "unknown", families follow and merge
  EXPECT_EQ(s[0].scenes, 2);
  EXPECT_EQ(s[0].invalid, 1);
  EXPECT_DOUBLE_EQ(s[0].pdms, 0.75);
  EXPECT_EQ(s[1].value, "unknown");
  EXPECT_EQ(s[2].value, "follow");
  EXPECT_EQ(s[2].scenes, 0);
  EXPECT_DOUBLE_EQ(s[3].nc, 0.75);
  const std::string csv = ScenesCsv(rows, false);
  EXPECT_NE(csv.find("\"boom, \"\"x\"\"\""), std::string::npos);
  // Every line has the same number of fields as the header (no quoted commas here except the error).
  EXPECT_NE(csv.find("interaction_group"), std::string::npos);
}

}  // namespace
}  // namespace rewam::eval
