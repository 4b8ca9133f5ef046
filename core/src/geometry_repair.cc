// AreaBetweenBounds (geometry.h): the repair of lanelet outlines that are not valid polygons, by Boost.Geometry's
// union. It has a translation unit of its own because Boost's overlay code trips GCC's -Wmaybe-uninitialized
// inside Boost's headers (ring_info_helper's envelope, rescale_policy's factor: false positives of the optimiser),
// which -Werror would turn into errors; the warning is off here only.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"

#include <algorithm>
#include <boost/geometry.hpp>
#include <boost/geometry/geometries/point_xy.hpp>
#include <cmath>
#include <optional>

#include "rewam/core/error.h"
#include "rewam/core/geometry.h"

namespace rewam {
namespace bg = boost::geometry;

namespace {
using BgPoint = bg::model::d2::point_xy<double>;
using BgPolygon = bg::model::polygon<BgPoint, false, false>;  // counter-clockwise, open
using BgMulti = bg::model::multi_polygon<BgPolygon>;

// Crossing point of segments a-b and c-d when they properly cross.
std::optional<Vec2> Crossing(const Vec2& a, const Vec2& b, const Vec2& c, const Vec2& d) {
  const Vec2 r = b - a, s = d - c;
  const double den = r.x() * s.y() - r.y() * s.x();
  if (std::abs(den) < 1e-300) return std::nullopt;
  const Vec2 q = c - a;
  const double t = (q.x() * s.y() - q.y() * s.x()) / den, u = (q.x() * r.y() - q.y() * r.x()) / den;
  if (t <= 0 || t >= 1 || u <= 0 || u >= 1) return std::nullopt;
  return a + t * r;
}

void AddPiece(std::vector<Vec2> ring, std::vector<BgMulti>& pieces) {
  if (!RingDefect(ring).empty()) return;  // zero-area or degenerate piece
  const Polygon ccw(std::move(ring));  // counter-clockwise, no repeated vertices
  BgPolygon poly;
  for (const Vec2& p : ccw.Ring()) poly.outer().emplace_back(p.x(), p.y());
  pieces.push_back(BgMulti{poly});
}

std::vector<Vec2> MatchedAt(const std::vector<Vec2>& pts, size_t n) {
  if (pts.size() == n) return pts;
  const Polyline line(pts);
  std::vector<Vec2> out;
  for (size_t i = 0; i < n; ++i)
    out.push_back(line.PointAt(line.Length() * static_cast<double>(i) / static_cast<double>(n - 1)));
  return out;
}
}  // namespace

std::vector<Polygon> AreaBetweenBounds(const std::vector<Vec2>& left_in, const std::vector<Vec2>& right_in,
                                       const std::string& what) {
  if (left_in.size() < 2 || right_in.size() < 2) throw Error(what + ": a bound needs at least 2 points");
  for (const auto* b : {&left_in, &right_in})
    for (const Vec2& p : *b)
      if (!p.allFinite()) throw Error(what + ": a bound point is not finite");
  const size_t n = std::max(left_in.size(), right_in.size());
  const std::vector<Vec2> L = MatchedAt(left_in, n), R = MatchedAt(right_in, n);
  std::vector<BgMulti> pieces;
  for (size_t i = 0; i + 1 < n; ++i) {
    const Vec2 &a = L[i], &b = L[i + 1], &c = R[i + 1], &d = R[i];
    std::vector<Vec2> quad{a, b, c, d};
    if (RingDefect(quad).empty()) {
      AddPiece(quad, pieces);
    } else if (const auto x = Crossing(a, b, c, d)) {  // left step crosses right step: bounds swap sides
      AddPiece({*x, b, c}, pieces);
      AddPiece({*x, d, a}, pieces);
    } else if (const auto y = Crossing(b, c, d, a)) {  // the rungs cross: one bound folds back
      AddPiece({a, b, *y}, pieces);
      AddPiece({*y, c, d}, pieces);
    } else {  // a spike or repeated points: what is left of it as triangles
      AddPiece({a, b, c}, pieces);
      AddPiece({a, c, d}, pieces);
    }
  }
  // Pairwise (cascaded) union: each union merges two pieces of similar size.
  while (pieces.size() > 1) {
    std::vector<BgMulti> next;
    for (size_t i = 0; i + 1 < pieces.size(); i += 2) {
      BgMulti u;
      bg::union_(pieces[i], pieces[i + 1], u);
      next.push_back(std::move(u));
    }
    if (pieces.size() % 2) next.push_back(std::move(pieces.back()));
    pieces = std::move(next);
  }
  std::vector<Polygon> out;
  if (pieces.empty()) return out;
  for (const BgPolygon& p : pieces.front()) {
    std::vector<Vec2> ring;
    for (const BgPoint& q : p.outer()) ring.emplace_back(q.x(), q.y());
    if (RingDefect(ring).empty()) out.emplace_back(std::move(ring), what);
  }
  std::sort(out.begin(), out.end(), [](const Polygon& a, const Polygon& b) { return a.Area() > b.Area(); });
  return out;
}

}  // namespace rewam
