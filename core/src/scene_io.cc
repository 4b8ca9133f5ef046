#include "rewam/core/scene_io.h"

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <unistd.h>

#include "rewam/core/error.h"

namespace rewam {
namespace {

using nlohmann::json;
constexpr const char* kSchemaName = "rewam.scene";

// ---- writing ------------------------------------------------------------------------------------------------------
json Num(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

json StatesToJson(const std::vector<ObjectState>& states) {
  json a = json::array();
  for (const auto& s : states)
    a.push_back({Num(s.t), Num(s.pose.x), Num(s.pose.y), Num(s.pose.heading), Num(s.vx), Num(s.vy),
                 Num(s.acceleration)});
  return a;
}

json PointsToJson(const std::vector<Vec2>& pts) {
  json a = json::array();
  for (const auto& p : pts) a.push_back({Num(p.x()), Num(p.y())});
  return a;
}

json NeighborToJson(const std::optional<LaneNeighbor>& n) {
  if (!n) return nullptr;
  return {{"id", n->id}, {"same_direction", n->same_direction}};
}

json ToJson(const Scene& s) {
  json j;
  j["schema"] = kSchemaName;
  j["version"] = kSceneSchemaVersion;
  j["id"] = s.id;
  const auto& v = s.ego.vehicle;
  j["ego"] = {{"vehicle",
               {{"length", Num(v.length)},
                {"width", Num(v.width)},
                {"rear_length", Num(v.rear_length)},
                {"wheel_base", Num(v.wheel_base)},
                {"max_steering", Num(v.max_steering)}}},
              {"speed", Num(s.ego.speed)},
              {"acceleration", Num(s.ego.acceleration)},
              {"yaw_rate", Num(s.ego.yaw_rate)},
              {"history", StatesToJson(s.ego.history)},
              {"future", StatesToJson(s.ego.future)}};
  json agents = json::array();
  for (const auto& a : s.agents)
    agents.push_back({{"id", a.id},
                      {"type", ToString(a.type)},
                      {"length", Num(a.length)},
                      {"width", Num(a.width)},
                      {"history", StatesToJson(a.history)},
                      {"future", StatesToJson(a.future)}});
  j["agents"] = std::move(agents);
  json lanes = json::array();
  for (const auto& l : s.map.lanes)
    lanes.push_back({{"id", l.id},
                     {"centerline", PointsToJson(l.centerline.Points())},
                     {"left_boundary", PointsToJson(l.left_boundary.Points())},
                     {"right_boundary", PointsToJson(l.right_boundary.Points())},
                     {"speed_limit", Num(l.speed_limit)},
                     {"predecessors", l.predecessors},
                     {"successors", l.successors},
                     {"left", NeighborToJson(l.left)},
                     {"right", NeighborToJson(l.right)},
                     {"in_intersection", l.in_intersection}});
  json areas = json::array();
  for (const auto& a : s.map.areas)
    areas.push_back({{"id", a.id}, {"type", ToString(a.type)}, {"polygon", PointsToJson(a.polygon.Ring())},
                     {"lane_ids", a.lane_ids}});
  j["map"] = {{"lanes", std::move(lanes)}, {"areas", std::move(areas)}};
  j["route"] = {{"lane_ids", s.route.lane_ids}, {"command", ToString(s.route.command)}};
  const auto& p = s.provenance;
  j["provenance"] = {{"dataset", p.dataset},
                     {"source", p.source},
                     {"ego_id", p.ego_id},
                     {"time_step", p.time_step},
                     {"time_step_size", Num(p.time_step_size)},
                     {"origin", {Num(p.origin.x), Num(p.origin.y), Num(p.origin.heading)}},
                     {"family", p.family},
                     {"tags", p.tags}};
  return j;
}

// ---- reading ------------------------------------------------------------------------------------------------------
// A cursor into the document that knows its own path, so that every error names the field.
class Node {
 public:
  Node(const json& j, std::string path, const std::string* prefix) : j_(j), path_(std::move(path)), prefix_(prefix) {}

  [[noreturn]] void Fail(const std::string& what) const { throw Error(*prefix_ + ": " + path_ + ": " + what); }
  const std::string& Path() const { return path_; }
  const json& Raw() const { return j_; }

  Node operator[](const char* key) const {
    if (!j_.is_object()) Fail("expected an object");
    auto it = j_.find(key);
    if (it == j_.end()) Child(key).Fail("missing field");
    return Child(key, *it);
  }
  bool Has(const char* key) const { return j_.is_object() && j_.contains(key); }
  Node At(size_t i) const { return Node(j_[i], path_ + "[" + std::to_string(i) + "]", prefix_); }
  size_t Size() const {
    if (!j_.is_array()) Fail("expected an array");
    return j_.size();
  }

  double Number() const {
    if (j_.is_null()) Fail("not a finite number (null)");
    if (!j_.is_number()) Fail("expected a number");
    const double v = j_.get<double>();
    if (!std::isfinite(v)) Fail("not a finite number");
    return v;
  }
  double NumberOrNaN() const { return j_.is_null() ? kNaN : Number(); }
  std::string String() const {
    if (!j_.is_string()) Fail("expected a string");
    return j_.get<std::string>();
  }
  bool Bool() const {
    if (!j_.is_boolean()) Fail("expected true or false");
    return j_.get<bool>();
  }
  std::int64_t Integer() const {
    if (!j_.is_number_integer()) Fail("expected an integer");
    // JSON integers above 2^63 - 1 parse as unsigned; reading them as int64 would wrap them negative.
    if (j_.is_number_unsigned() && j_.get<std::uint64_t>() > static_cast<std::uint64_t>(INT64_MAX))
      Fail("integer " + j_.dump() + " is out of range");
    return j_.get<std::int64_t>();
  }
  std::vector<std::string> Strings() const {
    std::vector<std::string> out;
    for (size_t i = 0; i < Size(); ++i) out.push_back(At(i).String());
    return out;
  }

 private:
  Node Child(const std::string& key, const json& j = json()) const {
    return Node(j, path_.empty() ? key : path_ + "." + key, prefix_);
  }
  const json& j_;
  std::string path_;
  const std::string* prefix_;
};

std::vector<ObjectState> StatesFrom(const Node& n) {
  std::vector<ObjectState> out;
  for (size_t i = 0; i < n.Size(); ++i) {
    const Node s = n.At(i);
    if (s.Size() != 7) s.Fail("a state is [t, x, y, heading, vx, vy, acceleration] (7 values)");
    ObjectState st;
    st.t = s.At(0).Number();
    st.pose = {s.At(1).Number(), s.At(2).Number(), s.At(3).Number()};
    st.vx = s.At(4).Number();
    st.vy = s.At(5).Number();
    st.acceleration = s.At(6).NumberOrNaN();
    if (i > 0 && !(st.t > out.back().t)) s.At(0).Fail("times must be strictly increasing");
    out.push_back(st);
  }
  return out;
}

std::vector<Vec2> PointsFrom(const Node& n) {
  std::vector<Vec2> out;
  for (size_t i = 0; i < n.Size(); ++i) {
    const Node p = n.At(i);
    if (p.Size() != 2) p.Fail("a point is [x, y]");
    out.emplace_back(p.At(0).Number(), p.At(1).Number());
  }
  return out;
}

std::optional<LaneNeighbor> NeighborFrom(const Node& n) {
  if (n.Raw().is_null()) return std::nullopt;
  return LaneNeighbor{n["id"].String(), n["same_direction"].Bool()};
}

Scene FromJson(const json& j, const std::string& where) {
  std::string prefix = where;
  const Node root(j, "", &prefix);
  if (!j.is_object()) root.Fail("a scene must be a JSON object");
  if (j.contains("id") && j["id"].is_string()) prefix = where + ": scene '" + j["id"].get<std::string>() + "'";
  if (root["schema"].String() != kSchemaName) root["schema"].Fail("expected \"" + std::string(kSchemaName) + "\"");
  const std::int64_t version = root["version"].Integer();
  if (version != kSceneSchemaVersion)
    root["version"].Fail("unknown schema version " + std::to_string(version) + " (this build reads version " +
                         std::to_string(kSceneSchemaVersion) + ")");
  Scene s;
  s.id = root["id"].String();

  const Node ego = root["ego"];
  const Node veh = ego["vehicle"];
  s.ego.vehicle.length = veh["length"].Number();
  s.ego.vehicle.width = veh["width"].Number();
  s.ego.vehicle.rear_length = veh["rear_length"].Number();
  s.ego.vehicle.wheel_base = veh["wheel_base"].Number();
  s.ego.vehicle.max_steering = veh["max_steering"].Number();
  s.ego.speed = ego["speed"].Number();
  s.ego.acceleration = ego["acceleration"].Number();
  s.ego.yaw_rate = ego["yaw_rate"].NumberOrNaN();
  s.ego.history = StatesFrom(ego["history"]);
  s.ego.future = StatesFrom(ego["future"]);

  const Node agents = root["agents"];
  for (size_t i = 0; i < agents.Size(); ++i) {
    const Node a = agents.At(i);
    Agent ag;
    ag.id = a["id"].String();
    try {
      ag.type = ParseAgentType(a["type"].String(), a["type"].Path());
    } catch (const Error& e) {
      root.Fail(e.what());
    }
    ag.length = a["length"].Number();
    ag.width = a["width"].Number();
    ag.history = StatesFrom(a["history"]);
    ag.future = StatesFrom(a["future"]);
    s.agents.push_back(std::move(ag));
  }

  const Node map = root["map"];
  const Node lanes = map["lanes"];
  for (size_t i = 0; i < lanes.Size(); ++i) {
    const Node l = lanes.At(i);
    Lane lane;
    lane.id = l["id"].String();
    lane.centerline = Polyline(PointsFrom(l["centerline"]));
    lane.left_boundary = Polyline(PointsFrom(l["left_boundary"]));
    lane.right_boundary = Polyline(PointsFrom(l["right_boundary"]));
    lane.speed_limit = l["speed_limit"].NumberOrNaN();
    lane.predecessors = l["predecessors"].Strings();
    lane.successors = l["successors"].Strings();
    lane.left = NeighborFrom(l["left"]);
    lane.right = NeighborFrom(l["right"]);
    lane.in_intersection = l["in_intersection"].Bool();
    s.map.lanes.push_back(std::move(lane));
  }
  const Node areas = map["areas"];
  for (size_t i = 0; i < areas.Size(); ++i) {
    const Node a = areas.At(i);
    MapArea area;
    area.id = a["id"].String();
    try {
      area.type = ParseAreaType(a["type"].String(), a["type"].Path());
      area.polygon = Polygon(PointsFrom(a["polygon"]), a["polygon"].Path());
    } catch (const Error& e) {
      if (std::string(e.what()).rfind(prefix, 0) == 0) throw;
      root.Fail(e.what());
    }
    area.lane_ids = a["lane_ids"].Strings();
    s.map.areas.push_back(std::move(area));
  }

  const Node route = root["route"];
  s.route.lane_ids = route["lane_ids"].Strings();
  try {
    s.route.command = ParseCommand(route["command"].String(), route["command"].Path());
  } catch (const Error& e) {
    if (std::string(e.what()).rfind(prefix, 0) == 0) throw;
    root.Fail(e.what());
  }

  const Node prov = root["provenance"];
  s.provenance.dataset = prov["dataset"].String();
  s.provenance.source = prov["source"].String();
  s.provenance.ego_id = prov["ego_id"].String();
  s.provenance.time_step = prov["time_step"].Integer();
  s.provenance.time_step_size = prov["time_step_size"].Number();
  const Node origin = prov["origin"];
  if (origin.Size() != 3) origin.Fail("the origin is [x, y, heading]");
  s.provenance.origin = {origin.At(0).Number(), origin.At(1).Number(), origin.At(2).Number()};
  s.provenance.family = prov["family"].String();
  const Node tags = prov["tags"];
  if (!tags.Raw().is_object()) tags.Fail("expected an object of strings");
  for (const auto& [k, v] : tags.Raw().items()) {
    if (!v.is_string()) tags.Fail("tag '" + k + "' must be a string");
    s.provenance.tags[k] = v.get<std::string>();
  }

  // Semantic checks (origin, time ordering, references) after the structural ones.
  const auto problems = ValidateScene(s);
  if (!problems.empty()) {
    std::string msg = where + ": " + problems.front();
    if (problems.size() > 1) msg += " (and " + std::to_string(problems.size() - 1) + " more problems)";
    throw Error(msg);
  }
  return s;
}

Scene ParseLine(const std::string& line, const std::string& where) {
  json j;
  try {
    j = json::parse(line);
  } catch (const json::parse_error& e) {
    throw Error(where + ": malformed JSON: " + e.what());
  } catch (const json::exception& e) {  // e.g. out_of_range: a number that overflows a double (1e309)
    throw Error(where + ": malformed JSON: " + e.what());
  }
  return FromJson(j, where);
}

bool IsBlank(const std::string& line) { return line.find_first_not_of(" \t\r\n") == std::string::npos; }

}  // namespace

std::string SceneToJson(const Scene& scene, bool pretty) { return ToJson(scene).dump(pretty ? 2 : -1); }

Scene SceneFromJson(const std::string& text, const std::string& where) { return ParseLine(text, where); }

void WriteFileAtomically(const std::string& path, const std::string& content) {
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw Error(path + ": cannot open for writing");
    out << content;
    out.flush();
    if (!out) {
      std::remove(tmp.c_str());
      throw Error(path + ": write failed (disk full?)");
    }
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    std::remove(tmp.c_str());
    throw Error(path + ": cannot rename the temporary file into place");
  }
}

std::string ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(path + ": cannot open for reading");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void WriteScenes(const std::string& path, const std::vector<Scene>& scenes) {
  std::string out;
  for (const auto& s : scenes) {
    out += SceneToJson(s);
    out += '\n';
  }
  WriteFileAtomically(path, out);
}

void ForEachScene(const std::string& path, const std::function<bool(Scene&&)>& callback) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(path + ": cannot open for reading");
  std::string line;
  size_t number = 0;
  while (std::getline(in, line)) {
    ++number;
    if (IsBlank(line)) continue;
    if (!callback(ParseLine(line, path + ":" + std::to_string(number)))) return;
  }
  if (in.bad()) throw Error(path + ": read error");
}

std::vector<Scene> ReadScenes(const std::string& path) {
  std::vector<Scene> out;
  ForEachScene(path, [&](Scene&& s) {
    out.push_back(std::move(s));
    return true;
  });
  return out;
}

Scene ReadScene(const std::string& path, const std::string& id) {
  std::optional<Scene> found;
  ForEachScene(path, [&](Scene&& s) {
    if (s.id != id) return true;
    found = std::move(s);
    return false;
  });
  if (!found) throw Error(path + ": no scene with id '" + id + "'");
  return std::move(*found);
}

}  // namespace rewam
