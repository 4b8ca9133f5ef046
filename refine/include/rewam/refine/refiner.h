// rewam/refine/refiner.h: the solver-backed trajectory refiner (spec: refiner.md).
//
// Problem (one trajectory; written once on solvers::Problem and handed to every backend):
//   grid      dt = RefineOptions::step, K = RefineOptions::steps (horizon T = K dt; NAVSIM's 0.1 s x 40 = 4 s by
//             default); state s_k = (x, y, h, v, delta) at the rear axle at t = k dt, k = 0..K, s_0 fixed
//             (the initial state); control u_k = (a_k, delta_dot_k) held over [k, k+1] (acceleration and
//             steering rate; the jerk is the difference of consecutive accelerations, a_{-1} = the initial
//             acceleration).
//   dynamics  s_{k+1} = RK4(s_k, u_k) of the kinematic bicycle x' = v cos h, y' = v sin h, h' = v tan(delta)
//   / L,
//             v' = a, delta' = delta_dot; two formulations of the same problem (RefineOptions::formulation),
//             either one on every backend:
//             collocation  the states s_1..s_K (5 each, bounds v >= 0, |delta| <= m max_steering) and the K
//                          controls are the variables (7K: 280 on NAVSIM's grid), the dynamics 5K equality
//                          constraints, every other row on the states and controls of its own steps (banded);
//             shooting     the controls at knots shooting_knot_interval apart are the only variables (below,
//                          under "ceres"), the states rolled out from s_0 inside the terms (the dynamics hold
//                          exactly), so every row depends on every knot before it (dense), and v >= 0, |delta|
//                          bounds become rows;
//             auto (the default) is shooting for ceres and collocation for the other backends. Ipopt handles
//             the rows natively, NLopt by SLSQP or AUGLAG, Ceres by its augmented-Lagrangian penalty (below; on
//             collocation the dynamics equalities too, so its states match the roll-out to the constraint
//             tolerance).
//   limits    (m = options.margin, default 0.9, times each bound of refiner.md section 2)
//             bounds:   a in [-4.05 m, 2.40 m], |delta_dot| <= steering_rate_limit, |delta| <= m
//             max_steering, v >= 0 rows:     |v^2 tan(delta) / L| <= 4.89 m              (lateral
//             acceleration)
//                       |v tan(delta) / L| <= 0.95 m                (yaw rate)
//                       |(a_k - a_{k-1}) / dt| <= 4.13 m            (longitudinal jerk)
//                       |(a tan(delta) + v delta_dot / cos^2(delta)) / L| <= 1.93 m          (yaw
//                       acceleration) j_lon^2 + j_lat^2 <= (8.37 m)^2, j_lat = (2 v a tan(delta) + v^2
//                       delta_dot / cos^2) / L
//                       (|d|a|/dt| <= |da/dt|, so this bounds NAVSIM's jerk of the acceleration magnitude)
//   drivable  depth(corner) >= drivable_margin for the 4 footprint corners at every step, depth from the
//   scene's
//             DrivableField (drivable_field.h; smooth, built once per scene). When the initial footprint is
//             already shallower than the margin, the bound is lowered to (initial depth - 0.05 m) so the
//             problem stays posed.
//   accel fit NAVSIM's comfort check fits one quadratic to the K + 1 longitudinal accelerations (SG(K + 1, 2); 41
//             on NAVSIM's grid); its values at steps 0, K / 2 (integer division) and K are bounded like a (three
//             dense linear rows in the K accelerations, solvers' AddLinearConstraint: no Hessian entries, so the
//             problem stays banded).
//   agents    |c_i - o_j|^2 >= (r_i + r_j + clearance_margin)^2 between the discs covering the ego box and those
//             covering each obstacle box at the same time: n equal discs along a box's length, radius
//             hypot(l / 2n, w / 2), n the fewest that stick out of its sides by at most 0.3 m (3 for a car, 7
//             for a 12 m truck; a pedestrian is one disc of radius max(l, w) / 2), for obstacles within 15 m
//             of the input at that time and not already overlapping at t = 0, and of their pairs only those
//             within clearance_screen (3 m) of the bound at the input's pose (again with every pair when the
//             result collides). Checked exactly on oriented boxes afterwards.
//   cost      sum of 1/2 r^2 with residuals (weights in RefineWeights):
//             position  w_position (p(t_i) - p_in(t_i)) at the input's own timestamps (p(t) linear between
//             steps), heading   w_heading (h(t_i) - h_in(t_i)) (input headings unwrapped), progress
//             w_progress max(0, -(p_K - p_in(T)) . dir_in(T)) (no shortening to buy comfort), lead
//             w_lead max(0, (p(t_i) - p_in(t_i)) . dir_in(t_i)) at the input's timestamps (not running ahead of
//             the sample: a plan that cannot brake as abruptly as its input brakes earlier), smoothness
//             w_accel a_k, w_jerk (a_k - a_{k-1})/dt, w_steering_rate delta_dot_k, w_yaw_accel yaw_accel_k.
//   initial   the input passed through the kinematic enforcer (below), dynamically consistent and within
//   limits.
// Backends (by name; each solves the formulation RefineOptions::formulation names, auto: the one in brackets):
// "ipopt" (collocation; exact sparse Jacobian; Gauss-Newton Hessian, adaptive barrier update and Eigen's
// LDL^T as its linear solver by default: RefinerSolverDefaults, docs/solvers.md; the Gauss-Newton Hessian, sum of
// J_r^T J_r over the residual terms, leaves out the constraints' curvature, which on collocation is each row's own
// step's and on shooting that of the whole roll-out), "nlopt-slsqp", "nlopt-auglag"
// (collocation; L-BFGS inside),
//   "ceres" (single shooting: the variables are the controls at knots shooting_knot_interval apart, r = interval /
//   dt steps per knot, K knots for r = 1 and ceil(K / r) + 1 otherwise (the last at or after the horizon); 0.5 s by
//   default = 9 knots x (a, delta_dot) = 18 variables, the controls linear in time between knots (a move-
//   blocking restriction of the dt controls; interval = dt frees all 2K), with their bounds; states, limits,
//   corners and clearance stay at every step; every limit, corner and clearance row enters an augmented-
//   Lagrangian penalty residual (4 rows per residual, solvers/ CeresOptions), mu raised by solvers/ until the
//   tolerance is met; one roll-out per evaluation is shared by the terms; on NAVSIM's grid with 0.1 or 0.5 s knots
//   the terms' sizes are fixed at compile time, on any other grid they are run-time sizes (solvers'
//   DynamicAutoDiffTerm: the same values and derivatives, slower per evaluation, the cost growing as knots x K);
//   the shooting problem is the same whichever backend solves it), and "smooth", the non-optimising baseline
//   (it ignores RefineOptions::formulation): Savitzky-Golay (window 7, order 2; eval/savgol.h) on the input
//   resampled on the grid, then the kinematic enforcer (which clamps to the limits).
// The output is always the roll-out of the returned controls from s_0 (so it is exactly the bicycle model); the
// dynamics check re-integrates the returned controls and compares them with the returned poses, and the largest gap
// between the solver's own states and the roll-out (non-convergence of a collocation solve) is reported in
// solver_message: the roll-out, not the solver's states, is what every other check verifies.
// Verification (independent of the backend: the backend's controls are re-integrated here), on the K + 1 poses of
// the grid (41 at 0.1 s on NAVSIM's),
//   - hard limits against the full bounds (not the margin) plus limit_tolerance. For a model trajectory
//   (refined,
//     enforced, stopping) on the roll-out's own states and controls, exactly as the problem defines them
//     (a_k, (a_k - a_{k-1})/dt, v^2 tan(delta)/L, ...); for the input (no model) by finite differences of the
//     poses (speed at mid-steps along the heading, the velocity at t = 0 the initial state's; lon / lat accel the
//     velocity vector's change along / across the heading, so a plan that does not start at the initial speed or
//     moves sideways fails them; yaw rate from unwrapped headings, jerk = d/dt |(a_lon, a_lat)|);
//   - NAVSIM comfort (eval/comfort.h, the evaluator's own code) twice: "direct" on the K + 1 states at dt (ax =
//     lon accel, ay = 0 as NAVSIM's own bicycle propagation sets it; the lateral limit is the hard-limit check
//     above: NAVSIM's SG(41, 2) fit of ay overshoots pointwise bounds at the ends; its filter windows are in
//     samples, min(window, K + 1), so off NAVSIM's grid it is NAVSIM's filters applied to that grid), and
//     "metric" as the PDMS does it (the 0.5 s poses -> ResampleLikeNavsim -> LQR tracker + bicycle -> comfort;
//     ego only; on NAVSIM's grid only, below). Both count in the status: the metric check is what the score sees;
//   - drivable area by corners (exact: eval::DrivableMap::InDrivable, as DAC), collisions by oriented boxes
//     (exact: eval::BoxesIntersect on the boxes at every step from t = 0, an obstacle already overlapping at
//     t = 0 included: the score counts it; an obstacle only at the times its trajectory covers); the same two on
//     the metric's simulation of the plan (samples only, as the score; NAVSIM's grid only);
//   - collisions between the samples (RefineOptions::swept_collision): over each step [t_k, t_k+1] the ego's box and
//     each obstacle's move as their trajectories interpolate (reference point linear: the rear axle, or a box's
//     centre; heading linear the shorter way; an obstacle's own knots inside the step split it), and a contact at
//     any instant (closed boxes, within 1.5e-6 m) when neither end sample overlaps is one more collision step, at
//     t_k, `where` "agent '<id>' between samples". Decided by conservative advancement on separating axes
//     (refine/src/swept_collision.h): with g the largest separating gap over the four edge normals n and
//     mu = (v_ego - v_obs) . n + sum |dh| rho (v a reference point's displacement over the step, dh its turn, rho
//     the farthest box point from it), no contact within g / mu of the step; steps the cheap bound rules out (the
//     centres' closest approach, exact for straight-line centres, against the half-diagonals plus each turning
//     centre's deviation |offset| dh^2 / 8) are not advanced. A bicycle roll-out's rear axle leaves the chord
//     between two samples by at most a_lat dt^2 / 8.
// Other grids (RefineOptions::NavsimGrid() false: steps != 40 or step != 0.1 s). The NLP above, the hard limits,
// the direct comfort check, the drivable area and the collisions (at and between the samples) are made on the
// options' grid with the options'
// limits; the metric pipeline (NAVSIM's 8 poses at 0.5 s, ResampleLikeNavsim, LQR tracker, 41 states at 0.1 s)
// exists for NAVSIM's 4 s only and is not run: metric_computed is false, MetricHolds() is vacuously true, and
// `feasible` means the checks that were made (hard limits, dynamics, direct comfort, drivable area and collisions
// of the trajectory) hold; the metric-comfort and metric-drivable re-solves below do not happen. GuardWithMetric
// scores the 8 NAVSIM poses of the input and of `resampled` with the PDMS whatever the grid: it applies to a NAVSIM
// input on a grid whose horizon covers its 4 s (resampled holds its 8 poses).
// Input times (any grid): the poses at t in (0, T] are tracked (at least 2 of them, else rewam::Error naming the
// horizon); poses after T are left out (resampled then holds only those within the horizon); when the last pose is
// before T the reference goes on from it at the last segment's velocity and heading (so a 4 s NAVSIM plan on an 8 s
// grid asks for 4 s more at its final speed).
// Status: "feasible" only when every check above holds: hard limits, direct comfort, drivable area and
// collisions of the trajectory, and comfort, drivable area and collisions of the metric's simulation. Otherwise
// the best of (refined, input through the kinematic enforcer, a stopping profile, the input itself) is
// returned, flagged, in the lexicographic order (collision steps, off-drivable steps, failed limits,
// displacement), and never one with more collisions or off-drivable steps than the input (the NC/DAC rule).
// When the refined result keeps its own checks (PlanHolds) but the metric-pipeline comfort still fails (tight turns:
// the LQR tracker of the 0.5 s poses overshoots the yaw rate), it is re-solved with margin x 0.85 (down to 0.6) while
// the time budget lasts. GuardWithMetric applies the NC/DAC rule on the PDMS itself (the LQR-simulated plan), which the
// CLI and the benchmark do for every ego plan. Pedestrians (point_mass) are not an NLP here: Savitzky-Golay smoothing
// of the positions, speed clamped to 2.85 m/s and its change to 2.5 m/s^2 per step, heading along the motion; checked
// for speed, acceleration and collisions. Usable solver statuses: only the verification decides; the backend's status
// is reported (solve_status).
// Warm start (receding horizon, RefineInput::warm_start): the backend starts from the given controls (rolled out from
// the input's initial state: the collocation states, or the shooting knots by the least-squares fit) instead of the
// enforced input, and from the previous solve's multipliers matched row by row (RefineWarmStart; only those of the
// same backend and formulation); the problem, the
// verification, the fallback chain and the retries are unchanged, so a warm start changes where the backend starts,
// never what counts as feasible. Without one the refinement is what it was (the same bits).
#pragma once

