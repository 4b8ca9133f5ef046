// bench_refine: the refiner and solver comparison report (refiner.md section 6; issues 6 and 9).
//
// One command writes the report (see docs/solvers.md):
//   build/benchmarks/bench_refine --test data/synthetic/test.jsonl --out benchmarks/results  (scripts/make_splits.sh)
// It writes refine-<UTC date>.md (the report), .csv (one row per run) and .svg (time per trajectory).
//
// Inputs: expert (logged) ego futures as NAVSIM's 8 poses at 0.5 s, perturbed with a seeded std::mt19937_64
// like a generative sample (per pose i = 1..8):
//   position noise   x, y += N(0, 0.3 m)
//   speed wobble     along-track offset += sum_{j <= i} w_j * 0.5 s, w_j ~ N(0, 1.0 m/s) (random-walk progress)
//   heading jitter   heading += N(0, 0.05 rad)
// from two datasets: "test" = the first --test-scenes scenes of --test FILE (default 200 of the synthetic test
// split; any scene file, e.g. the NGSIM test split out/ngsim/test.jsonl of scripts/make_ngsim_splits.sh), and
// "fixtures" = the CommonRoad recordings of --fixtures DIR cut into scenes (default the bundled fixtures, the same
// scenes as `rewam import commonroad data/commonroad-fixtures/*.xml`: synthetic stand-ins, NOT real traffic; a DIR
// that does not exist skips the dataset). Slow backends (ipopt-exact, ipopt-lbfgs, ipopt-mumps, nlopt-*) run on the
// first --slow-limit trajectories of each dataset (default 40) and --slow-sets sets (default 1); every figure says its
// n.
//
// Per backend ("none" = the input unrefined; "ipopt" = the refiner's Ipopt: Gauss-Newton Hessian, Eigen LDL^T;
// "ipopt-exact" / "ipopt-lbfgs" = the exact / limited-memory Hessian; "ipopt-mumps" = Gauss-Newton with
// MUMPS, the linear solver of Debian's Ipopt; any of them followed by ":shooting" or ":collocation" for
// RefineOptions::formulation, "ipopt...:tol" for Ipopt without its first-acceptable-iterate stop and "ceres...:sparse"
// for Ceres with sparse normal Cholesky, e.g. --backends ceres:collocation,ipopt:shooting:tol; the report's legend
// gives each setting's formulation and stopping rule): share of
// outputs passing all hard limits + drivable + collision, the returned source, PDMS and sub-scores before and
// after (the metric guard applied, as the CLI does), mean and worst displacement from the input, iterations,
// worst violation per check, failing checks before and after, thread CPU (and the process's: NLopt's worker thread),
// and wall time per trajectory (median,
// p95). Sets: --sets per dataset, 8 modes (8 perturbation draws of the ego) x (ego + up to 10 nearest moving
// agents, each agent's logged future perturbed alike), RefineSet on one thread; time per set. The set scenes are
// the ones with the most such agents (--set-scenes dense, the default: issue 6's target is 8 x 11 participants;
// from the whole test file) or the first ones (--set-scenes first; the default before 2026-12-17).
// Every trajectory and every set runs as an isolated case (benchmarks/harness: fork, time limit), so a crash
// or a hang becomes a recorded status. A trajectory is refined several times in its process: the first run is
// reported as the cold time of a fresh process, up to kTrajectoryWarmRuns more warm it up, and the last is timed
// (a planner's refiner runs warm); the first and the timed results must be identical. A set is timed after two
// untimed refinements of its first ego and, when the set should take at most kSetWarmLimitMs, one untimed
// refinement of the whole set (see RunSet).
// With BENCH_REFINE_SET_BREAKDOWN set, each set also prints to stderr its egos' and agents' refinement time and
// its slowest ego's and slowest agent's solver messages (with --no-isolate, to see it on the console); set to
// "all", also every trajectory's time, iterations, source and fallback reason.
// Usage (FILE defaults to data/synthetic/test.jsonl, from the repository root):
//   bench_refine [--test FILE] [--test-scenes N] [--fixtures DIR] [--sets S] [--set-scenes dense|first]
//                [--slow-limit N] [--slow-sets N]
//                [--seed K] [--budget SECONDS] [--backends a,b,...] [--out DIR] [--no-isolate]
#include <time.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "harness.h"
#include "rewam/core/commonroad.h"
#include "rewam/core/error.h"
#include "rewam/core/eval/pdms.h"
#include "rewam/core/scene_io.h"
#include "rewam/refine/refiner.h"

using namespace rewam;
namespace bench = rewam::bench;

namespace {

double ThreadCpu() { return rewam::bench::ThreadCpuSeconds(); }
// CPU time of the whole process: NLopt solves on a worker thread (solvers/src/nlopt_solver.cc), which the calling
// thread's CPU time does not see; a case runs in its own forked process, so this is the case's own work.
double ProcessCpu() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}
using rewam::bench::LoadAverage;
// The benchmark's one Refiner (it refines on one thread): the solvers are set up once and reused, as a
// long-lived caller's are (refiner.h, Refiner).
rewam::refine::Refiner& BenchRefiner() {
  static rewam::refine::Refiner refiner;
  return refiner;
}

std::vector<Pose2> Perturb(const std::vector<Pose2>& poses, std::mt19937_64& rng) {
  std::normal_distribution<double> pos(0.0, 0.3), wobble(0.0, 1.0), jitter(0.0, 0.05);
  std::vector<Pose2> out = poses;
  double along = 0.0;
  for (auto& p : out) {
    along += wobble(rng) * 0.5;
    p.x += along * std::cos(p.heading) + pos(rng);
    p.y += along * std::sin(p.heading) + pos(rng);
    p.heading += jitter(rng);
  }
  return out;
}

bool HasFullFuture(const Scene& s) { return s.ego.HasFuture() && s.ego.future.back().t >= 4.0 - 1e-6; }

struct BackendSetting {
  std::string label;
  refine::Backend backend = refine::Backend::kSmooth;
  refine::Formulation formulation = refine::Formulation::kAuto;  // ":shooting" / ":collocation"
  bool full_tolerance = false;  // ":tol": Ipopt without its acceptable-iterate stop (acceptable_iterations 0)
  bool sparse = false;          // ":sparse": Ceres with sparse normal Cholesky
  // Ipopt variants of the refiner's default (Gauss-Newton Hessian, Eigen LDL^T): another Hessian, MUMPS.
  std::optional<solvers::IpoptOptions::Hessian> hessian;
  std::string linear_solver;  // empty: the default
  bool none = false;
  bool slow = false;
};

