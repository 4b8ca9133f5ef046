#include "rewam/core/eval/pdms.h"

#include <algorithm>
#include <cmath>
#include <set>
#include <unordered_map>

#include "rewam/core/angles.h"
#include "rewam/core/error.h"
#include "rewam/core/eval/pdm_closed.h"
#include "rewam/core/trajectory.h"

namespace rewam::eval {

// ---- geometry helpers ------------------------------------------------------------------------------------

namespace {

// Hand-written separating-axis test: the boxes are convex quadrilaterals, for which this is exact, and it is
// much cheaper than a general polygon intersection (it runs ~10^5 times per scene).
bool SeparatedAlongEdges(const std::array<Vec2, 4>& a, const std::array<Vec2, 4>& b) {
  for (int i = 0; i < 4; ++i) {
    const Vec2 e = a[(i + 1) % 4] - a[i];
    const Vec2 axis(-e.y(), e.x());
    double amin = axis.dot(a[0]), amax = amin;
    for (int k = 1; k < 4; ++k) {
      const double v = axis.dot(a[k]);
      amin = std::min(amin, v);
      amax = std::max(amax, v);
    }
    double bmin = axis.dot(b[0]), bmax = bmin;
    for (int k = 1; k < 4; ++k) {
      const double v = axis.dot(b[k]);
      bmin = std::min(bmin, v);
      bmax = std::max(bmax, v);
    }
    if (amax < bmin || bmax < amin) return true;  // strict: touching boxes intersect (shapely `intersects`)
  }
  return false;
}

Eigen::AlignedBox2d BoundsOf(const std::array<Vec2, 4>& c) {
  Eigen::AlignedBox2d b;
  for (const auto& p : c) b.extend(p);
  return b;
}

// Closed point-in-convex-quadrilateral test (either orientation).
bool ConvexCovers(const std::array<Vec2, 4>& q, const Vec2& p) {
  int sign = 0;
  for (int i = 0; i < 4; ++i) {
    const Vec2 e = q[(i + 1) % 4] - q[i];
    const Vec2 d = p - q[i];
    const double c = e.x() * d.y() - e.y() * d.x();
    if (c == 0.0) continue;
    const int s = c > 0 ? 1 : -1;
    if (sign == 0)
      sign = s;
    else if (s != sign)
      return false;
  }
  return true;
}

bool SegmentIntersectsBox(const Vec2& a, const Vec2& b, const std::array<Vec2, 4>& q) {
  if (ConvexCovers(q, a) || ConvexCovers(q, b)) return true;
  for (int i = 0; i < 4; ++i)
    if (SegmentsIntersect(a, b, q[i], q[(i + 1) % 4])) return true;
  return false;
}

// Angle between the ego heading and the direction to the object, in [0, pi]; NaN when the points coincide
// (numpy gives NaN there too, and then the object is neither ahead nor behind).
double RelativeAngle(const Pose2& ego, const Vec2& object) {
  const Vec2 d = object - ego.Position();
  const double n = d.norm();
  if (n == 0.0) return kNaN;
  const double c = std::clamp((std::cos(ego.heading) * d.x() + std::sin(ego.heading) * d.y()) / n, -1.0, 1.0);
  return std::acos(c);
}
constexpr double kAheadAngle = 30.0 * kPi / 180.0;
constexpr double kBehindAngle = 150.0 * kPi / 180.0;
bool IsAhead(double angle) { return angle < kAheadAngle; }
bool IsBehind(double angle) { return angle > kBehindAngle; }

ObservedBox MakeBox(int track, const Pose2& center, double length, double width, double vx, double vy) {
  ObservedBox b;
  b.track = track;
  b.corners = OrientedBox{center, length, width}.Corners();
  b.center = center.Position();
  b.heading = center.heading;
  b.vx = vx;
  b.vy = vy;
  b.bounds = BoundsOf(b.corners);
  return b;
}

bool HasVelocity(AgentType type) { return type != AgentType::kStaticObject; }

}  // namespace

bool BoxesIntersect(const std::array<Vec2, 4>& a, const std::array<Vec2, 4>& b) {
  return !SeparatedAlongEdges(a, b) && !SeparatedAlongEdges(b, a);
}

// ---- observation -----------------------------------------------------------------------------------------

const char* ToString(AgentRate rate) { return rate == AgentRate::k2Hz ? "2" : "10"; }

AgentRate ParseAgentRate(const std::string& name) {
  if (name == "10") return AgentRate::k10Hz;
  if (name == "2") return AgentRate::k2Hz;
  throw Error("agent rate: unknown value '" + name + "' (expected 10 or 2, in Hz)");
}

namespace {

constexpr double kNavsimFrameInterval = 0.5;  // NAVSIM's annotation frames (OpenScene, 2 Hz)
constexpr double kFrameTimeTolerance = 1e-6;

bool OnNavsimFrame(double t) {
  const double k = std::round(t / kNavsimFrameInterval);
  return std::abs(t - k * kNavsimFrameInterval) <= kFrameTimeTolerance;
}

// Keeps the states logged at NAVSIM's 2 Hz frame times (`states` sorted by time). Throws when the states span a
// 2 Hz instant but none lies on one: the recording's times are off the 0.5 s grid, and keeping nothing would
// drop the agent silently.
std::vector<ObjectState> KeepNavsimFrames(const Agent& agent, const std::vector<ObjectState>& states) {
  std::vector<ObjectState> kept;
  for (const auto& s : states)
    if (OnNavsimFrame(s.t)) kept.push_back(s);
  if (kept.empty() && !states.empty()) {
    const double first = std::ceil(states.front().t / kNavsimFrameInterval - 1e-9) * kNavsimFrameInterval;
    if (first <= states.back().t)
      throw Error("agent '" + agent.id + "': 2 Hz agent sampling: its logged states span t = " +
                  std::to_string(first) + " s but none lies on the 0.5 s grid (times off the 2 Hz frames)");
  }
  return kept;
}

}  // namespace

Observation LogReplayObservation(const Scene& scene, int num_frames, AgentRate rate) {
  Observation obs;
  obs.frames.resize(static_cast<size_t>(num_frames));
  const double t_end = kStep * (num_frames - 1);
  constexpr double kEps = 1e-9;
  for (const Agent& agent : scene.agents) {
    std::vector<ObjectState> states;
    for (const auto* list : {&agent.history, &agent.future})
      for (const auto& s : *list)
        if (s.t >= -kEps && s.t <= t_end + kEps) states.push_back(s);
    if (states.empty()) continue;
    std::sort(states.begin(), states.end(),
              [](const ObjectState& a, const ObjectState& b) { return a.t < b.t; });
    if (rate == AgentRate::k2Hz) {
      states = KeepNavsimFrames(agent, states);
      if (states.empty()) continue;
    }
    std::vector<double> headings;
    for (const auto& s : states) headings.push_back(s.pose.heading);
    headings = UnwrapAngles(headings);
    const bool moving = HasVelocity(agent.type);
    const int track = static_cast<int>(obs.tracks.size());
    TrackInfo info{agent.id, agent.type, 0.0};
    bool first = true;
    for (int k = 0; k < num_frames; ++k) {
      const double t = kStep * k;
      Pose2 pose;
      double vx = 0.0, vy = 0.0;
      if (states.size() == 1) {
        // NAVSIM's quirk: a track seen once is inserted, unmoved, into every frame.
        pose = states[0].pose;
        vx = states[0].vx;
        vy = states[0].vy;
      } else {
        if (t < states.front().t - kEps || t > states.back().t + kEps) continue;
        size_t j =
            static_cast<size_t>(std::upper_bound(states.begin(), states.end(), t,
                                                 [](double v, const ObjectState& s) { return v < s.t; }) -
                                states.begin());
        j = std::clamp<size_t>(j, 1, states.size() - 1);
        const ObjectState& a = states[j - 1];
        const ObjectState& b = states[j];
        const double f = std::clamp((t - a.t) / (b.t - a.t), 0.0, 1.0);
        pose = {a.pose.x + f * (b.pose.x - a.pose.x), a.pose.y + f * (b.pose.y - a.pose.y),
                WrapAngle(headings[j - 1] + f * (headings[j] - headings[j - 1]))};
        vx = a.vx + f * (b.vx - a.vx);
        vy = a.vy + f * (b.vy - a.vy);
      }
      if (!moving) vx = vy = 0.0;
      if (first) {
        info.first_speed = std::hypot(vx, vy);
        first = false;
      }
      obs.frames[static_cast<size_t>(k)].push_back(MakeBox(track, pose, agent.length, agent.width, vx, vy));
    }
    if (!first) obs.tracks.push_back(info);
  }
  return obs;
}

Observation ConstantVelocityObservation(const Scene& scene, int num_frames, double radius) {
  Observation obs;
  obs.frames.resize(static_cast<size_t>(num_frames));
  const Vec2 ego_center = scene.ego.vehicle.CenterFromRearAxle(scene.ego.Current().pose).Position();
  for (const Agent& agent : scene.agents) {
    if (!agent.PresentAtZero()) continue;
    const ObjectState& s = agent.history.back();
    if ((s.pose.Position() - ego_center).norm() > radius) continue;
    const bool moving = HasVelocity(agent.type);
    const double vx = moving ? s.vx : 0.0, vy = moving ? s.vy : 0.0;
    const int track = static_cast<int>(obs.tracks.size());
    obs.tracks.push_back({agent.id, agent.type, std::hypot(vx, vy)});
    for (int k = 0; k < num_frames; ++k) {
      const double t = kStep * k;
      const Pose2 pose(s.pose.x + vx * t, s.pose.y + vy * t, s.pose.heading);
      obs.frames[static_cast<size_t>(k)].push_back(MakeBox(track, pose, agent.length, agent.width, vx, vy));
    }
  }
  return obs;
}

// ---- map -------------------------------------------------------------------------------------------------

DrivableMap DrivableMap::FromScene(const Scene& scene, double radius) {
  DrivableMap m;
  const Vec2 c = scene.ego.vehicle.CenterFromRearAxle(scene.ego.Current().pose).Position();
  // A polygon inside a box farther than `radius` from c neither contains c nor comes within `radius` of it: the
  // box test spares far polygons (and far lanes their outline's construction and validation) the exact test.
  const auto box_far = [&](const Eigen::AlignedBox2d& b) { return !b.isEmpty() && b.exteriorDistance(c) > radius; };
  const auto near = [&](const Polygon& p) {
    return !box_far(p.Bounds()) && (p.Contains(c) || p.BoundaryDistance(c) <= radius);
  };
  // nuPlan's route is a list of roadblocks and route_lane_ids are all their lanes: a route lane brings along every
  // lane of the areas that hold it (a lane change inside the route's roadblock is not oncoming traffic).
  std::set<std::string> route(scene.route.lane_ids.begin(), scene.route.lane_ids.end());
  for (const MapArea& area : scene.map.areas) {
    if (std::any_of(area.lane_ids.begin(), area.lane_ids.end(), [&](const std::string& id) {
          return std::find(scene.route.lane_ids.begin(), scene.route.lane_ids.end(), id) != scene.route.lane_ids.end();
        }))
      route.insert(area.lane_ids.begin(), area.lane_ids.end());
  }
  for (const Lane& lane : scene.map.lanes) {
    // The outline's vertices (also those of its repair, AreaBetweenBounds) lie within its bounds' points' box.
    Eigen::AlignedBox2d box;
    for (const auto* bound : {&lane.left_boundary, &lane.right_boundary})
      for (const Vec2& q : bound->Points()) box.extend(q);
    if (box_far(box)) continue;
    std::optional<Polygon> poly = lane.OutlinePolygon();
    if (!poly) {
      ++m.skipped_lanes;
      continue;
    }
    if (!near(*poly)) continue;
    m.lanes.push_back({std::move(*poly), route.count(lane.id) > 0});
  }
  for (const MapArea& area : scene.map.areas) {
    if (area.polygon.Empty() || !near(area.polygon)) continue;
    if (IsDrivable(area.type)) m.drivable.push_back(area.polygon);
    if (area.type == AreaType::kIntersection) m.intersections.push_back(area.polygon);
  }
  if (m.drivable.empty())
    for (const auto& l : m.lanes) m.drivable.push_back(l.polygon);
  return m;
}

namespace {
// Polygon::BoundaryDistance(p) <= tolerance, stopping at the first edge that is near enough.
bool BoundaryWithin(const Polygon& polygon, const Vec2& p, double tolerance) {
  const auto& ring = polygon.Ring();
  for (size_t i = 0; i < ring.size(); ++i)
    if (PointSegmentDistance(p, ring[i], ring[(i + 1) % ring.size()]) <= tolerance) return true;
  return false;
}
}  // namespace

// Inside the union of the drivable polygons, without computing the union (Boost.Geometry's overlay loses whole
// polygons when abutting edges are collinear up to rounding, which map frame changes always produce): p is inside
// when it is strictly inside one polygon, or when it lies on a seam, i.e. within kSeamTolerance of the boundaries
// of two or more polygons and every one of four probes kSeamProbe away from p (at directions that no map edge is
// likely to follow) is strictly inside some polygon. A point on the outer boundary fails a probe and counts as
// outside, as shapely's `contains` on the union would have it.
bool DrivableMap::InDrivable(const Vec2& p) const {
  constexpr double kSeamTolerance = 1e-9, kSeamProbe = 1e-6;
  int near_boundary = 0;
  for (const Polygon& q : drivable) {
    if (q.Contains(p)) return true;
    const Eigen::AlignedBox2d b(q.Bounds().min() - Vec2::Constant(kSeamTolerance),
                                q.Bounds().max() + Vec2::Constant(kSeamTolerance));
    if (b.contains(p) && BoundaryWithin(q, p, kSeamTolerance)) ++near_boundary;
  }
  if (near_boundary < 2) return false;
  for (int k = 0; k < 4; ++k) {
    const double a = 0.4 + k * kPi / 2;
    const Vec2 probe = p + kSeamProbe * Vec2(std::cos(a), std::sin(a));
    if (std::none_of(drivable.begin(), drivable.end(), [&](const Polygon& q) { return q.Contains(probe); }))
      return false;
  }
  return true;
}
bool DrivableMap::InIntersection(const Vec2& p) const {
  return std::any_of(intersections.begin(), intersections.end(),
                     [&](const Polygon& q) { return q.Contains(p); });
}

// ---- centreline ------------------------------------------------------------------------------------------

namespace {

double HeadingErrorAtNearestVertex(const Lane& lane, const Pose2& pose) {
  const auto& pts = lane.centerline.Points();
  if (pts.size() < 2) return kPi;
  size_t best = 0;
  double best_d = std::numeric_limits<double>::infinity();
  for (size_t i = 0; i < pts.size(); ++i) {
    const double d = (pts[i] - pose.Position()).squaredNorm();
    if (d < best_d) best_d = d, best = i;
  }
  const size_t i0 = best + 1 < pts.size() ? best : best - 1;
  const Vec2 dir = pts[i0 + 1] - pts[i0];
  return std::abs(AngleDiff(std::atan2(dir.y(), dir.x()), pose.heading));
}

}  // namespace

Centerline BuildCenterline(const Scene& scene, int max_lanes) {
  Centerline out;
  const Pose2 rear = scene.ego.Current().pose;
  const Pose2 center = scene.ego.vehicle.CenterFromRearAxle(rear);
  std::vector<const Lane*> route;
  for (const auto& id : scene.route.lane_ids)
    if (const Lane* l = scene.map.FindLane(id); l != nullptr && l->centerline.Size() >= 2) route.push_back(l);

  const auto outline_polygon = [](const Lane& l) { return l.OutlinePolygon(); };

  std::vector<const Lane*> chain;
  if (!route.empty()) {
    // Starting lane: on-route lanes containing the rear axle, smallest heading error; else containing the
    // centre; else the nearest to the ego footprint (its centre).
    int start = -1;
    double best = std::numeric_limits<double>::infinity();
    std::vector<std::optional<Polygon>> polys;
    for (const Lane* l : route) polys.push_back(outline_polygon(*l));
    for (size_t i = 0; i < route.size(); ++i) {
      if (polys[i] && polys[i]->Contains(rear.Position())) {
        const double e = HeadingErrorAtNearestVertex(*route[i], rear);
        if (e < best) best = e, start = static_cast<int>(i);
      }
    }
    for (size_t i = 0; start < 0 && i < route.size(); ++i)
      if (polys[i] && polys[i]->Contains(center.Position())) start = static_cast<int>(i);
    if (start < 0) {
      best = std::numeric_limits<double>::infinity();
      for (size_t i = 0; i < route.size(); ++i) {
        const double d = polys[i] ? polys[i]->BoundaryDistance(center.Position())
                                  : route[i]->centerline.Project(center.Position()).distance;
        if (d < best) best = d, start = static_cast<int>(i);
      }
    }
    // Follow the route from the starting lane (NAVSIM searches the on-route lane graph): the next lane is an
    // unused route lane listed as a successor, else (maps without successor lists) an unused route lane
    // starting within 1 m of the current lane's end. Parallel route lanes of the same roadblock are therefore
    // never chained.
    std::vector<char> used(route.size(), 0);
    size_t i = static_cast<size_t>(start);
    used[i] = 1;
    chain.push_back(route[i]);
    while (static_cast<int>(chain.size()) < max_lanes) {
      const Lane* cur = route[i];
      size_t next = route.size();
      for (size_t j = 0; j < route.size() && next == route.size(); ++j)
        if (!used[j] &&
            std::find(cur->successors.begin(), cur->successors.end(), route[j]->id) != cur->successors.end())
          next = j;
      for (size_t j = 0; j < route.size() && next == route.size(); ++j)
        if (!used[j] &&
            (route[j]->centerline.Points().front() - cur->centerline.Points().back()).norm() < 1.0)
          next = j;
      if (next == route.size()) break;
      i = next;
      used[i] = 1;
      chain.push_back(route[i]);
    }
  } else if (!scene.map.lanes.empty()) {
    const Lane* best_lane = nullptr;
    double best = std::numeric_limits<double>::infinity();
    for (const Lane& l : scene.map.lanes) {
      if (l.centerline.Size() < 2) continue;
      const auto pr = l.centerline.Project(rear.Position());
      if (std::abs(AngleDiff(l.centerline.HeadingAt(pr.s), rear.heading)) > 0.5 * kPi) continue;
      if (pr.distance < best) best = pr.distance, best_lane = &l;
    }
    std::set<const Lane*> seen;
    for (const Lane* l = best_lane;
         l != nullptr && static_cast<int>(chain.size()) < max_lanes && !seen.count(l);) {
      seen.insert(l);
      chain.push_back(l);
      l = l->successors.empty() ? nullptr : scene.map.FindLane(l->successors.front());
    }
  }
  std::vector<Vec2> pts;
  for (const Lane* l : chain) {
    const auto& lp = l->centerline.Points();
    if (pts.empty()) {
      pts = lp;
      continue;
    }
    // A successor that overlaps its predecessor (a ramp merging into a through lane whose centreline starts
    // far behind) is entered where the path so far ends: its part before the projection of that end is
    // dropped, so the path never jumps back. For lanes that continue end to end the projection is their
    // start.
    const double s0 = l->centerline.Project(pts.back()).s;
    const auto& ls = l->centerline.ArcLengths();
    pts.push_back(l->centerline.PointAt(s0));
    for (size_t k = 0; k < lp.size(); ++k)
      if (ls[k] > s0) pts.push_back(lp[k]);
  }
  if (pts.size() < 2) {
    // No map: a straight line along the ego heading.
    pts = {rear.Position() - 10.0 * rear.Direction(), rear.Position() + 300.0 * rear.Direction()};
  }
  out.path = Polyline(std::move(pts));
  if (!chain.empty() && std::isfinite(chain.front()->speed_limit) && chain.front()->speed_limit > 0.0)
    out.speed_limit = chain.front()->speed_limit;
  return out;
}

// ---- scoring ---------------------------------------------------------------------------------------------

namespace {

struct StepGeometry {
  std::array<Vec2, 4> corners;
  Eigen::AlignedBox2d bounds;
  Vec2 center;
  Pose2 rear;
  double speed = 0.0;
  bool multiple_lanes = false, non_drivable = false, oncoming = false, rear_in_intersection = false,
       center_in_intersection = false;
};

std::vector<StepGeometry> Geometry(const std::vector<EgoState>& states, const DrivableMap& map,
                                   const VehicleParameters& vehicle) {
  std::vector<StepGeometry> g(states.size());
  for (size_t t = 0; t < states.size(); ++t) {
    StepGeometry& s = g[t];
    s.rear = states[t].Pose();
    s.speed = states[t].Speed();
    const OrientedBox box = vehicle.BoxAt(s.rear);
    s.corners = box.Corners();
    s.center = box.center.Position();
    s.bounds = BoundsOf(s.corners);
    int lanes_touched = 0;
    bool one_holds_all = false;
    s.oncoming = true;
    for (const auto& lane : map.lanes) {
      if (!lane.polygon.Bounds().intersects(s.bounds)) continue;
      int inside = 0;
      for (const auto& c : s.corners) inside += lane.polygon.Contains(c) ? 1 : 0;
      if (inside > 0) ++lanes_touched;
      if (inside == 4) one_holds_all = true;
      if (lane.on_route && s.oncoming && lane.polygon.Contains(s.center)) s.oncoming = false;
    }
    s.multiple_lanes = lanes_touched > 1 && !one_holds_all;
    for (const auto& c : s.corners)
      if (!map.InDrivable(c)) {
        s.non_drivable = true;
        break;
      }
    s.rear_in_intersection = map.InIntersection(s.rear.Position());
    s.center_in_intersection = map.InIntersection(s.center);
  }
  return g;
}

bool AgentTypeIsAgent(AgentType type) { return type != AgentType::kStaticObject; }

void NoCollision(const std::vector<StepGeometry>& g, const Observation& obs, const PdmsOptions& o,
                 SubScores& r) {
  std::vector<char> ignore(obs.tracks.size(), 0);
  for (size_t t = 0; t < g.size() && t < obs.frames.size(); ++t) {
    const StepGeometry& s = g[t];
    for (const ObservedBox& b : obs.frames[t]) {
      if (ignore[static_cast<size_t>(b.track)] || !b.bounds.intersects(s.bounds) ||
          !BoxesIntersect(s.corners, b.corners))
        continue;
      const TrackInfo& track = obs.tracks[static_cast<size_t>(b.track)];
      enum { kStoppedEgo, kStoppedTrack, kRear, kFront, kLateral } type;
      if (s.speed <= o.stopped_speed_collision)
        type = kStoppedEgo;
      else if (!AgentTypeIsAgent(track.type) || track.first_speed <= o.stopped_speed_collision)
        type = kStoppedTrack;
      else if (IsBehind(RelativeAngle(s.rear, b.center)))
        type = kRear;
      else if (SegmentIntersectsBox(s.corners[0], s.corners[3], b.corners))
        type = kFront;
      else
        type = kLateral;
      const bool at_fault = type == kFront || type == kStoppedTrack ||
                            (type == kLateral && (s.multiple_lanes || s.non_drivable));
      if (at_fault) {
        r.nc = std::min(r.nc, AgentTypeIsAgent(track.type) ? 0.0 : 0.5);
        if (r.collision_step < 0) r.collision_step = static_cast<int>(t);
      } else {
        ignore[static_cast<size_t>(b.track)] = 1;
      }
    }
  }
}

double TimeToCollision(const std::vector<StepGeometry>& g, const Observation& obs, const PdmsOptions& o,
                       int last_step, int* step) {
  std::vector<char> ignore(obs.tracks.size(), 0);
  for (int t = 0; t <= last_step && t < static_cast<int>(g.size()); ++t) {
    const StepGeometry& s = g[static_cast<size_t>(t)];
    const bool risky = s.multiple_lanes || s.non_drivable || s.rear_in_intersection;
    for (int k = 0; k < 10; k += 3) {
      const int frame = t + k;
      if (frame >= static_cast<int>(obs.frames.size())) continue;
      const Vec2 shift = s.speed * kStep * k * s.rear.Direction();
      std::array<Vec2, 4> moved = s.corners;
      for (auto& c : moved) c += shift;
      const Eigen::AlignedBox2d mb(s.bounds.min() + shift, s.bounds.max() + shift);
      for (const ObservedBox& b : obs.frames[static_cast<size_t>(frame)]) {
        if (!b.bounds.intersects(mb) || !BoxesIntersect(moved, b.corners)) continue;
        if (ignore[static_cast<size_t>(b.track)] || s.speed < o.stopped_speed_ttc) continue;
        const double angle = RelativeAngle(s.rear, b.center);
        if (IsAhead(angle) || (risky && !IsBehind(angle))) {
          if (step) *step = t;
          return 0.0;
        }
        ignore[static_cast<size_t>(b.track)] = 1;
      }
    }
  }
  return 1.0;
}

double DrivingDirection(const std::vector<StepGeometry>& g, const PdmsOptions& o, bool v2) {
  std::vector<double> d(g.size(), 0.0);
  for (size_t t = 1; t < g.size(); ++t) {
    if (!g[t].oncoming || (v2 && g[t].center_in_intersection)) continue;
    d[t] = (g[t].center - g[t - 1].center).norm();
  }
  double worst = 0.0;
  for (size_t t = 0; t < g.size(); ++t) {
    double w = 0.0;
    for (size_t k = t >= static_cast<size_t>(o.ddc_horizon) ? t - o.ddc_horizon : 0; k <= t; ++k) w += d[k];
    worst = std::max(worst, w);
  }
  return worst < o.ddc_compliance ? 1.0 : (worst < o.ddc_violation ? 0.5 : 0.0);
}

double LaneKeeping(const std::vector<StepGeometry>& g, const Polyline& centerline, const PdmsOptions& o) {
  int count = 0;
  for (const auto& s : g) {
    if (s.center_in_intersection) continue;
    if (centerline.Project(s.center).distance > o.lk_distance) {
      if (++count >= o.lk_steps) return 0.0;
    } else {
      count = 0;
    }
  }
  return 1.0;
}

}  // namespace

std::vector<SubScores> ScoreProposals(const std::vector<std::vector<EgoState>>& states,
                                      const Observation& obs, const DrivableMap& map,
                                      const Polyline& centerline, const PdmsOptions& o,
                                      const std::vector<EgoState>& history,
                                      const VehicleParameters& vehicle) {
  std::vector<SubScores> out(states.size());
  for (size_t i = 0; i < states.size(); ++i) {
    if (states[i].size() < 5)
      throw Error("ScoreProposals: proposal " + std::to_string(i) + " has too few states");
    SubScores& r = out[i];
    const auto g = Geometry(states[i], map, vehicle);
    NoCollision(g, obs, o, r);
    r.dac = std::any_of(g.begin(), g.end(), [](const StepGeometry& s) { return s.non_drivable; }) ? 0.0 : 1.0;
    r.ddc = DrivingDirection(g, o, false);
    r.ttc = TimeToCollision(g, obs, o, static_cast<int>(g.size()) - 1, &r.ttc_step);
    const double s0 = centerline.Project(g.front().center).s;
    const double s1 = centerline.Project(g.back().center).s;
    r.progress = std::max(0.0, s1 - s0);
    r.comfort_detail = EvaluateComfort(states[i], kStep);
    r.comfort = r.comfort_detail.Comfortable() ? 1.0 : 0.0;
    if (o.extended) {
      r.ddc_v2 = DrivingDirection(g, o, true);
      r.tlc = 1.0;
      r.ttc_v2 = TimeToCollision(g, obs, o, std::min(31, static_cast<int>(g.size()) - 1), nullptr);
      r.lk = LaneKeeping(g, centerline, o);
      std::vector<EgoState> hc = history;
      hc.insert(hc.end(), states[i].begin(), states[i].end());
      r.hc = EvaluateComfort(hc, kStep, ComfortVersion::kV2, vehicle.RearAxleToCenter()).Comfortable() ? 1.0
                                                                                                       : 0.0;
    }
  }
  // v1.1 aggregation.
  double best = 0.0;
  for (const auto& r : out) best = std::max(best, r.progress * r.nc * r.dac);
  for (auto& r : out) {
    const double m = r.nc * r.dac;
    if (best > o.progress_threshold)
      r.ep = r.progress * m / best;
    else
      r.ep = m == 0.0 ? 0.0 : 1.0;
    r.pdms = m * (5.0 * r.ttc + 5.0 * r.ep + 2.0 * r.comfort) / 12.0;
  }
  if (o.extended) {
    double best2 = 0.0;
    for (const auto& r : out) best2 = std::max(best2, r.progress * r.nc * r.dac * r.ddc_v2 * r.tlc);
    for (auto& r : out) {
      r.ep_v2 = best2 > o.progress_threshold ? std::clamp(r.progress / best2, 0.0, 1.0) : 1.0;
      r.epdms =
          r.nc * r.dac * r.ddc_v2 * r.tlc * (5.0 * r.ep_v2 + 5.0 * r.ttc_v2 + 2.0 * r.lk + 2.0 * r.hc) / 14.0;
    }
  }
  return out;
}

// ---- scene-level pipeline --------------------------------------------------------------------------------

EgoState InitialEgoState(const Scene& scene) {
  EgoState s;
  const Pose2 p = scene.ego.Current().pose;
  s.x = p.x;
  s.y = p.y;
  s.heading = p.heading;
  s.vx = scene.ego.speed;
  s.ax = std::isfinite(scene.ego.acceleration) ? scene.ego.acceleration : 0.0;
  return s;
}

std::vector<EgoState> HistoryEgoStates(const Scene& scene) {
  // Interpolate the logged frames at start + 0.1 k (< end), drop the last (pdms.md section 7, HC).
  // Accelerations are the logged longitudinal ones where known (0 otherwise); lateral acceleration is not
  // logged (0).
  const auto& h = scene.ego.history;
  std::vector<EgoState> out;
  if (h.size() < 2) return out;
  std::vector<TrajectoryPoint> pts;
  for (const auto& s : h) pts.push_back({s.t, s.pose, s.Speed(), s.acceleration});
  const Trajectory traj(pts, "ego.history");
  const double start = h.front().t, end = h.back().t;
  for (int k = 0;; ++k) {
    const double t = start + kStep * k;
    if (!(t < end - 1e-9)) break;
    const Pose2 p = traj.PoseAt(t);
    EgoState s;
    s.x = p.x;
    s.y = p.y;
    s.heading = p.heading;
    size_t j = 1;
    while (j + 1 < h.size() && h[j].t < t) ++j;
    const double f = std::clamp((t - h[j - 1].t) / (h[j].t - h[j - 1].t), 0.0, 1.0);
    s.vx = h[j - 1].Speed() + f * (h[j].Speed() - h[j - 1].Speed());
    const double a0 = std::isfinite(h[j - 1].acceleration) ? h[j - 1].acceleration : 0.0;
    const double a1 = std::isfinite(h[j].acceleration) ? h[j].acceleration : 0.0;
    s.ax = a0 + f * (a1 - a0);
    out.push_back(s);
  }
  if (!out.empty()) out.pop_back();
  return out;
}

namespace {
void CheckPoses(const std::vector<Pose2>& poses) {
  if (static_cast<int>(poses.size()) != kNavsimPoses)
    throw Error("poses: expected " + std::to_string(kNavsimPoses) + " poses, got " +
                std::to_string(poses.size()));
  for (size_t i = 0; i < poses.size(); ++i)
    if (!std::isfinite(poses[i].x) || !std::isfinite(poses[i].y) || !std::isfinite(poses[i].heading))
      throw Error("poses[" + std::to_string(i) + "]: not finite");
}
}  // namespace

std::vector<EgoState> SimulatePoses(const Scene& scene, const std::vector<Pose2>& poses,
                                    const TrackerParameters& tracker) {
  CheckPoses(poses);
  const Pose2 origin = scene.ego.Current().pose;
  std::vector<Pose2> global;
  for (const auto& p : poses) global.push_back(Compose(origin, p));
  const auto reference = ResampleLikeNavsim(origin, global);
  return SimulateProposal(InitialEgoState(scene), reference, kStep, tracker);
}

namespace {
PdmClosedOptions PdmClosedOptionsFor(const PdmsOptions& options) {
  PdmClosedOptions o;
  o.tracker = options.tracker;
  return o;
}
}  // namespace

SceneEvaluator::SceneEvaluator(const Scene& scene, const PdmsOptions& options)
    : scene_(&scene),
      options_(options),
      map_(DrivableMap::FromScene(scene, options.map_radius)),
      observation_(LogReplayObservation(scene, kNumObservedFrames, options.agent_rate)),
      centerline_(BuildCenterline(scene)) {
  const PdmClosedResult pdm = RunPdmClosed(scene, map_, centerline_, PdmClosedOptionsFor(options_));
  // The cached PDM-Closed trajectory (0.1 s states) is re-simulated alongside the agent (pdms.md section
  // 0.5).
  std::vector<Pose2> ref;
  for (const auto& s : pdm.states) ref.push_back(s.Pose());
  pdm_states_ = SimulateProposal(InitialEgoState(scene), ref, kStep, options_.tracker);
  if (options_.extended) {
    history_ = HistoryEgoStates(scene);
    if (scene.ego.HasFuture() && scene.ego.future.back().t >= kNavsimInterval * kNavsimPoses - 1e-6) {
      const auto human = SimulatePoses(scene, ToNavsimPoses(scene.ego.FutureTrajectory()), options_.tracker);
      human_ = ScoreProposals({human}, observation_, map_, centerline_.path, options_, {}, scene.ego.vehicle)
                   .front();
    }
  }
}

SubScores SceneEvaluator::Evaluate(const std::vector<Pose2>& poses) const {
  const auto agent = SimulatePoses(*scene_, poses, options_.tracker);
  auto scores = ScoreProposals({pdm_states_, agent}, observation_, map_, centerline_.path, options_, history_,
                               scene_->ego.vehicle);
  SubScores r = scores[1];
  if (options_.extended && human_) {
    // Human filter: a sub-metric the human trajectory fails does not count against the agent.
    const SubScores& h = *human_;
    if (h.nc == 0.0) r.nc = 1.0;
    if (h.dac == 0.0) r.dac = 1.0;
    if (h.ddc_v2 == 0.0) r.ddc_v2 = 1.0;
    if (h.tlc == 0.0) r.tlc = 1.0;
    if (h.ttc_v2 == 0.0) r.ttc_v2 = 1.0;
    if (h.ep_v2 == 0.0) r.ep_v2 = 1.0;
    if (h.lk == 0.0) r.lk = 1.0;
    if (h.hc == 0.0) r.hc = 1.0;
    r.epdms =
        r.nc * r.dac * r.ddc_v2 * r.tlc * (5.0 * r.ep_v2 + 5.0 * r.ttc_v2 + 2.0 * r.lk + 2.0 * r.hc) / 14.0;
    // v1.1 PDMS is unaffected by the filter; recompute it from the unfiltered values.
    r.nc = scores[1].nc;
    r.dac = scores[1].dac;
  }
  return r;
}

}  // namespace rewam::eval
