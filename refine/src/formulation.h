// refine/src/formulation.h (internal): the refinement NLP of refiner.h on solvers::Problem, and the kinematic
// helpers (roll-out, enforcer, stopping profile) shared by the refiner and the tests.
#pragma once

#include <Eigen/Core>
#include <array>
#include <string>
#include <vector>

#include "rewam/refine/refiner.h"
#include "rewam/solvers/problem.h"

namespace rewam::refine::internal {

// What the NLP tracks: reference poses at the input's own timestamps in (0, horizon] (options.Horizon(); later
// poses are left out). rewam::Error when fewer than 2 remain.
struct Reference {
  std::vector<double> t;
  std::vector<Pose2> poses;  // headings unwrapped
};
[[nodiscard]] Reference MakeReference(const Trajectory& trajectory, const InitialState& initial,
                                      const RefineOptions& options);
// The reference on the options' grid, t = k step, k = 0..steps (linear interpolation; after the last pose the last
// segment's velocity continues at its heading).
[[nodiscard]] std::vector<Pose2> DenseReference(const Reference& ref, const InitialState& initial,
                                                const RefineOptions& options);

struct Formulation {
  solvers::Problem problem;
  solvers::VariableBlock states;         // s_1..s_K, 5 each
  solvers::VariableBlock controls;       // u_0..u_{K-1}, 2 each
  std::vector<std::string> cost_groups;  // residual-term group names ("position", ...), per term index
  bool shooting = false;                 // single shooting: controls only (states is empty)
  int steps = kSteps;                    // K, the options' grid
  int knot_ratio = 1;  // shooting: steps per control knot (controls linear in time between knots)
  int screened_pairs = 0;  // disc pairs left out by RefineOptions::clearance_screen
  // What each constraint row and variable constrains (RefineDuals; obstacle indices into obstacle_ids).
  std::vector<DualKey> row_keys, variable_keys;
  std::vector<std::string> obstacle_ids;
};
// DualKey::group codes.
enum DualGroup : int {
  kGroupDynamics = 1,
  kGroupRateLimits,
  kGroupStateLimits,  // collocation: lateral accel, yaw rate; shooting: lateral accel, yaw rate, v, steering
  kGroupAccelFit,     // not per step: never shifted
  kGroupDrivable,
  kGroupClearance,
  kGroupPadding,  // unused rows of a shooting clearance chunk: never matched
  kGroupStateVariable,
  kGroupControlVariable,
  kGroupKnotVariable,
};

// Steps per knot for RefineOptions::shooting_knot_interval on the options' grid (0.5 s at 0.1 s -> 5): a whole
// multiple of the step, at most the horizon; rewam::Error naming the field otherwise.
[[nodiscard]] int KnotRatio(const RefineOptions& options);
// Knots of K controls at `ratio` steps per knot: K for ratio 1, else ceil(K / ratio) + 1 (the last knot at or
// after the horizon).
[[nodiscard]] int KnotCount(int steps, int ratio);
// Least-squares knot values (2 per knot: acceleration, steering rate) of K = u.size() controls; exact for ratio 1.
[[nodiscard]] Eigen::VectorXd FitKnots(const std::vector<BicycleControl>& u, int ratio);
// The K controls a solution x of the formulation stands for (knots interpolated for shooting).
[[nodiscard]] std::vector<BicycleControl> SolutionControls(const Formulation& f, const Eigen::VectorXd& x);

// The problem for `ref`, obstacles, map, from `x0_controls` (2K) rolled out as the initial point.
[[nodiscard]] Formulation BuildFormulation(const Reference& ref, const InitialState& initial,
                                           const VehicleParameters& vehicle,
                                           const std::vector<Obstacle>& obstacles, const DrivableField* field,
                                           const std::vector<BicycleControl>& x0,
                                           const RefineOptions& options);

// Single shooting (Ceres): variables are the controls at knots options.shooting_knot_interval apart (0.5 s: 9
// knots, 18 variables; 0.1 s: the 2K controls), linear in time between knots, with their bounds (a convex
// combination of in-bound knots is in bounds); the states are rolled out inside
// the terms (one residual term for every cost, one constraint term each for the limits, the drivable corners
// and every obstacle); the same limits, margins and weights as BuildFormulation.
[[nodiscard]] Formulation BuildShootingFormulation(const Reference& ref, const InitialState& initial,
                                                   const VehicleParameters& vehicle,
                                                   const std::vector<Obstacle>& obstacles,
                                                   const DrivableField* field,
                                                   const std::vector<BicycleControl>& x0,
                                                   const RefineOptions& options);

// Roll-out of controls (RK4 with step dt, the formulation's dynamics): K + 1 states for K = u.size() controls.
[[nodiscard]] std::vector<BicycleState> RollOut(const InitialState& initial, const std::vector<BicycleControl>& u,
                                                double wheel_base, double dt);
// Tracks `dense` (steps + 1 poses on the options' grid) with a pure-pursuit / speed controller whose commands are
// clamped to the margin limits (accel, jerk, yaw rate, lateral accel, yaw accel, steering rate): dynamically
// consistent by construction.
[[nodiscard]] std::vector<BicycleControl> Enforce(const std::vector<Pose2>& dense,
                                                  const InitialState& initial,
                                                  const VehicleParameters& vehicle,
                                                  const RefineOptions& options);
// Brakes to a stop (jerk-limited) and straightens the wheels.
[[nodiscard]] std::vector<BicycleControl> StoppingProfile(const InitialState& initial,
                                                          const VehicleParameters& vehicle,
                                                          const RefineOptions& options);

// Disc cover of a box: n equal discs with centres evenly along its length (offsets in the box frame, from its
// centre) and their radius hypot(l / 2n, w / 2). n is the smallest count whose discs stick out of the box's
// long sides by at most kDiscExcess (3 for a car, 7 for a 12 m truck, whose 3 discs would stick out 1.1 m and
// fill the next lane), at most kMaxDiscs; a point (pedestrian) is one disc of radius max(l, w) / 2.
constexpr int kMaxDiscs = 12;
constexpr double kDiscExcess = 0.3;  // m
struct Discs {
  std::vector<double> offsets;
  double radius = 0.0;
};
[[nodiscard]] Discs DiscCover(double length, double width, bool point);

}  // namespace rewam::refine::internal
