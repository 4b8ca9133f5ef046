// Private: the multi-agent simulation behind the synthetic scenes (data.md section 3).
//
// Every participant (the ego included) moves along a fixed geometric path; its expert policy chooses the
// longitudinal acceleration at 10 Hz from
//   - IDM (Treiber, Hennecke, Helbing 2000): a = a_max [1 - (v / v0)^4 - (s*(v, dv) / gap)^2],
//     s* = s0 + max(0, v T + v dv / (2 sqrt(a_max b))), with v0 the desired speed capped by the path's curvature
//     envelope (lateral acceleration, yaw rate, yaw acceleration and lateral jerk kept under the comfort limits);
//   - leaders: any participant whose box lies on this path ahead (found from a precomputed sample map);
//   - conflict zones: for every pair of paths whose boxes can overlap away from their starts, a zone with entry
//     and exit arc lengths on both paths. The pair decides who goes first by gap acceptance: i may go first when
//     the other's arrival time exceeds i's time to clear the zone plus i's critical gap (style-dependent), plus a
//     right-of-way bonus. The decision is shared by the pair (so it is consistent), re-evaluated every step until
//     one of them enters (with hysteresis, and only when the new yielder can still stop comfortably). A yielder at
//     a crossing stops before the zone until the first has cleared it; at a merge it follows the other's
//     projection onto its own path (a virtual leader).
// Accelerations are clamped to [-b_hard, a_max], rate-limited (jerk) and, when braking at low speed, limited to
// k v so that a stop is smooth. Styles: alpha in [0, 1] from timid to assertive scales headway, gaps and rates.
#pragma once

#include <limits>
#include <string>
#include <vector>

#include "rewam/core/geometry.h"
#include "rewam/core/scene.h"

namespace rewam::synthetic {

inline constexpr double kDt = 0.1;
inline constexpr double kInf = std::numeric_limits<double>::infinity();

struct PathSample {
  double s, x, y, heading, curvature;
};

// A path with continuous heading and curvature, sampled densely and interpolated linearly in arc length.
class Path {
 public:
  void AppendLine(double length);
  // Appends a quintic Hermite curve from the current end to `end` (position and heading), second derivatives zero
  // at both ends (so the curvature starts and ends at zero and is continuous). Start a path with Start().
  void AppendQuintic(const Pose2& end, double tangent_scale = 1.0);
  // Circular arc of signed curvature (left positive) and length.
  void AppendArc(double curvature, double length);
  void Start(const Pose2& pose);

  [[nodiscard]] double Length() const { return samples_.empty() ? 0.0 : samples_.back().s; }
  [[nodiscard]] Pose2 PoseAt(double s) const;
  [[nodiscard]] double CurvatureAt(double s) const;
  [[nodiscard]] Pose2 End() const;
  [[nodiscard]] const std::vector<PathSample>& Samples() const { return samples_; }
  // Points every `step` metres in [s0, s1] shifted by `offset` to the left (for lane centrelines and boundaries).
  [[nodiscard]] std::vector<Vec2> Offset(double s0, double s1, double offset, double step = 1.0) const;

 private:
  void Push(double x, double y, double heading, double curvature);
  std::vector<PathSample> samples_;
};

struct Style {
  double alpha = 0.5;       // 0 timid .. 1 assertive
  double v_desired = 10.0;  // m/s
  double a_max = 1.5;       // m/s^2
  double b_comfort = 2.0;   // m/s^2
  double headway = 1.4;     // s
  double s0 = 2.0;          // m
  double critical_gap = 2.0;  // s, gap acceptance at crossings
  double merge_gap = 1.2;     // s, gap acceptance at merges
};

struct Participant {
  std::string id;
  AgentType type = AgentType::kVehicle;
  bool is_ego = false;
  bool is_static = false;
  double length = 4.6, width = 1.9;
  Path path;
  double s = 0.0, v = 0.0, a = 0.0;
  Style style;
  double priority = 0.0;  // right of way: the higher goes first on a tie (bonus per unit, seconds)
  // A scripted braking event (the braking leader): from brake_time on, v0 = brake_speed and b = brake_decel.
  double brake_time = kInf, brake_speed = 0.0, brake_decel = 2.0;

  // Logged states, one per simulation step, in the world frame (box centre).
  struct State {
    double t, x, y, heading, v, a;
  };
  std::vector<State> log;

  [[nodiscard]] double HalfDiagonal() const { return 0.5 * std::hypot(length, width); }
};

struct SimulationResult {
  std::vector<double> times;  // the logged times
  // For each conflict zone that involved the ego: who went first ("ego" or the other's id), for provenance.
  std::vector<std::string> ego_conflicts;
  int num_zones = 0;
};

// Simulates from t0 (the participants' initial states) to t1 at kDt, logging every step from t_log on.
[[nodiscard]] SimulationResult Simulate(std::vector<Participant>& participants, double t0, double t_log, double t1);

// Speed from which the participant on `path` at arc length s can still follow the curvature envelope.
[[nodiscard]] double CurvatureSpeedCap(double curvature, double dcurvature_ds);

}  // namespace rewam::synthetic
