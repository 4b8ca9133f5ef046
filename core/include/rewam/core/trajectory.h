// rewam/core/trajectory.h: trajectories on a time grid.
//
// A Trajectory is a list of timed poses (t strictly increasing, seconds relative to the scene's t = 0) with
// optional per-sample speed and acceleration (NaN when unknown). The NAVSIM form is 8 poses at t = 0.5..4.0 s in
// the ego rear-axle frame at t = 0.
//
// ResampleLikeNavsim implements step 4 of NAVSIM's pipeline (pdms.md section 0): the reference is
// [initial pose at t = 0] + the given poses; query times t0 + k * step for k = 0..n are converted to integer
// microseconds by truncation (int(t * 1e6)) and clipped to the reference's [start, end]; x and y interpolate
// linearly in time, heading is unwrapped, interpolated linearly and wrapped to (-pi, pi].
#pragma once

#include <vector>

#include "rewam/core/geometry.h"

namespace rewam {

struct TrajectoryPoint {
  double t = 0.0;
  Pose2 pose;
  double v = std::numeric_limits<double>::quiet_NaN();  // speed along the heading, when known
  double a = std::numeric_limits<double>::quiet_NaN();  // longitudinal acceleration, when known
};

class Trajectory {
 public:
  Trajectory() = default;
  // Throws rewam::Error when times are not strictly increasing or a value is not finite.
  explicit Trajectory(std::vector<TrajectoryPoint> points, const std::string& what = "trajectory");
  [[nodiscard]] static Trajectory FromPoses(const std::vector<Pose2>& poses, double dt, double t0 = 0.0);

  [[nodiscard]] const std::vector<TrajectoryPoint>& Points() const { return points_; }
  [[nodiscard]] size_t Size() const { return points_.size(); }
  [[nodiscard]] bool Empty() const { return points_.empty(); }
  [[nodiscard]] const TrajectoryPoint& operator[](size_t i) const { return points_[i]; }
  [[nodiscard]] double StartTime() const { return points_.front().t; }
  [[nodiscard]] double EndTime() const { return points_.back().t; }
  [[nodiscard]] std::vector<Pose2> Poses() const;

  // Pose at time t by linear interpolation (heading along the shorter arc); t is clamped to the time range.
  [[nodiscard]] Pose2 PoseAt(double t) const;
  // The trajectory seen from `frame` (every pose mapped by frame^-1).
  [[nodiscard]] Trajectory ToLocal(const Pose2& frame) const;
  [[nodiscard]] Trajectory ToGlobal(const Pose2& frame) const;

 private:
  std::vector<TrajectoryPoint> points_;
};

// NAVSIM constants.
inline constexpr int kNavsimPoses = 8;
inline constexpr double kNavsimInterval = 0.5;

// The poses of `trajectory` at t = 0.5, 1.0, ..., 4.0 s (interpolated), as NAVSIM expects.
[[nodiscard]] std::vector<Pose2> ToNavsimPoses(const Trajectory& trajectory);

// pdms.md section 0 step 4: `poses` at t0 + interval * (1..n) after `initial` at t0, resampled to
// `num_states` states every `step` seconds from t0. Default: 8 poses at 0.5 s -> 41 states at 0.1 s.
[[nodiscard]] std::vector<Pose2> ResampleLikeNavsim(const Pose2& initial, const std::vector<Pose2>& poses,
                                                    double interval = kNavsimInterval, double step = 0.1,
                                                    int num_states = 41);

}  // namespace rewam
