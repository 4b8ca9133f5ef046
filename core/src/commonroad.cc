#include "rewam/core/commonroad.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <numeric>
#include <pugixml.hpp>
#include <set>

#include "rewam/core/angles.h"
#include "rewam/core/error.h"
#include "rewam/core/scene_io.h"

namespace rewam {
namespace {

// Plausibility bounds on what a recording may hold: scene.h's (coordinates, speeds, accelerations, sizes) and this
// one for orientations. A value beyond them is refused naming its element.
constexpr double kMaxAngle = 1000.0;  // rad

std::string Exceeds(double bound, const char* unit) {
  char b[64];
  std::snprintf(b, sizeof(b), "exceeds %g %s", bound, unit);
  return b;
}

// ---- XML helpers -----------------------------------------------------------------------------------------------
class Reader {
 public:
  explicit Reader(std::string where) : where_(std::move(where)) {}

  [[noreturn]] void Fail(const std::string& element, const std::string& what) const {
    throw Error(where_ + ": " + element + ": " + what);
  }

  double Number(const pugi::xml_node& n, const std::string& element) const {
    const char* text = n.child_value();
    while (*text == ' ' || *text == '\n' || *text == '\t' || *text == '\r') ++text;
    if (!*text) Fail(element, "missing number");
    char* end = nullptr;
    errno = 0;
    const double v = std::strtod(text, &end);
    while (end && (*end == ' ' || *end == '\n' || *end == '\t' || *end == '\r')) ++end;
    if (end == text || (end && *end) || errno == ERANGE) Fail(element, "'" + std::string(text) + "' is not a number");
    if (!std::isfinite(v)) Fail(element, "not a finite number");
    return v;
  }

  // A number whose magnitude is at most `bound` (see the plausibility bounds above).
  double Bounded(const pugi::xml_node& n, const std::string& element, double bound, const char* unit) const {
    const double v = Number(n, element);
    if (std::abs(v) > bound) Fail(element, "magnitude " + std::string(n.child_value()) + " " + Exceeds(bound, unit));
    return v;
  }
  // A finite value already read must have a magnitude of at most `bound`.
  void CheckMagnitude(double v, const std::string& element, double bound, const char* unit) const {
    if (std::isfinite(v) && std::abs(v) > bound) Fail(element, "magnitude " + Exceeds(bound, unit));
  }

  std::int64_t Integer(const pugi::xml_node& n, const std::string& element) const {
    const double v = Number(n, element);
    if (v != std::floor(v) || std::abs(v) > 9e15) Fail(element, "expected an integer");
    return static_cast<std::int64_t>(v);
  }

  std::int64_t IdAttr(const pugi::xml_node& n, const char* attr, const std::string& element) const {
    const pugi::xml_attribute a = n.attribute(attr);
    if (!a) Fail(element, std::string("missing attribute '") + attr + "'");
    char* end = nullptr;
    errno = 0;
    const long long v = std::strtoll(a.value(), &end, 10);
    if (end == a.value() || *end) Fail(element, std::string("attribute '") + attr + "' = '" + a.value() + "' is not an integer id");
    // strtoll saturates an id beyond 64 bits: two different ids would read as one.
    if (errno == ERANGE) Fail(element, std::string("attribute '") + attr + "' = '" + a.value() + "' is out of range");
    return v;
  }

  pugi::xml_node Child(const pugi::xml_node& n, const char* name, const std::string& element) const {
    const pugi::xml_node c = n.child(name);
    if (!c) Fail(element, std::string("missing <") + name + ">");
    return c;
  }

  // <exact>v</exact>, or <intervalStart>a</intervalStart><intervalEnd>b</intervalEnd> (midpoint), or plain text.
  double Value(const pugi::xml_node& n, const std::string& element) const {
    if (const auto e = n.child("exact")) return Number(e, element + "/exact");
    const auto a = n.child("intervalStart"), b = n.child("intervalEnd");
    if (a && b) return 0.5 * (Number(a, element + "/intervalStart") + Number(b, element + "/intervalEnd"));
    if (a || b) Fail(element, "an interval needs both <intervalStart> and <intervalEnd>");
    return Number(n, element);
  }

  std::vector<Vec2> Points(const pugi::xml_node& bound, const std::string& element) const {
    std::vector<Vec2> pts;
    int i = 0;
    for (const auto& p : bound.children("point")) {
      const std::string e = element + "/point[" + std::to_string(i++) + "]";
      pts.emplace_back(Bounded(Child(p, "x", e), e + "/x", kMaxSceneCoordinate, "m"),
                       Bounded(Child(p, "y", e), e + "/y", kMaxSceneCoordinate, "m"));
    }
    if (pts.size() < 2) Fail(element, "a bound needs at least 2 points");
    return pts;
  }

