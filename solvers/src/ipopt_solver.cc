// The Ipopt backend: a TNLP adapter that only translates Problem's evaluations (see solver.h for the
// contract).
#include <HSLLoader.h>
#include <dlfcn.h>

#include <IpIpoptApplication.hpp>
#include <IpIpoptCalculatedQuantities.hpp>
#include <IpSolveStatistics.hpp>
#include <IpTNLP.hpp>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "solver_internal.h"

namespace rewam::solvers {
namespace {

using Ipopt::Index;
using Ipopt::Number;

// MUMPS is not thread-safe: every Ipopt call that may use it holds this process-wide lock. Solves with the
// Eigen LDL^T (a separate factorization per Ipopt application) run concurrently.
std::mutex& IpoptMutex() {
  static std::mutex mutex;
  return mutex;
}

// The Eigen LDL^T module (ipopt_eigen_ldlt.cc), loaded once by its full path (RTLD_LOCAL: none of its symbols
// is seen by another library) and handed to Ipopt's MA27 slot with LSL_setMA27. It is looked up next to this
// library (the build tree) and in the private folder rewam/ below it (installed), then at the build and install
// paths CMake recorded. Ipopt's Pardiso slot is never used: it is filled by dlopen("libpardiso.so"), which would
// need the module to carry that SONAME.
struct EigenLdlt {
  bool loaded = false;  // the module is loaded and was handed to the MA27 slot
  std::string path;     // the library loaded, or every path tried
  std::string error;    // why it is not available
};
// Whether the module was handed to Ipopt's MA27 slot (set once LoadEigenLdlt has done it), readable without
// loading it.
std::atomic<bool> ma27_is_module{false};
const EigenLdlt& LoadEigenLdlt() {
  static const EigenLdlt state = [] {
    EigenLdlt s;
    if (LSL_isHSLLoaded() != 0 || LSL_isMA27available() != 0) {
      s.error = "Ipopt's MA27 slot is taken (an HSL library was loaded into Ipopt in this process)";
      return s;
    }
    std::vector<std::string> candidates;
    Dl_info info{};
    if (dladdr(reinterpret_cast<void*>(&LoadEigenLdlt), &info) != 0 && info.dli_fname != nullptr) {
      std::string self = info.dli_fname;
      const size_t slash = self.rfind('/');
      const std::string dir = slash == std::string::npos ? std::string(".") : self.substr(0, slash);
      candidates.push_back(dir + "/rewam/" + REWAM_IPOPT_LDLT_NAME);  // installed: the private folder
      candidates.push_back(dir + "/" + REWAM_IPOPT_LDLT_NAME);         // the build tree
    }
    candidates.emplace_back(REWAM_IPOPT_LDLT_BUILD_PATH);
    candidates.emplace_back(REWAM_IPOPT_LDLT_INSTALL_PATH);
    for (const std::string& c : candidates) {
      void* module = dlopen(c.c_str(), RTLD_NOW | RTLD_LOCAL);  // never closed: Ipopt keeps calling into it
      if (module == nullptr) {
        const char* why = dlerror();
        s.error += (s.error.empty() ? "" : "; ") + c + ": " + (why != nullptr ? why : "dlopen failed");
        continue;
      }
      const auto ad = reinterpret_cast<ma27ad_t>(dlsym(module, "rewam_ma27ad"));
      const auto bd = reinterpret_cast<ma27bd_t>(dlsym(module, "rewam_ma27bd"));
      const auto cd = reinterpret_cast<ma27cd_t>(dlsym(module, "rewam_ma27cd"));
      const auto id = reinterpret_cast<ma27id_t>(dlsym(module, "rewam_ma27id"));
      if (ad == nullptr || bd == nullptr || cd == nullptr || id == nullptr) {
        s.error += (s.error.empty() ? "" : "; ") + c + ": the MA27 entry points are missing";
        continue;
      }
      LSL_setMA27(ad, bd, cd, id);
      s.loaded = true;
      s.path = c;
      s.error.clear();
      ma27_is_module = true;
      return s;
    }
    return s;
  }();
  return state;
}

// Whether Ipopt's MA27 slot holds the module now. Ipopt's own HSL loader (LSL_loadHSL, called when a solve asks
// for an HSL routine the slot table lacks) replaces every HSL slot, MA27's included, with the library it loads
// (or with null pointers when that library lacks them); it also marks the HSL library as loaded, which
// LSL_setMA27 never does.
bool ModuleHoldsMa27Slot() { return ma27_is_module && LSL_isHSLLoaded() == 0 && LSL_isMA27available() != 0; }

// The raw option (or linear_solver value) that would make Ipopt 3.11 call its HSL loader in this solve, empty
// when none would: an HSL linear solver other than MA27, MC19 scaling, or MA28 as the dependency detector.
std::string HslLoaderTrigger(const IpoptOptions& o) {
  const auto hsl_solver = [](const std::string& v) { return v == "ma57" || v == "ma77" || v == "ma86" || v == "ma97"; };
  if (hsl_solver(o.linear_solver)) return "ipopt.linear_solver '" + o.linear_solver + "'";
  for (const auto& [name, value] : o.string_options) {
    if ((name == "linear_system_scaling" && value == "mc19") || (name == "dependency_detector" && value == "ma28")) {
      return "ipopt.string_options '" + name + "' = '" + value + "'";
    }
  }
  return {};
}

// The Ipopt linear_solver value and whether it is the module (no MUMPS lock), for IpoptOptions::linear_solver.
struct LinearSolverChoice {
  std::string ipopt_name;
  bool eigen_ldlt = false;
  std::string error;  // set when the choice cannot be honoured
};
// "auto" takes the module only with the Gauss-Newton Hessian (positive semidefinite: with Sigma and delta_w the
// (1,1) block is positive definite and the KKT matrix quasi-definite without inertia correction); with the exact
// or an L-BFGS Hessian the (1,1) block may be indefinite, and MUMPS, which pivots, is the sound choice.
LinearSolverChoice ChooseLinearSolver(const std::string& requested, IpoptOptions::Hessian hessian) {
  LinearSolverChoice c;
  if (requested == "auto" && hessian != IpoptOptions::Hessian::kGaussNewton) {
    c.ipopt_name = "mumps";
    return c;
  }
  if (requested == "eigen-ldlt" || requested == "auto") {
    const EigenLdlt& l = LoadEigenLdlt();
    if (l.loaded && ModuleHoldsMa27Slot()) {
      c.ipopt_name = "ma27";
      c.eigen_ldlt = true;
      return c;
    }
    if (requested != "auto") {
      c.error = "ipopt.linear_solver 'eigen-ldlt' is unavailable: " +
                (l.loaded ? std::string("Ipopt's MA27 slot no longer holds rewam's Eigen LDL^T (an HSL library "
                                        "was loaded into Ipopt in this process after it)")
                          : l.error);
      return c;
    }
    c.ipopt_name = "mumps";  // auto without the module
    return c;
  }
  if (requested == "ma27" && ma27_is_module) {
    // Ipopt would run rewam's module (or, once an HSL library replaced it, HSL's MA27 with the module's
    // settings) under that name: say so rather than pretend it is HSL's.
    c.error =
        "ipopt.linear_solver 'ma27': Ipopt's MA27 slot was given to rewam's Eigen LDL^T in this process (ask "
        "for 'eigen-ldlt')";
    return c;
  }
  c.ipopt_name = requested;
  return c;
}

}  // namespace

std::optional<std::string> IpoptRefusedOption(const IpoptOptions& options) {
  for (const auto& [name, value] : options.string_options) {
    if (name == "linear_solver") {
      return "ipopt.string_options 'linear_solver' = '" + value +
             "': set ipopt.linear_solver instead (it decides the lock and the slot the solve needs)";
    }
  }
  if (!ModuleHoldsMa27Slot()) return std::nullopt;
  const std::string trigger = HslLoaderTrigger(options);
  if (trigger.empty()) return std::nullopt;
  return trigger +
         " would make Ipopt load an HSL library, which replaces rewam's Eigen LDL^T in Ipopt's process-wide MA27 "
         "slot while this process uses it; not allowed once 'eigen-ldlt' (or 'auto') has been used";
}

namespace {

const char* StatusName(Ipopt::ApplicationReturnStatus s) {
  switch (s) {
    case Ipopt::Solve_Succeeded:
      return "Solve_Succeeded";
    case Ipopt::Solved_To_Acceptable_Level:
      return "Solved_To_Acceptable_Level";
    case Ipopt::Infeasible_Problem_Detected:
      return "Infeasible_Problem_Detected";
    case Ipopt::Search_Direction_Becomes_Too_Small:
      return "Search_Direction_Becomes_Too_Small";
    case Ipopt::Diverging_Iterates:
      return "Diverging_Iterates";
    case Ipopt::User_Requested_Stop:
      return "User_Requested_Stop";
    case Ipopt::Feasible_Point_Found:
      return "Feasible_Point_Found";
    case Ipopt::Maximum_Iterations_Exceeded:
      return "Maximum_Iterations_Exceeded";
    case Ipopt::Restoration_Failed:
      return "Restoration_Failed";
    case Ipopt::Error_In_Step_Computation:
      return "Error_In_Step_Computation";
    case Ipopt::Maximum_CpuTime_Exceeded:
      return "Maximum_CpuTime_Exceeded";
    case Ipopt::Not_Enough_Degrees_Of_Freedom:
      return "Not_Enough_Degrees_Of_Freedom";
    case Ipopt::Invalid_Problem_Definition:
      return "Invalid_Problem_Definition";
    case Ipopt::Invalid_Option:
      return "Invalid_Option";
    case Ipopt::Invalid_Number_Detected:
      return "Invalid_Number_Detected";
    case Ipopt::Unrecoverable_Exception:
      return "Unrecoverable_Exception";
    case Ipopt::NonIpopt_Exception_Thrown:
      return "NonIpopt_Exception_Thrown";
    case Ipopt::Insufficient_Memory:
      return "Insufficient_Memory";
    case Ipopt::Internal_Error:
      return "Internal_Error";
  }
  return "unknown";
}

// Translates Problem to Ipopt's TNLP. Every callback catches everything: Ipopt is C++ but its callers include
// Fortran (MUMPS) frames, and an exception must become a status, never unwind through them.
class Nlp final : public Ipopt::TNLP {
 public:
  // hessian: kExact or kGaussNewton (Ipopt gets our Hessian values) or kLimitedMemory (none).
  // duals: the warm start's multipliers (sizes checked by Solver::Solve), or null.
  Nlp(const Problem& problem, const double* x0, const IpoptMultipliers* duals, Clock::time_point deadline,
      IpoptOptions::Hessian hessian)
      : problem_(problem), x0_(x0), duals_(duals), deadline_(deadline), hessian_(hessian) {}

