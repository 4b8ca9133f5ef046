// tests/fuzz/replay.h: what each libFuzzer harness does with one input, shared with the normal test suite
// (regression_test.cc replays the seeds and the inputs the fuzzers found through the same functions).
//
// Contract checked: a reader either returns a value or throws rewam::Error. Each Replay* function throws what the
// reader throws, and throws PropertyViolation (not a rewam::Error) when something that was read breaks a property
// (round trip, scores in [0, 1]). In a harness any exception but rewam::Error escapes LLVMFuzzerTestOneInput and
// libFuzzer reports it as a crash, as it does sanitizer reports, timeouts (-timeout) and memory blow-ups
// (-rss_limit_mb).
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "rewam/core/commonroad.h"
#include "rewam/core/error.h"
#include "rewam/core/eval/pdms.h"
#include "rewam/core/eval/plans_io.h"
#include "rewam/core/scene_io.h"
#include "rewam/core/synthetic.h"

namespace rewam::fuzz {

struct PropertyViolation : std::logic_error {
  using std::logic_error::logic_error;
};

inline void Require(bool ok, const std::string& what) {
  if (!ok) throw PropertyViolation("fuzz property violated: " + what);
}

// The non-blank lines of a JSON Lines input, split as the file readers split them (std::getline on '\n').
inline std::vector<std::string> Lines(std::string_view text) {
  std::vector<std::string> out;
  std::size_t start = 0;
  while (start <= text.size()) {
    std::size_t end = text.find('\n', start);
    if (end == std::string_view::npos) end = text.size();
    std::string line(text.substr(start, end - start));
    if (line.find_first_not_of(" \t\r\n") != std::string::npos) out.push_back(std::move(line));
    start = end + 1;
  }
  return out;
}

// A harness's body for JSON Lines: every line through `replay`, a rewam::Error rejecting that line only.
inline void ReplayLinesOf(const std::uint8_t* data, std::size_t size, void (*replay)(const std::string&)) {
  for (const std::string& line : Lines({reinterpret_cast<const char*>(data), size})) {
    try {
      replay(line);
    } catch (const Error&) {
    }
  }
}

// Scores 8 poses: sub-scores in [0, 1], or a rewam::Error.
inline void RequireScoreInRange(const eval::SceneEvaluator& evaluator, const std::vector<Pose2>& poses) {
  const eval::SubScores s = evaluator.Evaluate(poses);
  Require(s.pdms >= 0.0 && s.pdms <= 1.0, "the PDM Score is not in [0, 1]: " + std::to_string(s.pdms));
}

// A scene line (SceneFromJson, as ForEachScene reads a dataset). Properties: what was read writes back
// (SceneToJson) to text that reads again to the same text (the lossless round trip scene_io.h promises); the PDM
// Score's inputs can be built from it (drivable map, centreline, the simulated ego on a plan that drives straight
// on at the ego's speed: finite states). The full SceneEvaluator (PDM-Closed reference included) is left out: it
// costs seconds per input under the sanitizers, and the plans harness scores plans on a fixed scene.
inline void ReplaySceneLine(const std::string& line) {
  const Scene scene = SceneFromJson(line, "fuzz.jsonl:1");
  const std::string written = SceneToJson(scene);
  std::string again;
  try {
    again = SceneToJson(SceneFromJson(written, "rewritten"));
  } catch (const Error& e) {
    Require(false, std::string("a scene that was read does not read back after writing: ") + e.what());
  }
  Require(again == written, "the scene round trip changes the scene:\n" + written + "\n" + again);
  const eval::DrivableMap map = eval::DrivableMap::FromScene(scene);
  (void)eval::BuildCenterline(scene);
  std::vector<Pose2> poses;
  for (int i = 1; i <= 8; ++i) poses.push_back({0.5 * i * scene.ego.speed, 0.0, 0.0});
  for (const eval::EgoState& st : eval::SimulatePoses(scene, poses)) {
    Require(std::isfinite(st.x) && std::isfinite(st.y) && std::isfinite(st.heading),
            "the simulated ego state is not finite");
    (void)map.InDrivable({st.x, st.y});
  }
}

// The fixed scene plans are scored on: synthetic scene 0 of seed 1.
inline const eval::SceneEvaluator& PlansEvaluator() {
  static const Scene scene = [] {
    GeneratorOptions options;
    options.seed = 1;
    return SceneGenerator(options).Generate(0);
  }();
  static const eval::SceneEvaluator evaluator(scene);
  return evaluator;
}

// A plans line (PlanRecordFromJson, as ReadPlans reads a plans file). Properties: the record round-trips through
// PlanRecordToJson; its plan and every mode can be scored (what `rewam eval --plans` does) on PlansEvaluator().
inline void ReplayPlansLine(const std::string& line) {
  const eval::PlanRecord record = eval::PlanRecordFromJson(line, "fuzz.jsonl:1");
  const std::string written = eval::PlanRecordToJson(record);
  std::string again;
  try {
    again = eval::PlanRecordToJson(eval::PlanRecordFromJson(written, "rewritten"));
  } catch (const Error& e) {
    Require(false, std::string("a plan record that was read does not read back after writing: ") + e.what());
  }
  Require(again == written, "the plan record round trip changes the record:\n" + written + "\n" + again);
  RequireScoreInRange(PlansEvaluator(), record.plan.poses);
  for (const auto& mode : record.plan.modes) RequireScoreInRange(PlansEvaluator(), mode.poses);
}

// A CommonRoad file (ParseCommonRoad, then CutScenes with the defaults: `rewam import commonroad`). Property: every
// scene cut reads back through the scene reader. Returns the number of scenes cut.
inline std::size_t ReplayCommonRoad(const std::string& xml, CutReport* report = nullptr) {
  const CommonRoadRecording recording = ParseCommonRoad(xml, "fuzz.xml");
  const std::vector<Scene> scenes = CutScenes(recording, {}, report);
  for (const Scene& s : scenes) {
    try {
      (void)SceneFromJson(SceneToJson(s), "cut scene");
    } catch (const Error& e) {
      Require(false, std::string("a scene cut from a recording does not read back: ") + e.what());
    }
  }
  return scenes.size();
}

}  // namespace rewam::fuzz
