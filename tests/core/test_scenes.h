// A small hand-made scene for tests: a straight two-lane road, the ego in the right lane at 10 m/s, one car ahead.
#pragma once

#include "rewam/core/scene.h"

namespace rewam::testing {

inline Scene MakeStraightRoadScene() {
  Scene s;
  s.id = "test/straight";
  s.ego.vehicle = VehicleParameters::Pacifica();
  for (int k = -3; k <= 0; ++k)
    s.ego.history.push_back({0.5 * k, Pose2(5.0 * k, 0.0, 0.0), 10.0, 0.0, 0.0});
  s.ego.speed = 10.0;
  s.ego.acceleration = 0.0;
  s.ego.yaw_rate = 0.0;
  for (int k = 1; k <= 50; ++k) s.ego.future.push_back({0.1 * k, Pose2(1.0 * k, 0.0, 0.0), 10.0, 0.0, kNaN});
  Agent a;
  a.id = "lead";
  a.type = AgentType::kVehicle;
  a.length = 4.5;
  a.width = 1.9;
  for (int k = -3; k <= 0; ++k) a.history.push_back({0.5 * k, Pose2(30.0 + 4.0 * k, 0.0, 0.0), 8.0, 0.0, 0.0});
  for (int k = 1; k <= 50; ++k) a.future.push_back({0.1 * k, Pose2(30.0 + 0.8 * k, 0.0, 0.0), 8.0, 0.0, 0.0});
  s.agents.push_back(a);
  for (int lane = 0; lane < 2; ++lane) {
    Lane l;
    l.id = "lane" + std::to_string(lane);
    const double c = 3.5 * lane;
    l.centerline = Polyline({{-50, c}, {150, c}});
    l.left_boundary = Polyline({{-50, c + 1.75}, {150, c + 1.75}});
    l.right_boundary = Polyline({{-50, c - 1.75}, {150, c - 1.75}});
    l.speed_limit = 15.0;
    if (lane == 0) l.left = LaneNeighbor{"lane1", true};
    if (lane == 1) l.right = LaneNeighbor{"lane0", true};
    s.map.lanes.push_back(l);
  }
  s.map.areas.push_back({"rb", AreaType::kRoadblock, Polygon({{-50, -1.75}, {150, -1.75}, {150, 5.25}, {-50, 5.25}}),
                         {"lane0", "lane1"}});
  s.route.lane_ids = {"lane0"};
  s.route.command = Command::kStraight;
  s.provenance.dataset = "test";
  s.provenance.source = "test_scenes.h";
  s.provenance.origin = Pose2(100.0, -20.0, 0.3);
  s.provenance.tags["note"] = "hand-made";
  return s;
}

}  // namespace rewam::testing
