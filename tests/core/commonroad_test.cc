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

// Well-formed UTF-8 (2-, 3- and 4-byte sequences) reads; a stray continuation byte, an overlong form, a surrogate, a
// code point above U+10FFFF and a sequence cut short are refused at their byte offset.
TEST(CommonRoad, OnlyUtf8IsRead) {
  const std::string xml = ReadFile(kFreeway);
  const std::string key = "benchmarkID=\"";
  const size_t at = xml.find(key);
  ASSERT_NE(at, std::string::npos);
  const size_t offset = at + key.size();  // where the inserted bytes start
  const auto with = [&](const std::string& bytes) { return xml.substr(0, offset) + bytes + xml.substr(offset); };
  EXPECT_NO_THROW((void)ParseCommonRoad(with("M\xC3\xBCnchen-\xE2\x82\xAC-\xF0\x9F\x9A\x97-"), "ok.xml"));
  for (const std::string bad : {"\x80", "\xC0\xAF", "\xED\xA0\x80", "\xF4\x90\x80\x80", "\xE2\x82"}) {
    const std::string e = ErrorOf(with(bad + "x"));
    EXPECT_NE(e.find("bad.xml: not valid UTF-8 at byte " + std::to_string(offset)), std::string::npos) << e;
  }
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
  EXPECT_NE(e.find("lanelet 1: lanelet polygon (left bound + reversed right bound) is zero area and its bounds "
                   "enclose no area"),
            std::string::npos)
      << e;
}

// A minimal recording: lanelet 7 is lanelet 52814 of NGSIM's USA_Peach-1_1_T-1.xml (its bounds step 0.02 m
// forward, then fold back 3.9 m: the outline crosses itself), lanelet 8 a plain rectangle.
std::string FoldedLaneletXml(const std::string& obstacles = "") {
  auto bound = [](const char* tag, std::vector<Vec2> pts) {
    std::string b = std::string("<") + tag + ">";
    for (const auto& p : pts)
      b += "<point><x>" + std::to_string(p.x()) + "</x><y>" + std::to_string(p.y()) + "</y></point>";
    return b + "</" + tag + ">";
  };
  return "<commonRoad commonRoadVersion=\"2020a\" benchmarkID=\"USA_Test-1_1_T-1\" timeStepSize=\"0.1\">"
         "<lanelet id=\"7\">" +
         bound("leftBound", {{5.5552, -10.4922}, {5.516, -10.4717}, {5.8158, -14.3897}}) +
         bound("rightBound", {{2.4598, -10.6271}, {2.4157, -10.4822}, {2.7131, -14.4633}}) +
         "</lanelet><lanelet id=\"8\">" + bound("leftBound", {{0, 3}, {50, 3}}) +
         bound("rightBound", {{0, 0}, {50, 0}}) + "</lanelet>" + obstacles + "</commonRoad>";
}

TEST(CommonRoad, SelfIntersectingLaneletIsRepairedWithAWarning) {
  const auto rec = ParseCommonRoad(FoldedLaneletXml(), "folded.xml");
  ASSERT_EQ(rec.lanelets.size(), 2u);
  ASSERT_EQ(rec.warnings.size(), 1u);
  EXPECT_NE(rec.warnings[0].find("folded.xml: lanelet 7: polygon (left bound + reversed right bound) is "
                                 "self-intersecting; repaired"),
            std::string::npos)
      << rec.warnings[0];
  const CrLanelet& l = rec.lanelets[0];
  EXPECT_EQ(l.defect, "self-intersecting");
  ASSERT_FALSE(l.area.empty());
  double area = 0;
  for (const auto& p : l.area) {
    EXPECT_EQ(RingDefect(p.Ring()), "");
    area += p.Area();
  }
  // The 3.9 m fold between the bounds (about 3.1 m apart) and the 0.02 m step's sliver.
  EXPECT_NEAR(area, 12.26, 0.05);
  EXPECT_TRUE(l.area.front().Covers({4.0, -12.5}));
  EXPECT_FALSE(l.area.front().Covers({4.0, -9.0}));
  EXPECT_TRUE(rec.lanelets[1].defect.empty());
  EXPECT_TRUE(rec.lanelets[1].area.empty());
}

TEST(CommonRoad, RepairedLaneletsAreNamedInScenesAndCountedByInfo) {
  // One car driving along lanelet 8 for 7 s, next to the folded lanelet 7.
  std::string car = "<dynamicObstacle id=\"100\"><type>car</type><shape><rectangle><length>4.5</length>"
                    "<width>1.8</width></rectangle></shape>";
  for (int k = 0; k <= 70; ++k) {
    const std::string tag = k == 0 ? "initialState" : "state";
    if (k == 1) car += "<trajectory>";
    car += "<" + tag + "><position><point><x>" + std::to_string(5.0 + 0.5 * k) + "</x><y>1.5</y></point></position>" +
           "<orientation><exact>0</exact></orientation><time><exact>" + std::to_string(k) + "</exact></time>" +
           "<velocity><exact>5</exact></velocity></" + tag + ">";
  }
  car += "</trajectory></dynamicObstacle>";
  const auto rec = ParseCommonRoad(FoldedLaneletXml(car), "folded.xml");
  CutReport report;
  const auto scenes = CutScenes(rec, {}, &report);
  ASSERT_FALSE(scenes.empty()) << report.no_scene_reason;
  EXPECT_EQ(report.no_scene_reason, "");
  DatasetInfo info;
  for (const auto& s : scenes) {
    ASSERT_TRUE(s.provenance.tags.count("repaired_lanelets")) << s.id;
    EXPECT_EQ(s.provenance.tags.at("repaired_lanelets"), "7");
    EXPECT_TRUE(ValidateScene(s).empty());
    bool repaired_area = false;
    for (const auto& a : s.map.areas) repaired_area = repaired_area || a.id == "lanelet-7";
    EXPECT_TRUE(repaired_area) << s.id;
    info.Add(s);
  }
  EXPECT_NE(info.Report().find("map repairs: 1 lanelets of 1 recordings repaired at import"), std::string::npos)
      << info.Report();
}

