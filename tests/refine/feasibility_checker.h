// An independent judge of the refiner's "feasible" (issue 28): written apart from refine::Verify and sharing none
// of its code path. For results on the default grid (NAVSIM's 40 x 0.1 s, kSteps x kDt). A RefineResult that claims
// feasible must pass every check here:
//   reach      every returned pose (dense, 0.1 s) lies within what any motion with |acceleration| <= A can reach
//              from the initial state: |p(t) - p0 - v0 t dir(h0)| <= A t^2 / 2 + slack, with A the largest
//              acceleration the comfort bounds allow, hypot(max(|lon min|, lon max), lat) (strict: no trajectory
//              within the bounds breaks it, whatever its shape);
//   metric     the scene's PDMS evaluator (eval::SceneEvaluator: LQR tracking + bicycle as NAVSIM, its comfort,
//              drivable area and at-fault collisions) on the returned 8 poses: comfort 1, DAC 1, NC 1;
//   overlap    the ego box (rear axle -> box from the vehicle) at each returned 0.1 s pose against every obstacle's
//              box at the same time, as Boost.Geometry polygons (rewam::Polygon::Intersects; the verification
//              uses separating axes), from t = 0;
//   drivable   (when the refiner had a map) every corner of those boxes covered by one of the scene's drivable
//              polygons (rewam::Polygon::Covers one by one; the verification uses a smooth field and
//              DrivableMap::InDrivable).
#pragma once

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "rewam/core/eval/pdms.h"
#include "rewam/core/geometry.h"
#include "rewam/core/scene.h"
#include "rewam/refine/refiner.h"

namespace rewam::refine::testing {

struct CheckerVerdict {
  bool reach = true, metric = true, overlap = true, drivable = true;
  std::string why;  // the first failure, empty when all hold
  [[nodiscard]] bool Accepts() const { return reach && metric && overlap && drivable; }
};

// The 41 returned poses at 0.1 s from t = 0: the result's dense trajectory, or (the input returned by the metric
// guard, which has none) the initial pose and the 8 returned poses linearly interpolated.
inline std::vector<Pose2> ReturnedPoses(const RefineResult& r, const InitialState& initial) {
  std::vector<Pose2> out;
  if (r.dense.Size() >= 2) {
    for (int k = 0; k <= kSteps; ++k) out.push_back(r.dense.PoseAt(k * kDt));
    return out;
  }
  std::vector<TrajectoryPoint> pts = {{0.0, initial.pose}};
  for (size_t i = 0; i < r.resampled.size(); ++i) pts.push_back({0.5 * static_cast<double>(i + 1), r.resampled[i]});
  const Trajectory t(std::move(pts), "returned");
  for (int k = 0; k <= kSteps; ++k) out.push_back(t.PoseAt(k * kDt));
  return out;
}

// `area`: the scene's drivable polygons (eval::DrivableMap::FromScene with a radius beyond the horizon's reach).
inline CheckerVerdict CheckIndependently(const eval::SceneEvaluator& evaluator, const std::vector<Polygon>& area,
                                         const RefineInput& input, const RefineResult& r, bool drivable_checked,
                                         const Limits& limits = {}) {
  CheckerVerdict v;
  const auto fail = [&](bool* flag, const std::string& why) {
    if (v.why.empty()) v.why = why;
    *flag = false;
  };
  const std::vector<Pose2> poses = ReturnedPoses(r, input.initial);
  const Vec2 p0 = input.initial.pose.Position();
  const Vec2 d0(std::cos(input.initial.pose.heading), std::sin(input.initial.pose.heading));
  const double a_max = std::hypot(std::max(-limits.lon_accel_min, limits.lon_accel_max), limits.lat_accel);
  for (size_t k = 1; k < poses.size(); ++k) {
    const double t = static_cast<double>(k) * kDt;
    const Vec2 drift = poses[k].Position() - p0 - input.initial.speed * t * d0;
    if (drift.norm() > 0.5 * a_max * t * t + 0.05) {
      fail(&v.reach, "pose at t=" + std::to_string(t) + " is " + std::to_string(drift.norm()) +
                         " m from the unaccelerated motion, more than " + std::to_string(0.5 * a_max * t * t) +
                         " m (|a| <= " + std::to_string(a_max) + ")");
      break;
    }
  }
  if (r.resampled.size() == static_cast<size_t>(kNavsimPoses)) {
    const eval::SubScores s = evaluator.Evaluate(r.resampled);
    if (s.comfort < 1.0) fail(&v.metric, "PDMS comfort 0");
    if (s.dac < 1.0) fail(&v.metric, "PDMS DAC 0");
    if (s.nc < 1.0) fail(&v.metric, "PDMS NC " + std::to_string(s.nc));
  }
  for (size_t k = 0; k < poses.size() && v.overlap; ++k) {
    const double t = static_cast<double>(k) * kDt;
    const Polygon ego = Polygon::FromBox(input.vehicle.BoxAt(poses[k]));
    for (const Obstacle& ob : input.obstacles) {
      if (ob.center.Empty() || t < ob.center.StartTime() - 1e-9 || t > ob.center.EndTime() + 1e-9) continue;
      if (ego.Intersects(Polygon::FromBox(OrientedBox{ob.center.PoseAt(t), ob.length, ob.width}))) {
        fail(&v.overlap, "box overlaps '" + ob.id + "' at t=" + std::to_string(t));
        break;
      }
    }
  }
  if (drivable_checked) {
    for (size_t k = 0; k < poses.size() && v.drivable; ++k) {
      for (const Vec2& c : input.vehicle.BoxAt(poses[k]).Corners()) {
        const bool covered = std::any_of(area.begin(), area.end(), [&](const Polygon& p) { return p.Covers(c); });
        if (!covered) {
          fail(&v.drivable, "corner outside the drivable polygons at t=" + std::to_string(k * kDt));
          break;
        }
      }
    }
  }
  return v;
}

}  // namespace rewam::refine::testing
