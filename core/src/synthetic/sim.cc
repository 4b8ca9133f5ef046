#include "synthetic/sim.h"

#include <algorithm>
#include <array>
#include <cmath>

#include "rewam/core/angles.h"

namespace rewam::synthetic {

// ---- Path
// -------------------------------------------------------------------------------------------------------
void Path::Start(const Pose2& pose) {
  samples_.clear();
  samples_.push_back({0.0, pose.x, pose.y, pose.heading, 0.0});
}

void Path::Push(double x, double y, double heading, double curvature) {
  const PathSample& last = samples_.back();
  const double ds = std::hypot(x - last.x, y - last.y);
  if (ds < 1e-9) return;
  // Keep the heading continuous (unwrapped) along the path.
  const double h = last.heading + WrapAngle(heading - last.heading);
  samples_.push_back({last.s + ds, x, y, h, curvature});
}

void Path::AppendLine(double length) {
  const PathSample& e = samples_.back();
  const double c = std::cos(e.heading), s = std::sin(e.heading);
  const int n = std::max(1, static_cast<int>(std::ceil(length / 2.0)));
  const double x0 = e.x, y0 = e.y, h = e.heading;
  for (int k = 1; k <= n; ++k) {
    const double d = length * k / n;
    Push(x0 + c * d, y0 + s * d, h, 0.0);
  }
}

void Path::AppendArc(double curvature, double length) {
  const int n = std::max(2, static_cast<int>(std::ceil(length / 0.5)));
  const PathSample e = samples_.back();
  for (int k = 1; k <= n; ++k) {
    const double d = length * k / n;
    const double h = e.heading + curvature * d;
    double x, y;
    if (std::abs(curvature) < 1e-9) {
      x = e.x + std::cos(e.heading) * d;
      y = e.y + std::sin(e.heading) * d;
    } else {
      x = e.x + (std::sin(h) - std::sin(e.heading)) / curvature;
      y = e.y - (std::cos(h) - std::cos(e.heading)) / curvature;
    }
    Push(x, y, h, curvature);
  }
}

void Path::AppendQuintic(const Pose2& end, double tangent_scale) {
  // Quintic Hermite basis with zero second derivatives at both ends:
  //   p(u) = H0 P0 + H1 T0 + H4 T1 + H5 P1, H0 = 1 - 10u^3 + 15u^4 - 6u^5, H1 = u - 6u^3 + 8u^4 - 3u^5,
  //   H4 = -4u^3 + 7u^4 - 3u^5, H5 = 10u^3 - 15u^4 + 6u^5; curvature = (x'y'' - y'x'') / |p'|^3.
  const PathSample e = samples_.back();
  const Vec2 p0(e.x, e.y), p1(end.x, end.y);
  const double m = (p1 - p0).norm() * tangent_scale;
  const Vec2 t0 = m * Vec2(std::cos(e.heading), std::sin(e.heading));
  const Vec2 t1 = m * Vec2(std::cos(end.heading), std::sin(end.heading));
  const int n = std::max(16, static_cast<int>(std::ceil((p1 - p0).norm() / 0.25)));
  for (int k = 1; k <= n; ++k) {
    const double u = static_cast<double>(k) / n, u2 = u * u, u3 = u2 * u, u4 = u3 * u, u5 = u4 * u;
    const Vec2 p = (1 - 10 * u3 + 15 * u4 - 6 * u5) * p0 + (u - 6 * u3 + 8 * u4 - 3 * u5) * t0 +
                   (-4 * u3 + 7 * u4 - 3 * u5) * t1 + (10 * u3 - 15 * u4 + 6 * u5) * p1;
    const Vec2 d1 = (-30 * u2 + 60 * u3 - 30 * u4) * p0 + (1 - 18 * u2 + 32 * u3 - 15 * u4) * t0 +
                    (-12 * u2 + 28 * u3 - 15 * u4) * t1 + (30 * u2 - 60 * u3 + 30 * u4) * p1;
    const Vec2 d2 = (-60 * u + 180 * u2 - 120 * u3) * p0 + (-36 * u + 96 * u2 - 60 * u3) * t0 +
                    (-24 * u + 84 * u2 - 60 * u3) * t1 + (60 * u - 180 * u2 + 120 * u3) * p1;
    const double speed = d1.norm();
    const double curvature =
        speed > 1e-9 ? (d1.x() * d2.y() - d1.y() * d2.x()) / (speed * speed * speed) : 0.0;
    Push(p.x(), p.y(), std::atan2(d1.y(), d1.x()), curvature);
  }
}

Pose2 Path::End() const {
  const PathSample& e = samples_.back();
  return {e.x, e.y, e.heading};
}

namespace {
// Index of the last sample with s <= query (clamped to [0, n - 2]).
size_t Segment(const std::vector<PathSample>& v, double s) {
  if (v.size() < 2) return 0;
  auto it = std::upper_bound(v.begin(), v.end(), s, [](double q, const PathSample& p) { return q < p.s; });
  size_t i = it == v.begin() ? 0 : static_cast<size_t>(it - v.begin()) - 1;
  return std::min(i, v.size() - 2);
}
}  // namespace

Pose2 Path::PoseAt(double s) const {
  if (samples_.size() == 1) return {samples_[0].x, samples_[0].y, samples_[0].heading};
  const size_t i = Segment(samples_, s);
  const PathSample &a = samples_[i], &b = samples_[i + 1];
  if (s <= a.s && i == 0) {  // before the start: straight extension
    const double d = s - a.s;
    return {a.x + std::cos(a.heading) * d, a.y + std::sin(a.heading) * d, a.heading};
  }
  if (s >= b.s) {  // past the end: straight extension
    const double d = s - b.s;
    return {b.x + std::cos(b.heading) * d, b.y + std::sin(b.heading) * d, b.heading};
  }
  const double f = (s - a.s) / (b.s - a.s);
  return {a.x + f * (b.x - a.x), a.y + f * (b.y - a.y), a.heading + f * (b.heading - a.heading)};
}

double Path::CurvatureAt(double s) const {
  if (samples_.size() < 2) return 0.0;
  const size_t i = Segment(samples_, s);
  const PathSample &a = samples_[i], &b = samples_[i + 1];
  if (s <= a.s || s >= b.s) return s <= a.s ? a.curvature : b.curvature;
  const double f = (s - a.s) / (b.s - a.s);
  return a.curvature + f * (b.curvature - a.curvature);
}

std::vector<Vec2> Path::Offset(double s0, double s1, double offset, double step) const {
  std::vector<Vec2> out;
  const int n = std::max(1, static_cast<int>(std::ceil((s1 - s0) / step)));
  for (int k = 0; k <= n; ++k) {
    const Pose2 p = PoseAt(s0 + (s1 - s0) * k / n);
    out.emplace_back(p.x - std::sin(p.heading) * offset, p.y + std::cos(p.heading) * offset);
  }
  return out;
}

double CurvatureSpeedCap(double curvature, double dcurvature_ds) {
  // Margins under pdms.md section 4: lateral accel 3.0 (< 4.89), yaw rate 0.7 (< 0.95), yaw accel from the
  // curvature change v^2 |dk/ds| 0.9 (< 1.93), lateral jerk v^3 |dk/ds| 3.0 (jerk magnitude < 8.37).
  double cap = 40.0;
  const double k = std::abs(curvature), dk = std::abs(dcurvature_ds);
  if (k > 1e-6) cap = std::min({cap, std::sqrt(3.0 / k), 0.7 / k});
  if (dk > 1e-7) cap = std::min({cap, std::sqrt(0.9 / dk), std::cbrt(3.0 / dk)});
  return cap;
}

// ---- Simulation
// -------------------------------------------------------------------------------------------------
namespace {

constexpr double kGrid = 1.0;          // pairwise geometry resolution, m
constexpr double kEnvStep = 0.5;       // curvature envelope resolution, m
constexpr double kEnvDecel = 1.0;      // deceleration the curvature envelope plans with, m/s^2
constexpr double kZoneMargin = 0.4;    // boxes are inflated by this on every side for conflict zones, m
constexpr double kHysteresis = 0.7;    // s, a decision flips only when the other order is better by this
constexpr double kStopDecel = 2.8;     // m/s^2, a yielder must be able to stop with at most this
constexpr double kLowSpeedGain = 1.2;  // 1/s, braking limited to kLowSpeedGain * v (smooth stops)

struct Window {
  double s0 = 0.0;           // arc length of sample 0
  std::vector<Pose2> poses;  // every kGrid metres
  std::vector<Vec2> axes;    // (cos, sin) of each pose's heading, computed once for the pairwise box tests
  void Push(const Pose2& p) {
    poses.push_back(p);
    axes.emplace_back(std::cos(p.heading), std::sin(p.heading));
  }
};

struct Envelope {
  std::vector<double> v;  // speed cap every kEnvStep metres from s = 0
  [[nodiscard]] double At(double s) const {
    if (v.empty()) return kInf;
    const double f = std::clamp(s / kEnvStep, 0.0, static_cast<double>(v.size() - 1));
    const size_t i = static_cast<size_t>(f);
    if (i + 1 >= v.size()) return v.back();
    const double w = f - static_cast<double>(i);
    return v[i] * (1 - w) + v[i + 1] * w;
  }
};

Envelope MakeEnvelope(const Path& path) {
  Envelope env;
  const int n = static_cast<int>(std::ceil(path.Length() / kEnvStep)) + 1;
  env.v.resize(static_cast<size_t>(n));
  // Curvature every quarter metre from -2.25 m (all the arc lengths used below are exact multiples of 0.25,
  // so this table gives the same numbers as calling CurvatureAt at each of them, at a 13th of the cost).
  constexpr double kQuarter = 0.25;
  const int lo = -9, hi = 2 * (n - 1) + 9;
  std::vector<double> c(static_cast<size_t>(hi - lo + 1));
  for (int m = lo; m <= hi; ++m) c[static_cast<size_t>(m - lo)] = path.CurvatureAt(m * kQuarter);
  auto at = [&](int m) { return c[static_cast<size_t>(m - lo)]; };
  for (int k = 0; k < n; ++k) {
    // The worst curvature and curvature change within +-2 m (where the participant is within a step or two).
    double kmax = 0.0, dkmax = 0.0;
    for (int j = -8; j <= 8; j += 2) {
      const int m = 2 * k + j;  // s + o in quarter metres, s = k * kEnvStep, o in -2 .. 2 by 0.5
      kmax = std::max(kmax, std::abs(at(m)));
      dkmax = std::max(dkmax, std::abs(at(m + 1) - at(m - 1)) / 0.5);
    }
    env.v[static_cast<size_t>(k)] = CurvatureSpeedCap(kmax, dkmax);
  }
  for (int k = n - 2; k >= 0; --k) {
    auto& cur = env.v[static_cast<size_t>(k)];
    cur = std::min(cur, std::sqrt(env.v[static_cast<size_t>(k + 1)] * env.v[static_cast<size_t>(k + 1)] +
                                  2 * kEnvDecel * kEnvStep));
  }
  return env;
}

// Separating-axis test of two rectangles (hand-written: this runs ~10^5 times per scene, where building
// Boost.Geometry polygons would dominate; the final sanity check uses rewam::Polygon exactly).
// The boxes' headings come as their (cos, sin), ua and ub.
bool BoxesOverlap(const Pose2& a, const Vec2& ua, double ha_l, double ha_w, const Pose2& b, const Vec2& ub, double hb_l,
                  double hb_w) {
  const double ca = ua.x(), sa = ua.y(), cb = ub.x(), sb = ub.y();
  const std::array<Vec2, 4> axes = {Vec2(ca, sa), Vec2(-sa, ca), Vec2(cb, sb), Vec2(-sb, cb)};
  const Vec2 d(b.x - a.x, b.y - a.y);
  for (int k = 0; k < 4; ++k) {
    const Vec2& ax = axes[static_cast<size_t>(k)];
    const double ra = ha_l * std::abs(ax.dot(axes[0])) + ha_w * std::abs(ax.dot(axes[1]));
    const double rb = hb_l * std::abs(ax.dot(axes[2])) + hb_w * std::abs(ax.dot(axes[3]));
    if (std::abs(d.dot(ax)) > ra + rb) return false;
  }
  return true;
}

struct Zone {
  int i = 0, j = 0;
  bool merge = false;
  double ai = 0, bi = 0, aj = 0, bj = 0;  // entry and exit arc lengths (box centre) on both paths
  int first = -1;                         // participant index that goes first, -1 undecided
};

// Time to cover distance d from speed v, accelerating with a up to vmax (vmax >= v) or cruising at v.
double ArrivalTime(double d, double v, double vmax, double a) {
  if (d <= 0) return 0.0;
  vmax = std::max(vmax, 0.5);
  if (v >= vmax) return d / std::max(v, 0.1);
  const double d1 = (vmax * vmax - v * v) / (2 * a);
  if (d <= d1) return (-v + std::sqrt(v * v + 2 * a * d)) / a;
  return (vmax - v) / a + (d - d1) / vmax;
}

class Simulator {
 public:
  explicit Simulator(std::vector<Participant>& p, double horizon) : p_(p) {
    const size_t n = p_.size();
    env_.resize(n);
    windows_.resize(n);
    for (size_t i = 0; i < n; ++i) {
      if (!p_[i].is_static) env_[i] = MakeEnvelope(p_[i].path);
      Window& w = windows_[i];
      if (p_[i].is_static) {
        w.s0 = p_[i].s;
        w.Push(p_[i].path.PoseAt(p_[i].s));
        continue;
      }
      const double reach = (std::max(p_[i].v, p_[i].style.v_desired) + 2.0) * horizon + 10.0;
      w.s0 = p_[i].s - 5.0;
      const double s1 = std::min(p_[i].path.Length() + 5.0, p_[i].s + reach);
      for (double s = w.s0; s <= s1; s += kGrid) w.Push(p_[i].path.PoseAt(s));
    }
    leader_map_.assign(n * n, {});
    for (size_t i = 0; i < n; ++i)
      for (size_t j = i + 1; j < n; ++j) Pair(static_cast<int>(i), static_cast<int>(j));
  }

