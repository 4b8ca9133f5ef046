// rewam/core/eval/pdm_closed.h: PDM-Closed (pdms.md section 5), the ego-progress reference and a planner.
//
// Proposals: paths {centreline, centreline offset by -1 m, +1 m} x IDM target speeds {0.2, 0.4, 0.6,
// 0.8, 1.0} x the lane speed limit (15 m/s when unknown), 15 in all, in that order. Each is unrolled over 4 s
// at 10 Hz: the rear axle moves along the path with the IDM law
//   a = a_max (1 - (v / v0)^4 - (s* / s)^2),  s* = s0 + v T + v (v - v_lead) / (2 sqrt(a_max b)),
// clipped to [-decel_max, a_max], s0 = 1 m, T = 1.5 s, a_max = 1.5, b = decel_max = 3 m/s^2; v <- max(0, v +
// a dt), progress += v dt. The leader is the nearest forecast box (constant velocity of the agents at t = 0
// within 100 m) ahead along the path whose corners reach within half the ego width of the path (or straddle
// it); the gap is from the ego front bumper to the box's nearest projected corner; the end of the path is a
// stopped leader. (NAVSIM's generator intersects an occupancy map with the path corridor; this corridor test
// is our simplification of it.) Each unrolled proposal is simulated (LQR + bicycle, simulator.h) and scored
// with the PDM scorer against the forecast; the first best-scoring proposal is kept.
#pragma once

#include <vector>

#include "rewam/core/eval/pdms.h"

namespace rewam::eval {

struct IdmParameters {
  double min_gap = 1.0;
  double headway = 1.5;
  double accel_max = 1.5;
  double decel_max = 3.0;
  double exponent = 4.0;
};

struct PdmClosedOptions {
  std::vector<double> speed_fractions = {0.2, 0.4, 0.6, 0.8, 1.0};
  std::vector<double> lateral_offsets = {0.0, -1.0, 1.0};
  IdmParameters idm;
  TrackerParameters tracker;  // the LQR tracker simulating each proposal (simulator.h)
};

// The IDM acceleration for speed v, target v0, gap (metres, +inf when free) and leader speed.
[[nodiscard]] double IdmAcceleration(double v, double v0, double gap, double v_lead,
                                     const IdmParameters& p = {});

// Unrolls IDM along `path` for 40 steps of 0.1 s from the scene's ego state. Returns 41 rear-axle poses:
// [the ego pose at t = 0, then the path poses at the unrolled progress].
[[nodiscard]] std::vector<Pose2> UnrollIdm(const Scene& scene, const Polyline& path, double target_speed,
                                           const Observation& forecast, const IdmParameters& p = {});

// `path` moved sideways by `offset` metres (left positive): every vertex moves along the normal of the chord
// through its two neighbours.
[[nodiscard]] Polyline OffsetPath(const Polyline& path, double offset);

struct PdmClosedResult {
  std::vector<EgoState> states;  // the chosen proposal's 41 simulated states
  int best = -1;
  std::vector<double> scores;  // PDMS of every proposal against the forecast
};

[[nodiscard]] PdmClosedResult RunPdmClosed(const Scene& scene, const DrivableMap& map,
                                           const Centerline& centerline,
                                           const PdmClosedOptions& options = {});

}  // namespace rewam::eval
