// The Ipopt backend: a TNLP adapter that only translates Problem's evaluations (see solver.h for the contract).
#include <IpIpoptApplication.hpp>
#include <IpSolveStatistics.hpp>
#include <IpTNLP.hpp>

#include <algorithm>
#include <cmath>
#include <mutex>

#include "solver_internal.h"

namespace rewam::solvers {
namespace {

using Ipopt::Index;
using Ipopt::Number;

// MUMPS (and Ipopt's static state around it) is not thread-safe: every Ipopt call in the process holds this lock.
std::mutex& IpoptMutex() {
  static std::mutex mutex;
  return mutex;
}

const char* StatusName(Ipopt::ApplicationReturnStatus s) {
  switch (s) {
    case Ipopt::Solve_Succeeded: return "Solve_Succeeded";
    case Ipopt::Solved_To_Acceptable_Level: return "Solved_To_Acceptable_Level";
    case Ipopt::Infeasible_Problem_Detected: return "Infeasible_Problem_Detected";
    case Ipopt::Search_Direction_Becomes_Too_Small: return "Search_Direction_Becomes_Too_Small";
    case Ipopt::Diverging_Iterates: return "Diverging_Iterates";
    case Ipopt::User_Requested_Stop: return "User_Requested_Stop";
    case Ipopt::Feasible_Point_Found: return "Feasible_Point_Found";
    case Ipopt::Maximum_Iterations_Exceeded: return "Maximum_Iterations_Exceeded";
    case Ipopt::Restoration_Failed: return "Restoration_Failed";
    case Ipopt::Error_In_Step_Computation: return "Error_In_Step_Computation";
    case Ipopt::Maximum_CpuTime_Exceeded: return "Maximum_CpuTime_Exceeded";
    case Ipopt::Not_Enough_Degrees_Of_Freedom: return "Not_Enough_Degrees_Of_Freedom";
    case Ipopt::Invalid_Problem_Definition: return "Invalid_Problem_Definition";
    case Ipopt::Invalid_Option: return "Invalid_Option";
    case Ipopt::Invalid_Number_Detected: return "Invalid_Number_Detected";
    case Ipopt::Unrecoverable_Exception: return "Unrecoverable_Exception";
    case Ipopt::NonIpopt_Exception_Thrown: return "NonIpopt_Exception_Thrown";
    case Ipopt::Insufficient_Memory: return "Insufficient_Memory";
    case Ipopt::Internal_Error: return "Internal_Error";
  }
  return "unknown";
}

// Translates Problem to Ipopt's TNLP. Every callback catches everything: Ipopt is C++ but its callers include
// Fortran (MUMPS) frames, and an exception must become a status, never unwind through them.
class Nlp final : public Ipopt::TNLP {
 public:
  Nlp(const Problem& problem, const double* x0, Clock::time_point deadline, bool exact_hessian)
      : problem_(problem), x0_(x0), deadline_(deadline), exact_hessian_(exact_hessian) {}

  bool get_nlp_info(Index& n, Index& m, Index& nnz_jac_g, Index& nnz_h_lag, IndexStyleEnum& index_style) override {
    n = problem_.num_variables();
    m = problem_.num_constraints();
    nnz_jac_g = static_cast<Index>(problem_.jacobian_rows().size());
    nnz_h_lag = exact_hessian_ ? static_cast<Index>(problem_.hessian_rows().size()) : 0;
    index_style = C_STYLE;
    return true;
  }

  bool get_bounds_info(Index n, Number* x_l, Number* x_u, Index m, Number* g_l, Number* g_u) override {
    constexpr double kBig = 1e19;  // Ipopt's nlp_{lower,upper}_bound_inf
    for (Index i = 0; i < n; ++i) {
      x_l[i] = std::max(problem_.lower()[i], -kBig);
      x_u[i] = std::min(problem_.upper()[i], kBig);
    }
    for (Index i = 0; i < m; ++i) {
      g_l[i] = std::max(problem_.constraint_lower()[i], -kBig);
      g_u[i] = std::min(problem_.constraint_upper()[i], kBig);
    }
    return true;
  }

