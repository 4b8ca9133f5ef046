// The backend settings every conformance test runs: each backend, and each algorithm / Hessian mode it
// offers.
#pragma once

#include <ostream>
#include <string>
#include <vector>

#include "rewam/solvers/solver.h"

namespace rewam::solvers::testing {

struct BackendConfig {
  std::string label;
  BackendKind kind;
  SolverOptions options;
};
// For gtest's parameter printing.
inline void PrintTo(const BackendConfig& c, std::ostream* os) { *os << c.label; }

inline std::vector<BackendConfig> AllBackendConfigs() {
  std::vector<BackendConfig> configs;
  {
    BackendConfig c{"ipopt_exact", BackendKind::kIpopt, {}};
    c.options.ipopt.hessian = IpoptOptions::Hessian::kExact;
    configs.push_back(c);
  }
  {
    BackendConfig c{"ipopt_lbfgs", BackendKind::kIpopt, {}};
    c.options.ipopt.hessian = IpoptOptions::Hessian::kLimitedMemory;
    // Quasi-Newton multipliers converge slowly: on the bicycle example with active limits Ipopt stops at a tiny step
    // with the optimum's cost (7.600006 vs 7.60) and a dual infeasibility of 1.8e-5 on an AVX-512 machine, while the
    // default acceptable_tolerance is 1e-6. 1e-4 is what a user of L-BFGS would set.
    c.options.ipopt.acceptable_tolerance = 1e-4;
    configs.push_back(c);
  }
  {
    BackendConfig c{"ipopt_gauss_newton", BackendKind::kIpopt, {}};
    c.options.ipopt.hessian = IpoptOptions::Hessian::kGaussNewton;
    configs.push_back(c);
  }
  {  // the default linear solver is the Eigen LDL^T; MUMPS stays tested
    BackendConfig c{"ipopt_exact_mumps", BackendKind::kIpopt, {}};
    c.options.ipopt.hessian = IpoptOptions::Hessian::kExact;
    c.options.ipopt.linear_solver = "mumps";
    configs.push_back(c);
  }
  {
    BackendConfig c{"nlopt_slsqp", BackendKind::kNlopt, {}};
    c.options.nlopt.algorithm = NloptOptions::Algorithm::kSlsqp;
    configs.push_back(c);
  }
  {
    BackendConfig c{"nlopt_auglag", BackendKind::kNlopt, {}};
    c.options.nlopt.algorithm = NloptOptions::Algorithm::kAuglagLbfgs;
    c.options.nlopt.ftol_rel = c.options.nlopt.inner_ftol_rel = 1e-10;  // 1e-12 stalls its outer loop
    c.options.max_iterations = 20000;
    configs.push_back(c);
  }
  {
    BackendConfig c{"nlopt_mma", BackendKind::kNlopt, {}};
    c.options.nlopt.algorithm = NloptOptions::Algorithm::kMma;
    c.options.max_iterations = 20000;
    configs.push_back(c);
  }
  {
    BackendConfig c{"ceres", BackendKind::kCeres, {}};
    c.options.ceres.max_penalty_rounds = 10;
    configs.push_back(c);
  }
  {  // the refiner's bounds line search (cost-only trial steps)
    BackendConfig c{"ceres_bisection", BackendKind::kCeres, {}};
    c.options.ceres.max_penalty_rounds = 10;
    c.options.ceres.bounds_line_search = CeresOptions::BoundsLineSearch::kBisection;
    configs.push_back(c);
  }
  return configs;
}

}  // namespace rewam::solvers::testing
