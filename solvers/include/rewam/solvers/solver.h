// rewam/solvers/solver.h: one interface to several NLP backends, with shared and typed per-backend options
// and one result type.
//
// Solver::Solve(problem, options) does, for every backend:
//   1. options.Validate() (rewam::Error naming the field on bad options);
//   2. capability check: WhyCannotSolve() explains why this backend cannot take the problem (status
//      kUnavailable when not built, kInvalidInput when the problem has features the backend cannot express);
//   3. the backend's own solve, under a wall-clock deadline of options.time_budget_s counted from the call;
//   4. independent verification: cost and worst constraint violation are recomputed by the problem at the
//      returned x (Problem::EvalViolation), never taken from the backend. A backend that claims success with
//      a violation above options.constraint_tolerance gets status kInfeasible and says so in the message.
// Only kConverged and kAcceptable are usable (Result::usable()); kAcceptable is Ipopt's "solved to acceptable
// level", NLopt's ROUNDOFF_LIMITED, and a Ceres penalty solve that met the constraint tolerance without its
// own convergence.
//
// Backends and their declared behaviour:
//   ipopt  the full NLP; exact sparse Jacobian; exact Hessian of the Lagrangian (second-order AD) or limited
//          memory (IpoptOptions::hessian). Deadline: the wall clock, checked in the intermediate callback after
//          every iteration (max_cpu_time is off: Ipopt 3.11 counts the CPU time of the whole process). All Ipopt calls
//          hold one process-wide mutex (MUMPS is not thread-safe), so Ipopt solves from several threads run one at a
//          time. A Solver keeps its IpoptApplication between solves (IpoptOptions::reuse_application) to amortise
//          set-up.
//   nlopt  SLSQP (equalities and inequalities), AUGLAG around L-BFGS (equalities and inequalities), MMA
//          (inequalities only). Constraint rows are turned into c - up <= 0, lo - c <= 0, c - b = 0. Deadline
//          via maxtime and a forced stop from the callbacks. "iterations" counts objective evaluations.
//   ceres  nonlinear least squares (residual terms only; general scalar costs are refused); variable bounds
//          natively. Constraints are handled as declared by CeresOptions::constraint_handling:
//          kAugmentedLagrangian (default) adds per row one residual sqrt(mu) hypot(d_up, d_lo), d_up =
//          max(0, c - up + l_up / mu), d_lo = max(0, lo - c + l_lo / mu) (signed for equalities), re-solves after a PHR
//          multiplier update, and multiplies mu by penalty_growth only when the violation did not fall 4x; kPenalty is
//          the same with the multipliers kept at zero and mu grown every round; both stop when the worst
//          violation is within tolerance, after max_penalty_rounds, or when the violation stalls
//          (max_stalled_rounds; the result is verified like any other);
//          kReject refuses problems with constraints. Deadline via an iteration callback.
// Warm start (Solve with a WarmStart): a starting point x and, where the backend uses them, multipliers from an
// earlier solve (Result::duals, WarmStartFrom). Sign conventions are the backends' own:
//   ipopt  lambda (one per constraint row): the Lagrangian is f(x) + lambda^T c(x) - z_L^T (x - lo_x) + z_U^T (x -
//          up_x), so lambda_i >= 0 when c_i sits at its upper bound, <= 0 at its lower bound, signed for an equality;
//          z_L, z_U >= 0 (one per variable; 0 for an infinite bound). Given multipliers switch on Ipopt's
//          warm_start_init_point, and get_starting_point hands them over; Ipopt then pushes x and the bound
//          multipliers off their bounds by IpoptOptions::warm_start_bound_push and warm_start_mult_bound_push and
//          starts the barrier at warm_start_mu_init (when > 0).
//   ceres  the PHR multipliers of its augmented-Lagrangian rounds, l_up and l_lo per row (l_up signed for an
//          equality row, both >= 0 otherwise) and the penalty mu: round 1 starts from them instead of zero and
//          ceres.initial_penalty. Returned: the multipliers after one more PHR update at the returned x (the
//          estimate the next round would use) and the mu of the last round. kPenalty keeps its multipliers at
//          zero (given ones are ignored; mu is used).
//   nlopt  keeps no multipliers: only x is used, given multipliers are ignored (Result::warm_start says so), and
//          Result::duals stays empty.
// Sizes: a wrong-sized x is a programmer error (rewam::Error naming warm_start.x). Multipliers whose sizes do not
// match the problem (its structure changed: other constraint rows or variables) are dropped and the solve starts
// its multipliers as a cold solve would, with x still used (WarmStartUse::kPrimal, and Result::warm_start_message
// naming the field), unless WarmStart::refuse_mismatch asks for rewam::Error naming the field instead.
// Non-finite values, negative Ipopt bound multipliers and a negative or non-finite mu are always rewam::Error.
// Thread safety: a Solver object serves one thread at a time; distinct Solver objects may solve concurrently,
// and the result does not depend on what other threads do.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <variant>
#include <vector>