  void Run(double t0, double t_log, double t1, SimulationResult& result) {
    const int steps = static_cast<int>(std::lround((t1 - t0) / kDt));
    std::vector<double> acc(p_.size(), 0.0);
    for (int k = 0; k <= steps; ++k) {
      const double t = t0 + k * kDt;
      Decide();
      for (size_t i = 0; i < p_.size(); ++i) acc[i] = p_[i].is_static ? 0.0 : Control(i, t);
      if (t >= t_log - 1e-9) {
        result.times.push_back(t);
        for (size_t i = 0; i < p_.size(); ++i) {
          const Pose2 pose = p_[i].path.PoseAt(p_[i].s);
          p_[i].log.push_back({t, pose.x, pose.y, pose.heading, p_[i].v, acc[i]});
        }
      }
      if (k == steps) break;
      for (size_t i = 0; i < p_.size(); ++i) {
        Participant& q = p_[i];
        if (q.is_static) continue;
        const double v1 = std::max(0.0, q.v + acc[i] * kDt);
        q.s += 0.5 * (q.v + v1) * kDt;
        q.v = v1;
        q.a = acc[i];
      }
    }
    result.num_zones = static_cast<int>(zones_.size());
    for (const Zone& z : zones_) {
      const int ego = p_[static_cast<size_t>(z.i)].is_ego   ? z.i
                      : p_[static_cast<size_t>(z.j)].is_ego ? z.j
                                                            : -1;
      if (ego < 0 || z.first < 0) continue;
      result.ego_conflicts.push_back(
          p_[static_cast<size_t>(z.first)].is_ego ? "ego" : p_[static_cast<size_t>(z.first)].id);
    }
  }

