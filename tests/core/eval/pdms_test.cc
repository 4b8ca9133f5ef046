// Hand-computed cases for every PDMS sub-metric (pdms.md section 1) on small scenes built in code.
#include "rewam/core/eval/pdms.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "rewam/core/angles.h"
#include "rewam/core/error.h"
#include "rewam/core/eval/comfort.h"
#include "rewam/core/eval/planner.h"
#include "test_scenes.h"

namespace rewam::eval {
namespace {

using rewam::testing::AddAgent;
using rewam::testing::ConstantStates;
using rewam::testing::kLaneWidth;
using rewam::testing::StraightRoad;

struct Fixture {
  Scene scene;
  DrivableMap map;
  Observation obs;
  Centerline centerline;
  explicit Fixture(Scene s)
      : scene(std::move(s)),
        map(DrivableMap::FromScene(scene)),
        obs(LogReplayObservation(scene)),
        centerline(BuildCenterline(scene)) {}
  SubScores Score(const std::vector<EgoState>& states, const PdmsOptions& o = {}) const {
    return ScoreProposals({states}, obs, map, centerline.path, o).front();
  }
};

// ---- NC --------------------------------------------------------------------------------------------------

TEST(NoCollision, HeadOnCollisionIsAtFault) {
  Scene s = StraightRoad(10.0);
  AddAgent(s, "oncoming", AgentType::kVehicle, 40.0, 0.0, -10.0, kPi);
  const Fixture f(s);
  const SubScores r = f.Score(ConstantStates(10.0));
  // Ego front at 10 t + 4.049, agent rear at 40 - 10 t - 2.25: contact at t = 1.685 s (step 17).
  EXPECT_EQ(r.nc, 0.0);
  EXPECT_EQ(r.collision_step, 17);
  EXPECT_EQ(r.pdms, 0.0);
}

TEST(NoCollision, RearEndedWhileStoppedIsNotAtFault) {
  Scene s = StraightRoad(0.0);
  AddAgent(s, "follower", AgentType::kVehicle, -12.0, 0.0, 5.0);
  const Fixture f(s);
  const SubScores r = f.Score(ConstantStates(0.0));
  EXPECT_EQ(r.nc, 1.0);
  EXPECT_EQ(r.collision_step, -1);
  EXPECT_EQ(r.ttc, 1.0);  // a stopped ego never triggers TTC
}

TEST(NoCollision, RearEndedWhileMovingIsNotAtFault) {
  Scene s = StraightRoad(5.0);
  AddAgent(s, "fast_follower", AgentType::kVehicle, -12.0, 0.0, 12.0);
  const Fixture f(s);
  const SubScores r = f.Score(ConstantStates(5.0));
  EXPECT_EQ(r.nc, 1.0);  // the first contact is from behind: not at fault, the track is ignored for NC
  // TTC is NAVSIM's too: the log-replayed follower drives through the ego; the ego box projected 0.9 s ahead
  // then meets it at frame t + 9, where its centre is already ahead of the ego's rear axle at t (< 30
  // degrees).
  EXPECT_EQ(r.ttc, 0.0);
}

TEST(NoCollision, StaticObjectCostsHalf) {
  Scene s = StraightRoad(10.0);
  AddAgent(s, "cone", AgentType::kStaticObject, 25.0, 0.0, 0.0, 0.0, 0.5, 0.5);
  const Fixture f(s);
  const SubScores r = f.Score(ConstantStates(10.0));
  EXPECT_EQ(r.nc, 0.5);
  // EP includes NC in v1.1 (a single proposal: M = progress * 0.5 = 20 m > 5 m, EP = 1), PDMS halves.
  EXPECT_NEAR(r.pdms, 0.5 * (5.0 * r.ttc + 5.0 * r.ep + 2.0 * r.comfort) / 12.0, 1e-12);
}

TEST(NoCollision, StoppedVehicleAheadIsAtFault) {
  Scene s = StraightRoad(10.0);
  AddAgent(s, "parked", AgentType::kVehicle, 25.0, 0.0, 0.0);
  const Fixture f(s);
  EXPECT_EQ(f.Score(ConstantStates(10.0)).nc, 0.0);
}

TEST(NoCollision, LateralContactInsideTheLaneIsNotAtFault) {
  // An agent cutting in from the left lane touches the ego's side while the ego stays in its lane.
  Scene s = StraightRoad(10.0);
  Agent a;
  a.id = "cut_in";
  a.type = AgentType::kVehicle;
  a.length = 4.5;
  a.width = 2.0;
  for (int k = 0; k <= 10; ++k) {
    const double t = 0.5 * k;
    const double y = std::max(1.5, kLaneWidth - 0.6 * t);  // moves right until its side overlaps the ego's
    ObjectState st{t, Pose2(1.461 + 10.0 * t, y, 0.0), 10.0, 0.0, 0.0};
    (t <= 0 ? a.history : a.future).push_back(st);
  }
  s.agents.push_back(a);
  const Fixture f(s);
  const SubScores r = f.Score(ConstantStates(10.0));
  EXPECT_EQ(r.nc, 1.0);
}

TEST(NoCollision, LateralContactAcrossTwoLanesIsAtFault) {
  // The ego straddles the lane boundary (y = 1.85: corners in both lanes, neither holds all four) and a car
  // in the left lane, level with it, touches its side: a lateral collision while in MULTIPLE_LANES is at
  // fault.
  Scene s = StraightRoad(10.0);
  AddAgent(s, "alongside", AgentType::kVehicle, 1.461, 3.9,
           10.0);  // its right side at y = 2.9, the ego top at 3.0
  const Fixture f(s);
  const SubScores in_lane = f.Score(ConstantStates(10.0, 0.0, 0.0));
  EXPECT_EQ(in_lane.nc, 1.0);
  const SubScores straddling = f.Score(ConstantStates(10.0, 0.0, 1.85));
  EXPECT_EQ(straddling.nc, 0.0);
  EXPECT_EQ(straddling.collision_step, 0);
}

// ---- DAC -------------------------------------------------------------------------------------------------

TEST(DrivableArea, OneCornerOffTheRoadFails) {
  const Fixture f(StraightRoad(10.0));
  auto states = ConstantStates(10.0);
  EXPECT_EQ(f.Score(states).dac, 1.0);
  // Heading 0.1 at centre y = -0.7: the rear-right corner is at y = -2.10 (the road edge is -1.85), the
  // front-right at -1.58, the others higher.
  const double h = 0.1, c = 1.461;
  states[20].heading = h;
  states[20].y = -0.7 - c * std::sin(h);
  states[20].x = states[20].x - c * std::cos(h) + c;
  const SubScores r = f.Score(states);
  EXPECT_EQ(r.dac, 0.0);
  EXPECT_EQ(r.pdms, 0.0);
}

TEST(DrivableArea, SeamBetweenAbuttingPolygonsIsInside) {
  // Two roadblocks meeting at x = 20: a corner exactly on the seam is in neither polygon, but in their union.
  Scene s = StraightRoad(10.0, 1);
  s.map.areas.clear();
  for (int i = 0; i < 2; ++i) {
    MapArea a;
    a.id = "block" + std::to_string(i);
    const double x0 = i == 0 ? -100.0 : 20.0, x1 = i == 0 ? 20.0 : 400.0;
    a.polygon = Polygon({{x0, -1.85}, {x1, -1.85}, {x1, 1.85}, {x0, 1.85}});
    s.map.areas.push_back(a);
  }
  const DrivableMap map = DrivableMap::FromScene(s);
  EXPECT_EQ(map.drivable.size(), 2u);
  EXPECT_TRUE(map.InDrivable({20.0, 0.5}));
  EXPECT_TRUE(map.InDrivable({20.0 + 1e-15, 0.5}));  // rounding across the seam
  EXPECT_FALSE(map.InDrivable({20.0, 1.85 + 1e-6}));
  EXPECT_FALSE(map.InDrivable({20.0, 1.85}));  // the outer boundary stays outside
  EXPECT_FALSE(s.map.areas[0].polygon.Contains({20.0, 0.5}) || s.map.areas[1].polygon.Contains({20.0, 0.5}));
}

// ---- DDC -------------------------------------------------------------------------------------------------

// The ego in lane1 (not on the route: oncoming), moving `per_step` metres in each of `steps` steps from
// step 1.
std::vector<EgoState> MovesInOncomingLane(double per_step, int steps) {
  auto states = ConstantStates(0.0, 0.0, kLaneWidth);
  double x = 0.0;
  for (int k = 1; k < 41; ++k) {
    if (k <= steps) x += per_step;
    states[k].x = x;
  }
  return states;
}

TEST(DrivingDirection, ThresholdsAtTwoAndSixMetres) {
  const Fixture f(StraightRoad(0.0));
  EXPECT_EQ(f.Score(MovesInOncomingLane(0.19, 10)).ddc, 1.0);  // 1.9 m in 1 s
  EXPECT_EQ(f.Score(MovesInOncomingLane(0.21, 10)).ddc, 0.5);  // 2.1 m
  EXPECT_EQ(f.Score(MovesInOncomingLane(0.61, 10)).ddc, 0.0);  // 6.1 m
  // The window holds 11 samples: 11 steps of 0.18 m are 1.98 m (< 2), 12 steps of 0.19 m give 2.09 m.
  EXPECT_EQ(f.Score(MovesInOncomingLane(0.18, 30)).ddc, 1.0);
  EXPECT_EQ(f.Score(MovesInOncomingLane(0.19, 12)).ddc, 0.5);
  // The same motion in the on-route lane is compliant.
  auto own = MovesInOncomingLane(0.61, 10);
  for (auto& s : own) s.y = 0.0;
  EXPECT_EQ(f.Score(own).ddc, 1.0);
}

TEST(DrivingDirection, EveryLaneOfARouteRoadblockIsOnRoute) {
  // nuPlan's route is a list of roadblocks: when the roadblock says it holds both lanes, driving in lane1 is a lane
  // change within the route, not oncoming traffic.
  Scene s = StraightRoad(0.0);
  s.map.areas[0].lane_ids = {"lane0", "lane1"};
  const Fixture f(s);
  EXPECT_EQ(f.Score(MovesInOncomingLane(0.61, 10)).ddc, 1.0);
}

TEST(DrivingDirection, DoesNotEnterTheV11Score) {
  const Fixture f(StraightRoad(0.0));
  const SubScores r = f.Score(MovesInOncomingLane(0.61, 10));
  EXPECT_EQ(r.ddc, 0.0);
  EXPECT_GT(r.pdms, 0.0);
}

// ---- TTC -------------------------------------------------------------------------------------------------

TEST(TimeToCollision, ObjectAheadWithinReachFails) {
  // A stopped car whose rear is at x = 50 m: the ego front reaches 44.05 m at 4 s (no collision), but the box
  // projected 0.9 s ahead at 10 m/s reaches 53.05 m.
  Scene s = StraightRoad(10.0);
  AddAgent(s, "stopped", AgentType::kVehicle, 52.25, 0.0, 0.0);
  const Fixture f(s);
  const SubScores r = f.Score(ConstantStates(10.0));
  EXPECT_EQ(r.nc, 1.0);
  EXPECT_EQ(r.ttc, 0.0);
  // The projected front first reaches the rear at t: 10 t + 4.049 + 9 >= 50 -> t = 3.7 s (step 37, exactly
  // 49.049 + 0.9 ... the first step where any projection hits).
  EXPECT_GE(r.ttc_step, 36);
  EXPECT_LE(r.ttc_step, 38);
}

TEST(TimeToCollision, ObjectFarAheadPasses) {
  Scene s = StraightRoad(10.0);
  AddAgent(s, "stopped_far", AgentType::kVehicle, 60.0, 0.0, 0.0);
  const Fixture f(s);
  EXPECT_EQ(f.Score(ConstantStates(10.0)).ttc, 1.0);
}

TEST(TimeToCollision, ObjectBehindPasses) {
  Scene s = StraightRoad(10.0);
  AddAgent(s, "tailgater", AgentType::kVehicle, -8.0, 0.0, 10.5);
  const Fixture f(s);
  const SubScores r = f.Score(ConstantStates(10.0));
  EXPECT_EQ(r.ttc, 1.0);
}

// ---- EP --------------------------------------------------------------------------------------------------

TEST(EgoProgress, NormalisedOnlyAboveFiveMetres) {
  const Fixture f(StraightRoad(0.0));
  // Progress 4 m and 2 m: the best is below 5 m, so both get 1.
  auto a = ScoreProposals({ConstantStates(1.0), ConstantStates(0.5)}, f.obs, f.map, f.centerline.path);
  EXPECT_NEAR(a[0].progress, 4.0, 1e-9);
  EXPECT_NEAR(a[1].progress, 2.0, 1e-9);
  EXPECT_EQ(a[0].ep, 1.0);
  EXPECT_EQ(a[1].ep, 1.0);
  // Progress 40 m and 10 m: EP = 10 / 40.
  auto b = ScoreProposals({ConstantStates(10.0), ConstantStates(2.5)}, f.obs, f.map, f.centerline.path);
  EXPECT_EQ(b[0].ep, 1.0);
  EXPECT_NEAR(b[1].ep, 0.25, 1e-9);
  EXPECT_NEAR(b[1].pdms, (5.0 + 5.0 * 0.25 + 2.0) / 12.0, 1e-9);
}

TEST(EgoProgress, NoProgressBackwards) {
  const Fixture f(StraightRoad(0.0));
  auto r = ScoreProposals({ConstantStates(10.0), ConstantStates(-1.0)}, f.obs, f.map, f.centerline.path);
  EXPECT_EQ(r[1].progress, 0.0);
  EXPECT_EQ(r[1].ep, 0.0);
}

// ---- Comfort ---------------------------------------------------------------------------------------------

std::array<bool, kNumComfortChecks> Passes(const std::vector<EgoState>& states) {
  return EvaluateComfort(states).pass;
}
std::array<bool, kNumComfortChecks> AllBut(ComfortCheck c) {
  std::array<bool, kNumComfortChecks> p;
  p.fill(true);
  p[static_cast<size_t>(c)] = false;
  return p;
}

TEST(Comfort, EachBoundBrokenAlone) {
  const auto base = ConstantStates(10.0);
  std::array<bool, kNumComfortChecks> all;
  all.fill(true);
  EXPECT_EQ(Passes(base), all);

  auto lon = base;  // 2.5 > 2.40
  for (auto& s : lon) s.ax = 2.5;
  EXPECT_EQ(Passes(lon), AllBut(ComfortCheck::kLonAccel));
  for (auto& s : lon) s.ax = -4.0;  // inside (-4.05, 2.40)
  EXPECT_EQ(Passes(lon), all);

  auto lat = base;  // 5.0 > 4.89
  for (auto& s : lat) s.ay = 5.0;
  EXPECT_EQ(Passes(lat), AllBut(ComfortCheck::kLatAccel));

  // Magnitude jerk alone: |ay| = 2.5 (t - 2)^2 with alternating sign; the global fit of ay is near 0, the fit
  // of |ay| has slope -10 at t = 0 (> 8.37).
  auto jerk = base;
  for (int k = 0; k < 41; ++k) {
    const double t = 0.1 * k;
    jerk[k].ay = (k % 2 ? -1.0 : 1.0) * 2.5 * (t - 2.0) * (t - 2.0);
  }
  EXPECT_EQ(Passes(jerk), AllBut(ComfortCheck::kJerk));

  // Longitudinal jerk alone: ax = -3.9 + 1.5 (t - 2)^2, slope -6 at t = 0 (> 4.13); ax stays in
  // (-4.05, 2.40).
  auto lj = base;
  for (int k = 0; k < 41; ++k) {
    const double t = 0.1 * k;
    lj[k].ax = -3.9 + 1.5 * (t - 2.0) * (t - 2.0);
  }
  EXPECT_EQ(Passes(lj), AllBut(ComfortCheck::kLonJerk));

  auto yaw = base;  // 1.0 rad/s > 0.95
  for (int k = 0; k < 41; ++k) yaw[k].heading = WrapAngle(1.0 * 0.1 * k);
  EXPECT_EQ(Passes(yaw), AllBut(ComfortCheck::kYawRate));

  auto yaw_acc = base;  // h = 0.2 sin(4 t): rate <= 0.8, accel up to 3.2 rad/s^2
  for (int k = 0; k < 41; ++k) yaw_acc[k].heading = 0.2 * std::sin(4.0 * 0.1 * k);
  EXPECT_EQ(Passes(yaw_acc), AllBut(ComfortCheck::kYawAccel));
}

TEST(Comfort, HeadingWrapIsUnwrapped) {
  auto s = ConstantStates(10.0);
  for (int k = 0; k < 41; ++k) s[k].heading = WrapAngle(kPi - 0.2 + 0.01 * k);  // crosses +-pi
  EXPECT_TRUE(EvaluateComfort(s).Comfortable());
}

// ---- geometry, observation -------------------------------------------------------------------------------

TEST(BoxesIntersect, AgreesWithExactPolygons) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> pos(-6.0, 6.0), ang(-kPi, kPi), size(0.5, 6.0);
  int hits = 0;
  for (int i = 0; i < 2000; ++i) {
    const OrientedBox a{Pose2(0.0, 0.0, ang(rng)), size(rng), size(rng)};
    const OrientedBox b{Pose2(pos(rng), pos(rng), ang(rng)), size(rng), size(rng)};
    const bool exact = Polygon::FromBox(a).Intersects(Polygon::FromBox(b));
    EXPECT_EQ(BoxesIntersect(a.Corners(), b.Corners()), exact) << i;
    hits += exact;
  }
  EXPECT_GT(hits, 100);
  // Touching edges intersect (closed sets).
  const OrientedBox a{Pose2(0, 0, 0), 2.0, 2.0}, b{Pose2(2.0, 0, 0), 2.0, 2.0};
  EXPECT_TRUE(BoxesIntersect(a.Corners(), b.Corners()));
}

TEST(Observation, InterpolatesAndIsAbsentOutsideTheSeenRange) {
  Scene s = StraightRoad(0.0);
  Agent a;
  a.id = "late";
  a.type = AgentType::kVehicle;
  a.length = 4.0;
  a.width = 2.0;
  a.future = {
      {1.0, Pose2(10, 0, 0), 2, 0, 0}, {1.5, Pose2(11, 0, 0), 2, 0, 0}, {2.0, Pose2(12, 0, 0), 2, 0, 0}};
  s.agents.push_back(a);
  Agent once;
  once.id = "once";
  once.type = AgentType::kPedestrian;
  once.length = once.width = 0.5;
  once.future = {{2.5, Pose2(30, 3, 0), 1, 0, 0}};
  s.agents.push_back(once);
  const Observation obs = LogReplayObservation(s);
  ASSERT_EQ(obs.frames.size(), 51u);
  auto count = [&](int frame, int track) {
    int n = 0;
    for (const auto& b : obs.frames[frame]) n += b.track == track;
    return n;
  };
  EXPECT_EQ(count(9, 0), 0);
  EXPECT_EQ(count(10, 0), 1);
  EXPECT_EQ(count(20, 0), 1);
  EXPECT_EQ(count(21, 0), 0);
  for (const auto& b : obs.frames[12])
    if (b.track == 0) {
      EXPECT_NEAR(b.center.x(), 10.4, 1e-9);
    }
  // Seen once: in all 51 frames, unmoved.
  for (int k = 0; k < 51; ++k) EXPECT_EQ(count(k, 1), 1) << k;
}

// ---- NAVSIM's 2 Hz agent frames ----------------------------------------------------------------------------

// An agent logged at 10 Hz over [t0, t1] (t1 <= 5 s) moving with x(t) = x0 + t^2 (vx = 2 t).
Agent TenHzAgent(const std::string& id, double x0, double y, int k0, int k1) {
  Agent a;
  a.id = id;
  a.type = AgentType::kVehicle;
  a.length = 4.0;
  a.width = 2.0;
  for (int k = k0; k <= k1; ++k) {
    const double t = 0.1 * k;
    ObjectState st{t, Pose2(x0 + t * t, y, 0.0), 2.0 * t, 0.0, 0.0};
    (k == 0 ? a.history : a.future).push_back(st);
  }
  return a;
}

int CountTrack(const Observation& obs, int frame, int track) {
  int n = 0;
  for (const auto& b : obs.frames[static_cast<size_t>(frame)]) n += b.track == track;
  return n;
}

const ObservedBox* BoxOf(const Observation& obs, int frame, int track) {
  for (const auto& b : obs.frames[static_cast<size_t>(frame)])
    if (b.track == track) return &b;
  return nullptr;
}

TEST(Observation, TwoHertzKeepsNavsimFramesAndInterpolatesThem) {
  Scene s = StraightRoad(0.0);
  s.agents.push_back(TenHzAgent("whole", 10.0, 3.7, 0, 50));  // t = 0..5
  s.agents.push_back(TenHzAgent("middle", 40.0, 3.7, 3, 9));  // t = 0.3..0.9: one 2 Hz frame (0.5)
  s.agents.push_back(TenHzAgent("short", 60.0, 3.7, 1, 4));   // t = 0.1..0.4: no 2 Hz frame
  const Observation ten = LogReplayObservation(s);
  const Observation two = LogReplayObservation(s, kNumObservedFrames, AgentRate::k2Hz);
  ASSERT_EQ(ten.tracks.size(), 3u);
  ASSERT_EQ(two.tracks.size(), 2u);  // "short" is in no 2 Hz frame
  EXPECT_EQ(two.tracks[0].id, "whole");
  EXPECT_EQ(two.tracks[1].id, "middle");
  // "whole": 10 Hz gives x(t) = 10 + t^2 at every frame; 2 Hz interpolates x(0) = 10 and x(0.5) = 10.25 at
  // t = 0.1 (10.05), and x(2.5) = 16.25, x(3.0) = 19 at t = 2.7 (17.35). vx = 2 t is linear: both give 0.2.
  EXPECT_NEAR(BoxOf(ten, 1, 0)->center.x(), 10.01, 1e-12);
  EXPECT_NEAR(BoxOf(two, 1, 0)->center.x(), 10.05, 1e-12);
  EXPECT_NEAR(BoxOf(two, 5, 0)->center.x(), 10.25, 1e-12);
  EXPECT_NEAR(BoxOf(ten, 27, 0)->center.x(), 10.0 + 2.7 * 2.7, 1e-9);
  EXPECT_NEAR(BoxOf(two, 27, 0)->center.x(), 17.35, 1e-9);
  EXPECT_NEAR(BoxOf(two, 1, 0)->vx, 0.2, 1e-12);
  for (int k = 0; k < kNumObservedFrames; ++k) EXPECT_EQ(CountTrack(two, k, 0), 1) << k;
  // "middle": at 10 Hz in frames 3..9 only; at 2 Hz seen in one frame, so NAVSIM puts it, unmoved at
  // x(0.5) = 40.25, into all 51 frames; its first-seen speed is that of its 2 Hz frame (1.0).
  EXPECT_EQ(CountTrack(ten, 2, 1), 0);
  EXPECT_EQ(CountTrack(ten, 3, 1), 1);
  EXPECT_EQ(CountTrack(ten, 10, 1), 0);
  EXPECT_NEAR(ten.tracks[1].first_speed, 0.6, 1e-12);
  for (int k = 0; k < kNumObservedFrames; ++k) {
    ASSERT_EQ(CountTrack(two, k, 1), 1) << k;
    EXPECT_NEAR(BoxOf(two, k, 1)->center.x(), 40.25, 1e-12) << k;
  }
  EXPECT_NEAR(two.tracks[1].first_speed, 1.0, 1e-12);
}

TEST(Observation, TwoHertzIsTheIdentityOnTwoHertzLogs) {
  Scene s = StraightRoad(0.0);
  AddAgent(s, "a", AgentType::kVehicle, 20.0, 3.7, 4.0);  // logged at 2 Hz
  AddAgent(s, "b", AgentType::kStaticObject, 50.0, -1.0, 0.0);
  const Observation ten = LogReplayObservation(s);
  const Observation two = LogReplayObservation(s, kNumObservedFrames, AgentRate::k2Hz);
  ASSERT_EQ(ten.tracks.size(), two.tracks.size());
  for (int k = 0; k < kNumObservedFrames; ++k) {
    ASSERT_EQ(ten.frames[k].size(), two.frames[k].size());
    for (size_t i = 0; i < ten.frames[k].size(); ++i) {
      EXPECT_EQ(ten.frames[k][i].center.x(), two.frames[k][i].center.x());
      EXPECT_EQ(ten.frames[k][i].vx, two.frames[k][i].vx);
    }
  }
}

TEST(Observation, TwoHertzRefusesTimesOffTheGrid) {
  Scene s = StraightRoad(0.0);
  Agent a;
  a.id = "offgrid";
  a.type = AgentType::kVehicle;
  a.length = 4.0;
  a.width = 2.0;
  for (int k = 0; k < 20; ++k) a.future.push_back({0.05 + 0.1 * k, Pose2(10.0 + k, 3.7, 0.0), 10.0, 0.0, 0.0});
  s.agents.push_back(a);
  EXPECT_NO_THROW((void)LogReplayObservation(s));
  try {
    (void)LogReplayObservation(s, kNumObservedFrames, AgentRate::k2Hz);
    FAIL() << "no throw";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("agent 'offgrid'"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("0.5 s grid"), std::string::npos) << e.what();
  }
  PdmsOptions o;
  o.agent_rate = AgentRate::k2Hz;
  EXPECT_THROW(SceneEvaluator(s, o), Error);
}

TEST(Observation, AgentRateParsesItsNamesAndRefusesOthers) {
  EXPECT_EQ(ParseAgentRate("10"), AgentRate::k10Hz);
  EXPECT_EQ(ParseAgentRate("2"), AgentRate::k2Hz);
  EXPECT_STREQ(ToString(AgentRate::k2Hz), "2");
  EXPECT_EQ(PdmsOptions{}.agent_rate, AgentRate::k10Hz);
  for (const char* bad : {"5", "2hz", "", "10.0"}) {
    try {
      (void)ParseAgentRate(bad);
      FAIL() << bad;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("expected 10 or 2"), std::string::npos) << e.what();
    }
  }
}

