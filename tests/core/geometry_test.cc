#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "rewam/core/angles.h"
#include "rewam/core/error.h"
#include "rewam/core/geometry.h"

namespace rewam {
namespace {

TEST(Angles, WrapIsInHalfOpenRange) {
  EXPECT_DOUBLE_EQ(WrapAngle(kPi), kPi);
  EXPECT_DOUBLE_EQ(WrapAngle(-kPi), kPi);
  EXPECT_NEAR(WrapAngle(3 * kPi), kPi, 1e-12);
  EXPECT_NEAR(WrapAngle(0.5 + 4 * kPi), 0.5, 1e-12);
  EXPECT_NEAR(WrapAngle(-0.5 - 4 * kPi), -0.5, 1e-12);
  EXPECT_NEAR(AngleDiff(kPi - 0.1, -kPi + 0.1), -0.2, 1e-12);
}

TEST(Angles, UnwrapRemovesJumps) {
  const std::vector<double> wrapped{3.0, -3.0, -2.5, 3.1};
  const auto u = UnwrapAngles(wrapped);
  ASSERT_EQ(u.size(), 4u);
  EXPECT_NEAR(u[1], -3.0 + kTwoPi, 1e-12);
  EXPECT_NEAR(u[2], -2.5 + kTwoPi, 1e-12);
  EXPECT_NEAR(u[3], 3.1, 1e-12);  // back down: -2.5+2pi=3.78 -> 3.1 is a step of -0.68
  const auto p = UnwrapPhase(wrapped);
  EXPECT_NEAR(p[1], -3.0 + kTwoPi, 1e-12);
}

TEST(Pose2, ComposeAndInverse) {
  const Pose2 a(1.0, 2.0, 0.7), b(-3.0, 0.5, -2.9);
  const Pose2 ab = Compose(a, b);
  const Pose2 back = a.ToLocal(ab);
  EXPECT_NEAR(back.x, b.x, 1e-12);
  EXPECT_NEAR(back.y, b.y, 1e-12);
  EXPECT_NEAR(back.heading, b.heading, 1e-12);
  const Pose2 id = Compose(a, a.Inverse());
  EXPECT_NEAR(id.x, 0, 1e-12);
  EXPECT_NEAR(id.y, 0, 1e-12);
  EXPECT_NEAR(id.heading, 0, 1e-12);
  const Vec2 p(4.0, -1.0);
  EXPECT_NEAR((a.PointToGlobal(a.PointToLocal(p)) - p).norm(), 0, 1e-12);
}

TEST(OrientedBox, CornersInNavsimOrder) {
  const OrientedBox box{{0, 0, kPi / 2}, 4.0, 2.0};
  const auto c = box.Corners();  // heading +y: front is +y, left is -x
  EXPECT_NEAR(c[0].x(), -1, 1e-12);
  EXPECT_NEAR(c[0].y(), 2, 1e-12);  // FL
  EXPECT_NEAR(c[1].x(), -1, 1e-12);
  EXPECT_NEAR(c[1].y(), -2, 1e-12);  // RL
  EXPECT_NEAR(c[2].x(), 1, 1e-12);
  EXPECT_NEAR(c[2].y(), -2, 1e-12);  // RR
  EXPECT_NEAR(c[3].x(), 1, 1e-12);
  EXPECT_NEAR(c[3].y(), 2, 1e-12);  // FR
}

TEST(Polyline, ArcLengthProjectionResampling) {
  const Polyline line({{0, 0}, {10, 0}, {10, 10}});
  EXPECT_DOUBLE_EQ(line.Length(), 20.0);
  const auto pr = line.Project({5, 2});
  EXPECT_DOUBLE_EQ(pr.s, 5.0);
  EXPECT_DOUBLE_EQ(pr.lateral, 2.0);  // left of +x
  const auto pr2 = line.Project({12, 5});
  EXPECT_DOUBLE_EQ(pr2.s, 15.0);
  EXPECT_DOUBLE_EQ(pr2.lateral, -2.0);  // right of +y
  EXPECT_DOUBLE_EQ(line.Project({-3, 0}).s, 0.0);
  const Vec2 mid = line.PointAt(12.5);
  EXPECT_DOUBLE_EQ(mid.x(), 10.0);
  EXPECT_DOUBLE_EQ(mid.y(), 2.5);
  EXPECT_NEAR(line.HeadingAt(15), kPi / 2, 1e-12);
  const Polyline r = line.Resampled(3.0);
  ASSERT_EQ(r.Size(), 8u);  // 0,3,...,18 and the end point 20
  EXPECT_DOUBLE_EQ(r.Points()[4].x(), 10.0);  // s = 12 lies on the second segment
  EXPECT_DOUBLE_EQ(r.Points()[4].y(), 2.0);
  EXPECT_DOUBLE_EQ(r.Points().back().y(), 10.0);
  EXPECT_THROW(Polyline({{0, 0}, {NAN, 1}}), Error);
}

TEST(Polygon, ShapelySemantics) {
  const Polygon sq({{0, 0}, {0, 2}, {2, 2}, {2, 0}});  // clockwise input is accepted
  EXPECT_DOUBLE_EQ(sq.Area(), 4.0);
  EXPECT_TRUE(sq.Contains({1, 1}));
  EXPECT_FALSE(sq.Contains({0, 1}));  // boundary is outside, as shapely `contains`
  EXPECT_TRUE(sq.Covers({0, 1}));
  EXPECT_FALSE(sq.Contains({3, 1}));
  EXPECT_DOUBLE_EQ(sq.SignedDistance({1, 1}), -1.0);
  EXPECT_DOUBLE_EQ(sq.SignedDistance({3, 1}), 1.0);
  const Polygon touching({{2, 0}, {4, 0}, {4, 2}, {2, 2}});
  EXPECT_TRUE(sq.Intersects(touching));
  const Polygon far({{5, 5}, {6, 5}, {6, 6}});
  EXPECT_FALSE(sq.Intersects(far));
  const Polygon inner({{0.5, 0.5}, {1.5, 0.5}, {1.5, 1.5}});
  EXPECT_TRUE(sq.Intersects(inner));
  EXPECT_TRUE(sq.Intersects(Vec2(-1, 1), Vec2(3, 1)));
  EXPECT_FALSE(sq.Intersects(Vec2(-1, 3), Vec2(3, 3)));
}

// Contains and Covers answer from the edges whose x-range is near the point (rings of 16 vertices or more); they
// must give what Boost.Geometry gives over every edge, also for points on edges, on vertices, at a vertex's x and
// on the slab borders.
TEST(Polygon, EdgeIndexGivesBoostsAnswerEverywhere) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  // A curved lane (two offset polylines, 2 x 60 vertices), a star (its x-slabs hold both sides) and a comb.
  std::vector<std::vector<Vec2>> rings;
  {
    std::vector<Vec2> left, right;
    for (int i = 0; i <= 59; ++i) {
      const double s = 3.0 * i, c = 0.002 * s * s;
      left.emplace_back(1000.0 + s, -500.0 + c + 1.75);
      right.emplace_back(1000.0 + s, -500.0 + c - 1.75);
    }
    std::vector<Vec2> ring(right.begin(), right.end());
    ring.insert(ring.end(), left.rbegin(), left.rend());
    rings.push_back(ring);
  }
  {
    std::vector<Vec2> star;
    for (int i = 0; i < 40; ++i) {
      const double a = 2.0 * kPi * i / 40.0, r = i % 2 == 0 ? 10.0 : 4.0;
      star.emplace_back(r * std::cos(a), r * std::sin(a));
    }
    rings.push_back(star);
  }
  {
    std::vector<Vec2> comb = {{0, 0}, {20, 0}};  // ten teeth 1 m wide, 1 m apart, on a 1 m back
    for (int t = 9; t >= 0; --t) {
      comb.emplace_back(2.0 * t + 2.0, 5.0);
      comb.emplace_back(2.0 * t + 1.0, 5.0);
      comb.emplace_back(2.0 * t + 1.0, 1.0);
      comb.emplace_back(2.0 * t, 1.0);
    }
    rings.push_back(comb);
  }
  for (std::size_t r = 0; r < rings.size(); ++r) {
    SCOPED_TRACE("ring " + std::to_string(r));
    const Polygon poly(rings[r]);
    const std::vector<Vec2>& ring = poly.Ring();
    ASSERT_GE(ring.size(), 16u);
    std::vector<Vec2> probes;
    const Eigen::AlignedBox2d b = poly.Bounds();
    for (int k = 0; k < 4000; ++k) {
      probes.emplace_back(b.min().x() + u(rng) * b.sizes().x(), b.min().y() + u(rng) * b.sizes().y());
    }
    for (std::size_t i = 0; i < ring.size(); ++i) {
      const Vec2& a = ring[i];
      const Vec2& c = ring[(i + 1) % ring.size()];
      probes.push_back(a);                                    // a vertex
      probes.push_back(0.5 * (a + c));                        // an edge's midpoint
      probes.emplace_back(a.x(), b.min().y() + u(rng) * b.sizes().y());  // a vertex's x
      probes.emplace_back(std::nextafter(a.x(), 1e9), a.y() + 1e-7);
    }
    for (int k = 0; k <= 64; ++k) {  // every slab border
      probes.emplace_back(b.min().x() + b.sizes().x() * k / 64.0, b.center().y());
    }
    int inside = 0, boundary = 0;
    for (const Vec2& p : probes) {
      const int ref = PointInRingAllEdges(ring, p);
      const bool in_box = b.contains(p);
      inside += ref == 1 ? 1 : 0;
      boundary += ref == 0 ? 1 : 0;
      EXPECT_EQ(poly.Contains(p), in_box && ref == 1) << p.transpose();
      EXPECT_EQ(poly.Covers(p), in_box && ref >= 0) << p.transpose();
    }
    EXPECT_GT(inside, 100);
    EXPECT_GE(boundary, static_cast<int>(ring.size()));  // the vertices and midpoints at least
  }
}

TEST(Polygon, DegenerateRingsAreRefused) {
  EXPECT_THROW(Polygon({{0, 0}, {1, 1}}), Error);                          // too few vertices
  EXPECT_THROW(Polygon({{0, 0}, {1, 1}, {2, 2}}), Error);                  // zero area
  EXPECT_THROW(Polygon({{0, 0}, {2, 2}, {2, 0}, {0, 2}}), Error);          // symmetric bow tie (zero area)
  EXPECT_THROW(Polygon({{0, 0}, {3, 3}, {3, 0}, {0, 1}}), Error);          // bow tie
  EXPECT_THROW(Polygon({{0, 0}, {1, 0}, {NAN, 1}}), Error);                // NaN
  EXPECT_EQ(RingDefect({{0, 0}, {1e300, 0}, {0, 1e300}}), "vertex 1 has a coordinate beyond 1e9");  // overflow
  EXPECT_EQ(RingDefect({{0, 0}, {9.2e18, 0}, {0, 9.2e18}}), "vertex 1 has a coordinate beyond 1e9");
  try {
    Polygon({{0, 0}, {3, 3}, {3, 0}, {0, 1}}, "map.areas[3].polygon");
    FAIL();
  } catch (const Error& e) {
    SCOPED_TRACE(e.what());
    EXPECT_NE(std::string(e.what()).find("map.areas[3].polygon"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("self-intersecting"), std::string::npos);
  }
}

double TotalArea(const std::vector<Polygon>& pieces) {
  double a = 0;
  for (const auto& p : pieces) {
    EXPECT_EQ(RingDefect(p.Ring()), "");
    a += p.Area();
  }
  return a;
}

TEST(AreaBetweenBounds, IsTheOutlineWhereTheOutlineIsValid) {
  const std::vector<Vec2> left{{0, 2}, {4, 2.5}, {9, 2}}, right{{0, 0}, {4, 0.5}, {9, 0}};
  std::vector<Vec2> ring = left;
  ring.insert(ring.end(), right.rbegin(), right.rend());
  const auto pieces = AreaBetweenBounds(left, right);
  ASSERT_EQ(pieces.size(), 1u);
  EXPECT_NEAR(pieces[0].Area(), Polygon(ring).Area(), 1e-9);
  // Unequal point counts are matched at equal arc-length fractions: the same straight strip.
  const auto strip = AreaBetweenBounds({{0, 1}, {5, 1}, {10, 1}}, {{0, 0}, {10, 0}});
  EXPECT_NEAR(TotalArea(strip), 10.0, 1e-9);
}

TEST(AreaBetweenBounds, BoundsThatSwapSidesGiveTwoTriangles) {
  // The bounds cross at (5, 0): the outline is a bow tie; its valid area is two triangles of 5 m^2 each.
  const auto pieces = AreaBetweenBounds({{0, 1}, {10, -1}}, {{0, -1}, {10, 1}});
  ASSERT_EQ(pieces.size(), 2u);
  EXPECT_NEAR(pieces[0].Area(), 5.0, 1e-9);
  EXPECT_NEAR(pieces[1].Area(), 5.0, 1e-9);
  EXPECT_NE(RingDefect({{0, 1}, {10, -1}, {10, 1}, {0, -1}}), "");
}

TEST(AreaBetweenBounds, AFoldedBoundIsRepairedToTheUnionOfItsSteps) {
  // The bounds run 10 m forward, then fold back 4 m: the outline crosses itself; the area is the 10 x 1 strip.
  const std::vector<Vec2> left{{0, 1}, {10, 1}, {6, 1.0001}}, right{{0, 0}, {10, 0}, {6, 0.0001}};
  std::vector<Vec2> ring = left;
  ring.insert(ring.end(), right.rbegin(), right.rend());
  EXPECT_NE(RingDefect(ring), "");
  const auto pieces = AreaBetweenBounds(left, right);
  EXPECT_NEAR(TotalArea(pieces), 10.0, 1e-3);
  EXPECT_TRUE(pieces.front().Covers({8, 0.5}));
}

TEST(AreaBetweenBounds, NothingToRepairAndBadInput) {
  EXPECT_TRUE(AreaBetweenBounds({{0, 0}, {10, 0}}, {{0, 0}, {10, 0}}).empty());  // coincident bounds
  EXPECT_THROW((void)AreaBetweenBounds({{0, 0}}, {{0, 1}, {1, 1}}), Error);
  EXPECT_THROW((void)AreaBetweenBounds({{0, 0}, {NAN, 0}}, {{0, 1}, {1, 1}}), Error);
}

}  // namespace
}  // namespace rewam
