// rewam/core/eval/pdms.h: NAVSIM's PDM Score, v1.1 (PDMS) and v2 (EPDMS) (pdms.md sections 0, 1, 2, 7).
//
// Pipeline for one scene and one submitted trajectory of 8 poses (ego rear-axle frame at t = 0):
//   reference = ResampleLikeNavsim(8 poses) (41 states at 0.1 s); states = SimulateProposal(reference)
//   (simulator.h); the PDM-Closed reference (pdm_closed.h) is simulated alongside, and both are scored
//   together.
// Per proposal and step t = 0..40, with the ego box (the Pacifica unless the scene records another) at the
// simulated rear axle:
//   MULTIPLE_LANES(t)    more than one lane polygon contains a corner and no lane polygon contains all four;
//   NON_DRIVABLE(t)      some corner lies in no drivable polygon (roadblock, intersection, carpark);
//   ONCOMING(t)          the box centre lies in no on-route lane polygon (on-route lanes: the route lanes and every
//                        lane of an area that holds a route lane, as nuPlan takes all lanes of the route roadblocks).
//   (containment is strict: points on a boundary are outside, as shapely's `contains`).
// NC   in {0, 0.5, 1}: for each object box intersecting the ego box at frame t (tokens in the ignore set
// skipped):
//      ego speed <= 0.05 -> stopped ego; static object or first-seen speed <= 0.05 -> stopped track; object
//      centre behind (angle from the ego heading > 150 deg) -> rear; front bumper FL-FR hits it -> front;
//      else lateral. At fault: front, stopped track, or lateral while MULTIPLE_LANES or NON_DRIVABLE -> NC =
//      min(NC, 0 for vehicles / pedestrians / bicycles, 0.5 for static objects); otherwise the token joins
//      the ignore set.
// DAC  in {0, 1}: 0 iff NON_DRIVABLE at any step.
// DDC  in {0, 0.5, 1}: d_t = |c_t - c_{t-1}| where ONCOMING (v2: and the centre is not in an intersection),
// else 0;
//      P = max_t sum_{k=t-10..t} d_k; DDC = 1 if P < 2, 0.5 if P < 6, else 0.
// TTC  in {0, 1}: for t = 0..40 (v2: 0..31) and k in {0, 3, 6, 9}: the ego box at t moved by v_t k dt along
// h_t,
//      against observation frame t + k; skipped when v_t < 0.005 or the token is in TTC's own ignore set; 0
//      when the object is ahead (< 30 deg), or when (MULTIPLE_LANES or NON_DRIVABLE or the rear axle is in an
//      intersection) and the object is not behind (<= 150 deg); otherwise the token joins the ignore set.
// EP   raw_i = max(0, s(c_40) - s(c_0)) with s the arc length of the projection on the centreline.
//      v1.1: m_i = NC DAC, r_i = raw_i m_i, M = max_i r_i; EP_i = r_i / M if M > 5, else 1 (0 where m_i = 0).
//      v2:   m_i = NC DAC DDC TLC, M = max_i raw_i m_i; EP_i = clip(raw_i / M, 0, 1) if M > 5, else 1.
// C    in {0, 1}: all six comfort checks (comfort.h) pass on the 41 states.
// LK   (v2) in {0, 1}: 0 once the centre is > 0.5 m from the centreline for 20 consecutive steps
// (intersection
//      steps skipped without resetting the count).
// TLC  (v2) in {0, 1}: red lights; scenes carry no traffic-light state yet, so TLC = 1.
// HC   (v2): the comfort checks (v2 windows) on the past ego states (interpolated at 0.1 s from the 4 logged
//      frames, the last dropped) followed by the 41 simulated states.
// Scores: PDMS = NC DAC (5 TTC + 5 EP + 2 C) / 12;  EPDMS = NC DAC DDC TLC (5 EP + 5 TTC + 2 LK + 2 HC) / 14
//   (one-stage: EC and its weight are dropped), after the human filter: every sub-metric where the simulated
//   human trajectory scores 0 is set to 1 for the agent (NC = 0.5 for the human does not trigger it).
// Dataset scores are plain means over scenes.
#pragma once

#include <array>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "rewam/core/eval/comfort.h"
#include "rewam/core/eval/simulator.h"
#include "rewam/core/geometry.h"
#include "rewam/core/scene.h"

