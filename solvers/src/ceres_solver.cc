// The Ceres backend (see solver.h for the declared behaviour). The variables are cut into the fewest contiguous
// Ceres parameter blocks such that every term's inputs are whole blocks (ParameterBlocks), so a term on any list
// of variables maps to one CostFunction; derivatives come from the problem's own AD.
#include <ceres/ceres.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

#include "solver_internal.h"

namespace rewam::solvers {
namespace {

// The variables as contiguous runs [start, start + size): a run starts at variable 0 and wherever some term's
// inputs start, end or jump, so every term's inputs are a sequence of whole runs (a variable appears at most once
// in a term, so no run twice). Ceres' bookkeeping is per parameter block and per (residual block, parameter
// block) pair: size-1 blocks made its Jacobian writer and the cost functions' column-by-column copies about a
// quarter of a refinement (docs/solvers.md). The runs keep the variables' order, so Ceres' state vector and
// Jacobian columns are the same as with one block per variable.
struct ParameterBlocks {
  std::vector<int> start;     // per block: its first variable
  std::vector<int> size;      // per block: its length
  std::vector<int> block_of;  // per variable: the block it starts, or -1 inside a block
};

ParameterBlocks MakeParameterBlocks(const Problem& problem) {
  const int n = problem.num_variables();
  std::vector<char> cut(static_cast<std::size_t>(n) + 1, 0);
  cut[0] = 1;
  cut[static_cast<std::size_t>(n)] = 1;
  for (const Term& t : problem.terms()) {
    for (std::size_t j = 0; j < t.inputs.size(); ++j) {
      const int v = t.inputs[j];
      if (j == 0 || v != t.inputs[j - 1] + 1) {
        cut[static_cast<std::size_t>(v)] = 1;
        if (j > 0) cut[static_cast<std::size_t>(t.inputs[j - 1]) + 1] = 1;
      }
    }
    if (!t.inputs.empty()) cut[static_cast<std::size_t>(t.inputs.back()) + 1] = 1;
  }
  ParameterBlocks b;
  b.block_of.assign(static_cast<std::size_t>(n), -1);
  for (int i = 0; i < n; ++i) {
    if (!cut[static_cast<std::size_t>(i)]) continue;
    int end = i + 1;
    while (!cut[static_cast<std::size_t>(end)]) ++end;
    b.block_of[static_cast<std::size_t>(i)] = static_cast<int>(b.start.size());
    b.start.push_back(i);
    b.size.push_back(end - i);
  }
  return b;
}

// Penalty weight and multipliers of the constraint rows, shared by the cost functions and updated between
// rounds.
struct Multipliers {
  double mu = 0.0;
  std::vector<double> upper;  // per row: of c <= up (or of c = b for an equality row)
  std::vector<double> lower;  // per row: of c >= lo
};

// One term as a Ceres cost function: a residual term as is; a constraint term as one residual per group of g
// rows (CeresOptions::penalty_rows_per_residual), the PHR augmented-Lagrangian residual
//   sqrt(mu) * sqrt(sum over the group's rows of d_up^2 + d_lo^2),
//   d_up = max(0, c - up + lambda_up / mu),  d_lo = max(0, lo - c + lambda_lo / mu)
// (d = c - b + lambda / mu for an equality row), whose square adds to the augmented Lagrangian of the constraints
// up to a constant; with all multipliers zero it is the plain quadratic penalty. With one violated row the residual
// is that row's signed d (smooth). One residual per row (not one per bound) halves the rows Ceres stores, checks
// and factorises; groups cut them further.
class TermCost final : public ceres::CostFunction {
 public:
  // `block_sizes`: the lengths of the parameter blocks the term's inputs are, in order (they add up to the
  // number of inputs).
  TermCost(const Problem& problem, const Term& term, const Multipliers* multipliers, int group,
           const std::vector<int>& block_sizes, std::string* error)
      : problem_(problem), term_(term), multipliers_(multipliers), group_(multipliers != nullptr ? group : 1),
        error_(error) {
    set_num_residuals((term.num_outputs + group_ - 1) / group_);
    *mutable_parameter_block_sizes() = block_sizes;
    block_first_.reserve(block_sizes.size());
    int first = 0;
    for (const int size : block_sizes) {
      block_first_.push_back(first);
      first += size;
    }
    const int n = static_cast<int>(term.inputs.size());
    local_.resize(static_cast<std::size_t>(n));
    values_.resize(static_cast<std::size_t>(term.num_outputs));
    jac_.resize(static_cast<std::size_t>(term.num_outputs) * n);
    coef_.resize(static_cast<std::size_t>(term.num_outputs));
  }

  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override {
    try {
      const int n = static_cast<int>(term_.inputs.size());
      const int m = term_.num_outputs;
      // Scratch reused between calls: each TermCost belongs to one residual block, which Ceres evaluates
      // once per program evaluation (by one thread, whatever num_threads is).
      std::vector<double>& local = local_;
      std::vector<double>& values = values_;
      std::vector<double>& jac = jac_;
      const int blocks = static_cast<int>(block_first_.size());
      for (int b = 0; b < blocks; ++b) {
        std::copy(parameters[b], parameters[b] + parameter_block_sizes()[static_cast<std::size_t>(b)],
                  local.begin() + block_first_[static_cast<std::size_t>(b)]);
      }
      if (jacobians == nullptr && cached_ && std::memcmp(local.data(), cached_x_.data(), sizeof(double) * n) == 0) {
        // The same point as the last cost-only evaluation: with variable bounds, Ceres' trust-region minimizer
        // evaluates the cost at the step its projected line search has just accepted (and evaluated) once more.
        // A term is a pure function of its inputs, so its values are reused, bit for bit.
        std::copy(cached_values_.begin(), cached_values_.end(), values.begin());
      } else {
        cached_ = false;
        if (!term_.evaluator->Evaluate(local.data(), values.data(), jacobians != nullptr ? jac.data() : nullptr,
                                       nullptr)) {
          return false;
        }
        if (jacobians == nullptr) {
          cached_x_.assign(local.begin(), local.end());
          cached_values_.assign(values.begin(), values.end());
          cached_ = true;
        }
      }
      if (multipliers_ == nullptr) {
        std::copy(values.begin(), values.end(), residuals);
        if (jacobians != nullptr) {
          // jac is m x n row-major; block b is its columns [first, first + size), row-major m x size.
          for (int b = 0; b < blocks; ++b) {
            double* out = jacobians[b];
            if (out == nullptr) continue;
            const int first = block_first_[static_cast<std::size_t>(b)];
            const int size = parameter_block_sizes()[static_cast<std::size_t>(b)];
            if (size == n) {
              std::copy(jac.begin(), jac.begin() + static_cast<std::ptrdiff_t>(m) * n, out);
              continue;
            }
            for (int k = 0; k < m; ++k) {
              std::copy(jac.begin() + k * n + first, jac.begin() + k * n + first + size, out + k * size);
            }
          }
        }
        return true;
      }
      const double mu = multipliers_->mu;
      const double s = std::sqrt(mu);
      const int residuals_out = num_residuals();
      for (int g = 0; g < residuals_out; ++g) {
        // Rows [first, last): r^2 = sum of the rows' squared shifted violations; dr = sum coef_k dc_k / r with
        // coef_k = d_up - d_lo (or the signed equality violation). One violated row (always the case with one
        // row per residual) gives r = coef_k, dr = dc_k: smooth, and signed for equalities.
        double sum2 = 0.0;
        int violated = 0, only = -1;
        const int first = g * group_, last = std::min(m, first + group_);
        for (int k = first; k < last; ++k) {
          const int row = term_.offset + k;
          const double c = values[k];
          const double lo = problem_.constraint_lower()[row];
          const double up = problem_.constraint_upper()[row];
          double coef = 0.0, sq = 0.0;
          if (lo == up) {
            coef = c - up + multipliers_->upper[row] / mu;
            sq = coef * coef;
          } else {
            double d_up = 0.0, d_lo = 0.0;
            if (std::isfinite(up)) d_up = std::max(0.0, c - up + multipliers_->upper[row] / mu);
            if (std::isfinite(lo)) d_lo = std::max(0.0, lo - c + multipliers_->lower[row] / mu);
            coef = d_up - d_lo;
            sq = d_up * d_up + d_lo * d_lo;
          }
          coef_[static_cast<std::size_t>(k)] = coef;
          if (sq > 0.0) {
            sum2 += sq;
            ++violated;
            only = k;
          }
        }
        const bool single = violated == 1 && sum2 == coef_[static_cast<std::size_t>(only)] *
                                                           coef_[static_cast<std::size_t>(only)];
        const double r = single ? coef_[static_cast<std::size_t>(only)] : std::sqrt(sum2);
        residuals[g] = s * r;
        if (jacobians == nullptr) continue;
        for (int b = 0; b < blocks; ++b) {
          double* out = jacobians[b];
          if (out == nullptr) continue;
          const int first_input = block_first_[static_cast<std::size_t>(b)];
          const int size = parameter_block_sizes()[static_cast<std::size_t>(b)];
          for (int q = 0; q < size; ++q) {
            const int i = first_input + q;
            double dr = 0.0;
            if (single) {
              dr = jac[only * n + i];
            } else if (r > 0.0) {
              for (int k = first; k < last; ++k) dr += coef_[static_cast<std::size_t>(k)] * jac[k * n + i];
              dr /= r;
            }
            out[g * size + q] = s * dr;
          }
        }
      }
      return true;
    } catch (const std::exception& e) {
      if (error_->empty()) *error_ = std::string("exception in term '") + term_.name + "': " + e.what();
    } catch (...) {
      if (error_->empty()) *error_ = "unknown exception in term '" + term_.name + "'";
    }
    return false;
  }