#include <array>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "rewam/core/eval/comfort.h"
#include "rewam/core/eval/pdms.h"
#include "rewam/core/scene.h"
#include "rewam/core/trajectory.h"
#include "rewam/core/vehicle.h"
#include "rewam/refine/drivable_field.h"
#include "rewam/solvers/solver.h"

namespace rewam::refine {

// The defaults of RefineOptions::steps and RefineOptions::step: NAVSIM's grid (40 steps of 0.1 s, a 4 s horizon),
// on which every check of the verification is made (RefineOptions::NavsimGrid). Not the grid of a given
// refinement: that is the options'.
inline constexpr int kSteps = 40;
inline constexpr double kDt = 0.1;
// RefineOptions::steps is validated in [kMinSteps, kMaxSteps] (NAVSIM's comfort filters need 5 samples).
inline constexpr int kMinSteps = 4;
inline constexpr int kMaxSteps = 1000;

enum class Backend { kIpopt, kCeres, kNloptSlsqp, kNloptAuglag, kSmooth };
[[nodiscard]] const char* ToString(Backend backend);
// "ipopt", "ceres", "nlopt-slsqp", "nlopt-auglag", "smooth"; rewam::Error naming them otherwise.
[[nodiscard]] Backend ParseBackend(const std::string& name);
[[nodiscard]] std::vector<std::string> BackendNames();

// How the dynamics enter the problem (the header comment above): kCollocation, states and controls as variables and
// the dynamics as equality constraints; kShooting, the control knots as the only variables and the states rolled
// out inside the terms; kAuto, kShooting for ceres and kCollocation for ipopt and nlopt-*.
enum class Formulation { kAuto, kShooting, kCollocation };
[[nodiscard]] const char* ToString(Formulation formulation);
// "auto", "shooting", "collocation"; rewam::Error naming them otherwise.
[[nodiscard]] Formulation ParseFormulation(const std::string& name);
[[nodiscard]] std::vector<std::string> FormulationNames();

struct Limits {  // refiner.md section 2 (NAVSIM's comfort bounds)
  double lon_accel_min = -4.05, lon_accel_max = 2.40;
  double lat_accel = 4.89;
  double lon_jerk = 4.13;
  double jerk = 8.37;
  double yaw_rate = 0.95;
  double yaw_accel = 1.93;
};

struct RefineWeights {
  double position = 1.0;       // 1/m, per input timestamp
  double heading = 2.0;        // 1/rad, per input timestamp
  double progress = 3.0;       // 1/m, final shortfall along the input's final heading
  // 1/m, per input timestamp: lead over the input along its heading (one-sided). 0 by default (the comparison of
  // weights is in docs/planning.md).
  double lead = 0.0;
  double accel = 0.1;          // s^2/m, per step
  double jerk = 0.1;           // s^3/m, per step
  double steering_rate = 1.0;  // s/rad, per step
  double yaw_accel = 0.3;      // s^2/rad, per step
};

// The backend settings the refiner uses by default (RefineOptions::solver), sized to what the verification needs:
// it checks the full bounds while the problem uses margin x bounds, so a violation of the problem's rows of 1e-4
// is harmless. tol 1e-6, constraint tolerance 1e-4 (NLopt: min(that, 1e-6), its collocation states must match
// the roll-out). Ipopt: the Gauss-Newton Hessian, the adaptive barrier update, and a stop at the first iterate
// within the acceptable level (the verification decides; a result that fails it is solved again with Ipopt's own
// acceptance); MUMPS scaling off when MUMPS is used (the problem is well scaled). Ceres: augmented Lagrangian,
// several constraint rows per penalty residual, dense normal Cholesky (few variables, many rows: the shooting
// formulation's; on collocation RefineTrajectory replaces the last two, RefineOptions::solver). The values are
// in refiner.cc; why each was chosen, with the measurements, in docs/solvers.md.
[[nodiscard]] solvers::SolverOptions RefinerSolverDefaults();

// Sets one weight from "name=value" (the field names above: position, heading, progress, lead, accel, jerk,
// steering_rate, yaw_accel); rewam::Error naming the name or the value when either is wrong.
void SetWeight(RefineWeights* weights, const std::string& assignment);

inline constexpr double kEveryDiscPair = 1e9;  // RefineOptions::clearance_screen that keeps every pair

struct RefineOptions {
  Backend backend = Backend::kIpopt;
  // The formulation the backend solves (kAuto: the backend's, see Formulation); smooth ignores it.
  Formulation formulation = Formulation::kAuto;
  // The grid: `steps` controls of `step` seconds each, states at t = k step, k = 0..steps (horizon steps x step).
  // NAVSIM's 40 x 0.1 s by default; steps in [kMinSteps, kMaxSteps], step in (0, 1] s (see the header comment
  // for what changes off NAVSIM's grid).
  int steps = kSteps;
  double step = kDt;  // s
  // Limits on the grid's quantities (NAVSIM's comfort bounds by default; any positive values, lon_accel_min < 0).
  Limits limits;
  double margin = 0.9;               // fraction of each bound used as the hard limit in the problem
  double steering_rate_limit = 0.7;  // rad/s (actuator limit; not a NAVSIM bound)
  double drivable_margin = 0.1;      // m, corner depth inside the drivable area
  double clearance_margin = 0.2;     // m, between discs
  double obstacle_radius = 15.0;  // m, obstacles farther than this from the input at a step are ignored there
  // m: of the disc pairs of an obstacle at a step, only those closer than (r_i + r_j + clearance_margin) +
  // clearance_screen at the input's pose enter the problem: fewer rows make the backends' systems smaller. A
  // refined trajectory that then collides (by boxes, which see every pair) is solved again with every pair.
  double clearance_screen = 3.0;  // kEveryDiscPair (or more): no screen
  RefineWeights weights;
  double time_budget_s = 1.0;  // per trajectory (the backend's deadline)
  int max_iterations = 300;
  double limit_tolerance = 1e-3;     // slack on the full bounds in the verification
  double dynamics_tolerance = 1e-4;  // m or rad, solver states vs roll-out
  bool metric_comfort = true;        // also run the PDMS pipeline comfort check (ego)
  // Also check for collisions between the 0.1 s samples (the boxes' continuous motion from one sample to the next,
  // the Verification paragraph above). false: at the samples only, as before issue 26 (for comparisons only).
  bool swept_collision = true;
  // false: the enforced input is verified (and offered as RefineResult::enforced) only when the refined result
  // fails, since only GuardWithMetric reads it there; RefineSet sets this for agents, which no guard sees.
  bool offer_enforced = true;
  // The shooting formulation (any backend): the controls are knots this far apart, linear in time between them
  // (0.5 s: 18 variables on NAVSIM's grid, the fast default; = step: every control free). A whole multiple of
  // `step` (to 1e-9 s), at most the horizon. The states and every limit stay on the grid.
  double shooting_knot_interval = 0.5;
  // Passed to the backend (time budget and iterations are overwritten; Ceres on the collocation formulation always
  // runs one constraint row per penalty residual and sparse normal Cholesky, whatever ceres.penalty_rows_per_residual
  // and ceres.linear_solver say: grouped rows stall on the dynamics equalities).
  solvers::SolverOptions solver = RefinerSolverDefaults();
  void Validate() const;             // rewam::Error naming the field
  // The formulation the refinement solves: `formulation` resolved for `backend` (kAuto: kShooting for ceres,
  // kCollocation otherwise); kCollocation for smooth, whose reported cost is evaluated on that problem.
  [[nodiscard]] Formulation SolvedFormulation() const;
  [[nodiscard]] double Horizon() const { return steps * step; }  // s
  // The grid is NAVSIM's (steps == kSteps, step == kDt): the checks tied to NAVSIM's 4 s / 8 poses at 0.5 s (the
  // metric pipeline) are made only then.
  [[nodiscard]] bool NavsimGrid() const { return steps == kSteps && step == kDt; }
};

struct InitialState {
  Pose2 pose;  // rear axle, scene frame (the ego: identity)
  double speed = 0.0;
  double acceleration = 0.0;
  double steering = 0.0;  // rad
};
// The ego's initial state from the scene (speed, acceleration, steering from the yaw rate when known).
[[nodiscard]] InitialState EgoInitialState(const Scene& scene);

// Another participant's box-centre trajectory to keep clear of.
struct Obstacle {
  std::string id;
  AgentType type = AgentType::kVehicle;
  double length = 0.0, width = 0.0;
  Trajectory center;  // box centre, heading
};
// The scene's agents (history at t = 0 plus logged future) as obstacles; an object seen only at t = 0 stays where
// it is for any horizon. An obstacle is checked (and kept clear of) only at the times its trajectory covers.
[[nodiscard]] std::vector<Obstacle> SceneObstacles(const Scene& scene);

// Built once per scene: the drivable polygons (as DAC sees them) and their smooth field.
struct SceneContext {
  eval::DrivableMap map;
  DrivableField field;
  // Where the map is known (FromScene: the bounding box of the polygons within `radius` of the ego, as far as
  // `radius` reaches). Beyond it lanes are missing, not off-road: recorded maps end where the recorded traffic
  // goes on. Empty (a context built by hand): everywhere.
  Eigen::AlignedBox2d known;
  [[nodiscard]] bool HasMap() const { return !map.drivable.empty(); }
  // True when a pose of `trajectory` lies outside `known` (never when `known` is empty). With a box (length x
  // width centred on the poses), when a corner of it comes within `margin` of leaving `known`: a vehicle whose
  // front reaches the end of a recorded map is pushed back by a drivable constraint in vain.
  [[nodiscard]] bool Leaves(const Trajectory& trajectory, double length = 0.0, double width = 0.0,
                            double margin = 0.0) const;
  // radius: map extent around the ego (the polygons within it and the field's window); <= 0 (the default):
  // what the horizon can reach, the largest of (distance from the ego + horizon x speed + 25 m) over the ego and
  // the moving agents within 60 m of it, in [40, 200] m (a fixed 70 m let a freeway ego leave the field's
  // window, which then read as off-road, within 4 s). cell: the field's cell size. horizon: s, the refinement's
  // (RefineOptions::Horizon(); NAVSIM's 4 s by default); rewam::Error unless positive.
  [[nodiscard]] static SceneContext FromScene(const Scene& scene, double radius = 0.0, double cell = 0.25,
                                              double horizon = kSteps * kDt);
};

enum class Check {
  kLonAccel,
  kLatAccel,
  kLonJerk,
  kJerk,
  kYawRate,
  kYawAccel,
  kSpeed,
  kDrivable,
  kCollision,
  kDynamics
};
inline constexpr int kNumChecks = 10;
[[nodiscard]] const char* ToString(Check check);

struct CheckItem {
  double worst =
      0.0;  // amount outside the bound (0 when it holds; m for drivable = depth shortfall, collision = 1)
  double time = -1.0;  // s, when the worst happened (-1: never)
  std::string where;   // e.g. "corner FL", "agent 'a3'"
  int steps = 0;       // steps at which it fails
  [[nodiscard]] bool Holds() const { return steps == 0; }
};

struct Verification {
  std::array<CheckItem, kNumChecks> items{};
  eval::ComfortResult comfort_direct;
  eval::ComfortResult comfort_metric;  // all pass when not computed
  bool metric_computed = false;
  // Steps at which the metric's own simulation of the plan (the same LQR-tracked bicycle as comfort_metric) has a
  // box corner outside the drivable area, as DAC sees it; 0 when not computed (no map, pedestrians).
  int metric_off_drivable_steps = 0;
  // Steps at which the box of the metric's simulation overlaps an obstacle's box at the same time; 0 when not
  // computed.
  int metric_collision_steps = 0;
  [[nodiscard]] const CheckItem& operator[](Check c) const { return items[static_cast<int>(c)]; }
  [[nodiscard]] CheckItem& operator[](Check c) { return items[static_cast<int>(c)]; }
  [[nodiscard]] bool LimitsHold() const;  // the comfort/kinematic checks, speed and dynamics
  // The checks on the trajectory itself: LimitsHold, drivable and collision (the refiner's problem keeps these).
  [[nodiscard]] bool PlanHolds() const;
  // The checks of the metric's simulation (when computed): comfort, drivable area, no box overlap.
  [[nodiscard]] bool MetricHolds() const;
  // PlanHolds and MetricHolds: every check this verification made holds. RefineResult::feasible is this, always.
  [[nodiscard]] bool Feasible() const;
  [[nodiscard]] int FailedLimits() const;
  [[nodiscard]] std::string Summary() const;  // one line: failed checks with worst value and time
};

enum class Source { kRefined, kEnforced, kStopping, kInput };
[[nodiscard]] const char* ToString(Source source);

// ---- warm start (receding horizon) -------------------------------------------------------------------------
// A constraint row or variable of a refinement problem named by what it constrains, so that the multipliers of one
// problem can be carried to the next (shifted in time, with other obstacles or screened pairs): the group (dynamics,
// rate limits, state limits, the acceleration fit, drivable corners, clearance pairs, state and control variables;
// internal codes), the obstacle (an index into RefineDuals::obstacle_ids, -1 for none), the 0.1 s step, and the row
// within its step (a clearance pair: ego disc * 16 + obstacle disc).
struct DualKey {
  int group = 0;
  int obstacle = -1;
  int step = 0;
  int index = 0;
};
// The multipliers of a refinement's last backend solve (Ipopt: constraint and bound multipliers; Ceres: its
// augmented-Lagrangian multipliers and mu; NLopt and smooth: none), each row and variable keyed. Opaque to callers:
// made by RefineTrajectory, shifted by ShiftWarmStart, read by the next RefineTrajectory.
struct RefineDuals {
  std::string backend;  // "ipopt", "ceres"; empty: none
  Formulation formulation = Formulation::kAuto;  // the problem's (shooting or collocation)
  std::vector<std::string> obstacle_ids;
  std::vector<DualKey> rows;       // per constraint row, in the order of duals' row vectors
  std::vector<DualKey> variables;  // per variable (Ipopt's bound multipliers)
  solvers::Duals duals;
  int last_step = kSteps;  // the last step of the horizon the keys are in (the problem's steps - the shift)
  [[nodiscard]] bool empty() const { return backend.empty() || duals.empty(); }
};
// Where a refinement starts (RefineInput::warm_start), usually ShiftWarmStart of the previous cycle's result.
//   controls  RefineOptions::steps controls: the initial point (rolled out from the input's initial state) in place
//             of the input through the kinematic enforcer; empty: the enforced input, as without a warm start. The
//             enforced input stays the fallback candidate either way.
//   duals     the backend's multipliers for the new problem, matched by key: a row (or variable) takes the value of
//             the row with the same key (same group, obstacle id, step and row); a step past the previous horizon
//             (step > last_step) takes the previous last step's value of the same row when that row was there at
//             last_step or last_step - 1 (held, as the controls are); every other row (a new obstacle, a pair the
//             screen kept out before, a different backend's multipliers) starts at zero, and the Ceres penalty mu at
//             the previous one. Multipliers of another backend or of the other formulation (whose rows and
//             variables are other quantities) are dropped (the solve is then warm in x only).
struct RefineWarmStart {
  std::vector<BicycleControl> controls;
  RefineDuals duals;
};

// One trajectory to refine.
struct RefineInput {
  Trajectory trajectory;  // rear axle (vehicles) or centre (pedestrians), scene frame, times in (0, T] used
  InitialState initial;
  VehicleParameters vehicle;
  bool point_mass = false;  // pedestrians: no bicycle, no drivable area (see RefineTrajectory)
  std::vector<Obstacle> obstacles;
  std::string label = "ego";
  // Receding-horizon use: the starting point and multipliers (RefineWarmStart). Unset: cold, as before (the
  // enforced input, multipliers as each backend starts them). The verification alone still decides `feasible`.
  std::optional<RefineWarmStart> warm_start;
};

struct RefineResult {
  Source source = Source::kInput;
  // after.Feasible(): every check of the verification holds on the returned trajectory (its limits, drivable area
  // and collisions, and those of the metric's simulation of it), whatever its source.
  bool feasible = false;
  bool fallback = false;  // something other than the refined result was returned
  std::string reason;     // why (empty when the refined result is feasible)
  std::string backend;
  Formulation formulation = Formulation::kAuto;  // RefineOptions::SolvedFormulation(); kAuto for point masses
  solvers::SolveStatus solve_status = solvers::SolveStatus::kNotSet;
  std::string solver_message;
  std::vector<BicycleState> states;      // steps + 1 dense states (the returned trajectory; 41 on NAVSIM's grid)
  std::vector<BicycleControl> controls;  // steps (40)
  Trajectory dense;                      // t = 0..T at step (0..4 s at 0.1 s)
  std::vector<Pose2> resampled;          // at the input's own timestamps (8 NAVSIM poses for NAVSIM input)
  Verification before, after;
  // The drivable area was a constraint and a check: false without a map, for pedestrians, and for a set's agent
  // whose prediction leaves the known map (RefineSet).
  bool drivable_checked = false;
  double cost = 0.0;
  std::vector<std::pair<std::string, double>> cost_terms;  // of the returned trajectory (none, and cost 0, after
                                                           // GuardWithMetric replaced it)
  int iterations = 0;
  double seconds = 0.0;
  // Times the deadline (time_budget_s) cut this refinement short: a backend solve stopped by it (kTimeLimit), or a
  // second solve (the retries in RefineTrajectory) skipped because no time was left. 0 means the result is the
  // deterministic one (iteration and tolerance rules only): the same on any machine and load.
  int deadline_hits = 0;
  double mean_displacement = 0.0, max_displacement = 0.0;  // m, at the input's timestamps
  // The input through the kinematic enforcer, when its own checks held (PlanHolds) and something else was returned: the
  // fallback GuardWithMetric tries before the input itself. Empty otherwise (and when RefineOptions::
  // offer_enforced is false and the refined result verified feasible).
  struct Fallback {
    std::vector<BicycleState> states;
    std::vector<BicycleControl> controls;
    Trajectory dense;
    std::vector<Pose2> resampled;
    Verification verification;
    double mean_displacement = 0.0, max_displacement = 0.0;
  };
  std::optional<Fallback> enforced;
  // The multipliers of the last backend solve behind this result (the retry's when a retry was returned), for the
  // next cycle's warm start (ShiftWarmStart uses them only when the refined result was returned); empty for NLopt,
  // smooth and point masses.
  RefineDuals duals;
  solvers::WarmStartUse warm_start = solvers::WarmStartUse::kCold;  // how the backend solve was started
};

// The warm start of the next cycle from `previous`, `steps` 0.1 s steps later (10 Hz replanning: 1): its controls
// without the first `steps`, the last held; its multipliers with every step key lowered by `steps` (rows before
// the new t = 0 drop out), only when `previous` returned its refined result (source kRefined; otherwise none). The
// new initial state is the caller's (e.g. previous.states[steps]); rewam::Error when steps is outside [0, K), K the
// previous grid's step count. The steps are the previous grid's (10 Hz on a 0.1 s grid: 1).
[[nodiscard]] RefineWarmStart ShiftWarmStart(const RefineResult& previous, int steps);

// Refines one trajectory: Refiner::Refine with a Refiner made for this call, so the backend's solver (Ipopt's
// IpoptApplication, ...) is set up on every call; callers that refine repeatedly keep a Refiner instead (the same
// results). `context` may be null (no map: the drivable check is skipped). Throws rewam::Error on bad input (fewer
// than 2 poses in (0, T], T = options.Horizon(), non-finite values, bad options).
[[nodiscard]] RefineResult RefineTrajectory(const RefineInput& input, const SceneContext* context,
                                            const RefineOptions& options);

// Verification only (the same code the refiner runs on its input and output), on the options' grid: steps + 1 poses
// at step from t = 0 (41 at 0.1 s by default; rewam::Error otherwise); the metric checks only on NAVSIM's grid, with
// `metric_poses` the 8 poses at 0.5 s. When `controls` (steps) is given, `dense` must be their roll-out from
// `initial` and the limits are evaluated on the model's own quantities (speed, steering, controls: exact, no
// differencing); otherwise by finite differences.
[[nodiscard]] Verification Verify(const std::vector<Pose2>& dense, const InitialState& initial,
                                  const VehicleParameters& vehicle, bool point_mass,
                                  const std::vector<Obstacle>& obstacles, const SceneContext* context,
                                  const std::vector<Pose2>& metric_poses, const RefineOptions& options,
                                  const std::vector<BicycleState>* states = nullptr,
                                  const std::vector<BicycleControl>* controls = nullptr);

// The NC/DAC rule on the metric itself: scores `input` (8 NAVSIM poses) and r->resampled with the scene's
// PDMS evaluator (LQR tracking + bicycle, as the score sees them); when the refined plan has a lower NC or
// DAC, the enforced input (r->enforced, its own checks holding: PlanHolds) is returned instead if its NC and DAC
// are no lower than the input's (source kEnforced), else the input itself (source kInput: resampled = input,
// states, controls and dense emptied); either is flagged (fallback, reason "metric guard: ..."). Returns true when it replaced the plan. `before` / `after` receive the sub-scores of the input and of what is finally returned (may
// be null).
bool GuardWithMetric(const eval::SceneEvaluator& evaluator, const std::vector<Pose2>& input, RefineResult* r,
                     eval::SubScores* before = nullptr, eval::SubScores* after = nullptr);

// ---- sets
// ----------------------------------------------------------------------------------------------------
struct AgentTrack {
  Obstacle agent;  // id, type, size, box-centre trajectory (the mode's prediction, t in (0, T])
  InitialState
      initial;  // at t = 0, of the box centre (pedestrians) or rear axle (vehicles; see AgentInitialState)
  // false: RefineSet leaves this agent as given (no solve); its slot in ModeResult::agents then holds a result with
  // backend "none", source kInput, feasible false (nothing was verified), an empty trajectory (so RefinedObstacle
  // gives the agent as given) and reason kNotRefinedReason.
  bool refine = true;
};
inline constexpr const char* kNotRefinedReason = "not refined (AgentTrack::refine is false)";
// An agent's initial state from its box-centre pose and speed at t = 0.
[[nodiscard]] InitialState AgentInitialState(const Obstacle& agent, const Pose2& center, double speed);

// The obstacle a refined agent stands for: the same agent on its refined (dense, on the grid) path as box centre; the
// agent as given when `refined` has no trajectory.
[[nodiscard]] Obstacle RefinedObstacle(const AgentTrack& track, const RefineResult& refined);

struct ModeInput {
  Trajectory ego;                  // rear axle
  std::vector<AgentTrack> agents;  // the mode's agents
};
struct SetOptions {
  RefineOptions refine;
  int threads = 1;
  double time_budget_s =
      solvers::kInfinity;     // for the whole set: each solve gets min(its budget, what is left)
  bool refine_agents = true;  // false: agents are obstacles as given
  // false: each mode's ego is refined for the hard limits and the drivable area only, with no clearance rows and no
  // collision check against any agent (the planner then leaves collisions to the model and its selection).
  bool ego_clearance = true;
};
struct ModeResult {
  RefineResult ego;
  std::vector<RefineResult> agents;  // empty when agents are not refined
};
struct SetResult {
  std::vector<ModeResult> modes;
  double seconds = 0.0;
};
// Refines agents of every mode first (in parallel), then the ego of mode m against the refined agents of mode
// m (and the scene obstacles not among them, `extra_obstacles`). Results are identical for any thread count
// as long as no deadline is hit (each worker thread uses its own solvers; tasks write to fixed slots). An agent
// whose prediction leaves the known map (SceneContext::Leaves) is refined without the map: the limits hold, the
// drivable area is neither a constraint nor checked for it. Refiner::RefineSet with a Refiner of options.threads
// workers made for this call (the backends' set-up on every call; see RefineTrajectory).
[[nodiscard]] SetResult RefineSet(const std::vector<ModeInput>& modes, const InitialState& ego_initial,
                                  const VehicleParameters& ego_vehicle,
                                  const std::vector<Obstacle>& extra_obstacles, const SceneContext* context,
                                  const SetOptions& options);

namespace internal {
class SolverSet;
}

// The refiner as an object that owns its backend solvers: one set per worker (a solver per backend, made when the
// worker first uses that backend and reused by every later refinement of that worker, Ipopt keeping its
// IpoptApplication). Reuse changes no result: a refinement gives the same result on a Refiner that has refined
// anything before as on a new one (and as RefineTrajectory), the deadline (time_budget_s) apart.
// Thread safety: worker w serves one call at a time. Refine calls with distinct `worker` indices may run
// concurrently on one Refiner; calls with the same index must not overlap. RefineSet uses workers 0 ..
// options.threads - 1 and must not overlap any other call on the same Refiner. Distinct Refiners share nothing
// (Ipopt's calls still run one at a time process-wide: solver.h). So: one Refiner per thread, or one Refiner of N
// workers for a pool of N threads, each thread passing its own index.
class Refiner {
 public:
  // rewam::Error unless workers >= 1. No solver is made before it is used.
  explicit Refiner(int workers = 1);
  ~Refiner();
  Refiner(Refiner&&) noexcept;
  Refiner& operator=(Refiner&&) noexcept;
  Refiner(const Refiner&) = delete;
  Refiner& operator=(const Refiner&) = delete;

  [[nodiscard]] int workers() const;
  // RefineTrajectory with worker `worker`'s solvers (its retries too); rewam::Error unless 0 <= worker < workers().
  [[nodiscard]] RefineResult Refine(const RefineInput& input, const SceneContext* context, const RefineOptions& options,
                                    int worker = 0);
  // RefineSet (the function above) on options.threads threads, thread t using worker t; rewam::Error when
  // options.threads exceeds workers().
  [[nodiscard]] SetResult RefineSet(const std::vector<ModeInput>& modes, const InitialState& ego_initial,
                                    const VehicleParameters& ego_vehicle, const std::vector<Obstacle>& extra_obstacles,
                                    const SceneContext* context, const SetOptions& options);

 private:
  internal::SolverSet& Worker(int worker);
  std::vector<std::unique_ptr<internal::SolverSet>> workers_;
};

}  // namespace rewam::refine
