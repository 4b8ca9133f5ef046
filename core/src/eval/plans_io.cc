#include "rewam/core/eval/plans_io.h"

#include <cmath>
#include <cstdint>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "rewam/core/error.h"
#include "rewam/core/scene_io.h"
#include "rewam/core/trajectory.h"

namespace rewam::eval {
namespace {

using nlohmann::json;

json PosesToJson(const std::vector<Pose2>& poses) {
  json a = json::array();
  for (const auto& p : poses) a.push_back({p.x, p.y, p.heading});
  return a;
}

std::vector<Pose2> PosesFromJson(const json& j, const std::string& where) {
  if (!j.is_array()) throw Error(where + ": must be an array of [x, y, heading]");
  if (static_cast<int>(j.size()) != kNavsimPoses)
    throw Error(where + ": expected " + std::to_string(kNavsimPoses) + " poses, got " +
                std::to_string(j.size()));
  std::vector<Pose2> out;
  for (size_t i = 0; i < j.size(); ++i) {
    const std::string at = where + "[" + std::to_string(i) + "]";
    const json& p = j[i];
    if (!p.is_array() || p.size() != 3) throw Error(at + ": must be [x, y, heading]");
    double v[3];
    for (size_t k = 0; k < 3; ++k) {
      if (!p[k].is_number()) throw Error(at + ": must hold numbers");
      v[k] = p[k].get<double>();
      if (!std::isfinite(v[k])) throw Error(at + ": not finite");
    }
    // Positions within the scenes' plausibility bound (scene.h), as scene coordinates are.
    for (size_t k = 0; k < 2; ++k)
      if (std::abs(v[k]) > kMaxSceneCoordinate)
        throw Error(at + (k == 0 ? ".x" : ".y") + ": magnitude " + json(v[k]).dump() + " exceeds " +
                    json(kMaxSceneCoordinate).dump() + " m");
    out.push_back({v[0], v[1], v[2]});
  }
  return out;
}

}  // namespace

std::string PlanRecordToJson(const PlanRecord& r) {
  json j;
  j["schema"] = "rewam.plans";
  j["version"] = kPlansSchemaVersion;
  j["scene_id"] = r.scene_id;
  if (!r.planner.empty()) j["planner"] = r.planner;
  j["poses"] = PosesToJson(r.plan.poses);
  if (!r.plan.modes.empty()) {
    json modes = json::array();
    for (const auto& m : r.plan.modes) {
      json mj;
      mj["poses"] = PosesToJson(m.poses);
      mj["score"] = std::isfinite(m.score) ? json(m.score) : json(nullptr);
      modes.push_back(mj);
    }
    j["modes"] = modes;
  }
  // 17 significant digits: reading back gives the same doubles.
  return j.dump();
}

PlanRecord PlanRecordFromJson(const std::string& line, const std::string& where) {
  json j;
  try {
    j = json::parse(line);
  } catch (const json::exception& e) {
    throw Error(where + ": malformed JSON: " + e.what());
  }
  if (!j.is_object()) throw Error(where + ": must be a JSON object");
  if (!j.contains("schema") || j["schema"] != "rewam.plans")
    throw Error(where + ".schema: must be \"rewam.plans\"");
  // Compared as a 64-bit integer: a narrower read would wrap 4294967297 to 1.
  if (!j.contains("version") || !j["version"].is_number_integer() ||
      j["version"].get<std::int64_t>() != kPlansSchemaVersion)
    throw Error(where + ".version: must be " + std::to_string(kPlansSchemaVersion));
  if (!j.contains("scene_id") || !j["scene_id"].is_string() || j["scene_id"].get<std::string>().empty())
    throw Error(where + ".scene_id: must be a non-empty string");
  PlanRecord r;
  r.scene_id = j["scene_id"].get<std::string>();
  const std::string at = where + " (scene '" + r.scene_id + "')";
  if (j.contains("planner")) {
    if (!j["planner"].is_string()) throw Error(at + ".planner: must be a string");
    r.planner = j["planner"].get<std::string>();
  }
  if (!j.contains("poses")) throw Error(at + ".poses: missing");
  r.plan.poses = PosesFromJson(j["poses"], at + ".poses");
  if (j.contains("modes")) {
    if (!j["modes"].is_array()) throw Error(at + ".modes: must be an array");
    for (size_t i = 0; i < j["modes"].size(); ++i) {
      const json& m = j["modes"][i];
      const std::string mat = at + ".modes[" + std::to_string(i) + "]";
      if (!m.is_object() || !m.contains("poses")) throw Error(mat + ".poses: missing");
      PlanMode mode;
      mode.poses = PosesFromJson(m["poses"], mat + ".poses");
      if (m.contains("score") && !m["score"].is_null()) {
        if (!m["score"].is_number()) throw Error(mat + ".score: must be a number or null");
        mode.score = m["score"].get<double>();
      }
      r.plan.modes.push_back(std::move(mode));
    }
  }
  return r;
}

void WritePlans(const std::string& path, const std::vector<PlanRecord>& records) {
  std::string out;
  for (const auto& r : records) {
    if (static_cast<int>(r.plan.poses.size()) != kNavsimPoses)
      throw Error("plans: scene '" + r.scene_id + "': expected 8 poses");
    out += PlanRecordToJson(r);
    out += '\n';
  }
  WriteFileAtomically(path, out);
}

std::vector<PlanRecord> ReadPlans(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw Error(path + ": cannot open plans file");
  std::vector<PlanRecord> out;
  std::set<std::string> seen;
  std::string line;
  int number = 0;
  while (std::getline(in, line)) {
    ++number;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    const std::string where = path + ":" + std::to_string(number);
    PlanRecord r = PlanRecordFromJson(line, where);
    if (!seen.insert(r.scene_id).second) throw Error(where + ".scene_id: '" + r.scene_id + "' appears twice");
    out.push_back(std::move(r));
  }
  return out;
}

}  // namespace rewam::eval
