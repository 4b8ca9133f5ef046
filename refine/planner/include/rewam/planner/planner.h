// rewam/planner/planner.h: plan-and-refine, the ReWAM planner end to end (docs/planning.md; target rewam::planner).
//
// One call Plan(scene):
//   1. present   the scene as known at t = 0: every logged future (the ego's and the agents') is dropped, so nothing
//                downstream can see it (PresentScene). Agents present at t = 0 that the model does not take (beyond
//                max_agents or agent_radius) are forecast at constant velocity from their t = 0 state.
//   2. features  model::ExtractFeatures of the present scene.
//   3. model     level-k sampling (model::Model::Plan): M joint modes of the ego and up to max_agents agents, for
//                levels 0..K. The last level's modes are the candidates (ego) and the worlds (agents).
//   4. refine    refine::RefineSet on the last level: every mode's agents, then its ego against them and the
//                constant-velocity agents (solver "none": the raw samples are kept). GuardWithMetric then applies
//                the NC/DAC rule to each refined ego plan, scored in its own mode's predicted world.
//                When the raw sample is usable (KeepRaw) and scores higher (step 5) than its refinement, the raw
//                sample stays the candidate (kept_raw): refinement never makes a usable plan worse.
//   5. select    every candidate ego plan is scored with the PDMS scorer (eval/pdms.h, ScoreProposals) in every
//                mode's predicted world (a scene copy whose agents' futures are that mode's trajectories); the
//                scores are aggregated over the worlds (Aggregation below) and the best candidate is chosen, ties
//                broken by the expected PDMS, then model order. Every candidate is also scored in the
//                constant-velocity world (every agent at its t = 0 velocity), which enters only the selection
//                features (SelectionFeatureNames) unless SelectionOptions::constant_velocity_world makes it a world.
// Thread safety: Plan is const and may be called concurrently on different scenes (it relies on Model::Plan being
// safe to call concurrently, see model.h). The planner keeps the refine::Refiners its calls used (options.threads
// workers each) and lends each call one no other call is using (a new one when all are in use), so concurrent calls
// never share solvers and later calls reuse them (the same results: refiner.h, Refiner).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "rewam/core/eval/pdms.h"
#include "rewam/core/model.h"
#include "rewam/core/scene.h"
#include "rewam/refine/refiner.h"

