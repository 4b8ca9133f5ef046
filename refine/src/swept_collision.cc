// Contact of two boxes moving over one interval (swept_collision.h), by conservative advancement on separating axes.
//
// Why not FCL (libfcl-dev 0.7.0 on Debian 12; issue 26 asked for fcl::continuousCollide): a probe against a
// brute-force reference (the same motion at 4000 sub-steps, exact separating axes in the plane) found three faults
// that each miss real contacts:
//   - InterpMotion(tf1, tf2, O), the constructor with a reference point, stores O but never computes the velocities:
//     every contact was missed (27 of 27);
//   - CCDC_CONSERVATIVE_ADVANCEMENT, the only CCD solver FCL 0.7 has for shape pairs (CCDC_NAIVE tests discrete
//     instants only, CCDC_RAY_SHOOTING is an empty branch, CCDC_POLYNOMIAL_SOLVER takes meshes only), steps by
//     distance / motion bound; when the boxes only translate the bound is exact, so a step can land on exactly
//     touching boxes, where GJK returns distance 0 with both closest points equal: the direction is then 0, so is
//     the bound, and FCL's leaf test (bound <= distance) jumps to the interval's end, "no contact". A car crossing
//     the ego's path 0.3 m deep between two samples (tests/refine/swept_collision_test.cc) was missed this way for
//     a pose 7e-15 m off the round number that it found;
//   - GST_INDEP's GJK returned wrong box-box distances (too large, by up to 0.73 m) for 33 of 230,618 separated
//     pairs, and its CCD missed 1 of 680 contacts (5 cm deep). GST_LIBCCD was exact in the plane (boxes of equal
//     height), wrong for 16% of the pairs once the heights differ.
// So the check is written here, with FCL's scheme but sound for boxes in the plane:
//   at s (from 0), take the separating axis n of the two boxes with the largest gap g (the four edge normals; boxes
//   are disjoint iff some g > 0, and g >= distance / sqrt(2) for rectangles). All of box a lies on one side of a slab
//   of width g normal to n, all of b on the other. Over [s, s + ds] a point of a box moves along n by at most
//   (v . n + w rho) ds: v the reference point's velocity (per unit s), w = |dh| the turn, rho the largest distance
//   of the box's points from the reference point (rotating by w ds moves a point at distance r by at most r w ds).
//   So with mu = (v_a - v_b) . n + w_a rho_a + w_b rho_b (n from a to b) the boxes cannot touch before
//   ds = g / mu: advance by it. Stop: mu <= 0 (they separate along n for the rest of the interval) or s >= 1: no
//   contact; g <= kTouch: contact at s. A pure translation lands on the contact in one step; with a turn the steps
//   shrink geometrically. An undecided run (kMaxSteps) counts as a contact, so that it never clears a trajectory.
#include "swept_collision.h"

#include <algorithm>
#include <array>
#include <cmath>

#include "rewam/core/angles.h"

namespace rewam::refine::internal {
namespace {

constexpr double kTouch = 1e-6;  // m: a largest separating gap this small is a contact (distance <= 1.5e-6 m)
constexpr int kMaxSteps = 10000;

double HalfDiagonal(const SweptBox& b) { return 0.5 * std::hypot(b.length, b.width); }

Vec2 Centre(const Pose2& reference, double offset) {
  return {reference.x + offset * std::cos(reference.heading), reference.y + offset * std::sin(reference.heading)};
}

struct Placed {
  Vec2 centre, axis_x, axis_y;  // the box's centre and unit axes along / across its heading
  double hl, hw;                // half length, half width
};

Placed Place(const SweptBox& b, double s, double turn) {
  const Pose2 r(b.from.x + s * (b.to.x - b.from.x), b.from.y + s * (b.to.y - b.from.y), b.from.heading + s * turn);
  const Vec2 ax(std::cos(r.heading), std::sin(r.heading));
  return {Centre(r, b.offset), ax, Vec2(-ax.y(), ax.x()), 0.5 * b.length, 0.5 * b.width};
}

double Radius(const Placed& p, const Vec2& n) {
  return p.hl * std::abs(p.axis_x.dot(n)) + p.hw * std::abs(p.axis_y.dot(n));
}

// The largest separating gap over the four edge normals and its axis, oriented from a to b.
double LargestGap(const Placed& a, const Placed& b, Vec2* n) {
  double best = -1e300;
  const Vec2 d = b.centre - a.centre;
  for (const Vec2& axis : {a.axis_x, a.axis_y, b.axis_x, b.axis_y}) {
    const double along = d.dot(axis);
    const double gap = std::abs(along) - Radius(a, axis) - Radius(b, axis);
    if (gap > best) {
      best = gap;
      *n = along >= 0.0 ? axis : Vec2(-axis);
    }
  }
  return best;
}

}  // namespace

bool SweptBoxesMayMeet(const SweptBox& a, const SweptBox& b) {
  const Vec2 d0 = Centre(a.from, a.offset) - Centre(b.from, b.offset);
  const Vec2 d1 = Centre(a.to, a.offset) - Centre(b.to, b.offset);
  const Vec2 dd = d1 - d0;
  const double len2 = dd.squaredNorm();
  const double s = len2 > 0.0 ? std::clamp(-d0.dot(dd) / len2, 0.0, 1.0) : 0.0;
  const double closest = (d0 + s * dd).norm();
  const double turn_a = AngleDiff(a.to.heading, a.from.heading), turn_b = AngleDiff(b.to.heading, b.from.heading);
  const double reach = HalfDiagonal(a) + HalfDiagonal(b) + std::abs(a.offset) * turn_a * turn_a / 8.0 +
                       std::abs(b.offset) * turn_b * turn_b / 8.0;
  return closest <= reach + 1e-9;
}

bool SweptBoxesMeet(const SweptBox& a, const SweptBox& b, double* contact) {
  const double turn_a = AngleDiff(a.to.heading, a.from.heading), turn_b = AngleDiff(b.to.heading, b.from.heading);
  const Vec2 v_a = a.to.Position() - a.from.Position(), v_b = b.to.Position() - b.from.Position();
  const double spin = std::abs(turn_a) * std::hypot(std::abs(a.offset) + 0.5 * a.length, 0.5 * a.width) +
                      std::abs(turn_b) * std::hypot(std::abs(b.offset) + 0.5 * b.length, 0.5 * b.width);
  double s = 0.0;
  for (int step = 0; step < kMaxSteps; ++step) {
    Vec2 n = Vec2::Zero();
    const double gap = LargestGap(Place(a, s, turn_a), Place(b, s, turn_b), &n);
    if (gap <= kTouch) {
      if (contact != nullptr) *contact = s;
      return true;
    }
    const double mu = (v_a - v_b).dot(n) + spin;
    if (mu <= 0.0) return false;
    s += gap / mu;
    if (s >= 1.0) return false;
  }
  if (contact != nullptr) *contact = s;
  return true;
}

}  // namespace rewam::refine::internal