  bool get_nlp_info(Index& n, Index& m, Index& nnz_jac_g, Index& nnz_h_lag,
                    IndexStyleEnum& index_style) override {
    n = problem_.num_variables();
    m = problem_.num_constraints();
    nnz_jac_g = static_cast<Index>(problem_.jacobian_rows().size());
    nnz_h_lag = hessian_ != IpoptOptions::Hessian::kLimitedMemory
                    ? static_cast<Index>(problem_.hessian_rows().size())
                    : 0;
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
    // Only reached with warm_start_init_point: the warm start's multipliers, else zero (IpoptOptions::warm_start
    // without multipliers).
    if (init_z) {
      if (duals_ != nullptr) {
        std::copy(duals_->z_lower.data(), duals_->z_lower.data() + n, z_l);
        std::copy(duals_->z_upper.data(), duals_->z_upper.data() + n, z_u);
      } else {
        std::fill(z_l, z_l + n, 0.0);
        std::fill(z_u, z_u + n, 0.0);
      }
    }
    if (init_lambda) {
      const int m = problem_.num_constraints();
      if (duals_ != nullptr) {
        std::copy(duals_->lambda.data(), duals_->lambda.data() + m, lambda);
      } else {
        std::fill(lambda, lambda + m, 0.0);
      }
    }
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
      const std::vector<int>& rows = problem_.jacobian_rows();
      const std::vector<int>& cols = problem_.jacobian_cols();
      for (Index e = 0; e < nele_jac; ++e) {
        i_row[e] = rows[static_cast<size_t>(e)];
        j_col[e] = cols[static_cast<size_t>(e)];
      }
      return true;
    }
    return Guard([&] { return problem_.EvalConstraintJacobian(x, nullptr, values); });
  }
  bool eval_h(Index /*n*/, const Number* x, bool /*new_x*/, Number obj_factor, Index /*m*/,
              const Number* lambda, bool /*new_lambda*/, Index nele_hess, Index* i_row, Index* j_col,
              Number* values) override {
    if (values == nullptr) {
      const std::vector<int>& rows = problem_.hessian_rows();  // each call passes the structure's call_once
      const std::vector<int>& cols = problem_.hessian_cols();
      for (Index e = 0; e < nele_hess; ++e) {
        i_row[e] = rows[static_cast<size_t>(e)];
        j_col[e] = cols[static_cast<size_t>(e)];
      }
      return true;
    }
    if (hessian_ == IpoptOptions::Hessian::kGaussNewton) {
      return Guard([&] { return problem_.EvalGaussNewtonHessian(x, obj_factor, values); });
    }
    return Guard([&] { return problem_.EvalHessian(x, obj_factor, lambda, values); });
  }