#include "rewam/solvers/problem.h"

namespace rewam::solvers {

enum class BackendKind { kIpopt, kNlopt, kCeres };
[[nodiscard]] const char* ToString(BackendKind kind);
// "ipopt", "nlopt", "ceres"; throws rewam::Error on anything else.
[[nodiscard]] BackendKind BackendFromString(std::string_view name);

enum class SolveStatus {
  kNotSet,      // no solve happened
  kConverged,   // optimality and feasibility tolerances met
  kAcceptable,  // a looser, still usable convergence (see above)
  kIterationLimit,
  kTimeLimit,
  kInfeasible,        // the backend found no feasible point, or the returned point violates the constraints
  kNumericalFailure,  // the backend failed (restoration failure, NaN, an exception in an evaluation, ...)
  kInvalidInput,      // the backend cannot take this problem or these options (message says why)
  kUnavailable,       // the backend was not built
};
[[nodiscard]] const char* ToString(SolveStatus status);
[[nodiscard]] inline bool IsUsable(SolveStatus s) {
  return s == SolveStatus::kConverged || s == SolveStatus::kAcceptable;
}

// ---- options ----------------------------------------------------------------------------------------------
struct IpoptOptions {
  // kAuto: exact when every term has second derivatives, else limited memory. kGaussNewton (least-squares
  // problems only, refused with a general cost): J^T J of the residual terms (Problem::EvalGaussNewtonHessian),
  // no constraint curvature: positive semidefinite, so Ipopt rarely needs its inertia correction and first
  // derivatives suffice; the converged point is a KKT point like any other, reached in fewer, cheaper
  // iterations when the constraints are mildly curved (trajectory refinement: docs/solvers.md).
  enum class Hessian { kAuto, kExact, kLimitedMemory, kGaussNewton };
  Hessian hessian = Hessian::kAuto;
  // "auto" (eigen-ldlt with the Gauss-Newton Hessian when its module loads and holds Ipopt's MA27 slot, else
  // mumps), "eigen-ldlt" (Eigen's sparse LDL^T with AMD ordering and no pivoting, librewam_ipopt_eigen_ldlt, in
  // Ipopt's process-wide MA27 slot; Ipopt then perturbs every KKT system to be quasi-definite, and a solve that
  // ends in Error_In_Step_Computation or Restoration_Failed is solved again with MUMPS, IpoptDetails::first_attempt;
  // docs/solvers.md), "mumps" (the only solver in Debian's Ipopt build), or any other Ipopt linear_solver value
  // ("ma27" is refused once the slot was given to the module). While the slot holds the module, options that would
  // make Ipopt's HSL loader replace it (linear_solver ma57 / ma77 / ma86 / ma97, linear_system_scaling mc19,
  // dependency_detector ma28) are refused by Validate(); a raw "linear_solver" in string_options always is.
  std::string linear_solver = "auto";
  std::string mu_strategy = "monotone";  // or "adaptive"
  double acceptable_tolerance = 1e-6;    // Ipopt's acceptable_tol
  int acceptable_iterations = 15;        // Ipopt's acceptable_iter
  bool reuse_application = true;         // keep one IpoptApplication per Solver (saves its set-up per solve); its
                                         // options are cleared and set again for every solve
  bool print_timing_statistics = false;  // Ipopt's print_timing_statistics (seen with verbosity >= 2)
  // Ipopt's warm_start_init_point for a solve without given multipliers (they then start at zero). A Solve given
  // multipliers (WarmStart::ipopt) always warm-starts them, whatever this says.
  bool warm_start = false;
  // With given multipliers (WarmStart::ipopt): Ipopt's warm_start_bound_push, warm_start_bound_frac,
  // warm_start_slack_bound_push, warm_start_slack_bound_frac (all set to warm_start_bound_push) and
  // warm_start_mult_bound_push; and mu_init when warm_start_mu_init > 0 (0: the cold solve's mu_init). Raw options
  // in numeric_options are applied after these.
  double warm_start_bound_push = 1e-6;
  double warm_start_mult_bound_push = 1e-6;
  double warm_start_mu_init = 1e-6;
  // Any other Ipopt option, applied last: name -> value.
  std::vector<std::pair<std::string, std::string>> string_options;
  std::vector<std::pair<std::string, double>> numeric_options;
  std::vector<std::pair<std::string, int>> integer_options;
  void Validate() const;  // throws rewam::Error naming the field
};

struct NloptOptions {
  enum class Algorithm { kSlsqp, kAuglagLbfgs, kMma };
  Algorithm algorithm = Algorithm::kSlsqp;
  double ftol_rel = 1e-12;  // SLSQP reports ROUNDOFF_LIMITED when no tolerance is set
  double xtol_rel = 1e-10;
  int lbfgs_storage = 10;         // vectors kept by L-BFGS (AUGLAG's inner solver)
  double inner_ftol_rel = 1e-12;  // AUGLAG's inner solver
  void Validate() const;
};

struct CeresOptions {
  enum class ConstraintHandling { kAugmentedLagrangian, kPenalty, kReject };
  enum class LinearSolver { kAuto, kDenseQr, kDenseNormalCholesky, kSparseNormalCholesky };
  ConstraintHandling constraint_handling = ConstraintHandling::kAugmentedLagrangian;
  double initial_penalty = 1e2;  // mu of the first round
  double penalty_growth = 10.0;  // mu multiplier between rounds
  int max_penalty_rounds = 20;   // rounds of (solve, update multipliers and/or mu)
  // Stop early when the worst violation fell less than 10% in this many consecutive rounds (0: never): raising mu
  // further then only costs iterations (a locally infeasible problem); the result is reported infeasible.
  int max_stalled_rounds = 0;
  int max_iterations_per_round = 200;
  // Constraint rows combined into one penalty residual: sqrt(mu) * sqrt(sum of the g rows' d^2), the same cost
  // and gradient with g times fewer rows (Gauss-Newton then sees one curvature direction per group while
  // several of its rows are violated at once). 1: one residual per row.
  int penalty_rows_per_residual = 1;
  // kAuto: dense QR up to 100 variables, else sparse normal Cholesky. kDenseNormalCholesky forms J^T J densely:
  // the cheapest for few variables and many residual rows (the refiner's knot shooting: 18 x ~1000).
  LinearSolver linear_solver = LinearSolver::kAuto;
  // On a problem with variable bounds Ceres runs a projected Armijo line search along every trust-region step.
  // kCubic (Ceres' default) evaluates the gradient, that is the whole Jacobian, at each trial step; kBisection
  // evaluates only the cost (the refiner's choice; docs/solvers.md compares them). Ceres' quadratic interpolation
  // is not offered (docs/solvers.md says why).
  enum class BoundsLineSearch { kCubic, kBisection };
  BoundsLineSearch bounds_line_search = BoundsLineSearch::kCubic;
  double function_tolerance = 1e-12;
  double parameter_tolerance = 1e-12;
  void Validate() const;
};

struct SolverOptions {
  double time_budget_s = kInfinity;  // wall clock for the whole Solve call, set-up included
  int max_iterations = 3000;         // per backend: Ipopt iterations, NLopt evaluations, Ceres iterations
  // Optimality: Ipopt's tol, Ceres' gradient_tolerance (NLopt stops on nlopt.ftol_rel and nlopt.xtol_rel).
  double tolerance = 1e-8;
  // Worst violation still counted as feasible by the verification (also Ipopt's constr_viol_tol).
  double constraint_tolerance = 1e-6;
  int verbosity = 0;  // 0 silent, 1 summary, >= 2 the backend's iteration log
  int threads = 1;    // Ceres' num_threads; Ipopt and NLopt are single-threaded here
  IpoptOptions ipopt;
  NloptOptions nlopt;
  CeresOptions ceres;
  void Validate() const;  // validates the shared fields and every backend's options
};

// ---- multipliers and warm start ---------------------------------------------------------------------------
// Ipopt's multipliers at its returned point (conventions above): lambda per constraint row, z_lower and z_upper per
// variable.
struct IpoptMultipliers {
  Eigen::VectorXd lambda, z_lower, z_upper;
};
// The Ceres backend's augmented-Lagrangian state: per constraint row the multiplier of c <= up (of c = b for an
// equality row) and of c >= lo, and the penalty mu.
struct CeresMultipliers {
  Eigen::VectorXd upper, lower;
  double mu = 0.0;
};
// The multipliers a backend returned (Result::duals) or is given (WarmStart); at most one of the two is set.
struct Duals {
  std::optional<IpoptMultipliers> ipopt;
  std::optional<CeresMultipliers> ceres;
  [[nodiscard]] bool empty() const { return !ipopt && !ceres; }
};

struct WarmStart {
  Eigen::VectorXd x;  // the starting point (num_variables() entries); empty: problem.initial()
  Duals duals;        // the backend's own kind is used, the other ignored
  // false (default): multipliers of the wrong size are dropped (the solve is primal-warm only, and says so);
  // true: rewam::Error naming the field.
  bool refuse_mismatch = false;
};
enum class WarmStartUse {
  kCold,        // no warm start (Solve without one)
  kPrimal,      // x only (no multipliers given, or dropped: Result::warm_start_message says why)
  kPrimalDual,  // x and the backend's multipliers
};
[[nodiscard]] const char* ToString(WarmStartUse use);

// ---- result -----------------------------------------------------------------------------------------------
struct IpoptDetails {
  int application_status = 0;  // Ipopt::ApplicationReturnStatus
  std::string status_name;     // e.g. "Solve_Succeeded"
  IpoptOptions::Hessian hessian = IpoptOptions::Hessian::kExact;  // the one used (kAuto resolved)
  bool reused_application = false;
  double initialize_seconds = 0;  // IpoptApplication creation and Initialize (0 when reused)
  double optimize_seconds = 0;    // OptimizeTNLP wall time
  double callback_seconds = 0;    // time spent in our evaluation callbacks inside OptimizeTNLP
  double lock_wait_seconds = 0;   // waiting for the process-wide Ipopt mutex (MUMPS only)
  int function_evaluations = 0;
  std::string linear_solver;  // the one used: "eigen-ldlt", "mumps", ...
  // Empty, or the first attempt's linear solver and status when the solve was retried with MUMPS (e.g.
  // "eigen-ldlt: Restoration_Failed"); the figures above are then the retry's, optimize_seconds both attempts'.
  std::string first_attempt;
};
struct NloptDetails {
  int result_code = 0;  // nlopt_result
  std::string result_name;
  std::string algorithm;  // NLopt's algorithm name
  int function_evaluations = 0;
};
struct CeresDetails {
  int termination_type = 0;  // ceres::TerminationType of the last round
  std::string brief_report;  // of the last round
  int penalty_rounds = 0;
  double final_penalty = 0;  // mu of the last round (0 without constraints)
  bool stalled = false;      // stopped by CeresOptions::max_stalled_rounds
  std::string linear_solver;
  int line_search_steps = 0;  // of the bounds line search, over all rounds
};
using BackendDetails = std::variant<std::monostate, IpoptDetails, NloptDetails, CeresDetails>;

struct Result {
  SolveStatus status = SolveStatus::kNotSet;
  std::string backend;
  std::string message;
  Eigen::VectorXd x;                 // the returned point (the initial point when nothing ran)
  double cost = kInfinity;           // recomputed by the problem at x
  double max_violation = kInfinity;  // recomputed by the problem at x
  std::string worst_violation;       // where
  int iterations = 0;
  double setup_seconds = 0.0;  // problem translation and backend set-up
  double solve_seconds = 0.0;  // the backend's optimisation
  BackendDetails details;
  // The backend's multipliers at x (ipopt and ceres; empty for nlopt, and when the backend did not run or returned
  // none), in the form WarmStart takes them.
  Duals duals;
  WarmStartUse warm_start = WarmStartUse::kCold;
  std::string warm_start_message;  // why given multipliers were not used (empty otherwise)
  [[nodiscard]] bool usable() const { return IsUsable(status); }
  [[nodiscard]] std::string Brief() const;  // one line
};

// ---- the interface ----------------------------------------------------------------------------------------
class Solver {
 public:
  virtual ~Solver() = default;
  [[nodiscard]] virtual BackendKind kind() const = 0;
  [[nodiscard]] const char* name() const { return ToString(kind()); }
  [[nodiscard]] virtual bool available() const = 0;  // built into this library
  // nullopt when the backend can take the problem with these options, otherwise the reason.
  [[nodiscard]] std::optional<std::string> WhyCannotSolve(const Problem& problem,
                                                          const SolverOptions& options) const;
  // Solves from problem.initial(), or from x0.
  [[nodiscard]] Result Solve(const Problem& problem, const SolverOptions& options = {});
  [[nodiscard]] Result Solve(const Problem& problem, const Eigen::VectorXd& x0, const SolverOptions& options);
  // Solves from warm_start.x (or problem.initial()) with the backend's multipliers from warm_start.duals (see
  // "Warm start" above for the sizes and what each backend does with them).
  [[nodiscard]] Result Solve(const Problem& problem, const WarmStart& warm_start, const SolverOptions& options);

