// bench_feasible: the reliability runs of issue 28 (a reporting program, not a test).
//
//   bench_feasible property N [BACKEND ...]      N perturbed trajectories (tests/refine/feasibility_property.h) per
//                                                backend (default: ceres), refined as `rewam refine` does; every
//                                                claim of feasible judged by the independent checker. Prints the
//                                                counts and the first rejected claims.
//   bench_feasible deadlines N BUDGET [BACKEND ...]
//                                                N perturbed trajectories per backend (default: all five) at
//                                                time_budget_s = BUDGET; prints, per backend, the wall time of each
//                                                RefineTrajectory call over the budget: p50 / p99 / max of
//                                                seconds / budget, the count over budget + 10%, deadline hits, and
//                                                the calling thread's CPU time over the budget (p50 / p99: what
//                                                the call cost without the machine's other load).
//   bench_feasible verify N [ROUNDS]            the cost of the collision check between samples (issue 26): N
//                                                perturbed inputs (as `property` makes them) and their Ceres
//                                                refinements, each verified ROUNDS times (default 5) with
//                                                RefineOptions::swept_collision off and on, interleaved; prints the
//                                                median and p95 thread CPU time per Verify call of each and of their
//                                                difference per trajectory, and how many trajectories the check
//                                                between samples found colliding that the samples did not.
// Scenes: the real sample (data/ngsim-sample, three recordings) and the synthetic sample (data/synthetic), with a
// copy of every 6th scene that has a vehicle overlapping the ego at t = 0. Run with `nice -n 10` and say the load.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <iostream>
#include <random>
#include <string>
#include <vector>

#include "../tests/refine/feasibility_property.h"
#include "rewam/core/error.h"

namespace {

using namespace rewam;
using namespace rewam::refine;
using namespace rewam::refine::testing;
// The benchmark's one Refiner (it refines on one thread): the solvers are set up once and reused, as a
// long-lived caller's are (refiner.h, Refiner).
rewam::refine::Refiner& BenchRefiner() {
  static rewam::refine::Refiner refiner;
  return refiner;
}

double ThreadCpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const size_t i = std::min(v.size() - 1, static_cast<size_t>(q * static_cast<double>(v.size() - 1) + 0.5));
  return v[i];
}

int Property(const std::deque<PropertyScene>& scenes, int n, const std::vector<std::string>& backends) {
  int worst = 0;
  for (const std::string& name : backends) {
    RefineOptions options;
    options.backend = ParseBackend(name);
    PropertyTally tally;
    const auto start = std::chrono::steady_clock::now();
    for (int i = 0; i < n; ++i) {
      const PropertyTally one = RunOne(scenes, i, options, 7);
      tally.Add(one);
    }
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    std::printf("property %s: %d trajectories in %.1f s; claims of feasible: result %d (", name.c_str(),
                tally.trajectories, secs, tally.claims);
    for (const auto& [k, c] : tally.claims_by_source) std::printf(" %s %d", k.c_str(), c);
    std::printf(" ), rejected by the checker %d; input (before) %d, rejected %d\n", tally.rejected_claims,
                tally.before_claims, tally.rejected_before_claims);
    for (const std::string& e : tally.examples) std::printf("  rejected: %s\n", e.c_str());
    worst = std::max(worst, tally.rejected_claims + tally.rejected_before_claims);
  }
  return worst == 0 ? 0 : 1;
}

