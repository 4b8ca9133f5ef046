// Tests of the synthetic scene generator (core/include/rewam/core/synthetic.h).
#include <gtest/gtest.h>

#include <set>

#include "rewam/core/error.h"
#include "rewam/core/scene_io.h"
#include "rewam/core/synthetic.h"

namespace rewam {
namespace {

std::vector<Scene> MakeScenes(SyntheticFamily family, std::uint64_t seed, int count) {
  GeneratorOptions options;
  options.seed = seed;
  options.family = family;
  SceneGenerator gen(options);
  std::vector<Scene> out;
  for (int k = 0; k < count; ++k) out.push_back(gen.Generate(k));
  return out;
}

TEST(SyntheticTest, SameSeedGivesIdenticalBytes) {
  GeneratorOptions options;
  options.seed = 42;
  SceneGenerator a(options), b(options);
  for (int k = 0; k < 12; ++k) EXPECT_EQ(SceneToJson(a.Generate(k)), SceneToJson(b.Generate(k))) << "scene " << k;
}

TEST(SyntheticTest, SceneDoesNotDependOnWhatWasGeneratedBefore) {
  GeneratorOptions options;
  options.seed = 9;
  SceneGenerator sequential(options), direct(options);
  std::string fifth;
  for (int k = 0; k <= 5; ++k) fifth = SceneToJson(sequential.Generate(k));
  EXPECT_EQ(fifth, SceneToJson(direct.Generate(5)));
}

TEST(SyntheticTest, DifferentSeedsGiveDifferentScenes) {
  GeneratorOptions a_opt, b_opt;
  a_opt.seed = 1;
  b_opt.seed = 2;
  SceneGenerator a(a_opt), b(b_opt);
  const Scene sa = a.Generate(0), sb = b.Generate(0);
  EXPECT_NE(sa.id, sb.id);
  Scene sb_renamed = sb;
  sb_renamed.id = sa.id;
  EXPECT_NE(SceneToJson(sa), SceneToJson(sb_renamed));
}

TEST(SyntheticTest, ParsesFamilyNames) {
  for (SyntheticFamily f : AllSyntheticFamilies()) EXPECT_EQ(ParseSyntheticFamily(ToString(f)), f);
  EXPECT_THROW((void)ParseSyntheticFamily("roundabout"), Error);
}

class FamilyTest : public ::testing::TestWithParam<SyntheticFamily> {};

TEST_P(FamilyTest, ScenesAreValidAndRoundTrip) {
  for (const Scene& s : MakeScenes(GetParam(), 5, 6)) {
    EXPECT_TRUE(ValidateScene(s).empty()) << ValidateScene(s).front();
    EXPECT_EQ(s.provenance.family, ToString(GetParam()));
    ASSERT_EQ(s.ego.history.size(), 4u);
    EXPECT_DOUBLE_EQ(s.ego.history.front().t, -1.5);
    ASSERT_EQ(s.ego.future.size(), 50u);
    EXPECT_NEAR(s.ego.future.front().t, 0.1, 1e-12);
    EXPECT_NEAR(s.ego.future.back().t, 5.0, 1e-12);
    EXPECT_FALSE(s.agents.empty());
    for (const Agent& a : s.agents) {
      EXPECT_TRUE(a.PresentAtZero()) << a.id;
      EXPECT_EQ(a.future.size(), 50u) << a.id;
    }
    for (size_t i = 1; i < s.agents.size(); ++i)  // nearest first
      EXPECT_LE(s.agents[i - 1].history.back().pose.Position().norm(),
                s.agents[i].history.back().pose.Position().norm());
    EXPECT_FALSE(s.route.lane_ids.empty());
    EXPECT_FALSE(s.map.areas.empty());
    // The map reaches at least 100 m around the ego.
    Eigen::AlignedBox2d bounds;
    for (const MapArea& a : s.map.areas) bounds.extend(a.polygon.Bounds());
    EXPECT_GE(bounds.max().x(), 100.0);
    EXPECT_LE(bounds.min().x(), -100.0);
    const Scene back = SceneFromJson(SceneToJson(s));
    EXPECT_EQ(SceneToJson(back), SceneToJson(s));
  }
}

// Checks collisions and the drivable area directly with rewam::Polygon, independently of CheckPhysicalSanity.
TEST_P(FamilyTest, ExpertsAreCollisionFreeAndInTheDrivableArea) {
  for (const Scene& s : MakeScenes(GetParam(), 11, 6)) {
    EXPECT_TRUE(CheckPhysicalSanity(s).ok) << CheckPhysicalSanity(s).detail;
    std::vector<ObjectState> ego = s.ego.history;
    ego.insert(ego.end(), s.ego.future.begin(), s.ego.future.end());
    for (size_t k = 0; k < ego.size(); ++k) {
      const Polygon ego_box = Polygon::FromBox(s.ego.vehicle.BoxAt(ego[k].pose));
      for (const Vec2& c : s.ego.vehicle.BoxAt(ego[k].pose).Corners())
        EXPECT_TRUE(s.map.InDrivableArea(c)) << s.id << " ego at t=" << ego[k].t;
      std::vector<Polygon> boxes;
      for (const Agent& a : s.agents) {
        std::vector<ObjectState> st = a.history;
        st.insert(st.end(), a.future.begin(), a.future.end());
        ASSERT_EQ(st.size(), ego.size());
        ASSERT_NEAR(st[k].t, ego[k].t, 1e-9);
        boxes.push_back(Polygon::FromBox(a.BoxAt(st[k])));
        EXPECT_FALSE(ego_box.Intersects(boxes.back())) << s.id << " ego and " << a.id << " at t=" << ego[k].t;
        if (a.type == AgentType::kVehicle) {
          for (const Vec2& c : a.BoxAt(st[k]).Corners())
            EXPECT_TRUE(s.map.InDrivableArea(c)) << s.id << " " << a.id << " at t=" << ego[k].t;
        }
      }
      for (size_t i = 0; i < boxes.size(); ++i)
        for (size_t j = i + 1; j < boxes.size(); ++j)
          EXPECT_FALSE(boxes[i].Intersects(boxes[j])) << s.id << " agents " << i << ", " << j << " at t=" << ego[k].t;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(AllFamilies, FamilyTest, ::testing::ValuesIn(AllSyntheticFamilies()),
                         [](const ::testing::TestParamInfo<SyntheticFamily>& p) { return std::string(ToString(p.param)); });

TEST(SyntheticTest, WhoGoesFirstVariesAtTheSameLayout) {
  std::set<std::string> first;
  for (const Scene& s : MakeScenes(SyntheticFamily::kUnprotectedLeft, 3, 40)) {
    const std::string f = s.provenance.tags.at("first_at_conflicts");
    first.insert(f.substr(0, f.find(',')) == "ego" ? "ego" : f == "none" ? "none" : "other");
  }
  EXPECT_TRUE(first.count("ego")) << "the ego never went first";
  EXPECT_TRUE(first.count("other")) << "the ego never yielded";
}

TEST(SyntheticTest, ExpertsRespondToOthers) {
  // Some egos must slow down markedly at a narrow road (yielding) and some must not.
  int slowed = 0, kept = 0;
  for (const Scene& s : MakeScenes(SyntheticFamily::kNarrowRoad, 4, 30)) {
    double vmin = s.ego.speed;
    for (const auto& st : s.ego.future) vmin = std::min(vmin, st.Speed());
    (vmin < 0.5 * s.ego.speed ? slowed : kept)++;
  }
  EXPECT_GT(slowed, 0);
  EXPECT_GT(kept, 0);
}

// The sanity check itself must be able to fail.
TEST(SyntheticTest, SanityCheckDetectsCollisionsLeavingTheRoadAndHarshMotion) {
  const Scene base = MakeScenes(SyntheticFamily::kCarFollowing, 2, 1).front();
  ASSERT_TRUE(CheckPhysicalSanity(base).ok);
  {
    Scene s = base;
    s.agents.front().future[9].pose = s.ego.future[9].pose;  // agent on top of the ego at t = 1.0
    const SanityResult r = CheckPhysicalSanity(s);
    EXPECT_FALSE(r.ok);
    EXPECT_EQ(r.reason, DropReason::kCollision);
  }
  {
    Scene s = base;
    for (auto& st : s.ego.future) st.pose.y += 50.0;  // far off the road, keeping the motion smooth
    s.agents.clear();
    const SanityResult r = CheckPhysicalSanity(s);
    EXPECT_FALSE(r.ok);
    EXPECT_EQ(r.reason, DropReason::kOffDrivableArea);
  }
  {
    Scene s = base;
    s.agents.clear();
    for (size_t k = 20; k < s.ego.future.size(); ++k) s.ego.future[k].vx *= 0.5;  // a jump in speed
    const SanityResult r = CheckPhysicalSanity(s);
    EXPECT_FALSE(r.ok);
    EXPECT_EQ(r.reason, DropReason::kComfort);
  }
}

TEST(SyntheticTest, StatsCountScenesAndAttempts) {
  GeneratorOptions options;
  options.seed = 8;
  SceneGenerator gen(options);
  for (int k = 0; k < 30; ++k) (void)gen.Generate(k);
  const GeneratorStats& st = gen.Stats();
  EXPECT_EQ(st.generated, 30);
  EXPECT_EQ(st.attempts, st.generated + st.TotalDropped());
  std::int64_t per_family = 0;
  for (auto n : st.per_family) per_family += n;
  EXPECT_EQ(per_family, 30);
}

TEST(SyntheticTest, RejectsBadOptions) {
  GeneratorOptions options;
  options.mix.weights = {};
  EXPECT_THROW(SceneGenerator{options}, Error);
  options = {};
  options.max_attempts = 0;
  EXPECT_THROW(SceneGenerator{options}, Error);
}

}  // namespace
}  // namespace rewam

namespace rewam {
namespace {

// The committed sample must be exactly what this build generates (same seed, same bytes across builds).
// Refresh it with the command in data/synthetic/README.md when the generator changes on purpose.
TEST(SyntheticTest, CommittedSampleIsReproduced) {
  const std::vector<Scene> sample = ReadScenes(std::string(REWAM_SOURCE_DIR) + "/data/synthetic/sample.jsonl");
  ASSERT_EQ(sample.size(), 24u);
  size_t k = 0;
  for (SyntheticFamily f : AllSyntheticFamilies()) {
    const auto made = MakeScenes(f, 0, 4);
    for (const Scene& s : made) {
      ASSERT_LT(k, sample.size());
      EXPECT_EQ(SceneToJson(sample[k]), SceneToJson(s)) << "scene " << sample[k].id;
      ++k;
    }
  }
}

}  // namespace
}  // namespace rewam