namespace rewam::refine {

// The refiner backend plan-and-refine uses unless told otherwise: the one place to change it. Ceres (single
// shooting over 0.5 s control knots); why, with the measurements, in docs/planning.md.
inline constexpr const char* kDefaultPlanSolver = "ceres";
// The solver name that keeps the raw samples.
inline constexpr const char* kNoRefinement = "none";

enum class Aggregation {
  kWorstCaseNc,  // NC_i = min over worlds; TTC_i = mean; score = NC DAC (5 TTC + 5 EP + 2 C) / 12
  kExpected,     // score = mean over worlds of the PDMS in that world
  kWorstCase,    // NC_i and TTC_i = min over worlds; score = NC DAC (5 TTC + 5 EP + 2 C) / 12 (the default)
  kLearned       // score = LinearSelector::Score of the candidate's features (SelectionOptions::selector)
};
[[nodiscard]] const char* ToString(Aggregation aggregation);
[[nodiscard]] Aggregation ParseAggregation(const std::string& name);

// When a mode's raw sample replaces its refinement as the candidate: always only when it scores higher in the
// selection, and
enum class KeepRaw {
  kNever,     // never: the candidates are what the refiner returned
  kFeasible,  // the raw sample passed the refiner's own verification (refined[m].ego.before.Feasible())
  kMetric     // as the score sees it (LQR-tracked, like NAVSIM): comfort 1, DAC 1 and NC 1 in every world (default)
};
[[nodiscard]] const char* ToString(KeepRaw keep);
[[nodiscard]] KeepRaw ParseKeepRaw(const std::string& name);

// The features of a candidate the learned selection ranks by, in this order (CandidateScore::features):
//   worst_nc, mean_nc            NC over the predicted worlds: minimum, mean
//   worst_ttc, mean_ttc          TTC over the predicted worlds: minimum, mean
//   ep, min_ep                   EP over the predicted worlds: mean, minimum
//   dac, ddc, comfort            in the candidate's own mode's world (world-independent)
//   expected_pdms, own_pdms      PDMS: mean over the predicted worlds; in its own mode's world
//   worst_score, worst_gap       the worst rule's score; it minus the highest worst-rule score of the candidates
//   progress_rel                 progress (own world) / the largest progress of the candidates (0 when that is 0)
//   consensus_m                  mean over the other candidates of the mean distance between their 8 poses (m)
//   nc_fail_share                share of the predicted worlds with NC < 1
//   cv_nc, cv_ttc, cv_pdms       in the constant-velocity world
//   kept_raw                     1 when the candidate is its mode's raw sample (KeepRaw), else 0
[[nodiscard]] const std::vector<std::string>& SelectionFeatureNames();

// A linear ranker over the selection features: Score(f) = sum_k weights_k (f_k - mean_k) / scale_k. Fitted offline
// to the logged-world PDMS of the candidates of a training split (scripts/fit_selector.py); the highest score wins.
struct LinearSelector {
  std::vector<std::string> features;  // must equal SelectionFeatureNames()
  std::vector<double> mean, scale, weights;
  std::string description;  // what it was fitted on (the file's "fitted_on")
  // rewam::Error naming what is wrong: unknown or missing feature names, sizes, non-finite values, scale <= 0.
  void Validate() const;
  [[nodiscard]] double Score(const std::vector<double>& features) const;
};
// Reads a selector file (JSON: schema "rewam.selector", version 1, features, mean, scale, weights, fitted_on);
// rewam::Error naming the file and the field otherwise.
[[nodiscard]] LinearSelector ParseSelector(const std::string& json_text, const std::string& where = "selector");
[[nodiscard]] LinearSelector LoadSelector(const std::string& path);
// A model's selector ships next to it, fitted to that model's candidates: "<model path without .pt>.selector.json".
[[nodiscard]] std::string CompanionSelectorPath(const std::string& model_path);

struct SelectionOptions {
  Aggregation aggregation = Aggregation::kWorstCase;
  KeepRaw keep_raw = KeepRaw::kMetric;
  // false: the "ego-only" ablation. The model's agent samples are not used at all: the ego is refined against, and
  // every candidate scored in, one world where every agent keeps its t = 0 velocity (the candidates still come from
  // the model's ego samples at the chosen level; level 0 makes the ego's own samples independent of the agents'
  // strategies as well).
  bool predicted_worlds = true;
  // true: every candidate is also scored in one more world, every agent at its t = 0 velocity (PDM-Closed's
  // forecast), which then counts in the worst-case NC and the means like the predicted worlds: a hedge against
  // predictions that are wrong in a way the modes share.
  bool constant_velocity_world = false;
  eval::PdmsOptions pdms;  // the scorer's constants (v1.1 PDMS)
  // Required by Aggregation::kLearned, which ranks the final candidates (after the KeepRaw decisions, made on the
  // worst rule's scores) by it.
  std::shared_ptr<const LinearSelector> selector;
};

// Sets selection->aggregation and ->selector from the names `rewam plan` and rewam.Planner take: "auto" is learned
// with the model's companion selector when that file exists and worst otherwise; "learned" uses `selector_path`, or
// the companion file when it is empty (rewam::Error naming the file when it is missing); the others are
// ParseAggregation's. A non-empty `selector_path` with an aggregation other than auto or learned is an error.
void ResolveSelection(const std::string& aggregation, const std::string& selector_path, const std::string& model_path,
                      SelectionOptions* selection);

struct PlannerOptions {
  int levels = -1;                   // K in 0..kMaxLevels; -1: the model's config
  int modes = -1;                    // M >= 1; -1: the model's config
  int flow_steps = -1;               // >= 1; -1: the model's config
  int intermediate_flow_steps = -1;  // flow steps at levels < K, >= 1; -1: the model's config
  double noise_scale = 1.0;          // the sampler's initial noise scale, in (0, 1] (model::PlanOptions)
  std::uint64_t seed = 0;
  std::string solver = kDefaultPlanSolver;  // a refiner backend name (refiner.h BackendNames) or "none"
  int threads = 1;                          // refinement worker threads (per call)
  bool refine_agents = true;                // false: agents stay as sampled (obstacles for the ego's refinement)
  // false (the default): every mode's agents are refined, but the ego only for the hard limits and the drivable
  // area, with no clearance rows to any agent (SetOptions::ego_clearance): collisions are left to the model and the
  // selection. true: the ego is also kept clear of its mode's refined agents (docs/planning.md compares the two).
  bool ego_clearance = false;
  // Agents refined: with refine_agents, an agent of a mode is refined only when its sample, or its constant-velocity
  // path from its state at t = 0, comes within this distance (m, between boxes, the TTC look-ahead of the PDM Score
  // included) of some mode's ego sample at some time; the others stay as sampled (RefineSet: AgentTrack::refine);
  // infinity: every agent. An agent left out can change the selection only if its refinement would have moved it by
  // more than about this distance less the ego's own refinement displacement. >= 0.
  double agent_refine_radius = 5.0;
  RefineOptions refine;                       // backend is set from `solver`; its grid must cover the plans' 4 s
  double time_budget_s = solvers::kInfinity;  // refinement budget of one call (whole set)
  SelectionOptions selection;
  // Throws rewam::Error naming the option (levels out of range, unknown solver, ...).
  void Validate() const;
};

// Wall and CPU time of one stage, milliseconds. CPU time is the process's (all threads), so it is meaningful when
// one scene is planned at a time.
struct StageTime {
  double wall_ms = 0.0;
  double cpu_ms = 0.0;
};
struct PlannerTiming {
  StageTime features, model, refine, select, total;
  double world_ms = 0.0;         // inside model: world encoding (wall)
  std::vector<double> level_ms;  // inside model: each level 0..K (wall)
};

// One candidate's score in one predicted world (the world of mode `world`).
struct WorldScore {
  int world = 0;
  eval::SubScores scores;
};
struct CandidateScore {
  int mode = 0;
  double score = 0.0;          // what the rule ranks by
  double expected_pdms = 0.0;  // mean over worlds of the PDMS in that world
  double worst_nc = 1.0;
  double mean_ttc = 1.0;
  double worst_ttc = 1.0;                                // min over worlds
  double dac = 1.0, ddc = 1.0, ep = 1.0, comfort = 1.0;  // world-independent (own mode's world)
  double progress_m = 0.0;
  std::vector<WorldScore> worlds;
  eval::SubScores constant_velocity;  // in the constant-velocity world
  std::vector<double> features;       // SelectionFeatureNames() order
};

struct PlannerResult {
  std::string scene_id;
  int levels = 0, modes = 0;
  std::string solver;
  std::vector<std::string> ids;  // participants: "ego", then agent ids ("" for padded slots)
  std::vector<bool> valid;
  std::vector<model::LevelPrediction> raw;  // levels 0..K, poses[m][i][t] (scene frame)
  // Refinement of the last level (empty when solver is "none"): refined[m].ego, refined[m].agents[a] for the a-th
  // valid agent participant (agent_slots[a] is its participant index).
  std::vector<ModeResult> refined;
  std::vector<int> agent_slots;
  std::vector<bool> guarded;  // per mode: GuardWithMetric replaced the refined ego plan by the raw one
  // Per mode: the raw sample was usable (SelectionOptions::keep_raw) and scored higher in the selection than what
  // the refinement returned, so the raw sample is the candidate (empty when solver is "none").
  std::vector<bool> kept_raw;
  // The candidates (8 NAVSIM poses each, ego rear axle, scene frame): refined ego plans, or raw ones.
  std::vector<std::vector<Pose2>> candidates;
  // The agents' trajectories of each world (box centre, scene frame, t = 0 .. 4 s): worlds[m][a] for agent_slots[a].
  std::vector<std::vector<Trajectory>> worlds;
  std::vector<CandidateScore> scores;
  int chosen = 0;
  std::vector<Pose2> plan;  // candidates[chosen]
  std::string reason;       // why it was chosen, one line
  PlannerTiming timing;
};

// The scene as known at t = 0: futures removed (ego and agents). Throws rewam::Error naming the scene when the ego
// has no state at t = 0 (no history).
[[nodiscard]] Scene PresentScene(const Scene& scene);

// The present scene with every agent present at t = 0 given a future to 5 s at 0.1 s: the trajectory in
// `predictions` (by agent id; box centre, from t = 0, extended at constant velocity beyond its end) or constant
// velocity from its t = 0 state. This is the "world" a candidate is scored in.
[[nodiscard]] Scene PredictedWorld(const Scene& present,
                                   const std::vector<std::pair<std::string, Trajectory>>& predictions);

class Planner {
 public:
  // Loads the model file (model::Model::Load's errors reach the caller unchanged).
  explicit Planner(const std::string& model_path, PlannerOptions options = {});
  Planner(model::Model model, PlannerOptions options = {});
  ~Planner();
  Planner(Planner&&) noexcept;
  Planner& operator=(Planner&&) noexcept;

  [[nodiscard]] const PlannerOptions& Options() const;
  [[nodiscard]] const model::Model& GetModel() const;
  // Plans one scene using only what is known at t = 0. Throws rewam::Error on bad input.
  [[nodiscard]] PlannerResult Plan(const Scene& scene) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace rewam::refine
