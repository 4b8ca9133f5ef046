// The Eigen LDL^T module in the Pardiso calling convention (solvers/src/ipopt_eigen_ldlt.cc), called directly the
// way Ipopt's PardisoSolverInterface calls it: analysis, factorization with inertia, solves, errors, release.
#include <dlfcn.h>
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>
#include <random>
#include <vector>

namespace {

using PardisoInit = void (*)(void*, const int*, const int*, int*, double*, int*);
using Pardiso = void (*)(void**, const int*, const int*, const int*, const int*, const int*, const double*,
                         const int*, const int*, const int*, const int*, int*, const int*, double*, double*,
                         int*, double*);

class EigenLdlt : public ::testing::Test {
 protected:
  void SetUp() override {
    handle_ = dlopen(REWAM_IPOPT_LDLT_MODULE, RTLD_NOW | RTLD_LOCAL);
    ASSERT_NE(handle_, nullptr) << dlerror();
    init_ = reinterpret_cast<PardisoInit>(dlsym(handle_, "pardisoinit"));
    pardiso_ = reinterpret_cast<Pardiso>(dlsym(handle_, "pardiso"));
    ASSERT_NE(init_, nullptr);
    ASSERT_NE(pardiso_, nullptr);
    EXPECT_NE(dlsym(handle_, "pardiso_ipopt_newinterface"), nullptr);  // what Ipopt's loader looks for
    int error = 1;
    init_(pt_, &mtype_, &zero_, iparm_, dparm_, &error);
    ASSERT_EQ(error, 0);
    iparm_[5] = 1;  // the solution overwrites B, as Ipopt sets it
  }
  void TearDown() override {
    if (pardiso_ != nullptr) Call(-1, {}, 0, nullptr);
    if (handle_ != nullptr) dlclose(handle_);
  }
  // Upper triangle of a dense symmetric matrix as 1-based CSR (entries with value 0 kept only on the diagonal).
  void SetMatrix(const Eigen::MatrixXd& a) {
    n_ = static_cast<int>(a.rows());
    ia_.assign(1, 1);
    ja_.clear();
    values_.clear();
    for (int i = 0; i < n_; ++i) {
      for (int j = i; j < n_; ++j) {
        if (a(i, j) != 0.0 || i == j) {
          ja_.push_back(j + 1);
          values_.push_back(a(i, j));
        }
      }
      ia_.push_back(static_cast<int>(ja_.size()) + 1);
    }
  }
  int Call(int phase, std::vector<double> rhs, int nrhs, std::vector<double>* out) {
    int error = 99;
    std::vector<double> x(rhs.size());
    const int maxfct = 1, mnum = 1, msglvl = 0;
    int perm = 0;
    pardiso_(pt_, &maxfct, &mnum, &mtype_, &phase, &n_, values_.data(), ia_.data(), ja_.data(), &perm, &nrhs,
             iparm_, &msglvl, rhs.empty() ? nullptr : rhs.data(), x.empty() ? nullptr : x.data(), &error,
             dparm_);
    if (out != nullptr) *out = rhs;
    return error;
  }