  bool get_starting_point(Index n, bool init_x, Number* x, bool init_z, Number* z_l, Number* z_u, Index /*m*/,
                          bool init_lambda, Number* lambda) override {
    if (init_x) std::copy(x0_, x0_ + n, x);
    // Only reached with warm_start_init_point: start from zero multipliers (we keep none between solves).
    if (init_z) {
      std::fill(z_l, z_l + n, 0.0);
      std::fill(z_u, z_u + n, 0.0);
    }
    if (init_lambda) std::fill(lambda, lambda + problem_.num_constraints(), 0.0);
    return true;
  }

  bool eval_f(Index /*n*/, const Number* x, bool /*new_x*/, Number& obj_value) override {
    return Guard([&] { return problem_.EvalCost(x, &obj_value); });
  }
  bool eval_grad_f(Index /*n*/, const Number* x, bool /*new_x*/, Number* grad_f) override {
    return Guard([&] { return problem_.EvalCostGradient(x, nullptr, grad_f); });
  }
  bool eval_g(Index /*n*/, const Number* x, bool /*new_x*/, Index /*m*/, Number* g) override {
    return Guard([&] { return problem_.EvalConstraints(x, g); });
  }
  bool eval_jac_g(Index /*n*/, const Number* x, bool /*new_x*/, Index /*m*/, Index nele_jac, Index* i_row,
                  Index* j_col, Number* values) override {
    if (values == nullptr) {
      for (Index e = 0; e < nele_jac; ++e) {
        i_row[e] = problem_.jacobian_rows()[e];
        j_col[e] = problem_.jacobian_cols()[e];
      }
      return true;
    }
    return Guard([&] { return problem_.EvalConstraintJacobian(x, nullptr, values); });
  }
  bool eval_h(Index /*n*/, const Number* x, bool /*new_x*/, Number obj_factor, Index /*m*/, const Number* lambda,
              bool /*new_lambda*/, Index nele_hess, Index* i_row, Index* j_col, Number* values) override {
    if (values == nullptr) {
      for (Index e = 0; e < nele_hess; ++e) {
        i_row[e] = problem_.hessian_rows()[e];
        j_col[e] = problem_.hessian_cols()[e];
      }
      return true;
    }
    return Guard([&] { return problem_.EvalHessian(x, obj_factor, lambda, values); });
  }

  bool intermediate_callback(Ipopt::AlgorithmMode /*mode*/, Index iter, Number /*obj_value*/, Number /*inf_pr*/,
                             Number /*inf_du*/, Number /*mu*/, Number /*d_norm*/, Number /*regularization_size*/,
                             Number /*alpha_du*/, Number /*alpha_pr*/, Index /*ls_trials*/,
                             const Ipopt::IpoptData* /*ip_data*/,
                             Ipopt::IpoptCalculatedQuantities* /*ip_cq*/) override {
    iterations_ = iter;
    if (!error_.empty()) return false;
    if (Clock::now() >= deadline_) {
      deadline_hit_ = true;
      return false;
    }
    return true;
  }

  void finalize_solution(Ipopt::SolverReturn /*status*/, Index n, const Number* x, const Number* /*z_l*/,
                         const Number* /*z_u*/, Index /*m*/, const Number* /*g*/, const Number* /*lambda*/,
                         Number /*obj_value*/, const Ipopt::IpoptData* /*ip_data*/,
                         Ipopt::IpoptCalculatedQuantities* /*ip_cq*/) override {
    if (x != nullptr) x_final_ = Eigen::Map<const Eigen::VectorXd>(x, n);
  }

  [[nodiscard]] const Eigen::VectorXd& x_final() const { return x_final_; }
  [[nodiscard]] const std::string& error() const { return error_; }
  [[nodiscard]] bool deadline_hit() const { return deadline_hit_; }
  [[nodiscard]] int iterations() const { return iterations_; }
  [[nodiscard]] double callback_seconds() const { return callback_seconds_; }
  [[nodiscard]] int evaluations() const { return evaluations_; }