TEST(SceneEvaluator, TrackerAndAgentRateOptionsReachEverySimulation) {
  // The ego at 10 m/s under a 15 m/s limit: PDM-Closed accelerates, so its reference speed is not constant
  // and the two jerk matrices give different simulations.
  Scene s = StraightRoad(10.0, 2, 15.0);
  s.agents.push_back(TenHzAgent("beside", 0.0, kLaneWidth, 0, 50));
  PdmsOptions navsim, intended, two;
  intended.tracker.jerk_form = JerkPenaltyForm::kIntended;
  two.agent_rate = AgentRate::k2Hz;
  const SceneEvaluator ev_n(s, navsim), ev_i(s, intended), ev_2(s, two);
  double pdm_difference = 0.0;
  for (size_t k = 0; k < ev_n.PdmClosedStates().size(); ++k)
    pdm_difference = std::max(pdm_difference, std::abs(ev_n.PdmClosedStates()[k].x - ev_i.PdmClosedStates()[k].x));
  EXPECT_GT(pdm_difference, 1e-6);
  EXPECT_NEAR(BoxOf(ev_2.GetObservation(), 1, 0)->center.x(), 0.05, 1e-12);
  EXPECT_NEAR(BoxOf(ev_n.GetObservation(), 1, 0)->center.x(), 0.01, 1e-12);
  // The agent's simulation uses the option too: an accelerating plan scores a different raw progress.
  std::vector<Pose2> poses;
  for (int k = 1; k <= 8; ++k) {
    const double t = 0.5 * k;
    poses.push_back({10.0 * t + 0.6 * t * t, 0.0, 0.0});
  }
  const auto agent_n = SimulatePoses(s, poses), agent_i = SimulatePoses(s, poses, intended.tracker);
  EXPECT_NE(agent_n.back().x, agent_i.back().x);
  EXPECT_EQ(ev_n.Evaluate(poses).progress, ev_n.Evaluate(poses).progress);
  EXPECT_NE(ev_n.Evaluate(poses).progress, ev_i.Evaluate(poses).progress);
}

