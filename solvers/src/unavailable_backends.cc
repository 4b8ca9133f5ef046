// Stubs for the backends this build was configured without (REWAM_WITH_<NAME>=OFF): they exist, report
// available() == false and explain why in WhyCannotSolve(). Only the missing ones are compiled here.
#include "solver_internal.h"

namespace rewam::solvers {

#if !REWAM_HAS_IPOPT
std::unique_ptr<Solver> MakeIpoptSolver() { return std::make_unique<UnavailableSolver>(BackendKind::kIpopt); }
std::optional<std::string> IpoptRefusedOption(const IpoptOptions& /*options*/) { return std::nullopt; }
#endif
#if !REWAM_HAS_NLOPT
std::unique_ptr<Solver> MakeNloptSolver() { return std::make_unique<UnavailableSolver>(BackendKind::kNlopt); }
#endif
#if !REWAM_HAS_CERES
std::unique_ptr<Solver> MakeCeresSolver() { return std::make_unique<UnavailableSolver>(BackendKind::kCeres); }
#endif

}  // namespace rewam::solvers