 private:
  template <typename F>
  bool Guard(F&& f) noexcept {
    const Clock::time_point t0 = Clock::now();
    bool ok = false;
    try {
      ok = f();
    } catch (const std::exception& e) {
      if (error_.empty()) error_ = std::string("exception in an evaluation: ") + e.what();
    } catch (...) {
      if (error_.empty()) error_ = "unknown exception in an evaluation";
    }
    ++evaluations_;
    callback_seconds_ += SecondsSince(t0);
    return ok && error_.empty();
  }

  const Problem& problem_;
  const double* x0_;
  Clock::time_point deadline_;
  bool exact_hessian_;
  Eigen::VectorXd x_final_;
  std::string error_;
  bool deadline_hit_ = false;
  int iterations_ = 0;
  int evaluations_ = 0;
  double callback_seconds_ = 0.0;
};

class IpoptSolver final : public Solver {
 public:
  ~IpoptSolver() override {
    std::lock_guard<std::mutex> lock(IpoptMutex());
    app_ = nullptr;  // releases MUMPS under the lock
  }
  [[nodiscard]] BackendKind kind() const override { return BackendKind::kIpopt; }
  [[nodiscard]] bool available() const override { return true; }

 protected:
  [[nodiscard]] std::optional<std::string> DoWhyCannotSolve(const Problem& problem,
                                                            const SolverOptions& options) const override {
    if (options.ipopt.hessian == IpoptOptions::Hessian::kExact && !problem.has_second_order()) {
      for (const Term& t : problem.terms()) {
        if (!t.evaluator->has_second_order()) {
          return "exact Hessian requested but term '" + t.name + "' has " + std::to_string(t.inputs.size()) +
                 " inputs (second-order AD only up to " + std::to_string(kMaxSecondOrderInputs) +
                 "); use IpoptOptions::Hessian::kLimitedMemory or kAuto";
        }
      }
    }
    return std::nullopt;
  }

  void DoSolve(const Problem& problem, const SolverOptions& options, const Context& context,
               Result* result) override {
    const Clock::time_point t_setup = Clock::now();
    const bool exact = options.ipopt.hessian == IpoptOptions::Hessian::kExact ||
                       (options.ipopt.hessian == IpoptOptions::Hessian::kAuto && problem.has_second_order());
    Ipopt::SmartPtr<Nlp> nlp = new Nlp(problem, context.x0, context.deadline, exact);
    IpoptDetails details;
    details.exact_hessian = exact;

    std::unique_lock<std::mutex> lock(IpoptMutex());
    details.lock_wait_seconds = SecondsSince(t_setup);
    const bool console = options.verbosity >= 2;
    const Clock::time_point t_init = Clock::now();
    if (!options.ipopt.reuse_application || Ipopt::IsNull(app_) || console != app_console_) {
      app_ = new Ipopt::IpoptApplication(console);
      app_console_ = console;
      app_->Options()->SetStringValue("sb", "yes");
      app_->Options()->SetIntegerValue("print_level", console ? 5 : 0);
      if (app_->Initialize("") != Ipopt::Solve_Succeeded) {
        result->status = SolveStatus::kNumericalFailure;
        result->message = "IpoptApplication::Initialize failed";
        app_ = nullptr;
        return;
      }
      details.initialize_seconds = SecondsSince(t_init);
    } else {
      details.reused_application = true;
    }
    std::string bad_option;
    if (!SetOptions(options, exact, context, &bad_option)) {
      result->status = SolveStatus::kInvalidInput;
      result->message = "Ipopt rejected option '" + bad_option + "'";
      app_ = nullptr;  // do not keep half-set options
      return;
    }
    result->setup_seconds = SecondsSince(t_setup) - details.lock_wait_seconds;

    const Clock::time_point t_solve = Clock::now();
    const Ipopt::ApplicationReturnStatus status = app_->OptimizeTNLP(nlp);
    details.optimize_seconds = SecondsSince(t_solve);
    int iterations = nlp->iterations();
    if (Ipopt::IsValid(app_->Statistics())) iterations = app_->Statistics()->IterationCount();
    lock.unlock();
    result->solve_seconds = details.optimize_seconds;

    details.application_status = static_cast<int>(status);
    details.status_name = StatusName(status);
    details.callback_seconds = nlp->callback_seconds();
    details.function_evaluations = nlp->evaluations();
    result->iterations = iterations;
    if (nlp->x_final().size() == problem.num_variables()) result->x = nlp->x_final();
    result->message = details.status_name;
    switch (status) {
      case Ipopt::Solve_Succeeded:
      case Ipopt::Feasible_Point_Found:
        result->status = SolveStatus::kConverged;
        break;
      case Ipopt::Solved_To_Acceptable_Level:
        result->status = SolveStatus::kAcceptable;
        break;
      case Ipopt::Infeasible_Problem_Detected:
        result->status = SolveStatus::kInfeasible;
        break;
      case Ipopt::Maximum_Iterations_Exceeded:
        result->status = SolveStatus::kIterationLimit;
        break;
      case Ipopt::Maximum_CpuTime_Exceeded:
        result->status = SolveStatus::kTimeLimit;
        break;
      case Ipopt::User_Requested_Stop:
        if (!nlp->error().empty()) {
          result->status = SolveStatus::kNumericalFailure;
          result->message = nlp->error();
        } else {
          result->status = SolveStatus::kTimeLimit;
          result->message = "deadline reached after " + std::to_string(iterations) + " iterations";
        }
        break;
      case Ipopt::Not_Enough_Degrees_Of_Freedom:
      case Ipopt::Invalid_Problem_Definition:
      case Ipopt::Invalid_Option:
        result->status = SolveStatus::kInvalidInput;
        break;
      default:
        result->status = SolveStatus::kNumericalFailure;
        if (!nlp->error().empty()) result->message += ": " + nlp->error();
        break;
    }
    if (nlp->deadline_hit() && result->status != SolveStatus::kConverged) result->status = SolveStatus::kTimeLimit;
    result->details = details;
  }

