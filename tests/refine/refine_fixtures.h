// Small inputs the refiner tests share: 8 NAVSIM poses from a position function, an initial state at a speed, a
// straight corridor of drivable area from x = -30 to 150 m, and a junction turn.
#pragma once

#include <Eigen/Geometry>
#include <cmath>
#include <functional>
#include <utility>
#include <vector>

#include "rewam/refine/drivable_field.h"
#include "rewam/refine/refiner.h"

namespace rewam::refine::fixtures {

// Trajectory of 8 NAVSIM poses (t = 0.5 .. 4 s) from a position function of time, heading along the motion; `jitter`
// (optional) adds to the heading of pose i (1..8).
inline Trajectory NavsimFrom(const std::function<Vec2(double)>& p, const std::function<double(int)>& jitter = nullptr) {
  std::vector<TrajectoryPoint> pts;
  for (int i = 1; i <= 8; ++i) {
    const double t = 0.5 * i;
    const Vec2 a = p(t - 0.05), b = p(t + 0.05), c = p(t);
    const double dh = jitter ? jitter(i) : 0.0;
    pts.push_back({t, {c.x(), c.y(), std::atan2(b.y() - a.y(), b.x() - a.x()) + dh}});
  }
  return Trajectory(std::move(pts));
}

// At the origin, heading along x, at speed v (m/s).
inline InitialState Start(double v) {
  InitialState s;
  s.speed = v;
  return s;
}

// Drivable area y in [y_min, y_max] for x in [-30, 150] m, its field at 0.25 m.
inline SceneContext Corridor(double y_min, double y_max) {
  SceneContext c;
  c.map.drivable.push_back(Polygon({{-30, y_min}, {150, y_min}, {150, y_max}, {-30, y_max}}));
  const Eigen::AlignedBox2d b(Vec2(-30, y_min), Vec2(150, y_max));
  c.field = DrivableField::Build(c.map.drivable, b, 0.25, 5.0);
  return c;
}

// 8 m/s straight along y = 0 through a car parked at x = 24 m, 0.8 m to the left.
inline RefineInput StraightPastAParkedCar() {
  RefineInput in;
  in.initial = Start(8.0);
  in.trajectory = NavsimFrom([](double t) { return Vec2(8 * t, 0.0); });
  Obstacle parked;
  parked.id = "parked";
  parked.length = 4.5;
  parked.width = 1.9;
  parked.center = Trajectory({{0.0, {24.0, 0.8, 0.0}}, {5.0, {24.0, 0.8, 0.0}}});
  in.obstacles.push_back(parked);
  return in;
}

// An ego plan through the junction of syn-four_way-3003-0000010 (SceneGenerator seed 3003, scene 10) whose metric
// simulation leaves the road: the case of the deeper drivable retry.
inline Trajectory JunctionTurn() {
  return Trajectory::FromPoses({{2.6793, 0.0002, -0.0003},
                                {5.2480, 0.0008, -0.0007},
                                {7.9311, 0.0030, -0.0126},
                                {10.7974, -0.0275, -0.0328},
                                {13.5059, -0.0397, -0.1460},
                                {17.0461, -0.4322, -0.1150},
                                {20.6269, -0.6944, -0.1800},
                                {24.8792, -1.9719, -0.1656}},
                               0.5, 0.5);
}

}  // namespace rewam::refine::fixtures