 private:
  // Precomputes leader maps and the conflict zone of participants i < j.
  void Pair(int i, int j) {
    const Participant &pi = p_[static_cast<size_t>(i)], &pj = p_[static_cast<size_t>(j)];
    if (pi.is_static && pj.is_static) return;
    // Pedestrians on a crosswalk walk in separate slots and do not negotiate with each other.
    if (pi.type == AgentType::kPedestrian && pj.type == AgentType::kPedestrian) return;
    const Window &wi = windows_[static_cast<size_t>(i)], &wj = windows_[static_cast<size_t>(j)];
    const double hil = 0.5 * pi.length + kZoneMargin, hiw = 0.5 * pi.width + kZoneMargin;
    const double hjl = 0.5 * pj.length + kZoneMargin, hjw = 0.5 * pj.width + kZoneMargin;
    const double reach = std::hypot(hil, hiw) + std::hypot(hjl, hjw);
    // Bounding boxes of the two windows first.
    Eigen::AlignedBox2d bi, bj;
    for (const Pose2& q : wi.poses) bi.extend(q.Position());
    for (const Pose2& q : wj.poses) bj.extend(q.Position());
    bi.min().array() -= reach;
    bi.max().array() += reach;
    if (!bi.intersects(bj)) return;

    const size_t ni = wi.poses.size(), nj = wj.poses.size();
    std::vector<double> best_ij(nj, kInf), best_ji(ni, kInf);  // nearest aligned overlap distance
    std::vector<double> map_ij(nj, kNaN), map_ji(ni, kNaN);    // j's sample -> s on i, and back
    int kmin = -1, kmax = -1, lmin = -1, lmax = -1;
    bool first_aligned = false;
    for (size_t k = 0; k < ni; ++k) {
      const Pose2& a = wi.poses[k];
      if (!bj.contains(a.Position()) && (bj.exteriorDistance(a.Position()) > reach)) continue;
      for (size_t l = 0; l < nj; ++l) {
        const Pose2& b = wj.poses[l];
        const double dx = b.x - a.x, dy = b.y - a.y, d2 = dx * dx + dy * dy;
        if (d2 > reach * reach) continue;
        if (!BoxesOverlap(a, wi.axes[k], hil, hiw, b, wj.axes[l], hjl, hjw)) continue;
        const bool aligned = std::cos(b.heading - a.heading) > 0.7;
        if (kmin < 0 || static_cast<int>(k) < kmin) {
          if (kmin < 0 || static_cast<int>(k) < kmin) first_aligned = aligned;
          kmin = static_cast<int>(k);
        }
        kmax = std::max(kmax, static_cast<int>(k));
        lmin = lmin < 0 ? static_cast<int>(l) : std::min(lmin, static_cast<int>(l));
        lmax = std::max(lmax, static_cast<int>(l));
        if (aligned) {
          if (d2 < best_ij[l]) best_ij[l] = d2, map_ij[l] = wi.s0 + static_cast<double>(k) * kGrid;
          if (d2 < best_ji[k]) best_ji[k] = d2, map_ji[k] = wj.s0 + static_cast<double>(l) * kGrid;
        }
      }
    }
    if (kmin < 0) return;
    const size_t n = p_.size();
    leader_map_[static_cast<size_t>(i) * n + static_cast<size_t>(j)] = std::move(map_ij);
    leader_map_[static_cast<size_t>(j) * n + static_cast<size_t>(i)] = std::move(map_ji);
    if (pi.is_static || pj.is_static) return;               // static obstacles are leaders, never zones
    if (first_aligned && (kmin == 0 || lmin == 0)) return;  // same lane from the start: car following
    Zone z;
    z.i = i;
    z.j = j;
    z.merge = first_aligned;
    z.ai = wi.s0 + kmin * kGrid - kGrid;
    z.bi = wi.s0 + kmax * kGrid + kGrid;
    z.aj = wj.s0 + lmin * kGrid - kGrid;
    z.bj = wj.s0 + lmax * kGrid + kGrid;
    zones_.push_back(z);
  }

