// refine/src/swept_collision.h: do two oriented boxes touch while they move between two samples? (Verify's
// collision check between its 0.1 s samples; internal to rewam::refine.)
//
// Motion over one interval, s in [0, 1] (what Trajectory::PoseAt gives between two poses): a box's reference point
// moves on the straight line from `from` to `to`, its heading turns at the constant rate AngleDiff(to, from) (the
// shorter way), and its centre is `offset` ahead of the reference point along the heading. A vehicle ego's poses are
// its rear axle (offset = VehicleParameters::RearAxleToCenter()); obstacles' trajectories and a pedestrian ego's
// poses are box centres (offset 0). Both boxes move on the same clock s.
#pragma once

#include "rewam/core/geometry.h"

namespace rewam::refine::internal {

struct SweptBox {
  Pose2 from, to;
  double length = 0.0, width = 0.0;
  double offset = 0.0;  // m, centre ahead of the reference point
};

// A cheap bound, false only when the boxes cannot touch during the interval. Each box lies within its half-diagonal
// of its centre; a centre c(s) = r(s) + offset u(h(s)) leaves the straight line between its end positions by at most
// |offset| dh^2 / 8 (the interpolation error of u(h), |u''| = 1, over an angle dh); the difference of the two
// straight-line centres is linear in s, so its smallest norm over [0, 1] is exact. False when that norm exceeds the
// sum of the half-diagonals and the two deviations.
[[nodiscard]] bool SweptBoxesMayMeet(const SweptBox& a, const SweptBox& b);

// True when the boxes touch (closed sets; closer than about 1.5e-6 m counts) at some s in [0, 1]; *contact (when
// given) is then the first such s. Conservative advancement on separating axes: never skips a contact (the .cc
// proves the step; it also says why this is not FCL's continuousCollide).
[[nodiscard]] bool SweptBoxesMeet(const SweptBox& a, const SweptBox& b, double* contact = nullptr);

}  // namespace rewam::refine::internal