 private:
  const Problem& problem_;
  const Term& term_;
  const Multipliers* multipliers_;
  int group_;
  std::string* error_;
  std::vector<int> block_first_;  // per parameter block: its first input (column of jac)
  mutable std::vector<double> local_, values_, jac_, coef_;
  mutable std::vector<double> cached_x_, cached_values_;  // the last cost-only evaluation
  mutable bool cached_ = false;
};

class StopCallback final : public ceres::IterationCallback {
 public:
  StopCallback(Clock::time_point deadline, const std::string* error, bool* deadline_hit)
      : deadline_(deadline), error_(error), deadline_hit_(deadline_hit) {}
  ceres::CallbackReturnType operator()(const ceres::IterationSummary& /*summary*/) override {
    if (!error_->empty()) return ceres::SOLVER_ABORT;
    if (Clock::now() >= deadline_) {
      *deadline_hit_ = true;
      return ceres::SOLVER_TERMINATE_SUCCESSFULLY;
    }
    return ceres::SOLVER_CONTINUE;
  }

 private:
  Clock::time_point deadline_;
  const std::string* error_;
  bool* deadline_hit_;
};

class CeresSolver final : public Solver {
 public:
  [[nodiscard]] BackendKind kind() const override { return BackendKind::kCeres; }
  [[nodiscard]] bool available() const override { return true; }