  [[nodiscard]] double ZoneSpeed(size_t i, double s) const {
    return std::min(p_[i].style.v_desired, env_[i].At(s));
  }
  [[nodiscard]] double Arrive(size_t i, double s_target) const {
    const Participant& q = p_[i];
    return ArrivalTime(s_target - q.s, q.v, ZoneSpeed(i, s_target), q.style.a_max);
  }
  [[nodiscard]] bool CanStop(size_t i, double stop_s) const {
    const Participant& q = p_[i];
    const double room = stop_s - q.s - 0.5;
    if (room <= 0) return false;
    return q.v * q.v / (2 * room) <= kStopDecel;
  }

  void Decide() {
    // Time each participant is held by zones it currently yields in (from the last decisions).
    std::vector<double> held(p_.size(), 0.0);
    for (const Zone& z : zones_) {
      if (z.first < 0 || z.merge) continue;
      const size_t y = static_cast<size_t>(z.first == z.i ? z.j : z.i), f = static_cast<size_t>(z.first);
      const double bf = z.first == z.i ? z.bi : z.bj;
      held[y] = std::max(held[y], Arrive(f, bf));
    }
    for (Zone& z : zones_) {
      const size_t i = static_cast<size_t>(z.i), j = static_cast<size_t>(z.j);
      const Participant &pi = p_[i], &pj = p_[j];
      const bool in_i = pi.s > z.ai, in_j = pj.s > z.aj;
      if (z.first >= 0 && (in_i || in_j)) continue;  // committed
      if (in_i || in_j) {
        z.first = in_i && in_j ? ((pi.s - z.ai) >= (pj.s - z.aj) ? z.i : z.j) : (in_i ? z.i : z.j);
        continue;
      }
      const double range_i = std::max(40.0, 6.0 * pi.v), range_j = std::max(40.0, 6.0 * pj.v);
      if (z.ai - pi.s > range_i || z.aj - pj.s > range_j) continue;  // too far to negotiate yet
      const double ti = std::max(Arrive(i, z.ai), held[i]), tj = std::max(Arrive(j, z.aj), held[j]);
      const double bonus = 1.5 * (pi.priority - pj.priority);
      double go_i, go_j;
      if (z.merge) {
        go_i = (tj - ti) - pi.style.merge_gap + 0.5 * bonus;
        go_j = (ti - tj) - pj.style.merge_gap - 0.5 * bonus;
      } else {
        go_i = tj - std::max(Arrive(i, z.bi), held[i]) - pi.style.critical_gap + 0.5 * bonus;
        go_j = ti - std::max(Arrive(j, z.bj), held[j]) - pj.style.critical_gap - 0.5 * bonus;
      }
      const bool i_can_yield = z.merge || CanStop(i, z.ai), j_can_yield = z.merge || CanStop(j, z.aj);
      int want = go_i >= go_j ? z.i : z.j;
      if (want == z.i && !j_can_yield && i_can_yield) want = z.j;
      if (want == z.j && !i_can_yield && j_can_yield) want = z.i;
      if (z.first < 0) {
        z.first = want;
      } else if (want != z.first) {
        const bool better = std::abs(go_i - go_j) > kHysteresis;
        const bool new_yielder_can = want == z.i ? j_can_yield : i_can_yield;
        if (better && new_yielder_can) z.first = want;
      }
    }
  }