// A backend name, optionally followed by ":shooting" or ":collocation" (RefineOptions::formulation), ":tol" (Ipopt:
// stop at tol 1e-6 only, not at the first acceptable iterate) and ":sparse" (Ceres: sparse normal Cholesky).
BackendSetting ParseSetting(const std::string& label) {
  BackendSetting s;
  s.label = label;
  std::stringstream parts(label);
  std::string name, part;
  std::getline(parts, name, ':');
  while (std::getline(parts, part, ':')) {
    if (part == "tol") {
      s.full_tolerance = true;
    } else if (part == "sparse") {
      s.sparse = true;
    } else {
      s.formulation = refine::ParseFormulation(part);
    }
  }
  if (name == "none") {
    s.none = true;
    return s;
  }
  using Hessian = solvers::IpoptOptions::Hessian;
  if (name == "ipopt-lbfgs") {
    s.backend = refine::Backend::kIpopt;
    s.hessian = Hessian::kLimitedMemory;
  } else if (name == "ipopt-exact") {
    s.backend = refine::Backend::kIpopt;
    s.hessian = Hessian::kExact;
  } else if (name == "ipopt-mumps") {
    s.backend = refine::Backend::kIpopt;
    s.linear_solver = "mumps";
  } else {
    s.backend = refine::ParseBackend(name);
  }
  // Slow: the Ipopt variants (seconds per set) and NLopt (dense SLSQP, AUGLAG's many evaluations).
  s.slow = (s.backend == refine::Backend::kIpopt && name != "ipopt") || s.backend == refine::Backend::kNloptSlsqp ||
           s.backend == refine::Backend::kNloptAuglag;
  if (s.full_tolerance && s.backend != refine::Backend::kIpopt) throw Error("bench_refine: ':tol' is for ipopt only");
  if (s.sparse && s.backend != refine::Backend::kCeres) throw Error("bench_refine: ':sparse' is for ceres only");
  return s;
}

refine::RefineOptions OptionsFor(const BackendSetting& s, double budget) {
  refine::RefineOptions o;
  o.backend = s.none ? refine::Backend::kSmooth : s.backend;
  o.formulation = s.formulation;
  o.time_budget_s = budget;
  if (s.full_tolerance) o.solver.ipopt.acceptable_iterations = 0;
  if (s.sparse) o.solver.ceres.linear_solver = solvers::CeresOptions::LinearSolver::kSparseNormalCholesky;
  if (s.hessian) o.solver.ipopt.hessian = *s.hessian;
  if (!s.linear_solver.empty()) o.solver.ipopt.linear_solver = s.linear_solver;
  return o;
}

// What the setting solves and when its backend stops, from the options it runs with (the report's legend).
std::string FormulationOf(const BackendSetting& s) {
  if (s.none || s.backend == refine::Backend::kSmooth) return "-";
  return refine::ToString(OptionsFor(s, 1.0).SolvedFormulation());
}
std::string StoppingRuleOf(const BackendSetting& s) {
  if (s.none || s.backend == refine::Backend::kSmooth) return "- (no solver)";
  const refine::RefineOptions o = OptionsFor(s, 1.0);
  const solvers::SolverOptions& so = o.solver;
  std::ostringstream os;
  os.precision(3);
  switch (s.backend) {
    case refine::Backend::kIpopt:
      if (so.ipopt.acceptable_iterations == 0) {
        os << "tol " << so.tolerance << " only (acceptable stop off), violation " << so.constraint_tolerance;
      } else {
        os << "first of: tol " << so.tolerance << ", or " << so.ipopt.acceptable_iterations
           << " acceptable iterate(s) (NLP error " << so.ipopt.acceptable_tolerance << ", violation "
           << so.constraint_tolerance << "; a result failing verification is solved again with 15)";
      }
      os << "; max " << o.max_iterations << " iterations";
      break;
    case refine::Backend::kCeres:
      os << "augmented Lagrangian until violation " << so.constraint_tolerance << " (mu from "
         << so.ceres.initial_penalty << " x" << so.ceres.penalty_growth << " per round, ends after "
         << so.ceres.max_stalled_rounds << " stalled rounds); per round Ceres function tol "
         << so.ceres.function_tolerance << ", parameter tol " << so.ceres.parameter_tolerance << ", "
         << so.ceres.max_iterations_per_round << " iterations";
      if (s.sparse) os << "; sparse normal Cholesky";
      break;
    default:
      os << "ftol_rel " << so.nlopt.ftol_rel << ", xtol_rel " << so.nlopt.xtol_rel << ", violation "
         << std::min(so.constraint_tolerance, 1e-6) << "; max "
         << (s.backend == refine::Backend::kNloptSlsqp ? 5 : 50) * o.max_iterations << " evaluations";
      break;
  }
  return os.str();
}

struct Dataset {
  std::string name;
  std::vector<Scene> scenes;
  std::vector<refine::SceneContext> contexts;
  std::vector<std::vector<refine::Obstacle>> obstacles;
  std::vector<std::unique_ptr<eval::SceneEvaluator>> evaluators;
  struct Item {
    size_t scene;
    std::vector<Pose2> input;
  };
  std::vector<Item> items;
  size_t trajectory_scenes = 0;    // items come from scenes [0, trajectory_scenes)
  std::vector<size_t> set_scenes;  // the scenes refined as sets
};

void Prepare(Dataset& d, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  for (size_t s = 0; s < d.scenes.size(); ++s) {
    d.contexts.push_back(refine::SceneContext::FromScene(d.scenes[s]));
    d.obstacles.push_back(refine::SceneObstacles(d.scenes[s]));
    d.evaluators.push_back(std::make_unique<eval::SceneEvaluator>(d.scenes[s]));
    if (s < d.trajectory_scenes && HasFullFuture(d.scenes[s]))
      d.items.push_back({s, Perturb(ToNavsimPoses(d.scenes[s].ego.FutureTrajectory()), rng)});
  }
}