  bool intermediate_callback(Ipopt::AlgorithmMode /*mode*/, Index iter, Number /*obj_value*/,
                             Number /*inf_pr*/, Number /*inf_du*/, Number /*mu*/, Number /*d_norm*/,
                             Number /*regularization_size*/, Number /*alpha_du*/, Number /*alpha_pr*/,
                             Index /*ls_trials*/, const Ipopt::IpoptData* /*ip_data*/,
                             Ipopt::IpoptCalculatedQuantities* /*ip_cq*/) override {
    iterations_ = iter;
    if (!error_.empty()) return false;
    if (Clock::now() >= deadline_) {
      deadline_hit_ = true;
      return false;
    }
    return true;
  }

  void finalize_solution(Ipopt::SolverReturn /*status*/, Index n, const Number* x, const Number* z_l, const Number* z_u,
                         Index m, const Number* /*g*/, const Number* lambda, Number /*obj_value*/,
                         const Ipopt::IpoptData* /*ip_data*/, Ipopt::IpoptCalculatedQuantities* ip_cq) override {
    if (x != nullptr) x_final_ = Eigen::Map<const Eigen::VectorXd>(x, n);
    if (z_l != nullptr && z_u != nullptr && (lambda != nullptr || m == 0)) {
      IpoptMultipliers d;
      d.z_lower = Eigen::Map<const Eigen::VectorXd>(z_l, n);
      d.z_upper = Eigen::Map<const Eigen::VectorXd>(z_u, n);
      d.lambda = m > 0 ? Eigen::VectorXd(Eigen::Map<const Eigen::VectorXd>(lambda, m)) : Eigen::VectorXd();
      if (d.z_lower.allFinite() && d.z_upper.allFinite() && d.lambda.allFinite()) duals_final_ = std::move(d);
    }
    if (ip_cq != nullptr) {
      try {
        final_nlp_error_ = ip_cq->unscaled_curr_nlp_error();
      } catch (...) {
        final_nlp_error_ = std::numeric_limits<double>::infinity();
      }
    }
  }

