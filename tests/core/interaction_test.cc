// Tests of the interaction-intensity score (core/include/rewam/core/interaction.h).
#include "rewam/core/interaction.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#include "rewam/core/synthetic.h"

namespace rewam {
namespace {

std::vector<Scene> Mixed(std::uint64_t seed, int count) {
  GeneratorOptions options;
  options.seed = seed;
  SceneGenerator gen(options);
  std::vector<Scene> out;
  for (int k = 0; k < count; ++k) out.push_back(gen.Generate(k));
  return out;
}

ObjectState Moved(const Pose2& m, ObjectState s) {
  s.pose = Compose(m, s.pose);
  const Vec2 v = m.VectorToGlobal({s.vx, s.vy});
  s.vx = v.x();
  s.vy = v.y();
  return s;
}

Polyline Moved(const Pose2& m, const Polyline& line) {
  std::vector<Vec2> pts;
  for (const Vec2& p : line.Points()) pts.push_back(m.PointToGlobal(p));
  return Polyline(pts);
}

// Every coordinate of the scene, map included, moved by one rigid motion (the result is no longer in the ego
// frame; the score does not need it to be).
Scene Moved(const Pose2& m, Scene s) {
  for (auto& st : s.ego.history) st = Moved(m, st);
  for (auto& st : s.ego.future) st = Moved(m, st);
  for (auto& a : s.agents) {
    for (auto& st : a.history) st = Moved(m, st);
    for (auto& st : a.future) st = Moved(m, st);
  }
  for (auto& l : s.map.lanes) {
    l.centerline = Moved(m, l.centerline);
    l.left_boundary = Moved(m, l.left_boundary);
    l.right_boundary = Moved(m, l.right_boundary);
  }
  for (auto& a : s.map.areas) {
    std::vector<Vec2> ring;
    for (const Vec2& p : a.polygon.Ring()) ring.push_back(m.PointToGlobal(p));
    a.polygon = Polygon(ring);
  }
  return s;
}

TEST(InteractionTest, GroupsFollowTheFixedThresholds) {
  EXPECT_EQ(GroupOf(0.0), InteractionGroup::kNone);
  EXPECT_EQ(GroupOf(0.1), InteractionGroup::kWeak);
  EXPECT_EQ(GroupOf(0.2), InteractionGroup::kMedium);
  EXPECT_EQ(GroupOf(0.4), InteractionGroup::kStrong);
  EXPECT_EQ(GroupOf(0.9), InteractionGroup::kCritical);
}

TEST(InteractionTest, InvariantToAgentOrder) {
  int nonzero = 0;
  for (Scene s : Mixed(21, 40)) {
    const InteractionScore a = ScoreInteraction(s);
    nonzero += a.score > 0;
    std::reverse(s.agents.begin(), s.agents.end());
    if (s.agents.size() > 2) std::rotate(s.agents.begin(), s.agents.begin() + 1, s.agents.end());
    const InteractionScore b = ScoreInteraction(s);
    EXPECT_EQ(a.score, b.score) << s.id;
    EXPECT_EQ(a.group, b.group) << s.id;
    EXPECT_EQ(a.strongest.agent_id, b.strongest.agent_id) << s.id;
  }
  EXPECT_GT(nonzero, 5);  // the test must see interacting scenes
}

TEST(InteractionTest, InvariantToARigidMotionOfTheWholeScene) {
  int nonzero = 0;
  const std::vector<Pose2> motions = {{120.0, -35.0, 2.1}, {-4000.0, 2500.0, -0.7}, {0.0, 0.0, 3.14159}};
  for (const Scene& s : Mixed(22, 40)) {
    const InteractionScore a = ScoreInteraction(s);
    nonzero += a.score > 0;
    for (const Pose2& m : motions) {
      const InteractionScore b = ScoreInteraction(Moved(m, s));
      EXPECT_NEAR(a.score, b.score, 1e-9) << s.id;
      EXPECT_EQ(a.group, b.group) << s.id;
      EXPECT_EQ(a.strongest.agent_id, b.strongest.agent_id) << s.id;
      if (std::isfinite(a.strongest.pet)) {
        EXPECT_NEAR(a.strongest.pet, b.strongest.pet, 1e-9) << s.id;
      }
      EXPECT_EQ(std::isfinite(a.strongest.ttc), std::isfinite(b.strongest.ttc)) << s.id;
    }
  }
  EXPECT_GT(nonzero, 5);
}

TEST(InteractionTest, DeterministicAndCoversSeveralGroups) {
  const auto scenes = Mixed(23, 120);
  const IntensityTally t1 = TallyInteraction(scenes), t2 = TallyInteraction(scenes);
  EXPECT_EQ(t1.Counts(), t2.Counts());
  EXPECT_EQ(t1.Total(), 120);
  int groups = 0;
  for (auto c : t1.Counts()) groups += c > 0;
  EXPECT_GE(groups, 4) << t1.Format();
}

// Hand-made scenes with known answers.
Scene Straight(double ego_speed) {
  Scene s;
  s.id = "hand";
  for (double t : {-1.5, -1.0, -0.5, 0.0})
    s.ego.history.push_back({t, {ego_speed * t, 0.0, 0.0}, ego_speed, 0.0, 0.0});
  s.ego.speed = ego_speed;
  for (int k = 1; k <= 50; ++k) {
    const double t = 0.1 * k;
    s.ego.future.push_back({t, {ego_speed * t, 0.0, 0.0}, ego_speed, 0.0, 0.0});
  }
  return s;
}

Agent Track(const std::string& id, Pose2 start, Vec2 velocity) {
  Agent a;
  a.id = id;
  a.length = 4.5;
  a.width = 1.9;
  for (double t : {-1.5, -1.0, -0.5, 0.0})
    a.history.push_back({t,
                         {start.x + velocity.x() * t, start.y + velocity.y() * t, start.heading},
                         velocity.x(),
                         velocity.y()});
  for (int k = 1; k <= 50; ++k) {
    const double t = 0.1 * k;
    a.future.push_back({t,
                        {start.x + velocity.x() * t, start.y + velocity.y() * t, start.heading},
                        velocity.x(),
                        velocity.y()});
  }
  return a;
}

TEST(InteractionTest, FarAndParallelTrafficIsNone) {
  Scene s = Straight(10.0);
  s.agents.push_back(Track("far", {200.0, 80.0, 0.0}, {10.0, 0.0}));
  s.agents.push_back(Track("oncoming", {60.0, 3.5, 3.14159265}, {-10.0, 0.0}));  // passes in its own lane
  s.agents.push_back(Track("alongside", {0.0, -3.5, 0.0}, {10.0, 0.0}));
  const InteractionScore r = ScoreInteraction(s);
  EXPECT_EQ(r.group, InteractionGroup::kNone) << r.strongest.agent_id;
  EXPECT_EQ(r.score, 0.0);
}

TEST(InteractionTest, StoppedVehicleAheadIsCriticalAndCrossingIsSeen) {
  Scene s = Straight(10.0);
  s.agents.push_back(Track("stopped", {25.0, 0.0, 0.0}, {0.0, 0.0}));
  const InteractionScore r = ScoreInteraction(s);
  EXPECT_EQ(r.strongest.agent_id, "stopped");
  // Ego front bumper at 4.049 m, agent's back at 25 - 2.25 m: they touch after 1.87 s, seen at the 1.9 s
  // step.
  EXPECT_NEAR(r.strongest.ttc, 1.9, 1e-9);
  EXPECT_EQ(r.group, InteractionGroup::kCritical);

  Scene c = Straight(10.0);
  // Crosses the ego's path at x = 30 m, 1 s after the ego has been there.
  c.agents.push_back(Track("crossing", {31.5, -40.0, 1.5707963}, {0.0, 10.0}));
  const InteractionScore rc = ScoreInteraction(c);
  EXPECT_TRUE(std::isfinite(rc.strongest.pet));
  EXPECT_FALSE(rc.strongest.pet_aligned);
  EXPECT_GT(rc.score, 0.0);
  EXPECT_LT(rc.strongest.pet, 2.0);
}

TEST(InteractionTest, AlignedPetPartIsTheBentRamp) {
  EXPECT_EQ(AlignedPetPart(std::numeric_limits<double>::infinity()), 0.0);
  EXPECT_EQ(AlignedPetPart(2.5), 0.0);
  EXPECT_EQ(AlignedPetPart(2.0), 0.0);
  EXPECT_EQ(AlignedPetPart(2.0 - 2e-16), 0.0);  // a 2 s gap from times on a 0.1 s grid: no residue
  EXPECT_NEAR(AlignedPetPart(1.65), 0.35 / 1.7, 1e-12);  // above the knee: the ramp (0.3 s, 2.0 s)
  EXPECT_NEAR(AlignedPetPart(1.3), 0.7 / 1.7, 1e-12);
  EXPECT_NEAR(AlignedPetPart(0.9), 0.5 * (0.7 / 1.7 + 0.5), 1e-12);  // halfway between the knee and 0.5 s
  EXPECT_NEAR(AlignedPetPart(0.5), 0.5, 1e-12);
  EXPECT_NEAR(AlignedPetPart(0.4), 0.75, 1e-12);
  EXPECT_EQ(AlignedPetPart(0.3), 1.0);
  EXPECT_EQ(AlignedPetPart(0.0), 1.0);
  double last = 1.0;
  for (int k = 0; k <= 2500; ++k) {  // continuous and non-increasing
    const double p = AlignedPetPart(0.001 * k);
    EXPECT_LE(p, last + 1e-12) << 0.001 * k;
    EXPECT_LE(last - p, 0.003) << 0.001 * k;
    last = p;
  }
  // A gap alone is Critical only below 0.5 s; at 0.5 s it is the Strong / Critical cut point, which is Strong.
  EXPECT_EQ(GroupOf(AlignedPetPart(0.5)), InteractionGroup::kStrong);
  EXPECT_EQ(GroupOf(AlignedPetPart(0.45)), InteractionGroup::kCritical);
  EXPECT_EQ(GroupOf(0.15 + 1e-12), InteractionGroup::kWeak);  // on a cut point up to rounding: the lower group
  EXPECT_EQ(GroupOf(0.15 + 1e-6), InteractionGroup::kMedium);
}

TEST(InteractionTest, CarFollowingAtOrdinaryGapsIsStrongAndTailgatingCritical) {
  // Leader ahead in the ego's lane at the ego's speed: no TTC, DMIN = the gap; PET = the time gap.
  // Ego front bumper at 4.049 m from the rear axle; the leader's back is 2.25 m behind its centre.
  for (const auto& [gap_s, group] : {std::pair{1.05, InteractionGroup::kStrong},
                                     std::pair{0.75, InteractionGroup::kStrong},
                                     std::pair{0.35, InteractionGroup::kCritical}}) {
    Scene s = Straight(10.0);
    s.agents.push_back(Track("leader", {4.049 + 2.25 + 10.0 * gap_s, 0.0, 0.0}, {10.0, 0.0}));
    const InteractionScore r = ScoreInteraction(s);
    EXPECT_EQ(r.strongest.agent_id, "leader");
    EXPECT_TRUE(r.strongest.pet_aligned);
    EXPECT_NEAR(r.strongest.pet, gap_s, 0.051) << gap_s;
    EXPECT_FALSE(std::isfinite(r.strongest.ttc)) << gap_s;
    EXPECT_EQ(r.group, group) << gap_s << " s: score " << r.score;
  }
}

}  // namespace
}  // namespace rewam
