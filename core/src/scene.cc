#include "rewam/core/scene.h"

#include <cmath>
#include <cstdio>
#include <set>
#include <sstream>

#include "rewam/core/error.h"

namespace rewam {

const char* ToString(AgentType type) {
  switch (type) {
    case AgentType::kVehicle: return "vehicle";
    case AgentType::kPedestrian: return "pedestrian";
    case AgentType::kBicycle: return "bicycle";
    case AgentType::kStaticObject: return "static_object";
  }
  return "?";
}
const char* ToString(Command command) {
  switch (command) {
    case Command::kLeft: return "left";
    case Command::kStraight: return "straight";
    case Command::kRight: return "right";
  }
  return "?";
}
const char* ToString(AreaType type) {
  switch (type) {
    case AreaType::kRoadblock: return "roadblock";
    case AreaType::kIntersection: return "intersection";
    case AreaType::kCarpark: return "carpark";
    case AreaType::kCrosswalk: return "crosswalk";
  }
  return "?";
}

namespace {
template <typename E>
E ParseEnum(const std::string& name, const std::string& what, std::initializer_list<E> values) {
  std::string known;
  for (E v : values) {
    if (name == ToString(v)) return v;
    known += (known.empty() ? "" : ", ") + std::string(ToString(v));
  }
  throw Error(what + ": unknown value '" + name + "' (expected one of " + known + ")");
}
}  // namespace

AgentType ParseAgentType(const std::string& name, const std::string& what) {
  return ParseEnum(name, what, {AgentType::kVehicle, AgentType::kPedestrian, AgentType::kBicycle,
                                AgentType::kStaticObject});
}
Command ParseCommand(const std::string& name, const std::string& what) {
  return ParseEnum(name, what, {Command::kLeft, Command::kStraight, Command::kRight});
}
AreaType ParseAreaType(const std::string& name, const std::string& what) {
  return ParseEnum(name, what, {AreaType::kRoadblock, AreaType::kIntersection, AreaType::kCarpark,
                                AreaType::kCrosswalk});
}
bool IsDrivable(AreaType type) {
  return type == AreaType::kRoadblock || type == AreaType::kIntersection || type == AreaType::kCarpark;
}

double ObjectState::Speed() const { return std::hypot(vx, vy); }

Trajectory Ego::FutureTrajectory() const {
  std::vector<TrajectoryPoint> pts;
  const ObjectState& c = Current();
  pts.push_back({0.0, c.pose, speed, acceleration});
  for (const auto& s : future) pts.push_back({s.t, s.pose, s.Speed(), s.acceleration});
  return Trajectory(std::move(pts), "ego.future");
}

std::vector<Vec2> Lane::Outline() const {
  std::vector<Vec2> ring = left_boundary.Points();
  const auto& r = right_boundary.Points();
  ring.insert(ring.end(), r.rbegin(), r.rend());
  return ring;
}

std::optional<Polygon> Lane::OutlinePolygon() const {
  try {  // the ring is validated once, by the constructor
    return Polygon(Outline(), "lane " + id);
  } catch (const Error&) {
  }
  if (left_boundary.Size() < 2 || right_boundary.Size() < 2) return std::nullopt;
  try {
    auto pieces = AreaBetweenBounds(left_boundary.Points(), right_boundary.Points(), "lane " + id);
    if (pieces.empty()) return std::nullopt;
    return std::move(pieces.front());
  } catch (const Error&) {
    return std::nullopt;
  }
}

const Lane* Map::FindLane(const std::string& id) const {
  for (const auto& l : lanes)
    if (l.id == id) return &l;
  return nullptr;
}

bool Map::InDrivableArea(const Vec2& p) const {
  for (const auto& a : areas)
    if (IsDrivable(a.type) && a.polygon.Contains(p)) return true;
  return false;
}

// ---------------------------------------------------------------------------------------------------------------
namespace {

class Problems {
 public:
  explicit Problems(const std::string& scene_id) : prefix_("scene '" + scene_id + "': ") {}
  void Add(const std::string& field, const std::string& what) { list_.push_back(prefix_ + field + ": " + what); }
  void Finite(const std::string& field, double v) {
    if (!std::isfinite(v)) Add(field, "not a finite number");
  }
  void Positive(const std::string& field, double v) {
    if (!std::isfinite(v) || v <= 0) Add(field, "must be positive and finite");
  }
  // Finite and of magnitude at most `bound` (scene.h's plausibility bounds).
  void Bounded(const std::string& field, double v, double bound, const char* unit) {
    if (!std::isfinite(v)) {
      Add(field, "not a finite number");
    } else if (std::abs(v) > bound) {
      char b[96];
      std::snprintf(b, sizeof(b), "magnitude %g exceeds %g %s", v, bound, unit);
      Add(field, b);
    }
  }
  std::vector<std::string> Take() { return std::move(list_); }