  [[nodiscard]] const Eigen::VectorXd& x_final() const { return x_final_; }
  [[nodiscard]] const std::optional<IpoptMultipliers>& duals_final() const { return duals_final_; }
  [[nodiscard]] const std::string& error() const { return error_; }
  [[nodiscard]] bool deadline_hit() const { return deadline_hit_; }
  [[nodiscard]] int iterations() const { return iterations_; }
  [[nodiscard]] double callback_seconds() const { return callback_seconds_; }
  [[nodiscard]] int evaluations() const { return evaluations_; }
  // Ipopt's unscaled optimality error at the returned point (inf when Ipopt did not say).
  [[nodiscard]] double final_nlp_error() const { return final_nlp_error_; }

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
  const IpoptMultipliers* duals_;
  Clock::time_point deadline_;
  IpoptOptions::Hessian hessian_;
  Eigen::VectorXd x_final_;
  std::optional<IpoptMultipliers> duals_final_;
  std::string error_;
  bool deadline_hit_ = false;
  int iterations_ = 0;
  int evaluations_ = 0;
  double callback_seconds_ = 0.0;
  double final_nlp_error_ = std::numeric_limits<double>::infinity();
};

class IpoptSolver final : public Solver {
 public:
  ~IpoptSolver() override {
    std::lock_guard<std::mutex> lock(IpoptMutex());
    app_ = nullptr;  // releases the linear solver (MUMPS) under the lock
  }
  [[nodiscard]] BackendKind kind() const override { return BackendKind::kIpopt; }
  [[nodiscard]] bool available() const override { return true; }

