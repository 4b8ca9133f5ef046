// What every backend must do beyond reaching optima: honour deadlines, turn exceptions in callbacks into
// statuses, give the same result from several threads, explain refusals, and be verified independently of its
// own word.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <ctime>
#include <iostream>
#include <stdexcept>
#include <thread>
#include <vector>

#include "backend_configs.h"
#include "rewam/core/error.h"
#include "rewam/solvers/build_info.h"
#include "rewam/solvers/examples.h"
#include "rewam/solvers/solver.h"

namespace rewam::solvers {
namespace {

using testing::AllBackendConfigs;
using testing::BackendConfig;

// Rosenbrock whose every evaluation takes 2 ms: any backend needs many evaluations, so a 20 ms budget must
// stop it.
struct SlowRosenbrock {
  template <typename T>
  bool operator()(const T* x, T* r) const {
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
    r[0] = 10.0 * (x[1] - x[0] * x[0]);
    r[1] = 1.0 - x[0];
    return true;
  }
};

// Rosenbrock that throws from its fifth evaluation on.
struct ThrowingRosenbrock {
  std::atomic<int>* calls;
  template <typename T>
  bool operator()(const T* x, T* r) const {
    if (calls->fetch_add(1) >= 4) throw std::runtime_error("functor exploded");
    r[0] = 10.0 * (x[1] - x[0] * x[0]);
    r[1] = 1.0 - x[0];
    return true;
  }
};

struct CircleConstraint {
  template <typename T>
  bool operator()(const T* x, T* c) const {
    c[0] = x[0] * x[0] + x[1] * x[1];
    return true;
  }
};

template <typename Functor>
Problem RosenbrockWith(const Functor& functor, bool constrained) {
  Problem p;
  VariableBlock x = p.AddVariables("x", 2, -kInfinity, kInfinity, 0.0);
  p.SetInitialValues(x, Eigen::Vector2d(-1.2, 1.0));
  (void)p.AddResidual<2, 2>("rosenbrock", functor, {x});
  // A constraint keeps MMA (inequalities only) in play and makes Ceres run its penalty loop.
  if (constrained) (void)p.AddConstraint<2, 1>("circle", CircleConstraint{}, {x}, -kInfinity, 1.5);
  return p;
}

class Behaviour : public ::testing::TestWithParam<BackendConfig> {
 protected:
  void SetUp() override {
    solver_ = MakeSolver(GetParam().kind);
    if (!solver_->available()) GTEST_SKIP() << GetParam().label << " not built";
  }
  std::unique_ptr<Solver> solver_;
};

TEST_P(Behaviour, HonoursTheDeadline) {
  const Problem p = RosenbrockWith(SlowRosenbrock{}, true);
  SolverOptions options = GetParam().options;
  options.time_budget_s = 0.02;
  const Result r = solver_->Solve(p, options);
  EXPECT_EQ(r.status, SolveStatus::kTimeLimit) << r.Brief();
  EXPECT_FALSE(r.usable());
  EXPECT_EQ(r.x.size(), 2);
}

TEST_P(Behaviour, AnExceptionInACallbackBecomesAStatus) {
  std::atomic<int> calls{0};
  const Problem p = RosenbrockWith(ThrowingRosenbrock{&calls}, true);
  const Result r = solver_->Solve(p, GetParam().options);
  EXPECT_EQ(r.status, SolveStatus::kNumericalFailure) << r.Brief();
  EXPECT_NE(r.message.find("functor exploded"), std::string::npos) << r.message;
}

TEST_P(Behaviour, SolvingFromSeveralThreadsGivesTheSameResultAsAlone) {
  const BackendConfig& c = GetParam();
  // The trajectory problem where it is quick (SLSQP is dense and takes seconds on 40 steps: see the
  // benchmark).
  examples::Example e = examples::BicycleCollocation(c.label == "ipopt_exact" ? 40 : 12);
  if (c.kind == BackendKind::kCeres) e = examples::BicycleShooting(15, 4.0);  // inactive: quick
  if (c.label == "nlopt_mma") e = examples::Hs035();
  if (c.label == "nlopt_auglag") e = examples::Hs071();  // seconds on the bicycle
  const Result alone = solver_->Solve(e.problem, c.options);
  ASSERT_NE(alone.status, SolveStatus::kNotSet);
  constexpr int kThreads = 4;
  std::vector<Result> results(kThreads);
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t) {
    threads.emplace_back([&, t] {
      std::unique_ptr<Solver> own = MakeSolver(c.kind);
      for (int repeat = 0; repeat < 2; ++repeat) results[t] = own->Solve(e.problem, c.options);
    });
  }
  for (std::thread& t : threads) t.join();
  for (const Result& r : results) {
    EXPECT_EQ(r.status, alone.status) << r.Brief();
    EXPECT_EQ(r.iterations, alone.iterations);
    ASSERT_EQ(r.x.size(), alone.x.size());
    EXPECT_EQ((r.x - alone.x).cwiseAbs().maxCoeff(), 0.0) << c.label;  // bitwise the same point
  }
}

TEST_P(Behaviour, ReusingTheSolverGivesTheSameResult) {
  const examples::Example e = examples::Hs071();
  SolverOptions options = GetParam().options;
  const Result first = solver_->Solve(e.problem, options);
  const Result second = solver_->Solve(e.problem, options);
  EXPECT_EQ(first.status, second.status);
  EXPECT_EQ(first.x, second.x);
  if (const auto* d = std::get_if<IpoptDetails>(&second.details)) {
    EXPECT_TRUE(d->reused_application);
  }
}

INSTANTIATE_TEST_SUITE_P(AllBackends, Behaviour, ::testing::ValuesIn(AllBackendConfigs()),
                         [](const ::testing::TestParamInfo<BackendConfig>& param_info) {
                           return param_info.param.label;
                         });

TEST(SolveStacked, MembersComeBackSeparatelyAndVerified) {
  const examples::Example hs071 = examples::Hs071();
  const examples::Example hs035 = examples::Hs035();
  const examples::Example bicycle = examples::BicycleCollocation(10);
  for (const BackendKind kind : {BackendKind::kIpopt, BackendKind::kNlopt}) {
    std::unique_ptr<Solver> solver = MakeSolver(kind);
    if (!solver->available()) continue;
    const std::vector<const Problem*> members = {&hs071.problem, &hs035.problem, &hs071.problem,
                                                 &bicycle.problem};
    const std::vector<Result> results = SolveStacked(*solver, members);
    ASSERT_EQ(results.size(), members.size());
    const Result alone = solver->Solve(bicycle.problem, SolverOptions{});
    for (std::size_t i = 0; i < results.size(); ++i) {
      const Result& r = results[i];
      SCOPED_TRACE(r.Brief());
      ASSERT_TRUE(r.usable());
      ASSERT_EQ(r.x.size(), members[i]->num_variables());
      EXPECT_LE(r.max_violation, 1e-6);
    }
    EXPECT_NEAR(results[0].cost, hs071.optimal_cost, 1e-5 * hs071.optimal_cost);
    EXPECT_NEAR(results[1].cost, hs035.optimal_cost, 1e-5);
    EXPECT_NEAR(results[2].cost, hs071.optimal_cost, 1e-5 * hs071.optimal_cost);
    EXPECT_NEAR(results[3].cost, alone.cost, 1e-5 * alone.cost);
  }
}

TEST(SolveStacked, AnInfeasibleMemberFailsTheBatchAndIsNamed) {
  std::unique_ptr<Solver> solver = MakeSolver(BackendKind::kIpopt);
  if (!solver->available()) GTEST_SKIP() << "ipopt not built";
  const examples::Example hs071 = examples::Hs071();
  const examples::Example infeasible = examples::Infeasible();
  const std::vector<Result> results = SolveStacked(*solver, {&hs071.problem, &infeasible.problem});
  ASSERT_EQ(results.size(), 2u);
  EXPECT_FALSE(results[1].usable());
  EXPECT_GT(results[1].max_violation, 1e-3);
  EXPECT_FALSE(results[0].usable());  // the batch's status: the optimality test is global
}

TEST(Capabilities, RefusalsExplainWhy) {
  const examples::Example hs071 = examples::Hs071();
  const examples::Example hs040 = examples::Hs040();
  SolverOptions options;
  std::unique_ptr<Solver> ceres = MakeSolver(BackendKind::kCeres);
  std::unique_ptr<Solver> nlopt = MakeSolver(BackendKind::kNlopt);
  if (ceres->available()) {
    const std::optional<std::string> why = ceres->WhyCannotSolve(hs071.problem, options);
    ASSERT_TRUE(why.has_value());
    EXPECT_NE(why->find("general scalar cost"), std::string::npos) << *why;
    const Result r = ceres->Solve(hs071.problem, options);
    EXPECT_EQ(r.status, SolveStatus::kInvalidInput);
    EXPECT_EQ(r.message, *why);
    SolverOptions reject;
    reject.ceres.constraint_handling = CeresOptions::ConstraintHandling::kReject;
    const std::optional<std::string> why2 = ceres->WhyCannotSolve(examples::Hs006().problem, reject);
    ASSERT_TRUE(why2.has_value());
    EXPECT_NE(why2->find("kReject"), std::string::npos) << *why2;
  }
  if (nlopt->available()) {
    SolverOptions mma;
    mma.nlopt.algorithm = NloptOptions::Algorithm::kMma;
    const std::optional<std::string> why = nlopt->WhyCannotSolve(hs040.problem, mma);
    ASSERT_TRUE(why.has_value());
    EXPECT_NE(why->find("equality"), std::string::npos) << *why;
    EXPECT_FALSE(nlopt->WhyCannotSolve(examples::Hs035().problem, mma).has_value());
  }
  std::unique_ptr<Solver> ipopt = MakeSolver(BackendKind::kIpopt);
  if (ipopt->available()) {
    SolverOptions exact;
    exact.ipopt.hessian = IpoptOptions::Hessian::kExact;
    const std::optional<std::string> why =
        ipopt->WhyCannotSolve(examples::BicycleShooting(40).problem, exact);
    ASSERT_TRUE(why.has_value());
    EXPECT_NE(why->find("kLimitedMemory"), std::string::npos) << *why;
  }
}

TEST(Capabilities, BackendsNotBuiltAreStubsThatSaySo) {
  for (const BackendBuildInfo& info : BuiltBackends()) {
    std::unique_ptr<Solver> solver = MakeSolver(BackendFromString(info.name));
    EXPECT_EQ(solver->available(), info.built) << info.name;
    if (info.built) continue;
    const Result r = solver->Solve(examples::Rosenbrock().problem, SolverOptions{});
    EXPECT_EQ(r.status, SolveStatus::kUnavailable);
    EXPECT_NE(r.message.find("REWAM_WITH_"), std::string::npos) << r.message;
  }
}

// A backend that claims convergence at an infeasible point: Solve must not believe it.
class LyingSolver final : public Solver {
 public:
  [[nodiscard]] BackendKind kind() const override { return BackendKind::kNlopt; }
  [[nodiscard]] bool available() const override { return true; }