  const std::string& Where() const { return where_; }

 private:
  std::string where_;
};

CrState ReadState(const Reader& r, const pugi::xml_node& s, const std::string& element) {
  CrState st;
  const auto pos = r.Child(s, "position", element);
  const auto point = pos.child("point");
  if (!point) r.Fail(element + "/position", "only <point> positions are supported");
  st.pose.x = r.Bounded(r.Child(point, "x", element + "/position/point"), element + "/position/point/x",
                        kMaxSceneCoordinate, "m");
  st.pose.y = r.Bounded(r.Child(point, "y", element + "/position/point"), element + "/position/point/y",
                        kMaxSceneCoordinate, "m");
  st.pose.heading = r.Value(r.Child(s, "orientation", element), element + "/orientation");
  st.step = r.Integer(r.Child(r.Child(s, "time", element), "exact", element + "/time"), element + "/time/exact");
  if (st.step < 0 || st.step > kMaxCommonRoadStep)
    r.Fail(element + "/time/exact", "time step " + std::to_string(st.step) + " is outside [0, " +
                                        std::to_string(kMaxCommonRoadStep) + "]");
  if (const auto v = s.child("velocity")) st.velocity = r.Value(v, element + "/velocity");
  if (const auto a = s.child("acceleration")) st.acceleration = r.Value(a, element + "/acceleration");
  r.CheckMagnitude(st.pose.heading, element + "/orientation", kMaxAngle, "rad");
  r.CheckMagnitude(st.velocity, element + "/velocity", kMaxSceneSpeed, "m/s");
  r.CheckMagnitude(st.acceleration, element + "/acceleration", kMaxSceneAcceleration, "m/s^2");
  return st;
}

}  // namespace

const CrState* CrObstacle::At(std::int64_t step) const {
  const auto it = std::lower_bound(states.begin(), states.end(), step,
                                   [](const CrState& s, std::int64_t k) { return s.step < k; });
  return it != states.end() && it->step == step ? &*it : nullptr;
}

namespace {
// The offset of the first byte that does not continue a well-formed UTF-8 sequence (RFC 3629: no overlong forms,
// no surrogates, nothing above U+10FFFF), or npos. pugixml keeps the bytes as they are, and the ids and names it
// gives end up in scene files, which are JSON and must be UTF-8.
size_t FirstInvalidUtf8(const std::string& s) {
  const auto* b = reinterpret_cast<const unsigned char*>(s.data());
  const size_t n = s.size();
  for (size_t i = 0; i < n;) {
    const unsigned c = b[i];
    size_t len = 0;
    unsigned lo = 0x80, hi = 0xBF;  // the allowed range of the second byte
    if (c < 0x80)
      len = 1;
    else if (c >= 0xC2 && c <= 0xDF)
      len = 2;
    else if (c >= 0xE0 && c <= 0xEF)
      len = 3, lo = c == 0xE0 ? 0xA0 : 0x80, hi = c == 0xED ? 0x9F : 0xBF;
    else if (c >= 0xF0 && c <= 0xF4)
      len = 4, lo = c == 0xF0 ? 0x90 : 0x80, hi = c == 0xF4 ? 0x8F : 0xBF;
    else
      return i;
    if (i + len > n) return i;
    for (size_t k = 1; k < len; ++k) {
      const unsigned d = b[i + k];
      if (k == 1 ? (d < lo || d > hi) : (d < 0x80 || d > 0xBF)) return i;
    }
    i += len;
  }
  return std::string::npos;
}
}  // namespace

CommonRoadRecording ParseCommonRoad(const std::string& xml, const std::string& where) {
  if (const size_t bad = FirstInvalidUtf8(xml); bad != std::string::npos)
    throw Error(where + ": not valid UTF-8 at byte " + std::to_string(bad) +
                " (CommonRoad files are UTF-8; the names and ids they give go into UTF-8 scene files)");
  pugi::xml_document doc;
  const pugi::xml_parse_result parsed = doc.load_buffer(xml.data(), xml.size());
  if (!parsed)
    throw Error(where + ": malformed XML at byte " + std::to_string(parsed.offset) + ": " + parsed.description());
  const pugi::xml_node root = doc.child("commonRoad");
  if (!root) throw Error(where + ": not a CommonRoad file (no <commonRoad> root element)");

  CommonRoadRecording rec;
  rec.path = where;
  rec.version = root.attribute("commonRoadVersion").value();
  if (rec.version != "2020a" && rec.version != "2018b")
    throw Error(where + ": unsupported commonRoadVersion '" + rec.version + "' (supported: 2020a, 2018b)");
  const Reader r(where);
  rec.benchmark_id = root.attribute("benchmarkID").value();
  if (rec.benchmark_id.empty()) r.Fail("commonRoad", "missing attribute 'benchmarkID'");
  {
    char* end = nullptr;
    const char* ts = root.attribute("timeStepSize").value();
    rec.time_step_size = std::strtod(ts, &end);
    if (end == ts || *end || !(rec.time_step_size > 0) || !std::isfinite(rec.time_step_size))
      r.Fail("commonRoad", std::string("attribute timeStepSize = '") + ts + "' is not a positive number");
  }
  if (const auto loc = root.child("location")) {
    for (const auto& c : loc.children()) {
      if (!rec.location.empty()) rec.location += " ";
      rec.location += std::string(c.name()) + "=" + c.child_value();
    }
  }
  if (const auto tags = root.child("scenarioTags"))
    for (const auto& t : tags.children()) rec.tags.emplace_back(t.name());

  // Traffic signs first: lanelets reference them.
  for (const auto& sign : root.children("trafficSign")) {
    const std::string e = "trafficSign " + std::to_string(r.IdAttr(sign, "id", "trafficSign"));
    for (const auto& el : sign.children("trafficSignElement")) {
      const std::string code = el.child_value("trafficSignID");
      if (code == "R2-1" || code == "274") {  // US speed limit (m/s in CommonRoad), German 274 (also m/s)
        const auto v = el.child("additionalValue");
        if (!v) r.Fail(e, "speed-limit sign without <additionalValue>");
        const double limit = r.Number(v, e + "/additionalValue");
        if (!(limit > 0)) r.Fail(e + "/additionalValue", "speed limit must be positive");
        rec.sign_speed_limits[r.IdAttr(sign, "id", "trafficSign")] = limit;
      }
    }
  }

  std::set<std::int64_t> lanelet_ids;
  for (const auto& l : root.children("lanelet")) {
    CrLanelet ll;
    ll.id = r.IdAttr(l, "id", "lanelet");
    const std::string e = "lanelet " + std::to_string(ll.id);
    if (!lanelet_ids.insert(ll.id).second) r.Fail(e, "duplicate lanelet id");
    ll.left = r.Points(r.Child(l, "leftBound", e), e + "/leftBound");
    ll.right = r.Points(r.Child(l, "rightBound", e), e + "/rightBound");
    for (const auto& p : l.children("predecessor")) ll.predecessors.push_back(r.IdAttr(p, "ref", e + "/predecessor"));
    for (const auto& s : l.children("successor")) ll.successors.push_back(r.IdAttr(s, "ref", e + "/successor"));
    if (const auto a = l.child("adjacentLeft")) {
      ll.adjacent_left = r.IdAttr(a, "ref", e + "/adjacentLeft");
      ll.adjacent_left_same = std::string(a.attribute("drivingDir").value()) != "opposite";
    }
    if (const auto a = l.child("adjacentRight")) {
      ll.adjacent_right = r.IdAttr(a, "ref", e + "/adjacentRight");
      ll.adjacent_right_same = std::string(a.attribute("drivingDir").value()) != "opposite";
    }
    for (const auto& t : l.children("laneletType")) ll.types.emplace_back(t.child_value());
    for (const auto& t : l.children("trafficSignRef")) ll.traffic_signs.push_back(r.IdAttr(t, "ref", e + "/trafficSignRef"));
    if (const auto sl = l.child("speedLimit")) ll.speed_limit = r.Value(sl, e + "/speedLimit");
    for (auto sign : ll.traffic_signs) {
      const auto it = rec.sign_speed_limits.find(sign);
      if (it != rec.sign_speed_limits.end()) ll.speed_limit = it->second;
    }
    std::vector<Vec2> ring = ll.left;
    ring.insert(ring.end(), ll.right.rbegin(), ll.right.rend());
    if (std::string defect = RingDefect(ring); !defect.empty()) {
      ll.area = AreaBetweenBounds(ll.left, ll.right, e);
      if (ll.area.empty())
        r.Fail(e, "lanelet polygon (left bound + reversed right bound) is " + defect +
                      " and its bounds enclose no area to repair it from");
      double area = 0.0;
      for (const auto& piece : ll.area) area += piece.Area();
      char what[160];
      std::snprintf(what, sizeof(what),
                    "repaired as the union of the quadrilaterals between its bounds (%zu piece%s, %.1f m^2)",
                    ll.area.size(), ll.area.size() == 1 ? "" : "s", area);
      rec.warnings.push_back(where + ": " + e + ": polygon (left bound + reversed right bound) is " + defect + "; " +
                             what);
      ll.defect = std::move(defect);
    }
    rec.lanelets.push_back(std::move(ll));
  }
  if (rec.lanelets.empty()) r.Fail("commonRoad", "no <lanelet> elements: a recording needs a road network");

  for (const auto& in : root.children("intersection")) {
    CrIntersection is;
    is.id = r.IdAttr(in, "id", "intersection");
    const std::string e = "intersection " + std::to_string(is.id);
    for (const auto& inc : in.children("incoming")) {
      for (const auto& x : inc.children("incomingLanelet")) is.incoming_lanelets.push_back(r.IdAttr(x, "ref", e));
      for (const char* name : {"successorsRight", "successorsStraight", "successorsLeft"})
        for (const auto& x : inc.children(name)) is.crossing_lanelets.push_back(r.IdAttr(x, "ref", e));
    }
    rec.intersections.push_back(std::move(is));
  }

  std::set<std::int64_t> obstacle_ids;
  auto read_obstacle = [&](const pugi::xml_node& o, const std::string& tag) {
    CrObstacle ob;
    ob.id = r.IdAttr(o, "id", tag);
    const std::string e = tag + " " + std::to_string(ob.id);
    ob.type = o.child_value("type");
    if (ob.type.empty()) r.Fail(e, "missing <type>");
    const auto rect = r.Child(r.Child(o, "shape", e), "rectangle", e + "/shape");
    ob.length = r.Number(r.Child(rect, "length", e + "/shape/rectangle"), e + "/shape/rectangle/length");
    ob.width = r.Number(r.Child(rect, "width", e + "/shape/rectangle"), e + "/shape/rectangle/width");
    if (!(ob.length > 0) || !(ob.width > 0)) r.Fail(e + "/shape/rectangle", "length and width must be positive");
    r.CheckMagnitude(ob.length, e + "/shape/rectangle/length", kMaxObjectSize, "m");
    r.CheckMagnitude(ob.width, e + "/shape/rectangle/width", kMaxObjectSize, "m");
    if (!obstacle_ids.insert(ob.id).second) r.Fail(e, "duplicate obstacle id");
    std::vector<std::string> names;
    if (const auto init = o.child("initialState")) {
      names.push_back(e + "/initialState");
      ob.states.push_back(ReadState(r, init, names.back()));
    }
    int i = 0;
    if (const auto traj = o.child("trajectory"))
      for (const auto& s : traj.children("state")) {
        names.push_back(e + "/trajectory/state[" + std::to_string(i++) + "]");
        ob.states.push_back(ReadState(r, s, names.back()));
      }
    if (ob.states.empty()) r.Fail(e, "no states");
    for (size_t k = 1; k < ob.states.size(); ++k) {
      if (ob.states[k].step == ob.states[k - 1].step)
        r.Fail(e, "two states at time step " + std::to_string(ob.states[k].step));
      if (ob.states[k].step < ob.states[k - 1].step)
        r.Fail(names[k] + "/time",
               "time step " + std::to_string(ob.states[k].step) + " follows time step " +
                   std::to_string(ob.states[k - 1].step) + ": states must be in increasing time order");
    }
    rec.obstacles.push_back(std::move(ob));
  };
  for (const auto& o : root.children("dynamicObstacle")) read_obstacle(o, "dynamicObstacle");
  for (const auto& o : root.children("obstacle")) {  // 2018b
    if (std::string(o.child_value("role")) == "dynamic") read_obstacle(o, "obstacle");
  }
  for ([[maybe_unused]] const auto& p : root.children("planningProblem")) ++rec.planning_problems;
  return rec;
}

CommonRoadRecording ReadCommonRoad(const std::string& path) { return ParseCommonRoad(ReadFile(path), path); }

void CutOptions::Validate() const {
  if (!(stride > 0) || !std::isfinite(stride)) throw Error("stride: must be a positive number of seconds");
  if (!(min_future >= 0.5) || min_future > 5.0) throw Error("min_future: must lie in [0.5, 5] seconds");
  if (!(agent_radius > 0)) throw Error("agent_radius: must be positive");
  if (!(map_radius > 0)) throw Error("map_radius: must be positive");
  if (max_scenes < 0) throw Error("max_scenes: must be >= 0");
}

// ---- scene cutting -----------------------------------------------------------------------------------------------
namespace {

bool IsVehicleType(const std::string& t) {
  return t == "car" || t == "truck" || t == "bus" || t == "taxi" || t == "priorityVehicle" || t == "parkedVehicle" ||
         t == "motorcycle";
}
AgentType AgentTypeOf(const std::string& t) {
  if (t == "pedestrian") return AgentType::kPedestrian;
  if (t == "bicycle") return AgentType::kBicycle;
  if (IsVehicleType(t)) return AgentType::kVehicle;
  return AgentType::kStaticObject;
}

struct GlobalArea {
  AreaType type;
  std::string id;
  Polygon polygon;
  std::vector<size_t> lanelets;  // indices
};

// The recording's map in global coordinates, built once.
struct GlobalMap {
  const CommonRoadRecording* rec = nullptr;
  std::map<std::int64_t, size_t> index;
  std::vector<Polygon> lane_polygons;
  std::vector<Polyline> centerlines;
  std::vector<bool> in_intersection;
  std::vector<GlobalArea> areas;