 private:
  std::string prefix_;
  std::vector<std::string> list_;
};

void CheckStates(Problems& p, const std::string& field, const std::vector<ObjectState>& states, bool past) {
  for (size_t i = 0; i < states.size(); ++i) {
    const std::string f = field + "[" + std::to_string(i) + "]";
    const auto& s = states[i];
    p.Finite(f + ".t", s.t);
    p.Bounded(f + ".x", s.pose.x, kMaxSceneCoordinate, "m");
    p.Bounded(f + ".y", s.pose.y, kMaxSceneCoordinate, "m");
    p.Finite(f + ".heading", s.pose.heading);
    p.Bounded(f + ".vx", s.vx, kMaxSceneSpeed, "m/s");
    p.Bounded(f + ".vy", s.vy, kMaxSceneSpeed, "m/s");
    if (std::isinf(s.acceleration)) p.Add(f + ".acceleration", "not a finite number");
    if (std::isfinite(s.acceleration)) p.Bounded(f + ".acceleration", s.acceleration, kMaxSceneAcceleration, "m/s^2");
    if (past && s.t > 1e-9) p.Add(f + ".t", "history times must be <= 0");
    if (!past && s.t <= 0) p.Add(f + ".t", "future times must be > 0");
    if (i > 0 && !(s.t > states[i - 1].t)) p.Add(f + ".t", "times must be strictly increasing");
    if (std::abs(s.pose.heading) > 100.0) p.Add(f + ".heading", "implausible heading (radians expected)");
  }
}

void CheckPolyline(Problems& p, const std::string& field, const Polyline& line, bool required) {
  if (line.Size() < 2 && required) p.Add(field, "needs at least 2 distinct points");
  for (size_t i = 0; i < line.Size(); ++i) {
    const Vec2& q = line.Points()[i];
    if (!q.allFinite()) {
      p.Add(field + "[" + std::to_string(i) + "]", "not a finite number");
    } else {
      p.Bounded(field + "[" + std::to_string(i) + "]", q.cwiseAbs().maxCoeff(), kMaxSceneCoordinate, "m");
    }
  }
}

}  // namespace

std::vector<std::string> ValidateScene(const Scene& scene) {
  Problems p(scene.id);
  if (scene.id.empty()) p.Add("id", "must not be empty");

  const Ego& ego = scene.ego;
  try {
    ego.vehicle.Validate("ego.vehicle");
  } catch (const Error& e) {
    p.Add("ego.vehicle", e.what());
  }
  if (ego.history.empty()) {
    p.Add("ego.history", "must hold at least the current state (t = 0)");
  } else {
    CheckStates(p, "ego.history", ego.history, true);
    if (std::abs(ego.history.back().t) > 1e-9) p.Add("ego.history", "the last frame must be the current state, t = 0");
    const Pose2& c = ego.history.back().pose;
    if (std::abs(c.x) > 1e-6 || std::abs(c.y) > 1e-6 || std::abs(c.heading) > 1e-6)
      p.Add("ego.history[-1]", "the current ego pose must be the scene origin (0, 0, 0)");
  }
  p.Bounded("ego.speed", ego.speed, kMaxSceneSpeed, "m/s");
  if (ego.speed < 0) p.Add("ego.speed", "must be >= 0");
  p.Bounded("ego.acceleration", ego.acceleration, kMaxSceneAcceleration, "m/s^2");
  if (std::isinf(ego.yaw_rate)) p.Add("ego.yaw_rate", "not a finite number");
  CheckStates(p, "ego.future", ego.future, false);

  std::set<std::string> ids;
  for (size_t i = 0; i < scene.agents.size(); ++i) {
    const Agent& a = scene.agents[i];
    const std::string f = "agents[" + std::to_string(i) + "]";
    if (a.id.empty()) p.Add(f + ".id", "must not be empty");
    if (!ids.insert(a.id).second) p.Add(f + ".id", "duplicate agent id '" + a.id + "'");
    p.Positive(f + ".length", a.length);
    p.Positive(f + ".width", a.width);
    if (std::isfinite(a.length)) p.Bounded(f + ".length", a.length, kMaxObjectSize, "m");
    if (std::isfinite(a.width)) p.Bounded(f + ".width", a.width, kMaxObjectSize, "m");
    if (a.history.empty() && a.future.empty()) p.Add(f, "has no states");
    CheckStates(p, f + ".history", a.history, true);
    CheckStates(p, f + ".future", a.future, false);
  }

  std::set<std::string> lane_ids;
  for (size_t i = 0; i < scene.map.lanes.size(); ++i) {
    const Lane& l = scene.map.lanes[i];
    const std::string f = "map.lanes[" + std::to_string(i) + "]";
    if (l.id.empty()) p.Add(f + ".id", "must not be empty");
    if (!lane_ids.insert(l.id).second) p.Add(f + ".id", "duplicate lane id '" + l.id + "'");
    CheckPolyline(p, f + ".centerline", l.centerline, true);
    CheckPolyline(p, f + ".left_boundary", l.left_boundary, false);
    CheckPolyline(p, f + ".right_boundary", l.right_boundary, false);
    if (std::isinf(l.speed_limit) || l.speed_limit <= 0) p.Add(f + ".speed_limit", "must be positive (m/s) or null");
  }
  for (size_t i = 0; i < scene.map.areas.size(); ++i) {
    const MapArea& a = scene.map.areas[i];
    const std::string f = "map.areas[" + std::to_string(i) + "]";
    const std::string defect = RingDefect(a.polygon.Ring());
    if (!defect.empty()) p.Add(f + ".polygon", "degenerate polygon: " + defect);
  }
  for (size_t i = 0; i < scene.route.lane_ids.size(); ++i) {
    if (!lane_ids.count(scene.route.lane_ids[i]))
      p.Add("route.lane_ids[" + std::to_string(i) + "]", "lane '" + scene.route.lane_ids[i] + "' is not in the map");
  }
  p.Positive("provenance.time_step_size", scene.provenance.time_step_size);
  return p.Take();
}

void CheckScene(const Scene& scene) {
  const auto problems = ValidateScene(scene);
  if (problems.empty()) return;
  std::string msg = problems.front();
  if (problems.size() > 1) msg += " (and " + std::to_string(problems.size() - 1) + " more problems)";
  throw Error(msg);
}

}  // namespace rewam