 protected:
  [[nodiscard]] std::optional<std::string> DoWhyCannotSolve(const Problem& /*p*/,
                                                            const SolverOptions& /*o*/) const override {
    return std::nullopt;
  }
  void DoSolve(const Problem& /*p*/, const SolverOptions& /*o*/, const Context& /*c*/, Result* r) override {
    r->status = SolveStatus::kConverged;
    r->x = Eigen::Vector2d(0.0, 0.0);
  }
};

TEST(Verification, ViolationIsComputedByTheProblemNotTakenFromTheBackend) {
  const examples::Example e = examples::Infeasible();
  LyingSolver liar;
  const Result r = liar.Solve(e.problem, SolverOptions{});
  EXPECT_EQ(r.status, SolveStatus::kInfeasible);
  EXPECT_DOUBLE_EQ(r.max_violation, 3.0);  // x1 + x2 = 0 against >= 3
  EXPECT_NE(r.message.find("disk_and_halfplane"), std::string::npos) << r.message;
  EXPECT_DOUBLE_EQ(r.cost, 0.0);
}

TEST(Options, ValidateNamesTheField) {
  SolverOptions o;
  EXPECT_NO_THROW(o.Validate());
  o.max_iterations = 0;
  try {
    o.Validate();
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("max_iterations"), std::string::npos);
  }
  o = SolverOptions{};
  o.ceres.penalty_growth = 1.0;
  EXPECT_THROW(o.Validate(), Error);
  o = SolverOptions{};
  o.ipopt.mu_strategy = "fast";
  EXPECT_THROW(o.Validate(), Error);
  o = SolverOptions{};
  o.time_budget_s = 0.0;
  EXPECT_THROW(o.Validate(), Error);
  // Solve validates too, before touching the backend.
  std::unique_ptr<Solver> s = MakeSolver(BackendKind::kNlopt);
  EXPECT_THROW((void)s->Solve(examples::Rosenbrock().problem, o), Error);
  EXPECT_EQ(std::string(ToString(Result{}.status)), "not set");
  EXPECT_THROW((void)BackendFromString("snopt"), Error);
}