// The agents a set refines besides the ego: up to 10 moving obstacles logged over the whole 4 s horizon,
// nearest to the ego first.
std::vector<const refine::Obstacle*> SetAgents(const Scene& sc, const std::vector<refine::Obstacle>& obstacles) {
  std::vector<const refine::Obstacle*> movers;
  for (const refine::Obstacle& o : obstacles) {
    if (o.center.EndTime() < 4.0 - 1e-6 || o.center.StartTime() > 1e-9) continue;
    if (o.type == AgentType::kStaticObject) continue;
    movers.push_back(&o);
  }
  const Vec2 ego = sc.ego.Current().pose.Position();
  std::stable_sort(movers.begin(), movers.end(), [&](const refine::Obstacle* a, const refine::Obstacle* b) {
    return (a->center.PoseAt(0.0).Position() - ego).norm() < (b->center.PoseAt(0.0).Position() - ego).norm();
  });
  if (movers.size() > 10) movers.resize(10);
  return movers;
}

// The scenes refined as sets: `n` scenes with a full ego future. "dense": the ones with the most set agents
// (ties: the earlier scene), so that the sets come as close to issue 6's 8 modes x 11 participants as the data
// allows; "first": the first ones.
std::vector<size_t> PickSetScenes(const std::vector<Scene>& scenes, int n, const std::string& pick) {
  std::vector<std::pair<size_t, size_t>> candidates;  // (set agents, scene)
  for (size_t s = 0; s < scenes.size(); ++s) {
    if (!HasFullFuture(scenes[s])) continue;
    const size_t agents = pick == "dense" ? SetAgents(scenes[s], refine::SceneObstacles(scenes[s])).size() : 0;
    candidates.emplace_back(agents, s);
  }
  std::stable_sort(candidates.begin(), candidates.end(),
                   [](const auto& a, const auto& b) { return a.first > b.first; });
  std::vector<size_t> out;
  for (size_t i = 0; i < candidates.size() && static_cast<int>(i) < n; ++i) out.push_back(candidates[i].second);
  return out;
}

const char* kSub[6] = {"nc", "dac", "ttc", "ep", "c", "pdms"};
double SubScore(const eval::SubScores& s, int i) {
  const double v[6] = {s.nc, s.dac, s.ttc, s.ep, s.comfort, s.pdms};
  return v[i];
}

std::string CheckName(int c) { return refine::ToString(static_cast<refine::Check>(c)); }

// The ego of scene `s` on `trajectory`, against the scene's obstacles.
refine::RefineInput EgoInput(const Dataset& d, size_t s, const Trajectory& trajectory) {
  refine::RefineInput in;
  in.trajectory = trajectory;
  in.initial = refine::EgoInitialState(d.scenes[s]);
  in.vehicle = d.scenes[s].ego.vehicle;
  in.obstacles = d.obstacles[s];
  return in;
}

// Untimed runs between the cold one and the timed one, while they and the cold one add up to less than
// kTrajectoryWarmMs (a slow backend, where a page copy is a few per cent, gets none). A
// forked child shares the parent's heap copy-on-write, and malloc hands the child free chunks in pages the parent
// still shares, so each run still pays page copies for the chunks it meets first: with the 200 test scenes loaded,
// Ceres' second run took 3.3 ms (median), the third 2.2, the fourth 1.8, the fifth 1.6 and the sixth 1.1, which
// is what the same trajectories take in one long-running process (--no-isolate: 1.04 ms). Before 2026-12-21 the
// second run was timed.
constexpr int kTrajectoryWarmRuns = 4;
constexpr double kTrajectoryWarmMs = 40.0;

bench::Row RunTrajectory(const Dataset& d, size_t i, const BackendSetting& setting, double budget) {
  const Dataset::Item& item = d.items[i];
  const Scene& sc = d.scenes[item.scene];
  const refine::RefineInput in = EgoInput(d, item.scene, Trajectory::FromPoses(item.input, 0.5, 0.5));
  const refine::RefineOptions o = OptionsFor(setting, budget);
  // Each case runs in a freshly forked process, whose first refinement pays for page faults, cold caches and lazy
  // initialisation: about 10 ms for Ceres on the test split, several warm refinements. A planner refines many
  // trajectories in one process, so the timed run comes after the warm-up runs (kTrajectoryWarmRuns) on the same
  // input; the first is recorded as cold_cpu_ms, and it and the timed one must be identical (repeat_differs).
  double cold_cpu = 0.0;
  std::vector<Pose2> cold_poses;
  if (!setting.none) {
    const double cc = ThreadCpu();
    cold_poses = BenchRefiner().Refine(in, &d.contexts[item.scene], o).resampled;
    cold_cpu = 1e3 * (ThreadCpu() - cc);
    double warm_ms = 0.0;
    for (int run = 0; run < kTrajectoryWarmRuns && cold_cpu + warm_ms < kTrajectoryWarmMs; ++run) {
      const double cw = ThreadCpu();
      (void)BenchRefiner().Refine(in, &d.contexts[item.scene], o);
      warm_ms += 1e3 * (ThreadCpu() - cw);
    }
  }
  const auto w0 = std::chrono::steady_clock::now();
  const double c0 = ThreadCpu(), p0 = ProcessCpu();
  refine::RefineResult r = BenchRefiner().Refine(in, &d.contexts[item.scene], o);
  const double cpu = 1e3 * (ThreadCpu() - c0), process_cpu = 1e3 * (ProcessCpu() - p0);
  const double wall = 1e3 * std::chrono::duration<double>(std::chrono::steady_clock::now() - w0).count();
  const bool repeat_differs =
      !setting.none && !std::equal(cold_poses.begin(), cold_poses.end(), r.resampled.begin(), r.resampled.end(),
                                   [](const Pose2& a, const Pose2& b) {
                                     return a.x == b.x && a.y == b.y && a.heading == b.heading;
                                   });
  eval::SubScores before, after;
  bool guarded = false;
  if (setting.none) {
    before = after = d.evaluators[item.scene]->Evaluate(item.input);
    r.after = r.before;
    r.feasible = r.before.Feasible();
    r.source = refine::Source::kInput;
    r.iterations = 0;
    r.mean_displacement = r.max_displacement = 0.0;
  } else {
    // The NC/DAC rule on the metric (the CLI does the same; not timed: it runs the PDMS simulation twice).
    guarded = refine::GuardWithMetric(*d.evaluators[item.scene], item.input, &r, &before, &after);
  }
  bench::Row row;
  row["dataset"] = d.name;
  row["backend"] = setting.label;
  row["scene"] = sc.id;
  row["cpu_ms"] = setting.none ? 0.0 : cpu;
  row["process_cpu_ms"] = setting.none ? 0.0 : process_cpu;
  row["cold_cpu_ms"] = cold_cpu;
  row["repeat_differs"] = repeat_differs;
  row["wall_ms"] = setting.none ? 0.0 : wall;
  row["iterations"] = static_cast<long long>(r.iterations);
  row["deadline_hits"] = static_cast<long long>(r.deadline_hits);
  row["feasible"] = r.feasible;
  row["limits_ok"] = r.after.LimitsHold();
  row["source"] = std::string(refine::ToString(r.source));
  row["guarded"] = guarded;
  row["reason"] = r.reason;  // why a fallback (or a failing refined result) was returned; empty otherwise
  row["disp_mean"] = r.mean_displacement;
  row["disp_max"] = r.max_displacement;
  row["cost"] = r.cost;  // the refiner's objective at the returned trajectory (0 when a fallback replaced it)
  row["metric_comfort_before"] = r.before.comfort_metric.Comfortable();
  row["metric_comfort_after"] = r.after.comfort_metric.Comfortable();
  for (int k = 0; k < 6; ++k) {
    row[std::string(kSub[k]) + "_before"] = SubScore(before, k);
    row[std::string(kSub[k]) + "_after"] = SubScore(after, k);
  }
  for (int c = 0; c < refine::kNumChecks; ++c) {
    row["worst_" + CheckName(c)] = r.after.items[static_cast<size_t>(c)].worst;
    row["fail_" + CheckName(c)] = !r.after.items[static_cast<size_t>(c)].Holds();
    row["fail_before_" + CheckName(c)] = !r.before.items[static_cast<size_t>(c)].Holds();
  }
  row["fail_comfort_direct"] = !r.after.comfort_direct.Comfortable();
  row["fail_before_comfort_direct"] = !r.before.comfort_direct.Comfortable();
  return row;
}

