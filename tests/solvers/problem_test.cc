// The problem description: set-up errors name the field, sparsity is fixed and banded, derivatives match
// finite differences for every example problem, stacking is block-diagonal, violations are computed by the
// problem.
#include "rewam/solvers/problem.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <random>
#include <set>

#include "rewam/core/error.h"
#include "rewam/solvers/examples.h"

namespace rewam::solvers {
namespace {

struct Square {
  template <typename T>
  bool operator()(const T* x, T* out) const {
    out[0] = x[0] * x[0];
    return true;
  }
};

struct Sum2 {
  template <typename T>
  bool operator()(const T* x, T* out) const {
    out[0] = x[0] + x[1];
    return true;
  }
};

// Its value is x^2 but its dual part says d/dx = 1.
struct Broken {
  template <typename T>
  bool operator()(const T* x, T* out) const {
    if constexpr (std::is_same_v<T, double>) {
      out[0] = x[0] * x[0];
    } else {
      out[0] = x[0];  // d/dx = 1 instead of 2x
    }
    return true;
  }
};

std::vector<examples::Example> AllExamples() {
  std::vector<examples::Example> all = examples::Classic();
  all.push_back(examples::BicycleCollocation(40));
  all.push_back(examples::BicycleShooting(40));
  return all;
}

TEST(Problem, RejectsBadInputNamingTheField) {
  Problem p;
  EXPECT_THROW((void)p.AddVariables("empty", 0), Error);
  try {
    (void)p.AddVariables("speed", 2, 1.0, 0.0);
    FAIL() << "lower > upper accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("speed"), std::string::npos) << e.what();
  }
  VariableBlock x = p.AddVariables("x", 2);
  try {
    (void)p.AddResidual<1, 1>("wrong_arity", Square{}, {x});
    FAIL() << "arity mismatch accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("wrong_arity"), std::string::npos) << e.what();
  }
  EXPECT_THROW((void)(p.AddConstraint<2, 1>("twice", Sum2{}, {x.Element(0), x.Element(0)}, 0.0, 1.0)), Error);
  EXPECT_THROW((void)(p.AddConstraint<2, 1>("outside", Sum2{}, {VariableBlock{1, 2}}, 0.0, 1.0)), Error);
  EXPECT_THROW((void)(p.AddConstraint<2, 1>("empty_range", Sum2{}, {x}, 2.0, 1.0)), Error);
  EXPECT_EQ(p.terms().size(), 0u);
}

TEST(Problem, CostGradientAndViolationByHand) {
  Problem p;
  VariableBlock x = p.AddVariables("x", 2, -1.0, 1.0, 0.0);
  (void)p.AddResidual<1, 1>("r", Square{}, {x.Element(0)});  // 1/2 x0^4
  (void)p.AddCost<2>("g", Sum2{}, {x});                      // x0 + x1
  (void)p.AddConstraint<2, 1>("c", Sum2{}, {x}, 0.5, 0.5);   // x0 + x1 = 0.5
  const double pt[2] = {2.0, 0.25};
  double f = 0.0;
  ASSERT_TRUE(p.EvalCost(pt, &f));
  EXPECT_DOUBLE_EQ(f, 0.5 * 16.0 + 2.25);
  double g[2];
  ASSERT_TRUE(p.EvalCostGradient(pt, &f, g));
  EXPECT_DOUBLE_EQ(g[0], 2.0 * 8.0 + 1.0);
  EXPECT_DOUBLE_EQ(g[1], 1.0);
  const Violation v = p.EvalViolation(pt);
  EXPECT_DOUBLE_EQ(v.worst, 1.75);  // c = 2.25 vs 0.5, more than the bound excess of 1.0
  EXPECT_NE(v.where.find("constraint 'c'[0]"), std::string::npos) << v.where;
  const double inside[2] = {0.25, 0.25};
  EXPECT_EQ(p.EvalViolation(inside).worst, 0.0);
  EXPECT_EQ(p.num_equalities(), 1);
  EXPECT_TRUE(p.has_general_costs());
}

TEST(Problem, EveryExampleDerivativeMatchesFiniteDifferences) {
  std::mt19937 rng(12345);
  std::normal_distribution<double> noise(0.0, 0.05);
  for (const examples::Example& e : AllExamples()) {
    const Problem& p = e.problem;
    Eigen::VectorXd x = p.initial();
    for (int i = 0; i < x.size(); ++i) x[i] += noise(rng);
    Eigen::VectorXd lambda(p.num_constraints());
    for (int i = 0; i < lambda.size(); ++i) lambda[i] = 1.0 + noise(rng) * 10.0;
    const DerivativeCheck check = CheckDerivatives(p, x, 1e-6, 0.7, lambda);
    EXPECT_LT(check.gradient_error, 1e-6) << e.name << ": " << check.worst;
    EXPECT_LT(check.jacobian_error, 1e-6) << e.name << ": " << check.worst;
    EXPECT_LT(check.hessian_error, 1e-5) << e.name << ": " << check.worst;
    EXPECT_EQ(p.has_second_order(), e.name.find("shooting") == std::string::npos) << e.name;
  }
}

TEST(Problem, DerivativeCheckCatchesAWrongDerivative) {
  // A functor whose derivative is wrong: the check must notice.
  Problem p;
  VariableBlock x = p.AddVariables("x", 1, -kInfinity, kInfinity, 3.0);
  (void)p.AddConstraint<1, 1>("broken", Broken{}, {x}, 0.0, 1.0);
  const DerivativeCheck check = CheckDerivatives(p, p.initial());
  EXPECT_GT(check.jacobian_error, 0.5);  // analytic 1 against 2x = 6
}

TEST(Problem, BicycleSparsityIsBandedAndFixed) {
  const examples::Example e = examples::BicycleCollocation(40);
  const Problem& p = e.problem;
  EXPECT_EQ(p.num_variables(), 40 * 5 + 40 * 2);
  EXPECT_EQ(p.num_constraints(), 40 * 5 + 40 * 2);
  EXPECT_EQ(p.num_equalities(), 40 * 5);
  // Dynamics blocks 5x7 + 39 * 5x12, limits 40 * 2x2.
  EXPECT_EQ(p.jacobian_rows().size(), static_cast<std::size_t>(5 * 7 + 39 * 5 * 12 + 40 * 2 * 2));
  // Banded: every Jacobian entry of a dynamics row for step k touches only states k, k+1 and control k.
  for (std::size_t i = 0; i < p.jacobian_rows().size(); ++i) {
    const int row = p.jacobian_rows()[i], col = p.jacobian_cols()[i];
    if (row >= 200) continue;
    const int k = row / 5;  // dynamics_k links s_k (k >= 1), u_k, s_{k+1}
    const bool state = col < 200;
    if (state) {
      const int step = col / 5 + 1;
      EXPECT_TRUE(step == k || step == k + 1) << "row " << row << " col " << col;
    } else {
      EXPECT_EQ((col - 200) / 2, k) << "row " << row << " col " << col;
    }
  }
  // Hessian entries are unique lower-triangle positions.
  std::set<std::pair<int, int>> seen;
  for (std::size_t i = 0; i < p.hessian_rows().size(); ++i) {
    EXPECT_GE(p.hessian_rows()[i], p.hessian_cols()[i]);
    EXPECT_TRUE(seen.insert({p.hessian_rows()[i], p.hessian_cols()[i]}).second);
  }
  EXPECT_LT(p.hessian_rows().size(), static_cast<std::size_t>(280 * 281 / 20));  // far from dense
}

TEST(Problem, AppendStacksBlockDiagonally) {
  const examples::Example a = examples::Hs071();
  Problem stacked;
  EXPECT_EQ(stacked.Append(a.problem, "a."), 0);
  EXPECT_EQ(stacked.Append(a.problem, "b."), 4);
  EXPECT_EQ(stacked.num_variables(), 8);
  EXPECT_EQ(stacked.num_constraints(), 4);
  EXPECT_EQ(stacked.jacobian_rows().size(), 2 * a.problem.jacobian_rows().size());
  EXPECT_EQ(stacked.hessian_rows().size(), 2 * a.problem.hessian_rows().size());
  Eigen::VectorXd x(8);
  x << a.optimal_x, a.optimal_x;
  double f1 = 0.0, f2 = 0.0;
  ASSERT_TRUE(a.problem.EvalCost(a.optimal_x.data(), &f1));
  ASSERT_TRUE(stacked.EvalCost(x.data(), &f2));
  EXPECT_DOUBLE_EQ(f2, 2.0 * f1);
  EXPECT_LT(stacked.EvalViolation(x.data()).worst, 1e-6);
  x[5] = 0.0;  // below the bound 1 of b.x[1]: the violation is found in the second copy
  const Violation v = stacked.EvalViolation(x.data());
  EXPECT_GT(v.worst, 0.5);
  EXPECT_EQ(v.where.find("variable 'b.x'[1]") == 0 || v.where.find("constraint 'b.g'") == 0, true) << v.where;
  // A copy is deep: the original keeps working after the copy is gone.
  Problem copy = stacked;
  EXPECT_EQ(copy.terms().size(), stacked.terms().size());
}


// r(x) = (x0 x1 - 2, x0 - x1): Gauss-Newton is J^T J, exactly the Hessian where r = 0 and not elsewhere.
struct Bilinear {
  template <typename T>
  bool operator()(const T* x, T* r) const {
    r[0] = x[0] * x[1] - 2.0;
    r[1] = x[0] - x[1];
    return true;
  }
};

TEST(Problem, GaussNewtonHessianIsJacobianTransposeJacobian) {
  Problem p;
  const VariableBlock x = p.AddVariables("x", 2);
  p.AddResidual<2, 2>("bilinear", Bilinear{}, {x});
  p.AddConstraint<1, 1>("curved", Square{}, {x.Element(0)}, -kInfinity, 9.0);  // curvature left out
  const auto dense = [&](const std::vector<double>& v) {
    Eigen::Matrix2d h = Eigen::Matrix2d::Zero();
    for (size_t e = 0; e < v.size(); ++e) {
      h(p.hessian_rows()[e], p.hessian_cols()[e]) += v[e];
      if (p.hessian_rows()[e] != p.hessian_cols()[e]) h(p.hessian_cols()[e], p.hessian_rows()[e]) += v[e];
    }
    return h;
  };
  std::vector<double> gn(p.hessian_rows().size()), exact(p.hessian_rows().size());
  const double lambda = 5.0;
  // At x = (1.5, 3): J = [[3, 1.5], [1, -1]], r = (2.5, -1.5).
  const double at[2] = {1.5, 3.0};
  ASSERT_TRUE(p.EvalGaussNewtonHessian(at, 2.0, gn.data()));
  Eigen::Matrix2d j;
  j << 3.0, 1.5, 1.0, -1.0;
  EXPECT_LE((dense(gn) - 2.0 * j.transpose() * j).cwiseAbs().maxCoeff(), 1e-12);
  ASSERT_TRUE(p.EvalHessian(at, 2.0, &lambda, exact.data()));
  EXPECT_GT((dense(exact) - dense(gn)).cwiseAbs().maxCoeff(), 1.0);  // r != 0 and the constraint's 2 lambda
  // At a zero of r (x = (sqrt 2, sqrt 2)) and lambda = 0 the two agree.
  const double root[2] = {std::sqrt(2.0), std::sqrt(2.0)};
  const double zero = 0.0;
  ASSERT_TRUE(p.EvalGaussNewtonHessian(root, 1.0, gn.data()));
  ASSERT_TRUE(p.EvalHessian(root, 1.0, &zero, exact.data()));
  EXPECT_LE((dense(gn) - dense(exact)).cwiseAbs().maxCoeff(), 1e-12);
  // Not a least-squares problem: refused.
  p.AddCost<1>("general", Square{}, {x.Element(1)});
  gn.resize(p.hessian_rows().size());
  EXPECT_FALSE(p.EvalGaussNewtonHessian(at, 1.0, gn.data()));
}

// A linear constraint of 40 inputs (more than automatic differentiation's second order allows): its values and
// Jacobian are A x and A, it adds no Hessian entries (so a long row leaves the pattern banded), the problem
// stays second order, and Append clones it.
// A chain of products and sines, and a constant output (a run-time-size dual without derivative entries).
struct Chain {
  int n;
  template <typename T>
  bool operator()(const T* x, T* out) const {
    using std::sin;
    T acc = 0.0 * x[0] + 0.5;  // a constant with derivatives (DynamicAutoDiffTerm's rule)
    for (int i = 0; i < n; ++i) {
      acc = 0.3 * acc + sin(x[i]) * x[(i + 1) % n] + 1.0;
      out[i] = acc * acc;
    }
    out[n] = T(2.0);  // a constant output: zero derivatives
    return true;
  }
};

TEST(Problem, DynamicTermsMatchFixedOnesAndFiniteDifferences) {
  constexpr int kN = 7;
  Problem fixed, dynamic, inline_dynamic;
  for (Problem* p : {&fixed, &dynamic, &inline_dynamic}) (void)p->AddVariables("x", kN, -kInfinity, kInfinity, 0.2);
  const VariableBlock x{0, kN};
  fixed.AddResidual<kN, kN + 1>("chain", Chain{kN}, {x});
  fixed.AddConstraint<kN, kN + 1>("c", Chain{kN}, {x}, -10.0, 10.0);
  dynamic.AddDynamicResidual("chain", Chain{kN}, {x}, kN + 1);
  dynamic.AddDynamicConstraint("c", Chain{kN}, {x}, Eigen::VectorXd::Constant(kN + 1, -10.0),
                               Eigen::VectorXd::Constant(kN + 1, 10.0));
  using Inline = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, 16, 1>;
  inline_dynamic.AddDynamicResidual<Inline>("chain", Chain{kN}, {x}, kN + 1);
  inline_dynamic.AddDynamicConstraint<Inline>("c", Chain{kN}, {x}, Eigen::VectorXd::Constant(kN + 1, -10.0),
                                              Eigen::VectorXd::Constant(kN + 1, 10.0));
  EXPECT_FALSE(dynamic.has_second_order());
  Eigen::VectorXd at(kN);
  for (int i = 0; i < kN; ++i) at[i] = 0.3 * std::sin(1.7 * i) + 0.1;
  double cf = 0, cd = 0, ci = 0;
  Eigen::VectorXd gf(kN), gd(kN), gi(kN);
  ASSERT_TRUE(fixed.EvalCostGradient(at.data(), &cf, gf.data()));
  ASSERT_TRUE(dynamic.EvalCostGradient(at.data(), &cd, gd.data()));
  ASSERT_TRUE(inline_dynamic.EvalCostGradient(at.data(), &ci, gi.data()));
  EXPECT_EQ(cf, cd);
  EXPECT_EQ(cf, ci);
  EXPECT_LE((gf - gd).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LE((gf - gi).cwiseAbs().maxCoeff(), 1e-12);
  std::vector<double> jf(fixed.jacobian_rows().size()), jd(dynamic.jacobian_rows().size());
  ASSERT_EQ(jf.size(), jd.size());
  ASSERT_TRUE(fixed.EvalConstraintJacobian(at.data(), nullptr, jf.data()));
  ASSERT_TRUE(dynamic.EvalConstraintJacobian(at.data(), nullptr, jd.data()));
  for (size_t e = 0; e < jf.size(); ++e) EXPECT_NEAR(jf[e], jd[e], 1e-12) << e;
  const DerivativeCheck check = CheckDerivatives(inline_dynamic, at, 1e-6);
  EXPECT_LT(check.gradient_error, 1e-6) << check.worst;
  EXPECT_LT(check.jacobian_error, 1e-6) << check.worst;
}

TEST(Problem, LinearConstraintHasAConstantJacobianAndNoHessianEntries) {
  Problem p;
  const VariableBlock x = p.AddVariables("x", 41);
  for (int i = 0; i + 1 < 41; ++i) p.AddResidual<2, 2>("bilinear", Bilinear{}, {x.Segment(i, 2)});
  const size_t banded = p.hessian_rows().size();
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Eigen::MatrixXd a(3, 40);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 40; ++c) a(r, c) = u(rng);
  std::vector<VariableBlock> every_other;  // x0, x2, ..., x38, then x1, x3, ..., x39: 40 distinct inputs
  for (int i = 0; i < 40; ++i) every_other.push_back(x.Element(i < 20 ? 2 * i : 2 * (i - 20) + 1));
  const Eigen::Vector3d lo(-1.0, -kInfinity, 0.5), up(1.0, 2.0, 0.5);
  const int term = p.AddLinearConstraint("fit", a, every_other, lo, up);
  EXPECT_EQ(p.num_constraints(), 3);
  EXPECT_EQ(p.num_equalities(), 1);
  EXPECT_EQ(p.jacobian_rows().size(), 120u);
  EXPECT_EQ(p.hessian_rows().size(), banded);
  EXPECT_TRUE(p.has_second_order());
  EXPECT_TRUE(p.terms()[static_cast<size_t>(term)].evaluator->is_linear());

  Eigen::VectorXd at(41);
  for (int i = 0; i < 41; ++i) at[i] = u(rng);
  Eigen::VectorXd xs(40);
  for (int i = 0; i < 40; ++i) xs[i] = at[every_other[static_cast<size_t>(i)].offset];
  Eigen::Vector3d c;
  ASSERT_TRUE(p.EvalConstraints(at.data(), c.data()));
  EXPECT_LE((c - a * xs).cwiseAbs().maxCoeff(), 1e-12);
  std::vector<double> jac(p.jacobian_rows().size());
  ASSERT_TRUE(p.EvalConstraintJacobian(at.data(), nullptr, jac.data()));
  for (size_t e = 0; e < jac.size(); ++e) {
    const int row = p.jacobian_rows()[e], col = p.jacobian_cols()[e];
    const int i = static_cast<int>(std::find_if(every_other.begin(), every_other.end(),
                                                [&](const VariableBlock& b) { return b.offset == col; }) -
                                   every_other.begin());
    EXPECT_EQ(jac[e], a(row, i));
  }
  const Eigen::VectorXd lambda = Eigen::Vector3d(2.0, -1.0, 4.0);
  const DerivativeCheck check = CheckDerivatives(p, at, 1e-6, 1.0, lambda);
  EXPECT_LT(check.jacobian_error, 1e-7) << check.worst;
  EXPECT_LT(check.hessian_error, 1e-5) << check.worst;  // the residuals' Hessian; the constraint adds zero

  Problem stacked;
  stacked.Append(p, "a.");
  stacked.Append(p, "b.");
  EXPECT_EQ(stacked.hessian_rows().size(), 2 * banded);
  EXPECT_TRUE(stacked.terms().back().evaluator->is_linear());

  EXPECT_THROW(p.AddLinearConstraint("bad", Eigen::MatrixXd::Constant(1, 2, NAN), {x.Segment(0, 2)},
                                     Eigen::VectorXd::Zero(1), Eigen::VectorXd::Ones(1)),
               Error);
  EXPECT_THROW(p.AddLinearConstraint("short", Eigen::MatrixXd::Ones(1, 3), {x.Segment(0, 2)},
                                     Eigen::VectorXd::Zero(1), Eigen::VectorXd::Ones(1)),
               Error);
}

}  // namespace
}  // namespace rewam::solvers