TEST(Options, UnknownIpoptOptionIsAStatusNotACrash) {
  std::unique_ptr<Solver> s = MakeSolver(BackendKind::kIpopt);
  if (!s->available()) GTEST_SKIP() << "ipopt not built";
  SolverOptions o;
  o.ipopt.string_options.push_back({"no_such_option", "yes"});
  const Result r = s->Solve(examples::Hs071().problem, o);
  EXPECT_EQ(r.status, SolveStatus::kInvalidInput);
  EXPECT_NE(r.message.find("no_such_option"), std::string::npos) << r.message;
  // A linear solver this Ipopt does not have (Debian's has no HSL, and there is no libhsl.so): a status too.
  SolverOptions ma27;
  ma27.ipopt.linear_solver = "ma27";
  const Result no_hsl = s->Solve(examples::Hs071().problem, ma27);
  EXPECT_EQ(no_hsl.status, SolveStatus::kInvalidInput) << no_hsl.Brief();
  // The next solve on the same solver is unaffected.
  const Result ok = s->Solve(examples::Hs071().problem, SolverOptions{});
  EXPECT_TRUE(ok.usable()) << ok.Brief();
}


// A general cost (on 25 inputs: first derivatives only, above kMaxSecondOrderInputs).
struct WideQuadratic {
  template <typename T>
  bool operator()(const T* x, T* out) const {
    out[0] = T(0.0);
    for (int i = 0; i < 25; ++i) out[0] += (x[i] - 1.0) * (x[i] - 1.0);
    return true;
  }
};

TEST(IpoptHessian, GaussNewtonRefusesAGeneralCost) {
  std::unique_ptr<Solver> s = MakeSolver(BackendKind::kIpopt);
  if (!s->available()) GTEST_SKIP() << "ipopt not built";
  Problem p;
  const VariableBlock x = p.AddVariables("x", 25);
  p.AddCost<25>("wide", WideQuadratic{}, {x});
  SolverOptions o;
  o.ipopt.hessian = IpoptOptions::Hessian::kGaussNewton;
  const std::optional<std::string> why = s->WhyCannotSolve(p, o);
  ASSERT_TRUE(why.has_value());
  EXPECT_NE(why->find("Gauss-Newton"), std::string::npos) << *why;
  EXPECT_NE(why->find("'wide' is a general cost"), std::string::npos) << *why;
  EXPECT_EQ(s->Solve(p, o).status, SolveStatus::kInvalidInput);
  // Limited memory handles it.
  o.ipopt.hessian = IpoptOptions::Hessian::kLimitedMemory;
  const Result r = s->Solve(p, o);
  ASSERT_TRUE(r.usable()) << r.Brief();
  EXPECT_NEAR(r.cost, 0.0, 1e-8);
}