  double Control(size_t i, double t) {
    const Participant& q = p_[i];
    const Style& st = q.style;
    double v0 = st.v_desired, b = st.b_comfort;
    if (t >= q.brake_time) {
      v0 = std::min(v0, q.brake_speed);
      b = q.brake_decel;
    }
    // The curvature envelope 1.5 s ahead: the free term below tracks v0 with a lag, so it must see curves
    // early.
    v0 = std::min({v0, env_[i].At(q.s), env_[i].At(q.s + 1.5 * q.v + 2.0)});
    const double v = q.v;
    // IDM+ (Schakel, Knoop, van Arem 2010): a = a_max min(1 - (v/v0)^4, 1 - (s*/gap)^2); above v0 a gentle
    // deceleration towards it.
    double a =
        v <= v0 ? st.a_max * (1 - std::pow(v / std::max(v0, 1e-3), 4)) : -b * std::min(1.0, (v - v0) / 1.0);
    auto interact = [&](double gap, double dv) {
      if (gap <= 0.05) {
        a = std::min(a, -kInf);
        return;
      }
      const double s_star = st.s0 + std::max(0.0, v * st.headway + v * dv / (2 * std::sqrt(st.a_max * b)));
      a = std::min(a, st.a_max * (1 - (s_star / gap) * (s_star / gap)));
    };
    const size_t n = p_.size();
    for (size_t j = 0; j < n; ++j) {
      if (j == i) continue;
      const auto& map = leader_map_[i * n + j];
      if (map.empty()) continue;
      const Window& wj = windows_[j];
      const double fl = (p_[j].s - wj.s0) / kGrid;
      const long l = std::lround(fl);
      if (l < 0 || l >= static_cast<long>(map.size()) || std::isnan(map[static_cast<size_t>(l)])) continue;
      const double sj = map[static_cast<size_t>(l)] + (fl - static_cast<double>(l)) * kGrid;
      if (sj <= q.s) continue;
      interact(sj - q.s - 0.5 * (q.length + p_[j].length), v - p_[j].v);
    }
    for (const Zone& z : zones_) {
      if (z.first < 0) continue;
      const bool mine_i = z.i == static_cast<int>(i), mine_j = z.j == static_cast<int>(i);
      if (!(mine_i || mine_j) || z.first == static_cast<int>(i)) continue;
      const size_t o = static_cast<size_t>(z.first);
      const double a_me = mine_i ? z.ai : z.aj, a_o = mine_i ? z.aj : z.ai, b_o = mine_i ? z.bj : z.bi;
      if (z.merge) {
        if (q.s > a_me + 20.0) continue;
        const double virtual_s = a_me + (p_[o].s - a_o);
        interact(virtual_s - q.s - 0.5 * (q.length + p_[o].length), v - p_[o].v);
      } else {
        if (q.s > a_me || p_[o].s > b_o) continue;
        interact(a_me - q.s, v);
      }
    }
    const bool vehicle = q.type != AgentType::kPedestrian;
    const double b_hard = vehicle ? 3.4 : 2.0, jerk = vehicle ? 3.6 : 5.0;
    a = std::clamp(a, -b_hard, st.a_max);
    a = std::clamp(a, q.a - jerk * kDt, q.a + jerk * kDt);
    if (a < 0) a = std::max(a, -kLowSpeedGain * v);  // smooth, jerk-limited stop (v never jumps to 0)
    if (v < 1e-3 && a < 0) a = 0.0;
    return a;
  }

  std::vector<Participant>& p_;
  std::vector<Envelope> env_;
  std::vector<Window> windows_;
  std::vector<std::vector<double>> leader_map_;  // [i * n + j]: j's window sample -> arc length on i's path
  std::vector<Zone> zones_;
};

}  // namespace

SimulationResult Simulate(std::vector<Participant>& participants, double t0, double t_log, double t1) {
  SimulationResult result;
  Simulator sim(participants, t1 - t0 + 1.0);
  sim.Run(t0, t_log, t1, result);
  return result;
}

}  // namespace rewam::synthetic