 protected:
  [[nodiscard]] std::optional<std::string> DoWhyCannotSolve(const Problem& problem,
                                                            const SolverOptions& options) const override {
    if (options.ipopt.hessian == IpoptOptions::Hessian::kGaussNewton) {
      for (const Term& t : problem.terms()) {
        if (t.kind == TermKind::kCost) {
          return "Gauss-Newton Hessian requested but term '" + t.name +
                 "' is a general cost (Gauss-Newton needs a least-squares cost); use kExact or kLimitedMemory";
        }
      }
    }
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
    IpoptOptions::Hessian hessian = options.ipopt.hessian;
    if (hessian == IpoptOptions::Hessian::kAuto) {
      hessian = problem.has_second_order() ? IpoptOptions::Hessian::kExact : IpoptOptions::Hessian::kLimitedMemory;
    }
    IpoptDetails details;
    details.hessian = hessian;
    const LinearSolverChoice linear = ChooseLinearSolver(options.ipopt.linear_solver, hessian);
    if (!linear.error.empty()) {
      result->status = SolveStatus::kInvalidInput;
      result->message = linear.error;
      return;
    }
    const Ipopt::ApplicationReturnStatus status =
        SolveOnce(problem, options, context, hessian, linear, t_setup, &details, result);
    // The module factors without pivoting: when Ipopt could not compute a step with it (or its restoration phase
    // failed), the same problem is solved again from the same start with MUMPS, which pivots, while time is left.
    if (linear.eigen_ldlt && (status == Ipopt::Error_In_Step_Computation || status == Ipopt::Restoration_Failed) &&
        !context.Expired()) {
      const std::string first = details.status_name;
      const double first_optimize = details.optimize_seconds;
      LinearSolverChoice mumps;
      mumps.ipopt_name = "mumps";
      IpoptDetails retry;
      retry.hessian = hessian;
      Result again;
      (void)SolveOnce(problem, options, context, hessian, mumps, Clock::now(), &retry, &again);
      retry.first_attempt = "eigen-ldlt: " + first;
      retry.optimize_seconds += first_optimize;
      again.setup_seconds += result->setup_seconds;
      again.solve_seconds += result->solve_seconds;
      again.iterations += result->iterations;
      again.backend = result->backend;
      again.message = "eigen-ldlt: " + first + "; retried with mumps: " + again.message;
      again.details = retry;
      if (again.x.size() != problem.num_variables()) {
        again.x = result->x;
        again.duals = result->duals;
      }
      again.warm_start = result->warm_start;
      again.warm_start_message = result->warm_start_message;
      *result = std::move(again);
    }
  }