TEST(IpoptLinearSolver, EigenLdltAndMumpsReachTheSameOptimum) {
  std::unique_ptr<Solver> s = MakeSolver(BackendKind::kIpopt);
  if (!s->available()) GTEST_SKIP() << "ipopt not built";
  for (const examples::Example& ex : {examples::Hs071(), examples::BicycleCollocation(40)}) {
    SCOPED_TRACE(ex.name);
    SolverOptions o;
    o.ipopt.hessian = IpoptOptions::Hessian::kExact;
    o.ipopt.linear_solver = "mumps";
    const Result mumps = s->Solve(ex.problem, o);
    ASSERT_TRUE(mumps.usable()) << mumps.Brief();
    EXPECT_EQ(std::get<IpoptDetails>(mumps.details).linear_solver, "mumps");
    // The module in Ipopt's MA27 slot.
    for (const char* name : {"eigen-ldlt"}) {
      SCOPED_TRACE(name);
      o.ipopt.linear_solver = name;
      const Result ldlt = s->Solve(ex.problem, o);
      ASSERT_TRUE(ldlt.usable()) << ldlt.Brief();
      EXPECT_NEAR(ldlt.cost, mumps.cost, 1e-6 * std::max(1.0, std::abs(mumps.cost)));
      EXPECT_LE((ldlt.x - mumps.x).lpNorm<Eigen::Infinity>(), 1e-4);
      const auto* d = std::get_if<IpoptDetails>(&ldlt.details);
      ASSERT_NE(d, nullptr);
      EXPECT_EQ(d->linear_solver, name);
    }
  }
}

// Once the module is loaded, Ipopt's "ma27" would be the module under HSL's name: refused, naming what to ask for.
TEST(IpoptLinearSolver, TheModulesSlotIsNotOfferedUnderHslsName) {
  std::unique_ptr<Solver> s = MakeSolver(BackendKind::kIpopt);
  if (!s->available()) GTEST_SKIP() << "ipopt not built";
  SolverOptions o;
  o.ipopt.linear_solver = "eigen-ldlt";
  ASSERT_TRUE(s->Solve(examples::Hs071().problem, o).usable());
  o.ipopt.linear_solver = "ma27";
  const Result r = s->Solve(examples::Hs071().problem, o);
  EXPECT_EQ(r.status, SolveStatus::kInvalidInput) << r.Brief();
  EXPECT_NE(r.message.find("'eigen-ldlt'"), std::string::npos) << r.message;
}

// Ipopt 3.11's HSL loader replaces the whole process's MA27 slot when a solve asks for another HSL routine. While
// the slot holds the module, options that would call the loader are refused before the solve, naming the option,
// and the module is still what "eigen-ldlt" solves with afterwards. A raw linear_solver is always refused (the
// field decides the lock and the slot).
TEST(IpoptLinearSolver, OptionsThatWouldReplaceTheModuleAreRefusedNamingThem) {
  std::unique_ptr<Solver> s = MakeSolver(BackendKind::kIpopt);
  if (!s->available()) GTEST_SKIP() << "ipopt not built";
  const examples::Example ex = examples::Hs071();
  SolverOptions o;
  o.ipopt.linear_solver = "eigen-ldlt";
  ASSERT_TRUE(s->Solve(ex.problem, o).usable());
  struct Case {
    std::string linear_solver;
    std::pair<std::string, std::string> raw;
    std::string named;
  };
  const std::vector<Case> cases = {
      {"ma57", {}, "ipopt.linear_solver 'ma57'"},
      {"ma86", {}, "ipopt.linear_solver 'ma86'"},
      {"ma97", {}, "ipopt.linear_solver 'ma97'"},
      {"eigen-ldlt", {"linear_system_scaling", "mc19"}, "'linear_system_scaling' = 'mc19'"},
      {"mumps", {"linear_system_scaling", "mc19"}, "'linear_system_scaling' = 'mc19'"},
      {"eigen-ldlt", {"dependency_detector", "ma28"}, "'dependency_detector' = 'ma28'"},
      {"eigen-ldlt", {"linear_solver", "mumps"}, "'linear_solver' = 'mumps': set ipopt.linear_solver"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.named);
    SolverOptions bad = o;
    bad.ipopt.linear_solver = c.linear_solver;
    if (!c.raw.first.empty()) bad.ipopt.string_options.push_back(c.raw);
    try {
      (void)s->Solve(ex.problem, bad);
      ADD_FAILURE() << "not refused";
    } catch (const rewam::Error& e) {
      EXPECT_NE(std::string(e.what()).find(c.named), std::string::npos) << e.what();
    }
  }
  // Options that do not call the loader are taken.
  SolverOptions fine = o;
  fine.ipopt.string_options.push_back({"linear_system_scaling", "none"});
  const Result r = s->Solve(ex.problem, fine);
  ASSERT_TRUE(r.usable()) << r.Brief();
  EXPECT_EQ(std::get<IpoptDetails>(r.details).linear_solver, "eigen-ldlt");
}

