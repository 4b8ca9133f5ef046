// The Ceres backend (see solver.h for the declared behaviour). Every scalar variable is a Ceres parameter block of
// size 1, so a term on any list of variables maps to one CostFunction; derivatives come from the problem's own AD.
#include <ceres/ceres.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "solver_internal.h"

namespace rewam::solvers {
namespace {

// One term as a Ceres cost function: a residual term as is, or a constraint term as the penalty residuals
// sqrt(mu) * (distance of c outside [lo, up]) (signed for equalities), mu read at every evaluation.
class TermCost final : public ceres::CostFunction {
 public:
  TermCost(const Problem& problem, const Term& term, const double* mu, std::string* error)
      : problem_(problem), term_(term), mu_(mu), error_(error) {
    set_num_residuals(term.num_outputs);
    mutable_parameter_block_sizes()->assign(term.inputs.size(), 1);
  }

  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override {
    try {
      const int n = static_cast<int>(term_.inputs.size());
      const int m = term_.num_outputs;
      std::vector<double> local(static_cast<std::size_t>(n)), values(static_cast<std::size_t>(m));
      std::vector<double> jac(jacobians != nullptr ? static_cast<std::size_t>(m) * n : 0);
      for (int i = 0; i < n; ++i) local[i] = parameters[i][0];
      if (!term_.evaluator->Evaluate(local.data(), values.data(), jacobians != nullptr ? jac.data() : nullptr,
                                     nullptr)) {
        return false;
      }
      if (mu_ == nullptr) {
        std::copy(values.begin(), values.end(), residuals);
        if (jacobians != nullptr) {
          for (int i = 0; i < n; ++i) {
            if (jacobians[i] == nullptr) continue;
            for (int k = 0; k < m; ++k) jacobians[i][k] = jac[k * n + i];
          }
        }
        return true;
      }
      const double s = std::sqrt(*mu_);
      for (int k = 0; k < m; ++k) {
        const double c = values[k];
        const double lo = problem_.constraint_lower()[term_.offset + k];
        const double up = problem_.constraint_upper()[term_.offset + k];
        double d = 0.0, dd = 0.0;
        if (lo == up) {
          d = c - lo;
          dd = 1.0;
        } else if (c > up) {
          d = c - up;
          dd = 1.0;
        } else if (c < lo) {
          d = lo - c;
          dd = -1.0;
        }
        residuals[k] = s * d;
        if (jacobians != nullptr) {
          for (int i = 0; i < n; ++i) {
            if (jacobians[i] != nullptr) jacobians[i][k] = s * dd * jac[k * n + i];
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
  const double* mu_;
  std::string* error_;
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
      return "Ceres takes only variable bounds, the problem has " + std::to_string(problem.num_constraints()) +
             " constraint rows (first: " + problem.ConstraintName(0) +
             ") and ceres.constraint_handling is kReject (kPenalty turns them into penalty residuals)";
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
    double mu = problem.num_constraints() > 0 ? co.initial_penalty : 0.0;

    ceres::Problem::Options problem_options;
    problem_options.enable_fast_removal = false;
    ceres::Problem cp(problem_options);
    for (int i = 0; i < n; ++i) {
      cp.AddParameterBlock(&x[i], 1);
      if (std::isfinite(problem.lower()[i])) cp.SetParameterLowerBound(&x[i], 0, problem.lower()[i]);
      if (std::isfinite(problem.upper()[i])) cp.SetParameterUpperBound(&x[i], 0, problem.upper()[i]);
    }
    std::vector<double*> blocks;
    for (const Term& t : problem.terms()) {
      blocks.clear();
      for (int i : t.inputs) blocks.push_back(&x[i]);
      cp.AddResidualBlock(new TermCost(problem, t, t.kind == TermKind::kConstraint ? &mu : nullptr, &error),
                          nullptr, blocks);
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
    CeresOptions::LinearSolver ls = co.linear_solver;
    if (ls == CeresOptions::LinearSolver::kAuto) {
      ls = n <= 100 ? CeresOptions::LinearSolver::kDenseQr : CeresOptions::LinearSolver::kSparseNormalCholesky;
    }
    so.linear_solver_type = ceres::DENSE_QR;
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
    for (int round = 0; round < (mu > 0.0 ? co.max_penalty_rounds : 1); ++round) {
      so.max_num_iterations = std::max(1, options.max_iterations - iterations);
      so.max_solver_time_in_seconds = std::max(1e-3, context.RemainingSeconds());
      ceres::Solve(so, &cp, &summary);
      iterations += std::max(0, static_cast<int>(summary.iterations.size()) - 1);
      details.penalty_rounds = round + 1;
      details.final_penalty = mu;
      if (!error.empty() || deadline_hit || summary.termination_type == ceres::FAILURE ||
          summary.termination_type == ceres::USER_FAILURE || iterations >= options.max_iterations) {
        break;
      }
      if (mu == 0.0 || problem.EvalViolation(x.data()).worst <= options.constraint_tolerance) break;
      mu *= co.penalty_growth;
    }
    result->solve_seconds = SecondsSince(t_solve);
    details.termination_type = static_cast<int>(summary.termination_type);
    details.brief_report = summary.BriefReport();
    result->iterations = iterations;
    result->x = Eigen::Map<const Eigen::VectorXd>(x.data(), n);
    result->message = summary.message;
    switch (summary.termination_type) {
      case ceres::CONVERGENCE:
        result->status = SolveStatus::kConverged;
        break;
      case ceres::NO_CONVERGENCE:
        result->status = iterations >= options.max_iterations ? SolveStatus::kIterationLimit
                                                              : SolveStatus::kTimeLimit;  // Ceres' own time limit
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
    } else if (mu > 0.0 && result->status == SolveStatus::kConverged &&
               problem.EvalViolation(x.data()).worst > options.constraint_tolerance) {
      result->status = SolveStatus::kInfeasible;
      result->message = "penalty rounds exhausted (mu = " + std::to_string(mu) + ") with constraints still violated";
    }
    result->details = details;
  }
};

}  // namespace

std::unique_ptr<Solver> MakeCeresSolver() { return std::make_unique<CeresSolver>(); }

}  // namespace rewam::solvers