namespace rewam::eval {

inline constexpr int kNumStates = 41;          // 0..4 s at 0.1 s
inline constexpr int kNumObservedFrames = 51;  // 0..5 s at 0.1 s
inline constexpr double kStep = 0.1;

// Which logged agent states the log-replay observation interpolates (LogReplayObservation).
enum class AgentRate {
  k10Hz,  // every logged state in [0, 5] s (the recordings' own rate: 10 Hz for NGSIM and the synthetic scenes)
  k2Hz,   // NAVSIM's metric cache: only the states at t = 0, 0.5, ..., 5.0 s, then interpolated to 10 Hz
};
// "10" / "2".
[[nodiscard]] const char* ToString(AgentRate rate);
// Parses "10" or "2"; throws rewam::Error naming the accepted values otherwise.
[[nodiscard]] AgentRate ParseAgentRate(const std::string& name);

struct PdmsOptions {
  bool extended = false;  // false: v1.1 PDMS; true: v2 EPDMS (computed in addition to PDMS)
  // The LQR tracker of every simulation SceneEvaluator runs (the agent, PDM-Closed's proposals and its
  // re-simulation, the human of the v2 filter). tracker.jerk_form = kNavsim (the default) is the jerk matrix
  // NAVSIM executes, kIntended the first difference it documents (simulator.h).
  TrackerParameters tracker;
  // The agents of the metric observation: every logged state (default) or NAVSIM's 2 Hz frames.
  AgentRate agent_rate = AgentRate::k10Hz;
  double map_radius = 100.0;
  double stopped_speed_collision = 0.05;
  double stopped_speed_ttc = 5e-3;
  double progress_threshold = 5.0;
  double ddc_compliance = 2.0, ddc_violation = 6.0;
  int ddc_horizon = 10;
  double lk_distance = 0.5;
  int lk_steps = 20;
};

// One observed object in one frame.
struct ObservedBox {
  int track = 0;                // index into Observation::tracks
  std::array<Vec2, 4> corners;  // FL, RL, RR, FR
  Vec2 center;
  double heading = 0.0;
  double vx = 0.0, vy = 0.0;  // velocity (0 for static objects)
  Eigen::AlignedBox2d bounds;
};

struct TrackInfo {
  std::string id;
  AgentType type = AgentType::kVehicle;
  double first_speed = 0.0;  // speed at first appearance (0 for static objects)
};

struct Observation {
  std::vector<TrackInfo> tracks;
  std::vector<std::vector<ObservedBox>> frames;  // frames[k] at t = 0.1 k
};

// pdms.md section 4: agents' logged states in [0, 5] s interpolated linearly to 10 Hz (x, y, unwrapped
// heading, vx, vy), absent outside their seen time range; a track seen at one instant only appears, unmoved,
// in every frame. `rate` = k2Hz first keeps only the states logged at t = 0.5 k (k = 0..10, within 1e-6 s), as
// NAVSIM's metric cache keeps the 2 Hz frames (metric_cache_processor._interpolate_gt_observation) and
// interpolates them (StateInterpolator: scipy interp1d, absent outside [first, last]; a track in one 2 Hz
// frame only is in every frame, unmoved; the track's first-seen speed is that of its first 2 Hz frame). With
// k2Hz, an agent whose logged states in [0, 5] s span a 2 Hz instant but none lies on one (a recording whose
// times are off the 0.5 s grid) throws rewam::Error naming the agent.
[[nodiscard]] Observation LogReplayObservation(const Scene& scene, int num_frames = kNumObservedFrames,
                                               AgentRate rate = AgentRate::k10Hz);
// PDM-Closed's forecast: agents present at t = 0 within `radius` of the ego, moved at constant velocity.
[[nodiscard]] Observation ConstantVelocityObservation(const Scene& scene, int num_frames = kNumObservedFrames,
                                                      double radius = 100.0);

// The map layers of pdms.md section 1.0, built from the scene map around the ego centre.
// Lane polygons are the lanes' outlines; drivable polygons are the roadblock, intersection and carpark areas. A
// scene with lanes but no drivable area gets its lane polygons as roadblocks (CommonRoad: drivable area = the
// union of the lanelets). A point is in the drivable area when it is strictly inside one drivable polygon or on the
// seam of two abutting ones (covered by two), i.e. inside their union, without computing the union (see
// InDrivable). Lanes whose outline is not a valid simple polygon are skipped and counted (among the lanes not
// dropped unbuilt for having every boundary point's box farther than the radius from the ego).
struct DrivableMap {
  struct Layer {
    Polygon polygon;
    bool on_route = false;  // lanes only
  };
  std::vector<Layer> lanes;
  std::vector<Polygon> drivable;  // the drivable polygons
  std::vector<Polygon> intersections;
  int skipped_lanes = 0;