TEST(IpoptLinearSolver, EigenLdltSolvesRunConcurrently) {
  // No process-wide lock with the Eigen LDL^T: two threads, each with its own solver, same answers as alone.
  std::unique_ptr<Solver> reference_solver = MakeSolver(BackendKind::kIpopt);
  if (!reference_solver->available()) GTEST_SKIP() << "ipopt not built";
  SolverOptions o;
  o.ipopt.linear_solver = "eigen-ldlt";
  const examples::Example ex = examples::BicycleCollocation(40);
  const Result reference = reference_solver->Solve(ex.problem, o);
  ASSERT_TRUE(reference.usable()) << reference.Brief();
  std::vector<Result> results(4);
  std::vector<std::thread> threads;
  for (int t = 0; t < 2; ++t) {
    threads.emplace_back([&, t] {
      std::unique_ptr<Solver> s = MakeSolver(BackendKind::kIpopt);
      for (int k = 0; k < 2; ++k) results[static_cast<size_t>(2 * t + k)] = s->Solve(ex.problem, o);
    });
  }
  for (std::thread& t : threads) t.join();
  for (const Result& r : results) {
    ASSERT_TRUE(r.usable()) << r.Brief();
    EXPECT_EQ(r.x, reference.x);  // bitwise: the same arithmetic on every thread
    EXPECT_DOUBLE_EQ(std::get<IpoptDetails>(r.details).lock_wait_seconds, 0.0);
  }
}

// An indefinite Hessian of the Lagrangian: min -(x0^2 + x1^2) + 0.1 x0 on the unit disk, from an interior point
// where the Hessian is -2 I. The KKT matrices are not quasi-definite until Ipopt's inertia correction adds delta_w
// > 2; with the module (no pivoting) Ipopt sees the wrong inertia from the signs of D and corrects it, and reaches
// the optimum (-1, 0), cost -1.1, as with MUMPS. "auto" with the exact Hessian takes MUMPS.
struct NegativeSquares {
  template <typename T>
  bool operator()(const T* x, T* out) const {
    out[0] = -(x[0] * x[0] + x[1] * x[1]) + 0.1 * x[0];
    return true;
  }
};
struct SquaredRadius {
  template <typename T>
  bool operator()(const T* x, T* out) const {
    out[0] = x[0] * x[0] + x[1] * x[1];
    return true;
  }
};
TEST(IpoptLinearSolver, AnIndefiniteHessianIsCorrectedWithTheModuleAsWithMumps) {
  std::unique_ptr<Solver> s = MakeSolver(BackendKind::kIpopt);
  if (!s->available()) GTEST_SKIP() << "ipopt not built";
  Problem p;
  const VariableBlock x =
      p.AddVariables("x", Eigen::Vector2d(0.3, 0.2), Eigen::Vector2d(-2.0, -2.0), Eigen::Vector2d(2.0, 2.0));
  p.AddCost<2>("negative squares", NegativeSquares{}, {x});
  p.AddConstraint<2, 1>("disk", SquaredRadius{}, {x}, -kInfinity, 1.0);
  SolverOptions o;
  o.ipopt.hessian = IpoptOptions::Hessian::kExact;
  for (const char* name : {"eigen-ldlt", "mumps", "auto"}) {
    SCOPED_TRACE(name);
    o.ipopt.linear_solver = name;
    const Result r = s->Solve(p, o);
    ASSERT_TRUE(r.usable()) << r.Brief();
    EXPECT_NEAR(r.cost, -1.1, 1e-6);
    EXPECT_NEAR(r.x[0], -1.0, 1e-5);
    EXPECT_NEAR(r.x[1], 0.0, 1e-5);
    const auto& d = std::get<IpoptDetails>(r.details);
    EXPECT_EQ(d.linear_solver, std::string(name) == "auto" ? "mumps" : name);
    EXPECT_EQ(d.first_attempt, "");
  }
}