// ---- the whole pipeline ----------------------------------------------------------------------------------

TEST(SceneEvaluator, HumanScoresNearOneHundred) {
  Scene s = StraightRoad(10.0, 2, 10.0);
  AddAgent(s, "leader", AgentType::kVehicle, 30.0, 0.0, 10.0);
  AddAgent(s, "neighbour", AgentType::kVehicle, 5.0, kLaneWidth, 9.0);
  const SceneEvaluator ev(s);
  const auto human = MakePlanner("human")->PlanScene(s);
  const SubScores r = ev.Evaluate(human.poses);
  EXPECT_EQ(r.nc, 1.0);
  EXPECT_EQ(r.dac, 1.0);
  EXPECT_EQ(r.ttc, 1.0);
  EXPECT_EQ(r.comfort, 1.0);
  EXPECT_GT(r.ep, 0.95);
  EXPECT_GT(r.pdms, 0.98);
}

TEST(SceneEvaluator, ConstantVelocityIntoAStoppedCarFails) {
  Scene s = StraightRoad(10.0);
  AddAgent(s, "stopped", AgentType::kVehicle, 30.0, 0.0, 0.0);
  // The human brakes; constant velocity does not.
  const SceneEvaluator ev(s);
  const SubScores cv = ev.Evaluate(MakePlanner("constant_velocity")->PlanScene(s).poses);
  EXPECT_EQ(cv.nc, 0.0);
  // PDM-Closed stops behind it.
  const SubScores pdm = ev.Evaluate(MakePlanner("pdm_closed")->PlanScene(s).poses);
  EXPECT_EQ(pdm.nc, 1.0);
  EXPECT_GT(pdm.pdms, 0.5);
}

