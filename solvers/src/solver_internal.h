// Shared pieces of the backends: the per-call context (deadline), timing, and the factories of each backend.
#pragma once

#include <chrono>
#include <memory>
#include <optional>
#include <string>

#include "rewam/solvers/solver.h"

namespace rewam::solvers {

using Clock = std::chrono::steady_clock;

[[nodiscard]] inline double SecondsSince(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

struct Solver::Context {
  Clock::time_point start;
  Clock::time_point deadline;  // Clock::time_point::max() when the budget is infinite
  const double* x0 = nullptr;  // num_variables() entries
  // The checked multipliers of a warm start, of the sizes of the problem (null: none, start them as cold).
  const IpoptMultipliers* ipopt_duals = nullptr;
  const CeresMultipliers* ceres_duals = nullptr;
  [[nodiscard]] bool Expired() const { return Clock::now() >= deadline; }
  // Seconds left (large when unlimited, never negative).
  [[nodiscard]] double RemainingSeconds() const {
    if (deadline == Clock::time_point::max()) return 1e9;
    const double s = std::chrono::duration<double>(deadline - Clock::now()).count();
    return s > 0.0 ? s : 0.0;
  }
};

// Each returns the real backend or, when built with REWAM_WITH_<NAME>=OFF, a stub whose available() is false.
[[nodiscard]] std::unique_ptr<Solver> MakeIpoptSolver();
[[nodiscard]] std::unique_ptr<Solver> MakeNloptSolver();
[[nodiscard]] std::unique_ptr<Solver> MakeCeresSolver();

// Why these Ipopt options cannot be used in this process now, or nothing: a raw linear_solver (the field decides the
// lock and the slot), and, while Ipopt's MA27 slot holds rewam's Eigen LDL^T, any option that would make Ipopt's
// HSL loader replace it (ipopt_solver.cc). Always nothing without the Ipopt backend.
[[nodiscard]] std::optional<std::string> IpoptRefusedOption(const IpoptOptions& options);

// A stub for a backend that was not built.
class UnavailableSolver final : public Solver {
 public:
  explicit UnavailableSolver(BackendKind kind) : kind_(kind) {}
  [[nodiscard]] BackendKind kind() const override { return kind_; }
  [[nodiscard]] bool available() const override { return false; }

 protected:
  [[nodiscard]] std::optional<std::string> DoWhyCannotSolve(const Problem& /*problem*/,
                                                            const SolverOptions& /*options*/) const override {
    return std::string("the ") + ToString(kind_) + " backend was not built (REWAM_WITH_" + Upper() + "=OFF)";
  }
  void DoSolve(const Problem& /*problem*/, const SolverOptions& /*options*/, const Context& /*context*/,
               Result* /*result*/) override {}

 private:
  [[nodiscard]] std::string Upper() const {
    std::string s = ToString(kind_);
    for (char& c : s) c = static_cast<char>(c - 'a' + 'A');
    return s;
  }
  BackendKind kind_;
};

}  // namespace rewam::solvers