 private:
  bool SetOptions(const SolverOptions& options, bool exact, const Context& context, std::string* bad) {
    Ipopt::SmartPtr<Ipopt::OptionsList> o = app_->Options();
    auto str = [&](const char* name, const std::string& value) {
      if (!o->SetStringValue(name, value)) *bad = name;
      return bad->empty();
    };
    auto num = [&](const char* name, double value) {
      if (!o->SetNumericValue(name, value)) *bad = name;
      return bad->empty();
    };
    auto integer = [&](const char* name, int value) {
      if (!o->SetIntegerValue(name, value)) *bad = name;
      return bad->empty();
    };
    const IpoptOptions& io = options.ipopt;
    bool ok = num("tol", options.tolerance) && num("constr_viol_tol", options.constraint_tolerance) &&
              num("acceptable_tol", io.acceptable_tolerance) &&
              num("acceptable_constr_viol_tol", options.constraint_tolerance) &&
              integer("acceptable_iter", io.acceptable_iterations) && integer("max_iter", options.max_iterations) &&
              num("max_cpu_time", std::max(1e-3, std::min(context.RemainingSeconds(), 1e6))) &&
              str("hessian_approximation", exact ? "exact" : "limited-memory") &&
              str("linear_solver", io.linear_solver) && str("mu_strategy", io.mu_strategy) &&
              integer("print_level", options.verbosity >= 2 ? 5 : 0) &&
              str("print_timing_statistics", io.print_timing_statistics ? "yes" : "no") &&
              str("warm_start_init_point", io.warm_start ? "yes" : "no");
    for (const auto& [name, value] : io.string_options) ok = ok && str(name.c_str(), value);
    for (const auto& [name, value] : io.numeric_options) ok = ok && num(name.c_str(), value);
    for (const auto& [name, value] : io.integer_options) ok = ok && integer(name.c_str(), value);
    return ok;
  }

  Ipopt::SmartPtr<Ipopt::IpoptApplication> app_;
  bool app_console_ = false;
};

}  // namespace

std::unique_ptr<Solver> MakeIpoptSolver() { return std::make_unique<IpoptSolver>(); }

}  // namespace rewam::solvers
