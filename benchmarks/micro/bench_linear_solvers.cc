// The linear solvers behind Ipopt on a trajectory KKT system: Debian's sequential MUMPS (what Debian's Ipopt is
// built with) against Eigen's SimplicialLDLT with AMD ordering (what librewam_ipopt_eigen_ldlt puts in Ipopt's
// MA27 or Pardiso slot, solvers/src/ipopt_eigen_ldlt.cc). Why the refiner's Ipopt uses the latter.
//
// The matrix is Ipopt's augmented system for the kinematic-bicycle collocation example (solvers/examples.h,
// K steps): [W + Sx, 0, Jc^T, Jd^T; 0, Ss, 0, -I; Jc, 0, -dc I, 0; Jd, -I, 0, -dc I], with W the Lagrangian
// Hessian (sigma = 1, multipliers 0.1), Jc / Jd the equality / inequality Jacobians at the example's start, the
// barrier terms Sx = Ss = 1 and dc = 1e-8 (Ipopt's regularization of a degenerate Jacobian). K = 40 is the
// refiner's grid; K is swept to show how each solver scales.
// Run: build/benchmarks/bench_linear_solvers; a program that reports, never a test.
#include <benchmark/benchmark.h>
#include <dmumps_c.h>

#include <Eigen/OrderingMethods>
#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>
#include <vector>

#include "rewam/solvers/examples.h"

namespace {

using SparseMatrix = Eigen::SparseMatrix<double, Eigen::ColMajor, int>;

// The lower triangle of the augmented system.
SparseMatrix AugmentedSystem(int steps) {
  using rewam::solvers::Problem;
  const rewam::solvers::examples::Example ex = rewam::solvers::examples::BicycleCollocation(steps);
  const Problem& p = ex.problem;
  const int n = p.num_variables(), m = p.num_constraints();
  const Eigen::VectorXd x = p.initial();
  const Eigen::VectorXd lambda = Eigen::VectorXd::Constant(m, 0.1);
  std::vector<double> h(p.hessian_rows().size()), j(p.jacobian_rows().size());
  (void)p.EvalHessian(x.data(), 1.0, lambda.data(), h.data());
  (void)p.EvalConstraintJacobian(x.data(), nullptr, j.data());
  std::vector<int> slack_of(static_cast<size_t>(m), -1);
  int slacks = 0;
  for (int r = 0; r < m; ++r) {
    if (p.constraint_lower()[r] != p.constraint_upper()[r]) slack_of[static_cast<size_t>(r)] = slacks++;
  }
  const int dim = n + slacks + m;
  std::vector<Eigen::Triplet<double, int>> t;
  for (size_t e = 0; e < h.size(); ++e) t.emplace_back(p.hessian_rows()[e], p.hessian_cols()[e], h[e]);
  for (int i = 0; i < n; ++i) t.emplace_back(i, i, 1.0);                 // Sx
  for (int s = 0; s < slacks; ++s) t.emplace_back(n + s, n + s, 1.0);    // Ss
  for (size_t e = 0; e < j.size(); ++e) {
    t.emplace_back(n + slacks + p.jacobian_rows()[e], p.jacobian_cols()[e], j[e]);
  }
  for (int r = 0; r < m; ++r) {
    const int row = n + slacks + r;
    t.emplace_back(row, row, -1e-8);
    if (slack_of[static_cast<size_t>(r)] >= 0) t.emplace_back(row, n + slack_of[static_cast<size_t>(r)], -1.0);
  }
  SparseMatrix a(dim, dim);
  a.setFromTriplets(t.begin(), t.end());
  a.makeCompressed();
  return a;
}

void BM_EigenLdltFactor(benchmark::State& state) {
  const SparseMatrix a = AugmentedSystem(static_cast<int>(state.range(0)));
  Eigen::SimplicialLDLT<SparseMatrix, Eigen::Lower, Eigen::AMDOrdering<int>> ldlt;
  ldlt.analyzePattern(a);
  const Eigen::VectorXd b = Eigen::VectorXd::Ones(a.rows());
  for (auto _ : state) {
    ldlt.factorize(a);
    const Eigen::VectorXd x = ldlt.solve(b);
    benchmark::DoNotOptimize(x.data());
  }
  if (ldlt.info() != Eigen::Success) state.SkipWithError("LDL^T failed");
  state.counters["rows"] = static_cast<double>(a.rows());
  state.SetLabel("factor + 1 solve");
}

void BM_MumpsFactor(benchmark::State& state) {
  const SparseMatrix a = AugmentedSystem(static_cast<int>(state.range(0)));
  std::vector<int> irn, jcn;
  std::vector<double> values;
  for (int c = 0; c < a.outerSize(); ++c) {
    for (SparseMatrix::InnerIterator it(a, c); it; ++it) {
      irn.push_back(it.row() + 1);
      jcn.push_back(it.col() + 1);
      values.push_back(it.value());
    }
  }
  std::vector<double> rhs(static_cast<size_t>(a.rows()), 1.0);
  DMUMPS_STRUC_C id{};
  id.comm_fortran = -987654;  // MUMPS' "no MPI" value, as Ipopt passes it
  id.par = 1;
  id.sym = 2;  // symmetric indefinite
  id.job = -1;
  dmumps_c(&id);
  id.n = static_cast<int>(a.rows());
  id.nz = static_cast<int>(values.size());
  id.irn = irn.data();
  id.jcn = jcn.data();
  id.a = values.data();
  id.rhs = rhs.data();
  id.icntl[0] = id.icntl[1] = id.icntl[2] = -1;  // silent
  id.icntl[3] = 0;
  id.icntl[5] = 0;  // no permutation / scaling, as the refiner configured Ipopt's MUMPS
  id.icntl[7] = 0;
  id.job = 1;
  dmumps_c(&id);
  for (auto _ : state) {
    id.job = 2;
    dmumps_c(&id);
    std::fill(rhs.begin(), rhs.end(), 1.0);
    id.job = 3;
    dmumps_c(&id);
    benchmark::DoNotOptimize(rhs.data());
  }
  if (id.info[0] < 0) state.SkipWithError("MUMPS failed");
  state.counters["rows"] = static_cast<double>(a.rows());
  state.SetLabel("factor + 1 solve");
  id.job = -2;
  dmumps_c(&id);
}

BENCHMARK(BM_EigenLdltFactor)->ArgName("steps")->Arg(10)->Arg(20)->Arg(40)->Arg(80)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_MumpsFactor)->ArgName("steps")->Arg(10)->Arg(20)->Arg(40)->Arg(80)->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