 protected:
  [[nodiscard]] std::optional<std::string> DoWhyCannotSolve(const Problem& problem,
                                                            const SolverOptions& options) const override {
    for (const Term& t : problem.terms()) {
      if (t.kind == TermKind::kCost) {
        return "Ceres solves nonlinear least squares, and cost term '" + t.name +
               "' is a general scalar cost (write it as residuals, or use ipopt or nlopt)";
      }
    }
    if (problem.num_constraints() > 0 &&
        options.ceres.constraint_handling == CeresOptions::ConstraintHandling::kReject) {
      return "Ceres takes only variable bounds, the problem has " +
             std::to_string(problem.num_constraints()) +
             " constraint rows (first: " + problem.ConstraintName(0) +
             ") and ceres.constraint_handling is kReject (kAugmentedLagrangian or kPenalty turn them into "
             "residuals)";
    }
    return std::nullopt;
  }

  void DoSolve(const Problem& problem, const SolverOptions& options, const Context& context,
               Result* result) override {
    const Clock::time_point t_setup = Clock::now();
    const int n = problem.num_variables();
    const CeresOptions& co = options.ceres;
    std::vector<double> x(context.x0, context.x0 + n);
    for (int i = 0; i < n; ++i) x[i] = std::clamp(x[i], problem.lower()[i], problem.upper()[i]);
    std::string error;
    bool deadline_hit = false;
    const bool constrained = problem.num_constraints() > 0;
    const bool augmented = co.constraint_handling == CeresOptions::ConstraintHandling::kAugmentedLagrangian;
    Multipliers multipliers;
    multipliers.mu = co.initial_penalty;
    multipliers.upper.assign(static_cast<std::size_t>(problem.num_constraints()), 0.0);
    multipliers.lower.assign(static_cast<std::size_t>(problem.num_constraints()), 0.0);
    // A warm start: its mu (when > 0) and, for the augmented Lagrangian, its multipliers (sizes checked by Solve).
    if (const CeresMultipliers* warm = context.ceres_duals; warm != nullptr && constrained) {
      if (warm->mu > 0.0) multipliers.mu = warm->mu;
      if (augmented) {
        std::copy(warm->upper.data(), warm->upper.data() + warm->upper.size(), multipliers.upper.begin());
        std::copy(warm->lower.data(), warm->lower.data() + warm->lower.size(), multipliers.lower.begin());
      }
    }

    ceres::Problem::Options problem_options;
    problem_options.enable_fast_removal = false;
    ceres::Problem cp(problem_options);
    const ParameterBlocks pb = MakeParameterBlocks(problem);
    for (std::size_t b = 0; b < pb.start.size(); ++b) {
      double* block = &x[static_cast<std::size_t>(pb.start[b])];
      cp.AddParameterBlock(block, pb.size[b]);
      for (int q = 0; q < pb.size[b]; ++q) {
        const int i = pb.start[b] + q;
        if (std::isfinite(problem.lower()[i])) cp.SetParameterLowerBound(block, q, problem.lower()[i]);
        if (std::isfinite(problem.upper()[i])) cp.SetParameterUpperBound(block, q, problem.upper()[i]);
      }
    }
    std::vector<double*> blocks;
    std::vector<int> sizes;
    for (const Term& t : problem.terms()) {
      blocks.clear();
      sizes.clear();
      for (std::size_t j = 0; j < t.inputs.size();) {
        const int b = pb.block_of[static_cast<std::size_t>(t.inputs[j])];
        if (b < 0) throw std::logic_error("ceres backend: term '" + t.name + "' starts inside a parameter block");
        blocks.push_back(&x[static_cast<std::size_t>(pb.start[static_cast<std::size_t>(b)])]);
        sizes.push_back(pb.size[static_cast<std::size_t>(b)]);
        j += static_cast<std::size_t>(pb.size[static_cast<std::size_t>(b)]);
      }
      cp.AddResidualBlock(
          new TermCost(problem, t, t.kind == TermKind::kConstraint ? &multipliers : nullptr,
                       co.penalty_rows_per_residual, sizes, &error), nullptr,
          blocks);
    }

    StopCallback stop(context.deadline, &error, &deadline_hit);
    ceres::Solver::Options so;
    so.minimizer_type = ceres::TRUST_REGION;
    so.num_threads = options.threads;
    so.function_tolerance = co.function_tolerance;
    so.gradient_tolerance = options.tolerance;
    so.parameter_tolerance = co.parameter_tolerance;
    so.minimizer_progress_to_stdout = options.verbosity >= 2;
    so.logging_type = options.verbosity >= 2 ? ceres::PER_MINIMIZER_ITERATION : ceres::SILENT;
    so.callbacks.push_back(&stop);
    switch (co.bounds_line_search) {
      case CeresOptions::BoundsLineSearch::kCubic:
        so.line_search_interpolation_type = ceres::CUBIC;
        break;
      case CeresOptions::BoundsLineSearch::kBisection:
        so.line_search_interpolation_type = ceres::BISECTION;
        break;
    }
    CeresOptions::LinearSolver ls = co.linear_solver;
    if (ls == CeresOptions::LinearSolver::kAuto) {
      ls =
          n <= 100 ? CeresOptions::LinearSolver::kDenseQr : CeresOptions::LinearSolver::kSparseNormalCholesky;
    }
    so.linear_solver_type =
        ls == CeresOptions::LinearSolver::kDenseNormalCholesky ? ceres::DENSE_NORMAL_CHOLESKY : ceres::DENSE_QR;
    if (ls == CeresOptions::LinearSolver::kSparseNormalCholesky) {
      if (ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::SUITE_SPARSE)) {
        so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
        so.sparse_linear_algebra_library_type = ceres::SUITE_SPARSE;
      } else if (ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::EIGEN_SPARSE)) {
        so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
        so.sparse_linear_algebra_library_type = ceres::EIGEN_SPARSE;
      }
    }
    CeresDetails details;
    details.linear_solver = ceres::LinearSolverTypeToString(so.linear_solver_type);
    result->setup_seconds = SecondsSince(t_setup);

