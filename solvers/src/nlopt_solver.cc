// The NLopt backend through NLopt's C API (see solver.h for the declared behaviour). NLopt's callbacks are C
// function pointers: each catches everything, records the message and forces a stop.
// Deadline: nlopt's maxtime and a forced stop from the callbacks once the wall clock passes it. Between two
// callbacks SLSQP solves its dense least-squares subproblem, which on the refiner's problems can take longer than a
// whole small budget; so nlopt_optimize runs on a worker thread, and when the deadline passes first the call returns
// the last point evaluated (status kTimeLimit) and leaves the worker to stop at its next callback, which then no
// longer touches the problem (the callbacks hold one mutex while they touch the problem, and the caller takes it
// to give up; the dense copies into NLopt's arrays run outside it).
#include <nlopt.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstring>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "solver_internal.h"

namespace rewam::solvers {
namespace {

// One constraint row as NLopt sees it: sign * (c_row - bound) <= 0, or c_row - bound = 0.
struct Row {
  int row;
  double sign;
  double bound;
};

struct CallbackData {
  const Problem* problem = nullptr;
  nlopt_opt opt = nullptr;
  Clock::time_point deadline;
  std::vector<Row> inequalities, equalities;
  std::vector<std::vector<int>> inequality_targets, equality_targets;  // problem row -> NLopt rows
  std::string error;
  bool deadline_hit = false;
  int evaluations = 0;
  // Constraint values and Jacobian at the last x, shared by the inequality and equality callbacks, and the
  // Jacobian's structure copied from the problem: written and read by the worker alone, so the dense scatter
  // into NLopt's arrays runs outside `mutex` and never touches the problem.
  std::vector<double> cached_x, c, jac;
  std::vector<int> jac_rows, jac_cols;
  bool cache_valid = false;
  bool cache_ok = false;
  // Worker thread (see the file comment): `mutex` is held by every callback and by the caller when it gives up;
  // `abandoned` set means the caller has returned and the problem must not be touched; `last_x` is the last point
  // the objective was evaluated at; `done` with `code` and `f` when nlopt_optimize returned.
  std::mutex mutex;
  std::condition_variable finished;  // notified when nlopt_optimize returned and when longest_hold_s grows
  bool abandoned = false, done = false;
  double longest_hold_s = 0.0;  // the longest a callback has held `mutex` (one evaluation of the problem)
  std::vector<double> last_x, x;
  double f = 0.0;
  nlopt_result code = NLOPT_FAILURE;
};

// Declared right after taking `mutex`, so that it runs while the callback still holds it: records how long the
// callback held it, which the caller subtracts from its deadline.
struct HoldClock {
  CallbackData* d;
  Clock::time_point since = Clock::now();
  HoldClock(const HoldClock&) = delete;
  HoldClock& operator=(const HoldClock&) = delete;
  ~HoldClock() {
    const double held = SecondsSince(since);
    if (held > d->longest_hold_s) {
      d->longest_hold_s = held;
      d->finished.notify_all();
    }
  }
};

bool StopRequested(CallbackData* d) {
  if (d->abandoned) {
    nlopt_force_stop(d->opt);
    return true;
  }
  if (!d->error.empty()) return true;
  if (Clock::now() >= d->deadline) {
    d->deadline_hit = true;
    nlopt_force_stop(d->opt);
    return true;
  }
  return false;
}

void Fail(CallbackData* d, const std::string& what) {
  if (d->error.empty()) d->error = what;
  nlopt_force_stop(d->opt);
}

double Objective(unsigned n, const double* x, double* grad, void* data) noexcept {
  auto* d = static_cast<CallbackData*>(data);
  try {
    const std::lock_guard<std::mutex> lock(d->mutex);
    const HoldClock hold{d};
    if (StopRequested(d)) {
      if (grad != nullptr) std::fill(grad, grad + n, 0.0);
      return HUGE_VAL;
    }
    ++d->evaluations;
    d->last_x.assign(x, x + n);
    double f = 0.0;
    const bool ok = grad != nullptr ? d->problem->EvalCostGradient(x, &f, grad) : d->problem->EvalCost(x, &f);
    if (!ok) Fail(d, "the cost could not be evaluated (a functor failed or gave a non-finite value)");
    return ok ? f : HUGE_VAL;
  } catch (const std::exception& e) {
    Fail(d, std::string("exception in the cost: ") + e.what());
  } catch (...) {
    Fail(d, "unknown exception in the cost");
  }
  return HUGE_VAL;
}

bool UpdateCache(CallbackData* d, unsigned n, const double* x) {
  if (d->cache_valid && std::memcmp(d->cached_x.data(), x, n * sizeof(double)) == 0) return d->cache_ok;
  d->cached_x.assign(x, x + n);
  d->cache_valid = true;
  d->cache_ok = d->problem->EvalConstraintJacobian(x, d->c.data(), d->jac.data());
  return d->cache_ok;
}

// Holds `mutex` only while it may touch the problem (the stop test and the evaluation into the cache): the dense
// m x n fill and scatter below can take longer than a small budget on a large problem, and the caller giving up
// at the deadline must not wait for them.
void Constraints(const std::vector<Row>& rows, unsigned m, double* result, unsigned n, const double* x,
                 double* grad, CallbackData* d) {
  bool ok = false;
  {
    const std::lock_guard<std::mutex> lock(d->mutex);
    const HoldClock hold{d};
    ok = !StopRequested(d) && UpdateCache(d, n, x);
    if (!ok && d->error.empty() && !d->deadline_hit) Fail(d, "the constraints could not be evaluated");
  }
  if (!ok) {
    std::fill(result, result + m, 0.0);
    if (grad != nullptr) std::fill(grad, grad + static_cast<std::size_t>(m) * n, 0.0);
    return;
  }
  for (unsigned i = 0; i < m; ++i) result[i] = rows[i].sign * (d->c[rows[i].row] - rows[i].bound);
  if (grad == nullptr) return;
  std::fill(grad, grad + static_cast<std::size_t>(m) * n, 0.0);
  // Scatter the sparse Jacobian into NLopt's dense row-major m x n gradient. `targets` lists, per problem
  // row, the NLopt rows made from it (a two-sided row gives two inequalities); built once per set of rows.
  const std::vector<std::vector<int>>& targets =
      &rows == &d->inequalities ? d->inequality_targets : d->equality_targets;
  for (std::size_t e = 0; e < d->jac.size(); ++e) {
    for (int i : targets[d->jac_rows[e]]) {
      grad[static_cast<std::size_t>(i) * n + d->jac_cols[e]] += rows[i].sign * d->jac[e];
    }
  }
}

std::vector<std::vector<int>> Targets(const std::vector<Row>& rows, int num_constraints) {
  std::vector<std::vector<int>> targets(static_cast<std::size_t>(num_constraints));
  for (std::size_t i = 0; i < rows.size(); ++i) targets[rows[i].row].push_back(static_cast<int>(i));
  return targets;
}

void Inequalities(unsigned m, double* result, unsigned n, const double* x, double* grad,
                  void* data) noexcept {
  auto* d = static_cast<CallbackData*>(data);
  try {
    Constraints(d->inequalities, m, result, n, x, grad, d);
  } catch (const std::exception& e) {
    Fail(d, std::string("exception in the constraints: ") + e.what());
  } catch (...) {
    Fail(d, "unknown exception in the constraints");
  }
}

void Equalities(unsigned m, double* result, unsigned n, const double* x, double* grad, void* data) noexcept {
  auto* d = static_cast<CallbackData*>(data);
  try {
    Constraints(d->equalities, m, result, n, x, grad, d);
  } catch (const std::exception& e) {
    Fail(d, std::string("exception in the constraints: ") + e.what());
  } catch (...) {
    Fail(d, "unknown exception in the constraints");
  }
}

struct OptDeleter {
  void operator()(nlopt_opt o) const { nlopt_destroy(o); }
};
using OptPtr = std::unique_ptr<std::remove_pointer_t<nlopt_opt>, OptDeleter>;

class NloptSolver final : public Solver {
 public:
  [[nodiscard]] BackendKind kind() const override { return BackendKind::kNlopt; }
  [[nodiscard]] bool available() const override { return true; }

