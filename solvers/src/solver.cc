#include "rewam/solvers/solver.h"

#include <cmath>
#include <cstdio>
#include <exception>

#include "rewam/core/error.h"
#include "solver_internal.h"

namespace rewam::solvers {

const char* ToString(BackendKind kind) {
  switch (kind) {
    case BackendKind::kIpopt:
      return "ipopt";
    case BackendKind::kNlopt:
      return "nlopt";
    case BackendKind::kCeres:
      return "ceres";
  }
  return "unknown";
}

BackendKind BackendFromString(std::string_view name) {
  if (name == "ipopt") return BackendKind::kIpopt;
  if (name == "nlopt") return BackendKind::kNlopt;
  if (name == "ceres") return BackendKind::kCeres;
  throw Error("backend: unknown name '" + std::string(name) + "' (expected ipopt, nlopt or ceres)");
}

const char* ToString(SolveStatus status) {
  switch (status) {
    case SolveStatus::kNotSet:
      return "not set";
    case SolveStatus::kConverged:
      return "converged";
    case SolveStatus::kAcceptable:
      return "acceptable";
    case SolveStatus::kIterationLimit:
      return "iteration limit";
    case SolveStatus::kTimeLimit:
      return "time limit";
    case SolveStatus::kInfeasible:
      return "infeasible";
    case SolveStatus::kNumericalFailure:
      return "numerical failure";
    case SolveStatus::kInvalidInput:
      return "invalid input";
    case SolveStatus::kUnavailable:
      return "unavailable";
  }
  return "unknown";
}

namespace {

void RequirePositive(double v, const char* field) {
  if (!(v > 0.0)) throw Error(std::string("solver options: ") + field + " must be positive");
}
void RequirePositiveFinite(double v, const char* field) {
  if (!(v > 0.0) || !std::isfinite(v))
    throw Error(std::string("solver options: ") + field + " must be positive and finite");
}

}  // namespace

void IpoptOptions::Validate() const {
  if (linear_solver.empty()) throw Error("solver options: ipopt.linear_solver must not be empty");
  if (mu_strategy != "monotone" && mu_strategy != "adaptive") {
    throw Error("solver options: ipopt.mu_strategy must be 'monotone' or 'adaptive'");
  }
  RequirePositiveFinite(acceptable_tolerance, "ipopt.acceptable_tolerance");
  if (acceptable_iterations < 0) throw Error("solver options: ipopt.acceptable_iterations must be >= 0");
  RequirePositiveFinite(warm_start_bound_push, "ipopt.warm_start_bound_push");
  RequirePositiveFinite(warm_start_mult_bound_push, "ipopt.warm_start_mult_bound_push");
  if (!(warm_start_mu_init >= 0.0) || !std::isfinite(warm_start_mu_init))
    throw Error("solver options: ipopt.warm_start_mu_init must be >= 0 and finite");
  for (const auto& [name, value] : string_options) {
    if (name.empty()) throw Error("solver options: ipopt.string_options has an empty name");
  }
  for (const auto& [name, value] : numeric_options) {
    if (name.empty() || std::isnan(value))
      throw Error("solver options: ipopt.numeric_options['" + name + "'] invalid");
  }
  for (const auto& [name, value] : integer_options) {
    if (name.empty()) throw Error("solver options: ipopt.integer_options has an empty name");
  }
  if (std::optional<std::string> why = IpoptRefusedOption(*this)) throw Error("solver options: " + *why);
}

void NloptOptions::Validate() const {
  if (!(ftol_rel >= 0.0)) throw Error("solver options: nlopt.ftol_rel must be >= 0");
  if (!(xtol_rel >= 0.0)) throw Error("solver options: nlopt.xtol_rel must be >= 0");
  if (!(inner_ftol_rel >= 0.0)) throw Error("solver options: nlopt.inner_ftol_rel must be >= 0");
  if (lbfgs_storage < 1) throw Error("solver options: nlopt.lbfgs_storage must be >= 1");
}

void CeresOptions::Validate() const {
  RequirePositiveFinite(initial_penalty, "ceres.initial_penalty");
  if (!(penalty_growth > 1.0) || !std::isfinite(penalty_growth)) {
    throw Error("solver options: ceres.penalty_growth must be > 1 and finite");
  }
  if (max_penalty_rounds < 1) throw Error("solver options: ceres.max_penalty_rounds must be >= 1");
  if (max_stalled_rounds < 0) throw Error("solver options: ceres.max_stalled_rounds must be >= 0");
  if (max_iterations_per_round < 1) {
    throw Error("solver options: ceres.max_iterations_per_round must be >= 1");
  }
  if (penalty_rows_per_residual < 1) {
    throw Error("solver options: ceres.penalty_rows_per_residual must be >= 1");
  }
  RequirePositive(function_tolerance, "ceres.function_tolerance");
  RequirePositive(parameter_tolerance, "ceres.parameter_tolerance");
}

void SolverOptions::Validate() const {
  RequirePositive(time_budget_s, "time_budget_s");
  if (max_iterations < 1) throw Error("solver options: max_iterations must be >= 1");
  RequirePositiveFinite(tolerance, "tolerance");
  RequirePositiveFinite(constraint_tolerance, "constraint_tolerance");
  if (verbosity < 0) throw Error("solver options: verbosity must be >= 0");
  if (threads < 1) throw Error("solver options: threads must be >= 1");
  ipopt.Validate();
  nlopt.Validate();
  ceres.Validate();
}

std::string Result::Brief() const {
  char buf[256];
  std::snprintf(buf, sizeof(buf), "%s: %s, cost %.9g, worst violation %.3g", backend.c_str(), ToString(status), cost,
                max_violation);
  std::string s = buf;
  // Where the violation is, when it is more than round-off.
  if (max_violation > 1e-6 && !worst_violation.empty()) s += " at " + worst_violation;
  std::snprintf(buf, sizeof(buf), ", %d iterations, set-up %.3f ms, solve %.3f ms", iterations, 1e3 * setup_seconds,
                1e3 * solve_seconds);
  s += buf;
  if (!message.empty()) s += " (" + message + ")";
  return s;
}

std::optional<std::string> Solver::WhyCannotSolve(const Problem& problem,
                                                  const SolverOptions& options) const {
  if (problem.num_variables() == 0) return std::string("the problem has no variables");
  return DoWhyCannotSolve(problem, options);
}

Result Solver::Solve(const Problem& problem, const SolverOptions& options) {
  return Solve(problem, problem.initial(), options);
}

const char* ToString(WarmStartUse use) {
  switch (use) {
    case WarmStartUse::kCold:
      return "cold";
    case WarmStartUse::kPrimal:
      return "primal";
    case WarmStartUse::kPrimalDual:
      return "primal-dual";
  }
  return "unknown";
}

WarmStart WarmStartFrom(const Result& result) {
  WarmStart w;
  w.x = result.x;
  w.duals = result.duals;
  return w;
}

Result Solver::Solve(const Problem& problem, const Eigen::VectorXd& x0, const SolverOptions& options) {
  return Run(problem, x0, options, nullptr, nullptr, WarmStartUse::kCold, {});
}

namespace {

// "" when v has `size` entries, else the mismatch; rewam::Error on non-finite values or (nonnegative) negative ones.
std::string CheckDualVector(const Eigen::VectorXd& v, int size, const char* field, const char* what, bool nonnegative) {
  if (!v.allFinite()) throw Error(std::string("Solve: ") + field + " must be finite");
  if (nonnegative && v.size() > 0 && v.minCoeff() < 0.0) throw Error(std::string("Solve: ") + field + " must be >= 0");
  if (v.size() == size) return {};
  return std::string(field) + " has " + std::to_string(v.size()) + " entries but the problem has " +
         std::to_string(size) + " " + what;
}

}  // namespace

Result Solver::Solve(const Problem& problem, const WarmStart& warm_start, const SolverOptions& options) {
  const Eigen::VectorXd& x0 = warm_start.x.size() > 0 ? warm_start.x : problem.initial();
  if (warm_start.x.size() > 0 && warm_start.x.size() != problem.num_variables()) {
    throw Error("Solve: warm_start.x has " + std::to_string(warm_start.x.size()) + " entries but the problem has " +
                std::to_string(problem.num_variables()) + " variables");
  }
  const int n = problem.num_variables(), m = problem.num_constraints();
  std::string mismatch;
  const IpoptMultipliers* ipopt_duals = nullptr;
  const CeresMultipliers* ceres_duals = nullptr;
  const auto note = [&](std::string why) {
    if (why.empty() || !mismatch.empty()) return;
    if (warm_start.refuse_mismatch) throw Error("Solve: " + why);
    mismatch = std::move(why);
  };
  if (kind() == BackendKind::kIpopt && warm_start.duals.ipopt) {
    const IpoptMultipliers& d = *warm_start.duals.ipopt;
    note(CheckDualVector(d.lambda, m, "warm_start.duals.ipopt.lambda", "constraint rows", false));
    note(CheckDualVector(d.z_lower, n, "warm_start.duals.ipopt.z_lower", "variables", true));
    note(CheckDualVector(d.z_upper, n, "warm_start.duals.ipopt.z_upper", "variables", true));
    if (mismatch.empty()) ipopt_duals = &d;
  } else if (kind() == BackendKind::kCeres && warm_start.duals.ceres) {
    const CeresMultipliers& d = *warm_start.duals.ceres;
    if (!(d.mu >= 0.0) || !std::isfinite(d.mu)) throw Error("Solve: warm_start.duals.ceres.mu must be finite and >= 0");
    note(CheckDualVector(d.upper, m, "warm_start.duals.ceres.upper", "constraint rows", false));
    note(CheckDualVector(d.lower, m, "warm_start.duals.ceres.lower", "constraint rows", true));
    if (mismatch.empty()) ceres_duals = &d;
  } else if (!warm_start.duals.empty()) {
    mismatch = std::string("the ") + name() + " backend takes no " + (warm_start.duals.ipopt ? "ipopt" : "ceres") +
               " multipliers: ignored";
  }
  if (!mismatch.empty() && kind() != BackendKind::kNlopt) mismatch += "; multipliers dropped, started as cold";
  const WarmStartUse use =
      ipopt_duals != nullptr || ceres_duals != nullptr ? WarmStartUse::kPrimalDual : WarmStartUse::kPrimal;
  return Run(problem, x0, options, ipopt_duals, ceres_duals, use, std::move(mismatch));
}

Result Solver::Run(const Problem& problem, const Eigen::VectorXd& x0, const SolverOptions& options,
                   const IpoptMultipliers* ipopt_duals, const CeresMultipliers* ceres_duals, WarmStartUse use,
                   std::string warm_start_message) {
  options.Validate();
  if (x0.size() != problem.num_variables()) {
    throw Error("Solve: x0 has " + std::to_string(x0.size()) + " entries but the problem has " +
                std::to_string(problem.num_variables()) + " variables");
  }
  if (!x0.allFinite()) throw Error("Solve: x0 must be finite");
  Context context;
  context.ipopt_duals = ipopt_duals;
  context.ceres_duals = ceres_duals;
  context.start = Clock::now();
  context.deadline = Clock::time_point::max();
  if (std::isfinite(options.time_budget_s) && options.time_budget_s < 1e8) {
    context.deadline = context.start + std::chrono::duration_cast<Clock::duration>(
                                           std::chrono::duration<double>(options.time_budget_s));
  }
  context.x0 = x0.data();

  Result result;
  result.backend = name();
  result.x = x0;
  result.warm_start = use;
  result.warm_start_message = std::move(warm_start_message);
  if (!available()) {
    result.status = SolveStatus::kUnavailable;
    result.message = DoWhyCannotSolve(problem, options).value_or("backend not built");
  } else if (std::optional<std::string> why = WhyCannotSolve(problem, options)) {
    result.status = SolveStatus::kInvalidInput;
    result.message = *why;
  } else {
    try {
      DoSolve(problem, options, context, &result);
    } catch (const std::exception& e) {
      result.status = SolveStatus::kNumericalFailure;
      result.message = std::string("backend error: ") + e.what();
    } catch (...) {
      result.status = SolveStatus::kNumericalFailure;
      result.message = "backend error: unknown exception";
    }
    if (result.x.size() != problem.num_variables()) {
      result.x = x0;
      result.status = SolveStatus::kNumericalFailure;
      result.message += " (backend returned no point)";
      result.duals = Duals();
    }
  }

  // Independent verification at the returned point.
  try {
    double cost = kInfinity;
    result.cost = problem.EvalCost(result.x.data(), &cost) ? cost : kInfinity;
    const Violation violation = problem.EvalViolation(result.x.data());
    result.max_violation = violation.worst;
    result.worst_violation = violation.where;
  } catch (const std::exception& e) {
    // A functor that throws at the returned point: the point cannot be verified, so it is not usable.
    result.cost = result.max_violation = kInfinity;
    result.worst_violation = std::string("evaluation threw: ") + e.what();
    if (result.usable()) result.status = SolveStatus::kNumericalFailure;
    if (result.message.empty()) result.message = result.worst_violation;
  }
  if (result.usable()) {
    if (!result.x.allFinite() || !std::isfinite(result.cost)) {
      result.message = std::string("backend reported ") + ToString(result.status) +
                       " but the cost is not finite at the returned point" +
                       (result.message.empty() ? "" : "; " + result.message);
      result.status = SolveStatus::kNumericalFailure;
    } else if (result.max_violation > options.constraint_tolerance) {
      char buf[160];
      std::snprintf(buf, sizeof(buf),
                    "backend reported %s but the worst violation is %.3g at %s (tolerance %.3g)",
                    ToString(result.status), result.max_violation, result.worst_violation.c_str(),
                    options.constraint_tolerance);
      result.message = buf + (result.message.empty() ? std::string() : "; " + result.message);
      result.status = SolveStatus::kInfeasible;
    }
  }
  if (options.verbosity >= 1) std::fprintf(stderr, "rewam::solvers: %s\n", result.Brief().c_str());
  return result;
}

std::unique_ptr<Solver> MakeSolver(BackendKind kind) {
  switch (kind) {
    case BackendKind::kIpopt:
      return MakeIpoptSolver();
    case BackendKind::kNlopt:
      return MakeNloptSolver();
    case BackendKind::kCeres:
      return MakeCeresSolver();
  }
  throw Error("MakeSolver: unknown backend");
}

std::vector<Result> SolveStacked(Solver& solver, const std::vector<const Problem*>& problems,
                                 const SolverOptions& options) {
  if (problems.empty()) return {};
  Problem stacked;
  std::vector<int> offsets, constraint_offsets;
  offsets.reserve(problems.size());
  for (std::size_t i = 0; i < problems.size(); ++i) {
    if (problems[i] == nullptr) throw Error("SolveStacked: problems[" + std::to_string(i) + "] is null");
    constraint_offsets.push_back(stacked.num_constraints());
    offsets.push_back(stacked.Append(*problems[i], "[" + std::to_string(i) + "]."));
  }
  const Result batch = solver.Solve(stacked, options);
  std::vector<Result> results;
  results.reserve(problems.size());
  for (std::size_t i = 0; i < problems.size(); ++i) {
    const Problem& p = *problems[i];
    Result r;
    r.status = batch.status;
    r.backend = batch.backend;
    r.message = batch.message;
    r.x = batch.x.segment(offsets[i], p.num_variables());
    r.iterations = batch.iterations;
    r.setup_seconds = batch.setup_seconds;
    r.solve_seconds = batch.solve_seconds;
    r.details = batch.details;
    // The member's own multipliers: its variables' and constraint rows' segments of the batch's.
    const int row0 = constraint_offsets[i], rows = p.num_constraints(), cols = p.num_variables();
    if (batch.duals.ipopt) {
      const IpoptMultipliers& b = *batch.duals.ipopt;
      r.duals.ipopt = IpoptMultipliers{b.lambda.segment(row0, rows), b.z_lower.segment(offsets[i], cols),
                                       b.z_upper.segment(offsets[i], cols)};
    }
    if (batch.duals.ceres) {
      const CeresMultipliers& b = *batch.duals.ceres;
      r.duals.ceres = CeresMultipliers{b.upper.segment(row0, rows), b.lower.segment(row0, rows), b.mu};
    }
    try {
      double cost = kInfinity;
      r.cost = p.EvalCost(r.x.data(), &cost) ? cost : kInfinity;
      const Violation v = p.EvalViolation(r.x.data());
      r.max_violation = v.worst;
      r.worst_violation = v.where;
    } catch (const std::exception& e) {
      r.cost = r.max_violation = kInfinity;
      r.worst_violation = std::string("evaluation threw: ") + e.what();
    }
    if (r.usable() && !(r.max_violation <= options.constraint_tolerance)) {
      r.status = SolveStatus::kInfeasible;
      r.message = "member of a usable batch, but its worst violation is " + std::to_string(r.max_violation) +
                  " at " + r.worst_violation;
    }
    results.push_back(std::move(r));
  }
  return results;
}

}  // namespace rewam::solvers