// A singular Gauss-Newton Hessian H = R^T R, R = [sqrt 3, 1 / sqrt 3], with a constraint x0 - 3 x1 = 1 that makes
// the KKT matrix nonsingular with the right inertia (H is positive on the constraint's null space). Without
// pivoting, the second pivot is H's own 1/3 - 1/3 cancelled to a rounding error: the module reports it as zero,
// on which Ipopt perturbs the Hessian (delta_w) and solves it. Allowed no more than 1e-6 (max_hessian_perturbation),
// less than Ipopt's first trial of 1e-4, Ipopt cannot compute a step with the module; from a feasible start its
// restoration phase refuses to start (Restoration_Failed). The problem is then solved again with MUMPS (which
// pivots and needs no perturbation) from the same start, and the result says so. (From an infeasible start the
// restoration phase runs, and whether it fails depends on Ipopt 3.11's filter, which valgrind shows reading
// uninitialised memory there: not a deterministic test.)
struct SingularResidual {
  template <typename T>
  bool operator()(const T* x, T* out) const {
    out[0] = std::sqrt(3.0) * x[0] + x[1] / std::sqrt(3.0) - 2.0;
    return true;
  }
};
TEST(IpoptLinearSolver, AStepTheModuleCannotComputeIsRetriedWithMumps) {
  std::unique_ptr<Solver> s = MakeSolver(BackendKind::kIpopt);
  if (!s->available()) GTEST_SKIP() << "ipopt not built";
  Problem p;
  const VariableBlock x = p.AddVariables("x", Eigen::Vector2d(1.0, 0.0), Eigen::Vector2d::Constant(-kInfinity),
                                         Eigen::Vector2d::Constant(kInfinity));
  p.AddResidual<2, 1>("singular", SingularResidual{}, {x});
  p.AddLinearConstraint("line", (Eigen::MatrixXd(1, 2) << 1.0, -3.0).finished(), {x}, Eigen::VectorXd::Ones(1),
                        Eigen::VectorXd::Ones(1));
  SolverOptions o;
  o.ipopt.hessian = IpoptOptions::Hessian::kGaussNewton;
  // Perturbation allowed: the module solves it itself, to MUMPS' point.
  o.ipopt.linear_solver = "mumps";
  const Result mumps = s->Solve(p, o);
  ASSERT_TRUE(mumps.usable()) << mumps.Brief();
  o.ipopt.linear_solver = "eigen-ldlt";
  const Result itself = s->Solve(p, o);
  ASSERT_TRUE(itself.usable()) << itself.Brief();
  EXPECT_EQ(std::get<IpoptDetails>(itself.details).linear_solver, "eigen-ldlt");
  EXPECT_EQ(std::get<IpoptDetails>(itself.details).first_attempt, "");
  EXPECT_LE((itself.x - mumps.x).lpNorm<Eigen::Infinity>(), 1e-8);
  // Not allowed.
  o.ipopt.numeric_options = {{"max_hessian_perturbation", 1e-6}};
  o.ipopt.linear_solver = "mumps";
  const Result capped = s->Solve(p, o);
  ASSERT_TRUE(capped.usable()) << capped.Brief();
  EXPECT_EQ(capped.x, mumps.x);
  EXPECT_EQ(std::get<IpoptDetails>(capped.details).first_attempt, "");
  for (const char* name : {"eigen-ldlt", "auto"}) {
    SCOPED_TRACE(name);
    o.ipopt.linear_solver = name;
    const Result r = s->Solve(p, o);
    ASSERT_TRUE(r.usable()) << r.Brief();
    const auto& d = std::get<IpoptDetails>(r.details);
    EXPECT_EQ(d.linear_solver, "mumps");
    EXPECT_EQ(d.first_attempt, "eigen-ldlt: Restoration_Failed");
    EXPECT_EQ(r.backend, "ipopt");
    EXPECT_NE(r.message.find("eigen-ldlt: Restoration_Failed; retried with mumps: Solve_Succeeded"), std::string::npos)
        << r.message;
    EXPECT_EQ(r.x, capped.x);  // the retry is MUMPS' solve from the same start
  }
}

