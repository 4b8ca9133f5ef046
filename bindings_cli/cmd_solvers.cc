// rewam solvers: which optimisation backends this build carries, and each one run on the classic problems
// with known optima (examples.h), so a build can be checked on a new machine.
//   rewam solvers [--backend ipopt|nlopt|ceres] [--problem NAME] [--verbosity N]
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "commands.h"
#include "rewam/core/error.h"
#include "rewam/solvers/build_info.h"
#include "rewam/solvers/examples.h"
#include "rewam/solvers/solver.h"

namespace rewam::cli {

void AddSolverCommands(CLI::App& app, Action& run) {
  struct Args {
    std::string backend;
    std::string problem;
    int verbosity = 0;
  };
  auto args = std::make_shared<Args>();
  CLI::App* cmd = app.add_subcommand(
      "solvers", "List the optimisation backends and run them on problems with known optima");
  cmd->add_option("--backend", args->backend, "Only this backend (ipopt, nlopt, ceres)");
  cmd->add_option("--problem", args->problem,
                  "Only this problem (rosenbrock, hs006, hs035, hs040, hs071, bounds, infeasible, bicycle)");
  cmd->add_option("--verbosity", args->verbosity, "Solver verbosity (0 silent, 2 iteration logs)");
  cmd->callback([args, &run] {
    run = [args]() -> int {
      using namespace rewam::solvers;  // NOLINT
      for (const BackendBuildInfo& b : BuiltBackends()) {
        std::printf("backend %-6s %s\n", b.name.c_str(), b.built ? "built" : "not built (stub)");
      }
      struct Setting {
        std::string label;
        BackendKind kind;
        SolverOptions options;
      };
      std::vector<Setting> settings;
      SolverOptions o;
      o.verbosity = args->verbosity;
      settings.push_back({"ipopt", BackendKind::kIpopt, o});
      o.nlopt.algorithm = NloptOptions::Algorithm::kSlsqp;
      settings.push_back({"nlopt/slsqp", BackendKind::kNlopt, o});
      o.nlopt.algorithm = NloptOptions::Algorithm::kAuglagLbfgs;
      o.nlopt.ftol_rel = o.nlopt.inner_ftol_rel = 1e-10;
      o.max_iterations = 20000;
      settings.push_back({"nlopt/auglag", BackendKind::kNlopt, o});
      o.nlopt.algorithm = NloptOptions::Algorithm::kMma;
      settings.push_back({"nlopt/mma", BackendKind::kNlopt, o});
      settings.push_back({"ceres", BackendKind::kCeres, SolverOptions{}});
      settings.back().options.verbosity = args->verbosity;
      if (!args->backend.empty()) (void)BackendFromString(args->backend);  // validates the name

      std::vector<examples::Example> problems = examples::Classic();
      problems.push_back(examples::BicycleCollocation(40));
      problems.push_back(examples::BicycleShooting(40));
      bool matched = false;
      int failures = 0;
      for (const examples::Example& e : problems) {
        const bool bicycle = e.name.rfind("bicycle", 0) == 0;
        if (!args->problem.empty() && e.name != args->problem && !(args->problem == "bicycle" && bicycle))
          continue;
        matched = true;
        for (const Setting& s : settings) {
          if (!args->backend.empty() && args->backend != ToString(s.kind)) continue;
          // The bicycle: collocation for Ipopt and NLopt, single shooting for Ceres.
          if (bicycle && (e.name.find("shooting") != std::string::npos) != (s.kind == BackendKind::kCeres))
            continue;
          std::unique_ptr<Solver> solver = MakeSolver(s.kind);
          const Result r = solver->Solve(e.problem, s.options);
          const bool refused =
              r.status == SolveStatus::kInvalidInput || r.status == SolveStatus::kUnavailable;
          const char* verdict = "ok";
          if (refused) {
            verdict = "skipped";
          } else if (e.feasible != r.usable() ||
                     (e.feasible && !std::isnan(e.optimal_cost) &&
                      std::abs(r.cost - e.optimal_cost) > 1e-5 * std::max(1.0, std::abs(e.optimal_cost)))) {
            verdict = "WRONG";
            ++failures;
          }
          std::printf("%-24s %-13s %-7s %s\n", e.name.c_str(), s.label.c_str(), verdict, r.Brief().c_str());
        }
      }
      if (!matched) throw Error("solvers: --problem '" + args->problem + "' matches no example problem");
      return failures == 0 ? 0 : 1;
    };
  });
}

}  // namespace rewam::cli
