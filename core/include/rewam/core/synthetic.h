// rewam/core/synthetic.h: seeded synthetic interactive scenes with reciprocal expert demonstrations (data.md
// section 3).
//
// Six families, each with randomised geometry (lane widths, lane counts, arm angles, mouth sizes, narrowings,
// merge lengths, crosswalk widths), speed limits, agent counts, speeds, timings and driver styles:
//   car_following       a braking leader (and platoons, adjacent and oncoming traffic) on a straight road;
//   narrow_road         a two-way road narrowed to one lane: one of the two directions must yield;
//   unprotected_left    the ego turns left across oncoming traffic at a four-arm intersection;
//   four_way            unsignalised four-arm intersection, 2-4 vehicles with random movements;
//   merge               an on-ramp merge or a lane change into a gap (the ego merges or is on the target lane);
//   pedestrian_crossing pedestrians cross a zebra crossing in front of the ego and oncoming traffic.
// Every participant, the ego included, is simulated at 10 Hz by the same interactive expert (IDM+ along its
// path, gap acceptance and yielding at conflict zones, styles from timid to assertive; see
// core/src/synthetic/sim.h), so the demonstrations are joint and reciprocal and who goes first varies.
// A scene holds 1.5 s of history at 2 Hz and 5 s of future for everyone at 10 Hz, in the ego rear-axle frame at
// t = 0 (the provenance keeps the world pose of that frame, the family, the seed and who went first).
//
// Physical sanity (CheckPhysicalSanity): no two boxes overlap (rewam::Polygon, exact) at any stored time; every
// corner of every vehicle box lies in the drivable area; every vehicle keeps within the comfort limits of
// pdms.md section 4 by finite differences on the 10 Hz states (lon accel in (-4.05, 2.40), |lat accel| < 4.89,
// |jerk| < 8.37, |lon jerk| < 4.13, |yaw rate| < 0.95, |yaw accel| < 1.93). Scenes that fail are dropped,
// counted by reason, and the generator draws the next attempt.
//
// Determinism: scene k of seed S is drawn from std::mt19937_64 seeded by SplitMix64(S, k) with hand-written
// distributions, so it does not depend on how many scenes are generated, on threads or on the standard library.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "rewam/core/scene.h"

namespace rewam {

enum class SyntheticFamily { kCarFollowing, kNarrowRoad, kUnprotectedLeft, kFourWay, kMerge, kPedestrianCrossing };
inline constexpr int kNumSyntheticFamilies = 6;

[[nodiscard]] const char* ToString(SyntheticFamily family);
// Throws rewam::Error naming `what` for an unknown name.
[[nodiscard]] SyntheticFamily ParseSyntheticFamily(const std::string& name, const std::string& what = "family");
[[nodiscard]] std::array<SyntheticFamily, kNumSyntheticFamilies> AllSyntheticFamilies();

// Relative weights of the families when no single family is asked for (indexed by the enum).
struct FamilyMix {
  std::array<double, kNumSyntheticFamilies> weights{};
  // The default mix, tuned so that the interaction-intensity groups come near the paper's shares.
  [[nodiscard]] static FamilyMix Default();
};

enum class DropReason { kCollision, kOffDrivableArea, kComfort, kInvalid };
inline constexpr int kNumDropReasons = 4;
[[nodiscard]] const char* ToString(DropReason reason);

struct SanityResult {
  bool ok = true;
  DropReason reason = DropReason::kCollision;
  std::string detail;  // which participants, which time, which signal
};

// Checks a scene (in its own frame) as described in the header comment. Pedestrians are exempt from the area and
// comfort checks; static objects from the comfort check.
[[nodiscard]] SanityResult CheckPhysicalSanity(const Scene& scene);

struct GeneratorOptions {
  std::uint64_t seed = 0;
  std::optional<SyntheticFamily> family;  // empty: draw from `mix`
  FamilyMix mix = FamilyMix::Default();
  int max_attempts = 50;  // per scene; a scene that fails this often raises rewam::Error
  // Debugging: return the first attempt even when it fails the sanity check (tagged "dropped" with the reason).
  bool keep_dropped = false;
};

struct GeneratorStats {
  std::int64_t generated = 0;
  std::int64_t attempts = 0;
  std::array<std::int64_t, kNumDropReasons> dropped{};
  std::array<std::int64_t, kNumSyntheticFamilies> per_family{};
  std::array<std::array<std::int64_t, kNumDropReasons>, kNumSyntheticFamilies> dropped_per_family{};
  std::vector<std::string> drop_examples;  // the first few drops: family, reason and detail
  [[nodiscard]] std::int64_t TotalDropped() const;
};

class SceneGenerator {
 public:
  explicit SceneGenerator(GeneratorOptions options);
  // Scene number `index` of this seed: id "syn-<family>-<seed>-<index>", valid (ValidateScene) and physically sane.
  [[nodiscard]] Scene Generate(std::int64_t index);
  [[nodiscard]] const GeneratorStats& Stats() const { return stats_; }

 private:
  GeneratorOptions options_;
  GeneratorStats stats_;
};

}  // namespace rewam