  void* handle_ = nullptr;
  PardisoInit init_ = nullptr;
  Pardiso pardiso_ = nullptr;
  void* pt_[64] = {};
  int iparm_[64] = {};
  double dparm_[64] = {};
  int mtype_ = -2, zero_ = 0, n_ = 0;
  std::vector<int> ia_, ja_;
  std::vector<double> values_;
};

// A KKT matrix [H J^T; J -delta I] with H positive definite: n positive, m negative eigenvalues.
Eigen::MatrixXd Kkt(int n, int m, double delta) {
  Eigen::MatrixXd h = Eigen::MatrixXd::Zero(n, n);
  for (int i = 0; i < n; ++i) {
    h(i, i) = 2.0 + 0.1 * i;
    if (i + 1 < n) h(i, i + 1) = h(i + 1, i) = -0.5;
  }
  Eigen::MatrixXd j = Eigen::MatrixXd::Zero(m, n);
  for (int r = 0; r < m; ++r) {
    j(r, r) = 1.0;
    j(r, r + 1) = -1.0 + 0.05 * r;
  }
  Eigen::MatrixXd k = Eigen::MatrixXd::Zero(n + m, n + m);
  k.topLeftCorner(n, n) = h;
  k.bottomLeftCorner(m, n) = j;
  k.topRightCorner(n, m) = j.transpose();
  k.bottomRightCorner(m, m) = -delta * Eigen::MatrixXd::Identity(m, m);
  return k;
}

TEST_F(EigenLdlt, FactorsAKktSystemWithItsInertiaAndSolvesIt) {
  const Eigen::MatrixXd k = Kkt(12, 5, 1e-8);  // as Ipopt regularizes it (delta_c)
  SetMatrix(k);
  ASSERT_EQ(Call(11, {}, 0, nullptr), 0);
  ASSERT_EQ(Call(22, {}, 0, nullptr), 0);
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(k);
  const int negative = static_cast<int>((eig.eigenvalues().array() < 0.0).count());
  EXPECT_EQ(iparm_[22], negative);
  EXPECT_EQ(iparm_[21], 17 - negative);
  EXPECT_EQ(negative, 5);
  // Two right-hand sides at once, column-major.
  Eigen::MatrixXd b = Eigen::MatrixXd::Random(17, 2);
  std::vector<double> rhs(b.data(), b.data() + b.size()), out;
  ASSERT_EQ(Call(33, rhs, 2, &out), 0);
  const Eigen::MatrixXd x = Eigen::Map<Eigen::MatrixXd>(out.data(), 17, 2);
  EXPECT_LE((k * x - b).lpNorm<Eigen::Infinity>(), 1e-12);
  EXPECT_GE(iparm_[6], 0);  // refinement steps taken
  // New values in the same pattern (Ipopt's next iteration): factor again, still right.
  for (double& v : values_) v *= 3.0;
  ASSERT_EQ(Call(23, rhs, 2, &out), 0);
  const Eigen::MatrixXd x3 = Eigen::Map<Eigen::MatrixXd>(out.data(), 17, 2);
  EXPECT_LE((3.0 * k * x3 - b).lpNorm<Eigen::Infinity>(), 1e-12);
}

// Ipopt releases the handle after every solve and analyses the next problem afresh; released patterns are kept
// (per thread, the last few) and taken back by the next analysis of the same pattern. Either way every solve must be right,
// and a handle taken back must be factored before it solves.
TEST_F(EigenLdlt, AReleasedPatternIsTakenBackAndSolvesRight) {
  const auto solve_checked = [&](const Eigen::MatrixXd& k) {
    SetMatrix(k);
    ASSERT_EQ(Call(11, {}, 0, nullptr), 0);
    const Eigen::VectorXd b = Eigen::VectorXd::LinSpaced(k.rows(), -1.0, 2.0);
    std::vector<double> rhs(b.data(), b.data() + b.size()), out;
    EXPECT_NE(Call(33, rhs, 1, &out), 0);  // analysed, not factored
    ASSERT_EQ(Call(23, rhs, 1, &out), 0);
    const Eigen::VectorXd x = Eigen::Map<Eigen::VectorXd>(out.data(), k.rows());
    EXPECT_LE((k * x - b).lpNorm<Eigen::Infinity>(), 1e-12);
    const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(k);
    EXPECT_EQ(iparm_[22], static_cast<int>((eig.eigenvalues().array() < 0.0).count()));
    ASSERT_EQ(Call(-1, {}, 0, nullptr), 0);
    EXPECT_EQ(pt_[0], nullptr);
  };
  solve_checked(Kkt(12, 5, 1e-8));
  Eigen::MatrixXd other_values = Kkt(12, 5, 1e-8);
  other_values.topLeftCorner(12, 12) *= 4.0;  // same pattern, other values (the next problem of a set)
  solve_checked(other_values);
  solve_checked(Kkt(9, 3, 1e-6));  // another pattern
  Eigen::MatrixXd more = Kkt(12, 5, 1e-8);
  more(0, 11) = more(11, 0) = 0.25;  // one entry more: another pattern of the same size
  solve_checked(more);
  // Released patterns are kept a few at a time (a set's problems come in a few structures, in turn): earlier
  // ones are taken back too, from the middle of the kept ones.
  solve_checked(Kkt(12, 5, 1e-8));
  solve_checked(Kkt(9, 3, 1e-6));
  solve_checked(more);
  for (int m = 1; m <= 6; ++m) solve_checked(Kkt(8 + m, m, 1e-8));  // more patterns than are kept
  solve_checked(Kkt(12, 5, 1e-8));
}

// Entries given twice add up (the module's slower path; Ipopt itself merges duplicates): the same solution as
// with the entry given once.
TEST_F(EigenLdlt, DuplicateEntriesAddUp) {
  const Eigen::MatrixXd k = Kkt(12, 5, 1e-8);
  SetMatrix(k);
  // Row 0's second entry (0, 1) = -0.5 given as -0.2 and -0.3.
  ASSERT_EQ(ja_[1], 2);
  ja_.insert(ja_.begin() + 2, 2);
  values_[1] = -0.2;
  values_.insert(values_.begin() + 2, -0.3);
  for (size_t i = 1; i < ia_.size(); ++i) ++ia_[i];
  ASSERT_EQ(Call(11, {}, 0, nullptr), 0);
  const Eigen::VectorXd b = Eigen::VectorXd::LinSpaced(17, -1.0, 2.0);
  std::vector<double> rhs(b.data(), b.data() + b.size()), out;
  ASSERT_EQ(Call(23, rhs, 1, &out), 0);
  const Eigen::VectorXd x = Eigen::Map<Eigen::VectorXd>(out.data(), 17);
  EXPECT_LE((k * x - b).lpNorm<Eigen::Infinity>(), 1e-12);
  EXPECT_EQ(iparm_[22], 5);
}

// The module factors the matrix in the order Eigen's SimplicialLDLT<Lower, AMDOrdering> would, but permutes it
// once per pattern instead of once per factorization: the solutions must be those of Eigen's own LDL^T (with
// the module's refinement: refine while the residual exceeds 1e-10 (1 + |b|) and halves), bit for bit. A
// scattered pattern, so that the ordering is not the identity.
TEST_F(EigenLdlt, SolvesBitForBitAsEigensOwnOrderedLdlt) {
  const int n = 40, m = 15;
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> value(-1.0, 1.0);
  std::uniform_int_distribution<int> index(0, n - 1);
  Eigen::MatrixXd k = Eigen::MatrixXd::Zero(n + m, n + m);
  for (int i = 0; i < n; ++i) k(i, i) = 4.0 + value(rng);
  for (int e = 0; e < 60; ++e) {
    const int i = index(rng), j = index(rng);
    if (i != j) k(i, j) = k(j, i) = 0.3 * value(rng);
  }
  for (int r = 0; r < m; ++r) {
    for (int e = 0; e < 3; ++e) {
      const int j = index(rng);
      k(n + r, j) = k(j, n + r) = value(rng);
    }
    k(n + r, n + r) = -1e-8;
  }
  SetMatrix(k);
  ASSERT_EQ(Call(11, {}, 0, nullptr), 0);
  const Eigen::VectorXd b = Eigen::VectorXd::LinSpaced(n + m, -1.0, 2.0);
  std::vector<double> rhs(b.data(), b.data() + b.size()), out;
  for (int round = 0; round < 2; ++round) {  // the second factorization reuses the first's analysis
    ASSERT_EQ(Call(23, rhs, 1, &out), 0);
    const Eigen::MatrixXd dense_lower = k.triangularView<Eigen::Lower>();
    const Eigen::SparseMatrix<double> lower = dense_lower.sparseView();
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>, Eigen::Lower, Eigen::AMDOrdering<int>> ldlt(lower);
    ASSERT_EQ(ldlt.info(), Eigen::Success);
    ASSERT_GT(ldlt.permutationP().indices().cwiseNotEqual(Eigen::VectorXi::LinSpaced(n + m, 0, n + m - 1)).count(),
              0);
    const auto a = lower.selfadjointView<Eigen::Lower>();
    Eigen::VectorXd x = ldlt.solve(b);
    Eigen::VectorXd r = b - a * x;
    double norm = r.lpNorm<Eigen::Infinity>();
    const double scale = 1.0 + b.lpNorm<Eigen::Infinity>();
    for (int step = 0; step < 10 && norm > 1e-10 * scale; ++step) {
      const Eigen::VectorXd candidate = x + ldlt.solve(r);
      const Eigen::VectorXd r_new = b - a * candidate;
      const double norm_new = r_new.lpNorm<Eigen::Infinity>();
      if (!(norm_new < 0.5 * norm)) break;
      x = candidate;
      r = r_new;
      norm = norm_new;
    }
    for (int i = 0; i < n + m; ++i) EXPECT_EQ(out[static_cast<size_t>(i)], x[i]) << "entry " << i;
    k.topLeftCorner(n, n) *= 1.5;  // new values, the same pattern
    SetMatrix(k);
  }
}

TEST_F(EigenLdlt, WrongInertiaIsReportedNotHidden) {
  // H indefinite: one more negative eigenvalue than constraints, which Ipopt must see to regularize.
  Eigen::MatrixXd k = Kkt(6, 2, 1e-8);
  k(0, 0) = -3.0;
  SetMatrix(k);
  ASSERT_EQ(Call(12, {}, 0, nullptr), 0);
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(k);
  EXPECT_EQ(iparm_[22], static_cast<int>((eig.eigenvalues().array() < 0.0).count()));
  EXPECT_EQ(iparm_[22], 3);
}

TEST_F(EigenLdlt, ASingularMatrixIsAZeroPivotErrorAndSolvesAreRefused) {
  Eigen::MatrixXd k = Eigen::MatrixXd::Zero(3, 3);
  k(0, 0) = 1.0;
  k(1, 1) = 1.0;  // row 2 all zero
  SetMatrix(k);
  ASSERT_EQ(Call(11, {}, 0, nullptr), 0);
  EXPECT_EQ(Call(22, {}, 0, nullptr), -4);
  EXPECT_NE(Call(33, {1.0, 1.0, 1.0}, 1, nullptr), 0);  // nothing to solve with
}

TEST_F(EigenLdlt, BadCallsAreErrorsNotCrashes) {
  SetMatrix(Kkt(4, 1, 0.0));
  EXPECT_NE(Call(22, {}, 0, nullptr), 0);  // factor before analysis
  ASSERT_EQ(Call(11, {}, 0, nullptr), 0);
  EXPECT_NE(Call(44, {}, 0, nullptr), 0);  // no such phase
  ia_[2] = ia_[1];                         // a different pattern than the one analysed
  EXPECT_NE(Call(22, {}, 0, nullptr), 0);
  int unsym = 11;
  int error = 0;
  init_(pt_, &unsym, &zero_, iparm_, dparm_, &error);  // only real symmetric indefinite is offered
  EXPECT_NE(error, 0);
}

}  // namespace