    const Clock::time_point t_solve = Clock::now();
    ceres::Solver::Summary summary;
    int iterations = 0;
    double last_violation = kInfinity;
    int stalled = 0;
    bool round_capped = false;
    std::vector<double> c(static_cast<std::size_t>(problem.num_constraints()));
    // The PHR update of the multipliers from the constraint values c at the round's solution.
    const auto PhrUpdate = [](const Problem& p, const std::vector<double>& cv, Multipliers* mult) {
      const double mu = mult->mu;
      for (int r = 0; r < p.num_constraints(); ++r) {
        const double lo = p.constraint_lower()[r], up = p.constraint_upper()[r];
        if (lo == up) {
          mult->upper[r] += mu * (cv[r] - up);
          continue;
        }
        if (std::isfinite(up)) mult->upper[r] = std::max(0.0, mult->upper[r] + mu * (cv[r] - up));
        if (std::isfinite(lo)) mult->lower[r] = std::max(0.0, mult->lower[r] + mu * (lo - cv[r]));
      }
    };
    bool updated = false;  // the multipliers were updated after the last round's solve
    for (int round = 0; round < (constrained ? co.max_penalty_rounds : 1); ++round) {
      // The deadline between rounds too: a new round would run at least one iteration past it.
      if (round > 0 && context.Expired()) {
        deadline_hit = true;
        break;
      }
      const int left = options.max_iterations - iterations;
      so.max_num_iterations = std::max(1, constrained ? std::min(left, co.max_iterations_per_round) : left);
      so.max_solver_time_in_seconds = std::max(1e-3, context.RemainingSeconds());
      ceres::Solve(so, &cp, &summary);
      updated = false;
      const int used = std::max(0, static_cast<int>(summary.iterations.size()) - 1);
      iterations += used;
      details.line_search_steps += summary.num_line_search_steps;
      round_capped = summary.termination_type == ceres::NO_CONVERGENCE && used >= so.max_num_iterations;
      details.penalty_rounds = round + 1;
      details.final_penalty = constrained ? multipliers.mu : 0.0;
      if (!error.empty() || deadline_hit || summary.termination_type == ceres::FAILURE ||
          summary.termination_type == ceres::USER_FAILURE || iterations >= options.max_iterations) {
        break;
      }
      if (!constrained) break;
      const double violation = problem.EvalViolation(x.data()).worst;
      if (violation <= options.constraint_tolerance) break;
      stalled = violation > 0.9 * last_violation ? stalled + 1 : 0;
      if (co.max_stalled_rounds > 0 && stalled >= co.max_stalled_rounds) {
        details.stalled = true;
        break;
      }
      if (augmented && problem.EvalConstraints(x.data(), c.data())) PhrUpdate(problem, c, &multipliers);
      // The weight grows every round for the pure penalty, and only when the violation did not fall by
      // 4x for the augmented Lagrangian (whose multipliers then do the work).
      if (!augmented || violation > 0.25 * last_violation) multipliers.mu *= co.penalty_growth;
      updated = true;
      last_violation = violation;
    }
    result->solve_seconds = SecondsSince(t_solve);
    details.termination_type = static_cast<int>(summary.termination_type);
    details.brief_report = summary.BriefReport();
    result->iterations = iterations;
    result->x = Eigen::Map<const Eigen::VectorXd>(x.data(), n);
    result->message = summary.message;
    // The multipliers for a warm start: one more PHR update at the returned x (what the next round would start
    // from; kPenalty's stay zero) and the mu of the last round.
    if (constrained && error.empty()) {
      CeresMultipliers duals;
      Multipliers next = multipliers;
      next.mu = details.final_penalty;  // the mu the last round solved with
      if (augmented && !updated && problem.EvalConstraints(x.data(), c.data())) PhrUpdate(problem, c, &next);
      duals.upper = Eigen::Map<const Eigen::VectorXd>(next.upper.data(), problem.num_constraints());
      duals.lower = Eigen::Map<const Eigen::VectorXd>(next.lower.data(), problem.num_constraints());
      duals.mu = details.final_penalty;
      if (duals.upper.allFinite() && duals.lower.allFinite()) result->duals.ceres = std::move(duals);
    }
    switch (summary.termination_type) {
      case ceres::CONVERGENCE:
        result->status = SolveStatus::kConverged;
        break;
      case ceres::NO_CONVERGENCE:
        if (round_capped && iterations < options.max_iterations && !context.Expired()) {
          // The last penalty round stopped at its own cap: usable only if the verification finds it feasible.
          result->status = SolveStatus::kAcceptable;
          break;
        }
        result->status = iterations >= options.max_iterations ? SolveStatus::kIterationLimit
                                                              : SolveStatus::kTimeLimit;  // Ceres' own limit
        break;
      case ceres::USER_SUCCESS:
        result->status = SolveStatus::kTimeLimit;
        break;
      default:
        result->status = SolveStatus::kNumericalFailure;
        break;
    }
    if (!error.empty()) {
      result->status = SolveStatus::kNumericalFailure;
      result->message = error;
    } else if (deadline_hit || (result->status == SolveStatus::kTimeLimit && context.Expired())) {
      result->status = SolveStatus::kTimeLimit;
      result->message = "deadline reached after " + std::to_string(iterations) + " iterations";
    } else if (constrained && result->usable() &&
               problem.EvalViolation(x.data()).worst > options.constraint_tolerance) {
      result->status = SolveStatus::kInfeasible;
      result->message = (details.stalled ? "penalty rounds stalled (the violation fell less than 10% in " +
                                               std::to_string(co.max_stalled_rounds) + " rounds; mu = "
                                         : std::string("penalty rounds exhausted (mu = ")) +
                        std::to_string(multipliers.mu) + ") with constraints still violated";
    }
    result->details = details;
  }
};

}  // namespace

std::unique_ptr<Solver> MakeCeresSolver() { return std::make_unique<CeresSolver>(); }

}  // namespace rewam::solvers
