// Polygon predicates are Boost.Geometry's, applied in place to our own storage through the trait registrations
// below (no copies on the hot path of the scorer). Polyline projection and resampling are a few lines each and
// have no library equivalent that returns the arc length and signed offset together.
#include "rewam/core/geometry.h"

#include <algorithm>
#include <boost/geometry.hpp>
#include <boost/geometry/geometries/register/point.hpp>
#include <boost/geometry/geometries/register/ring.hpp>
#include <cmath>
#include <sstream>

#include "rewam/core/angles.h"
#include "rewam/core/error.h"

namespace rewam {
namespace {
struct Ring {
  const std::vector<Vec2>* points;
};
}  // namespace
}  // namespace rewam

namespace boost::geometry::traits {
template <>
struct tag<rewam::Vec2> {
  using type = point_tag;
};
template <>
struct coordinate_type<rewam::Vec2> {
  using type = double;
};
template <>
struct coordinate_system<rewam::Vec2> {
  using type = cs::cartesian;
};
template <>
struct dimension<rewam::Vec2> : boost::mpl::int_<2> {};
template <std::size_t D>
struct access<rewam::Vec2, D> {
  static double get(const rewam::Vec2& p) { return p[D]; }
  static void set(rewam::Vec2& p, double v) { p[D] = v; }
};
}  // namespace boost::geometry::traits

// An open (no closing vertex), counter-clockwise ring of Vec2.
BOOST_GEOMETRY_REGISTER_RING(std::vector<rewam::Vec2>)
namespace boost::geometry::traits {
template <>
struct point_order<std::vector<rewam::Vec2>> {
  static const order_selector value = counterclockwise;
};
template <>
struct closure<std::vector<rewam::Vec2>> {
  static const closure_selector value = open;
};
}  // namespace boost::geometry::traits

namespace bg = boost::geometry;