  explicit GlobalMap(const CommonRoadRecording& r) : rec(&r) {
    for (size_t i = 0; i < r.lanelets.size(); ++i) index[r.lanelets[i].id] = i;
    in_intersection.assign(r.lanelets.size(), false);
    for (const auto& is : r.intersections)
      for (auto id : is.crossing_lanelets)
        if (index.count(id)) in_intersection[index[id]] = true;
    for (const auto& l : r.lanelets) {
      if (l.defect.empty()) {
        std::vector<Vec2> ring = l.left;
        ring.insert(ring.end(), l.right.rbegin(), l.right.rend());
        lane_polygons.emplace_back(ring, "lanelet " + std::to_string(l.id));
      } else {
        lane_polygons.push_back(l.area.front());  // the repaired area's largest piece
      }
      centerlines.push_back(Centerline(l));
    }
    BuildAreas();
  }

  static Polyline Centerline(const CrLanelet& l) {
    std::vector<Vec2> c;
    if (l.left.size() == l.right.size()) {
      for (size_t i = 0; i < l.left.size(); ++i) c.push_back(0.5 * (l.left[i] + l.right[i]));
    } else {  // unequal counts: pair points at equal arc-length fractions
      const Polyline a(l.left), b(l.right);
      const size_t n = std::max(l.left.size(), l.right.size());
      for (size_t i = 0; i < n; ++i) {
        const double f = static_cast<double>(i) / static_cast<double>(n - 1);
        c.push_back(0.5 * (a.PointAt(f * a.Length()) + b.PointAt(f * b.Length())));
      }
    }
    return Polyline(c);
  }