  // One OptimizeTNLP with the given linear solver from context.x0; fills `details` and `result` (status, x,
  // message, timings) and returns Ipopt's status.
  Ipopt::ApplicationReturnStatus SolveOnce(const Problem& problem, const SolverOptions& options, const Context& context,
                                           IpoptOptions::Hessian hessian, const LinearSolverChoice& linear,
                                           Clock::time_point t_setup, IpoptDetails* details_out, Result* result) {
    IpoptDetails& details = *details_out;
    const bool exact = hessian != IpoptOptions::Hessian::kLimitedMemory;  // Ipopt is given Hessian values
    Ipopt::SmartPtr<Nlp> nlp = new Nlp(problem, context.x0, context.ipopt_duals, context.deadline, hessian);
    details.linear_solver = linear.eigen_ldlt ? "eigen-ldlt" : linear.ipopt_name;

    // MUMPS needs the process-wide lock; so does releasing an application that last used it.
    std::unique_lock<std::mutex> lock(IpoptMutex(), std::defer_lock);
    if (!linear.eigen_ldlt || app_uses_mumps_) {
      const Clock::time_point t_lock = Clock::now();
      lock.lock();
      details.lock_wait_seconds = SecondsSince(t_lock);
    }
    const bool console = options.verbosity >= 2;
    const Clock::time_point t_init = Clock::now();
    if (!options.ipopt.reuse_application || Ipopt::IsNull(app_) || console != app_console_ ||
        linear.ipopt_name != app_linear_) {
      app_ = new Ipopt::IpoptApplication(console);
      app_linear_ = linear.ipopt_name;
      app_console_ = console;
      app_->Options()->SetStringValue("sb", "yes");
      app_->Options()->SetIntegerValue("print_level", console ? 5 : 0);
      if (lock.owns_lock() && linear.eigen_ldlt) lock.unlock();  // the old application is released
      app_uses_mumps_ = !linear.eigen_ldlt;
      if (app_->Initialize("") != Ipopt::Solve_Succeeded) {
        result->status = SolveStatus::kNumericalFailure;
        result->message = "IpoptApplication::Initialize failed";
        app_ = nullptr;
        return Ipopt::Internal_Error;
      }
      details.initialize_seconds = SecondsSince(t_init);
    } else {
      // Every option of the last solve (raw ones included) is dropped, and this solve's are set below: a reused
      // application solves exactly as a new one would.
      app_->Options()->clear();
      app_->Options()->SetStringValue("sb", "yes");
      app_->Options()->SetIntegerValue("print_level", console ? 5 : 0);
      details.reused_application = true;
    }
    std::string bad_option;
    if (!SetOptions(options, exact, linear.ipopt_name, context.ipopt_duals != nullptr, &bad_option)) {
      result->status = SolveStatus::kInvalidInput;
      result->message = "Ipopt rejected option '" + bad_option + "'";
      app_ = nullptr;  // do not keep half-set options
      return Ipopt::Invalid_Option;
    }
    result->setup_seconds = SecondsSince(t_setup) - details.lock_wait_seconds;

    const Clock::time_point t_solve = Clock::now();
    const Ipopt::ApplicationReturnStatus status = app_->OptimizeTNLP(nlp);
    details.optimize_seconds = SecondsSince(t_solve);
    int iterations = nlp->iterations();
    if (Ipopt::IsValid(app_->Statistics())) iterations = app_->Statistics()->IterationCount();
    if (lock.owns_lock()) lock.unlock();
    result->solve_seconds = details.optimize_seconds;

    details.application_status = static_cast<int>(status);
    details.status_name = StatusName(status);
    details.callback_seconds = nlp->callback_seconds();
    details.function_evaluations = nlp->evaluations();
    result->iterations = iterations;
    if (nlp->x_final().size() == problem.num_variables()) {
      result->x = nlp->x_final();
      result->duals.ipopt = nlp->duals_final();
    }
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
      case Ipopt::Search_Direction_Becomes_Too_Small:
        // Ipopt stops when the step is too small to change x; the point is only usable when it meets Ipopt's own
        // acceptable criteria (the violation is checked by Solver::Solve against constraint_tolerance).
        if (nlp->final_nlp_error() <= options.ipopt.acceptable_tolerance) {
          result->status = SolveStatus::kAcceptable;
          result->message += " (optimality error " + std::to_string(nlp->final_nlp_error()) +
                             " <= acceptable_tolerance)";
        } else {
          result->status = SolveStatus::kNumericalFailure;
          result->message += " (optimality error " + std::to_string(nlp->final_nlp_error()) +
                             " > acceptable_tolerance " + std::to_string(options.ipopt.acceptable_tolerance) + ")";
        }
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
    if (nlp->deadline_hit() && result->status != SolveStatus::kConverged)
      result->status = SolveStatus::kTimeLimit;
    result->details = details;
    return status;
  }