// 8 modes x (ego + up to 10 nearest moving agents) of scene `s`.
std::vector<refine::ModeInput> MakeModes(const Dataset& d, size_t s, std::mt19937_64& rng) {
  const Scene& sc = d.scenes[s];
  const std::vector<const refine::Obstacle*> movers = SetAgents(sc, d.obstacles[s]);
  const auto expert = ToNavsimPoses(sc.ego.FutureTrajectory());
  std::vector<refine::ModeInput> modes;
  for (int m = 0; m < 8; ++m) {
    refine::ModeInput mode;
    mode.ego = Trajectory::FromPoses(Perturb(expert, rng), 0.5, 0.5);
    for (const refine::Obstacle* o : movers) {
      std::vector<Pose2> poses;
      for (int i = 1; i <= 8; ++i) poses.push_back(o->center.PoseAt(0.5 * i));
      refine::AgentTrack t;
      t.agent = *o;
      t.agent.center = Trajectory::FromPoses(Perturb(poses, rng), 0.5, 0.5);
      const Pose2 c0 = o->center.PoseAt(0.0), c1 = o->center.PoseAt(0.1);
      t.initial = refine::AgentInitialState(*o, c0, std::hypot(c1.x - c0.x, c1.y - c0.y) / 0.1);
      mode.agents.push_back(t);
    }
    modes.push_back(std::move(mode));
  }
  return modes;
}

// A whole untimed set run before the timed one when the set should take at most this long (its first ego's warm
// time times the participants): in a fresh fork the first set run was 8-14% slower than the next ones (copy-on-
// write pages, see kTrajectoryWarmRuns; the dense test sets, Ceres 102 / 78 / 67 ms, then 94 / 71 / 58 ms, Ipopt
// 567-582 ms, then 527-557 ms), and no slower after that. The slow backends (NLopt, Ipopt with MUMPS, the exact
// Hessian or L-BFGS), where that is a few per cent, are timed after the ego warm-up only.
constexpr double kSetWarmLimitMs = 1000.0;

bench::Row RunSet(const Dataset& d, size_t s, const BackendSetting& setting, double budget, std::uint64_t seed) {
  std::mt19937_64 rng(seed + s);
  const std::vector<refine::ModeInput> modes = MakeModes(d, s, rng);
  refine::SetOptions so;
  so.refine = OptionsFor(setting, budget);
  so.threads = 1;
  const Scene& sc = d.scenes[s];
  // Warm the fresh process up (see RunTrajectory): two untimed refinements of mode 0's ego, then the whole set
  // once when that is cheap (kSetWarmLimitMs).
  if (!modes.empty()) {
    const refine::RefineInput ego = EgoInput(d, s, modes.front().ego);
    (void)BenchRefiner().Refine(ego, &d.contexts[s], so.refine);
    const double ce = ThreadCpu();
    (void)BenchRefiner().Refine(ego, &d.contexts[s], so.refine);
    size_t participants = 0;
    for (const refine::ModeInput& m : modes) participants += 1 + m.agents.size();
    if (1e3 * (ThreadCpu() - ce) * static_cast<double>(participants) <= kSetWarmLimitMs) {
      (void)BenchRefiner().RefineSet(modes, refine::EgoInitialState(sc), sc.ego.vehicle, d.obstacles[s], &d.contexts[s],
                                     so);
    }
  }
  const auto w0 = std::chrono::steady_clock::now();
  const double c0 = ThreadCpu();
  const refine::SetResult r =
      BenchRefiner().RefineSet(modes, refine::EgoInitialState(sc), sc.ego.vehicle, d.obstacles[s], &d.contexts[s], so);
  const double cpu = 1e3 * (ThreadCpu() - c0);
  const double wall = 1e3 * std::chrono::duration<double>(std::chrono::steady_clock::now() - w0).count();
  long long ego_ok = 0, agents = 0, agent_ok = 0;
  double ego_s = 0.0, agent_s = 0.0, slowest = 0.0, slowest_ego = 0.0;
  std::string slowest_what, slowest_ego_what;
  for (const auto& m : r.modes) {
    ego_ok += m.ego.feasible ? 1 : 0;
    ego_s += m.ego.seconds;
    if (m.ego.seconds > slowest_ego) {
      slowest_ego = m.ego.seconds;
      slowest_ego_what = m.ego.solver_message;
    }
    for (const auto& a : m.agents) {
      ++agents;
      agent_ok += a.feasible ? 1 : 0;
      agent_s += a.seconds;
      if (a.seconds > slowest) {
        slowest = a.seconds;
        slowest_what = a.solver_message;
      }
    }
  }
  const char* breakdown = std::getenv("BENCH_REFINE_SET_BREAKDOWN");
  if (breakdown != nullptr && std::string(breakdown) == "all") {  // every trajectory of the set
    for (size_t m = 0; m < r.modes.size(); ++m) {
      const auto line = [&](const std::string& who, const refine::RefineResult& t) {
        std::fprintf(stderr, "  mode %zu %s: %.1f ms, %d iterations, %s%s%s\n", m, who.c_str(), 1e3 * t.seconds,
                     t.iterations, ToString(t.source), t.reason.empty() ? "" : ": ", t.reason.c_str());
      };
      line("ego", r.modes[m].ego);
      for (size_t a = 0; a < r.modes[m].agents.size(); ++a) line("agent " + std::to_string(a), r.modes[m].agents[a]);
    }
  }
  if (breakdown != nullptr) {
    std::fprintf(stderr, "%s %s: egos %.1f ms, agents %.1f ms, slowest ego %.1f ms (%s), slowest agent %.1f ms (%s)\n",
                 sc.id.c_str(), setting.label.c_str(), 1e3 * ego_s, 1e3 * agent_s, 1e3 * slowest_ego,
                 slowest_ego_what.c_str(), 1e3 * slowest, slowest_what.c_str());
  }
  bench::Row row;
  row["dataset"] = d.name;
  row["backend"] = setting.label;
  row["scene"] = sc.id;
  row["set_cpu_ms"] = cpu;
  row["set_wall_ms"] = wall;
  row["participants"] = static_cast<long long>(r.modes.size()) + agents;
  row["ego_feasible"] = ego_ok;
  row["agents_feasible"] = agent_ok;
  row["agents"] = agents;
  return row;
}

