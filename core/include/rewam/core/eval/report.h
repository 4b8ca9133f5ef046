// rewam/core/eval/report.h: per-scene score rows and their summaries (what `rewam eval` writes).
//
// A summary row is the plain mean over its valid scenes of each sub-score and of the scene scores (PDMS,
// EPDMS); pdms.md section 2: the product of mean sub-scores is not the PDMS. Invalid scenes (planner or
// scorer error) are counted and skipped, as NAVSIM's pandas mean(skipna=True) does. Groups: "all", then one
// row per interaction group ("" = unknown, reported as "unknown") and one per family ("" = "unknown").
#pragma once

#include <string>
#include <vector>

#include "rewam/core/eval/pdms.h"

namespace rewam::eval {

struct SceneRow {
  std::string scene_id;
  std::string family;             // scene.provenance.family
  std::string interaction_group;  // empty until the interaction classifier is wired
  bool valid = true;
  std::string error;
  SubScores scores;
};

struct SummaryRow {
  std::string by;     // "all", "group" or "family"
  std::string value;  // the group or family name
  int scenes = 0;     // valid scenes
  int invalid = 0;
  double share = 0.0;  // share of all scenes
  double nc = 0, dac = 0, ddc = 0, ttc = 0, ep = 0, comfort = 0, progress = 0, pdms = 0;
  double ddc_v2 = kNaN, tlc = kNaN, ttc_v2 = kNaN, ep_v2 = kNaN, lk = kNaN, hc = kNaN, epdms = kNaN;
};

[[nodiscard]] std::vector<SummaryRow> Summarize(const std::vector<SceneRow>& rows);
[[nodiscard]] std::string ScenesCsv(const std::vector<SceneRow>& rows, bool extended);
[[nodiscard]] std::string SummaryCsv(const std::vector<SummaryRow>& rows, bool extended);
// A fixed-width text table for the terminal and summary.md.
[[nodiscard]] std::string SummaryTable(const std::vector<SummaryRow>& rows, bool extended);

}  // namespace rewam::eval