int Deadlines(const std::deque<PropertyScene>& scenes, int n, double budget, const std::vector<std::string>& backends) {
  std::printf("| backend | budget s | n | p50 wall/budget | p99 wall/budget | max wall/budget | over budget+10%% | "
              "trajectories with deadline hits | p50 CPU/budget | p99 CPU/budget |\n"
              "|---|---|---|---|---|---|---|---|---|---|\n");
  for (const std::string& name : backends) {
    RefineOptions options;
    options.backend = ParseBackend(name);
    options.time_budget_s = budget;
    std::vector<double> ratio, cpu;  // wall and this thread's CPU time over the budget
    std::string worst;  // the slowest call: scene, wall time, the backend's own account
    int over = 0, hit = 0;
    for (int i = 0; i < n; ++i) {
      const PropertyScene& s = scenes[static_cast<size_t>(i) % scenes.size()];
      std::mt19937_64 rng(11 * 1000003ULL + static_cast<std::uint64_t>(i));
      const std::vector<Pose2> poses = Perturb(s, (i + i / static_cast<int>(scenes.size())) % 8, rng);
      RefineInput input;
      input.trajectory = Trajectory::FromPoses(poses, kNavsimInterval, kNavsimInterval);
      input.initial = s.initial;
      input.vehicle = s.scene.ego.vehicle;
      input.obstacles = s.obstacles;
      const auto t0 = std::chrono::steady_clock::now();
      const double c0 = ThreadCpuSeconds();
      const RefineResult r = BenchRefiner().Refine(input, &s.context, options);
      const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      cpu.push_back((ThreadCpuSeconds() - c0) / budget);
      if (ratio.empty() || wall / budget > *std::max_element(ratio.begin(), ratio.end())) {
        worst = s.scene.id + ": " + std::to_string(wall) + " s, " + r.solver_message;
      }
      ratio.push_back(wall / budget);
      over += wall > 1.1 * budget ? 1 : 0;
      hit += r.deadline_hits > 0 ? 1 : 0;
    }
    std::printf("| %s | %g | %d | %.3f | %.3f | %.3f | %d | %d | %.3f | %.3f |\n", name.c_str(), budget, n,
                Quantile(ratio, 0.5), Quantile(ratio, 0.99), Quantile(ratio, 1.0), over, hit, Quantile(cpu, 0.5),
                Quantile(cpu, 0.99));
    std::fprintf(stderr, "slowest %s call: %s\n", name.c_str(), worst.c_str());
    std::fflush(stdout);
  }
  return 0;
}

}  // namespace

// One trajectory to verify: its 41 dense poses (and the model's states and controls for a refined one).
struct VerifyCase {
  const PropertyScene* scene = nullptr;
  std::vector<Pose2> dense, metric;
  std::vector<BicycleState> states;
  std::vector<BicycleControl> controls;
};