std::string Fmt(double v, int prec = 2) {
  if (std::isnan(v)) return "-";
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.*f", prec, v);
  return buf;
}
std::string Sci(double v) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.3g", v);
  return buf;
}

struct Group {
  std::vector<const bench::Row*> rows;
  int failed_runs = 0;
};

double Num(const bench::Row& r, const std::string& k) {
  const auto it = r.find(k);
  if (it == r.end()) return std::nan("");
  if (const double* d = std::get_if<double>(&it->second)) return *d;
  if (const long long* i = std::get_if<long long>(&it->second)) return static_cast<double>(*i);
  if (const bool* b = std::get_if<bool>(&it->second)) return *b ? 1.0 : 0.0;
  return std::nan("");
}
std::string Text(const bench::Row& r, const std::string& k) {
  const auto it = r.find(k);
  if (it == r.end()) return "";
  if (const std::string* s = std::get_if<std::string>(&it->second)) return *s;
  return "";
}

}  // namespace

int main(int argc, char** argv) {
  std::string test_file = "data/synthetic/test.jsonl";  // scripts/make_splits.sh
  const std::string default_fixtures = std::string(REWAM_SOURCE_DIR) + "/data/commonroad-fixtures";
  std::string fixtures = default_fixtures;  // a path that does not exist skips the fixtures dataset
  std::string out_dir = std::string(REWAM_SOURCE_DIR) + "/benchmarks/results";
  int test_scenes = 200, num_sets = 3, slow_limit = 40, slow_sets = 1;
  std::string set_pick = "dense";
  std::uint64_t seed = 7;
  double budget = 1.0;
  bool isolate = true;
  const std::vector<std::string> default_backends = {"none",        "smooth",      "ceres",
                                                     "ipopt",       "ipopt-exact", "ipopt-lbfgs",
                                                     "ipopt-mumps", "nlopt-slsqp", "nlopt-auglag"};
  std::vector<std::string> backends = default_backends;
  try {
    for (int i = 1; i < argc; ++i) {
      const std::string a = argv[i];
      if (a == "--no-isolate") {
        isolate = false;
        continue;
      }
      if (i + 1 >= argc) throw Error("bench_refine: " + a + " needs a value");
      const std::string v = argv[++i];
      if (a == "--test") test_file = v;
      else if (a == "--test-scenes") test_scenes = std::stoi(v);
      else if (a == "--fixtures") fixtures = v;
      else if (a == "--sets") num_sets = std::stoi(v);
      else if (a == "--set-scenes") {
        if (v != "dense" && v != "first") throw Error("bench_refine: --set-scenes must be dense or first, not " + v);
        set_pick = v;
      }
      else if (a == "--slow-limit") slow_limit = std::stoi(v);
      else if (a == "--slow-sets") slow_sets = std::stoi(v);
      else if (a == "--seed") seed = std::stoull(v);
      else if (a == "--budget") budget = std::stod(v);
      else if (a == "--out") out_dir = v;
      else if (a == "--backends") {
        backends.clear();
        std::stringstream ss(v);
        std::string b;
        while (std::getline(ss, b, ',')) backends.push_back(b);
      } else {
        throw Error("bench_refine: unknown option " + a);
      }
    }
    std::vector<BackendSetting> settings;
    for (const auto& b : backends) settings.push_back(ParseSetting(b));

    std::vector<Dataset> datasets(2);
    datasets[0].name = "test";
    if (test_scenes > 0 && std::filesystem::exists(test_file)) {
      // Trajectories from the first --test-scenes scenes; sets from the whole file.
      std::vector<Scene> all = ReadScenes(test_file);
      const size_t first = std::min(all.size(), static_cast<size_t>(test_scenes));
      Dataset& d = datasets[0];
      d.scenes.assign(all.begin(), all.begin() + static_cast<std::ptrdiff_t>(first));
      d.trajectory_scenes = first;
      for (const size_t p : PickSetScenes(all, num_sets, set_pick)) {
        if (p < first) {
          d.set_scenes.push_back(p);
        } else {
          d.set_scenes.push_back(d.scenes.size());
          d.scenes.push_back(all[p]);
        }
      }
    } else if (test_scenes > 0) {
      std::fprintf(stderr, "bench_refine: %s not found: the test dataset is skipped\n", test_file.c_str());
    }
    datasets[1].name = "fixtures";
    if (std::filesystem::exists(fixtures)) {
      std::vector<std::string> files;
      for (const auto& e : std::filesystem::directory_iterator(fixtures))
        if (e.path().extension() == ".xml") files.push_back(e.path().string());
      std::sort(files.begin(), files.end());
      for (const auto& f : files)
        for (auto& s : CutScenes(ReadCommonRoad(f))) datasets[1].scenes.push_back(std::move(s));
      datasets[1].trajectory_scenes = datasets[1].scenes.size();
      datasets[1].set_scenes = PickSetScenes(datasets[1].scenes, num_sets, set_pick);
    }
    for (Dataset& d : datasets) Prepare(d, seed);

    std::vector<bench::Column> columns = {{"dataset", bench::ColumnType::kText, ""},
                                          {"backend", bench::ColumnType::kText, ""},
                                          {"scene", bench::ColumnType::kText, ""},
                                          {"cpu_ms", bench::ColumnType::kReal, "ms"},
                                          {"process_cpu_ms", bench::ColumnType::kReal, "ms"},
                                          {"cold_cpu_ms", bench::ColumnType::kReal, "ms"},
                                          {"repeat_differs", bench::ColumnType::kBool, ""},
                                          {"wall_ms", bench::ColumnType::kReal, "ms"},
                                          {"iterations", bench::ColumnType::kInteger, ""},
                                          {"deadline_hits", bench::ColumnType::kInteger, ""},
                                          {"feasible", bench::ColumnType::kBool, ""},
                                          {"limits_ok", bench::ColumnType::kBool, ""},
                                          {"source", bench::ColumnType::kText, ""},
                                          {"guarded", bench::ColumnType::kBool, ""},
                                          {"reason", bench::ColumnType::kText, ""},
                                          {"disp_mean", bench::ColumnType::kReal, "m"},
                                          {"disp_max", bench::ColumnType::kReal, "m"},
                                          {"cost", bench::ColumnType::kReal, ""},
                                          {"metric_comfort_before", bench::ColumnType::kBool, ""},
                                          {"metric_comfort_after", bench::ColumnType::kBool, ""},
                                          {"fail_comfort_direct", bench::ColumnType::kBool, ""},
                                          {"fail_before_comfort_direct", bench::ColumnType::kBool, ""},
                                          {"set_cpu_ms", bench::ColumnType::kReal, "ms"},
                                          {"set_wall_ms", bench::ColumnType::kReal, "ms"},
                                          {"participants", bench::ColumnType::kInteger, ""},
                                          {"ego_feasible", bench::ColumnType::kInteger, ""},
                                          {"agents_feasible", bench::ColumnType::kInteger, ""},
                                          {"agents", bench::ColumnType::kInteger, ""}};
    for (int k = 0; k < 6; ++k) {
      columns.push_back({std::string(kSub[k]) + "_before", bench::ColumnType::kReal, ""});
      columns.push_back({std::string(kSub[k]) + "_after", bench::ColumnType::kReal, ""});
    }
    for (int c = 0; c < refine::kNumChecks; ++c) {
      columns.push_back({"worst_" + CheckName(c), bench::ColumnType::kReal, ""});
      columns.push_back({"fail_" + CheckName(c), bench::ColumnType::kBool, ""});
      columns.push_back({"fail_before_" + CheckName(c), bench::ColumnType::kBool, ""});
    }
    bench::Log log("refine", columns);
    const std::string load_start = LoadAverage();
    log.SetMeta("seed", std::to_string(seed));
    log.SetMeta("budget_s", Fmt(budget, 3));
    log.SetMeta("threads", "1 (one trajectory or set at a time, RefineSet threads = 1)");
    log.SetMeta("load_average_start", load_start);
    log.SetMeta("test_split", test_file + " (trajectories: the first " + std::to_string(datasets[0].trajectory_scenes) +
                                  " scenes)");
    for (const Dataset& d : datasets) {
      std::string ids;
      for (const size_t sc : d.set_scenes)
        ids += (ids.empty() ? "" : ", ") + d.scenes[sc].id + " (" +
               std::to_string(8 * (1 + SetAgents(d.scenes[sc], d.obstacles[sc]).size())) + ")";
      log.SetMeta(d.name + "_sets", "--set-scenes " + set_pick + ": " + (ids.empty() ? "none" : ids));
    }
    log.SetMeta("fixtures", fixtures + " (" + std::to_string(datasets[1].scenes.size()) + " scenes" +
                                (fixtures == default_fixtures
                                     ? "; synthetic CommonRoad stand-ins, not real NGSIM traffic)"
                                     : ")"));

    bench::RunOptions ro;
    ro.isolate = isolate;
    ro.timeout_seconds = 60.0;  // per trajectory; a set gets 88 x the budget + 60 s (RunSet below)
    // Results by (dataset, backend) for the report (also kept in the log).
    std::map<std::pair<std::string, std::string>, Group> traj, sets;
    std::vector<bench::RunResult> keep;
    std::vector<std::pair<std::string, std::string>> keep_group;  // (dataset, backend) of each run
    std::vector<bool> keep_is_set;
    keep.reserve(100000);
    for (const Dataset& d : datasets) {
      for (const BackendSetting& s : settings) {
        const size_t n = s.slow ? std::min(d.items.size(), static_cast<size_t>(std::max(0, slow_limit)))
                                : d.items.size();
        std::fprintf(stderr, "%s / %s: %zu trajectories\n", d.name.c_str(), s.label.c_str(), n);
        for (size_t i = 0; i < n; ++i) {
          bench::RunResult r = bench::RunCase([&] { return RunTrajectory(d, i, s, budget); }, ro);
          log.Add(d.name + "/" + s.label + "/" + std::to_string(i), r);
          keep.push_back(std::move(r));
          keep_group.emplace_back(d.name, s.label);
          keep_is_set.push_back(false);
        }
        if (s.none) continue;
        int done = 0;
        const int set_count = s.slow ? std::min(num_sets, slow_sets) : num_sets;
        for (size_t k = 0; k < d.set_scenes.size() && done < set_count; ++k) {
          const size_t sc = d.set_scenes[k];
          bench::RunOptions set_ro = ro;
          set_ro.timeout_seconds = 88.0 * budget + 60.0;
          bench::RunResult r = bench::RunCase([&] { return RunSet(d, sc, s, budget, seed); }, set_ro);
          log.Add(d.name + "/" + s.label + "/set" + std::to_string(done), r);
          keep.push_back(std::move(r));
          keep_group.emplace_back(d.name, s.label);
          keep_is_set.push_back(true);
          ++done;
        }
      }
    }
    for (size_t k = 0; k < keep.size(); ++k) {
      const bench::RunResult& r = keep[k];
      // A failed run has no row: it is counted under the case it was (dataset, backend, set or trajectory).
      Group& g = (keep_is_set[k] ? sets : traj)[keep_group[k]];
      if (r.status != bench::RunStatus::kOk) {
        ++g.failed_runs;
        continue;
      }
      g.rows.push_back(&r.row);
    }
    for (const bench::RunResult& r : keep) {
      if (r.status == bench::RunStatus::kOk) continue;
      // Rows of failed runs are empty: count them under the case's own name (printed below).
      std::fprintf(stderr, "run failed (%s): %s\n", bench::ToString(r.status), r.message.c_str());
    }
    log.SetMeta("load_average_end", LoadAverage());

    // ---- the report ----
    std::ostringstream md;
    md << "# Refiner and solver comparison (bench_refine)\n\n";
    md << "Command: `build/benchmarks/bench_refine --test " << test_file << " --test-scenes " << test_scenes
       << " --sets " << num_sets << " --set-scenes " << set_pick << " --slow-limit " << slow_limit << " --slow-sets " << slow_sets << " --seed " << seed << " --budget " << budget;
    if (fixtures != default_fixtures) md << " --fixtures " << fixtures;
    if (backends != default_backends) {
      md << " --backends ";
      for (size_t b = 0; b < backends.size(); ++b) md << (b ? "," : "") << backends[b];
    }
    md << "`\n\n";
    md << "Machine: `cpu`, `cores` and `memory` below (a shared VM: other jobs may have been running, see the load\n"
          "averages; thread CPU time is the figure to compare, wall time includes waiting for a core). One thread\n"
          "refines; `CPU` is its thread CPU time, `process CPU` the whole forked case's (NLopt solves on a worker\n"
          "thread, which only the process CPU time sees).\n\n";
    md << log.MetaMarkdown() << "\n";
    md << "Inputs: expert ego futures perturbed like generative samples (position noise N(0, 0.3 m), speed wobble\n"
          "as a random walk of N(0, 1 m/s) x 0.5 s along the track, heading jitter N(0, 0.05 rad), at the 8 poses\n"
          "0.5 s apart). `test` = the first "
       << datasets[0].trajectory_scenes << " scenes of " << test_file
       << " (sets: its\n"
          "densest scenes, from the whole file); `fixtures` = the CommonRoad scenes of "
       << fixtures << " (" << datasets[1].scenes.size()
       << " scenes; the bundled\n"
          "fixtures are synthetic stand-ins, not real traffic). `none` = the\n"
          "input itself. Slow backends ran on the first "
       << slow_limit << " trajectories and " << slow_sets
       << " set(s) of each dataset (n says).\n"
          "Feasible = every hard limit (full bounds), drivable area by corners and collisions by boxes hold.\n"
          "disp mean / worst = the returned plan's distance from the input (the reference the cost tracks) at the\n"
          "input's timestamps, mean over trajectories / worst. Cut by deadline = trajectories whose refinement the\n"
          "--budget cut short (RefineResult::deadline_hits > 0: only these can depend on the machine's load).\n"
          "Times are warm: each case runs in its own forked process; a trajectory is refined there once cold\n"
          "(`cold CPU`: page faults, cold caches, lazy initialisation of a fresh process), up to 4 times more\n"
          "while these runs add up to under 40 ms (the fork's copy-on-write pages), and then timed (`repeat\n"
          "differs` counts trajectories whose cold and timed results were not bitwise equal); a set is timed after\n"
          "two untimed refinements of its first ego and, when that ego's time x participants is at most 1 s, one\n"
          "untimed run of the whole set.\n\n";
    md << "Settings: the formulation each one solves (`auto` resolved: shooting for ceres, collocation otherwise;\n"
          "refiner.h) and when its backend stops (the refiner's solver settings, RefinerSolverDefaults, unless the\n"
          "label changes them). The deadline is --budget per trajectory for every setting.\n\n"
          "| setting | formulation | stopping rule |\n|---|---|---|\n";
    for (const BackendSetting& s : settings)
      md << "| " << s.label << " | " << FormulationOf(s) << " | " << StoppingRuleOf(s) << " |\n";
    md << "\n";
    std::vector<std::string> svg_labels;
    std::vector<bench::Stats> svg_stats;
    for (const Dataset& d : datasets) {
      if (d.items.empty()) continue;
      md << "## " << d.name << ": single ego trajectories\n\n";
      md << "| backend | n | feasible % | limits % | CPU med ms | CPU p95 ms | process CPU med ms | process CPU p95 ms "
            "| wall med ms | wall p95 ms | cold CPU med ms "
            "| iters med | disp mean m | disp worst m | sources | repeat differs | cut by deadline | runs failed |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
      for (const BackendSetting& s : settings) {
        const Group& g = traj[{d.name, s.label}];
        const double n = static_cast<double>(g.rows.size());
        std::vector<double> cpu, pcpu, wall, cold, it, dm;
        double feas = 0, lim = 0, worst_disp = 0;
        int differs = 0, cut = 0;
        std::map<std::string, int> src;
        for (const bench::Row* r : g.rows) {
          cpu.push_back(Num(*r, "cpu_ms"));
          pcpu.push_back(Num(*r, "process_cpu_ms"));
          wall.push_back(Num(*r, "wall_ms"));
          cold.push_back(Num(*r, "cold_cpu_ms"));
          differs += Num(*r, "repeat_differs") > 0 ? 1 : 0;
          cut += Num(*r, "deadline_hits") > 0 ? 1 : 0;
          it.push_back(Num(*r, "iterations"));
          dm.push_back(Num(*r, "disp_mean"));
          feas += Num(*r, "feasible");
          lim += Num(*r, "limits_ok");
          worst_disp = std::max(worst_disp, Num(*r, "disp_max"));
          src[Text(*r, "source") + (Num(*r, "guarded") > 0 ? "(guard)" : "")]++;
        }
        std::string sources;
        for (const auto& [k, v] : src) sources += k + ":" + std::to_string(v) + " ";
        double mean_disp = 0;
        for (double v : dm) mean_disp += v / std::max(1.0, n);
        md << "| " << s.label << " | " << g.rows.size() << " | " << Fmt(100 * feas / std::max(1.0, n), 1) << " | "
           << Fmt(100 * lim / std::max(1.0, n), 1) << " | " << Fmt(bench::Percentile(cpu, 50)) << " | "
           << Fmt(bench::Percentile(cpu, 95)) << " | " << Fmt(bench::Percentile(pcpu, 50)) << " | "
           << Fmt(bench::Percentile(pcpu, 95)) << " | " << Fmt(bench::Percentile(wall, 50)) << " | "
           << Fmt(bench::Percentile(wall, 95)) << " | " << Fmt(bench::Percentile(cold, 50)) << " | "
           << Fmt(bench::Percentile(it, 50), 0) << " | " << Fmt(mean_disp, 3) << " | " << Fmt(worst_disp, 2) << " | "
           << sources << "| " << differs << " | " << cut << " | " << g.failed_runs << " |\n";
        if (!s.none) {
          svg_labels.push_back(d.name + " " + s.label);
          svg_stats.push_back(bench::Summarize(cpu));
        }
      }
      md << "\nPDMS and sub-scores, mean before -> after (after the metric guard); NC/DAC worse must be 0:\n\n";
      md << "| backend | NC | DAC | TTC | EP | C | PDMS | NC worse | DAC worse |\n|---|---|---|---|---|---|---|---|---|\n";
      for (const BackendSetting& s : settings) {
        const Group& g = traj[{d.name, s.label}];
        const double n = std::max<double>(1.0, static_cast<double>(g.rows.size()));
        md << "| " << s.label;
        for (int k = 0; k < 6; ++k) {
          double b = 0, a = 0;
          for (const bench::Row* r : g.rows) {
            b += Num(*r, std::string(kSub[k]) + "_before") / n;
            a += Num(*r, std::string(kSub[k]) + "_after") / n;
          }
          md << " | " << Fmt(b, 3) << " -> " << Fmt(a, 3);
        }
        int ncw = 0, dacw = 0;
        for (const bench::Row* r : g.rows) {
          ncw += Num(*r, "nc_after") < Num(*r, "nc_before") ? 1 : 0;
          dacw += Num(*r, "dac_after") < Num(*r, "dac_before") ? 1 : 0;
        }
        md << " | " << ncw << " | " << dacw << " |\n";
      }
      md << "\nWorst violation after refinement per check (max over trajectories; units of the check: m/s^2, "
            "m/s^3, rad/s, rad/s^2, m/s, m (drivable depth shortfall), 1 (collision), m (dynamics)) and, in "
            "brackets, the number of failing trajectories after / before:\n\n| backend |";
      for (int c = 0; c < refine::kNumChecks; ++c) md << " " << CheckName(c) << " |";
      md << " NAVSIM comfort (direct) |\n|---|";
      for (int c = 0; c <= refine::kNumChecks; ++c) md << "---|";
      md << "\n";
      for (const BackendSetting& s : settings) {
        const Group& g = traj[{d.name, s.label}];
        md << "| " << s.label << " |";
        for (int c = 0; c < refine::kNumChecks; ++c) {
          double worst = 0;
          int fail = 0, fail_b = 0;
          for (const bench::Row* r : g.rows) {
            worst = std::max(worst, Num(*r, "worst_" + CheckName(c)));
            fail += Num(*r, "fail_" + CheckName(c)) > 0 ? 1 : 0;
            fail_b += Num(*r, "fail_before_" + CheckName(c)) > 0 ? 1 : 0;
          }
          md << " " << Sci(worst) << " (" << fail << "/" << fail_b << ") |";
        }
        int fail = 0, fail_b = 0;
        for (const bench::Row* r : g.rows) {
          fail += Num(*r, "fail_comfort_direct") > 0 ? 1 : 0;
          fail_b += Num(*r, "fail_before_comfort_direct") > 0 ? 1 : 0;
        }
        md << " (" << fail << "/" << fail_b << ") |\n";
      }
      md << "\n";
      if (num_sets > 0) {
        md << "## " << d.name << ": sets (8 modes x (ego + up to 10 agents), RefineSet, one thread)\n\n";
        md << "| backend | sets | participants | CPU med ms | CPU p95 ms | wall med ms | wall p95 ms | CPU ms per "
              "participant, med | ego feasible % | agents feasible % | runs failed |\n"
              "|---|---|---|---|---|---|---|---|---|---|---|\n";
        for (const BackendSetting& s : settings) {
          if (s.none) continue;
          const Group& g = sets[{d.name, s.label}];
          std::vector<double> cpu, wall, per;
          double ego = 0, egos = 0, ag = 0, ags = 0, lo = 0, hi = 0;
          for (const bench::Row* r : g.rows) {
            const double part = Num(*r, "participants");
            cpu.push_back(Num(*r, "set_cpu_ms"));
            wall.push_back(Num(*r, "set_wall_ms"));
            per.push_back(cpu.back() / std::max(1.0, part));
            ego += Num(*r, "ego_feasible");
            egos += 8;
            ag += Num(*r, "agents_feasible");
            ags += Num(*r, "agents");
            lo = (r == g.rows.front()) ? part : std::min(lo, part);
            hi = std::max(hi, part);
          }
          md << "| " << s.label << " | " << g.rows.size() << " | "
             << (lo == hi ? Fmt(hi, 0) : Fmt(lo, 0) + "-" + Fmt(hi, 0)) << " | "
             << Fmt(bench::Percentile(cpu, 50), 1) << " | " << Fmt(bench::Percentile(cpu, 95), 1) << " | "
             << Fmt(bench::Percentile(wall, 50), 1) << " | " << Fmt(bench::Percentile(wall, 95), 1) << " | "
             << Fmt(bench::Percentile(per, 50), 2) << " | "
             << Fmt(100 * ego / std::max(1.0, egos), 1) << " | " << Fmt(100 * ag / std::max(1.0, ags), 1) << " | "
             << g.failed_runs << " |\n";
        }
        md << "\n";
      }
    }
    md << "Load average at the start: " << load_start << "; at the end: " << LoadAverage() << ".\n";

    std::filesystem::create_directories(out_dir);
    const std::time_t now = std::time(nullptr);
    char date[32];
    std::strftime(date, sizeof(date), "%Y-%m-%d", std::gmtime(&now));
    const std::string base = out_dir + "/refine-" + date;
    const auto write = [](const std::string& path, const std::string& text) {
      const std::string tmp = path + ".tmp";
      {
        std::ofstream f(tmp);
        f << text;
        if (!f) throw Error(path + ": cannot write");
      }
      std::filesystem::rename(tmp, path);
    };
    write(base + ".md", md.str());
    write(base + ".csv", log.ToCsv());
    write(base + ".svg", bench::SvgBarChart("thread CPU time per ego trajectory", "ms", svg_labels, svg_stats));
    std::printf("%s", md.str().c_str());
    std::printf("wrote %s.{md,csv,svg}\n", base.c_str());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_refine: error: %s\n", e.what());
    return 1;
  }
  return 0;
}