 protected:
  [[nodiscard]] std::optional<std::string> DoWhyCannotSolve(const Problem& problem,
                                                            const SolverOptions& options) const override {
    if (options.nlopt.algorithm == NloptOptions::Algorithm::kMma && problem.num_equalities() > 0) {
      for (int r = 0; r < problem.num_constraints(); ++r) {
        if (problem.constraint_lower()[r] == problem.constraint_upper()[r]) {
          return "NLopt's MMA takes inequality constraints only, and the problem has " +
                 std::to_string(problem.num_equalities()) +
                 " equality rows (first: " + problem.ConstraintName(r) + "); use SLSQP or AUGLAG";
        }
      }
    }
    return std::nullopt;
  }

  void DoSolve(const Problem& problem, const SolverOptions& options, const Context& context,
               Result* result) override {
    const Clock::time_point t_setup = Clock::now();
    const unsigned n = static_cast<unsigned>(problem.num_variables());
    const NloptOptions& no = options.nlopt;
    nlopt_algorithm algorithm = NLOPT_LD_SLSQP;
    if (no.algorithm == NloptOptions::Algorithm::kAuglagLbfgs) algorithm = NLOPT_LD_AUGLAG;
    if (no.algorithm == NloptOptions::Algorithm::kMma) algorithm = NLOPT_LD_MMA;
    // Shared with the worker thread, which may outlive this call (see the file comment).
    const std::shared_ptr<std::remove_pointer_t<nlopt_opt>> opt(nlopt_create(algorithm, n), OptDeleter());
    if (!opt) {
      result->status = SolveStatus::kNumericalFailure;
      result->message = "nlopt_create failed";
      return;
    }
    NloptDetails details;
    details.algorithm = nlopt_algorithm_name(algorithm);

    const auto shared = std::make_shared<CallbackData>();
    CallbackData& data = *shared;
    data.problem = &problem;
    data.opt = opt.get();
    data.deadline = context.deadline;
    data.c.resize(static_cast<std::size_t>(problem.num_constraints()));
    data.jac.resize(problem.jacobian_rows().size());
    data.jac_rows.assign(problem.jacobian_rows().begin(), problem.jacobian_rows().end());
    data.jac_cols.assign(problem.jacobian_cols().begin(), problem.jacobian_cols().end());
    for (int r = 0; r < problem.num_constraints(); ++r) {
      const double lo = problem.constraint_lower()[r], up = problem.constraint_upper()[r];
      if (lo == up) {
        data.equalities.push_back({r, 1.0, lo});
        continue;
      }
      if (std::isfinite(up)) data.inequalities.push_back({r, 1.0, up});
      if (std::isfinite(lo)) data.inequalities.push_back({r, -1.0, lo});
    }
    data.inequality_targets = Targets(data.inequalities, problem.num_constraints());
    data.equality_targets = Targets(data.equalities, problem.num_constraints());

    std::vector<nlopt_result> codes;
    codes.push_back(nlopt_set_lower_bounds(opt.get(), problem.lower().data()));
    codes.push_back(nlopt_set_upper_bounds(opt.get(), problem.upper().data()));
    codes.push_back(nlopt_set_min_objective(opt.get(), Objective, &data));
    const double constraint_tol = 0.1 * options.constraint_tolerance;
    if (!data.inequalities.empty()) {
      std::vector<double> tol(data.inequalities.size(), constraint_tol);
      codes.push_back(nlopt_add_inequality_mconstraint(
          opt.get(), static_cast<unsigned>(data.inequalities.size()), Inequalities, &data, tol.data()));
    }
    if (!data.equalities.empty()) {
      std::vector<double> tol(data.equalities.size(), constraint_tol);
      codes.push_back(nlopt_add_equality_mconstraint(opt.get(), static_cast<unsigned>(data.equalities.size()),
                                                     Equalities, &data, tol.data()));
    }
    codes.push_back(nlopt_set_ftol_rel(opt.get(), no.ftol_rel));
    codes.push_back(nlopt_set_xtol_rel(opt.get(), no.xtol_rel));
    codes.push_back(nlopt_set_maxeval(opt.get(), options.max_iterations));
    codes.push_back(nlopt_set_maxtime(opt.get(), std::max(1e-3, context.RemainingSeconds())));
    if (algorithm == NLOPT_LD_AUGLAG) {
      OptPtr local(nlopt_create(NLOPT_LD_LBFGS, n));
      codes.push_back(nlopt_set_ftol_rel(local.get(), no.inner_ftol_rel));
      codes.push_back(nlopt_set_xtol_rel(local.get(), no.xtol_rel));
      codes.push_back(nlopt_set_vector_storage(local.get(), static_cast<unsigned>(no.lbfgs_storage)));
      codes.push_back(nlopt_set_local_optimizer(opt.get(), local.get()));  // NLopt copies it
    }
    if (std::any_of(codes.begin(), codes.end(), [](nlopt_result c) { return c < 0; })) {
      result->status = SolveStatus::kInvalidInput;
      result->message = std::string("NLopt rejected the set-up: ") + nlopt_get_errmsg(opt.get());
      return;
    }
    // NLopt wants a start inside the bounds.
    std::vector<double> x(context.x0, context.x0 + n);
    for (unsigned i = 0; i < n; ++i) x[i] = std::clamp(x[i], problem.lower()[i], problem.upper()[i]);
    result->setup_seconds = SecondsSince(t_setup);

    const Clock::time_point t_solve = Clock::now();
    data.x = std::move(x);
    std::thread worker([shared, opt] {
      double f = 0.0;
      const nlopt_result code = nlopt_optimize(opt.get(), shared->x.data(), &f);
      const std::lock_guard<std::mutex> lock(shared->mutex);
      shared->f = f;
      shared->code = code;
      shared->done = true;
      shared->finished.notify_all();
    });
    std::unique_lock<std::mutex> lock(data.mutex);
    bool abandoned = false;
    if (context.deadline == Clock::time_point::max()) {
      data.finished.wait(lock, [&] { return data.done; });
    } else {
      // Giving up needs the mutex, which a callback holds while it evaluates the problem: aim at the deadline less
      // the longest such hold seen so far (re-aimed when it grows), so that the call returns by the deadline
      // even when it has to wait for one evaluation.
      while (!data.done) {
        const Clock::time_point aim = context.deadline - std::chrono::duration_cast<Clock::duration>(
                                                             std::chrono::duration<double>(data.longest_hold_s));
        if (Clock::now() >= aim) break;
        data.finished.wait_until(lock, aim);
      }
      if (!data.done) {
        data.abandoned = true;  // no callback runs now (this thread holds the mutex); none will touch the problem
        data.deadline_hit = true;
        abandoned = true;
      }
    }
    const nlopt_result code = abandoned ? NLOPT_MAXTIME_REACHED : data.code;
    x = abandoned ? (data.last_x.size() == n ? data.last_x : std::vector<double>(context.x0, context.x0 + n))
                  : data.x;
    const int evaluations = data.evaluations;
    lock.unlock();
    if (abandoned) {
      worker.detach();  // it stops at its next callback and frees what it shares
    } else {
      worker.join();
    }
    result->solve_seconds = SecondsSince(t_solve);
    if (abandoned) {
      for (unsigned i = 0; i < n; ++i) x[i] = std::clamp(x[i], problem.lower()[i], problem.upper()[i]);
    }

    details.result_code = static_cast<int>(code);
    details.result_name = nlopt_result_to_string(code);
    details.function_evaluations = evaluations;
    result->iterations = evaluations;
    result->x = Eigen::Map<const Eigen::VectorXd>(x.data(), n);
    result->message = details.result_name;
    switch (code) {
      case NLOPT_SUCCESS:
      case NLOPT_STOPVAL_REACHED:
      case NLOPT_FTOL_REACHED:
      case NLOPT_XTOL_REACHED:
        result->status = SolveStatus::kConverged;
        break;
      case NLOPT_ROUNDOFF_LIMITED:
        result->status = SolveStatus::kAcceptable;
        break;
      case NLOPT_MAXEVAL_REACHED:
        result->status = SolveStatus::kIterationLimit;
        break;
      case NLOPT_MAXTIME_REACHED:
        result->status = SolveStatus::kTimeLimit;
        break;
      case NLOPT_INVALID_ARGS:
        result->status = SolveStatus::kInvalidInput;
        break;
      default:  // FAILURE, OUT_OF_MEMORY, FORCED_STOP
        result->status = SolveStatus::kNumericalFailure;
        break;
    }
    lock.lock();  // the worker may still be running when it was abandoned
    if (!data.error.empty() && !abandoned) {
      result->status = SolveStatus::kNumericalFailure;
      result->message = data.error;
    } else if (data.deadline_hit) {
      result->status = SolveStatus::kTimeLimit;
      result->message = "deadline reached after " + std::to_string(evaluations) + " evaluations" +
                        (abandoned ? " (inside an iteration: the last point evaluated)" : "");
    }
    lock.unlock();
    result->details = details;
  }
};

}  // namespace

std::unique_ptr<Solver> MakeNloptSolver() { return std::make_unique<NloptSolver>(); }

}  // namespace rewam::solvers
