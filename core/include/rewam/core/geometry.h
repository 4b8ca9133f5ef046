// rewam/core/geometry.h: planar geometry for planning and scoring.
//
// Pose2 is an element of SE(2): (x, y, heading), heading counter-clockwise from +x in radians.
//   Compose(a, b)      = a * b   (b expressed in a's frame, returned in a's parent frame)
//   a.Inverse()        = a^-1
//   a.ToLocal(b)       = a^-1 * b (b seen from a), a.ToGlobal(b) = a * b
// OrientedBox: a rectangle centred on `center` with its length along the heading. Corners are returned in NAVSIM's
//   order FL, RL, RR, FR: center +- L/2 (cos h, sin h) +- W/2 (-sin h, cos h).
// Polyline: an open chain of points with cumulative arc length s; Project(p) returns the arc length of the nearest
//   point on the chain (shapely's `project`), the signed lateral offset (left positive) and the distance.
// Polygon: a simple ring (no repeated closing vertex). Predicates follow shapely semantics: Contains(p) is true only
//   for points strictly inside (boundary points are outside); Intersects is true when the closed sets touch.
//   SignedDistance(p) is the distance to the boundary, negative inside. Polygons are validated on construction:
//   at least 3 distinct vertices, finite coordinates, non-zero area, no self-intersection.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <string>
#include <vector>

namespace rewam {

using Vec2 = Eigen::Vector2d;

struct Pose2 {
  double x = 0.0;
  double y = 0.0;
  double heading = 0.0;

  Pose2() = default;
  Pose2(double x_, double y_, double heading_) : x(x_), y(y_), heading(heading_) {}

  [[nodiscard]] Vec2 Position() const { return {x, y}; }
  [[nodiscard]] Vec2 Direction() const;
  [[nodiscard]] Pose2 Inverse() const;
  [[nodiscard]] Pose2 ToGlobal(const Pose2& local) const;
  [[nodiscard]] Pose2 ToLocal(const Pose2& global) const;
  [[nodiscard]] Vec2 PointToGlobal(const Vec2& local) const;
  [[nodiscard]] Vec2 PointToLocal(const Vec2& global) const;
  [[nodiscard]] Vec2 VectorToGlobal(const Vec2& local) const;  // rotation only
  [[nodiscard]] Vec2 VectorToLocal(const Vec2& global) const;
  // This pose moved by `distance` along its own heading.
  [[nodiscard]] Pose2 Advanced(double distance) const;
};

[[nodiscard]] Pose2 Compose(const Pose2& a, const Pose2& b);

struct OrientedBox {
  Pose2 center;
  double length = 0.0;
  double width = 0.0;

  [[nodiscard]] std::array<Vec2, 4> Corners() const;  // FL, RL, RR, FR
  [[nodiscard]] Vec2 FrontLeft() const { return Corners()[0]; }
  [[nodiscard]] Vec2 FrontRight() const { return Corners()[3]; }
};

// Segment intersection of closed segments [a0, a1] and [b0, b1] (touching counts).
[[nodiscard]] bool SegmentsIntersect(const Vec2& a0, const Vec2& a1, const Vec2& b0, const Vec2& b1);
[[nodiscard]] double PointSegmentDistance(const Vec2& p, const Vec2& a, const Vec2& b);

class Polyline {
 public:
  struct Projection {
    double s = 0.0;         // arc length of the nearest point
    double lateral = 0.0;   // signed offset, left of the direction of travel positive
    double distance = 0.0;  // Euclidean distance to the nearest point
    size_t segment = 0;     // index of the segment holding the nearest point
  };

  Polyline() = default;
  // Throws rewam::Error on non-finite coordinates. Consecutive duplicate points are dropped.
  explicit Polyline(std::vector<Vec2> points);

  [[nodiscard]] const std::vector<Vec2>& Points() const { return points_; }
  [[nodiscard]] size_t Size() const { return points_.size(); }
  [[nodiscard]] bool Empty() const { return points_.empty(); }
  [[nodiscard]] double Length() const { return s_.empty() ? 0.0 : s_.back(); }
  [[nodiscard]] const std::vector<double>& ArcLengths() const { return s_; }
  // Point and tangent heading at arc length s (clamped to [0, Length()]).
  [[nodiscard]] Vec2 PointAt(double s) const;
  [[nodiscard]] double HeadingAt(double s) const;
  [[nodiscard]] Pose2 PoseAt(double s) const { const Vec2 p = PointAt(s); return {p.x(), p.y(), HeadingAt(s)}; }
  [[nodiscard]] Projection Project(const Vec2& p) const;
  // Points every `step` metres from s = 0, the last point always included.
  [[nodiscard]] Polyline Resampled(double step) const;
  [[nodiscard]] Polyline Reversed() const;