int VerifyCost(const std::deque<PropertyScene>& scenes, int n, int rounds) {
  std::vector<VerifyCase> cases;
  RefineOptions refine;
  refine.backend = Backend::kCeres;
  for (int i = 0; i < n; ++i) {
    const PropertyScene& s = scenes[static_cast<size_t>(i) % scenes.size()];
    const int kind = (i + i / static_cast<int>(scenes.size())) % 8;
    std::mt19937_64 rng(1000003ULL + static_cast<std::uint64_t>(i));
    const std::vector<Pose2> poses = Perturb(s, kind, rng);
    RefineResult as_input;
    as_input.resampled = poses;
    cases.push_back({&s, ReturnedPoses(as_input, s.initial), poses, {}, {}});
    RefineInput input;
    input.trajectory = Trajectory::FromPoses(poses, kNavsimInterval, kNavsimInterval);
    input.initial = s.initial;
    input.vehicle = s.scene.ego.vehicle;
    input.obstacles = s.obstacles;
    const RefineResult r = BenchRefiner().Refine(input, &s.context, refine);
    if (r.states.size() == static_cast<size_t>(kSteps + 1) && r.controls.size() == static_cast<size_t>(kSteps)) {
      VerifyCase c{&s, {}, r.resampled, r.states, r.controls};
      for (const BicycleState& b : r.states) c.dense.push_back(b.Pose());
      cases.push_back(std::move(c));
    }
  }
  RefineOptions off, on;
  off.swept_collision = false;
  on.swept_collision = true;
  std::vector<double> t_off, t_on, t_diff;
  int found = 0, found_steps = 0;
  for (int round = 0; round < rounds; ++round) {
    for (const VerifyCase& c : cases) {
      const PropertyScene& s = *c.scene;
      const bool model = !c.states.empty();
      double cpu_off = 0.0, cpu_on = 0.0;
      Verification v_off, v_on;
      for (int order = 0; order < 2; ++order) {  // alternate which runs first
        const bool first_on = ((round + order) % 2) == 1;
        const RefineOptions& o = first_on ? on : off;
        const double t0 = ThreadCpuSeconds();
        Verification v = Verify(c.dense, s.initial, s.scene.ego.vehicle, false, s.obstacles, &s.context, c.metric, o,
                                model ? &c.states : nullptr, model ? &c.controls : nullptr);
        const double dt = ThreadCpuSeconds() - t0;
        (first_on ? cpu_on : cpu_off) = dt;
        (first_on ? v_on : v_off) = std::move(v);
      }
      t_off.push_back(cpu_off);
      t_on.push_back(cpu_on);
      t_diff.push_back(cpu_on - cpu_off);
      if (round == 0 && v_on[Check::kCollision].steps > v_off[Check::kCollision].steps) {
        ++found;
        found_steps += v_on[Check::kCollision].steps - v_off[Check::kCollision].steps;
      }
    }
  }
  std::printf(
      "verify: %zu trajectories (%d inputs and their Ceres refinements), %d rounds, thread CPU per Verify call\n",
      cases.size(), n, rounds);
  std::printf("  samples only (swept_collision off): median %.1f us, p95 %.1f us\n", 1e6 * Quantile(t_off, 0.5),
              1e6 * Quantile(t_off, 0.95));
  std::printf("  with the check between samples:     median %.1f us, p95 %.1f us\n", 1e6 * Quantile(t_on, 0.5),
              1e6 * Quantile(t_on, 0.95));
  std::printf("  difference per call (on - off):     median %.1f us, p95 %.1f us\n", 1e6 * Quantile(t_diff, 0.5),
              1e6 * Quantile(t_diff, 0.95));
  std::printf("  trajectories with collisions only between samples: %d (%d more collision steps)\n", found,
              found_steps);
  return 0;
}

int main(int argc, char** argv) {
  try {
    if (argc < 3) {
      std::cerr << "usage: bench_feasible property N [BACKEND ...] | deadlines N BUDGET [BACKEND ...] | verify N "
                   "[ROUNDS]\n";
      return 2;
    }
    const std::string mode = argv[1];
    const int n = std::atoi(argv[2]);
    if (n < 1) throw Error("N must be a positive count");
    const std::deque<PropertyScene> scenes = LoadPropertyScenes(REWAM_SOURCE_DIR);
    int real = 0;
    for (const PropertyScene& s : scenes) real += s.origin == "real" ? 1 : 0;
    std::printf("scenes: %zu (%d real, %zu synthetic, every 6th also with a vehicle overlapping the ego at t = 0)\n",
                scenes.size(), real, scenes.size() - static_cast<size_t>(real));
    if (mode == "property") {
      std::vector<std::string> backends(argv + 3, argv + argc);
      if (backends.empty()) backends = {"ceres"};
      return Property(scenes, n, backends);
    }
    if (mode == "deadlines" && argc >= 4) {
      const double budget = std::atof(argv[3]);
      if (!(budget > 0.0)) throw Error("BUDGET must be positive seconds");
      std::vector<std::string> backends(argv + 4, argv + argc);
      if (backends.empty()) backends = BackendNames();
      return Deadlines(scenes, n, budget, backends);
    }
    if (mode == "verify") {
      const int rounds = argc >= 4 ? std::atoi(argv[3]) : 5;
      if (rounds < 1) throw Error("ROUNDS must be a positive count");
      return VerifyCost(scenes, n, rounds);
    }
    std::cerr << "bench_feasible: unknown mode '" << mode << "'\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "bench_feasible: " << e.what() << "\n";
    return 1;
  }
}
