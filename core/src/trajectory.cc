#include "rewam/core/trajectory.h"

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "rewam/core/angles.h"
#include "rewam/core/error.h"

namespace rewam {

Trajectory::Trajectory(std::vector<TrajectoryPoint> points, const std::string& what) : points_(std::move(points)) {
  for (size_t i = 0; i < points_.size(); ++i) {
    const auto& p = points_[i];
    const std::string at = what + "[" + std::to_string(i) + "]";
    if (!std::isfinite(p.t) || !std::isfinite(p.pose.x) || !std::isfinite(p.pose.y) || !std::isfinite(p.pose.heading))
      throw Error(at + ": time and pose must be finite");
    if (i > 0 && !(p.t > points_[i - 1].t)) throw Error(at + ".t: times must be strictly increasing");
  }
}

Trajectory Trajectory::FromPoses(const std::vector<Pose2>& poses, double dt, double t0) {
  std::vector<TrajectoryPoint> pts;
  pts.reserve(poses.size());
  for (size_t i = 0; i < poses.size(); ++i) pts.push_back({t0 + dt * static_cast<double>(i), poses[i]});
  return Trajectory(std::move(pts));
}

std::vector<Pose2> Trajectory::Poses() const {
  std::vector<Pose2> out;
  out.reserve(points_.size());
  for (const auto& p : points_) out.push_back(p.pose);
  return out;
}

Pose2 Trajectory::PoseAt(double t) const {
  if (points_.empty()) throw Error("trajectory: PoseAt on an empty trajectory");
  if (t <= points_.front().t) return points_.front().pose;
  if (t >= points_.back().t) return points_.back().pose;
  const auto it = std::upper_bound(points_.begin(), points_.end(), t,
                                   [](double v, const TrajectoryPoint& p) { return v < p.t; });
  const auto& b = *it;
  const auto& a = *(it - 1);
  const double f = (t - a.t) / (b.t - a.t);
  return {a.pose.x + f * (b.pose.x - a.pose.x), a.pose.y + f * (b.pose.y - a.pose.y),
          InterpolateAngle(a.pose.heading, b.pose.heading, f)};
}

Trajectory Trajectory::ToLocal(const Pose2& frame) const {
  Trajectory out = *this;
  const Pose2 inv = frame.Inverse();
  for (auto& p : out.points_) p.pose = Compose(inv, p.pose);
  return out;
}

Trajectory Trajectory::ToGlobal(const Pose2& frame) const {
  Trajectory out = *this;
  for (auto& p : out.points_) p.pose = Compose(frame, p.pose);
  return out;
}

std::vector<Pose2> ToNavsimPoses(const Trajectory& trajectory) {
  std::vector<Pose2> out;
  for (int k = 1; k <= kNavsimPoses; ++k) out.push_back(trajectory.PoseAt(kNavsimInterval * k));
  return out;
}

std::vector<Pose2> ResampleLikeNavsim(const Pose2& initial, const std::vector<Pose2>& poses, double interval,
                                      double step, int num_states) {
  // Reference times in integer microseconds, as nuPlan's TimePoint stores them.
  std::vector<std::int64_t> times{0};
  std::vector<Pose2> ref{initial};
  for (size_t i = 0; i < poses.size(); ++i) {
    times.push_back(static_cast<std::int64_t>(interval * static_cast<double>(i + 1) * 1e6));
    ref.push_back(poses[i]);
  }
  std::vector<double> headings;
  for (const auto& p : ref) headings.push_back(p.heading);
  headings = UnwrapAngles(headings);

  std::vector<Pose2> out;
  out.reserve(static_cast<size_t>(num_states));
  for (int k = 0; k < num_states; ++k) {
    auto t = static_cast<std::int64_t>(step * k * 1e6);  // int(t_s * 1e6): truncation
    t = std::clamp(t, times.front(), times.back());
    size_t j = std::upper_bound(times.begin(), times.end(), t) - times.begin();
    j = std::clamp<size_t>(j, 1, times.size() - 1);
    const double f = static_cast<double>(t - times[j - 1]) / static_cast<double>(times[j] - times[j - 1]);
    out.push_back({ref[j - 1].x + f * (ref[j].x - ref[j - 1].x), ref[j - 1].y + f * (ref[j].y - ref[j - 1].y),
                   WrapAngle(headings[j - 1] + f * (headings[j] - headings[j - 1]))});
  }
  return out;
}

}  // namespace rewam
