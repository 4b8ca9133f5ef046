// Tiny scenes made in code for the model tests: a straight two-lane road along +x and agents driving at constant
// speed, ego at the origin at `ego_speed`.
#pragma once

#include <cmath>
#include <string>
#include <vector>

#include "rewam/core/scene.h"

namespace rewam::model::testing {

inline std::vector<ObjectState> ConstantVelocity(const Pose2& at_zero, double speed, double t0, double t1,
                                                 double dt) {
  std::vector<ObjectState> out;
  for (double t = t0; t <= t1 + 1e-9; t += dt) {
    ObjectState s;
    s.t = std::round(t * 1000.0) / 1000.0;
    const Pose2 p = at_zero.Advanced(speed * s.t);
    s.pose = Pose2(p.x, p.y, at_zero.heading);
    s.vx = speed * std::cos(at_zero.heading);
    s.vy = speed * std::sin(at_zero.heading);
    out.push_back(s);
  }
  return out;
}

struct AgentSpec {
  double x, y, heading, speed;
};

inline Scene MakeScene(const std::string& id, double ego_speed, const std::vector<AgentSpec>& agents,
                       Command command = Command::kStraight) {
  Scene s;
  s.id = id;
  s.ego.history = ConstantVelocity(Pose2(0, 0, 0), ego_speed, -1.5, 0.0, 0.5);
  s.ego.speed = ego_speed;
  s.ego.future = ConstantVelocity(Pose2(0, 0, 0), ego_speed, 0.1, 5.0, 0.1);
  int k = 0;
  for (const AgentSpec& a : agents) {
    Agent ag;
    ag.id = "a" + std::to_string(k++);
    ag.length = 4.5;
    ag.width = 1.9;
    ag.history = ConstantVelocity(Pose2(a.x, a.y, a.heading), a.speed, -1.5, 0.0, 0.5);
    ag.future = ConstantVelocity(Pose2(a.x, a.y, a.heading), a.speed, 0.5, 4.0, 0.5);
    s.agents.push_back(ag);
  }
  for (int lane = 0; lane < 2; ++lane) {
    Lane l;
    l.id = "lane" + std::to_string(lane);
    const double y = 3.5 * lane;
    l.centerline = Polyline({Vec2(-30, y), Vec2(0, y), Vec2(40, y)});
    l.left_boundary = Polyline({Vec2(-30, y + 1.75), Vec2(40, y + 1.75)});
    l.right_boundary = Polyline({Vec2(-30, y - 1.75), Vec2(40, y - 1.75)});
    s.map.lanes.push_back(l);
  }
  s.route.lane_ids = {"lane0"};
  s.route.command = command;
  return s;
}

}  // namespace rewam::model::testing