  std::optional<size_t> Find(std::optional<std::int64_t> id) const {
    if (!id) return std::nullopt;
    const auto it = index.find(*id);
    return it == index.end() ? std::nullopt : std::optional<size_t>(it->second);
  }

  void BuildAreas() {
    const auto& ls = rec->lanelets;
    std::vector<bool> done(ls.size(), false);
    // Each <intersection>: the convex hull of its crossing lanelets, as nuPlan's intersection polygons cover the
    // whole junction (a turning car's corners sweep outside the lanelets it follows).
    for (const auto& is : rec->intersections) {
      std::vector<Vec2> pts;
      std::vector<size_t> members;
      for (auto id : is.crossing_lanelets) {
        const auto at = Find(id);
        if (!at) continue;
        members.push_back(*at);
        pts.insert(pts.end(), lane_polygons[*at].Ring().begin(), lane_polygons[*at].Ring().end());
      }
      if (members.empty()) continue;
      for (auto m : members) done[m] = true;
      const std::string id = "intersection-" + std::to_string(is.id);
      areas.push_back({AreaType::kIntersection, id, ConvexHull(pts, id), members});
    }
    for (size_t i = 0; i < ls.size(); ++i) {
      if (done[i]) continue;
      // Walk to the leftmost same-direction neighbour, then collect to the right.
      size_t left = i;
      std::set<size_t> seen{left};
      while (true) {
        const auto& l = ls[left];
        const auto n = l.adjacent_left_same ? Find(l.adjacent_left) : std::nullopt;
        if (!n || in_intersection[*n] || seen.count(*n)) break;
        left = *n;
        seen.insert(left);
      }
      std::vector<size_t> group{left};
      while (true) {
        const auto& l = ls[group.back()];
        const auto n = l.adjacent_right_same ? Find(l.adjacent_right) : std::nullopt;
        if (!n || in_intersection[*n] || std::find(group.begin(), group.end(), *n) != group.end()) break;
        group.push_back(*n);
      }
      if (std::find(group.begin(), group.end(), i) == group.end()) group = {i};  // inconsistent adjacency
      bool fresh = true;
      for (auto g : group) fresh = fresh && !done[g];
      if (!fresh) group = {i};
      for (auto g : group) done[g] = true;
      std::string id = "roadblock";
      for (auto g : group) id += "-" + std::to_string(ls[g].id);
      std::vector<Vec2> ring = ls[group.front()].left;
      const auto& right = ls[group.back()].right;
      ring.insert(ring.end(), right.rbegin(), right.rend());
      bool repaired = false;
      for (auto g : group) repaired = repaired || !ls[g].defect.empty();
      if (group.size() > 1 && !repaired && RingDefect(ring).empty()) {
        areas.push_back({AreaType::kRoadblock, id, Polygon(ring, id), group});
      } else {
        for (auto g : group) {
          const std::string lid = "lanelet-" + std::to_string(ls[g].id);
          if (ls[g].defect.empty()) {
            areas.push_back({AreaType::kRoadblock, lid, lane_polygons[g], {g}});
            continue;
          }
          for (size_t p = 0; p < ls[g].area.size(); ++p)
            areas.push_back({AreaType::kRoadblock, p == 0 ? lid : lid + "-part" + std::to_string(p + 1),
                             ls[g].area[p], {g}});
        }
      }
    }
  }