TEST(SceneEvaluator, RejectsWrongPoseCounts) {
  const Scene s = StraightRoad(5.0);
  const SceneEvaluator ev(s);
  EXPECT_THROW((void)ev.Evaluate(std::vector<Pose2>(7)), Error);
}

TEST(SceneEvaluator, ExtendedScoreIsComputed) {
  Scene s = StraightRoad(10.0, 2, 10.0);
  PdmsOptions o;
  o.extended = true;
  const SceneEvaluator ev(s, o);
  const SubScores r = ev.Evaluate(MakePlanner("human")->PlanScene(s).poses);
  EXPECT_EQ(r.lk, 1.0);
  EXPECT_EQ(r.tlc, 1.0);
  EXPECT_EQ(r.hc, 1.0);
  EXPECT_GT(r.epdms, 0.95);
  // Driving 1 m off the centreline for the whole horizon breaks lane keeping.
  auto poses = MakePlanner("human")->PlanScene(s).poses;
  for (auto& p : poses) p.y = 1.0;
  const SubScores off = ev.Evaluate(poses);
  EXPECT_EQ(off.lk, 0.0);
}

TEST(SceneEvaluator, HumanFilterForgivesWhatTheHumanFails) {
  // The logged human drives 1 m off the centreline for the whole horizon (LK = 0 for it): in EPDMS an agent
  // doing the same is not penalised for lane keeping, while an agent off the centreline in a scene where the
  // human keeps its lane is.
  Scene s = StraightRoad(10.0, 2, 10.0);
  for (auto& st : s.ego.future) st.pose.y = std::min(1.0, st.t);
  PdmsOptions o;
  o.extended = true;
  const SceneEvaluator ev(s, o);
  auto poses = MakePlanner("human")->PlanScene(s).poses;
  const SubScores r = ev.Evaluate(poses);
  EXPECT_EQ(r.lk, 1.0);
  Scene keeps = StraightRoad(10.0, 2, 10.0);
  const SceneEvaluator ev2(keeps, o);
  EXPECT_EQ(ev2.Evaluate(poses).lk, 0.0);
}

}  // namespace
}  // namespace rewam::eval

namespace rewam::eval {
namespace {

TEST(Centerline, MergingSuccessorIsEnteredWhereTheRampEnds) {
  // A ramp (y = 0, up to x = 100) whose successor is a through lane (y = 3.7) starting at x = -100.
  Scene s = rewam::testing::StraightRoad(10.0, 2);
  s.map.lanes[0].centerline = Polyline({{-100.0, 0.0}, {100.0, 0.0}});
  s.map.lanes[0].successors = {"lane1"};
  s.route.lane_ids = {"lane0", "lane1"};
  const Centerline c = BuildCenterline(s);
  // Never decreasing in x: no jump back to x = -100 (the step to the through lane is sideways).
  const auto& p = c.path.Points();
  for (size_t i = 1; i < p.size(); ++i) EXPECT_GE(p[i].x(), p[i - 1].x()) << i;
  EXPECT_NEAR(c.path.Length(), 200.0 + 3.7 + 300.0, 1e-9);
  EXPECT_DOUBLE_EQ(c.speed_limit, 15.0);
}

}  // namespace
}  // namespace rewam::eval
