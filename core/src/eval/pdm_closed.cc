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
        p.min_gap + std::max(0.0, v * p.headway + v * (v - v_lead) / (2.0 * std::sqrt(p.accel_max * p.decel_max)));
    const double s = std::max(gap, 1e-3);
    interaction = (s_star / s) * (s_star / s);
  }
  const double a = p.accel_max * (1.0 - free_term - interaction);
  return std::clamp(a, -p.decel_max, p.accel_max);
}

Polyline OffsetPath(const Polyline& path, double offset) {
  if (offset == 0.0 || path.Size() < 2) return path;
  std::vector<Vec2> pts;
  const double length = path.Length();
  const int n = std::max(2, static_cast<int>(std::ceil(length)) + 1);
  for (int i = 0; i < n; ++i) {
    const double s = std::min(length, static_cast<double>(i));
    const Pose2 p = path.PoseAt(s);
    pts.push_back(p.Position() + offset * Vec2(-std::sin(p.heading), std::cos(p.heading)));
  }
  return Polyline(std::move(pts));
}

std::vector<Pose2> UnrollIdm(const Scene& scene, const Polyline& path, double target_speed,
                             const Observation& forecast, const IdmParameters& p) {
  const VehicleParameters& vehicle = VehicleParameters::Pacifica();
  const Pose2 start = scene.ego.Current().pose;
  std::vector<Pose2> out{start};
  double s = path.Project(start.Position()).s;
  double v = std::max(0.0, scene.ego.speed);
  const double half_width = 0.5 * vehicle.width;
  const double front = vehicle.FrontLength();
  for (int k = 0; k < kNumStates - 1; ++k) {
    const size_t frame = std::min(static_cast<size_t>(k), forecast.frames.size() - 1);
    double gap = path.Length() - s - front;  // the end of the path stops the ego
    double v_lead = 0.0;
    if (!forecast.frames.empty()) {
      for (const ObservedBox& b : forecast.frames[frame]) {
        double s_min = std::numeric_limits<double>::infinity();
        bool near = false, left = false, right = false;
        for (const Vec2& c : b.corners) {
          const auto pr = path.Project(c);
          s_min = std::min(s_min, pr.s);
          if (std::abs(pr.lateral) < half_width) near = true;
          (pr.lateral > 0 ? left : right) = true;
        }
        const auto pc = path.Project(b.center);
        // On the path: a corner within half the ego width of it, or corners on both sides of it (straddling).
        if (!(near || (left && right && pc.distance <= (b.corners[0] - b.center).norm()))) continue;
        if (pc.s <= s) continue;  // behind the rear axle
        const double g = s_min - s - front;
        if (g < gap) {
          gap = g;
          const double h = path.HeadingAt(pc.s);
          v_lead = b.vx * std::cos(h) + b.vy * std::sin(h);
        }
      }
    }
    const double a = IdmAcceleration(v, target_speed, gap, v_lead, p);
    v = std::max(0.0, v + a * kStep);
    s = std::min(path.Length(), s + v * kStep);
    out.push_back(path.PoseAt(s));
  }
  return out;
}

PdmClosedResult RunPdmClosed(const Scene& scene, const DrivableMap& map, const Centerline& centerline,
                             const PdmClosedOptions& options) {
  const Observation forecast = ConstantVelocityObservation(scene);
  const EgoState initial = InitialEgoState(scene);
  std::vector<std::vector<EgoState>> proposals;
  for (double offset : options.lateral_offsets) {
    const Polyline path = OffsetPath(centerline.path, offset);
    for (double fraction : options.speed_fractions) {
      const auto poses = UnrollIdm(scene, path, fraction * centerline.speed_limit, forecast, options.idm);
      proposals.push_back(SimulateProposal(initial, poses));
    }
  }
  if (proposals.empty()) throw Error("PDM-Closed: no proposals (empty speed_fractions or lateral_offsets)");
  const auto scores = ScoreProposals(proposals, forecast, map, centerline.path, {});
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