 private:
  bool SetOptions(const SolverOptions& options, bool exact, const std::string& linear_solver, bool warm_duals,
                  std::string* bad) {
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
              // Ipopt 3.11 compares max_cpu_time with CPU time of the whole process (getrusage: every thread's),
              // so it cannot be a per-solve deadline: it would fire early, and differently, with other threads
              // busy. Switched off (1e300 s, out of any process's reach). The deadline is the wall clock, checked
              // in intermediate_callback after every iteration (restoration iterations included).
              num("max_cpu_time", 1e300) && str("hessian_approximation", exact ? "exact" : "limited-memory") &&
              str("linear_solver", linear_solver) && str("mu_strategy", io.mu_strategy) &&
              // rewam's module in the MA27 slot (ChooseLinearSolver): no MC19 scaling (there is no HSL), the
              // arrays it asks for and no more, a pivot tolerance that cannot be raised (it does not pivot), and
              // every system made quasi-definite: perturb_always_cd puts -delta_c I (delta_c > 0) in the (2,2)
              // block of every KKT matrix, so that with Ipopt's delta_w making the (1,1) block positive definite
              // an LDL^T without pivoting exists in any order (ipopt_eigen_ldlt.cc).
              (linear_solver != "ma27" || (str("linear_system_scaling", "none") && num("ma27_la_init_factor", 1.0) &&
                                           num("ma27_liw_init_factor", 1.0) && num("ma27_pivtol", 1e-8) &&
                                           num("ma27_pivtolmax", 1e-8) && str("perturb_always_cd", "yes"))) &&
              integer("print_level", options.verbosity >= 2 ? 5 : 0) &&
              str("print_timing_statistics", io.print_timing_statistics ? "yes" : "no") &&
              str("warm_start_init_point", io.warm_start || warm_duals ? "yes" : "no");
    if (ok && warm_duals) {
      ok = num("warm_start_bound_push", io.warm_start_bound_push) &&
           num("warm_start_bound_frac", io.warm_start_bound_push) &&
           num("warm_start_slack_bound_push", io.warm_start_bound_push) &&
           num("warm_start_slack_bound_frac", io.warm_start_bound_push) &&
           num("warm_start_mult_bound_push", io.warm_start_mult_bound_push) &&
           (io.warm_start_mu_init <= 0.0 || num("mu_init", io.warm_start_mu_init));
    }
    for (const auto& [name, value] : io.string_options) ok = ok && str(name.c_str(), value);
    for (const auto& [name, value] : io.numeric_options) ok = ok && num(name.c_str(), value);
    for (const auto& [name, value] : io.integer_options) ok = ok && integer(name.c_str(), value);
    return ok;
  }

  Ipopt::SmartPtr<Ipopt::IpoptApplication> app_;
  bool app_console_ = false;
  bool app_uses_mumps_ = false;  // the application may hold MUMPS state (released under the lock)
  std::string app_linear_;       // the linear_solver the application was made for
};

}  // namespace

std::unique_ptr<Solver> MakeIpoptSolver() { return std::make_unique<IpoptSolver>(); }

}  // namespace rewam::solvers