  [[nodiscard]] static DrivableMap FromScene(const Scene& scene, double radius = 100.0);
  [[nodiscard]] bool InDrivable(const Vec2& p) const;
  [[nodiscard]] bool InIntersection(const Vec2& p) const;
};

// The ego-progress reference path (pdms.md section 5): the centrelines of the starting lane and of its
// on-route successors (listed successors, else route lanes starting within 1 m of the previous lane's end),
// concatenated; each successor is entered at the projection of the path's end on it (so a ramp merging into a
// through lane does not jump back to that lane's start). Without a route: the lane nearest the ego (heading
// within 90 degrees) followed along its first successors. `speed_limit` is the starting lane's limit (15 m/s
// when unknown).
struct Centerline {
  Polyline path;
  double speed_limit = 15.0;
};
[[nodiscard]] Centerline BuildCenterline(const Scene& scene, int max_lanes = 30);

struct SubScores {
  double nc = 1.0, dac = 1.0, ddc = 1.0, ttc = 1.0, ep = 1.0, comfort = 1.0;
  double progress = 0.0;  // raw progress in metres
  double pdms = 0.0;
  // v2 (NaN unless extended)
  double tlc = kNaN, lk = kNaN, hc = kNaN, ddc_v2 = kNaN, ep_v2 = kNaN, ttc_v2 = kNaN, epdms = kNaN;
  int collision_step = -1;  // first at-fault collision step, -1 when none
  int ttc_step = -1;
  ComfortResult comfort_detail;
};

// Scores proposals together (EP is normalised over them). `states[i]` holds kNumStates simulated states.
// `history` (v2 only) holds past ego states at 0.1 s before t = 0. `vehicle` gives the ego box: NAVSIM's ego
// is always the Pacifica (the default); SceneEvaluator passes the scene's ego vehicle, which is the Pacifica
// unless the scene records another size (CommonRoad egos are recorded vehicles of their own size).
[[nodiscard]] std::vector<SubScores> ScoreProposals(
    const std::vector<std::vector<EgoState>>& states, const Observation& observation, const DrivableMap& map,
    const Polyline& centerline, const PdmsOptions& options = {}, const std::vector<EgoState>& history = {},
    const VehicleParameters& vehicle = VehicleParameters::Pacifica());

// The logged initial ego state of a scene (vx = speed, vy = 0, ax = acceleration, ay = 0: scenes carry no
// lateral acceleration).
[[nodiscard]] EgoState InitialEgoState(const Scene& scene);
// Past ego states for v2's history comfort (pdms.md section 7, HC).
[[nodiscard]] std::vector<EgoState> HistoryEgoStates(const Scene& scene);

// 8 poses in the ego frame -> the 41 simulated states (with `tracker`, simulator.h).
[[nodiscard]] std::vector<EgoState> SimulatePoses(const Scene& scene, const std::vector<Pose2>& poses,
                                                  const TrackerParameters& tracker = {});

// Scoring context for one scene: map, observation, centreline and the PDM-Closed reference built once. The
// scene must outlive the evaluator. Evaluate is const and may be called from several threads.
class SceneEvaluator {
 public:
  explicit SceneEvaluator(const Scene& scene, const PdmsOptions& options = {});
  // Scores 8 poses (ego rear-axle frame at t = 0). Throws rewam::Error when poses.size() != 8 or a value is
  // not finite.
  [[nodiscard]] SubScores Evaluate(const std::vector<Pose2>& poses) const;
  [[nodiscard]] const std::vector<EgoState>& PdmClosedStates() const { return pdm_states_; }
  [[nodiscard]] const Centerline& GetCenterline() const { return centerline_; }
  [[nodiscard]] const DrivableMap& Map() const { return map_; }
  [[nodiscard]] const Observation& GetObservation() const { return observation_; }

 private:
  const Scene* scene_;
  PdmsOptions options_;
  DrivableMap map_;
  Observation observation_;
  Centerline centerline_;
  std::vector<EgoState> pdm_states_;
  std::vector<EgoState> history_;
  std::optional<SubScores> human_;  // v2 human filter
};

// Exact intersection of two convex quadrilaterals (closed sets; touching counts), by separating axes.
[[nodiscard]] bool BoxesIntersect(const std::array<Vec2, 4>& a, const std::array<Vec2, 4>& b);

}  // namespace rewam::eval