 private:
  std::vector<Vec2> points_;
  std::vector<double> s_;
};

class Polygon {
 public:
  Polygon() = default;
  // Validates the ring (see the header comment) and throws rewam::Error naming `what` when it is degenerate.
  // The ring may be given in either orientation and with or without a repeated closing vertex; it is stored
  // counter-clockwise without the closing vertex.
  explicit Polygon(std::vector<Vec2> ring, const std::string& what = "polygon");

  [[nodiscard]] const std::vector<Vec2>& Ring() const { return ring_; }
  [[nodiscard]] bool Empty() const { return ring_.empty(); }
  [[nodiscard]] double Area() const;
  [[nodiscard]] Vec2 Centroid() const;
  [[nodiscard]] Eigen::AlignedBox2d Bounds() const { return bounds_; }
  [[nodiscard]] bool Contains(const Vec2& p) const;      // strictly inside
  [[nodiscard]] bool Covers(const Vec2& p) const;        // inside or on the boundary
  [[nodiscard]] bool Intersects(const Polygon& other) const;
  [[nodiscard]] bool Intersects(const Vec2& a, const Vec2& b) const;  // closed segment
  [[nodiscard]] double BoundaryDistance(const Vec2& p) const;
  [[nodiscard]] double SignedDistance(const Vec2& p) const;  // negative inside

  // A box is valid by construction when its length and width are positive: this skips the ring validation, so it
  // is cheap enough for per-step collision checks. Throws rewam::Error for a non-positive or non-finite size.
  [[nodiscard]] static Polygon FromBox(const OrientedBox& box);

 private:
  struct Unchecked {};
  Polygon(std::vector<Vec2> ccw_ring, Unchecked);

  // Boost.Geometry's point-in-ring answer (1 inside, 0 on the boundary, -1 outside) from the edges that can
  // matter to p (see BuildEdgeIndex).
  [[nodiscard]] int PointInRing(const Vec2& p) const;
  void BuildEdgeIndex();

  std::vector<Vec2> ring_;
  Eigen::AlignedBox2d bounds_;
  // For rings of 16 vertices or more: the edges by the vertical slabs their x-range meets, in compressed rows
  // (geometry.cc); empty for smaller rings, which are tested edge by edge.
  double slab_x0_ = 0.0, slab_inv_width_ = 0.0;
  std::vector<int> slab_offsets_, slab_edges_;
};

// Boost.Geometry's point-in-ring code over every edge of a counter-clockwise ring without its closing vertex: 1
// inside, 0 on the boundary, -1 outside. Polygon::Contains and Covers give the same answers from the edges near p
// only; this is their reference (tests).
[[nodiscard]] int PointInRingAllEdges(const std::vector<Vec2>& ccw_ring, const Vec2& p);

// The convex hull of a point set (Boost.Geometry), counter-clockwise; throws rewam::Error when it has no area.
[[nodiscard]] Polygon ConvexHull(const std::vector<Vec2>& points, const std::string& what = "convex hull");

// The largest coordinate magnitude a polygon may have (RingDefect refuses larger ones): far beyond any map, far
// inside what Boost.Geometry's predicates compute without overflow.
inline constexpr double kMaxGeometryCoordinate = 1e9;

// Why a ring is not a valid simple polygon, or "" when it is.
[[nodiscard]] std::string RingDefect(const std::vector<Vec2>& ring);

// The area between two bounds drawn in the same direction (a lanelet's left and right bound), made valid: the
// union (Boost.Geometry) of the quadrilaterals L_i L_{i+1} R_{i+1} R_i between consecutive matched points. Bounds
// of unequal point counts are first matched at equal arc-length fractions. A quadrilateral whose opposite sides
// cross (the bounds swap sides, a fold in one bound) is split at the crossing into its two triangles, as shapely's
// make_valid splits a bow-tie; zero-area pieces are dropped. The result is the union's outer rings, largest
// first (holes, which two bounds cannot enclose unless they loop, are filled). Empty when the bounds enclose no
// area. Where `left + reversed right` is already a valid ring this is the same region up to rounding; callers
// use the plain ring then and this only as the repair (RingDefect non-empty). Throws rewam::Error on non-finite
// points or a bound of fewer than 2 points.
[[nodiscard]] std::vector<Polygon> AreaBetweenBounds(const std::vector<Vec2>& left, const std::vector<Vec2>& right,
                                                     const std::string& what = "area between bounds");

}  // namespace rewam