namespace rewam {

Vec2 Pose2::Direction() const { return {std::cos(heading), std::sin(heading)}; }

Pose2 Pose2::Inverse() const {
  const double c = std::cos(heading), s = std::sin(heading);
  return {-(c * x + s * y), -(-s * x + c * y), WrapAngle(-heading)};
}

Pose2 Pose2::ToGlobal(const Pose2& local) const { return Compose(*this, local); }
Pose2 Pose2::ToLocal(const Pose2& global) const { return Compose(Inverse(), global); }

Vec2 Pose2::PointToGlobal(const Vec2& local) const { return Position() + VectorToGlobal(local); }
Vec2 Pose2::PointToLocal(const Vec2& global) const { return VectorToLocal(global - Position()); }

Vec2 Pose2::VectorToGlobal(const Vec2& v) const {
  const double c = std::cos(heading), s = std::sin(heading);
  return {c * v.x() - s * v.y(), s * v.x() + c * v.y()};
}
Vec2 Pose2::VectorToLocal(const Vec2& v) const {
  const double c = std::cos(heading), s = std::sin(heading);
  return {c * v.x() + s * v.y(), -s * v.x() + c * v.y()};
}

Pose2 Pose2::Advanced(double distance) const {
  return {x + distance * std::cos(heading), y + distance * std::sin(heading), heading};
}

Pose2 Compose(const Pose2& a, const Pose2& b) {
  const double c = std::cos(a.heading), s = std::sin(a.heading);
  // The heading comes out of the composed rotation matrix (atan2), so it is wrapped, as nuPlan does.
  return {a.x + c * b.x - s * b.y, a.y + s * b.x + c * b.y, WrapAngle(a.heading + b.heading)};
}

std::array<Vec2, 4> OrientedBox::Corners() const {
  const Vec2 c = center.Position();
  const Vec2 f = center.Direction() * (0.5 * length);
  const Vec2 l = Vec2(-std::sin(center.heading), std::cos(center.heading)) * (0.5 * width);
  return {c + f + l, c - f + l, c - f - l, c + f - l};
}

namespace {
double Cross(const Vec2& a, const Vec2& b) { return a.x() * b.y() - a.y() * b.x(); }
int Orientation(const Vec2& a, const Vec2& b, const Vec2& c) {
  const double v = Cross(b - a, c - a);
  return (v > 0) - (v < 0);
}
bool OnSegment(const Vec2& a, const Vec2& b, const Vec2& p) {
  return std::min(a.x(), b.x()) <= p.x() && p.x() <= std::max(a.x(), b.x()) && std::min(a.y(), b.y()) <= p.y() &&
         p.y() <= std::max(a.y(), b.y());
}
}  // namespace

bool SegmentsIntersect(const Vec2& a0, const Vec2& a1, const Vec2& b0, const Vec2& b1) {
  const int o1 = Orientation(a0, a1, b0), o2 = Orientation(a0, a1, b1);
  const int o3 = Orientation(b0, b1, a0), o4 = Orientation(b0, b1, a1);
  if (o1 != o2 && o3 != o4) return true;
  return (o1 == 0 && OnSegment(a0, a1, b0)) || (o2 == 0 && OnSegment(a0, a1, b1)) ||
         (o3 == 0 && OnSegment(b0, b1, a0)) || (o4 == 0 && OnSegment(b0, b1, a1));
}

double PointSegmentDistance(const Vec2& p, const Vec2& a, const Vec2& b) {
  const Vec2 ab = b - a;
  const double len2 = ab.squaredNorm();
  const double t = len2 > 0 ? std::clamp((p - a).dot(ab) / len2, 0.0, 1.0) : 0.0;
  return (a + t * ab - p).norm();
}

// ---------------------------------------------------------------------------------------------------------------
Polyline::Polyline(std::vector<Vec2> points) {
  points_.reserve(points.size());
  for (size_t i = 0; i < points.size(); ++i) {
    if (!points[i].allFinite()) throw Error("polyline: point " + std::to_string(i) + " is not finite");
    if (!points_.empty() && (points[i] - points_.back()).norm() < 1e-9) continue;
    points_.push_back(points[i]);
  }
  s_.resize(points_.size());
  for (size_t i = 0; i < points_.size(); ++i) s_[i] = i == 0 ? 0.0 : s_[i - 1] + (points_[i] - points_[i - 1]).norm();
}

Vec2 Polyline::PointAt(double s) const {
  if (points_.empty()) throw Error("polyline: PointAt on an empty polyline");
  if (points_.size() == 1 || s <= 0) return points_.front();
  if (s >= Length()) return points_.back();
  const size_t i = std::upper_bound(s_.begin(), s_.end(), s) - s_.begin();  // s_[i-1] <= s < s_[i]
  const double f = (s - s_[i - 1]) / (s_[i] - s_[i - 1]);
  return points_[i - 1] + f * (points_[i] - points_[i - 1]);
}

double Polyline::HeadingAt(double s) const {
  if (points_.size() < 2) return 0.0;
  size_t i = std::upper_bound(s_.begin(), s_.end(), std::clamp(s, 0.0, Length())) - s_.begin();
  i = std::clamp<size_t>(i, 1, points_.size() - 1);
  const Vec2 d = points_[i] - points_[i - 1];
  return std::atan2(d.y(), d.x());
}

Polyline::Projection Polyline::Project(const Vec2& p) const {
  Projection best;
  if (points_.empty()) throw Error("polyline: Project on an empty polyline");
  if (points_.size() == 1) {
    best.distance = (p - points_[0]).norm();
    return best;
  }
  best.distance = std::numeric_limits<double>::infinity();
  for (size_t i = 0; i + 1 < points_.size(); ++i) {
    const Vec2 a = points_[i], ab = points_[i + 1] - a;
    const double len2 = ab.squaredNorm();
    const double t = std::clamp((p - a).dot(ab) / len2, 0.0, 1.0);
    const double d = (a + t * ab - p).norm();
    if (d < best.distance) {  // strict: the first nearest segment wins, as shapely does
      best.distance = d;
      best.s = s_[i] + t * std::sqrt(len2);
      best.segment = i;
      best.lateral = Cross(ab, p - a) >= 0 ? d : -d;
    }
  }
  return best;
}

Polyline Polyline::Resampled(double step) const {
  if (!(step > 0)) throw Error("polyline: resampling step must be positive");
  if (points_.size() < 2) return *this;
  std::vector<Vec2> out;
  const double len = Length();
  const auto n = static_cast<size_t>(std::floor(len / step));
  for (size_t k = 0; k <= n; ++k) out.push_back(PointAt(static_cast<double>(k) * step));
  if (len - static_cast<double>(n) * step > 1e-9) out.push_back(points_.back());
  return Polyline(std::move(out));
}

Polyline Polyline::Reversed() const { return Polyline(std::vector<Vec2>(points_.rbegin(), points_.rend())); }

// ---------------------------------------------------------------------------------------------------------------
std::string RingDefect(const std::vector<Vec2>& input) {
  std::vector<Vec2> ring;
  for (size_t i = 0; i < input.size(); ++i) {
    if (!input[i].allFinite()) return "vertex " + std::to_string(i) + " is not finite";
    // Boost.Geometry's predicates overflow (signed determinants, numeric casts) long before a double does.
    if (input[i].cwiseAbs().maxCoeff() > kMaxGeometryCoordinate)
      return "vertex " + std::to_string(i) + " has a coordinate beyond 1e9";
    if (!ring.empty() && (input[i] - ring.back()).norm() < 1e-12) continue;
    ring.push_back(input[i]);
  }
  if (ring.size() > 1 && (ring.front() - ring.back()).norm() < 1e-12) ring.pop_back();
  if (ring.size() < 3) return "fewer than 3 distinct vertices";
  if (bg::area(ring) < 0) std::reverse(ring.begin(), ring.end());
  if (std::abs(bg::area(ring)) < 1e-9) return "zero area";
  bg::validity_failure_type failure;
  if (!bg::is_valid(ring, failure)) {
    switch (failure) {
      case bg::failure_self_intersections: return "self-intersecting";
      case bg::failure_spikes: return "has a spike (an edge folding back on itself)";
      case bg::failure_few_points: return "fewer than 3 distinct vertices";
      case bg::failure_wrong_topological_dimension: return "zero area";
      default: return "invalid ring (Boost.Geometry failure code " + std::to_string(static_cast<int>(failure)) + ")";
    }
  }
  return "";
}

Polygon::Polygon(std::vector<Vec2> ring, const std::string& what) {
  if (const std::string defect = RingDefect(ring); !defect.empty()) throw Error(what + ": degenerate polygon: " + defect);
  for (const Vec2& p : ring) {
    if (!ring_.empty() && (p - ring_.back()).norm() < 1e-12) continue;
    ring_.push_back(p);
  }
  if ((ring_.front() - ring_.back()).norm() < 1e-12) ring_.pop_back();
  if (bg::area(ring_) < 0) std::reverse(ring_.begin(), ring_.end());
  bounds_.setEmpty();
  for (const Vec2& p : ring_) bounds_.extend(p);
  BuildEdgeIndex();
}

// Point in ring, exactly as bg::within / bg::covered_by answer it, from fewer edges. Boost's cartesian winding
// strategy casts a vertical ray: an edge adds to the count, or marks the point as on the boundary, only when the
// point's x lies in the edge's x-range or equals (math::equals: to a relative 1e-16 or so) one of its ends; every
// other edge leaves the state unchanged. So the ring's edges are kept by the vertical slabs their x-range meets
// (widened by a relative 1e-9, far more than math::equals' tolerance), and a query runs the same strategy on the
// edges of its slab only, in the order and direction Boost's normalized view of the ring gives them. The answer is
// the same integer. For a lane polygon of a few hundred vertices a slab holds a handful of edges: the PDMS
// metric's per-step lane and drivable-area tests were 10-15% of `rewam plan` (perf) with the whole ring.
namespace {
constexpr std::size_t kIndexedRing = 16;  // smaller rings (boxes, most agents) are tested edge by edge
constexpr std::size_t kMaxSlabs = 256;

// Boost's segments of an open counter-clockwise ring: its normalized (closed, clockwise) view runs
// v0 -> v_{n-1} -> ... -> v1 -> v0, i.e. edge i is v_{(i+1) mod n} -> v_i, taken for i = n-1 down to 0.
template <typename Edges>
int WindingOver(const std::vector<Vec2>& ring, const Vec2& p, Edges&& edges) {
  using Strategy = bg::strategy::within::cartesian_winding<Vec2, Vec2>;
  Strategy::state_type state;
  const std::size_t n = ring.size();
  bool go = true;
  edges([&](std::size_t i) {
    if (go) go = Strategy::apply(p, ring[(i + 1) % n], ring[i], state);
    return go;
  });
  return Strategy::result(state);
}
}  // namespace

int PointInRingAllEdges(const std::vector<Vec2>& ccw_ring, const Vec2& p) {
  if (ccw_ring.size() < 3) return -1;
  return WindingOver(ccw_ring, p, [&](const auto& visit) {
    for (std::size_t i = ccw_ring.size(); i-- > 0;) {
      if (!visit(i)) break;
    }
  });
}

void Polygon::BuildEdgeIndex() {
  slab_offsets_.clear();
  slab_edges_.clear();
  const std::size_t n = ring_.size();
  if (n < kIndexedRing) return;
  const double x0 = bounds_.min().x(), width = bounds_.max().x() - x0;
  if (!(width > 0.0) || !std::isfinite(width)) return;
  const std::size_t slabs = std::min(kMaxSlabs, n / 2);
  slab_x0_ = x0;
  slab_inv_width_ = static_cast<double>(slabs) / width;
  if (!std::isfinite(slab_inv_width_)) return;  // a ring narrower than 1e-300 m: tested edge by edge
  const auto slab_of = [&](double x) {
    const double f = std::floor((x - slab_x0_) * slab_inv_width_);
    return static_cast<std::size_t>(std::clamp(f, 0.0, static_cast<double>(slabs - 1)));
  };
  std::vector<std::pair<std::size_t, std::size_t>> range(n);
  std::vector<int> count(slabs, 0);
  for (std::size_t i = 0; i < n; ++i) {
    const double a = ring_[i].x(), b = ring_[(i + 1) % n].x();
    const double pad = 1e-9 * std::max({1.0, std::abs(a), std::abs(b)});
    range[i] = {slab_of(std::min(a, b) - pad), slab_of(std::max(a, b) + pad)};
    for (std::size_t k = range[i].first; k <= range[i].second; ++k) ++count[k];
  }
  slab_offsets_.assign(slabs + 1, 0);
  for (std::size_t k = 0; k < slabs; ++k) slab_offsets_[k + 1] = slab_offsets_[k] + count[k];
  slab_edges_.resize(static_cast<std::size_t>(slab_offsets_[slabs]));
  std::vector<int> fill(slab_offsets_.begin(), slab_offsets_.end() - 1);
  for (std::size_t i = n; i-- > 0;) {  // Boost's order: edge n-1 first
    for (std::size_t k = range[i].first; k <= range[i].second; ++k) {
      slab_edges_[static_cast<std::size_t>(fill[k]++)] = static_cast<int>(i);
    }
  }
}

int Polygon::PointInRing(const Vec2& p) const {
  if (slab_offsets_.empty()) return PointInRingAllEdges(ring_, p);
  const std::size_t slabs = slab_offsets_.size() - 1;
  const double f = std::floor((p.x() - slab_x0_) * slab_inv_width_);  // finite: callers check the bounds first
  const auto k = static_cast<std::size_t>(std::clamp(f, 0.0, static_cast<double>(slabs - 1)));
  return WindingOver(ring_, p, [&](const auto& visit) {
    for (int q = slab_offsets_[k]; q < slab_offsets_[k + 1]; ++q) {
      if (!visit(static_cast<std::size_t>(slab_edges_[static_cast<std::size_t>(q)]))) break;
    }
  });
}

double Polygon::Area() const { return ring_.empty() ? 0.0 : bg::area(ring_); }

Vec2 Polygon::Centroid() const {
  Vec2 c(0, 0);
  if (!ring_.empty()) bg::centroid(ring_, c);
  return c;
}

bool Polygon::Contains(const Vec2& p) const {
  if (ring_.empty() || !bounds_.contains(p)) return false;
  return PointInRing(p) == 1;
}

bool Polygon::Covers(const Vec2& p) const {
  if (ring_.empty() || !bounds_.contains(p)) return false;
  return PointInRing(p) >= 0;
}

bool Polygon::Intersects(const Polygon& other) const {
  if (ring_.empty() || other.ring_.empty() || !bounds_.intersects(other.bounds_)) return false;
  return bg::intersects(ring_, other.ring_);
}

bool Polygon::Intersects(const Vec2& a, const Vec2& b) const {
  if (ring_.empty()) return false;
  if (Covers(a) || Covers(b)) return true;
  for (size_t i = 0; i < ring_.size(); ++i) {
    if (SegmentsIntersect(a, b, ring_[i], ring_[(i + 1) % ring_.size()])) return true;
  }
  return false;
}

double Polygon::BoundaryDistance(const Vec2& p) const {
  double d = std::numeric_limits<double>::infinity();
  for (size_t i = 0; i < ring_.size(); ++i) d = std::min(d, PointSegmentDistance(p, ring_[i], ring_[(i + 1) % ring_.size()]));
  return d;
}

double Polygon::SignedDistance(const Vec2& p) const {
  const double d = BoundaryDistance(p);
  return Contains(p) ? -d : d;
}

Polygon::Polygon(std::vector<Vec2> ccw_ring, Unchecked) : ring_(std::move(ccw_ring)) {
  bounds_.setEmpty();
  for (const Vec2& p : ring_) bounds_.extend(p);
}

Polygon ConvexHull(const std::vector<Vec2>& points, const std::string& what) {
  bg::model::multi_point<Vec2> mp(points.begin(), points.end());
  bg::model::ring<Vec2, false, false> hull;  // counter-clockwise, open
  bg::convex_hull(mp, hull);
  return Polygon(std::vector<Vec2>(hull.begin(), hull.end()), what);
}

Polygon Polygon::FromBox(const OrientedBox& box) {
  if (!(box.length > 0) || !(box.width > 0) || !std::isfinite(box.length) || !std::isfinite(box.width) ||
      !box.center.Position().allFinite() || !std::isfinite(box.center.heading))
    throw Error("box: length and width must be positive and the pose finite");
  const auto c = box.Corners();  // FL, RL, RR, FR is counter-clockwise
  return Polygon({c[0], c[1], c[2], c[3]}, Unchecked{});
}

}  // namespace rewam
