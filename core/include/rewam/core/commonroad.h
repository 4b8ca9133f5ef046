// rewam/core/commonroad.h: CommonRoad XML recordings (schema 2020a and 2018b) and the scene cutter.
//
// Reading (data.md section 2): lanelets (left and right bounds in the driving direction, predecessors, successors,
// adjacent lanes with their driving direction, type, traffic-sign references, 2018b <speedLimit>), traffic signs
// (US R2-1 with <additionalValue> = speed limit in m/s), intersections (incomings and their successor lanelets),
// dynamic obstacles (2020a <dynamicObstacle>; 2018b <obstacle> with <role>dynamic</role>) with their rectangle and
// one state per time step, and planning problems. A value is <exact>v</exact> or an interval, whose midpoint is
// taken. Anything malformed raises rewam::Error naming the file and the element (with its id).
//
// Cutting scenes (CutScenes): every recorded vehicle is a candidate ego at steps k with 1.5 s of recorded past and
// at least `min_future` of recorded future, one scene every `stride` seconds per vehicle. In the scene:
//   frame      = the ego's rear axle at step k. The rear axle sits rear_length = 1.127 / 5.176 * L ahead of the
//                back of the box (the Pacifica's ratio), i.e. (L/2 - rear_length) behind the recorded box centre,
//                along the recorded orientation; the wheel base is 3.089 / 5.176 * L.
//   ego        = history at k-15, k-10, k-5, k; future at k+1 .. k+50 (as far as recorded, >= min_future).
//   agents     = every other vehicle within `agent_radius` of the ego at step k (box centres), nearest first,
//                followed by vehicles that enter within that radius later in the horizon; history at 2 Hz where
//                present, future at 10 Hz where present, box centres.
//   map        = lanelets with a point within `map_radius`; drivable area = roadblocks (groups of lanelets joined
//                side by side in the same driving direction: leftmost left bound + reversed rightmost right bound)
//                and intersection lanelets; lanelets whose group outline is not a simple polygon fall back to one
//                polygon per lanelet. A lanelet whose own outline (left bound + reversed right bound) is not a
//                valid polygon is repaired, not refused: its area is AreaBetweenBounds (geometry.h), one polygon
//                per piece; the recording keeps a warning per repaired lanelet and every scene whose map holds
//                one names it in provenance tag "repaired_lanelets" (counted by `rewam info`).
//   route      = the lanelets the ego's box centre passes through over its recorded future, chained along the
//                lanelet graph; command = left / right when the route's heading turns by more than 30 degrees
//                between the ego's position now and at the end of its future, else straight.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "rewam/core/scene.h"

namespace rewam {

struct CrLanelet {
  std::int64_t id = 0;
  std::vector<Vec2> left, right;  // in the driving direction
  std::vector<std::int64_t> predecessors, successors;
  std::optional<std::int64_t> adjacent_left, adjacent_right;
  bool adjacent_left_same = true, adjacent_right_same = true;
  std::vector<std::string> types;  // <laneletType>
  std::vector<std::int64_t> traffic_signs;
  double speed_limit = kNaN;  // m/s, from the 2018b <speedLimit> or a referenced R2-1 sign
  // Why `left + reversed right` is not a valid polygon ("" when it is); such a lanelet's area is `area`.
  std::string defect;
  std::vector<Polygon> area;  // the repaired area's pieces, largest first (empty when defect is "")
};

struct CrState {
  std::int64_t step = 0;
  Pose2 pose;  // box centre, orientation
  double velocity = kNaN;
  double acceleration = kNaN;
};

struct CrObstacle {
  std::int64_t id = 0;
  std::string type;  // car, truck, bus, ...
  double length = 0.0, width = 0.0;
  std::vector<CrState> states;  // strictly increasing consecutive steps

  [[nodiscard]] std::int64_t FirstStep() const { return states.front().step; }
  [[nodiscard]] std::int64_t LastStep() const { return states.back().step; }
  [[nodiscard]] const CrState* At(std::int64_t step) const;
};

struct CrIntersection {
  std::int64_t id = 0;
  std::vector<std::int64_t> incoming_lanelets, crossing_lanelets;  // crossing = successors right/straight/left
};

struct CommonRoadRecording {
  std::string path;
  std::string version;       // "2020a" or "2018b"
  std::string benchmark_id;
  double time_step_size = 0.1;
  std::string location;
  std::vector<std::string> tags;
  std::vector<CrLanelet> lanelets;
  std::map<std::int64_t, double> sign_speed_limits;  // traffic sign id -> m/s
  std::vector<CrIntersection> intersections;
  std::vector<CrObstacle> obstacles;
  int planning_problems = 0;
  std::vector<std::string> warnings;  // one line per repaired lanelet: file, lanelet id, defect, repair
};

// The largest time step accepted (10^6 steps, 27.8 hours at 0.1 s): the scene cutter's loops are bounded by it.
inline constexpr std::int64_t kMaxCommonRoadStep = 1000000;

// Throws rewam::Error for unreadable, truncated or malformed XML, an unknown commonRoadVersion, missing elements,
// non-finite values, values beyond plausibility bounds (coordinates 1e7 m, orientations 1000 rad, speeds 200 m/s,
// accelerations 100 m/s^2, box sizes 100 m), duplicate obstacle ids, a bound of fewer than 2 points, a time step outside [0, kMaxCommonRoadStep], an obstacle
// whose states are not in strictly increasing time order, and a lanelet whose outline cannot be repaired into any
// area (two bounds that enclose nothing). A lanelet whose outline is an invalid polygon is repaired (see above).
[[nodiscard]] CommonRoadRecording ReadCommonRoad(const std::string& path);
[[nodiscard]] CommonRoadRecording ParseCommonRoad(const std::string& xml, const std::string& where);

struct CutOptions {
  double stride = 2.0;        // seconds between the t = 0 of two scenes of the same ego
  double min_future = 4.0;    // seconds of recorded future the ego needs
  double agent_radius = 80.0;
  double map_radius = 100.0;
  int max_scenes = 0;         // 0 = no limit

  void Validate() const;
};

struct CutReport {
  int candidates = 0;       // (vehicle, step) pairs with enough past and future
  int scenes = 0;
  int dropped_invalid = 0;  // failed ValidateScene (reasons in `problems`)
  std::vector<std::string> problems;
  // When no scene was cut: why, in one line (the recording's span against history + min_future, the longest
  // vehicle track, gaps in the tracks, or the scenes' validation problem); "" when scenes were cut.
  std::string no_scene_reason;
};

[[nodiscard]] std::vector<Scene> CutScenes(const CommonRoadRecording& recording, const CutOptions& options = {},
                                           CutReport* report = nullptr);

}  // namespace rewam
