#include "synthetic/families.h"

#include <algorithm>
#include <cmath>

#include "rewam/core/angles.h"
#include "rewam/core/error.h"

namespace rewam::synthetic {
namespace {

constexpr double kT0 = -2.5;  // simulation start: 1 s of warm-up before the history begins

// ---- helpers ----------------------------------------------------------------------------------------------------
Style RandomStyle(Rng& rng, double v_limit) {
  Style s;
  s.alpha = rng.Unit();
  const double a = s.alpha;
  s.v_desired = v_limit * rng.Uniform(0.85, 1.0) * (0.95 + 0.1 * a);
  s.a_max = 1.0 + 1.0 * a;
  s.b_comfort = 1.5 + 1.0 * a;
  s.headway = 1.8 - 0.9 * a;
  s.s0 = 2.5 - 1.0 * a;
  s.critical_gap = 3.0 - 2.4 * a;
  s.merge_gap = 1.4 - 1.0 * a;
  return s;
}

Style PedestrianStyle(Rng& rng) {
  Style s;
  s.alpha = rng.Unit();
  s.v_desired = rng.Uniform(1.0, 1.7);
  s.a_max = 0.8;
  s.b_comfort = 1.5;
  s.headway = 0.5;
  s.s0 = 0.4;
  s.critical_gap = 3.0 - 2.5 * s.alpha;
  s.merge_gap = 0.5;
  return s;
}

void RandomVehicleSize(Rng& rng, Participant& p) {
  if (rng.Bernoulli(0.08)) {  // vans and small trucks
    p.length = rng.Uniform(5.5, 7.0);
    p.width = rng.Uniform(2.0, 2.2);
  } else {
    p.length = rng.Uniform(4.2, 5.1);
    p.width = rng.Uniform(1.75, 2.0);
  }
}

// Centreline or boundary points of `path` over [s0, s1] at `offset` (left positive), kept sparse on straight
// parts: a point every 25 m or whenever the heading turned by 0.03 rad.
std::vector<Vec2> LanePoints(const Path& path, double s0, double s1, double offset) {
  std::vector<Vec2> out;
  auto at = [&](double s) {
    const Pose2 p = path.PoseAt(s);
    return Vec2(p.x - std::sin(p.heading) * offset, p.y + std::cos(p.heading) * offset);
  };
  out.push_back(at(s0));
  double last_s = s0, last_h = path.PoseAt(s0).heading;
  for (double s = s0 + 0.5; s < s1; s += 0.5) {
    const double h = path.PoseAt(s).heading;
    if (s - last_s >= 25.0 || std::abs(h - last_h) >= 0.03) {
      out.push_back(at(s));
      last_s = s;
      last_h = h;
    }
  }
  out.push_back(at(s1));
  return out;
}

Lane MakeLane(const std::string& id, const Path& path, double s0, double s1, double width, double limit) {
  Lane l;
  l.id = id;
  l.centerline = Polyline(LanePoints(path, s0, s1, 0.0));
  l.left_boundary = Polyline(LanePoints(path, s0, s1, 0.5 * width));
  l.right_boundary = Polyline(LanePoints(path, s0, s1, -0.5 * width));
  l.speed_limit = limit;
  return l;
}

void AddArea(World& w, const std::string& id, AreaType type, std::vector<Vec2> ring,
             std::vector<std::string> lanes = {}) {
  MapArea a;
  a.id = id;
  a.type = type;
  a.polygon = Polygon(std::move(ring), "synthetic area " + id);
  a.lane_ids = std::move(lanes);
  w.map.areas.push_back(std::move(a));
}

Path Straight(const Pose2& start, double length) {
  Path p;
  p.Start(start);
  p.AppendLine(length);
  return p;
}

Participant& AddVehicle(World& w, const std::string& id, Path path, double s, double v, const Style& style,
                        Rng& rng, double priority = 0.0) {
  Participant p;
  p.id = id;
  p.type = AgentType::kVehicle;
  RandomVehicleSize(rng, p);
  p.path = std::move(path);
  p.s = s;
  p.v = std::max(0.0, v);
  p.style = style;
  p.priority = priority;
  w.participants.push_back(std::move(p));
  return w.participants.back();
}

Participant& AddEgo(World& w, Path path, double s, double v, const Style& style) {
  Participant p;
  p.id = "ego";
  p.is_ego = true;
  const VehicleParameters ego = VehicleParameters::Pacifica();
  p.length = ego.length;
  p.width = ego.width;
  p.path = std::move(path);
  p.s = s;
  p.v = v;
  p.style = style;
  w.participants.insert(w.participants.begin(), std::move(p));
  return w.participants.front();
}

// Arc length at kT0 of a participant that, at speed v, should reach s_target at time T (relative to t = 0).
double PlaceFor(double s_target, double v, double T) { return s_target - v * (T - kT0); }

std::string Tag(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3f", v);
  return buf;
}

// Places `count` vehicles on one lane path around [s_lo, s_hi] with bumper gaps of at least `min_gap`, avoiding
// the occupied intervals already listed.
std::vector<double> SpreadOnLane(Rng& rng, int count, double s_lo, double s_hi, double min_gap,
                                 std::vector<double> occupied) {
  std::vector<double> out;
  for (int k = 0; k < count; ++k) {
    for (int attempt = 0; attempt < 20; ++attempt) {
      const double s = rng.Uniform(s_lo, s_hi);
      bool free = true;
      for (double o : occupied) free = free && std::abs(o - s) >= min_gap;
      if (free) {
        out.push_back(s);
        occupied.push_back(s);
        break;
      }
    }
  }
  return out;
}

// ---- car following ----------------------------------------------------------------------------------------------
World CarFollowing(Rng& rng) {
  World w;
  const double lw = rng.Uniform(3.2, 3.8), limit = rng.Uniform(9.0, 20.0);
  const int n_same = rng.Bernoulli(0.4) ? 2 : 1;
  const bool oncoming = rng.Bernoulli(0.8);
  const double x0 = -250, x1 = 350, len = x1 - x0;
  std::vector<Path> same;
  for (int m = 0; m < n_same; ++m) {
    same.push_back(Straight({x0, -0.5 * lw - m * lw, 0.0}, len));
    Lane l = MakeLane("lane_e" + std::to_string(m), same.back(), 0, len, lw, limit);
    if (m > 0) l.left = LaneNeighbor{"lane_e" + std::to_string(m - 1), true};
    if (m + 1 < n_same) l.right = LaneNeighbor{"lane_e" + std::to_string(m + 1), true};
    if (m == 0 && oncoming) l.left = LaneNeighbor{"lane_w0", false};
    w.map.lanes.push_back(std::move(l));
  }
  const Path opp = Straight({x1, 0.5 * lw, kPi}, len);
  if (oncoming) {
    Lane l = MakeLane("lane_w0", opp, 0, len, lw, limit);
    l.left = LaneNeighbor{"lane_e0", false};
    w.map.lanes.push_back(std::move(l));
  }
  const double top = oncoming ? lw : 0.0, bottom = -n_same * lw;
  AddArea(w, "road", AreaType::kRoadblock, {{x0, bottom}, {x1, bottom}, {x1, top}, {x0, top}});

  const int ego_lane = rng.UniformInt(0, n_same - 1);
  const Style ego_style = RandomStyle(rng, limit);
  const double v_e = ego_style.v_desired * rng.Uniform(0.75, 1.0);
  const double s_e = -x0 - v_e * (0.0 - kT0);  // the ego near x = 0 at t = 0
  AddEgo(w, same[static_cast<size_t>(ego_lane)], s_e, v_e, ego_style);
  w.route = {"lane_e" + std::to_string(ego_lane)};

  int id = 1;
  // Leaders on the ego's lane; the first one brakes.
  const int n_lead = rng.UniformInt(1, 3);
  double s_prev = s_e, v_prev = v_e, len_prev = w.participants[0].length;
  for (int k = 0; k < n_lead; ++k) {
    Style st = RandomStyle(rng, limit * rng.Uniform(0.6, 1.0));
    const double v = std::min(st.v_desired * 1.05, v_prev * rng.Uniform(0.8, 1.05));
    const double gap = (k == 0 && rng.Bernoulli(0.5)) ? rng.Uniform(40.0, 90.0) : v * rng.Uniform(0.8, 2.5) + 4.0;
    Participant& p = AddVehicle(w, "veh_" + std::to_string(id++), same[static_cast<size_t>(ego_lane)], 0, v, st, rng);
    p.s = s_prev + 0.5 * (len_prev + p.length) + gap;
    if (k == 0 && rng.Bernoulli(0.75)) {
      p.brake_time = rng.Uniform(-1.5, 3.5);
      p.brake_speed = v * rng.Uniform(0.0, 0.6);
      p.brake_decel = rng.Uniform(1.5, 3.2);
      w.tags["brake_time"] = Tag(p.brake_time);
    }
    s_prev = p.s;
    v_prev = v;
    len_prev = p.length;
  }
  // Followers behind the ego.
  const int n_follow = rng.UniformInt(0, 2);
  s_prev = s_e;
  len_prev = w.participants[0].length;
  for (int k = 0; k < n_follow; ++k) {
    Style st = RandomStyle(rng, limit);
    const double v = v_e * rng.Uniform(0.9, 1.05);
    Participant& p = AddVehicle(w, "veh_" + std::to_string(id++), same[static_cast<size_t>(ego_lane)], 0, v, st, rng);
    p.s = s_prev - 0.5 * (len_prev + p.length) - (v * rng.Uniform(1.0, 2.5) + 4.0);
    s_prev = p.s;
    len_prev = p.length;
  }
  if (n_same == 2) {
    const int other = 1 - ego_lane;
    const auto ss = SpreadOnLane(rng, rng.UniformInt(0, 3), s_e - 60, s_e + 80, 14.0, {});
    for (double s : ss) {
      Style st = RandomStyle(rng, limit);
      AddVehicle(w, "veh_" + std::to_string(id++), same[static_cast<size_t>(other)], s,
                 st.v_desired * rng.Uniform(0.8, 1.0), st, rng);
    }
  }
  if (oncoming) {
    const auto ss = SpreadOnLane(rng, rng.UniformInt(0, 3), x1 - 150, x1 + 60, 16.0, {});
    for (double s : ss) {
      Style st = RandomStyle(rng, limit);
      AddVehicle(w, "veh_" + std::to_string(id++), opp, s, st.v_desired * rng.Uniform(0.8, 1.0), st, rng);
    }
  }
  return w;
}

// ---- narrow road ------------------------------------------------------------------------------------------------
World NarrowRoad(Rng& rng) {
  World w;
  const double lw = rng.Uniform(3.2, 3.7), limit = rng.Uniform(8.0, 13.0);
  const double wn = rng.Uniform(3.5, 4.2), taper = rng.Uniform(8.0, 15.0), length = rng.Uniform(8.0, 30.0);
  const double xa = rng.Uniform(15.0, 45.0), xb = xa + length, ls = taper + 10.0;
  const double x0 = -250, x1 = xb + 250;
  Path east;
  east.Start({x0, -0.5 * lw, 0});
  east.AppendLine(xa - ls - x0);
  east.AppendQuintic({xa, 0.0, 0.0});
  east.AppendLine(xb - xa);
  east.AppendQuintic({xb + ls, -0.5 * lw, 0.0});
  east.AppendLine(x1 - xb - ls);
  Path west;
  west.Start({x1, 0.5 * lw, kPi});
  west.AppendLine(x1 - xb - ls);
  west.AppendQuintic({xb, 0.0, kPi});
  west.AppendLine(xb - xa);
  west.AppendQuintic({xa - ls, 0.5 * lw, kPi});
  west.AppendLine(xa - ls - x0);
  Lane le = MakeLane("lane_e", east, 0, east.Length(), lw, limit);
  le.left = LaneNeighbor{"lane_w", false};
  Lane lwl = MakeLane("lane_w", west, 0, west.Length(), lw, limit);
  lwl.left = LaneNeighbor{"lane_e", false};
  w.map.lanes.push_back(std::move(le));
  w.map.lanes.push_back(std::move(lwl));
  const double hn = 0.5 * wn;
  AddArea(w, "road", AreaType::kRoadblock,
          {{x0, -lw}, {xa - taper, -lw}, {xa, -hn}, {xb, -hn}, {xb + taper, -lw}, {x1, -lw}, {x1, lw},
           {xb + taper, lw}, {xb, hn}, {xa, hn}, {xa - taper, lw}, {x0, lw}},
          {"lane_e", "lane_w"});
  w.tags["narrow_width"] = Tag(wn);
  w.tags["narrow_length"] = Tag(length);

  const Style ego_style = RandomStyle(rng, limit);
  const double v_e = ego_style.v_desired * rng.Uniform(0.75, 1.0);
  const double s_entry_e = xa - x0 - ls;     // where the ego starts to move over into the narrow part
  const double t_e = rng.Uniform(-0.5, 3.0);  // when the ego would get there
  double s_e = PlaceFor(s_entry_e, v_e, t_e);
  // Keep the ego near x = 0 at t = 0 (the map must extend 100 m around it).
  s_e = std::clamp(s_e, -x0 - 60 - v_e * 2.5, -x0 + 20 - v_e * 2.5);
  AddEgo(w, east, s_e, v_e, ego_style);
  w.route = {"lane_e"};
  int id = 1;
  const int n_onc = rng.UniformInt(1, 2);
  double t_o = std::max(-0.8, t_e + rng.Uniform(-2.0, 2.0));
  const double s_entry_w = x1 - xb - ls;
  double last_s = kInf;
  for (int k = 0; k < n_onc; ++k) {
    Style st = RandomStyle(rng, limit);
    const double v = st.v_desired * rng.Uniform(0.75, 1.0);
    double s = PlaceFor(s_entry_w, v, t_o);
    if (s > last_s - 14.0) s = last_s - 14.0 - rng.Uniform(0, 20);
    AddVehicle(w, "veh_" + std::to_string(id++), west, s, v, st, rng);
    last_s = s;
    t_o += rng.Uniform(1.5, 4.0);
  }
  if (rng.Bernoulli(0.35)) {  // a follower behind the ego
    Style st = RandomStyle(rng, limit);
    const double v = v_e * rng.Uniform(0.9, 1.05);
    Participant& p = AddVehicle(w, "veh_" + std::to_string(id++), east, 0, v, st, rng);
    p.s = s_e - 0.5 * (w.participants[0].length + p.length) - (v * rng.Uniform(1.0, 2.5) + 4.0);
  }
  return w;
}

// ---- intersections ----------------------------------------------------------------------------------------------
struct Intersection {
  std::array<double, 4> theta{};  // outward directions of the arms, counter-clockwise
  double lw = 3.5, d = 10.0, arm = 200.0, limit = 10.0;
  [[nodiscard]] Vec2 Out(int k) const { return {std::cos(theta[static_cast<size_t>(k)]), std::sin(theta[static_cast<size_t>(k)])}; }
  [[nodiscard]] Vec2 Normal(int k) const { return {-std::sin(theta[static_cast<size_t>(k)]), std::cos(theta[static_cast<size_t>(k)])}; }
  // Turn from arm k to arm m: left, straight or right.
  [[nodiscard]] Command Turn(int k, int m) const {
    const double delta = WrapAngle(theta[static_cast<size_t>(m)] - (theta[static_cast<size_t>(k)] + kPi));
    return delta > 0.5 ? Command::kLeft : delta < -0.5 ? Command::kRight : Command::kStraight;
  }
  // Arm reached from arm k by the turn.
  [[nodiscard]] int Exit(int k, Command c) const {
    for (int m = 0; m < 4; ++m)
      if (m != k && Turn(k, m) == c) return m;
    return (k + 2) % 4;
  }
};

struct Movement {
  Path path;
  double s_in = 0, s_out = 0;  // arc lengths of the entry and exit mouths
};

Movement MakeMovement(const Intersection& x, int k, int m) {
  Movement mv;
  const Vec2 in_start = x.arm * x.Out(k) + 0.5 * x.lw * x.Normal(k);
  const Vec2 in_mouth = x.d * x.Out(k) + 0.5 * x.lw * x.Normal(k);
  const Vec2 out_mouth = x.d * x.Out(m) - 0.5 * x.lw * x.Normal(m);
  const double h_in = x.theta[static_cast<size_t>(k)] + kPi, h_out = x.theta[static_cast<size_t>(m)];
  mv.path.Start({in_start.x(), in_start.y(), h_in});
  mv.path.AppendLine(x.arm - x.d);
  mv.s_in = mv.path.Length();
  (void)in_mouth;
  const bool straight = x.Turn(k, m) == Command::kStraight;
  mv.path.AppendQuintic({out_mouth.x(), out_mouth.y(), h_out}, straight ? 1.0 : 0.9);
  mv.s_out = mv.path.Length();
  mv.path.AppendLine(x.arm - x.d);
  return mv;
}

Intersection RandomIntersection(Rng& rng, World& w) {
  Intersection x;
  for (int k = 0; k < 4; ++k) x.theta[static_cast<size_t>(k)] = -0.5 * kPi + k * 0.5 * kPi + rng.Uniform(-0.2, 0.2);
  x.lw = rng.Uniform(3.2, 3.8);
  x.d = x.lw + rng.Uniform(5.0, 10.0);
  x.limit = rng.Uniform(8.0, 13.0);
  // Map: inbound and outbound lanes of every arm, a connector for every movement, the arm roadblocks and the
  // intersection polygon through the mouth corners.
  std::vector<Vec2> ring;
  for (int k = 0; k < 4; ++k) {
    const Vec2 u = x.Out(k), n = x.Normal(k);
    const double hw = x.lw;  // one lane each way: half the road is one lane width
    Path in = Straight({(x.arm * u + 0.5 * x.lw * n).x(), (x.arm * u + 0.5 * x.lw * n).y(),
                        x.theta[static_cast<size_t>(k)] + kPi},
                       x.arm - x.d);
    Path out = Straight({(x.d * u - 0.5 * x.lw * n).x(), (x.d * u - 0.5 * x.lw * n).y(), x.theta[static_cast<size_t>(k)]},
                        x.arm - x.d);
    const std::string ks = std::to_string(k);
    Lane li = MakeLane("arm" + ks + "_in", in, 0, in.Length(), x.lw, x.limit);
    Lane lo = MakeLane("arm" + ks + "_out", out, 0, out.Length(), x.lw, x.limit);
    li.left = LaneNeighbor{lo.id, false};
    lo.left = LaneNeighbor{li.id, false};
    for (int m = 0; m < 4; ++m) {
      if (m == k) continue;
      li.successors.push_back("conn" + ks + std::to_string(m));
      lo.predecessors.push_back("conn" + std::to_string(m) + ks);
    }
    w.map.lanes.push_back(std::move(li));
    w.map.lanes.push_back(std::move(lo));
    const Vec2 a = (x.d - 0.5) * u - hw * n, b = x.arm * u - hw * n, c = x.arm * u + hw * n, e = (x.d - 0.5) * u + hw * n;
    AddArea(w, "arm" + ks, AreaType::kRoadblock, {a, b, c, e}, {"arm" + ks + "_in", "arm" + ks + "_out"});
    ring.push_back(x.d * u - hw * n);
    ring.push_back(x.d * u + hw * n);
  }
  std::vector<std::string> conns;
  for (int k = 0; k < 4; ++k) {
    for (int m = 0; m < 4; ++m) {
      if (m == k) continue;
      const Movement mv = MakeMovement(x, k, m);
      Lane c = MakeLane("conn" + std::to_string(k) + std::to_string(m), mv.path, mv.s_in, mv.s_out, x.lw, x.limit);
      c.in_intersection = true;
      c.predecessors = {"arm" + std::to_string(k) + "_in"};
      c.successors = {"arm" + std::to_string(m) + "_out"};
      conns.push_back(c.id);
      w.map.lanes.push_back(std::move(c));
    }
  }
  AddArea(w, "junction", AreaType::kIntersection, ring, conns);
  return x;
}

void SetRoute(World& w, int k, int m, const Intersection& x) {
  w.route = {"arm" + std::to_string(k) + "_in", "conn" + std::to_string(k) + std::to_string(m),
             "arm" + std::to_string(m) + "_out"};
  w.command = x.Turn(k, m);
}

// A vehicle approaching arm k to take movement m, reaching the mouth at time t (relative to t = 0).
Participant& AddApproach(World& w, Rng& rng, const Intersection& x, const std::string& id, int k, int m, double t,
                         double priority, bool ego) {
  Movement mv = MakeMovement(x, k, m);
  const Style st = RandomStyle(rng, x.limit);
  const double v = st.v_desired * rng.Uniform(0.7, 1.0);
  const double s = std::max(0.0, PlaceFor(mv.s_in, v, t));
  if (ego) {
    Participant& p = AddEgo(w, std::move(mv.path), s, v, st);
    p.priority = priority;
    return p;
  }
  return AddVehicle(w, id, std::move(mv.path), s, v, st, rng, priority);
}

// Keeps vehicles on the same approach lane at least a safe gap apart (the later one is moved back).
void SpaceOut(World& w, const std::vector<size_t>& same_lane) {
  for (size_t a = 1; a < same_lane.size(); ++a) {
    Participant& prev = w.participants[same_lane[a - 1]];
    Participant& cur = w.participants[same_lane[a]];
    const double min_gap = 0.5 * (prev.length + cur.length) + 4.0 + cur.v * 1.0;
    if (cur.s > prev.s - min_gap) cur.s = prev.s - min_gap;
  }
}

World UnprotectedLeft(Rng& rng) {
  World w;
  const Intersection x = RandomIntersection(rng, w);
  const int ego_arm = 0, onc_arm = 2;
  const int ego_exit = x.Exit(ego_arm, Command::kLeft);
  const double t_e = rng.Uniform(-0.5, 4.5);
  AddApproach(w, rng, x, "ego", ego_arm, ego_exit, t_e, 0.0, true);
  SetRoute(w, ego_arm, ego_exit, x);
  int id = 1;
  const int n_onc = rng.UniformInt(1, 3);
  double t_o = t_e + rng.Uniform(-3.0, 3.0);
  std::vector<size_t> onc_lane;
  for (int k = 0; k < n_onc; ++k) {
    const Command c = rng.Bernoulli(0.2) ? Command::kRight : Command::kStraight;
    AddApproach(w, rng, x, "veh_" + std::to_string(id++), onc_arm, x.Exit(onc_arm, c), t_o, 1.0, false);
    onc_lane.push_back(w.participants.size() - 1);
    t_o += rng.Uniform(1.5, 5.0);
  }
  SpaceOut(w, onc_lane);
  std::vector<size_t> ego_lane = {0};
  if (rng.Bernoulli(0.4)) {  // a follower behind the ego, any movement
    const Command c = static_cast<Command>(rng.UniformInt(0, 2));
    AddApproach(w, rng, x, "veh_" + std::to_string(id++), ego_arm, x.Exit(ego_arm, c), t_e + rng.Uniform(1.5, 4.0),
                0.0, false);
    ego_lane.push_back(w.participants.size() - 1);
  }
  SpaceOut(w, ego_lane);
  if (rng.Bernoulli(0.3)) {  // cross traffic
    const int arm = rng.Bernoulli(0.5) ? 1 : 3;
    AddApproach(w, rng, x, "veh_" + std::to_string(id++), arm, x.Exit(arm, Command::kStraight),
                t_e + rng.Uniform(-3.0, 4.0), 0.0, false);
  }
  return w;
}

World FourWay(Rng& rng) {
  World w;
  const Intersection x = RandomIntersection(rng, w);
  const Command ego_turn = static_cast<Command>(rng.Choose({0.35, 0.4, 0.25}));
  const int ego_exit = x.Exit(0, ego_turn);
  const double t_e = rng.Uniform(-0.5, 4.5);
  AddApproach(w, rng, x, "ego", 0, ego_exit, t_e, 0.0, true);
  SetRoute(w, 0, ego_exit, x);
  int id = 1;
  const int n_others = rng.UniformInt(1, 3);
  std::vector<int> arms = {1, 2, 3};
  for (int k = 0; k < n_others; ++k) {
    const int pick = rng.UniformInt(0, static_cast<int>(arms.size()) - 1);
    const int arm = arms[static_cast<size_t>(pick)];
    arms.erase(arms.begin() + pick);
    const Command c = static_cast<Command>(rng.Choose({0.3, 0.45, 0.25}));
    AddApproach(w, rng, x, "veh_" + std::to_string(id++), arm, x.Exit(arm, c), t_e + rng.Uniform(-3.0, 3.0), 0.0,
                false);
  }
  std::vector<size_t> ego_lane = {0};
  if (rng.Bernoulli(0.3)) {
    const Command c = static_cast<Command>(rng.UniformInt(0, 2));
    AddApproach(w, rng, x, "veh_" + std::to_string(id++), 0, x.Exit(0, c), t_e + rng.Uniform(1.5, 4.0), 0.0, false);
    ego_lane.push_back(w.participants.size() - 1);
  }
  SpaceOut(w, ego_lane);
  return w;
}

// ---- merge ------------------------------------------------------------------------------------------------------
World Merge(Rng& rng) {
  World w;
  const double lw = rng.Uniform(3.3, 3.8), limit = rng.Uniform(11.0, 19.0);
  const bool ramp = rng.Bernoulli(0.6);
  const int n_main = ramp ? rng.UniformInt(1, 2) : 2;
  const double x0 = -250, x1 = 400, len = x1 - x0;
  // Main lanes m = 0 (left) .. n_main - 1 (right); the merging vehicle comes from the ramp (right of the main
  // lanes) or changes from the left main lane to the right one.
  auto lane_y = [&](int m) { return -0.5 * lw - m * lw; };
  std::vector<Path> main;
  for (int m = 0; m < n_main; ++m) {
    main.push_back(Straight({x0, lane_y(m), 0.0}, len));
    Lane l = MakeLane("main" + std::to_string(m), main.back(), 0, len, lw, limit);
    if (m > 0) l.left = LaneNeighbor{"main" + std::to_string(m - 1), true};
    if (m + 1 < n_main) l.right = LaneNeighbor{"main" + std::to_string(m + 1), true};
    w.map.lanes.push_back(std::move(l));
  }
  const double l_lc = std::max(40.0, 4.5 * limit) + rng.Uniform(0.0, 20.0);
  const double x_lc = rng.Uniform(10.0, 50.0);  // where the lane change starts (the ego is near x = 0 at t = 0)
  const int target = ramp ? n_main - 1 : 1;
  const double y_from = ramp ? lane_y(n_main) : lane_y(0);
  Path merge_path;
  merge_path.Start({x0, y_from, 0.0});
  merge_path.AppendLine(x_lc - x0);
  merge_path.AppendQuintic({x_lc + l_lc, lane_y(target), 0.0});
  merge_path.AppendLine(x1 - x_lc - l_lc);
  const double bottom = -n_main * lw;
  AddArea(w, "main", AreaType::kRoadblock, {{x0, bottom}, {x1, bottom}, {x1, 0.0}, {x0, 0.0}});
  if (ramp) {
    const double x_t = x_lc + 0.6 * l_lc, x_end = x_lc + l_lc + 10.0;
    const Path ramp_lane = Straight({x0, y_from, 0.0}, x_end - x0);
    Lane l = MakeLane("ramp", ramp_lane, 0, ramp_lane.Length(), lw, limit);
    l.left = LaneNeighbor{"main" + std::to_string(n_main - 1), true};
    l.successors = {"main" + std::to_string(n_main - 1)};
    w.map.lanes.push_back(std::move(l));
    AddArea(w, "ramp", AreaType::kRoadblock,
            {{x0, bottom - lw}, {x_t, bottom - lw}, {x_end, bottom + 0.3}, {x0, bottom + 0.3}}, {"ramp"});
  }
  w.tags["variant"] = ramp ? "ramp" : "lane_change";
  const std::string from_lane = ramp ? "ramp" : "main0", to_lane = "main" + std::to_string(target);

  // Who is where: the ego merges (65%) or drives on the target lane.
  const bool ego_merges = rng.Bernoulli(0.65);
  const double t_merge = rng.Uniform(-0.5, 4.5);  // when the merging vehicle reaches the lane change
  int id = 1;
  {
    const Style st = RandomStyle(rng, limit);
    const double v = st.v_desired * rng.Uniform(0.75, 1.0);
    const double s = PlaceFor(x_lc - x0, v, t_merge);
    if (ego_merges) {
      AddEgo(w, merge_path, s, v, st);
    } else {
      AddVehicle(w, "veh_" + std::to_string(id++), merge_path, s, v, st, rng, 0.0);
    }
  }
  // A platoon on the target lane passing the merge around the same time.
  const int n_platoon = rng.UniformInt(1, 4);
  const Style lead_style = RandomStyle(rng, limit);
  const double v_p = lead_style.v_desired * rng.Uniform(0.8, 1.0);
  double t_p = t_merge + rng.Uniform(-4.0, 2.0);
  double s_prev = kInf;
  const int ego_slot = ego_merges ? -1 : rng.UniformInt(0, n_platoon - 1);
  for (int k = 0; k < n_platoon; ++k) {
    const Style st = k == 0 ? lead_style : RandomStyle(rng, limit);
    double s = PlaceFor(x_lc - x0, v_p, t_p);
    if (s > s_prev - 12.0) s = s_prev - 12.0;
    if (k == ego_slot) {
      AddEgo(w, main[static_cast<size_t>(target)], s, v_p, st).priority = 1.0;
    } else {
      AddVehicle(w, "veh_" + std::to_string(id++), main[static_cast<size_t>(target)], s, v_p, st, rng, 1.0);
    }
    s_prev = s;
    t_p += rng.Uniform(0.8, 4.0);
  }
  if (!ramp && rng.Bernoulli(0.5)) {  // traffic behind the lane changer on its own lane
    const Style st = RandomStyle(rng, limit);
    const double v = st.v_desired * rng.Uniform(0.75, 0.95);
    AddVehicle(w, "veh_" + std::to_string(id++), main[0], PlaceFor(x_lc - x0, v, t_merge + rng.Uniform(2.0, 5.0)), v,
               st, rng);
  }
  // Make sure vehicles on the same start lane do not overlap at the start (the merger's lane, the target lane).
  for (size_t a = 0; a < w.participants.size(); ++a) {
    for (size_t b = a + 1; b < w.participants.size(); ++b) {
      Participant &p = w.participants[a], &q = w.participants[b];
      const Pose2 pa = p.path.PoseAt(p.s), pb = q.path.PoseAt(q.s);
      if (std::abs(pa.y - pb.y) > 1.0) continue;
      const double need = 0.5 * (p.length + q.length) + 6.0;
      if (std::abs(pa.x - pb.x) < need) q.s -= need - std::abs(pa.x - pb.x) + (pb.x < pa.x ? 0.0 : 2 * std::abs(pa.x - pb.x));
    }
  }
  w.route = ego_merges ? std::vector<std::string>{from_lane, to_lane} : std::vector<std::string>{to_lane};
  w.tags["ego_role"] = ego_merges ? "merging" : "target_lane";
  return w;
}

// ---- pedestrian crossing ----------------------------------------------------------------------------------------
World PedestrianCrossing(Rng& rng) {
  World w;
  const double lw = rng.Uniform(3.2, 3.7), limit = rng.Uniform(8.0, 14.0);
  const double x0 = -250, x1 = 350, len = x1 - x0;
  const Path east = Straight({x0, -0.5 * lw, 0.0}, len), west = Straight({x1, 0.5 * lw, kPi}, len);
  Lane le = MakeLane("lane_e", east, 0, len, lw, limit), lwl = MakeLane("lane_w", west, 0, len, lw, limit);
  le.left = LaneNeighbor{"lane_w", false};
  lwl.left = LaneNeighbor{"lane_e", false};
  w.map.lanes.push_back(std::move(le));
  w.map.lanes.push_back(std::move(lwl));
  AddArea(w, "road", AreaType::kRoadblock, {{x0, -lw}, {x1, -lw}, {x1, lw}, {x0, lw}}, {"lane_e", "lane_w"});
  const double xc = rng.Uniform(15.0, 60.0), cw = rng.Uniform(3.0, 5.0);
  AddArea(w, "crosswalk", AreaType::kCrosswalk,
          {{xc - 0.5 * cw, -lw}, {xc + 0.5 * cw, -lw}, {xc + 0.5 * cw, lw}, {xc - 0.5 * cw, lw}});

  const Style ego_style = RandomStyle(rng, limit);
  const double v_e = ego_style.v_desired * rng.Uniform(0.75, 1.0);
  const double t_e = rng.Uniform(0.5, 6.0);  // when the ego would reach the crosswalk
  double s_e = PlaceFor(xc - x0 - 5.0, v_e, t_e);
  s_e = std::clamp(s_e, -x0 - 60 - v_e * 2.5, -x0 + 10 - v_e * 2.5);
  AddEgo(w, east, s_e, v_e, ego_style);
  w.route = {"lane_e"};
  int id = 1;
  // Pedestrians in distinct 1.1 m slots across the crosswalk.
  const int n_ped = rng.UniformInt(1, 3);
  const int slots = std::max(1, static_cast<int>((cw - 1.0) / 1.1));
  std::vector<int> free_slots;
  for (int k = 0; k < slots; ++k) free_slots.push_back(k);
  const double t_p0 = t_e + rng.Uniform(-4.0, 3.0);
  for (int k = 0; k < n_ped && !free_slots.empty(); ++k) {
    const int pick = rng.UniformInt(0, static_cast<int>(free_slots.size()) - 1);
    const double x = xc - 0.5 * cw + 0.6 + 1.1 * free_slots[static_cast<size_t>(pick)];
    free_slots.erase(free_slots.begin() + pick);
    const bool from_right = rng.Bernoulli(0.5);
    const double y_start = from_right ? -lw - 8.0 : lw + 8.0;
    Participant p;
    p.id = "ped_" + std::to_string(id++);
    p.type = AgentType::kPedestrian;
    p.length = rng.Uniform(0.4, 0.6);
    p.width = rng.Uniform(0.5, 0.7);
    p.path = Straight({x, y_start, from_right ? 0.5 * kPi : -0.5 * kPi}, 2 * lw + 16.0);
    p.style = PedestrianStyle(rng);
    p.v = p.style.v_desired * rng.Uniform(0.8, 1.0);
    p.priority = 2.0;
    p.s = std::max(0.0, PlaceFor(8.0, p.v, t_p0 + rng.Uniform(0.0, 2.0)));
    w.participants.push_back(std::move(p));
  }
  if (rng.Bernoulli(0.6)) {  // oncoming traffic
    const Style st = RandomStyle(rng, limit);
    const double v = st.v_desired * rng.Uniform(0.75, 1.0);
    AddVehicle(w, "veh_" + std::to_string(id++), west, PlaceFor(x1 - xc - 5.0, v, t_e + rng.Uniform(-3.0, 3.0)), v,
               st, rng);
  }
  if (rng.Bernoulli(0.4)) {  // a follower behind the ego
    const Style st = RandomStyle(rng, limit);
    const double v = v_e * rng.Uniform(0.9, 1.05);
    Participant& p = AddVehicle(w, "veh_" + std::to_string(id++), east, 0, v, st, rng);
    p.s = s_e - 0.5 * (w.participants[0].length + p.length) - (v * rng.Uniform(1.0, 2.5) + 4.0);
  }
  return w;
}

}  // namespace

World BuildWorld(SyntheticFamily family, Rng& rng) {
  switch (family) {
    case SyntheticFamily::kCarFollowing: return CarFollowing(rng);
    case SyntheticFamily::kNarrowRoad: return NarrowRoad(rng);
    case SyntheticFamily::kUnprotectedLeft: return UnprotectedLeft(rng);
    case SyntheticFamily::kFourWay: return FourWay(rng);
    case SyntheticFamily::kMerge: return Merge(rng);
    case SyntheticFamily::kPedestrianCrossing: return PedestrianCrossing(rng);
  }
  throw Error("family: unknown synthetic family");
}

}  // namespace rewam::synthetic
