// refine/src/refine_parts.h (internal): the parts a refinement (refiner.h, Refiner::Refine) is made of, each with
// its contract, so that each can be read and tested alone:
//   verifier       Verifier: the independent verification (refiner.h, "Verification") of a candidate trajectory;
//                  the ranking and the retry policy see a candidate only through what it filled in.
//   ranking        CandidateRank / ChooseCandidate / ChoiceReason: which of refined, enforced, stopping and input is
//                  returned, and the reason the result states.
//   retry policy   RetryOptions / RetryReplaces / TimeLeftForRetry: which second solves follow a first
//                  refinement, in which order, and when a second solve's result replaces the first's.
//   solvers        SolverSet: the backend solvers one worker of a Refiner owns.
#pragma once

#include <array>
#include <memory>
#include <optional>
#include <string>
#include <tuple>
#include <vector>

#include "formulation.h"
#include "rewam/refine/refiner.h"
#include "rewam/solvers/solver.h"

namespace rewam::refine::internal {

// One solver per backend kind (ipopt, nlopt, ceres), made on first use and reused by every later refinement of the
// same worker: Ipopt then keeps its IpoptApplication (option registry, journalist, linear-solver loader) from one
// refinement to the next, with every option set again, so a reused solver gives the results of a new one.
// Serves one thread at a time (solver.h).
class SolverSet {
 public:
  [[nodiscard]] solvers::Solver& Get(solvers::BackendKind kind);

 private:
  std::array<std::unique_ptr<solvers::Solver>, 3> solvers_;
};

// A trajectory the refinement may return (refiner.h: refined, enforced, stopping or the input itself). A model
// trajectory (every source but kInput, and a point mass's smoothed path) has `dense` = the poses of `states`; the
// roll-out of `controls` from the initial state when it has controls (vehicles).
struct Candidate {
  Source source = Source::kInput;
  std::vector<BicycleControl> controls;
  std::vector<BicycleState> states;
  std::vector<Pose2> dense;  // steps + 1 poses at t = k step
  Verification verification;
  double dynamics_gap = 0.0;  // the backend's own states vs the roll-out (collocation; 0 otherwise)
  double mean_displacement = 0.0, max_displacement = 0.0;  // m, at the reference's timestamps
  std::vector<Pose2> resampled;                            // at the reference's timestamps
};

// ---- verifier --------------------------------------------------------------------------------------------------
// The verification of refiner.h for the candidates of one input: the same checks whatever made the candidate (the
// backend's controls are re-integrated here, never trusted). Keeps references to its arguments, which must outlive
// it. Throws what Verify throws (rewam::Error on a wrong number of poses).
class Verifier {
 public:
  // `context` may be null (no map); it is ignored for a point mass (no drivable area).
  Verifier(const RefineInput& input, const SceneContext* context, const RefineOptions& options,
           const Reference& reference);
  // The checks on poses alone (the input, a point mass): Verify by finite differences, the metric's checks on the
  // 8 NAVSIM poses of `dense` (NAVSIM's grid only).
  [[nodiscard]] Verification OfPoses(const std::vector<Pose2>& dense) const;
  // The checks on a model trajectory: Verify on the model's own quantities (states and controls), then the
  // dynamics check: c.dense against the roll-out of c.controls from the initial state, within dynamics_tolerance.
  [[nodiscard]] Verification OfModel(const Candidate& c) const;
  // c.resampled (c.dense at the reference's timestamps) and its mean and largest distance to the reference.
  void Displace(Candidate& c) const;
  // OfModel (when c has controls) or OfPoses into c.verification, then Displace.
  void Check(Candidate& c) const;
  [[nodiscard]] const SceneContext* map_context() const { return map_context_; }