  // The lanelet covering p with the smallest heading error against `heading`.
  std::optional<size_t> Locate(const Vec2& p, double heading, const std::vector<size_t>& prefer = {}) const {
    std::optional<size_t> best;
    double best_err = 1e9;
    for (size_t i = 0; i < lane_polygons.size(); ++i) {
      if (!lane_polygons[i].Covers(p)) continue;
      const auto pr = centerlines[i].Project(p);
      double err = std::abs(AngleDiff(centerlines[i].HeadingAt(pr.s), heading));
      if (std::find(prefer.begin(), prefer.end(), i) != prefer.end()) err -= 10.0;  // graph continuity wins
      if (err < best_err) {
        best_err = err;
        best = i;
      }
    }
    return best;
  }
};

ObjectState ToSceneState(const CrState& s, const Pose2& origin, const Pose2& pose_global, double t) {
  ObjectState o;
  o.t = t;
  o.pose = origin.ToLocal(pose_global);
  const double v = std::isfinite(s.velocity) ? s.velocity : 0.0;
  const Vec2 vel = origin.VectorToLocal(v * Vec2(std::cos(s.pose.heading), std::sin(s.pose.heading)));
  o.vx = vel.x();
  o.vy = vel.y();
  o.acceleration = s.acceleration;
  return o;
}

// Finite-difference velocity where the recording gives none.
void FillVelocities(CrObstacle& ob, double dt) {
  for (size_t i = 0; i < ob.states.size(); ++i) {
    if (std::isfinite(ob.states[i].velocity)) continue;
    const size_t a = i == 0 ? 0 : i - 1, b = std::min(i + 1, ob.states.size() - 1);
    if (a == b) {
      ob.states[i].velocity = 0.0;
      continue;
    }
    const double span = static_cast<double>(ob.states[b].step - ob.states[a].step) * dt;
    ob.states[i].velocity = (ob.states[b].pose.Position() - ob.states[a].pose.Position()).norm() / span;
  }
}

Lane ToSceneLane(const CrLanelet& l, const GlobalMap& gm, size_t i, const Pose2& origin) {
  auto local = [&](const std::vector<Vec2>& pts) {
    std::vector<Vec2> out;
    for (const auto& p : pts) out.push_back(origin.PointToLocal(p));
    return Polyline(out);
  };
  Lane lane;
  lane.id = std::to_string(l.id);
  lane.left_boundary = local(l.left);
  lane.right_boundary = local(l.right);
  lane.centerline = local(gm.centerlines[i].Points());
  lane.speed_limit = l.speed_limit;
  for (auto p : l.predecessors) lane.predecessors.push_back(std::to_string(p));
  for (auto s : l.successors) lane.successors.push_back(std::to_string(s));
  if (l.adjacent_left) lane.left = LaneNeighbor{std::to_string(*l.adjacent_left), l.adjacent_left_same};
  if (l.adjacent_right) lane.right = LaneNeighbor{std::to_string(*l.adjacent_right), l.adjacent_right_same};
  lane.in_intersection = gm.in_intersection[i];
  return lane;
}

std::string Seconds(double s) {
  char b[32];
  std::snprintf(b, sizeof(b), "%.1f s", s);
  return b;
}

std::string NoSceneReason(const CommonRoadRecording& rec, const CutOptions& options, const CutReport& rep) {
  const double dt = rec.time_step_size, need = 1.5 + options.min_future;
  const std::string needs = "1.5 s of history + " + Seconds(options.min_future) + " of future";
  if (rec.obstacles.empty()) return "no dynamic obstacles: there is no recorded vehicle to take as ego";
  std::int64_t first = rec.obstacles.front().FirstStep(), last = rec.obstacles.front().LastStep();
  const CrObstacle* longest = nullptr;
  for (const auto& ob : rec.obstacles) {
    first = std::min(first, ob.FirstStep());
    last = std::max(last, ob.LastStep());
    if (!IsVehicleType(ob.type) || ob.type == "motorcycle") continue;
    if (!longest || ob.LastStep() - ob.FirstStep() > longest->LastStep() - longest->FirstStep()) longest = &ob;
  }
  if (!longest) return "no car, truck or bus among the " + std::to_string(rec.obstacles.size()) + " dynamic obstacles";
  const double span = static_cast<double>(last - first) * dt;
  if (span + 1e-9 < need)
    return "the recording spans " + Seconds(span) + " (steps " + std::to_string(first) + ".." + std::to_string(last) +
           "), shorter than " + needs;
  const double track = static_cast<double>(longest->LastStep() - longest->FirstStep()) * dt;
  if (track + 1e-9 < need)
    return "no vehicle is tracked for " + needs + ": the longest track is " + Seconds(track) + " (vehicle " +
           std::to_string(longest->id) + ")";
  if (rep.candidates == 0)
    return "no vehicle has " + needs + " of consecutive recorded steps (the long tracks have gaps)";
  if (rep.dropped_invalid > 0)
    return "all " + std::to_string(rep.candidates) + " candidate instants failed validation, the first: " +
           rep.problems.front();
  return "no scene was cut";
}

}  // namespace

std::vector<Scene> CutScenes(const CommonRoadRecording& input, const CutOptions& options, CutReport* report) {
  options.Validate();
  CutReport local_report;
  CutReport& rep = report ? *report : local_report;
  rep = {};
  CommonRoadRecording rec = input;
  const double dt = rec.time_step_size;
  for (auto& ob : rec.obstacles) FillVelocities(ob, dt);
  const GlobalMap gm(rec);

  const auto steps_of = [&](double seconds) { return static_cast<std::int64_t>(std::llround(seconds / dt)); };
  const std::int64_t past = steps_of(1.5), half = steps_of(0.5), min_future = steps_of(options.min_future);
  const std::int64_t full_future = steps_of(5.0), stride = std::max<std::int64_t>(1, steps_of(options.stride));
  if (std::abs(static_cast<double>(half) * dt - 0.5) > 1e-6)
    throw Error(rec.path + ": timeStepSize " + std::to_string(dt) + " does not divide 0.5 s");

  std::vector<Scene> scenes;
  for (const auto& ego_ob : rec.obstacles) {
    if (!IsVehicleType(ego_ob.type) || ego_ob.type == "motorcycle") continue;
    const VehicleParameters vehicle = VehicleParameters::FromBox(ego_ob.length, ego_ob.width);
    for (std::int64_t k = ego_ob.FirstStep() + past; k + min_future <= ego_ob.LastStep(); k += stride) {
      // Every history and future step must be recorded for the ego.
      bool complete = true;
      const std::int64_t last = std::min(k + full_future, ego_ob.LastStep());
      for (std::int64_t j = k - past; j <= last && complete; ++j) complete = ego_ob.At(j) != nullptr;
      if (!complete) continue;
      ++rep.candidates;

      Scene sc;
      const CrState& now = *ego_ob.At(k);
      const Pose2 origin = vehicle.RearAxleFromCenter(now.pose);
      sc.id = rec.benchmark_id + "/" + std::to_string(ego_ob.id) + "/" + std::to_string(k);
      sc.ego.vehicle = vehicle;
      for (std::int64_t j = k - past; j <= k; j += half) {
        const CrState& s = *ego_ob.At(j);
        sc.ego.history.push_back(
            ToSceneState(s, origin, vehicle.RearAxleFromCenter(s.pose), static_cast<double>(j - k) * dt));
      }
      sc.ego.history.back().pose = Pose2();  // exactly the origin (removes rounding of the round trip)
      for (std::int64_t j = k + 1; j <= last; ++j) {
        const CrState& s = *ego_ob.At(j);
        sc.ego.future.push_back(
            ToSceneState(s, origin, vehicle.RearAxleFromCenter(s.pose), static_cast<double>(j - k) * dt));
      }
      sc.ego.speed = now.velocity;
      if (std::isfinite(now.acceleration)) {
        sc.ego.acceleration = now.acceleration;
      } else {
        const CrState* a = ego_ob.At(k - 1);
        const CrState* b = ego_ob.At(k + 1);
        sc.ego.acceleration = (a && b) ? (b->velocity - a->velocity) / (2 * dt) : 0.0;
      }
      if (const CrState *a = ego_ob.At(k - 1), *b = ego_ob.At(k + 1); a && b)
        sc.ego.yaw_rate = AngleDiff(b->pose.heading, a->pose.heading) / (2 * dt);

      // Agents: present at k within the radius (nearest first), then late entries.
      struct Cand {
        double distance;
        bool late;
        const CrObstacle* ob;
      };
      std::vector<Cand> cands;
      for (const auto& ob : rec.obstacles) {
        if (&ob == &ego_ob) continue;
        if (const CrState* s = ob.At(k)) {
          const double d = (s->pose.Position() - origin.Position()).norm();
          if (d <= options.agent_radius) cands.push_back({d, false, &ob});
          continue;
        }
        for (std::int64_t j = k + 1; j <= k + full_future; ++j) {
          if (const CrState* s = ob.At(j)) {
            const double d = (s->pose.Position() - origin.Position()).norm();
            if (d <= options.agent_radius) cands.push_back({d, true, &ob});
            break;
          }
        }
      }
      std::stable_sort(cands.begin(), cands.end(), [](const Cand& a, const Cand& b) {
        return a.late != b.late ? !a.late : a.distance < b.distance;
      });
      for (const auto& c : cands) {
        Agent ag;
        ag.id = std::to_string(c.ob->id);
        ag.type = AgentTypeOf(c.ob->type);
        ag.length = c.ob->length;
        ag.width = c.ob->width;
        for (std::int64_t j = k - past; j <= k; j += half)
          if (const CrState* s = c.ob->At(j))
            ag.history.push_back(ToSceneState(*s, origin, s->pose, static_cast<double>(j - k) * dt));
        for (std::int64_t j = k + 1; j <= k + full_future; ++j)
          if (const CrState* s = c.ob->At(j))
            ag.future.push_back(ToSceneState(*s, origin, s->pose, static_cast<double>(j - k) * dt));
        if (!ag.history.empty() || !ag.future.empty()) sc.agents.push_back(std::move(ag));
      }

      // Route: the lanelets the ego's box centre passes through.
      std::vector<size_t> route;
      for (std::int64_t j = k; j <= last; ++j) {
        const CrState& s = *ego_ob.At(j);
        std::vector<size_t> prefer;
        if (!route.empty()) {
          prefer.push_back(route.back());
          for (auto succ : rec.lanelets[route.back()].successors)
            if (auto n = gm.Find(succ)) prefer.push_back(*n);
        }
        const auto at = gm.Locate(s.pose.Position(), s.pose.heading, prefer);
        if (at && (route.empty() || route.back() != *at) &&
            std::find(route.begin(), route.end(), *at) == route.end())
          route.push_back(*at);
      }
      // Map: lanelets within the radius, plus the route.
      std::set<size_t> keep(route.begin(), route.end());
      for (size_t i = 0; i < rec.lanelets.size(); ++i) {
        if (gm.lane_polygons[i].BoundaryDistance(origin.Position()) <= options.map_radius ||
            gm.lane_polygons[i].Contains(origin.Position()))
          keep.insert(i);
      }
      for (size_t i : keep) sc.map.lanes.push_back(ToSceneLane(rec.lanelets[i], gm, i, origin));
      for (const auto& a : gm.areas) {
        bool any = false;
        for (auto i : a.lanelets) any = any || keep.count(i);
        if (!any) continue;
        std::vector<Vec2> ring;
        for (const auto& p : a.polygon.Ring()) ring.push_back(origin.PointToLocal(p));
        MapArea area{a.id, a.type, Polygon(ring, a.id), {}};
        for (auto i : a.lanelets) area.lane_ids.push_back(std::to_string(rec.lanelets[i].id));
        sc.map.areas.push_back(std::move(area));
      }
      for (auto i : route) sc.route.lane_ids.push_back(std::to_string(rec.lanelets[i].id));
      sc.route.command = Command::kStraight;
      if (!route.empty()) {
        const auto& first = gm.centerlines[route.front()];
        const auto& final_lane = gm.centerlines[route.back()];
        const Vec2 p_end = ego_ob.At(last)->pose.Position();
        const double h0 = first.HeadingAt(first.Project(now.pose.Position()).s);
        const double h1 = final_lane.HeadingAt(final_lane.Project(p_end).s);
        const double turn = AngleDiff(h1, h0);
        if (turn > kPi / 6) sc.route.command = Command::kLeft;
        if (turn < -kPi / 6) sc.route.command = Command::kRight;
      }
      auto& pv = sc.provenance;
      pv.dataset = "commonroad";
      pv.source = rec.path.substr(rec.path.find_last_of('/') + 1);
      pv.ego_id = std::to_string(ego_ob.id);
      pv.time_step = k;
      pv.time_step_size = dt;
      pv.origin = origin;
      pv.tags["benchmark_id"] = rec.benchmark_id;
      pv.tags["commonroad_version"] = rec.version;
      if (!rec.location.empty()) pv.tags["location"] = rec.location;
      std::string repaired;
      for (size_t i : keep)
        if (!rec.lanelets[i].defect.empty())
          repaired += (repaired.empty() ? "" : ",") + std::to_string(rec.lanelets[i].id);
      if (!repaired.empty()) pv.tags["repaired_lanelets"] = repaired;

      auto problems = ValidateScene(sc);
      if (!problems.empty()) {
        ++rep.dropped_invalid;
        rep.problems.push_back(problems.front());
        continue;
      }
      scenes.push_back(std::move(sc));
      ++rep.scenes;
      if (options.max_scenes > 0 && rep.scenes >= options.max_scenes) return scenes;
    }
  }
  if (scenes.empty()) rep.no_scene_reason = NoSceneReason(rec, options, rep);
  return scenes;
}

}  // namespace rewam
