#include "formulation.h"

#include <Eigen/QR>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <sstream>
#include <type_traits>
#include <unsupported/Eigen/AutoDiff>

#include "rewam/core/angles.h"
#include "rewam/core/error.h"
#include "rewam/core/eval/savgol.h"
#include "rewam/core/vehicle.h"

namespace rewam::refine::internal {
namespace {

using solvers::kInfinity;
using solvers::VariableBlock;

inline double ValueOf(double x) { return x; }
template <typename D>
double ValueOf(const Eigen::AutoDiffScalar<D>& x) {
  return ValueOf(x.value());
}

template <typename T>
void Rk4(const T* s, const T* u, double L, double dt, T* next) {
  KinematicBicycleRk4(s, u, L, dt, next);
}

// Yaw acceleration and lateral jerk of state s under control u (continuous time).
template <typename T>
void YawAccelLatJerk(const T* s, const T* u, double L, T* yaw_accel, T* lat_jerk) {
  using std::cos;
  using std::tan;
  const T c = cos(s[4]);
  const T tn = tan(s[4]);
  *yaw_accel = (u[0] * tn + s[3] * u[1] / (c * c)) / L;
  *lat_jerk = (2.0 * s[3] * u[0] * tn + s[3] * s[3] * u[1] / (c * c)) / L;
}

struct DynamicsFirst {  // inputs (u_0, s_1)
  std::array<double, 5> s0;
  double L, dt;
  template <typename T>
  bool operator()(const T* x, T* c) const {
    const T s[5] = {T(s0[0]), T(s0[1]), T(s0[2]), T(s0[3]), T(s0[4])};
    T next[5];
    Rk4(s, x, L, dt, next);
    for (int i = 0; i < 5; ++i) c[i] = x[2 + i] - next[i];
    return true;
  }
};
struct Dynamics {  // inputs (s_k, u_k, s_{k+1})
  double L, dt;
  template <typename T>
  bool operator()(const T* x, T* c) const {
    T next[5];
    Rk4(x, x + 5, L, dt, next);
    for (int i = 0; i < 5; ++i) c[i] = x[7 + i] - next[i];
    return true;
  }
};
// Rows: lon jerk (a_k - a_{k-1}) / dt, yaw accel, jerk^2 = j_lon^2 + j_lat^2 at (s_k, u_k).
struct RateLimitsFirst {  // inputs (u_0); s_0 and a_{-1} constant
  std::array<double, 5> s0;
  double a_prev, L, dt;
  template <typename T>
  bool operator()(const T* u, T* c) const {
    const T s[5] = {T(s0[0]), T(s0[1]), T(s0[2]), T(s0[3]), T(s0[4])};
    T ya, jl;
    YawAccelLatJerk(s, u, L, &ya, &jl);
    const T jlon = (u[0] - a_prev) / dt;
    c[0] = jlon;
    c[1] = ya;
    c[2] = jlon * jlon + jl * jl;
    return true;
  }
};
struct RateLimits {  // inputs (s_k, u_{k-1}, u_k)
  double L, dt;
  template <typename T>
  bool operator()(const T* x, T* c) const {
    T ya, jl;
    YawAccelLatJerk(x, x + 7, L, &ya, &jl);
    const T jlon = (x[7] - x[5]) / dt;
    c[0] = jlon;
    c[1] = ya;
    c[2] = jlon * jlon + jl * jl;
    return true;
  }
};
struct StateLimits {  // inputs (v, delta): lateral accel, yaw rate
  double L;
  template <typename T>
  bool operator()(const T* x, T* c) const {
    using std::tan;
    const T k = tan(x[1]) / L;
    c[0] = x[0] * x[0] * k;
    c[1] = x[0] * k;
    return true;
  }
};

// The smooth field as a T expression: its second-order Taylor polynomial at the point's value, which has the
// field's exact value, gradient and Hessian there (so first- and second-order duals get exact derivatives).
// Whether T carries second derivatives (a dual number nested in itself); double and first-order duals do not.
template <typename T>
struct IsSecondOrder : std::false_type {};
template <typename D>
struct IsSecondOrder<Eigen::AutoDiffScalar<D>>
    : std::bool_constant<!std::is_same_v<typename D::Scalar, double>> {};

template <typename T>
T FieldDepth(const DrivableField& field, const T& px, const T& py) {
  const Vec2 p0(ValueOf(px), ValueOf(py));
  Vec2 g;
  const T dx = px - p0.x(), dy = py - p0.y();
  if constexpr (IsSecondOrder<T>::value) {
    Eigen::Matrix2d h;
    const double v = field.Depth(p0, &g, &h);
    return v + g.x() * dx + g.y() * dy +
           0.5 * (h(0, 0) * dx * dx + 2.0 * h(0, 1) * dx * dy + h(1, 1) * dy * dy);
  } else {
    // dx and dy have value 0, so the quadratic terms add nothing to the value or the first derivatives.
    const double v = field.Depth(p0, &g);
    return v + g.x() * dx + g.y() * dy;
  }
}

struct Corners {  // inputs (x, y, h): depth of FL, RL, RR, FR
  const DrivableField* field;
  double front, rear, half_width;
  template <typename T>
  bool operator()(const T* s, T* c) const {
    using std::cos;
    using std::sin;
    const T ch = cos(s[2]), sh = sin(s[2]);
    const double lon[4] = {front, -rear, -rear, front};
    const double lat[4] = {half_width, half_width, -half_width, -half_width};
    for (int i = 0; i < 4; ++i) {
      const T px = s[0] + lon[i] * ch - lat[i] * sh;
      const T py = s[1] + lon[i] * sh + lat[i] * ch;
      c[i] = FieldDepth(*field, px, py);
    }
    return true;
  }
};

// Squared distance between the ego disc `offset` along the heading from the rear axle at s = (x, y, h) and c.
template <typename T>
T DiscDistance2(const T* s, double offset, const Vec2& c) {
  using std::cos;
  using std::sin;
  const T dx = s[0] + offset * cos(s[2]) - c.x(), dy = s[1] + offset * sin(s[2]) - c.y();
  return dx * dx + dy * dy;
}

// One ego disc against M obstacle discs at one step: squared distances. Inputs (x, y, h) of the ego rear axle.
template <int M>
struct ClearanceRow {
  double ego_offset = 0.0;
  std::array<Vec2, M> centres;
  template <typename T>
  bool operator()(const T* s, T* c) const {
    using std::cos;
    using std::sin;
    const T ex = s[0] + ego_offset * cos(s[2]), ey = s[1] + ego_offset * sin(s[2]);
    for (int m = 0; m < M; ++m) {
      const T dx = ex - centres[static_cast<size_t>(m)].x(), dy = ey - centres[static_cast<size_t>(m)].y();
      c[m] = dx * dx + dy * dy;
    }
    return true;
  }
};

double MinDiscDistance(const double* pose, const std::vector<double>& ego_offsets, const std::vector<Vec2>& centres) {
  double d2 = kInfinity;
  for (double e : ego_offsets) {
    for (const Vec2& c : centres) d2 = std::min(d2, DiscDistance2(pose, e, c));
  }
  return std::sqrt(d2);
}

// Per ego disc, the obstacle discs closer than r to it at `pose`: the pairs that enter the problem
// (RefineOptions::clearance_screen).
std::vector<std::vector<int>> NearDiscs(const double* pose, const std::vector<double>& ego_offsets,
                                        const std::vector<Vec2>& centres, double r) {
  std::vector<std::vector<int>> near(ego_offsets.size());
  for (size_t i = 0; i < ego_offsets.size(); ++i) {
    for (size_t j = 0; j < centres.size(); ++j) {
      if (DiscDistance2(pose, ego_offsets[i], centres[j]) < r * r) near[i].push_back(static_cast<int>(j));
    }
  }
  return near;
}

// Adds ClearanceRow<centres.size()> (1..kMaxDiscs).
template <int M>
void AddClearanceRow(solvers::Problem& p, const std::string& name, double ego_offset,
                     const std::vector<Vec2>& centres, const VariableBlock& pose, double need2) {
  if constexpr (M < kMaxDiscs) {
    if (static_cast<int>(centres.size()) > M) {
      AddClearanceRow<M + 1>(p, name, ego_offset, centres, pose, need2);
      return;
    }
  }
  ClearanceRow<M> f;
  f.ego_offset = ego_offset;
  for (int m = 0; m < M; ++m) f.centres[static_cast<size_t>(m)] = centres[static_cast<size_t>(m)];
  p.AddConstraint<3, M>(name, f, {pose}, need2, kInfinity);
}

// The clearance rows of the ego against one obstacle, shared by both formulations: per step k (in order) and
// ego disc, the obstacle's disc centres that pass the obstacle radius and the pair screen, all with the bound
// need^2. None when the obstacle has no trajectory or already overlaps at t = 0.
struct ClearanceRows {
  struct Row {
    int k;
    size_t ego_disc;
    std::vector<Vec2> centres;
    std::vector<int> discs;  // the obstacle discs of `centres` (indices into its cover)
  };
  double need2 = 0.0;
  std::vector<Row> rows;
  int screened = 0;  // pairs left out by the screen
};
ClearanceRows ClearanceOf(const Obstacle& ob, const Discs& ego, const std::vector<double>& ego_offsets,
                          const std::array<double, 5>& s0, const std::vector<Pose2>& dense_ref,
                          const RefineOptions& o) {
  ClearanceRows out;
  if (ob.center.Empty()) return out;
  const Discs od = DiscCover(ob.length, ob.width, ob.type == AgentType::kPedestrian);
  const double need = ego.radius + od.radius + o.clearance_margin;
  out.need2 = need * need;
  const auto centres_at = [&](double t) {
    const Pose2 c = ob.center.PoseAt(t);
    std::vector<Vec2> cs;
    for (double e : od.offsets) cs.push_back(c.PointToGlobal(Vec2(e, 0.0)));
    return cs;
  };
  if (ob.center.StartTime() <= 1e-9 && MinDiscDistance(s0.data(), ego_offsets, centres_at(0.0)) < need) return out;
  for (int k = 1; k <= o.steps; ++k) {
    const double t = k * o.step;
    if (t < ob.center.StartTime() - 1e-9 || t > ob.center.EndTime() + 1e-9) continue;
    const std::vector<Vec2> cs = centres_at(t);
    const Pose2& r = dense_ref[static_cast<size_t>(k)];
    const double sk[3] = {r.x, r.y, r.heading};
    if (MinDiscDistance(sk, ego_offsets, cs) > o.obstacle_radius) continue;
    const std::vector<std::vector<int>> near = NearDiscs(sk, ego_offsets, cs, need + o.clearance_screen);
    for (size_t i = 0; i < ego_offsets.size(); ++i) {
      out.screened += static_cast<int>(cs.size() - near[i].size());
      if (near[i].empty()) continue;
      ClearanceRows::Row row{k, i, {}, near[i]};
      for (int j : near[i]) row.centres.push_back(cs[static_cast<size_t>(j)]);
      out.rows.push_back(std::move(row));
    }
  }
  return out;
}

// The ego's disc cover and its disc centres along the heading from the rear axle.
Discs EgoDiscs(const VehicleParameters& vehicle, std::vector<double>* offsets) {
  const Discs ego = DiscCover(vehicle.length, vehicle.width, false);
  offsets->clear();
  for (double e : ego.offsets) offsets->push_back(vehicle.RearAxleToCenter() + e);
  return ego;
}

// Along-track lead of a position over the input's pose, one-sided: w max(0, (p - p_in) . dir_in).
template <typename T>
T LeadRow(const T& x, const T& y, const Pose2& ref, double w) {
  const T along = (x - ref.x) * std::cos(ref.heading) + (y - ref.y) * std::sin(ref.heading);
  return ValueOf(along) > 0.0 ? T(w * along) : T(0.0 * along);
}
struct TrackPoint {  // inputs (x, y, h)
  Pose2 ref;
  double wp, wh, wl;
  template <typename T>
  bool operator()(const T* s, T* r) const {
    r[0] = wp * (s[0] - ref.x);
    r[1] = wp * (s[1] - ref.y);
    r[2] = wh * (s[2] - ref.heading);
    r[3] = LeadRow(s[0], s[1], ref, wl);
    return true;
  }
};
struct TrackBetween {  // inputs (x, y, h)_k, (x, y, h)_{k+1}: linear in time between the two
  Pose2 ref;
  double frac, wp, wh, wl;
  template <typename T>
  bool operator()(const T* s, T* r) const {
    const T x = (1.0 - frac) * s[0] + frac * s[3];
    const T y = (1.0 - frac) * s[1] + frac * s[4];
    r[0] = wp * (x - ref.x);
    r[1] = wp * (y - ref.y);
    r[2] = wh * ((1.0 - frac) * s[2] + frac * s[5] - ref.heading);
    r[3] = LeadRow(x, y, ref, wl);
    return true;
  }
};
struct Progress {  // inputs (x, y) of s_K
  Pose2 ref;
  double w;
  template <typename T>
  bool operator()(const T* s, T* r) const {
    const T along = (s[0] - ref.x) * std::cos(ref.heading) + (s[1] - ref.y) * std::sin(ref.heading);
    if (ValueOf(along) < 0.0) {
      r[0] = w * along;
    } else {
      r[0] = 0.0 * along;
    }
    return true;
  }
};
struct Effort {  // inputs u_k
  double wa, ws;
  template <typename T>
  bool operator()(const T* u, T* r) const {
    r[0] = wa * u[0];
    r[1] = ws * u[1];
    return true;
  }
};
struct JerkCost {  // inputs a_{k-1}, a_k
  double w, dt;
  template <typename T>
  bool operator()(const T* a, T* r) const {
    r[0] = w * (a[1] - a[0]) / dt;
    return true;
  }
};
struct JerkCostFirst {  // inputs a_0
  double w, a_prev, dt;
  template <typename T>
  bool operator()(const T* a, T* r) const {
    r[0] = w * (a[0] - a_prev) / dt;
    return true;
  }
};
struct YawAccelCost {  // inputs (s_k, u_k)
  double w, L;
  template <typename T>
  bool operator()(const T* x, T* r) const {
    T ya, jl;
    YawAccelLatJerk(x, x + 5, L, &ya, &jl);
    r[0] = w * ya;
    return true;
  }
};

double Clamp(double x, double lo, double hi) { return std::min(std::max(x, lo), hi); }

// ---- single shooting (Ceres): the states are rolled out from the controls inside every term
// -------------------
struct ShootingSetup {
  std::array<double, 5> s0;
  double L;
  double a_prev;
  int ratio = 1;  // steps per control knot (1: the controls themselves are the variables)
  int num_theta = 2 * kSteps;
  std::uint64_t id = 0;  // unique per formulation (copies of its terms share it): the roll-out cache key
  int steps = kSteps;    // K, the options' grid
  double dt = kDt;
};

std::uint64_t NextShootingId() {
  static std::atomic<std::uint64_t> next{1};
  return next++;
}

// The 2K controls from the knot variables: linear interpolation in time between knots `ratio` steps apart
// (u_k = (1 - f) theta_j + f theta_{j+1}, j = k / ratio, f = (k % ratio) / ratio); a copy when ratio is 1.
template <typename T>
std::vector<T> KnotControls(const ShootingSetup& z, const T* theta) {
  std::vector<T> u(static_cast<size_t>(2 * z.steps));
  for (int k = 0; k < z.steps; ++k) {
    const int j = k / z.ratio;
    const double f = static_cast<double>(k % z.ratio) / z.ratio;
    for (int i = 0; i < 2; ++i) {
      u[static_cast<size_t>(2 * k + i)] =
          f == 0.0 ? theta[2 * j + i] : T((1.0 - f) * theta[2 * j + i] + f * theta[2 * j + 2 + i]);
    }
  }
  return u;
}

// The constant v as a T: with zero derivatives of the size of `like`'s for dual numbers of run-time size (whose
// T(v) has none, and Eigen's AutoDiffScalar does not always resize such a constant when it meets an expression of
// sized ones), T(v) otherwise.
template <typename T>
struct IsRunTimeSized : std::false_type {};
template <typename D>
struct IsRunTimeSized<Eigen::AutoDiffScalar<D>> : std::bool_constant<D::RowsAtCompileTime == Eigen::Dynamic> {};
template <typename T>
T ConstantLike(double v, const T& like) {
  if constexpr (IsRunTimeSized<T>::value) {
    using Der = typename T::DerType;
    return T(v, Der::Zero(like.derivatives().size()));
  } else {
    (void)like;
    return T(v);
  }
}

template <typename T>
std::vector<T> ShootingRollOut(const ShootingSetup& z, const T* u) {
  std::vector<T> s(static_cast<size_t>(5 * (z.steps + 1)));
  for (int i = 0; i < 5; ++i) s[static_cast<size_t>(i)] = ConstantLike(z.s0[static_cast<size_t>(i)], u[0]);
  for (int k = 0; k < z.steps; ++k) Rk4(s.data() + 5 * k, u + 2 * k, z.L, z.dt, s.data() + 5 * (k + 1));
  return s;
}

// The controls and states of one evaluation point. Every shooting term of a formulation rolls out the same
// variables, and backends evaluate them one after another at the same point, so the last roll-out is kept per
// thread and per scalar type, keyed by the formulation's id and the variables' values. (For dual numbers the key
// is their value part: AutoDiffTerm always seeds the N inputs with the unit vectors, so equal values mean equal
// duals.) One roll-out per evaluation instead of one per term (3 + obstacles).
template <typename T>
struct RolledOut {
  std::uint64_t id = 0;
  std::vector<double> key;
  std::vector<T> u, s;
};
template <typename T>
const RolledOut<T>& RollOutKnots(const ShootingSetup& z, const T* theta) {
  thread_local RolledOut<T> cache;
  bool hit = cache.id == z.id && z.id != 0 && cache.key.size() == static_cast<size_t>(z.num_theta);
  for (int i = 0; hit && i < z.num_theta; ++i) hit = cache.key[static_cast<size_t>(i)] == ValueOf(theta[i]);
  if (hit) return cache;
  cache.id = 0;  // invalid while being filled (an exception leaves no half-written entry behind)
  cache.key.resize(static_cast<size_t>(z.num_theta));
  for (int i = 0; i < z.num_theta; ++i) cache.key[static_cast<size_t>(i)] = ValueOf(theta[i]);
  cache.u = KnotControls(z, theta);
  cache.s = ShootingRollOut(z, cache.u.data());
  cache.id = z.id;
  return cache;
}

// The cost residuals of the shooting problem: `track` input timestamps (3 rows each, 4 with the lead rows), the
// progress row and 4 rows per step. On NAVSIM's grid their number is fixed at compile time (AutoDiffTerm), so the
// functor is made for at most track = 8 (a NAVSIM plan) or 40 input timestamps, the rows past the input's count 0,
// and with or without the lead rows: rows that would always be 0 cost Ceres a Jacobian row each (the 40-timestamp
// form with lead rows has 321, the 8-timestamp one without 185). On any other grid (DynamicAutoDiffTerm) track is
// the input's count.
struct ShootingCostData {
  ShootingSetup z;
  std::vector<int> k0;
  std::vector<double> frac;
  std::vector<Pose2> ref;
  Pose2 end;
  RefineWeights w;
};
struct ShootingCost {
  static constexpr int Rows(int track, bool lead, int steps) { return track * (lead ? 4 : 3) + 1 + 4 * steps; }
  ShootingCostData d;
  int track = 0;
  bool lead = false;
  template <typename T>
  bool operator()(const T* theta, T* r) const {
    const ShootingSetup& z = d.z;
    const RefineWeights& w = d.w;
    const RolledOut<T>& ro = RollOutKnots(z, theta);
    const T* u = ro.u.data();
    const std::vector<T>& s = ro.s;
    int row = 0;
    const int K = z.steps;
    for (size_t i = 0; i < static_cast<size_t>(track); ++i) {
      if (i < d.ref.size()) {
        const int a = d.k0[i], b = std::min(d.k0[i] + 1, K);
        const double f = d.frac[i];
        T v[3];
        for (int j = 0; j < 3; ++j) {
          v[j] = (1.0 - f) * s[static_cast<size_t>(5 * a + j)] + f * s[static_cast<size_t>(5 * b + j)];
          const double target = j == 0 ? d.ref[i].x : j == 1 ? d.ref[i].y : d.ref[i].heading;
          r[row++] = (j < 2 ? w.position : w.heading) * (v[j] - target);
        }
        if (lead) r[row++] = LeadRow(v[0], v[1], d.ref[i], w.lead);
      } else {
        for (int j = 0; j < (lead ? 4 : 3); ++j) r[row++] = 0.0 * u[0];
      }
    }
    const T along = (s[static_cast<size_t>(5 * K)] - d.end.x) * std::cos(d.end.heading) +
                    (s[static_cast<size_t>(5 * K + 1)] - d.end.y) * std::sin(d.end.heading);
    r[row++] = ValueOf(along) < 0.0 ? T(w.progress * along) : T(0.0 * along);
    for (int k = 0; k < K; ++k) {
      r[row++] = w.accel * u[2 * k];
      r[row++] = w.steering_rate * u[2 * k + 1];
    }
    for (int k = 0; k < K; ++k) {
      r[row++] = w.jerk * (k == 0 ? T((u[0] - z.a_prev) / z.dt) : T((u[2 * k] - u[2 * k - 2]) / z.dt));
    }
    for (int k = 0; k < K; ++k) {
      T ya, jl;
      YawAccelLatJerk(s.data() + 5 * k, u + 2 * k, z.L, &ya, &jl);
      r[row++] = w.yaw_accel * ya;
    }
    return true;
  }
};
template <int kN, int kTrack, bool kLead>
void AddShootingCost(solvers::Problem& p, const ShootingCostData& data, const solvers::VariableBlock& controls) {
  p.AddResidual<kN, ShootingCost::Rows(kTrack, kLead, kSteps)>("shooting_cost", ShootingCost{data, kTrack, kLead},
                                                               {controls});
}

// Rows: 7 per step and the 3 accel-fit values.
constexpr int ShootLimitRows(int steps) { return 7 * steps + 3; }
// Rows per step: lat accel, yaw rate, v, steering (states 1..K); lon jerk, yaw accel, jerk^2 (controls
// 0..K-1); then the three SG(K + 1, 2) accel-fit values.
struct ShootingLimits {
  ShootingSetup z;
  std::array<std::vector<double>, 3> sg;
  template <typename T>
  bool operator()(const T* theta, T* c) const {
    using std::tan;
    const RolledOut<T>& ro = RollOutKnots(z, theta);
    const T* u = ro.u.data();
    const std::vector<T>& s = ro.s;
    int row = 0;
    const int K = z.steps;
    for (int k = 1; k <= K; ++k) {
      const T* sk = s.data() + 5 * k;
      const T kappa = tan(sk[4]) / z.L;
      c[row++] = sk[3] * sk[3] * kappa;
      c[row++] = sk[3] * kappa;
      c[row++] = sk[3];
      c[row++] = sk[4];
    }
    for (int k = 0; k < K; ++k) {
      T ya, jl;
      YawAccelLatJerk(s.data() + 5 * k, u + 2 * k, z.L, &ya, &jl);
      const T jlon = k == 0 ? T((u[0] - z.a_prev) / z.dt) : T((u[2 * k] - u[2 * k - 2]) / z.dt);
      c[row++] = jlon;
      c[row++] = ya;
      c[row++] = jlon * jlon + jl * jl;
    }
    for (int q = 0; q < 3; ++q) {
      T acc = 0.0 * u[0];
      for (int k = 0; k < K; ++k) acc += sg[static_cast<size_t>(q)][static_cast<size_t>(k)] * u[2 * k];
      c[row++] = acc;
    }
    return true;
  }
};

struct ShootingCorners {
  ShootingSetup z;
  Corners corners;
  template <typename T>
  bool operator()(const T* theta, T* c) const {
    const RolledOut<T>& ro = RollOutKnots(z, theta);
    const std::vector<T>& s = ro.s;
    for (int k = 1; k <= z.steps; ++k) {
      if (!corners(s.data() + 5 * k, c + 4 * (k - 1))) return false;
    }
    return true;
  }
};

// Up to kClearanceChunk (step, ego disc, obstacle disc) pairs of one obstacle: squared distances on the shared
// roll-out; rows past `count` are 0 (their lower bound is -inf).
constexpr int kClearanceChunk = 8;
struct ShootingClearanceChunk {
  ShootingSetup z;
  int count = 0;
  std::array<int, kClearanceChunk> step{};
  std::array<double, kClearanceChunk> ego_offset{};
  std::array<Vec2, kClearanceChunk> centre;
  template <typename T>
  bool operator()(const T* theta, T* c) const {
    const RolledOut<T>& ro = RollOutKnots(z, theta);
    for (int m = 0; m < kClearanceChunk; ++m) {
      const size_t q = static_cast<size_t>(m);
      c[m] = m < count ? DiscDistance2(ro.s.data() + 5 * step[q], ego_offset[q], centre[q]) : T(0.0 * ro.u[0]);
    }
    return true;
  }
};

}  // namespace

Discs DiscCover(double length, double width, bool point) {
  Discs d;
  if (point) {
    d.offsets = {0.0};
    d.radius = 0.5 * std::max(length, width);
    return d;
  }
  // hypot(l / 2n, w / 2) <= w / 2 + e  <=>  l / 2n <= sqrt(e (e + w))
  const double half_step = std::sqrt(kDiscExcess * (kDiscExcess + width));
  const int n = std::clamp(static_cast<int>(std::ceil(length / (2.0 * half_step) - 1e-9)), 1, kMaxDiscs);
  for (int i = 0; i < n; ++i) d.offsets.push_back(-0.5 * length + length * (i + 0.5) / n);
  d.radius = std::hypot(0.5 * length / n, 0.5 * width);
  return d;
}

Reference MakeReference(const Trajectory& trajectory, const InitialState& initial, const RefineOptions& options) {
  Reference ref;
  std::vector<double> headings = {initial.pose.heading};
  const double horizon = options.steps * options.step;
  for (const auto& p : trajectory.Points()) {
    if (p.t <= 1e-9 || p.t > horizon + 1e-9) continue;
    ref.t.push_back(p.t);
    ref.poses.push_back(p.pose);
    headings.push_back(p.pose.heading);
  }
  if (ref.t.size() < 2) {
    std::ostringstream os;
    os << "refine: trajectory 'input' needs at least 2 poses in (0, " << horizon << "] s (the horizon, "
       << options.steps << " steps x " << options.step << " s)";
    throw Error(os.str());
  }
  const std::vector<double> unwrapped = UnwrapAngles(headings);
  for (size_t i = 0; i < ref.poses.size(); ++i) ref.poses[i].heading = unwrapped[i + 1];
  return ref;
}

std::vector<Pose2> DenseReference(const Reference& ref, const InitialState& initial, const RefineOptions& options) {
  const int K = options.steps;
  std::vector<double> t = {0.0};
  std::vector<Pose2> p = {initial.pose};
  for (size_t i = 0; i < ref.t.size(); ++i) {
    t.push_back(ref.t[i]);
    p.push_back(ref.poses[i]);
  }
  std::vector<Pose2> dense(static_cast<size_t>(K + 1));
  size_t seg = 0;
  for (int k = 0; k <= K; ++k) {
    const double tk = k * options.step;
    if (tk >= t.back()) {
      // Beyond the last pose: continue at the last segment's velocity (keeps the plan's progress).
      const size_t n = t.size();
      const double dt = t[n - 1] - t[n - 2];
      const double f = (tk - t[n - 1]) / dt;
      dense[k] = {p[n - 1].x + f * (p[n - 1].x - p[n - 2].x), p[n - 1].y + f * (p[n - 1].y - p[n - 2].y),
                  p[n - 1].heading};
      continue;
    }
    while (seg + 1 < t.size() && t[seg + 1] < tk) ++seg;
    const double f = (tk - t[seg]) / (t[seg + 1] - t[seg]);
    dense[k] = {p[seg].x + f * (p[seg + 1].x - p[seg].x), p[seg].y + f * (p[seg + 1].y - p[seg].y),
                p[seg].heading + f * (p[seg + 1].heading - p[seg].heading)};
  }
  return dense;
}

std::vector<BicycleState> RollOut(const InitialState& initial, const std::vector<BicycleControl>& u, double wheel_base,
                                  double dt) {
  std::vector<BicycleState> states(u.size() + 1);
  double s[5] = {initial.pose.x, initial.pose.y, initial.pose.heading, initial.speed, initial.steering};
  states[0] = {s[0], s[1], s[2], s[3], s[4]};
  for (size_t k = 0; k < u.size(); ++k) {
    const double c[2] = {u[k].acceleration, u[k].steering_rate};
    double next[5];
    Rk4(s, c, wheel_base, dt, next);
    for (int i = 0; i < 5; ++i) s[i] = next[i];
    states[k + 1] = {s[0], s[1], s[2], s[3], s[4]};
  }
  return states;
}

namespace {
// Clamp a steering-rate command so yaw acceleration, lateral jerk and steering angle stay in the margin
// limits.
double ClampSteeringRate(double delta_dot, const double* s, double a, double L, const RefineOptions& o) {
  const double m = o.margin;
  delta_dot = Clamp(delta_dot, -o.steering_rate_limit, o.steering_rate_limit);
  const double v = std::max(s[3], 0.0);
  const double c2 = std::cos(s[4]) * std::cos(s[4]);
  const double tn = std::tan(s[4]);
  if (v > 1e-3) {
    // |a tan + v dd / c2| <= ya L  ->  dd in [(-ya L - a tan) c2 / v, (ya L - a tan) c2 / v]
    const double ya = o.limits.yaw_accel * m * L;
    double lo = (-ya - a * tn) * c2 / v, hi = (ya - a * tn) * c2 / v;
    // lateral jerk share: |2 v a tan + v^2 dd / c2| <= 0.8 jerk L
    const double jl = 0.8 * o.limits.jerk * m * L;
    lo = std::max(lo, (-jl - 2 * v * a * tn) * c2 / (v * v));
    hi = std::min(hi, (jl - 2 * v * a * tn) * c2 / (v * v));
    if (lo > hi) lo = hi = 0.5 * (lo + hi);
    delta_dot = Clamp(delta_dot, lo, hi);
  }
  // steering angle bound (the margin of the vehicle's maximum) and the yaw-rate / lateral-accel bound
  return delta_dot;
}

double SteeringBound(double v, double L, const VehicleParameters& vehicle, const RefineOptions& o) {
  const double m = o.margin;
  double tmax = std::tan(m * vehicle.max_steering);
  if (v > 1e-3) tmax = std::min(tmax, o.limits.yaw_rate * m * L / v);
  if (v > 1e-3) tmax = std::min(tmax, o.limits.lat_accel * m * L / (v * v));
  return std::atan(tmax);
}

std::vector<BicycleControl> Track(const std::vector<Pose2>* dense, const InitialState& initial,
                                  const VehicleParameters& vehicle, const RefineOptions& o) {
  const double L = vehicle.wheel_base, m = o.margin;
  const int K = o.steps;
  const double dt = o.step;
  std::vector<BicycleControl> u(static_cast<size_t>(K));
  double s[5] = {initial.pose.x, initial.pose.y, initial.pose.heading, initial.speed, initial.steering};
  double a_prev = Clamp(initial.acceleration, o.limits.lon_accel_min * m, o.limits.lon_accel_max * m);
  const double jmax = o.limits.lon_jerk * m * dt * 0.95;
  for (int k = 0; k < K; ++k) {
    double a_des = 0.0, delta_des = 0.0;
    if (dense != nullptr) {
      const auto& d = *dense;
      const auto speed_at = [&](int i) {
        i = std::clamp(i, 0, K - 1);
        return std::hypot(d[i + 1].x - d[i].x, d[i + 1].y - d[i].y) / dt;
      };
      const double v_ref = speed_at(k + 1);
      const double a_ff = (speed_at(k + 2) - speed_at(k)) / (2 * dt);
      a_des = a_ff + 1.5 * (v_ref - s[3]);
      // Pure pursuit on the reference at a look-ahead of max(4 m, 1 s) ahead of the matching step.
      const double ld = std::max(4.0, s[3] * 1.0);
      int target = std::min(k + 1, K);
      while (target < K && std::hypot(d[target].x - s[0], d[target].y - s[1]) < ld) ++target;
      const double dx = d[target].x - s[0], dy = d[target].y - s[1];
      const double dist = std::hypot(dx, dy);
      if (dist > 0.5 && s[3] > 0.1) {
        const double alpha = WrapAngle(std::atan2(dy, dx) - s[2]);
        delta_des = std::atan(2.0 * L * std::sin(alpha) / dist);
      } else {
        delta_des = s[4];
      }
    } else {
      a_des = std::max(-3.0, -s[3] / 1.0);
      delta_des = 0.0;
    }
    double a = Clamp(a_des, o.limits.lon_accel_min * m, o.limits.lon_accel_max * m);
    a = Clamp(a, a_prev - jmax, a_prev + jmax);
    // never drive backwards: the speed after the step stays >= 0 (a braking command fades out near a stop)
    if (s[3] + a * dt < 0.0) a = std::max(-s[3] / dt, a_prev - jmax);
    const double bound = SteeringBound(std::max(s[3] + a * dt, 0.0), L, vehicle, o);
    delta_des = Clamp(delta_des, -bound, bound);
    double dd = (delta_des - s[4]) / dt * 0.6;
    dd = ClampSteeringRate(dd, s, a, L, o);
    u[k] = {a, dd};
    const double c[2] = {a, dd};
    double next[5];
    Rk4(s, c, L, dt, next);
    if (next[3] < 0.0) next[3] = 0.0;  // numerical guard only; a was chosen to avoid it
    for (int i = 0; i < 5; ++i) s[i] = next[i];
    a_prev = a;
  }
  return u;
}
}  // namespace

std::vector<BicycleControl> Enforce(const std::vector<Pose2>& dense, const InitialState& initial,
                                    const VehicleParameters& vehicle, const RefineOptions& options) {
  return Track(&dense, initial, vehicle, options);
}

std::vector<BicycleControl> StoppingProfile(const InitialState& initial, const VehicleParameters& vehicle,
                                            const RefineOptions& options) {
  return Track(nullptr, initial, vehicle, options);
}

Formulation BuildFormulation(const Reference& ref, const InitialState& initial,
                             const VehicleParameters& vehicle, const std::vector<Obstacle>& obstacles,
                             const DrivableField* field, const std::vector<BicycleControl>& x0,
                             const RefineOptions& o) {
  const double L = vehicle.wheel_base, m = o.margin;
  const Limits& lim = o.limits;
  const int K = o.steps;  // the options' grid
  const double dt = o.step;
  Formulation f;
  f.steps = K;
  solvers::Problem& p = f.problem;
  const std::vector<BicycleState> guess = RollOut(initial, x0, L, dt);
  Eigen::VectorXd s_init(5 * K), s_lo(5 * K), s_up(5 * K);
  const double steer_max = m * vehicle.max_steering;
  for (int k = 0; k < K; ++k) {
    const BicycleState& g = guess[k + 1];
    s_init.segment<5>(5 * k) << g.x, g.y, g.heading, std::max(g.v, 0.0),
        Clamp(g.steering, -steer_max, steer_max);
    s_lo.segment<5>(5 * k) << -kInfinity, -kInfinity, -kInfinity, 0.0, -steer_max;
    s_up.segment<5>(5 * k) << kInfinity, kInfinity, kInfinity, kInfinity, steer_max;
  }
  f.states = p.AddVariables("state", s_init, s_lo, s_up);
  Eigen::VectorXd u_init(2 * K), u_lo(2 * K), u_up(2 * K);
  for (int k = 0; k < K; ++k) {
    u_lo.segment<2>(2 * k) << lim.lon_accel_min * m, -o.steering_rate_limit;
    u_up.segment<2>(2 * k) << lim.lon_accel_max * m, o.steering_rate_limit;
    u_init.segment<2>(2 * k) << Clamp(x0[k].acceleration, u_lo(2 * k), u_up(2 * k)),
        Clamp(x0[k].steering_rate, u_lo(2 * k + 1), u_up(2 * k + 1));
  }
  f.controls = p.AddVariables("control", u_init, u_lo, u_up);
  for (int k = 1; k <= K; ++k) {
    for (int i = 0; i < 5; ++i) f.variable_keys.push_back({kGroupStateVariable, -1, k, i});
  }
  for (int k = 0; k < K; ++k) {
    for (int i = 0; i < 2; ++i) f.variable_keys.push_back({kGroupControlVariable, -1, k, i});
  }
  const auto keys = [&](int group, int obstacle, int k, int rows) {
    for (int i = 0; i < rows; ++i) f.row_keys.push_back({group, obstacle, k, i});
  };
  const VariableBlock s = f.states, u = f.controls;
  const auto state = [&](int k) { return s.Segment(5 * (k - 1), 5); };  // k = 1..K
  const auto control = [&](int k) { return u.Segment(2 * k, 2); };
  const std::array<double, 5> s0 = {initial.pose.x, initial.pose.y, initial.pose.heading, initial.speed,
                                    initial.steering};
  const auto name = [](const char* base, int k) { return std::string(base) + "_" + std::to_string(k); };

  // Dynamics.
  p.AddConstraint<7, 5>("dynamics_0", DynamicsFirst{s0, L, dt}, {control(0), state(1)}, 0.0, 0.0);
  keys(kGroupDynamics, -1, 0, 5);
  for (int k = 1; k < K; ++k) {
    p.AddConstraint<12, 5>(name("dynamics", k), Dynamics{L, dt}, {state(k), control(k), state(k + 1)}, 0.0, 0.0);
    keys(kGroupDynamics, -1, k, 5);
  }
  // Rate limits (lon jerk, yaw accel, jerk^2) at control k.
  const double jerk2 = (lim.jerk * m) * (lim.jerk * m);
  const Eigen::Vector3d rl_lo(-lim.lon_jerk * m, -lim.yaw_accel * m, -kInfinity);
  const Eigen::Vector3d rl_up(lim.lon_jerk * m, lim.yaw_accel * m, jerk2);
  p.AddConstraint<2, 3>("rate_limits_0", RateLimitsFirst{s0, initial.acceleration, L, dt}, {control(0)}, rl_lo, rl_up);
  keys(kGroupRateLimits, -1, 0, 3);
  for (int k = 1; k < K; ++k) {
    p.AddConstraint<9, 3>(name("rate_limits", k), RateLimits{L, dt}, {state(k), control(k - 1), control(k)}, rl_lo,
                          rl_up);
    keys(kGroupRateLimits, -1, k, 3);
  }
  // State limits (lateral accel, yaw rate) at states 1..K.
  for (int k = 1; k <= K; ++k) {
    p.AddConstraint<2, 2>(name("state_limits", k), StateLimits{L}, {state(k).Segment(3, 2)},
                          Eigen::Vector2d(-lim.lat_accel * m, -lim.yaw_rate * m),
                          Eigen::Vector2d(lim.lat_accel * m, lim.yaw_rate * m));
    keys(kGroupStateLimits, -1, k, 2);
  }
  // NAVSIM's longitudinal-acceleration check fits one quadratic to all K + 1 samples (SG(K + 1, 2), comfort.h; 41
  // on NAVSIM's grid), which can overshoot pointwise bounds at the ends: bound the fitted values at the start, the
  // middle (step K / 2) and the end too. The samples are (a_0, ..., a_{K-1}, a_{K-1}) as the verification reads
  // them: each fitted value is linear in the K accelerations, one dense linear row (no Hessian entries; its K
  // Jacobian entries are constant).
  {
    const Eigen::MatrixXd& S = eval::CachedSavgolMatrix(K + 1, {K + 1, 2, 0, 1.0});
    const int fit_rows[3] = {0, K / 2, K};
    Eigen::MatrixXd a(3, K);
    for (int q = 0; q < 3; ++q) {
      for (int k = 0; k < K; ++k) a(q, k) = S(fit_rows[q], k);
      a(q, K - 1) += S(fit_rows[q], K);
    }
    std::vector<VariableBlock> accelerations;
    for (int k = 0; k < K; ++k) accelerations.push_back(u.Element(2 * k));
    p.AddLinearConstraint("sg_accel_fit", a, accelerations,
                          Eigen::Vector3d::Constant(lim.lon_accel_min * m),
                          Eigen::Vector3d::Constant(lim.lon_accel_max * m));
    keys(kGroupAccelFit, -1, 0, 3);
  }
  // Drivable area by corners.
  if (field != nullptr && !field->Empty()) {
    const Corners corners{field, vehicle.FrontLength(), vehicle.rear_length, 0.5 * vehicle.width};
    double c0[4];
    const double x0s[3] = {s0[0], s0[1], s0[2]};
    (void)corners(x0s, c0);
    double lower = o.drivable_margin;
    for (double c : c0) lower = std::min(lower, c - 0.05);
    for (int k = 1; k <= K; ++k) {
      p.AddConstraint<3, 4>(name("drivable", k), corners, {state(k).Segment(0, 3)}, lower, kInfinity);
      keys(kGroupDrivable, -1, k, 4);
    }
  }
  // Clearance to obstacles.
  std::vector<double> ego_offsets;
  const Discs ego = EgoDiscs(vehicle, &ego_offsets);
  const std::vector<Pose2> dense_ref = DenseReference(ref, initial, o);
  for (const Obstacle& ob : obstacles) {
    const ClearanceRows cl = ClearanceOf(ob, ego, ego_offsets, s0, dense_ref, o);
    f.screened_pairs += cl.screened;
    const int obstacle = static_cast<int>(f.obstacle_ids.size());
    f.obstacle_ids.push_back(ob.id);
    for (const ClearanceRows::Row& row : cl.rows) {
      AddClearanceRow<1>(p, name(("clearance_" + ob.id + "_d" + std::to_string(row.ego_disc)).c_str(), row.k),
                         ego_offsets[row.ego_disc], row.centres, state(row.k).Segment(0, 3), cl.need2);
      for (int j : row.discs) {
        f.row_keys.push_back({kGroupClearance, obstacle, row.k, static_cast<int>(row.ego_disc) * 16 + j});
      }
    }
  }
  // Costs.
  const RefineWeights& w = o.weights;
  for (size_t i = 0; i < ref.t.size(); ++i) {
    const double kf = ref.t[i] / dt;
    const int k0 = static_cast<int>(std::floor(kf + 1e-9));
    const double frac = kf - k0;
    if (frac < 1e-6 && k0 >= 1) {
      p.AddResidual<3, 4>(name("position", static_cast<int>(i)),
                          TrackPoint{ref.poses[i], w.position, w.heading, w.lead}, {state(k0).Segment(0, 3)});
    } else if (k0 >= 1 && k0 < K) {
      p.AddResidual<6, 4>(name("position", static_cast<int>(i)),
                          TrackBetween{ref.poses[i], frac, w.position, w.heading, w.lead},
                          {state(k0).Segment(0, 3), state(k0 + 1).Segment(0, 3)});
    } else {
      const int k = std::clamp(static_cast<int>(std::lround(kf)), 1, K);
      p.AddResidual<3, 4>(name("position", static_cast<int>(i)),
                          TrackPoint{ref.poses[i], w.position, w.heading, w.lead}, {state(k).Segment(0, 3)});
    }
    f.cost_groups.push_back("tracking");
  }
  p.AddResidual<2, 1>("progress", Progress{dense_ref[K], w.progress}, {state(K).Segment(0, 2)});
  f.cost_groups.push_back("progress");
  for (int k = 0; k < K; ++k) {
    p.AddResidual<2, 2>(name("effort", k), Effort{w.accel, w.steering_rate}, {control(k)});
    f.cost_groups.push_back("effort");
    if (k == 0) {
      p.AddResidual<1, 1>("jerk_0", JerkCostFirst{w.jerk, initial.acceleration, dt}, {u.Element(0)});
    } else {
      p.AddResidual<2, 1>(name("jerk", k), JerkCost{w.jerk, dt}, {u.Element(2 * (k - 1)), u.Element(2 * k)});
    }
    f.cost_groups.push_back("jerk");
    if (k >= 1) {
      p.AddResidual<7, 1>(name("yaw_accel", k), YawAccelCost{w.yaw_accel, L}, {state(k), control(k)});
      f.cost_groups.push_back("yaw_accel");
    }
  }
  return f;
}

int KnotRatio(const RefineOptions& o) {
  const double interval = o.shooting_knot_interval;
  const double r = interval / o.step;
  const int ratio = std::isfinite(r) && r >= 0.5 && r <= o.steps + 0.5 ? static_cast<int>(std::lround(r)) : 0;
  if (ratio < 1 || std::abs(ratio * o.step - interval) > 1e-9) {
    std::ostringstream os;
    os << "refine options: shooting_knot_interval must be a whole multiple of step (" << o.step
       << " s), at most the horizon (" << o.steps << " steps); got " << interval << " s";
    throw Error(os.str());
  }
  return ratio;
}

int KnotCount(int steps, int ratio) { return ratio == 1 ? steps : (steps + ratio - 1) / ratio + 1; }

namespace {
// Row k of the interpolation matrix P (u = P theta per channel): the weights of knots j and j + 1.
Eigen::MatrixXd KnotMatrix(int steps, int ratio) {
  const int knots = KnotCount(steps, ratio);
  Eigen::MatrixXd P = Eigen::MatrixXd::Zero(steps, knots);
  for (int k = 0; k < steps; ++k) {
    const int j = k / ratio;
    const double f = static_cast<double>(k % ratio) / ratio;
    P(k, j) += 1.0 - f;
    if (f > 0.0) P(k, j + 1) += f;
  }
  return P;
}
}  // namespace

Eigen::VectorXd FitKnots(const std::vector<BicycleControl>& u, int ratio) {
  if (u.empty() || ratio < 1) throw Error("FitKnots: needs controls and a ratio >= 1");
  const int steps = static_cast<int>(u.size());
  const Eigen::MatrixXd P = KnotMatrix(steps, ratio);
  Eigen::MatrixXd U(steps, 2);
  for (int k = 0; k < steps; ++k)
    U.row(k) << u[static_cast<size_t>(k)].acceleration, u[static_cast<size_t>(k)].steering_rate;
  const Eigen::MatrixXd theta = P.colPivHouseholderQr().solve(U);  // least squares (exact when ratio is 1)
  Eigen::VectorXd x(2 * P.cols());
  for (int j = 0; j < P.cols(); ++j) x.segment<2>(2 * j) = theta.row(j).transpose();
  return x;
}

std::vector<BicycleControl> SolutionControls(const Formulation& f, const Eigen::VectorXd& x) {
  const int ratio = f.shooting ? f.knot_ratio : 1;
  const Eigen::MatrixXd P = KnotMatrix(f.steps, ratio);
  if (f.controls.size != 2 * P.cols() || x.size() < f.controls.offset + f.controls.size) {
    throw Error("SolutionControls: x does not match the formulation");
  }
  std::vector<BicycleControl> u(static_cast<size_t>(f.steps));
  for (int k = 0; k < f.steps; ++k) {
    double a = 0.0, d = 0.0;
    for (int j = 0; j < P.cols(); ++j) {
      if (P(k, j) == 0.0) continue;
      a += P(k, j) * x[f.controls.offset + 2 * j];
      d += P(k, j) * x[f.controls.offset + 2 * j + 1];
    }
    u[static_cast<size_t>(k)] = {a, d};
  }
  return u;
}

namespace {
constexpr int kInlineDuals = 64;  // knot variables up to which the run-time-size duals stay off the heap

// Adds one term on the knot variables: with sizes fixed at compile time (AutoDiffTerm) when kN > 0 (NAVSIM's grid),
// with sizes known at run time (DynamicAutoDiffTerm, derivative type Der) when kN is 0 (any other grid).
template <int kN, int kM, typename Der, typename F>
void AddShootingResidual(solvers::Problem& p, const std::string& name, F f, const VariableBlock& controls, int rows) {
  if constexpr (kN > 0) {
    p.AddResidual<kN, kM>(name, std::move(f), {controls});
  } else {
    p.AddDynamicResidual<Der>(name, std::move(f), {controls}, rows);
  }
}
template <int kN, int kM, typename Der, typename F>
void AddShootingConstraint(solvers::Problem& p, const std::string& name, F f, const VariableBlock& controls,
                           const Eigen::VectorXd& lo, const Eigen::VectorXd& up) {
  if constexpr (kN > 0) {
    p.AddConstraint<kN, kM>(name, std::move(f), {controls}, lo, up);
  } else {
    p.AddDynamicConstraint<Der>(name, std::move(f), {controls}, lo, up);
  }
}

// kN: the number of knot variables when fixed at compile time (NAVSIM's grid), 0 for any other grid (Der: the dual
// numbers' derivative type there).
template <int kN, typename Der = Eigen::VectorXd>
Formulation BuildShootingImpl(const Reference& ref, const InitialState& initial, const VehicleParameters& vehicle,
                              const std::vector<Obstacle>& obstacles, const DrivableField* field,
                              const std::vector<BicycleControl>& x0, const RefineOptions& o, int ratio) {
  constexpr bool kFixed = kN > 0;
  const int K = o.steps;
  if (kFixed && K != kSteps) throw Error("BuildShootingImpl: fixed sizes need NAVSIM's grid");
  const int n = kFixed ? kN : 2 * KnotCount(K, ratio);
  const double L = vehicle.wheel_base, m = o.margin;
  const Limits& lim = o.limits;
  Formulation f;
  f.shooting = true;
  f.knot_ratio = ratio;
  f.steps = K;
  solvers::Problem& p = f.problem;
  const Eigen::VectorXd u_init = FitKnots(x0, ratio);
  Eigen::VectorXd u_lo(n), u_up(n);
  for (int j = 0; j < n / 2; ++j) {
    u_lo.segment<2>(2 * j) << lim.lon_accel_min * m, -o.steering_rate_limit;
    u_up.segment<2>(2 * j) << lim.lon_accel_max * m, o.steering_rate_limit;
  }
  f.controls = p.AddVariables("control", u_init.cwiseMax(u_lo).cwiseMin(u_up), u_lo, u_up);
  for (int j = 0; j < n / 2; ++j) {
    for (int i = 0; i < 2; ++i) f.variable_keys.push_back({kGroupKnotVariable, -1, j * ratio, i});
  }
  const ShootingSetup z{{initial.pose.x, initial.pose.y, initial.pose.heading, initial.speed, initial.steering},
                        L,
                        initial.acceleration,
                        ratio,
                        n,
                        NextShootingId(),
                        K,
                        o.step};
  ShootingCostData cost;
  cost.z = z;
  cost.w = o.weights;
  // (On NAVSIM's grid at most 40 input timestamps are tracked: the fixed-size functor's rows.)
  for (size_t i = 0; i < ref.t.size() && (!kFixed || i < static_cast<size_t>(kSteps)); ++i) {
    const double kf = ref.t[i] / o.step;
    int k0 = static_cast<int>(std::floor(kf + 1e-9));
    double frac = kf - k0;
    if (k0 >= K) {
      k0 = K;
      frac = 0.0;
    }
    cost.k0.push_back(k0);
    cost.frac.push_back(frac);
    cost.ref.push_back(ref.poses[i]);
  }
  const std::vector<Pose2> dense_ref = DenseReference(ref, initial, o);
  cost.end = dense_ref[static_cast<size_t>(K)];
  const bool lead = cost.w.lead > 0.0;
  if constexpr (kFixed) {
    if (cost.ref.size() <= static_cast<size_t>(kNavsimPoses)) {
      lead ? AddShootingCost<kN, kNavsimPoses, true>(p, cost, f.controls)
           : AddShootingCost<kN, kNavsimPoses, false>(p, cost, f.controls);
    } else {
      lead ? AddShootingCost<kN, kSteps, true>(p, cost, f.controls)
           : AddShootingCost<kN, kSteps, false>(p, cost, f.controls);
    }
  } else {
    const int track = static_cast<int>(cost.ref.size());
    p.AddDynamicResidual<Der>("shooting_cost", ShootingCost{cost, track, lead}, {f.controls},
                              ShootingCost::Rows(track, lead, K));
  }
  ShootingLimits limits;
  limits.z = z;
  const Eigen::MatrixXd& S = eval::CachedSavgolMatrix(K + 1, {K + 1, 2, 0, 1.0});
  const int rows[3] = {0, K / 2, K};
  for (int q = 0; q < 3; ++q) {
    limits.sg[static_cast<size_t>(q)].resize(static_cast<size_t>(K));
    for (int k = 0; k < K; ++k) limits.sg[static_cast<size_t>(q)][static_cast<size_t>(k)] = S(rows[q], k);
    limits.sg[static_cast<size_t>(q)][static_cast<size_t>(K - 1)] += S(rows[q], K);
  }
  Eigen::VectorXd lo(ShootLimitRows(K)), up(ShootLimitRows(K));
  int row = 0;
  const double steer_max = m * vehicle.max_steering;
  for (int k = 1; k <= K; ++k) {
    lo.segment<4>(row) << -lim.lat_accel * m, -lim.yaw_rate * m, 0.0, -steer_max;
    up.segment<4>(row) << lim.lat_accel * m, lim.yaw_rate * m, kInfinity, steer_max;
    row += 4;
  }
  for (int k = 0; k < K; ++k) {
    lo.segment<3>(row) << -lim.lon_jerk * m, -lim.yaw_accel * m, -kInfinity;
    up.segment<3>(row) << lim.lon_jerk * m, lim.yaw_accel * m, (lim.jerk * m) * (lim.jerk * m);
    row += 3;
  }
  for (int q = 0; q < 3; ++q) {
    lo(row) = lim.lon_accel_min * m;
    up(row) = lim.lon_accel_max * m;
    ++row;
  }
  AddShootingConstraint<kN, ShootLimitRows(kSteps), Der>(p, "shooting_limits", limits, f.controls, lo, up);
  for (int k = 1; k <= K; ++k) {
    for (int i = 0; i < 4; ++i) f.row_keys.push_back({kGroupStateLimits, -1, k, i});
  }
  for (int k = 0; k < K; ++k) {
    for (int i = 0; i < 3; ++i) f.row_keys.push_back({kGroupRateLimits, -1, k, i});
  }
  for (int i = 0; i < 3; ++i) f.row_keys.push_back({kGroupAccelFit, -1, 0, i});
  if (field != nullptr && !field->Empty()) {
    const Corners corners{field, vehicle.FrontLength(), vehicle.rear_length, 0.5 * vehicle.width};
    double c0[4];
    const double x0s[3] = {z.s0[0], z.s0[1], z.s0[2]};
    (void)corners(x0s, c0);
    double lower = o.drivable_margin;
    for (double c : c0) lower = std::min(lower, c - 0.05);
    AddShootingConstraint<kN, 4 * kSteps, Der>(p, "shooting_drivable", ShootingCorners{z, corners}, f.controls,
                                               Eigen::VectorXd::Constant(4 * K, lower),
                                               Eigen::VectorXd::Constant(4 * K, kInfinity));
    for (int k = 1; k <= K; ++k) {
      for (int i = 0; i < 4; ++i) f.row_keys.push_back({kGroupDrivable, -1, k, i});
    }
  }
  std::vector<double> ego_offsets;
  const Discs ego = EgoDiscs(vehicle, &ego_offsets);
  for (const Obstacle& ob : obstacles) {
    const ClearanceRows cl = ClearanceOf(ob, ego, ego_offsets, z.s0, dense_ref, o);
    f.screened_pairs += cl.screened;
    const int obstacle = static_cast<int>(f.obstacle_ids.size());
    f.obstacle_ids.push_back(ob.id);
    std::vector<DualKey> pair_keys;
    for (const ClearanceRows::Row& pairs : cl.rows) {
      for (int j : pairs.discs) {
        pair_keys.push_back({kGroupClearance, obstacle, pairs.k, static_cast<int>(pairs.ego_disc) * 16 + j});
      }
    }
    size_t next_pair = 0;
    // The pairs in chunks of kClearanceChunk rows.
    std::vector<ShootingClearanceChunk> chunks;
    for (const ClearanceRows::Row& pairs : cl.rows) {
      for (const Vec2& centre : pairs.centres) {
        if (chunks.empty() || chunks.back().count == kClearanceChunk) chunks.push_back({z, 0, {}, {}, {}});
        ShootingClearanceChunk& c = chunks.back();
        const size_t q = static_cast<size_t>(c.count++);
        c.step[q] = pairs.k;
        c.ego_offset[q] = ego_offsets[pairs.ego_disc];
        c.centre[q] = centre;
      }
    }
    for (size_t c = 0; c < chunks.size(); ++c) {
      Eigen::VectorXd clo = Eigen::VectorXd::Constant(kClearanceChunk, -kInfinity);
      clo.head(chunks[c].count).setConstant(cl.need2);
      for (int q = 0; q < kClearanceChunk; ++q) {
        f.row_keys.push_back(q < chunks[c].count ? pair_keys[next_pair++] : DualKey{kGroupPadding, -1, 0, q});
      }
      AddShootingConstraint<kN, kClearanceChunk, Der>(p, "shooting_clearance_" + ob.id + "_" + std::to_string(c),
                                                      std::move(chunks[c]), f.controls, clo,
                                                      Eigen::VectorXd::Constant(kClearanceChunk, kInfinity));
    }
  }
  return f;
}

}  // namespace

Formulation BuildShootingFormulation(const Reference& ref, const InitialState& initial,
                                     const VehicleParameters& vehicle, const std::vector<Obstacle>& obstacles,
                                     const DrivableField* field, const std::vector<BicycleControl>& x0,
                                     const RefineOptions& o) {
  const int ratio = KnotRatio(o);
  // NAVSIM's grid with its two knot intervals (0.1 and 0.5 s): sizes fixed at compile time (the fast path).
  if (o.steps == kSteps && ratio == 1)
    return BuildShootingImpl<2 * kSteps>(ref, initial, vehicle, obstacles, field, x0, o, 1);
  if (o.steps == kSteps && ratio == 5)
    return BuildShootingImpl<2 * (kSteps / 5 + 1)>(ref, initial, vehicle, obstacles, field, x0, o, 5);
  // Any other grid: sizes at run time, the dual numbers kept off the heap up to 64 knot variables.
  if (2 * KnotCount(o.steps, ratio) <= kInlineDuals)
    return BuildShootingImpl<0, Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kInlineDuals, 1>>(
        ref, initial, vehicle, obstacles, field, x0, o, ratio);
  return BuildShootingImpl<0, Eigen::VectorXd>(ref, initial, vehicle, obstacles, field, x0, o, ratio);
}

}  // namespace rewam::refine::internal