 private:
  const RefineInput& input_;
  const SceneContext* map_context_;
  const RefineOptions& options_;
  const Reference& reference_;
};

// ---- candidate ranking -----------------------------------------------------------------------------------------
// The rank of a candidate, smaller is better, compared lexicographically: collision steps, off-drivable steps,
// failed limit checks (Verification::FailedLimits), 0 for the refined result and 1 for any other source (a refined
// result ties with nothing), mean displacement.
using Rank = std::tuple<int, int, int, int, double>;
[[nodiscard]] Rank CandidateRank(const Candidate& c);
// The candidate returned: the least CandidateRank (the first of equals, in the order given) among those with no more
// collision steps and no more off-drivable steps than `input` (the NC/DAC rule; the input itself always qualifies).
// Candidates are ranked on their verification and displacement alone. std::logic_error when none qualifies (the
// input must be among the candidates).
[[nodiscard]] const Candidate& ChooseCandidate(const std::vector<Candidate>& candidates, const Verification& input);
// The reason RefineResult states for returning `chosen` (feasible: chosen's verification holds): empty for a
// feasible refined result; "returned refined (the best candidate) although it fails: ..." for an infeasible one;
// "returned <source>: refined result fails: <summary>" for another source, or "... refined result missing
// (<solver_message>)" when the candidates hold no refined result (the backend returned nothing usable).
[[nodiscard]] std::string ChoiceReason(const Candidate& chosen, const std::vector<Candidate>& candidates, bool feasible,
                                       const std::string& solver_message);
// A point mass (no NLP, no fallback chain): `smoothed` unless it has more collision steps than `input`.
[[nodiscard]] const Candidate& ChoosePointMass(const Candidate& smoothed, const Candidate& input);

// ---- retry policy ----------------------------------------------------------------------------------------------
// What the policy knows about the first solve besides its result.
struct SolveFacts {
  bool refined_fails = false;     // the refined candidate fails its own checks (PlanHolds); false without one
  bool refined_collides = false;  // ... among them the collision check; false without one
  bool at_limit = false;          // the backend stopped at its iteration or time limit
  bool screened = false;          // the clearance screen left disc pairs out of the problem
  bool accepted_early = false;    // Ipopt stopped at its first acceptable iterate (RefinerSolverDefaults)
};
// The second solves, tried in this order after a first refinement; the first one whose result replaces the first
// result is returned (with its own retries made inside it), and the others are not tried.
//   kEveryPair       every disc pair (no clearance screen) and Ipopt's own acceptance (15 acceptable iterates):
//                    when the refined result collides and pairs were screened out, or when it fails its own checks,
//                    the backend did not stop at a limit, and pairs were screened out or Ipopt accepted early.
//                    Replaces the first result when its rank (collision steps, off-drivable steps, failed limits,
//                    refined before other sources) is no worse.
//   kTighterMargin   margin x 0.85 (while >= 0.6): when the refined result was returned, keeps its own checks and
//                    only the metric pipeline's comfort fails. Replaces it when that one is refined, keeps its own
//                    checks and the metric comfort holds.
//   kDeeperDrivable  drivable_margin + 0.25 m (while <= 0.6 m): when the refined result was returned, keeps its own
//                    checks and the metric's simulation leaves the drivable area. Replaces it when that one is
//                    refined, keeps its own checks and its simulation stays inside.
// The decisions read only the results and the facts (deterministic); the deadline can only skip a retry
// (TimeLeftForRetry).
enum class Retry { kEveryPair, kTighterMargin, kDeeperDrivable };
inline constexpr std::array<Retry, 3> kRetryOrder = {Retry::kEveryPair, Retry::kTighterMargin, Retry::kDeeperDrivable};
// The options of retry `which` after a refinement with `options` that returned `first`; nullopt when the policy
// does not make it. The time budget is the caller's to set (what is left of `options`').
[[nodiscard]] std::optional<RefineOptions> RetryOptions(Retry which, const RefineOptions& options,
                                                        const RefineResult& first, const SolveFacts& facts);
// Whether the result of retry `which` replaces `first`.
[[nodiscard]] bool RetryReplaces(Retry which, const RefineResult& retry, const RefineResult& first);
// Why retry `which` (with `again`) was made after a refinement with `options`: the prefix of the returned
// result's solver_message.
[[nodiscard]] std::string RetryWhy(Retry which, const RefineOptions& options, const RefineOptions& again);
// A retry is made only when the time left (budget - elapsed) exceeds what the first call spent outside its backend
// (elapsed - backend_seconds: what a second call needs besides its solve); otherwise it is skipped, and that counts
// as a deadline hit.
[[nodiscard]] bool TimeLeftForRetry(double budget, double elapsed, double backend_seconds);

// The refinement of refiner.h with `solvers`' backends (Refiner::Refine is this with one of its workers' sets).
[[nodiscard]] RefineResult Refine(SolverSet& solvers, const RefineInput& input, const SceneContext* context,
                                  const RefineOptions& options);

}  // namespace rewam::refine::internal