TEST(CommonRoad, NoSceneSaysWhy) {
  const auto full = ReadCommonRoad(kOld);
  CommonRoadRecording shortened = full;
  for (auto& ob : shortened.obstacles)
    if (ob.states.size() > 30) ob.states.resize(30);
  CutReport report;
  EXPECT_TRUE(CutScenes(shortened, {}, &report).empty());
  EXPECT_NE(report.no_scene_reason.find("the recording spans 2.9 s (steps 0..29), shorter than 1.5 s of history + "
                                        "4.0 s of future"),
            std::string::npos)
      << report.no_scene_reason;
  CommonRoadRecording empty = full;
  empty.obstacles.clear();
  EXPECT_TRUE(CutScenes(empty, {}, &report).empty());
  EXPECT_NE(report.no_scene_reason.find("no dynamic obstacles"), std::string::npos) << report.no_scene_reason;
  // Long recording, short tracks: each vehicle keeps a 2 s window of its own.
  CommonRoadRecording staggered = full;
  for (size_t i = 0; i < staggered.obstacles.size(); ++i) {
    auto& st = staggered.obstacles[i].states;
    const size_t from = std::min(st.size() - 1, 20 * i);
    st = std::vector<CrState>(st.begin() + static_cast<long>(from),
                              st.begin() + static_cast<long>(std::min(st.size(), from + 20)));
  }
  if (staggered.obstacles.size() >= 4) {
    EXPECT_TRUE(CutScenes(staggered, {}, &report).empty());
    EXPECT_NE(report.no_scene_reason.find("the longest track is 1.9 s"), std::string::npos) << report.no_scene_reason;
  }
}

TEST(CommonRoad, BadTimesAreRefusedNamingTheState) {
  const std::string xml = ReadFile(kFreeway);
  const auto from = xml.find("<dynamicObstacle id=\"1000\">");
  ASSERT_NE(from, std::string::npos);
  // The first trajectory state's time becomes absurd (the cutter would walk to it), then out of order.
  const auto t = xml.find("<time>", xml.find("<trajectory>", from));
  const auto te = xml.find("</time>", t);
  std::string huge = xml;
  huge.replace(t, te - t, "<time><exact>1e15</exact>");
  const std::string e = ErrorOf(huge);
  EXPECT_NE(e.find("dynamicObstacle 1000/trajectory/state[0]/time/exact: time step 1000000000000000 is outside"),
            std::string::npos)
      << e;
  std::string twice = xml;  // the initial state is at step 0
  twice.replace(t, te - t, "<time><exact>0</exact>");
  const std::string e2 = ErrorOf(twice);
  EXPECT_NE(e2.find("dynamicObstacle 1000: two states at time step 0"), std::string::npos) << e2;
  std::string back = xml;  // step 5, then step 2
  back.replace(t, te - t, "<time><exact>5</exact>");
  const std::string e3 = ErrorOf(back);
  EXPECT_NE(e3.find("dynamicObstacle 1000/trajectory/state[1]/time: time step 2 follows time step 5: states must "
                    "be in increasing time order"),
            std::string::npos)
      << e3;
}

TEST(CommonRoad, ImplausibleMagnitudesAndDuplicateObstaclesAreRefused) {
  const std::string xml = ReadFile(kFreeway);
  const auto from = xml.find("<dynamicObstacle id=\"1003\">");
  ASSERT_NE(from, std::string::npos);
  std::string far = xml;
  const auto x = far.find("<x>", from);
  far.replace(x, far.find("</x>", x) - x, "<x>1e300");
  const std::string e = ErrorOf(far);
  EXPECT_NE(e.find("dynamicObstacle 1003/initialState/position/point/x: magnitude 1e300 exceeds 1e+07 m"),
            std::string::npos)
      << e;
  std::string fast = xml;
  const auto v = fast.find("<velocity>", from);
  fast.replace(v, fast.find("</velocity>", v) - v, "<velocity><exact>1e308</exact>");
  EXPECT_NE(ErrorOf(fast).find("dynamicObstacle 1003/initialState/velocity: magnitude exceeds 200 m/s"),
            std::string::npos)
      << ErrorOf(fast);
  const std::string twice = Replace(xml, "<dynamicObstacle id=\"1003\">", "<dynamicObstacle id=\"1000\">");
  EXPECT_NE(ErrorOf(twice).find("dynamicObstacle 1000: duplicate obstacle id"), std::string::npos) << ErrorOf(twice);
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
