// Tiny scenes made in code for the model tests: a straight two-lane road along +x and agents driving at constant
// speed, ego at the origin at `ego_speed`.
#pragma once

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "rewam/core/model.h"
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

// The tiny model of the model tests: d = 16, 2 heads, 2 DiT blocks of FFN width 2d, 1 world layer, 4 agents, 6 lane
// chunks of 4 points, K = 2, M = 3, 2 flow steps.
inline ModelConfig TinyModelConfig() {
  ModelConfig c;
  c.d_model = 16;
  c.heads = 2;
  c.dit_blocks = 2;
  c.world_blocks = 1;
  c.ffn_mult = 2;
  c.max_agents = 4;
  c.max_lane_chunks = 6;
  c.lane_points = 4;
  c.levels = 2;
  c.modes = 3;
  c.flow_steps = 2;
  return c;
}

// Three agents: ahead in the ego's lane, behind in the next lane, oncoming in the next lane.
inline Scene ThreeAgentScene() {
  return MakeScene("s3", 8.0, {{12, 0, 0, 6}, {-10, 3.5, 0, 9}, {25, 3.5, 3.14159, 7}});
}

// Largest pose difference (x, y or heading) at level k between two plans, over every mode, participant and step.
inline double LevelGap(const PlanResult& a, const PlanResult& b, size_t k) {
  double worst = 0;
  for (size_t m = 0; m < a.levels[k].poses.size(); ++m)
    for (size_t i = 0; i < a.levels[k].poses[m].size(); ++i)
      for (int t = 0; t < kFutureSteps; ++t) {
        const Pose2 &p = a.levels[k].poses[m][i][t], &q = b.levels[k].poses[m][i][t];
        worst = std::max({worst, std::abs(p.x - q.x), std::abs(p.y - q.y), std::abs(p.heading - q.heading)});
      }
  return worst;
}

}  // namespace rewam::model::testing
