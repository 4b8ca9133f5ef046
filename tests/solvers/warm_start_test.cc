// Warm start (issue 26): the multipliers each backend returns, re-solves from them, and the size rules.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "rewam/core/error.h"
#include "rewam/solvers/examples.h"
#include "rewam/solvers/solver.h"

namespace rewam::solvers {
namespace {

// HS071 with Ipopt: lambda, z_L, z_U returned with the documented signs, so that the KKT stationarity
// grad f + J^T lambda - z_L + z_U = 0 holds at the returned point.
TEST(WarmStart, IpoptReturnsItsMultipliersWithTheDocumentedSigns) {
  const examples::Example e = examples::Hs071();
  auto solver = MakeSolver(BackendKind::kIpopt);
  SolverOptions o;
  o.ipopt.hessian = IpoptOptions::Hessian::kExact;
  const Result r = solver->Solve(e.problem, o);
  ASSERT_TRUE(r.usable()) << r.Brief();
  EXPECT_EQ(r.warm_start, WarmStartUse::kCold);
  ASSERT_TRUE(r.duals.ipopt.has_value());
  EXPECT_FALSE(r.duals.ceres.has_value());
  const IpoptMultipliers& d = *r.duals.ipopt;
  const int n = e.problem.num_variables(), m = e.problem.num_constraints();
  ASSERT_EQ(d.lambda.size(), m);
  ASSERT_EQ(d.z_lower.size(), n);
  ASSERT_EQ(d.z_upper.size(), n);
  EXPECT_GE(d.z_lower.minCoeff(), 0.0);
  EXPECT_GE(d.z_upper.minCoeff(), 0.0);
  Eigen::VectorXd grad(n);
  double cost = 0.0;
  ASSERT_TRUE(e.problem.EvalCostGradient(r.x.data(), &cost, grad.data()));
  std::vector<double> jac(e.problem.jacobian_rows().size());
  ASSERT_TRUE(e.problem.EvalConstraintJacobian(r.x.data(), nullptr, jac.data()));
  Eigen::VectorXd kkt = grad - d.z_lower + d.z_upper;
  for (size_t k = 0; k < jac.size(); ++k) {
    kkt[e.problem.jacobian_cols()[k]] += jac[k] * d.lambda[e.problem.jacobian_rows()[k]];
  }
  EXPECT_LT(kkt.lpNorm<Eigen::Infinity>(), 1e-6) << kkt.transpose();
  EXPECT_GT(d.lambda.cwiseAbs().maxCoeff(), 1e-3);  // both constraints are active at HS071's optimum
}

struct WarmCase {
  std::string label;
  BackendKind kind;
  examples::Example (*make)();
};
void PrintTo(const WarmCase& c, std::ostream* os) { *os << c.label; }

examples::Example Bicycle() { return examples::BicycleCollocation(12); }
examples::Example Shooting() { return examples::BicycleShooting(15); }

class WarmResolve : public ::testing::TestWithParam<WarmCase> {};

// Re-solving from the previous solution and its multipliers takes no more iterations and ends at the same point.
TEST_P(WarmResolve, FromThePreviousSolutionTakesNoMoreIterationsAndEndsTheSame) {
  const WarmCase& c = GetParam();
  const examples::Example e = c.make();
  auto solver = MakeSolver(c.kind);
  SolverOptions o;
  const Result cold = solver->Solve(e.problem, o);
  ASSERT_TRUE(cold.usable()) << cold.Brief();
  ASSERT_FALSE(cold.duals.empty());
  if (c.kind == BackendKind::kCeres) {
    ASSERT_TRUE(cold.duals.ceres.has_value());
    EXPECT_EQ(cold.duals.ceres->upper.size(), e.problem.num_constraints());
    EXPECT_EQ(cold.duals.ceres->lower.size(), e.problem.num_constraints());
    EXPECT_GT(cold.duals.ceres->mu, 0.0);
  }
  const Result warm = solver->Solve(e.problem, WarmStartFrom(cold), o);
  ASSERT_TRUE(warm.usable()) << warm.Brief();
  EXPECT_EQ(warm.warm_start, WarmStartUse::kPrimalDual) << warm.warm_start_message;
  EXPECT_TRUE(warm.warm_start_message.empty());
  EXPECT_LE(warm.iterations, cold.iterations);
  EXPECT_LT((warm.x - cold.x).lpNorm<Eigen::Infinity>(), 1e-3);
  EXPECT_NEAR(warm.cost, cold.cost, 1e-4 * std::max(1.0, std::abs(cold.cost)));
  EXPECT_LE(warm.max_violation, o.constraint_tolerance);
}

INSTANTIATE_TEST_SUITE_P(Backends, WarmResolve,
                         ::testing::Values(WarmCase{"ipopt_hs071", BackendKind::kIpopt, &examples::Hs071},
                                           WarmCase{"ipopt_bicycle", BackendKind::kIpopt, &Bicycle},
                                           WarmCase{"ceres_shooting", BackendKind::kCeres, &Shooting}),
                         [](const ::testing::TestParamInfo<WarmCase>& param_info) { return param_info.param.label; });

// Multipliers of another problem's size: dropped by default (x still used, the message names the field), refused
// with refuse_mismatch; a wrong-sized x is always refused.
TEST(WarmStart, MismatchedSizesAreDroppedOrRefusedAsDocumented) {
  const examples::Example e = examples::Hs071();
  auto solver = MakeSolver(BackendKind::kIpopt);
  SolverOptions o;
  const Result cold = solver->Solve(e.problem, o);
  ASSERT_TRUE(cold.duals.ipopt.has_value());
  WarmStart w = WarmStartFrom(cold);
  w.duals.ipopt->lambda.resize(3);
  const Result dropped = solver->Solve(e.problem, w, o);
  EXPECT_TRUE(dropped.usable()) << dropped.Brief();
  EXPECT_EQ(dropped.warm_start, WarmStartUse::kPrimal);
  EXPECT_NE(dropped.warm_start_message.find("warm_start.duals.ipopt.lambda"), std::string::npos)
      << dropped.warm_start_message;
  w.refuse_mismatch = true;
  try {
    (void)solver->Solve(e.problem, w, o);
    FAIL() << "a mismatched lambda with refuse_mismatch must throw";
  } catch (const Error& err) {
    EXPECT_NE(std::string(err.what()).find("warm_start.duals.ipopt.lambda"), std::string::npos) << err.what();
  }
  WarmStart bad_x = WarmStartFrom(cold);
  bad_x.x.resize(2);
  EXPECT_THROW((void)solver->Solve(e.problem, bad_x, o), Error);
  WarmStart negative = WarmStartFrom(cold);
  negative.duals.ipopt->z_lower[0] = -1.0;
  EXPECT_THROW((void)solver->Solve(e.problem, negative, o), Error);

  // Ceres: the same rule for its multipliers.
  const examples::Example s = examples::BicycleShooting(15);
  auto ceres = MakeSolver(BackendKind::kCeres);
  const Result c = ceres->Solve(s.problem, o);
  ASSERT_TRUE(c.duals.ceres.has_value());
  WarmStart cw = WarmStartFrom(c);
  cw.duals.ceres->upper.resize(1);
  const Result cd = ceres->Solve(s.problem, cw, o);
  EXPECT_EQ(cd.warm_start, WarmStartUse::kPrimal);
  EXPECT_NE(cd.warm_start_message.find("warm_start.duals.ceres.upper"), std::string::npos) << cd.warm_start_message;
}

// NLopt keeps no multipliers: none come back, and given ones are ignored (said so).
TEST(WarmStart, NloptReturnsNoMultipliersAndIgnoresGivenOnes) {
  const examples::Example e = examples::Hs071();
  auto nlopt = MakeSolver(BackendKind::kNlopt);
  SolverOptions o;
  const Result r = nlopt->Solve(e.problem, o);
  EXPECT_TRUE(r.duals.empty());
  if (!nlopt->available()) {  // a build without NLopt (REWAM_WITH_NLOPT=OFF): its stub refuses, with no multipliers
    EXPECT_EQ(r.status, SolveStatus::kUnavailable) << r.Brief();
    return;
  }
  auto ipopt = MakeSolver(BackendKind::kIpopt);
  const Result i = ipopt->Solve(e.problem, o);
  const Result w = nlopt->Solve(e.problem, WarmStartFrom(i), o);
  EXPECT_TRUE(w.usable()) << w.Brief();
  EXPECT_EQ(w.warm_start, WarmStartUse::kPrimal);
  EXPECT_NE(w.warm_start_message.find("nlopt"), std::string::npos) << w.warm_start_message;
}

// SolveStacked hands every member its own slice of the batch's multipliers.
TEST(WarmStart, StackedMembersGetTheirOwnMultipliers) {
  const examples::Example a = examples::Hs071(), b = examples::Hs071();
  auto solver = MakeSolver(BackendKind::kIpopt);
  const std::vector<Result> rs = SolveStacked(*solver, {&a.problem, &b.problem});
  ASSERT_EQ(rs.size(), 2u);
  for (const Result& r : rs) {
    ASSERT_TRUE(r.duals.ipopt.has_value());
    EXPECT_EQ(r.duals.ipopt->lambda.size(), a.problem.num_constraints());
    EXPECT_EQ(r.duals.ipopt->z_lower.size(), a.problem.num_variables());
  }
  EXPECT_LT((rs[0].duals.ipopt->lambda - rs[1].duals.ipopt->lambda).norm(), 1e-6);
}

}  // namespace
}  // namespace rewam::solvers