// Ipopt's deadline is the wall clock checked after every iteration, never the process's CPU time: a solve under a
// deadline returns the same point whether other threads of the process are busy or not, and whether one or two
// solves run at once. Ipopt 3.11's max_cpu_time compares getrusage's CPU time of the whole process (every
// thread's) since the solve started with its value. Here two other threads burn CPU while each solve's first
// residual evaluation waits (asleep) until the process has used more CPU time than the whole budget since the
// solve began, or until 0.7 of the budget has passed on the wall clock: a deadline on process CPU time then
// fires, one on the wall clock does not. (The CPU bar is reached only when the process gets more than 1.5 cores
// during the wait; on a machine busy with other work the wait ends at 0.7 of the budget and the solve must still
// return the same point. `cpu_bar_reached` counts the solves that showed the difference.)
struct CpuGate {
  double budget_s = 0.0;
  std::atomic<int> cpu_bar_reached{0};
  static double ProcessCpu() {
    timespec t{};
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
    return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
  }
  void Wait() {
    const double cpu0 = ProcessCpu();
    const auto wall0 = std::chrono::steady_clock::now();
    const auto wall_cap = std::chrono::duration<double>(0.7 * budget_s);
    while (std::chrono::steady_clock::now() - wall0 < wall_cap) {
      if (ProcessCpu() - cpu0 >= 1.05 * budget_s) {
        ++cpu_bar_reached;
        return;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
  }
};
// Rosenbrock's residuals; the first evaluation of each solve (thread_local: one per solving thread) waits at the
// gate when there is one.
thread_local bool gate_passed = false;
struct GatedRosenbrock {
  CpuGate* gate = nullptr;
  template <typename T>
  bool operator()(const T* x, T* out) const {
    if (gate != nullptr && !gate_passed) {
      gate_passed = true;
      gate->Wait();
    }
    out[0] = 10.0 * (x[1] - x[0] * x[0]);
    out[1] = 1.0 - x[0];
    return true;
  }
};
TEST(IpoptDeadline, OtherThreadsCpuTimeNeverCutsASolveShort) {
  std::unique_ptr<Solver> reference_solver = MakeSolver(BackendKind::kIpopt);
  if (!reference_solver->available()) GTEST_SKIP() << "ipopt not built";
  CpuGate gate;
  gate.budget_s = 1.0;
  const auto make_problem = [](CpuGate* g) {
    Problem p;
    const VariableBlock x = p.AddVariables("x", Eigen::Vector2d(-1.2, 1.0), Eigen::Vector2d::Constant(-kInfinity),
                                           Eigen::Vector2d::Constant(kInfinity));
    p.AddResidual<2, 2>("rosenbrock", GatedRosenbrock{g}, {x});
    p.AddLinearConstraint("half-plane", (Eigen::MatrixXd(1, 2) << 1.0, 1.0).finished(), {x},
                          Eigen::VectorXd::Constant(1, -kInfinity), Eigen::VectorXd::Constant(1, 1.5));
    return p;
  };
  SolverOptions o;
  o.time_budget_s = gate.budget_s;
  o.ipopt.hessian = IpoptOptions::Hessian::kGaussNewton;
  const Result reference = reference_solver->Solve(make_problem(nullptr), o);
  ASSERT_EQ(reference.status, SolveStatus::kConverged) << reference.Brief();
  ASSERT_GT(reference.iterations, 3);
  std::atomic<bool> stop{false};
  std::vector<std::thread> burners;
  for (int b = 0; b < 2; ++b) {
    burners.emplace_back([&] {
      volatile double sink = 0.0;
      while (!stop) {
        for (int i = 0; i < 10000; ++i) sink = sink + 1e-9 * i;
      }
    });
  }
  std::vector<Result> results(3);
  std::thread alone([&] {  // one solve at a time
    std::unique_ptr<Solver> solver = MakeSolver(BackendKind::kIpopt);
    results[0] = solver->Solve(make_problem(&gate), o);
  });
  alone.join();
  std::vector<std::thread> threads;
  for (int t = 0; t < 2; ++t) {  // two at once
    threads.emplace_back([&, t] {
      std::unique_ptr<Solver> solver = MakeSolver(BackendKind::kIpopt);
      results[static_cast<size_t>(1 + t)] = solver->Solve(make_problem(&gate), o);
    });
  }
  for (std::thread& t : threads) t.join();
  stop = true;
  for (std::thread& b : burners) b.join();
  for (const Result& r : results) {
    EXPECT_EQ(r.status, reference.status) << r.Brief();
    EXPECT_EQ(r.iterations, reference.iterations);
    EXPECT_EQ(r.x, reference.x);  // bitwise
  }
  RecordProperty("cpu_bar_reached", gate.cpu_bar_reached.load());
  std::cout << "[          ] solves whose wait saw more process CPU time than the budget: "
            << gate.cpu_bar_reached.load() << " of 3\n";
}

TEST(CeresPenalty, AStalledViolationEndsThePenaltyRoundsEarly) {
  std::unique_ptr<Solver> s = MakeSolver(BackendKind::kCeres);
  if (!s->available()) GTEST_SKIP() << "ceres not built";
  const examples::Example ex = examples::Infeasible();  // the disk and the half-plane do not meet
  SolverOptions o;
  const Result all = s->Solve(ex.problem, o);
  o.ceres.max_stalled_rounds = 3;
  const Result early = s->Solve(ex.problem, o);
  EXPECT_FALSE(all.usable());
  EXPECT_FALSE(early.usable());
  EXPECT_EQ(early.status, SolveStatus::kInfeasible) << early.Brief();
  EXPECT_NE(early.message.find("stalled"), std::string::npos) << early.message;
  const auto& d_all = std::get<CeresDetails>(all.details);
  const auto& d_early = std::get<CeresDetails>(early.details);
  EXPECT_TRUE(d_early.stalled);
  EXPECT_FALSE(d_all.stalled);
  EXPECT_LT(d_early.penalty_rounds, d_all.penalty_rounds);
  EXPECT_LT(d_early.final_penalty, d_all.final_penalty);
  // A feasible problem is not cut short: the same optimum with and without the rule.
  for (const examples::Example& feasible : {examples::Hs006(), examples::BicycleShooting(15)}) {
    SCOPED_TRACE(feasible.name);
    SolverOptions plain;
    plain.ceres.max_penalty_rounds = 10;
    const Result a = s->Solve(feasible.problem, plain);
    plain.ceres.max_stalled_rounds = 3;
    const Result b = s->Solve(feasible.problem, plain);
    ASSERT_TRUE(a.usable()) << a.Brief();
    ASSERT_TRUE(b.usable()) << b.Brief();
    EXPECT_NEAR(a.cost, b.cost, 1e-9 * std::max(1.0, std::abs(a.cost)));
  }
  SolverOptions bad;
  bad.ceres.max_stalled_rounds = -1;
  EXPECT_THROW(bad.Validate(), Error);
}

TEST(CeresBoundsLineSearch, BothInterpolationsReachTheSameOptimumOnABoundedProblem) {
  std::unique_ptr<Solver> s = MakeSolver(BackendKind::kCeres);
  if (!s->available()) GTEST_SKIP() << "ceres not built";
  const examples::Example ex = examples::BicycleShooting(15);  // bounded controls
  using LS = CeresOptions::BoundsLineSearch;
  std::vector<Result> results;
  for (LS ls : {LS::kCubic, LS::kBisection}) {
    SolverOptions o;
    o.ceres.max_penalty_rounds = 10;
    o.ceres.bounds_line_search = ls;
    results.push_back(s->Solve(ex.problem, o));
    const Result& r = results.back();
    ASSERT_TRUE(r.usable()) << static_cast<int>(ls) << ": " << r.Brief();
    // The line search runs (Ceres runs it on every problem with bounds) and is counted over all rounds.
    EXPECT_GT(std::get<CeresDetails>(r.details).line_search_steps, 0) << static_cast<int>(ls);
    // Penalty rounds end at slightly different near-feasible points (5.3390 cubic, 5.3356 bisection).
    EXPECT_NEAR(r.cost, results.front().cost, 1e-3 * std::max(1.0, std::abs(results.front().cost)));
  }
}

// Ceres' parameter blocks are cut from the terms' inputs (runs that start, end or jump somewhere): here
// [x0 x1] [x2 x3] [x4 x5] [x6] [x7]. Terms on overlapping, scattered and reversed inputs, a bound inside a block
// and a constraint across blocks must give the optimum Ipopt finds for the same problem.
struct RunResidual {
  template <typename T>
  bool operator()(const T* x, T* r) const {  // x0..x3
    r[0] = x[0] - 1.0;
    r[1] = x[1] - x[0];
    r[2] = x[2] + x[3] - 3.0;
    r[3] = x[3] - 2.0;
    return true;
  }
};
struct ReversedResidual {
  template <typename T>
  bool operator()(const T* x, T* r) const {  // x7, x6
    r[0] = x[0] - 2.0 * x[1];
    r[1] = x[0] - 1.0;
    return true;
  }
};
struct TailResidual {
  template <typename T>
  bool operator()(const T* x, T* r) const {  // x4..x7
    r[0] = x[1] - x[0];
    r[1] = 0.5 * (x[2] + x[1] - 2.0);
    r[2] = x[3] + x[0] - 1.0;
    return true;
  }
};
struct ScatteredSum {
  template <typename T>
  bool operator()(const T* x, T* c) const {  // x0, x1, x4, x5 (an equality: Ceres' penalty rounds end once feasible)
    c[0] = x[1] + x[2] + 0.1 * (x[3] - x[0]);
    return true;
  }
};

Problem BlocksProblem(bool bounded) {
  Problem p;
  const VariableBlock x = p.AddVariables("x", 8, -10.0, 10.0, 0.0);
  if (bounded) p.SetBounds(x.Element(1), -10.0, 0.5);  // active
  p.AddResidual<4, 4>("run", RunResidual{}, {x.Segment(0, 4)});
  p.AddResidual<2, 2>("reversed", ReversedResidual{}, {x.Element(7), x.Element(6)});
  p.AddResidual<4, 3>("tail", TailResidual{}, {x.Segment(4, 4)});
  p.AddConstraint<4, 1>("scattered", ScatteredSum{}, {x.Segment(0, 2), x.Segment(4, 2)}, 3.0, 3.0);
  return p;
}

TEST(CeresParameterBlocks, TermsOnOverlappingScatteredInputsReachIpoptsOptimum) {
  std::unique_ptr<Solver> ceres = MakeSolver(BackendKind::kCeres);
  if (!ceres->available()) GTEST_SKIP() << "ceres not built";
  SolverOptions o;
  o.tolerance = 1e-10;
  o.constraint_tolerance = 1e-8;
  o.ceres.max_penalty_rounds = 30;
  o.ceres.function_tolerance = 1e-15;
  o.ceres.parameter_tolerance = 1e-15;
  for (const bool bounded : {false, true}) {
    SCOPED_TRACE(bounded ? "x1 <= 0.5" : "no bound");
    const Problem p = BlocksProblem(bounded);
    const Result c = ceres->Solve(p, o);
    const Result i = MakeSolver(BackendKind::kIpopt)->Solve(p, o);
    ASSERT_TRUE(c.usable()) << c.Brief();
    ASSERT_TRUE(i.usable()) << i.Brief();
    EXPECT_NEAR(c.x[1] + c.x[4] + 0.1 * (c.x[5] - c.x[0]), 3.0, 1e-7);
    if (!bounded) {
      for (int k = 0; k < 8; ++k) EXPECT_NEAR(c.x[k], i.x[k], 1e-6) << "x" << k;
      continue;
    }
    // The bound lands on x1 and nowhere else. Ceres' projected steps stall next to an active bound (699
    // iterations, x0 0.678 against Ipopt's 0.695, the same bit for bit with one block per variable), so the rest
    // is compared loosely: a bound, a value or a Jacobian column on the wrong variable fails it.
    EXPECT_NEAR(i.x[1], 0.5, 1e-7);
    EXPECT_NEAR(c.x[1], 0.5, 1e-7);
    for (int k = 0; k < 8; ++k) EXPECT_NEAR(c.x[k], i.x[k], 0.05) << "x" << k;
  }
}
}  // namespace
}  // namespace rewam::solvers
