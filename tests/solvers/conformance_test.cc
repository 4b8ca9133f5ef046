// Every backend on the same problems with known optima (examples.h). A backend that cannot take a problem is
// skipped with its reason; the infeasible problem must never come back usable.
#include <gtest/gtest.h>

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

class Conformance : public ::testing::TestWithParam<Case> {};

TEST_P(Conformance, ReachesTheKnownOptimumOrRefusesWithAReason) {
  const Case& c = GetParam();
  const examples::Example example = std::move(examples::Classic()[c.example]);
  std::unique_ptr<Solver> solver = MakeSolver(c.config.kind);
  if (std::optional<std::string> why = solver->WhyCannotSolve(example.problem, c.config.options)) {
    // The refusal must say something and the solve must come back with a status, not a crash.
    const Result refused = solver->Solve(example.problem, c.config.options);
    EXPECT_FALSE(refused.usable());
    EXPECT_TRUE(refused.status == SolveStatus::kInvalidInput || refused.status == SolveStatus::kUnavailable);
    GTEST_SKIP() << c.config.label << " cannot solve " << example.name << ": " << *why;
  }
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
  if (std::optional<std::string> why = solver->WhyCannotSolve(example.problem, options)) {
    GTEST_SKIP() << c.label << " cannot solve " << example.name << ": " << *why;
  }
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
