// rewam/core/interaction.h: the interaction-intensity score of a scene (data.md section 4; paper Tables 3
// and 4).
//
// Model-independent: only the scene's reference trajectories are used (the ego's logged future, the agents'
// logged states at 0 <= t <= 5 s) and the current states. For each agent (interpolated linearly at the ego's
// future times, never extrapolated):
//   PET   post-encroachment time: the smallest |t_ego - t_agent| over pairs of times at which the ego box
//         and the agent box overlap (the same space occupied at different times). Boxes are exact
//         (separating axes). The overlap is "aligned" (following, merging) when the two headings differ by
//         less than 30 degrees there, else "crossing" (crossing, oncoming, turning across).
//   TTC   time to collision at t = 0 under constant velocity (both boxes translate with their current
//         velocity), searched every 0.1 s up to kTtcHorizon; infinity when they do not meet.
//   DMIN  the minimum distance between the two boxes at equal times over the horizon.
// Parts, each in [0, 1] (ramp = clamp((hi - x) / (hi - lo), 0, 1), exactly 0 for x >= hi - 1e-9 and exactly 1
// for x <= lo + 1e-9: PET, TTC and DMIN come from differences of logged values on 0.1 s grids, and a PET of 2 s
// that arrives as 2 - 2e-16 must count 0, not 1e-16):
//   pet_part  = ramp(PET; lo 0.5 s, hi 3.0 s) for crossing overlaps; for aligned ones (following, merging: PET
//               is the time gap) AlignedPetPart(PET), piecewise linear through (2.0 s, 0), (1.3 s, 0.7 / 1.7),
//               (0.5 s, 0.5), (0.3 s, 1): above 1.3 s the ramp (PET; 0.3 s, 2.0 s) of before (a follower at 2 s or
//               more does not count); below, a gap alone reaches Critical only under 0.5 s (see below);
//   ttc_part  = ramp(TTC; 1.0 s, 5.0 s);
//   dist_part = ramp(DMIN; 0 m, 2.0 m), only when the paths conflict (PET or TTC finite), so that parallel
//               and oncoming traffic passing in its own lane does not count.
// Agent score = 1 - (1 - pet_part)(1 - ttc_part)(1 - dist_part); scene score = max over agents (the
// strongest pairwise interaction with the ego; ties to the smallest agent id, so agent order does not
// matter).
// Groups (fixed): None when the score is 0 (no agent interacts within the horizon), Weak (0, 0.15],
// Medium (0.15, 0.30], Strong (0.30, 0.50], Critical (0.50, 1]. The cut points were chosen once on synthetic
// scenes (seed 3, 400 per family) together with FamilyMix::Default() so that the default mix comes near the
// paper's navtest shares (None 54.5, Weak 15.2, Medium 15.2, Strong 10.6, Critical 4.6 %); they are not
// tuned per dataset. A score within 1e-9 above a cut point takes the lower group.
// The aligned-PET bend: the knee (1.3 s) is the 5th percentile of the aligned PETs of the synthetic
// splits, so the ramp the synthetic calibration saw is unchanged above it; below it the ramp had never been
// calibrated, and real car following at ordinary gaps (under 1.15 s) scored Critical on its own. The gap at which
// a following or merging gap alone becomes Critical (kPetAlignedCritical) was set on the NGSIM train and val
// splits only (never test): the largest multiple of 0.1 s such that at most 4.6% (the paper's Critical share) of
// their scenes have an aligned PET below it. docs/evaluation.md ("Interaction intensity on real traffic") has the
// study and its effect on every split.
// Everything is relative (distances, time differences), so the score is invariant to a rigid motion of the
// whole scene and to the order of the agents.
#pragma once

#include <array>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "rewam/core/scene.h"

namespace rewam {

enum class InteractionGroup { kNone, kWeak, kMedium, kStrong, kCritical };
inline constexpr int kNumInteractionGroups = 5;
[[nodiscard]] const char* ToString(InteractionGroup group);

// Thresholds, fixed (see the header comment).
inline constexpr double kPetCrossingLo = 0.5, kPetCrossingHi = 3.0;
inline constexpr double kPetAlignedLo = 0.3, kPetAlignedHi = 2.0;
inline constexpr double kPetAlignedKnee = 1.3;      // the ramp (kPetAlignedLo, kPetAlignedHi) above it
inline constexpr double kPetAlignedCritical = 0.5;  // AlignedPetPart = 0.5 here (the Strong / Critical cut point)
inline constexpr double kRampTolerance = 1e-9;      // ramp ends and cut points (see the header comment)
inline constexpr double kAlignedHeading = 0.5235987755982988;  // 30 degrees
inline constexpr double kTtcLo = 1.0, kTtcHi = 5.0, kTtcHorizon = 6.0, kTtcStep = 0.1;
inline constexpr double kDistHi = 2.0;
inline constexpr double kInteractionHorizon = 5.0;
// Upper bounds (inclusive) of None, Weak, Medium and Strong; above the last is Critical.
inline constexpr std::array<double, 4> kGroupUpperBounds = {0.0, 0.15, 0.30, 0.50};

[[nodiscard]] InteractionGroup GroupOf(double score);
// The PET part of an aligned overlap (the header comment): continuous, non-increasing, 0 for PET >= 2 s, 1 for
// PET <= 0.3 s.
[[nodiscard]] double AlignedPetPart(double pet);

struct AgentInteraction {
  std::string agent_id;
  double pet = std::numeric_limits<double>::infinity();
  bool pet_aligned = false;
  double ttc = std::numeric_limits<double>::infinity();
  double min_distance = std::numeric_limits<double>::infinity();
  double pet_part = 0.0, ttc_part = 0.0, dist_part = 0.0;
  double score = 0.0;
};

struct InteractionScore {
  double score = 0.0;
  InteractionGroup group = InteractionGroup::kNone;
  AgentInteraction strongest;            // the parts of the agent that sets the score (empty id: no agent)
  std::vector<AgentInteraction> agents;  // one per agent, in the scene's order
};

// Deterministic; does not require the scene frame convention (works on any rigidly moved copy).
[[nodiscard]] InteractionScore ScoreInteraction(const Scene& scene);

// Counts of scenes per group and their shares.
class IntensityTally {
 public:
  void Add(InteractionGroup group) { ++counts_[static_cast<size_t>(group)]; }
  [[nodiscard]] std::int64_t Total() const;
  [[nodiscard]] const std::array<std::int64_t, kNumInteractionGroups>& Counts() const { return counts_; }
  [[nodiscard]] std::array<double, kNumInteractionGroups> Shares() const;  // zeros when empty
  // "None 55.1% (551), Weak 15.0% (150), ..." .
  [[nodiscard]] std::string Format() const;

 private:
  std::array<std::int64_t, kNumInteractionGroups> counts_{};
};

[[nodiscard]] IntensityTally TallyInteraction(const std::vector<Scene>& scenes);

}  // namespace rewam
