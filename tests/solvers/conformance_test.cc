// Every backend on the same problems with known optima (examples.h). A backend that cannot take a problem is skipped
// with its reason; the infeasible problem must never come back usable.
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
                         [](const ::testing::TestParamInfo<Case>& param_info) { return param_info.param.name; });

// The 40-step bicycle: collocation (equalities) for Ipopt and NLopt, single shooting for Ceres; both formulations
// discretise the same optimal-control problem, so their optima must agree.
class Bicycle : public ::testing::TestWithParam<BackendConfig> {};

TEST_P(Bicycle, SolvesTheTrajectoryProblemFeasibly) {
  const BackendConfig& c = GetParam();
  std::unique_ptr<Solver> solver = MakeSolver(c.kind);
  const bool shooting = c.kind == BackendKind::kCeres;
  // NLopt's SLSQP is dense (O(n^3) per iteration) and needs seconds for 40 steps (see the benchmark): it gets a
  // 15-step horizon here, everything else the full 40 steps. (Known limitation: AUGLAG + L-BFGS converges on 40
  // steps but not on 15, where it stalls feasible at cost 37 against the optimum 5.26.)
  const int steps = c.label == "nlopt_slsqp" ? 15 : 40;
  const examples::Example example = shooting ? examples::BicycleShooting() : examples::BicycleCollocation(steps);
  SolverOptions options = c.options;
  if (std::optional<std::string> why = solver->WhyCannotSolve(example.problem, options)) {
    GTEST_SKIP() << c.label << " cannot solve " << example.name << ": " << *why;
  }
  const Result r = solver->Solve(example.problem, options);
  SCOPED_TRACE(r.Brief());
  ASSERT_TRUE(r.usable()) << ToString(r.status) << ": " << r.message;
  EXPECT_LE(r.max_violation, options.constraint_tolerance);

  // Reference optimum: Ipopt with the exact Hessian on the collocation form.
  const double reference_cost = [&] {
    const examples::Example col = examples::BicycleCollocation(steps);
    std::unique_ptr<Solver> ipopt = MakeSolver(BackendKind::kIpopt);
    const Result ref = ipopt->Solve(col.problem, SolverOptions{});
    return ref.usable() ? ref.cost : std::nan("");
  }();
  if (std::isnan(reference_cost)) GTEST_SKIP() << "no Ipopt reference in this build";
  EXPECT_NEAR(r.cost, reference_cost, 1e-3 * reference_cost);
  // The control sequence reproduces the states of the collocation solution (dynamic consistency).
  if (!shooting) {
    Eigen::MatrixXd controls(steps, 2);
    for (int k = 0; k < steps; ++k) controls.row(k) = r.x.segment<2>(5 * steps + 2 * k).transpose();
    const Eigen::MatrixXd states = examples::BicycleRollout(controls);
    for (int k = 1; k <= steps; ++k) {
      EXPECT_LT((states.row(k).transpose() - r.x.segment<5>(5 * (k - 1))).cwiseAbs().maxCoeff(), 1e-4) << k;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(AllBackends, Bicycle, ::testing::ValuesIn(AllBackendConfigs()),
                         [](const ::testing::TestParamInfo<BackendConfig>& param_info) { return param_info.param.label; });

}  // namespace
}  // namespace rewam::solvers
