// rewam/core/eval/plans_io.h: plans files, the one format any planner writes for `rewam eval --plans`
// (docs/plans-format.md).
//
// JSON Lines, one object per scene:
//   {"schema": "rewam.plans", "version": 1, "scene_id": "...", "planner": "...",
//    "poses": [[x, y, heading] x 8], "modes": [{"poses": [[x, y, heading] x 8], "score": s}, ...]}
// Poses are NAVSIM's: t = 0.5..4.0 s, ego rear-axle frame at t = 0, metres and radians. "planner" and "modes"
// are optional ("modes" may be absent or empty; "score" may be null). Reading validates every line: malformed
// JSON, a wrong schema or version, a pose count other than 8, a non-finite number or a repeated scene id
// raise rewam::Error naming the file, the line and the field.
#pragma once

#include <string>
#include <vector>

#include "rewam/core/eval/planner.h"

namespace rewam::eval {

inline constexpr int kPlansSchemaVersion = 1;

struct PlanRecord {
  std::string scene_id;
  std::string planner;
  Plan plan;
};

[[nodiscard]] std::string PlanRecordToJson(const PlanRecord& record);
[[nodiscard]] PlanRecord PlanRecordFromJson(const std::string& line, const std::string& where = "plans");
// Writes atomically (temporary file and rename).
void WritePlans(const std::string& path, const std::vector<PlanRecord>& records);
[[nodiscard]] std::vector<PlanRecord> ReadPlans(const std::string& path);

}  // namespace rewam::eval
