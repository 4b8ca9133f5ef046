// The Eigen LDL^T module (solvers/src/ipopt_eigen_ldlt.cc), called directly the way Ipopt's Ma27TSolverInterface
// calls it: analysis, factorization with inertia, solves, errors.
#include <dlfcn.h>
#include <gtest/gtest.h>
#include <link.h>

#include <Eigen/Dense>
#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>
#include <algorithm>
#include <cmath>
#include <random>
#include <thread>
#include <vector>

namespace {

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

// A KKT-like matrix with a scattered pattern (so that the fill-reducing ordering is not the identity): n rows with
// a positive diagonal and random couplings, m constraint rows of three entries each, regularized by -1e-8.
Eigen::MatrixXd ScatteredKkt(int n, int m, unsigned seed) {
  std::mt19937 rng(seed);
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
  return k;
}

// --- The MA27 convention, driven as Ipopt 3.11's Ma27TSolverInterface drives it ---------------------------------

using Ma27Id = void (*)(int*, double*);
using Ma27Ad = void (*)(int*, int*, const int*, const int*, int*, int*, int*, int*, int*, int*, int*, double*, int*,
                        double*);
using Ma27Bd = void (*)(int*, int*, const int*, const int*, double*, int*, int*, int*, int*, int*, int*, int*, int*,
                        double*, int*);
using Ma27Cd = void (*)(int*, double*, int*, int*, int*, double*, int*, double*, int*, int*, int*, double*);

// One Ipopt linear-solver object: its own IKEEP, IW and A, kept between calls as Ipopt keeps them.
struct Ma27System {
  int n = 0, nz = 0, nsteps = 0, maxfrt = 0, la = 0, liw = 0;
  std::vector<int> irn, icn, ikeep, iw;
  std::vector<double> a;
  int info[20] = {};
};

class EigenLdltMa27 : public ::testing::Test {
 protected:
  void SetUp() override {
    handle_ = dlopen(REWAM_IPOPT_LDLT_MODULE, RTLD_NOW | RTLD_LOCAL);
    ASSERT_NE(handle_, nullptr) << dlerror();
    id_ = reinterpret_cast<Ma27Id>(dlsym(handle_, "rewam_ma27id"));
    ad_ = reinterpret_cast<Ma27Ad>(dlsym(handle_, "rewam_ma27ad"));
    bd_ = reinterpret_cast<Ma27Bd>(dlsym(handle_, "rewam_ma27bd"));
    cd_ = reinterpret_cast<Ma27Cd>(dlsym(handle_, "rewam_ma27cd"));
    ASSERT_TRUE(id_ != nullptr && ad_ != nullptr && bd_ != nullptr && cd_ != nullptr);
    id_(icntl_, cntl_);
  }
  void TearDown() override {
    if (handle_ != nullptr) dlclose(handle_);
  }
  // The entries of a dense symmetric matrix as 1-based triplets, alternately from the lower and the upper
  // triangle, with the first off-diagonal entry split in two (MA27 adds duplicates, and Ipopt gives them).
  static void SetTriplets(const Eigen::MatrixXd& k, Ma27System* s, std::vector<double>* values) {
    s->n = static_cast<int>(k.rows());
    s->irn.clear();
    s->icn.clear();
    values->clear();
    bool split = false;
    for (int j = 0; j < s->n; ++j) {
      for (int i = j; i < s->n; ++i) {
        if (k(i, j) == 0.0 && i != j) continue;
        const bool upper = (i + j) % 2 == 1;
        s->irn.push_back((upper ? j : i) + 1);
        s->icn.push_back((upper ? i : j) + 1);
        values->push_back(k(i, j));
        if (!split && i != j) {
          split = true;
          values->back() = 0.25 * k(i, j);
          s->irn.push_back(i + 1);
          s->icn.push_back(j + 1);
          values->push_back(0.75 * k(i, j));
        }
      }
    }
    s->nz = static_cast<int>(s->irn.size());
  }
  // MA27AD, then the arrays Ipopt allocates from INFO(5) / INFO(6) (ma27_la_init_factor = liw_init_factor = 1).
  int Analyse(Ma27System* s) {
    s->ikeep.assign(static_cast<size_t>(3 * s->n), 0);
    int liw = 2 * (2 * s->nz + 3 * s->n + 1);
    std::vector<int> iw(static_cast<size_t>(liw)), iw1(static_cast<size_t>(2 * s->n));
    int iflag = 0;
    double ops = 0.0;
    ad_(&s->n, &s->nz, s->irn.data(), s->icn.data(), iw.data(), &liw, s->ikeep.data(), iw1.data(), &s->nsteps,
        &iflag, icntl_, cntl_, s->info, &ops);
    if (s->info[0] != 0) return s->info[0];
    s->liw = s->info[5];
    s->la = std::max(s->nz, s->info[4]);
    s->iw.assign(static_cast<size_t>(s->liw), 0);
    s->a.assign(static_cast<size_t>(s->la), 0.0);
    return 0;
  }
  int Factor(Ma27System* s, const std::vector<double>& values) {
    std::copy(values.begin(), values.end(), s->a.begin());
    std::vector<int> iw1(static_cast<size_t>(2 * s->n));
    bd_(&s->n, &s->nz, s->irn.data(), s->icn.data(), s->a.data(), &s->la, s->iw.data(), &s->liw, s->ikeep.data(),
        &s->nsteps, &s->maxfrt, iw1.data(), icntl_, cntl_, s->info);
    return s->info[0];
  }
  Eigen::VectorXd Solve(Ma27System* s, const Eigen::VectorXd& b) {
    std::vector<double> w(static_cast<size_t>(std::max(1, s->maxfrt)));
    std::vector<int> iw1(static_cast<size_t>(std::max(1, s->nsteps)));
    Eigen::VectorXd x = b;
    cd_(&s->n, s->a.data(), &s->la, s->iw.data(), &s->liw, w.data(), &s->maxfrt, x.data(), iw1.data(), &s->nsteps,
        icntl_, cntl_);
    return x;
  }
  static int Negative(const Eigen::MatrixXd& k) {
    const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(k);
    return static_cast<int>((eig.eigenvalues().array() < 0.0).count());
  }

