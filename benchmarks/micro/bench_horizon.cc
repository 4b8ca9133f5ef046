// One trajectory solve per backend, swept over the horizon length (issue 9). The refiner's own grid is fixed at
// 40 steps of 0.1 s by refiner.md, so the sweep runs on the same optimal-control problem as a standalone
// example (solvers/examples.h): the kinematic bicycle with RK4 dynamics, comfort limits active at the optimum
// (a 1.5 s lane change), K = 10, 20, 40, 80 steps of 0.1 s. Collocation for Ipopt and NLopt, single shooting
// for Ceres (every control a variable, unlike the refiner's 0.5 s knots). Every backend runs with the refiner's
// solver settings (refine::RefinerSolverDefaults); Ipopt as the refiner runs it (Gauss-Newton Hessian, Eigen
// LDL^T) and with the exact Hessian on both linear solvers, to show how each part scales.
// Run: build/benchmarks/bench_horizon [--benchmark_filter=...]; a program that reports, never a test.
#include <benchmark/benchmark.h>

#include <string>

#include "rewam/refine/refiner.h"
#include "rewam/solvers/examples.h"
#include "rewam/solvers/solver.h"

namespace {

using rewam::solvers::BackendKind;
using rewam::solvers::IpoptOptions;
using rewam::solvers::SolverOptions;

struct Setting {
  const char* name;
  BackendKind kind;
  IpoptOptions::Hessian hessian;
  const char* linear_solver;
};

void BM_BicycleSolve(benchmark::State& state, Setting s) {
  const int steps = static_cast<int>(state.range(0));
  namespace ex = rewam::solvers::examples;
  const ex::Example example =
      s.kind == BackendKind::kCeres ? ex::BicycleShooting(steps) : ex::BicycleCollocation(steps);
  std::unique_ptr<rewam::solvers::Solver> solver = rewam::solvers::MakeSolver(s.kind);
  if (!solver->available()) {
    state.SkipWithError("backend not built");
    return;
  }
  SolverOptions o = rewam::refine::RefinerSolverDefaults();  // the refiner's solver settings
  o.ipopt.hessian = s.hessian;
  o.ipopt.linear_solver = s.linear_solver;
  if (s.kind == BackendKind::kNlopt) o.nlopt.algorithm = rewam::solvers::NloptOptions::Algorithm::kSlsqp;
  o.time_budget_s = 20.0;
  rewam::solvers::Result r;
  for (auto _ : state) {
    r = solver->Solve(example.problem, o);
    // Not DoNotOptimize(r.cost): Google Benchmark 1.7's "+r,m" constraint garbles a double in place.
    benchmark::DoNotOptimize(r.x.data());
  }
  state.counters["variables"] = example.problem.num_variables();
  state.counters["iterations"] = r.iterations;
  state.counters["cost"] = r.cost;
  state.SetLabel(rewam::solvers::ToString(r.status));
}

const Setting kIpoptRefiner{"ipopt_gauss_newton_ldlt", BackendKind::kIpopt, IpoptOptions::Hessian::kGaussNewton,
                            "eigen-ldlt"};
const Setting kIpoptExact{"ipopt_exact_ldlt", BackendKind::kIpopt, IpoptOptions::Hessian::kExact, "eigen-ldlt"};
const Setting kIpoptMumps{"ipopt_exact_mumps", BackendKind::kIpopt, IpoptOptions::Hessian::kExact, "mumps"};
const Setting kCeres{"ceres_shooting", BackendKind::kCeres, IpoptOptions::Hessian::kGaussNewton, "auto"};
const Setting kSlsqp{"nlopt_slsqp", BackendKind::kNlopt, IpoptOptions::Hessian::kGaussNewton, "auto"};

BENCHMARK_CAPTURE(BM_BicycleSolve, ipopt_gauss_newton_ldlt, kIpoptRefiner)
    ->ArgName("steps")->Arg(10)->Arg(20)->Arg(40)->Arg(80)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_BicycleSolve, ipopt_exact_ldlt, kIpoptExact)
    ->ArgName("steps")->Arg(10)->Arg(20)->Arg(40)->Arg(80)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_BicycleSolve, ipopt_exact_mumps, kIpoptMumps)
    ->ArgName("steps")->Arg(10)->Arg(20)->Arg(40)->Arg(80)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_BicycleSolve, ceres_shooting, kCeres)
    ->ArgName("steps")->Arg(10)->Arg(20)->Arg(40)->Arg(80)->Unit(benchmark::kMillisecond);
// SLSQP is dense, O(n^3) per iteration: 80 steps take minutes.
BENCHMARK_CAPTURE(BM_BicycleSolve, nlopt_slsqp, kSlsqp)
    ->ArgName("steps")->Arg(10)->Arg(20)->Arg(40)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
