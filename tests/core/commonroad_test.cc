#include "rewam/core/commonroad.h"

#include <gtest/gtest.h>

#include <cmath>
#include <pugixml.hpp>

#include "rewam/core/dataset_info.h"
#include "rewam/core/error.h"
#include "test_util.h"
#include "rewam/core/scene_io.h"

namespace rewam {
namespace {

const std::string kDir = std::string(REWAM_SOURCE_DIR) + "/data/commonroad-fixtures/";
const std::string kFreeway = kDir + "ZAM_Fixture-1_1_T-1.xml";
const std::string kIntersection = kDir + "ZAM_Fixture-2_1_T-1.xml";
const std::string kOld = kDir + "ZAM_Fixture-3_1_T-1.xml";

std::string ErrorOf(const std::string& xml) {
  return testing::ErrorMessage([&] { (void)ParseCommonRoad(xml, "bad.xml"); });
}

using testing::Replace;

TEST(CommonRoad, Reads2020a) {
  const auto rec = ReadCommonRoad(kFreeway);
  EXPECT_EQ(rec.version, "2020a");
  EXPECT_EQ(rec.benchmark_id, "ZAM_Fixture-1_1_T-1");
  EXPECT_DOUBLE_EQ(rec.time_step_size, 0.1);
  EXPECT_EQ(rec.lanelets.size(), 9u);
  EXPECT_EQ(rec.obstacles.size(), 15u);
  EXPECT_EQ(rec.planning_problems, 1);
  EXPECT_DOUBLE_EQ(rec.lanelets[0].speed_limit, 29.06);  // through the R2-1 sign
  EXPECT_TRUE(rec.lanelets[1].adjacent_left.has_value());
  EXPECT_TRUE(rec.lanelets[1].adjacent_left_same);
}

TEST(CommonRoad, Reads2018b) {
  const auto rec = ReadCommonRoad(kOld);
  EXPECT_EQ(rec.version, "2018b");
  EXPECT_EQ(rec.obstacles.size(), 9u);
  EXPECT_DOUBLE_EQ(rec.lanelets[0].speed_limit, 29.06);  // <speedLimit>
  EXPECT_TRUE(std::isnan(rec.obstacles[0].states[0].acceleration));
}

TEST(CommonRoad, OppositeDirectionAndIntersection) {
  const auto rec = ReadCommonRoad(kIntersection);
  ASSERT_EQ(rec.intersections.size(), 1u);
  EXPECT_EQ(rec.intersections[0].crossing_lanelets.size(), 3u);
  EXPECT_FALSE(rec.lanelets[0].adjacent_left_same);
}

// The scene's states, mapped back through the provenance origin, equal the XML's states read independently.
TEST(CommonRoad, SceneStatesEqualTheXml) {
  const auto rec = ReadCommonRoad(kFreeway);
  CutOptions opts;
  const auto scenes = CutScenes(rec, opts);
  ASSERT_GT(scenes.size(), 50u);
  pugi::xml_document doc;
  ASSERT_TRUE(doc.load_file(kFreeway.c_str()));
  auto xml_state = [&](const std::string& id, long step, double* x, double* y, double* h, double* v) {
    for (const auto& o : doc.child("commonRoad").children("dynamicObstacle")) {
      if (id != o.attribute("id").value()) continue;
      auto check = [&](const pugi::xml_node& s) {
        if (std::stol(s.child("time").child_value("exact")) != step) return false;
        *x = std::stod(s.child("position").child("point").child_value("x"));
        *y = std::stod(s.child("position").child("point").child_value("y"));
        *h = std::stod(s.child("orientation").child_value("exact"));
        *v = std::stod(s.child("velocity").child_value("exact"));
        return true;
      };
      if (check(o.child("initialState"))) return true;
      for (const auto& s : o.child("trajectory").children("state"))
        if (check(s)) return true;
    }
    return false;
  };
  int checked = 0;
  for (size_t i = 0; i < scenes.size(); i += 7) {
    const Scene& s = scenes[i];
    const Pose2& origin = s.provenance.origin;
    for (const Agent& a : s.agents) {
      for (const ObjectState& st : a.future) {
        const long step = s.provenance.time_step + std::lround(st.t / 0.1);
        double x, y, h, v;
        ASSERT_TRUE(xml_state(a.id, step, &x, &y, &h, &v)) << a.id << " " << step;
        const Pose2 g = origin.ToGlobal(st.pose);
        EXPECT_NEAR(g.x, x, 1e-9);
        EXPECT_NEAR(g.y, y, 1e-9);
        EXPECT_NEAR(std::remainder(g.heading - h, 2 * M_PI), 0.0, 1e-12);
        EXPECT_NEAR(st.Speed(), v, 1e-9);
        ++checked;
      }
    }
    // The ego: rear axle = box centre moved back by L/2 - rear_length along the heading.
    double x, y, h, v;
    ASSERT_TRUE(xml_state(s.provenance.ego_id, s.provenance.time_step, &x, &y, &h, &v));
    const double back = s.ego.vehicle.RearAxleToCenter();
    EXPECT_NEAR(origin.x, x - back * std::cos(h), 1e-9);
    EXPECT_NEAR(origin.y, y - back * std::sin(h), 1e-9);
    EXPECT_NEAR(s.ego.vehicle.rear_length / s.ego.vehicle.length, 1.127 / 5.176, 1e-12);
    EXPECT_DOUBLE_EQ(s.ego.speed, v);
  }
  EXPECT_GT(checked, 1000);
}

TEST(CommonRoad, ScenesFollowTheContract) {
  for (const auto& file : {kFreeway, kIntersection, kOld}) {
    CutReport report;
    const auto scenes = CutScenes(ReadCommonRoad(file), {}, &report);
    EXPECT_EQ(report.dropped_invalid, 0) << (report.problems.empty() ? "" : report.problems[0]);
    ASSERT_FALSE(scenes.empty()) << file;
    for (const auto& s : scenes) {
      ASSERT_EQ(s.ego.history.size(), 4u);
      EXPECT_DOUBLE_EQ(s.ego.history.front().t, -1.5);
      EXPECT_GE(s.ego.future.back().t, 4.0 - 1e-9);
      EXPECT_FALSE(s.route.lane_ids.empty()) << s.id;
      double last = -1;
      for (const auto& a : s.agents) {
        if (!a.PresentAtZero()) continue;
        const double d = a.history.back().pose.Position().norm();
        EXPECT_GE(d + 1e-9, last) << "agents must be nearest first in " << s.id;
        EXPECT_LE(d, 80.0 + 4.0);  // measured from the box centre to the rear axle
        last = d;
      }
      EXPECT_TRUE(ValidateScene(s).empty());
    }
  }
}

TEST(CommonRoad, LeftTurnGetsLeftCommand) {
  const auto scenes = CutScenes(ReadCommonRoad(kIntersection));
  int left = 0, turning = 0;
  for (const auto& s : scenes) {
    if (s.provenance.ego_id != "2004") continue;
    ++turning;
    const double turn = s.ego.future.back().pose.heading;
    if (turn > 1.0) {
      EXPECT_EQ(s.route.command, Command::kLeft) << s.id;
    }
    left += s.route.command == Command::kLeft;
  }
  for (const auto& s : scenes) {
    if (s.provenance.ego_id == "2001") {
      EXPECT_EQ(s.route.command, Command::kStraight) << s.id;
    }
  }
  EXPECT_GT(turning, 0);
  EXPECT_GT(left, 0);
}

TEST(CommonRoad, BoxCentresLieInTheDrivableArea) {
  DatasetInfo info;
  for (const auto& file : {kFreeway, kIntersection, kOld})
    for (const auto& s : CutScenes(ReadCommonRoad(file))) info.Add(s);
  const double share = static_cast<double>(info.centres_inside) / static_cast<double>(info.centres_total);
  std::cout << "box centres inside the drivable area: " << 100 * share << "% of " << info.centres_total << "\n";
  EXPECT_GT(share, 0.999);
  // The few outside are vehicles whose first recorded centre lies exactly on the map's outer edge (the fixture
  // spawns them at the end of a lanelet), where shapely-style `contains` counts the boundary as outside.
  EXPECT_GT(static_cast<double>(info.ego_centres_inside) / static_cast<double>(info.ego_centres_total), 0.999);
}

TEST(CommonRoad, TruncatedXmlIsRefused) {
  const std::string xml = ReadFile(kFreeway);
  const std::string e = ErrorOf(xml.substr(0, xml.size() / 3));
  EXPECT_NE(e.find("bad.xml: malformed XML"), std::string::npos) << e;
}

TEST(CommonRoad, MalformedXmlIsRefused) {
  EXPECT_NE(ErrorOf("<commonRoad><lanelet id=\"1\"></commonRoad>").find("malformed XML"), std::string::npos);
  EXPECT_NE(ErrorOf("<other/>").find("no <commonRoad> root"), std::string::npos);
  EXPECT_NE(ErrorOf("").find("malformed XML"), std::string::npos);
}

TEST(CommonRoad, UnknownVersionIsRefused) {
  const std::string xml = ReadFile(kFreeway);
  const std::string e = ErrorOf(Replace(xml, "commonRoadVersion=\"2020a\"", "commonRoadVersion=\"2025x\""));
  EXPECT_NE(e.find("unsupported commonRoadVersion '2025x'"), std::string::npos) << e;
}

TEST(CommonRoad, MissingFieldIsNamed) {
  const std::string xml = ReadFile(kFreeway);
  const auto from = xml.find("<dynamicObstacle id=\"1000\">");
  ASSERT_NE(from, std::string::npos);
  std::string bad = xml;
  const auto o = bad.find("<orientation>", from), oe = bad.find("</orientation>", from);
  bad.erase(o, oe + std::string("</orientation>").size() - o);
  const std::string e = ErrorOf(bad);
  EXPECT_NE(e.find("dynamicObstacle 1000/initialState: missing <orientation>"), std::string::npos) << e;
  std::string no_width = xml;
  const auto w = no_width.find("<width>");
  no_width.erase(w, no_width.find("</width>", w) + 8 - w);
  const std::string e2 = ErrorOf(no_width);
  EXPECT_NE(e2.find("missing <width>"), std::string::npos) << e2;
}

TEST(CommonRoad, NaNIsRefused) {
  const std::string xml = ReadFile(kFreeway);
  const auto from = xml.find("<dynamicObstacle id=\"1003\">");
  std::string bad = xml;
  const auto x = bad.find("<x>", from);
  bad.replace(x, bad.find("</x>", x) - x, "<x>nan");
  const std::string e = ErrorOf(bad);
  EXPECT_NE(e.find("dynamicObstacle 1003/initialState/position/point/x: not a finite number"), std::string::npos) << e;
  const std::string e2 = ErrorOf(Replace(xml, "<length>", "<length>abc"));
  EXPECT_NE(e2.find("is not a number"), std::string::npos) << e2;
}

TEST(CommonRoad, DegenerateLaneletIsRefused) {
  const std::string xml = ReadFile(kIntersection);
  // Collapse the right bound of lanelet 1 onto its left bound: zero area.
  const auto l = xml.find("<lanelet id=\"1\">");
  const auto lb = xml.find("<leftBound>", l), lbe = xml.find("</leftBound>", l);
  const auto rb = xml.find("<rightBound>", l), rbe = xml.find("</rightBound>", l);
  std::string left_points = xml.substr(lb + 11, lbe - lb - 11);
  std::string bad = xml.substr(0, rb + 12) + left_points + xml.substr(rbe);
  const std::string e = ErrorOf(bad);
  EXPECT_NE(e.find("lanelet 1: degenerate lanelet polygon"), std::string::npos) << e;
}

TEST(CommonRoad, MissingFileIsAnError) {
  EXPECT_THROW((void)ReadCommonRoad("/nonexistent/file.xml"), Error);
}

TEST(CommonRoad, CutOptionsAreValidated) {
  const auto rec = ReadCommonRoad(kOld);
  CutOptions bad;
  bad.stride = 0;
  EXPECT_THROW((void)CutScenes(rec, bad), Error);
  CutOptions few;
  few.max_scenes = 3;
  EXPECT_EQ(CutScenes(rec, few).size(), 3u);
  CutOptions dense;
  dense.stride = 0.5;
  EXPECT_GT(CutScenes(rec, dense).size(), CutScenes(rec).size());
}

}  // namespace
}  // namespace rewam