  void* handle_ = nullptr;
  Ma27Id id_ = nullptr;
  Ma27Ad ad_ = nullptr;
  Ma27Bd bd_ = nullptr;
  Ma27Cd cd_ = nullptr;
  int icntl_[30] = {};
  double cntl_[5] = {};
};

TEST_F(EigenLdltMa27, FactorsTripletsWithTheirInertiaAndSolvesThem) {
  const Eigen::MatrixXd k = Kkt(12, 5, 1e-8);
  Ma27System s;
  std::vector<double> values;
  SetTriplets(k, &s, &values);
  ASSERT_EQ(Analyse(&s), 0);
  EXPECT_GE(s.nsteps, 1);
  ASSERT_EQ(Factor(&s, values), 0);
  EXPECT_EQ(s.info[14], Negative(k));  // INFO(15): negative eigenvalues
  EXPECT_EQ(s.info[14], 5);
  for (int c = 0; c < 2; ++c) {  // Ipopt solves one right-hand side per call
    const Eigen::VectorXd b = Eigen::VectorXd::LinSpaced(17, -1.0 + c, 2.0 * c - 1.0);
    EXPECT_LE((k * Solve(&s, b) - b).lpNorm<Eigen::Infinity>(), 1e-12);
  }
  // The next iteration: new values in the same arrays, factored again.
  for (double& v : values) v *= 3.0;
  ASSERT_EQ(Factor(&s, values), 0);
  const Eigen::VectorXd b = Eigen::VectorXd::LinSpaced(17, -1.0, 2.0);
  EXPECT_LE((3.0 * k * Solve(&s, b) - b).lpNorm<Eigen::Infinity>(), 1e-12);
  // Another solver object with the same pattern takes the analysis back (the same id in IKEEP) and has its own
  // factors: the first one's are still right afterwards.
  Ma27System other;
  std::vector<double> other_values;
  SetTriplets(0.5 * k, &other, &other_values);
  ASSERT_EQ(Analyse(&other), 0);
  EXPECT_EQ(std::vector<int>(other.ikeep.begin(), other.ikeep.begin() + 3),
            std::vector<int>(s.ikeep.begin(), s.ikeep.begin() + 3));
  ASSERT_EQ(Factor(&other, other_values), 0);
  EXPECT_LE((0.5 * k * Solve(&other, b) - b).lpNorm<Eigen::Infinity>(), 1e-12);
  EXPECT_LE((3.0 * k * Solve(&s, b) - b).lpNorm<Eigen::Infinity>(), 1e-12);
}

// The module factors the matrix in the order Eigen's SimplicialLDLT<Lower, AMDOrdering> would, but permutes it
// once per pattern instead of once per factorization: the solutions must be those of Eigen's own LDL^T (with
// the module's refinement: refine while the residual exceeds 1e-10 (1 + |b|) and halves), bit for bit. A
// scattered pattern, so that the ordering is not the identity; the triplets in CSR order of the upper triangle
// (the order in which Eigen's compressed lower triangle holds them).
TEST_F(EigenLdltMa27, SolvesBitForBitAsEigensOwnOrderedLdlt) {
  const int n = 40, m = 15, dim = n + m;
  Eigen::MatrixXd k = ScatteredKkt(n, m, 3);
  Ma27System s;
  s.n = dim;
  for (int i = 0; i < dim; ++i) {
    for (int j = i; j < dim; ++j) {
      if (k(i, j) != 0.0 || i == j) {
        s.irn.push_back(j + 1);
        s.icn.push_back(i + 1);
      }
    }
  }
  s.nz = static_cast<int>(s.irn.size());
  ASSERT_EQ(Analyse(&s), 0);
  const Eigen::VectorXd b = Eigen::VectorXd::LinSpaced(dim, -1.0, 2.0);
  for (int round = 0; round < 2; ++round) {  // the second factorization reuses the first's analysis
    std::vector<double> values;
    for (int e = 0; e < s.nz; ++e)
      values.push_back(k(s.irn[static_cast<size_t>(e)] - 1, s.icn[static_cast<size_t>(e)] - 1));
    ASSERT_EQ(Factor(&s, values), 0);
    EXPECT_EQ(s.info[14], Negative(k));
    const Eigen::VectorXd out = Solve(&s, b);
    const Eigen::MatrixXd dense_lower = k.triangularView<Eigen::Lower>();
    const Eigen::SparseMatrix<double> lower = dense_lower.sparseView();
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>, Eigen::Lower, Eigen::AMDOrdering<int>> ldlt(lower);
    ASSERT_EQ(ldlt.info(), Eigen::Success);
    ASSERT_GT(ldlt.permutationP().indices().cwiseNotEqual(Eigen::VectorXi::LinSpaced(dim, 0, dim - 1)).count(), 0);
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
    for (int i = 0; i < dim; ++i) EXPECT_EQ(out[i], x[i]) << "entry " << i;
    k.topLeftCorner(n, n) *= 1.5;  // new values, the same pattern
  }
}

TEST_F(EigenLdltMa27, WrongInertiaIsReportedNotHidden) {
  // H indefinite: one more negative eigenvalue than constraints, which Ipopt must see to regularize.
  Eigen::MatrixXd k = Kkt(6, 2, 1e-8);
  k(0, 0) = -3.0;
  Ma27System s;
  std::vector<double> values;
  SetTriplets(k, &s, &values);
  ASSERT_EQ(Analyse(&s), 0);
  ASSERT_EQ(Factor(&s, values), 0);
  EXPECT_EQ(s.info[14], Negative(k));
  EXPECT_EQ(s.info[14], 3);
}

// Without pivoting, an indefinite (not quasi-definite) matrix can lose a pivot to cancellation: here
// [9 0.7; 0.7 0.49/9] (singular but for rounding) leaves d_2 = 0.49/9 - 9 (0.7/9)^2, a rounding error (-7e-18),
// not 0. The module reports
// it as a zero pivot (IFLAG 3, on which Ipopt regularizes) instead of an inertia read from a rounding error's
// sign; regularized as Ipopt then does, it factors with the right inertia. A KKT system [H J^T; J -delta] with that
// H block and a constraint coupling only the first variable.
TEST_F(EigenLdltMa27, APivotLostToCancellationIsAZeroPivot) {
  Eigen::MatrixXd k = Eigen::MatrixXd::Zero(3, 3);
  k(0, 0) = 9.0;
  k(0, 1) = k(1, 0) = 0.7;
  k(1, 1) = 0.7 * 0.7 / 9.0;
  k(2, 0) = k(0, 2) = 1.0;
  k(2, 2) = -1e-8;
  // What Eigen's LDL^T of this matrix (in the module's ordering or any other) gives: a tiny nonzero pivot.
  const Eigen::MatrixXd dense_lower = k.triangularView<Eigen::Lower>();
  const Eigen::SparseMatrix<double> lower = dense_lower.sparseView();
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>, Eigen::Lower, Eigen::AMDOrdering<int>> eigen(lower);
  ASSERT_EQ(eigen.info(), Eigen::Success);
  const double smallest = eigen.vectorD().cwiseAbs().minCoeff();
  EXPECT_GT(smallest, 0.0);
  EXPECT_LT(smallest, 1e-12);
  Ma27System s;
  std::vector<double> values;
  SetTriplets(k, &s, &values);
  ASSERT_EQ(Analyse(&s), 0);
  EXPECT_EQ(Factor(&s, values), 3);
  EXPECT_TRUE(Solve(&s, Eigen::Vector3d(1.0, 1.0, 1.0)).array().isNaN().all());
  // delta_w = 1e-4 on the (1,1) block: positive definite, the matrix quasi-definite.
  k.topLeftCorner(2, 2) += 1e-4 * Eigen::Matrix2d::Identity();
  SetTriplets(k, &s, &values);
  ASSERT_EQ(Analyse(&s), 0);
  ASSERT_EQ(Factor(&s, values), 0);
  EXPECT_EQ(s.info[14], Negative(k));
  EXPECT_EQ(s.info[14], 1);
  const Eigen::Vector3d b(1.0, -2.0, 0.5);
  EXPECT_LE((k * Solve(&s, b) - b).lpNorm<Eigen::Infinity>(), 1e-9 * (1.0 + b.lpNorm<Eigen::Infinity>()));
}

// The module is nobody else's library: no SONAME (the dynamic loader cannot answer another library's name with
// it) and none of Pardiso's or HSL's own entry points.
TEST_F(EigenLdltMa27, CarriesNoOtherLibrarysNameOrSymbols) {
  link_map* map = nullptr;
  ASSERT_EQ(dlinfo(handle_, RTLD_DI_LINKMAP, &map), 0) << dlerror();
  ASSERT_NE(map, nullptr);
  int entries = 0;
  for (const ElfW(Dyn)* d = map->l_ld; d->d_tag != DT_NULL; ++d, ++entries) {
    EXPECT_NE(d->d_tag, DT_SONAME) << "the module has a SONAME";
  }
  EXPECT_GT(entries, 0);
  for (const char* symbol : {"pardiso", "pardisoinit", "pardiso_ipopt_newinterface", "ma27ad_", "ma27ad"}) {
    EXPECT_EQ(dlsym(handle_, symbol), nullptr) << symbol;
  }
}

// MA27 has no release call, so analyses and factors are kept per thread, a few at a time. A solve whose factors
// this thread no longer has (evicted by newer analyses, or asked on another thread) factors A's values again from
// the pattern kept in IW: the same solution, bit for bit.
TEST_F(EigenLdltMa27, ASolveWithoutItsKeptFactorsFactorsAgainFromIw) {
  const Eigen::MatrixXd k = Kkt(12, 5, 1e-8);
  Ma27System s;
  std::vector<double> values;
  SetTriplets(k, &s, &values);
  ASSERT_EQ(Analyse(&s), 0);
  ASSERT_EQ(Factor(&s, values), 0);
  const Eigen::VectorXd b = Eigen::VectorXd::LinSpaced(17, -1.0, 2.0);
  const Eigen::VectorXd x = Solve(&s, b);
  EXPECT_LE((k * x - b).lpNorm<Eigen::Infinity>(), 1e-12);
  // Another thread: it has none of this thread's analyses.
  Eigen::VectorXd x_thread;
  std::thread([&] { x_thread = Solve(&s, b); }).join();
  EXPECT_EQ(x_thread, x);
  // More patterns than are kept, factored on this thread.
  for (int m = 1; m <= 6; ++m) {
    Ma27System other;
    std::vector<double> other_values;
    SetTriplets(Kkt(8 + m, m, 1e-8), &other, &other_values);
    ASSERT_EQ(Analyse(&other), 0);
    ASSERT_EQ(Factor(&other, other_values), 0);
  }
  EXPECT_EQ(Solve(&s, b), x);
  // And the next factorization of the evicted pattern analyses it again.
  for (double& v : values) v *= 2.0;
  ASSERT_EQ(Factor(&s, values), 0);
  EXPECT_EQ(s.info[14], 5);
  EXPECT_LE((2.0 * k * Solve(&s, b) - b).lpNorm<Eigen::Infinity>(), 1e-12);
}

TEST_F(EigenLdltMa27, ASingularMatrixIsRankDeficientAndItsSolvesAreNaN) {
  Eigen::MatrixXd k = Eigen::MatrixXd::Zero(3, 3);
  k(0, 0) = 1.0;
  k(1, 1) = 1.0;  // row 2 all zero
  Ma27System s;
  std::vector<double> values;
  SetTriplets(k, &s, &values);
  ASSERT_EQ(Analyse(&s), 0);
  EXPECT_EQ(Factor(&s, values), 3);  // what Ipopt reads as "singular" and regularizes
  EXPECT_TRUE(Solve(&s, Eigen::Vector3d(1.0, 1.0, 1.0)).array().isNaN().all());
  // Regularized (as Ipopt then does), it factors.
  k(2, 2) = -1e-8;
  SetTriplets(k, &s, &values);
  ASSERT_EQ(Analyse(&s), 0);
  ASSERT_EQ(Factor(&s, values), 0);
  EXPECT_EQ(s.info[14], 1);
}

TEST_F(EigenLdltMa27, BadCallsAreErrorsNotCrashes) {
  Ma27System s;
  std::vector<double> values;
  SetTriplets(Kkt(4, 1, 1e-8), &s, &values);
  Ma27System bad = s;
  bad.n = 0;
  EXPECT_EQ(Analyse(&bad), -1);
  bad = s;
  bad.irn[1] = 9;  // out of range
  EXPECT_EQ(Analyse(&bad), 1);
  ASSERT_EQ(Analyse(&s), 0);
  // A smaller A than MA27AD asked for: "LA too small", with the size needed (Ipopt grows A and calls again).
  Ma27System small = s;
  small.la = s.nz - 1;
  EXPECT_EQ(Factor(&small, std::vector<double>(values.begin(), values.end() - 1)), -4);
  EXPECT_GE(small.info[1], s.nz);
  // A solve with an IW that no factorization wrote: NaN, not a crash.
  Ma27System unfactored = s;
  std::fill(unfactored.iw.begin(), unfactored.iw.end(), 0);
  EXPECT_TRUE(Solve(&unfactored, Eigen::VectorXd::Ones(5)).array().isNaN().all());
  // The real one still works.
  ASSERT_EQ(Factor(&s, values), 0);
  const Eigen::VectorXd b = Eigen::VectorXd::Ones(5);
  EXPECT_LE((Kkt(4, 1, 1e-8) * Solve(&s, b) - b).lpNorm<Eigen::Infinity>(), 1e-12);
}

}  // namespace
