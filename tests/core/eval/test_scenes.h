// Small scenes built in code for the evaluation tests and the benchmark: a straight multi-lane road along +x.
#pragma once

#include <string>
#include <vector>

#include "rewam/core/eval/simulator.h"
#include "rewam/core/scene.h"

namespace rewam::testing {

inline constexpr double kLaneWidth = 3.7;

// Lanes "lane0" (y = 0, the ego's, on the route), "lane1" (y = 3.7), ... from x = -100 to x = 400, one
// roadblock area holding them all, speed limit `limit`. The ego drives at `speed` along y = 0 (history and a
// 5 s future at 10 Hz), its logged future at constant speed.
inline Scene StraightRoad(double speed, int lanes = 2, double limit = 15.0,
                          const std::string& id = "straight") {
  Scene s;
  s.id = id;
  s.provenance.dataset = "test";
  s.provenance.family = "straight";
  for (int i = 0; i < lanes; ++i) {
    Lane l;
    l.id = "lane" + std::to_string(i);
    const double y = kLaneWidth * i;
    l.centerline = Polyline({{-100.0, y}, {400.0, y}});
    l.left_boundary = Polyline({{-100.0, y + 0.5 * kLaneWidth}, {400.0, y + 0.5 * kLaneWidth}});
    l.right_boundary = Polyline({{-100.0, y - 0.5 * kLaneWidth}, {400.0, y - 0.5 * kLaneWidth}});
    l.speed_limit = limit;
    s.map.lanes.push_back(l);
  }
  MapArea road;
  road.id = "road";
  road.type = AreaType::kRoadblock;
  const double top = kLaneWidth * (lanes - 0.5), bottom = -0.5 * kLaneWidth;
  road.polygon = Polygon({{-100.0, bottom}, {400.0, bottom}, {400.0, top}, {-100.0, top}}, "road");
  s.map.areas.push_back(road);
  s.route.lane_ids = {"lane0"};
  for (int k = -3; k <= 0; ++k) {
    const double t = 0.5 * k;
    s.ego.history.push_back({t, Pose2(speed * t, 0.0, 0.0), speed, 0.0, 0.0});
  }
  for (int k = 1; k <= 50; ++k) {
    const double t = 0.1 * k;
    s.ego.future.push_back({t, Pose2(speed * t, 0.0, 0.0), speed, 0.0, 0.0});
  }
  s.ego.speed = speed;
  s.ego.acceleration = 0.0;
  return s;
}

// An agent moving at constant velocity (vx along x, heading `heading`), logged at 2 Hz from t = -1.5 to 5 s.
inline void AddAgent(Scene& s, const std::string& id, AgentType type, double x, double y, double vx,
                     double heading = 0.0, double length = 4.5, double width = 2.0) {
  Agent a;
  a.id = id;
  a.type = type;
  a.length = length;
  a.width = width;
  for (int k = -3; k <= 10; ++k) {
    const double t = 0.5 * k;
    ObjectState st{t, Pose2(x + vx * t, y, heading), vx, 0.0, 0.0};
    (t <= 0 ? a.history : a.future).push_back(st);
  }
  s.agents.push_back(a);
}

// 41 ego states at 0.1 s driving at constant speed v along y = y0 from x0 (heading 0).
inline std::vector<eval::EgoState> ConstantStates(double v, double x0 = 0.0, double y0 = 0.0, int n = 41) {
  std::vector<eval::EgoState> out(static_cast<size_t>(n));
  for (int k = 0; k < n; ++k) {
    out[static_cast<size_t>(k)].x = x0 + v * 0.1 * k;
    out[static_cast<size_t>(k)].y = y0;
    out[static_cast<size_t>(k)].vx = v;
  }
  return out;
}

}  // namespace rewam::testing