 protected:
  struct Context;  // deadline and bookkeeping of one Solve call (defined in src/)
  [[nodiscard]] virtual std::optional<std::string> DoWhyCannotSolve(const Problem& problem,
                                                                    const SolverOptions& options) const = 0;
  // Fills result->status (the backend's own verdict), x, iterations, message, details, setup/solve seconds.
  virtual void DoSolve(const Problem& problem, const SolverOptions& options, const Context& context,
                       Result* result) = 0;

 private:
  // Both Solve paths: checks, DoSolve with the (already checked) multipliers, verification.
  [[nodiscard]] Result Run(const Problem& problem, const Eigen::VectorXd& x0, const SolverOptions& options,
                           const IpoptMultipliers* ipopt_duals, const CeresMultipliers* ceres_duals, WarmStartUse use,
                           std::string warm_start_message);
};

[[nodiscard]] std::unique_ptr<Solver> MakeSolver(BackendKind kind);

// The warm start of a re-solve of the same problem: result.x and result.duals.
[[nodiscard]] WarmStart WarmStartFrom(const Result& result);

// Solves several independent problems as one block-diagonal NLP (Problem::Append) in a single backend call,
// which shares the backend's fixed per-solve cost among them (benchmarks/bench_solvers.cc measures it). Returns one
// Result per member, in order: its x, and its cost and worst violation recomputed by its own problem; its status is the
// batch's, downgraded to kInfeasible when its own violation exceeds options.constraint_tolerance; iterations, times and
// details are the batch's. One hard or infeasible member slows or fails the whole batch (the optimality test is
// global), so a caller that needs isolation re-solves the members that did not come back usable on their own.
[[nodiscard]] std::vector<Result> SolveStacked(Solver& solver, const std::vector<const Problem*>& problems,
                                               const SolverOptions& options = {});

}  // namespace rewam::solvers
