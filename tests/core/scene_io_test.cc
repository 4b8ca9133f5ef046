#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "rewam/core/error.h"
#include "test_util.h"
#include "rewam/core/scene_io.h"
#include "test_scenes.h"

namespace rewam {
namespace {

std::string ErrorOf(const std::string& text) {
  return testing::ErrorMessage([&] { (void)SceneFromJson(text, "input.jsonl:1"); });
}

using testing::Replace;

TEST(SceneJson, RoundTripIsLossless) {
  Scene s = testing::MakeStraightRoadScene();
  s.ego.history[1].pose.x = 0.1 + 0.2;  // a double with a long expansion
  s.ego.future[3].pose.heading = 1.0 / 3.0;
  s.agents[0].future[7].acceleration = -1.2345678901234567;
  const std::string a = SceneToJson(s);
  const Scene back = SceneFromJson(a);
  EXPECT_EQ(SceneToJson(back), a);
  EXPECT_EQ(back.ego.history[1].pose.x, s.ego.history[1].pose.x);  // bit-exact
  EXPECT_EQ(back.ego.future[3].pose.heading, s.ego.future[3].pose.heading);
  EXPECT_EQ(back.agents[0].future[7].acceleration, s.agents[0].future[7].acceleration);
  EXPECT_TRUE(std::isnan(back.ego.future[0].acceleration));  // unknown stays unknown
  EXPECT_EQ(back.provenance.tags.at("note"), "hand-made");
  EXPECT_EQ(back.map.lanes[0].left->id, "lane1");
  EXPECT_EQ(back.route.command, Command::kStraight);
  EXPECT_DOUBLE_EQ(back.map.areas[0].polygon.Area(), 200.0 * 7.0);
}

TEST(SceneJson, DatasetFileRoundTrip) {
  const auto dir = std::filesystem::temp_directory_path() / "rewam_scene_io_test";
  std::filesystem::create_directories(dir);
  const std::string path = (dir / "d.jsonl").string();
  std::vector<Scene> scenes{testing::MakeStraightRoadScene(), testing::MakeStraightRoadScene()};
  scenes[1].id = "second";
  WriteScenes(path, scenes);
  const auto back = ReadScenes(path);
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back[1].id, "second");
  EXPECT_EQ(ReadScene(path, "second").id, "second");
  EXPECT_THROW((void)ReadScene(path, "missing"), Error);
  EXPECT_FALSE(std::filesystem::exists(path + ".tmp"));
}

TEST(SceneJson, TruncatedJsonIsRefused) {
  const std::string good = SceneToJson(testing::MakeStraightRoadScene());
  const std::string e = ErrorOf(good.substr(0, good.size() / 2));
  EXPECT_NE(e.find("input.jsonl:1"), std::string::npos) << e;
  EXPECT_NE(e.find("malformed JSON"), std::string::npos) << e;
}

TEST(SceneJson, MalformedJsonIsRefused) {
  EXPECT_NE(ErrorOf("{\"schema\": \"rewam.scene\", \"version\": 1,, }").find("malformed JSON"), std::string::npos);
  EXPECT_NE(ErrorOf("[1, 2, 3]").find("must be a JSON object"), std::string::npos);
}

TEST(SceneJson, MissingFieldIsNamed) {
  const std::string good = SceneToJson(testing::MakeStraightRoadScene());
  const std::string e = ErrorOf(Replace(good, "\"speed\":", "\"speeed\":"));
  EXPECT_NE(e.find("scene 'test/straight'"), std::string::npos) << e;
  EXPECT_NE(e.find("ego.speed: missing field"), std::string::npos) << e;
}

TEST(SceneJson, NaNIsRefusedWithTheField) {
  Scene s = testing::MakeStraightRoadScene();
  s.agents[0].history[2].pose.y = std::nan("");
  const std::string e = ErrorOf(SceneToJson(s));  // NaN is written as null
  EXPECT_NE(e.find("agents[0].history[2][2]: not a finite number"), std::string::npos) << e;
  const std::string e2 = ErrorOf(Replace(SceneToJson(testing::MakeStraightRoadScene()), "\"speed\":10.0", "\"speed\":NaN"));
  EXPECT_NE(e2.find("malformed JSON"), std::string::npos) << e2;
}

TEST(SceneJson, OverflowingAndImplausibleNumbersAreRefusedWithTheField) {
  const std::string text = SceneToJson(testing::MakeStraightRoadScene());
  const std::string e = ErrorOf(Replace(text, "\"speed\":10.0", "\"speed\":1e309"));
  EXPECT_NE(e.find("malformed JSON"), std::string::npos) << e;
  const std::string e2 = ErrorOf(Replace(text, "\"speed\":10.0", "\"speed\":1e308"));
  EXPECT_NE(e2.find("ego.speed: magnitude 1e+308 exceeds 200 m/s"), std::string::npos) << e2;
  Scene far = testing::MakeStraightRoadScene();
  far.agents[0].history[1].pose.x = 1e300;
  const std::string e3 = ErrorOf(SceneToJson(far));
  EXPECT_NE(e3.find("agents[0].history[1]"), std::string::npos) << e3;
  EXPECT_NE(e3.find("exceeds 1e+07 m"), std::string::npos) << e3;
  // A drivable-area polygon near 1e300 (Boost.Geometry's numeric cast threw) or 9.2e18 (its determinant overflowed).
  for (const double big : {1e300, 9.2e18}) {
    nlohmann::json j = nlohmann::json::parse(SceneToJson(testing::MakeStraightRoadScene()));
    j["map"]["areas"][0]["polygon"][1] = {big, big};
    const std::string e4 = ErrorOf(j.dump());
    EXPECT_NE(e4.find("map.areas[0]"), std::string::npos) << e4;
    EXPECT_NE(e4.find("has a coordinate beyond 1e9"), std::string::npos) << e4;
  }
}

TEST(SceneJson, UnknownSchemaVersionIsRefused) {
  const std::string good = SceneToJson(testing::MakeStraightRoadScene());
  const std::string e = ErrorOf(Replace(good, "\"version\":1", "\"version\":7"));
  EXPECT_NE(e.find("version: unknown schema version 7"), std::string::npos) << e;
  const std::string e2 = ErrorOf(Replace(good, "\"schema\":\"rewam.scene\"", "\"schema\":\"other\""));
  EXPECT_NE(e2.find("schema: expected \"rewam.scene\""), std::string::npos) << e2;
}

TEST(SceneJson, DegeneratePolygonIsRefused) {
  const std::string good = SceneToJson(testing::MakeStraightRoadScene());
  // Swap two vertices of the roadblock: a bow tie.
  const std::string bad = Replace(good, "[[-50.0,-1.75],[150.0,-1.75],[150.0,5.25],[-50.0,5.25]]",
                                  "[[-50.0,-1.75],[150.0,5.25],[150.0,-1.75],[-50.0,5.25]]");
  const std::string e = ErrorOf(bad);
  EXPECT_NE(e.find("map.areas[0].polygon"), std::string::npos) << e;
  EXPECT_NE(e.find("degenerate polygon"), std::string::npos) << e;
  const std::string e2 = ErrorOf(Replace(good, "[[-50.0,-1.75],[150.0,-1.75],[150.0,5.25],[-50.0,5.25]]",
                                         "[[-50.0,-1.75],[150.0,-1.75]]"));
  EXPECT_NE(e2.find("fewer than 3"), std::string::npos) << e2;
}

TEST(SceneJson, SemanticErrorsNameTheField) {
  Scene s = testing::MakeStraightRoadScene();
  s.route.lane_ids.push_back("nowhere");
  const std::string e = ErrorOf(SceneToJson(s));
  EXPECT_NE(e.find("route.lane_ids[1]: lane 'nowhere' is not in the map"), std::string::npos) << e;
  Scene t = testing::MakeStraightRoadScene();
  t.agents[0].width = -1;
  EXPECT_NE(ErrorOf(SceneToJson(t)).find("agents[0].width"), std::string::npos);
  Scene u = testing::MakeStraightRoadScene();
  u.ego.history.back().pose.x = 3.0;
  EXPECT_NE(ErrorOf(SceneToJson(u)).find("scene origin"), std::string::npos);
}

TEST(SceneJson, BadLineInDatasetNamesTheLine) {
  const auto dir = std::filesystem::temp_directory_path() / "rewam_scene_io_test";
  std::filesystem::create_directories(dir);
  const std::string path = (dir / "bad.jsonl").string();
  {
    std::ofstream out(path);
    out << SceneToJson(testing::MakeStraightRoadScene()) << "\n\n{not json\n";
  }
  try {
    (void)ReadScenes(path);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("bad.jsonl:3"), std::string::npos) << e.what();
  }
  EXPECT_THROW((void)ReadScenes((dir / "does-not-exist.jsonl").string()), Error);
}

}  // namespace
}  // namespace rewam
