// Every backend on the same problems with known optima (examples.h). The problems a backend cannot take are a
// table (ExpectedRefusals): each listed refusal must happen with its reason, and is a pass; a refusal not listed,
// or a listed one that no longer happens, fails. A backend this build was configured without (a stub) must refuse
// every case naming its build option. The infeasible problem must never come back usable.
#include <gtest/gtest.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <iostream>
#include <string>

#include "backend_configs.h"
#include "rewam/solvers/examples.h"
#include "rewam/solvers/solver.h"

namespace rewam::solvers {
namespace {

using testing::AllBackendConfigs;
using testing::BackendConfig;

struct Case {
  BackendConfig config;
  int example;  // index into examples::Classic()
  std::string name;
};

void PrintTo(const Case& c, std::ostream* os) { *os << c.name; }

std::vector<Case> AllCases() {
  std::vector<Case> cases;
  const std::vector<examples::Example> classic = examples::Classic();
  for (const BackendConfig& c : AllBackendConfigs()) {
    for (std::size_t i = 0; i < classic.size(); ++i) {
      cases.push_back({c, static_cast<int>(i), c.label + "_" + classic[i].name});
    }
  }
  return cases;
}

// The capability refusals the suite expects: backend setting (backend_configs.h), example, and what the reason
// must say.
struct ExpectedRefusal {
  std::string config;
  std::string example;
  std::string reason;
};
const std::vector<ExpectedRefusal>& ExpectedRefusals() {
  static const std::vector<ExpectedRefusal> table = [] {
    std::vector<ExpectedRefusal> t;
    // A general scalar cost: Gauss-Newton needs least squares, and so does Ceres.
    for (const char* example : {"hs035", "hs040", "hs071"}) {
      t.push_back({"ipopt_gauss_newton", example, "Gauss-Newton needs a least-squares cost"});
      t.push_back({"ceres", example, "Ceres solves nonlinear least squares, and cost term 'objective'"});
      t.push_back({"ceres_bisection", example, "Ceres solves nonlinear least squares, and cost term 'objective'"});
    }
    // Equality constraints: MMA takes inequalities only.
    t.push_back({"nlopt_mma", "hs006", "MMA takes inequality constraints only, and the problem has 1 equality"});
    t.push_back({"nlopt_mma", "hs040", "MMA takes inequality constraints only, and the problem has 3 equality"});
    t.push_back({"nlopt_mma", "hs071", "MMA takes inequality constraints only, and the problem has 1 equality"});
    t.push_back({"nlopt_mma", "bicycle_collocation_15",
                 "MMA takes inequality constraints only, and the problem has 75 equality"});
    return t;
  }();
  return table;
}
const ExpectedRefusal* FindExpectedRefusal(const std::string& config, const std::string& example) {
  for (const ExpectedRefusal& e : ExpectedRefusals()) {
    if (e.config == config && e.example == example) return &e;
  }
  return nullptr;
}

// Checks the refusal of `config` on `example`, when one is due: the stub's (backend not built) or the table's.
// Returns true when the case was a refusal (checked here), false when the backend must solve it.
bool CheckRefusal(const BackendConfig& config, const examples::Example& example) {
  std::unique_ptr<Solver> solver = MakeSolver(config.kind);
  const std::optional<std::string> why = solver->WhyCannotSolve(example.problem, config.options);
  const std::string where = config.label + " on " + example.name;
  if (!solver->available()) {
    std::string option = ToString(config.kind);
    for (char& ch : option) ch = static_cast<char>(std::toupper(static_cast<unsigned char>(ch)));
    EXPECT_TRUE(why.has_value()) << where << ": a backend that was not built must say so";
    if (why) {
      EXPECT_NE(why->find("was not built (REWAM_WITH_" + option + "=OFF)"), std::string::npos) << *why;
    }
    const Result r = solver->Solve(example.problem, config.options);
    EXPECT_EQ(r.status, SolveStatus::kUnavailable) << where;
    EXPECT_FALSE(r.usable());
    if (why) {
      EXPECT_EQ(r.message, *why);
    }
    return true;
  }
  const ExpectedRefusal* expected = FindExpectedRefusal(config.label, example.name);
  if (expected == nullptr) {
    EXPECT_FALSE(why.has_value()) << where << ": refused but not in ExpectedRefusals: " << why.value_or("");
    return why.has_value();
  }
  EXPECT_TRUE(why.has_value()) << where << ": ExpectedRefusals lists a refusal that no longer happens";
  if (!why) return false;
  EXPECT_NE(why->find(expected->reason), std::string::npos) << where << ": " << *why;
  // The solve comes back with the same reason and a status, not a crash.
  const Result r = solver->Solve(example.problem, config.options);
  EXPECT_EQ(r.status, SolveStatus::kInvalidInput) << where;
  EXPECT_FALSE(r.usable());
  EXPECT_EQ(r.message, *why);
  return true;
}

// Every entry of the table names a backend setting and an example the suites run (a renamed one would make its
// entry dead).
TEST(ConformanceTable, EveryExpectedRefusalNamesARunCase) {
  std::vector<std::string> examples_run;
  for (const examples::Example& e : examples::Classic()) examples_run.push_back(e.name);
  examples_run.push_back(examples::BicycleCollocation(15).name);
  std::vector<std::string> labels;
  for (const BackendConfig& c : AllBackendConfigs()) labels.push_back(c.label);
  for (const ExpectedRefusal& e : ExpectedRefusals()) {
    EXPECT_NE(std::find(labels.begin(), labels.end(), e.config), labels.end()) << e.config;
    EXPECT_NE(std::find(examples_run.begin(), examples_run.end(), e.example), examples_run.end()) << e.example;
  }
}

class Conformance : public ::testing::TestWithParam<Case> {};

TEST_P(Conformance, ReachesTheKnownOptimumOrRefusesWithAReason) {
  const Case& c = GetParam();
  const examples::Example example = std::move(examples::Classic()[c.example]);
  if (CheckRefusal(c.config, example)) return;
  std::unique_ptr<Solver> solver = MakeSolver(c.config.kind);
  const Result r = solver->Solve(example.problem, c.config.options);
  SCOPED_TRACE(r.Brief());
  EXPECT_NE(r.status, SolveStatus::kNotSet);
  EXPECT_EQ(r.backend, ToString(c.config.kind));
  if (!example.feasible) {
    EXPECT_FALSE(r.usable()) << "an infeasible problem came back as " << ToString(r.status);
    EXPECT_GT(r.max_violation, c.config.options.constraint_tolerance);
    return;
  }
  ASSERT_TRUE(r.usable()) << ToString(r.status) << ": " << r.message;
  EXPECT_LE(r.max_violation, c.config.options.constraint_tolerance);
  EXPECT_NEAR(r.cost, example.optimal_cost, 1e-5 * std::max(1.0, std::abs(example.optimal_cost)));
  ASSERT_EQ(r.x.size(), example.optimal_x.size());
  for (int i = 0; i < r.x.size(); ++i) EXPECT_NEAR(r.x[i], example.optimal_x[i], 2e-3) << "x[" << i << "]";
  EXPECT_GT(r.iterations, 0);
  EXPECT_GE(r.setup_seconds, 0.0);
  EXPECT_GT(r.solve_seconds, 0.0);
  EXPECT_FALSE(std::holds_alternative<std::monostate>(r.details));
}

INSTANTIATE_TEST_SUITE_P(AllBackends, Conformance, ::testing::ValuesIn(AllCases()),
                         [](const ::testing::TestParamInfo<Case>& param_info) {
                           return param_info.param.name;
                         });

// The kinematic bicycle: collocation (equalities) for Ipopt and NLopt, single shooting for Ceres. Both forms
// discretise the same optimal-control problem, so their optima must agree with Ipopt's on the collocation
// form. By default (1.5 s lane change) the lateral-acceleration and yaw-rate limits are active at the
// optimum.
struct BicycleCase {
  std::string name;
  BackendConfig config;
  int steps = 40;
  double lane_change_s = examples::kDefaultLaneChangeSeconds;
  double relative_tolerance = 1e-3;  // on the cost against the reference optimum
  bool must_converge = true;         // false: a non-usable status is accepted, a wrong "usable" never is
};

std::vector<BicycleCase> BicycleCases() {
  std::vector<BicycleCase> cases;
  for (const BackendConfig& c : AllBackendConfigs()) {
    if (c.kind == BackendKind::kIpopt) {
      cases.push_back({c.label + "_active_40", c});
    } else if (c.label == "nlopt_slsqp") {
      // SLSQP is dense, O(n^3) per iteration: seconds on 40 steps (see the benchmark), so 15 steps here.
      cases.push_back({c.label + "_active_15", c, 15});
    } else if (c.label == "nlopt_auglag") {
      cases.push_back({c.label + "_inactive_40", c, 40, 4.0});
      // Known limitation: with active limits AUGLAG + L-BFGS stalls near its start (cost 190 against 7.6
      // after 20000 evaluations). It must then say so, not claim success.
      BackendConfig capped = c;
      capped.options.max_iterations = 3000;  // enough to show the stall, cheap enough for the suite
      cases.push_back({c.label + "_active_40_no_false_success", capped, 40,
                       examples::kDefaultLaneChangeSeconds, 1e-3, false});
    } else if (c.label == "nlopt_mma") {
      cases.push_back({c.label + "_refuses", c, 15});
    } else if (c.kind == BackendKind::kCeres) {
      cases.push_back({c.label + "_inactive_40", c, 40, 4.0});
      // Known limitation: with active limits the augmented-Lagrangian residuals leave Levenberg-Marquardt
      // ~1.4 % above the optimum (feasible); 2 % is what is asserted.
      cases.push_back({c.label + "_active_15", c, 15, examples::kDefaultLaneChangeSeconds, 2e-2});
    }
  }
  return cases;
}

void PrintTo(const BicycleCase& c, std::ostream* os) { *os << c.name; }

class Bicycle : public ::testing::TestWithParam<BicycleCase> {};

TEST_P(Bicycle, SolvesTheTrajectoryProblemFeasibly) {
  const BicycleCase& bc = GetParam();
  const BackendConfig& c = bc.config;
  std::unique_ptr<Solver> solver = MakeSolver(c.kind);
  const bool shooting = c.kind == BackendKind::kCeres;
  const examples::Example example = shooting ? examples::BicycleShooting(bc.steps, bc.lane_change_s)
                                             : examples::BicycleCollocation(bc.steps, bc.lane_change_s);
  const SolverOptions& options = c.options;
  if (CheckRefusal(c, example)) return;
  const Result r = solver->Solve(example.problem, options);
  SCOPED_TRACE(r.Brief());
  const double reference_cost = [&] {
    const examples::Example col = examples::BicycleCollocation(bc.steps, bc.lane_change_s);
    std::unique_ptr<Solver> ipopt = MakeSolver(BackendKind::kIpopt);
    const Result ref = ipopt->Solve(col.problem, SolverOptions{});
    return ref.usable() ? ref.cost : std::nan("");
  }();
  if (!bc.must_converge) {
    std::cout << "[   NOTE   ] " << bc.name << ": " << r.Brief() << "\n";
    if (r.usable() && !std::isnan(reference_cost)) {
      EXPECT_NEAR(r.cost, reference_cost, bc.relative_tolerance * reference_cost) << "a wrong success";
    }
    return;
  }
  ASSERT_TRUE(r.usable()) << ToString(r.status) << ": " << r.message;
  EXPECT_LE(r.max_violation, options.constraint_tolerance);
  if (std::isnan(reference_cost)) GTEST_SKIP() << "no Ipopt reference in this build";
  EXPECT_NEAR(r.cost, reference_cost, bc.relative_tolerance * reference_cost);
  // The control sequence reproduces the states of the collocation solution (dynamic consistency).
  if (!shooting) {
    const int steps = bc.steps;
    Eigen::MatrixXd controls(steps, 2);
    for (int k = 0; k < steps; ++k) controls.row(k) = r.x.segment<2>(5 * steps + 2 * k).transpose();
    const Eigen::MatrixXd states = examples::BicycleRollout(controls);
    for (int k = 1; k <= steps; ++k) {
      EXPECT_LT((states.row(k).transpose() - r.x.segment<5>(5 * (k - 1))).cwiseAbs().maxCoeff(), 1e-4) << k;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(AllBackends, Bicycle, ::testing::ValuesIn(BicycleCases()),
                         [](const ::testing::TestParamInfo<BicycleCase>& param_info) {
                           return param_info.param.name;
                         });

}  // namespace
}  // namespace rewam::solvers
