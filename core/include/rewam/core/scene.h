// rewam/core/scene.h: the scene, one planning instant (data.md section 1; NAVSIM's "token").
//
// Frame: every coordinate in a Scene is in the ego's rear-axle frame at t = 0 (x forward, y left, heading
// counter-clockwise, radians), so the model and the metric use it as it is. The global pose of that frame is kept
// in the provenance, so that every value can be traced back to its source.
// Reference points: the ego's poses are its rear axle (NAVSIM's convention); an agent's poses are its box centre
// (NAVSIM's annotations). Times are seconds relative to t = 0; history has t <= 0, the future t > 0.
//   ego.history: the 4 frames at 2 Hz, t = -1.5, -1.0, -0.5, 0 (the last is the current state).
//   ego.future:  the logged (human / expert) future when known, at 10 Hz up to 5 s; ToNavsimPoses() gives the
//                8-pose ground truth.
//   agents:      sorted nearest first (by distance from the ego at t = 0); all are kept for scoring, the model
//                takes the first kMaxModelAgents.
#pragma once

#include <cstdint>
#include <limits>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "rewam/core/geometry.h"
#include "rewam/core/trajectory.h"
#include "rewam/core/vehicle.h"

namespace rewam {

inline constexpr int kSceneSchemaVersion = 1;
inline constexpr int kMaxModelAgents = 10;
inline constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

enum class AgentType { kVehicle, kPedestrian, kBicycle, kStaticObject };
enum class Command { kLeft, kStraight, kRight };
// Map polygon types (NAVSIM's drivable-map layers). Drivable area = kRoadblock, kIntersection, kCarpark.
enum class AreaType { kRoadblock, kIntersection, kCarpark, kCrosswalk };

[[nodiscard]] const char* ToString(AgentType type);
[[nodiscard]] const char* ToString(Command command);
[[nodiscard]] const char* ToString(AreaType type);
// Parse the names ToString gives; throw rewam::Error naming `what` otherwise.
[[nodiscard]] AgentType ParseAgentType(const std::string& name, const std::string& what = "type");
[[nodiscard]] Command ParseCommand(const std::string& name, const std::string& what = "command");
[[nodiscard]] AreaType ParseAreaType(const std::string& name, const std::string& what = "type");
[[nodiscard]] bool IsDrivable(AreaType type);

struct ObjectState {
  double t = 0.0;
  Pose2 pose;                  // ego: rear axle; agent: box centre
  double vx = 0.0, vy = 0.0;   // velocity in the scene frame, m/s
  double acceleration = kNaN;  // longitudinal, m/s^2, when known

  [[nodiscard]] double Speed() const;
};

struct Ego {
  VehicleParameters vehicle;
  std::vector<ObjectState> history;  // 4 frames, t = -1.5 .. 0 at 0.5 s
  double speed = 0.0;                // current speed, m/s
  double acceleration = 0.0;         // current longitudinal acceleration, m/s^2
  double yaw_rate = kNaN;            // rad/s, when known
  std::vector<ObjectState> future;   // logged future, t > 0, empty when unknown

  [[nodiscard]] const ObjectState& Current() const { return history.back(); }
  [[nodiscard]] bool HasFuture() const { return !future.empty(); }
  // The logged future as a Trajectory starting with the current state at t = 0.
  [[nodiscard]] Trajectory FutureTrajectory() const;
};

struct Agent {
  std::string id;
  AgentType type = AgentType::kVehicle;
  double length = 0.0, width = 0.0;
  std::vector<ObjectState> history;  // the frames of t = -1.5 .. 0 at which it was present
  std::vector<ObjectState> future;   // t > 0, at 2 Hz or denser, while it is present

  [[nodiscard]] bool PresentAtZero() const { return !history.empty() && history.back().t == 0.0; }
  [[nodiscard]] OrientedBox BoxAt(const ObjectState& s) const { return {s.pose, length, width}; }
};

struct LaneNeighbor {
  std::string id;
  bool same_direction = true;
};

// Plausibility bounds of the scene validator (ValidateScene) and the CommonRoad reader: a value beyond them is
// refused naming its field. Far beyond any real map or vehicle, far inside what the geometry computes safely.
inline constexpr double kMaxSceneCoordinate = 1e7;   // m, positions and map points
inline constexpr double kMaxSceneSpeed = 200.0;      // m/s
inline constexpr double kMaxSceneAcceleration = 100.0;  // m/s^2
inline constexpr double kMaxObjectSize = 100.0;      // m, box length and width

struct Lane {
  std::string id;
  Polyline centerline, left_boundary, right_boundary;  // all in the driving direction
  double speed_limit = kNaN;                            // m/s, when known
  std::vector<std::string> predecessors, successors;
  std::optional<LaneNeighbor> left, right;
  bool in_intersection = false;

  // The lane polygon: left boundary followed by the reversed right boundary.
  [[nodiscard]] std::vector<Vec2> Outline() const;
  // The outline as a polygon when it is a valid one; else the largest piece of its repair (AreaBetweenBounds, as
  // the CommonRoad import repairs real lanelets); nullopt when the bounds enclose no area.
  [[nodiscard]] std::optional<Polygon> OutlinePolygon() const;
};

struct MapArea {
  std::string id;
  AreaType type = AreaType::kRoadblock;
  Polygon polygon;
  std::vector<std::string> lane_ids;  // the lanes this area holds, when known
};

struct Map {
  std::vector<Lane> lanes;
  std::vector<MapArea> areas;

  [[nodiscard]] const Lane* FindLane(const std::string& id) const;
  // True when p lies strictly inside a drivable area polygon (shapely `contains`, boundary is outside).
  [[nodiscard]] bool InDrivableArea(const Vec2& p) const;
};

struct Route {
  std::vector<std::string> lane_ids;  // the lanes the ego is meant to follow, in order
  Command command = Command::kStraight;
};

struct Provenance {
  std::string dataset;      // "commonroad", "synthetic", ...
  std::string source;       // file the scene was cut from
  std::string ego_id;       // original id of the ego vehicle
  std::int64_t time_step = 0;  // original step index of t = 0
  double time_step_size = 0.1;
  Pose2 origin;             // global pose of the scene frame (ego rear axle at t = 0)
  std::string family;       // synthetic family, when known
  std::map<std::string, std::string> tags;  // anything else (location, benchmark id, seed, ...)
};

struct Scene {
  std::string id;
  Ego ego;
  std::vector<Agent> agents;
  Map map;
  Route route;
  Provenance provenance;
};

// Every problem found in `scene`, each "scene 'ID': FIELD: what is wrong"; empty when valid.
[[nodiscard]] std::vector<std::string> ValidateScene(const Scene& scene);
// Throws rewam::Error with the first problem (and the count of the others) when the scene is invalid.
void CheckScene(const Scene& scene);

}  // namespace rewam
