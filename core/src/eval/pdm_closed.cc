#include "rewam/core/eval/pdm_closed.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "rewam/core/error.h"

namespace rewam::eval {

double IdmAcceleration(double v, double v0, double gap, double v_lead, const IdmParameters& p) {
  const double free_term = v0 > 0.0 ? std::pow(std::max(v, 0.0) / v0, p.exponent) : 1.0;
  double interaction = 0.0;
  if (std::isfinite(gap)) {
    const double s_star =
        p.min_gap +
        std::max(0.0, v * p.headway + v * (v - v_lead) / (2.0 * std::sqrt(p.accel_max * p.decel_max)));
    const double s = std::max(gap, 1e-3);
    interaction = (s_star / s) * (s_star / s);
  }
  const double a = p.accel_max * (1.0 - free_term - interaction);
  return std::clamp(a, -p.decel_max, p.accel_max);
}

Polyline OffsetPath(const Polyline& path, double offset) {
  if (offset == 0.0 || path.Size() < 2) return path;
  // Each vertex moves along the normal of the chord through its neighbours (the segment itself at the ends).
  const auto& p = path.Points();
  std::vector<Vec2> pts;
  pts.reserve(p.size());
  for (size_t i = 0; i < p.size(); ++i) {
    const Vec2 t = (p[std::min(i + 1, p.size() - 1)] - p[i > 0 ? i - 1 : 0]).normalized();
    pts.push_back(p[i] + offset * Vec2(-t.y(), t.x()));
  }
  return Polyline(std::move(pts));
}

namespace {

// The forecast boxes on `path`, per frame: the arc length of the box centre, of its nearest corner, and its
// speed along the path. Computed once per path and shared by the five target speeds.
struct PathObstacle {
  double s_center = 0.0, s_min = 0.0, v_along = 0.0;
};
using PathObstacles = std::vector<std::vector<PathObstacle>>;

PathObstacles FindPathObstacles(const Polyline& path, const Observation& forecast, double half_width) {
  PathObstacles out(forecast.frames.size());
  Eigen::AlignedBox2d path_box;
  for (const Vec2& q : path.Points()) path_box.extend(q);
  for (size_t k = 0; k < forecast.frames.size(); ++k) {
    for (const ObservedBox& b : forecast.frames[k]) {
      const double radius = (b.corners[0] - b.center).norm();
      // The path lies in its box, so a centre farther than radius + half_width from the box is farther from
      // the path too (the exact test below would drop it).
      if (!path_box.isEmpty() && path_box.exteriorDistance(b.center) > radius + half_width) continue;
      const auto pc = path.Project(b.center);
      if (pc.distance > radius + half_width)
        continue;  // no corner can be within half the ego width of the path
      double s_min = std::numeric_limits<double>::infinity();
      bool near = false, left = false, right = false;
      for (const Vec2& c : b.corners) {
        const auto pr = path.Project(c);
        s_min = std::min(s_min, pr.s);
        if (std::abs(pr.lateral) < half_width) near = true;
        (pr.lateral > 0 ? left : right) = true;
      }
      // On the path: a corner within half the ego width of it, or corners on both sides of it (straddling).
      if (!(near || (left && right && pc.distance <= radius))) continue;
      const double h = path.HeadingAt(pc.s);
      out[k].push_back({pc.s, s_min, b.vx * std::cos(h) + b.vy * std::sin(h)});
    }
  }
  return out;
}

std::vector<Pose2> Unroll(const Scene& scene, const Polyline& path, double target_speed,
                          const PathObstacles& obstacles, const IdmParameters& p) {
  const VehicleParameters& vehicle = scene.ego.vehicle;
  const Pose2 start = scene.ego.Current().pose;
  std::vector<Pose2> out{start};
  double s = path.Project(start.Position()).s;
  double v = std::max(0.0, scene.ego.speed);
  const double front = vehicle.FrontLength();
  for (int k = 0; k < kNumStates - 1; ++k) {
    double gap = path.Length() - s - front;  // the end of the path stops the ego
    double v_lead = 0.0;
    if (!obstacles.empty()) {
      for (const PathObstacle& o : obstacles[std::min(static_cast<size_t>(k), obstacles.size() - 1)]) {
        if (o.s_center <= s) continue;  // behind the rear axle
        const double g = o.s_min - s - front;
        if (g < gap) gap = g, v_lead = o.v_along;
      }
    }
    const double a = IdmAcceleration(v, target_speed, gap, v_lead, p);
    v = std::max(0.0, v + a * kStep);
    s = std::min(path.Length(), s + v * kStep);
    out.push_back(path.PoseAt(s));
  }
  return out;
}

// The part of `path` from `behind` metres behind to `ahead` metres ahead of the projection of `p`
// (projections on the whole path are what the scorer needs; the generator only needs the stretch the ego can
// reach in 4 s).
Polyline Crop(const Polyline& path, const Vec2& p, double behind, double ahead) {
  const double s0 = path.Project(p).s;
  const double a = std::max(0.0, s0 - behind), b = std::min(path.Length(), s0 + ahead);
  std::vector<Vec2> pts{path.PointAt(a)};
  const auto& all = path.Points();
  const auto& s = path.ArcLengths();
  for (size_t i = 0; i < all.size(); ++i)
    if (s[i] > a && s[i] < b) pts.push_back(all[i]);
  pts.push_back(path.PointAt(b));
  if (pts.size() < 2 || b - a < 1e-6) return path;
  return Polyline(std::move(pts));
}

}  // namespace

std::vector<Pose2> UnrollIdm(const Scene& scene, const Polyline& path, double target_speed,
                             const Observation& forecast, const IdmParameters& p) {
  const double half_width = 0.5 * scene.ego.vehicle.width;
  return Unroll(scene, path, target_speed, FindPathObstacles(path, forecast, half_width), p);
}

PdmClosedResult RunPdmClosed(const Scene& scene, const DrivableMap& map, const Centerline& centerline,
                             const PdmClosedOptions& options) {
  const Observation forecast = ConstantVelocityObservation(scene);
  const EgoState initial = InitialEgoState(scene);
  std::vector<std::vector<EgoState>> proposals;
  const double half_width = 0.5 * scene.ego.vehicle.width;
  // 4 s at up to 1.5 m/s^2 above the limit, plus the IDM look-ahead.
  const double reach = 4.0 * (std::max(scene.ego.speed, centerline.speed_limit) + 6.0) + 200.0;
  const Polyline local = Crop(centerline.path, scene.ego.Current().pose.Position(), 20.0, reach);
  for (double offset : options.lateral_offsets) {
    const Polyline path = OffsetPath(local, offset);
    const PathObstacles obstacles = FindPathObstacles(path, forecast, half_width);
    for (double fraction : options.speed_fractions) {
      const auto poses = Unroll(scene, path, fraction * centerline.speed_limit, obstacles, options.idm);
      proposals.push_back(SimulateProposal(initial, poses, kStep, options.tracker));
    }
  }
  if (proposals.empty()) throw Error("PDM-Closed: no proposals (empty speed_fractions or lateral_offsets)");
  const auto scores = ScoreProposals(proposals, forecast, map, centerline.path, {}, {}, scene.ego.vehicle);
  PdmClosedResult r;
  double best = -1.0;
  for (size_t i = 0; i < scores.size(); ++i) {
    r.scores.push_back(scores[i].pdms);
    if (scores[i].pdms > best) best = scores[i].pdms, r.best = static_cast<int>(i);
  }
  r.states = proposals[static_cast<size_t>(r.best)];
  return r;
}

}  // namespace rewam::eval
