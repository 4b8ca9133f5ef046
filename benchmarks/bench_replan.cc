// bench_replan: a 10 Hz receding-horizon replanning loop on recorded scenes, cold against warm-started refinement
// (issue 26).
//
//   bench_replan SCENES.jsonl [--scenes 20] [--cycles 30] [--backends ceres,ipopt] [--seed 26] [-o report.md]
//                [--warm-mu-init MU]   (Ipopt's mu_init for the warm variant only; default: the refiner's)
//
// Per scene with a logged ego future of at least 4 s: a fixed reference plan in the scene frame, the logged future
// at 0.5 s (extended past its end at its last speed and heading) with the perturbation of bench_refine (a wobble
// along the path, 0.3 m position and 0.05 rad heading noise; seeded). Cycle c (t_c = 0.1 c s) refines the ego against
// the scene's agents (their logged futures, shifted to t_c) on the reference's 8 poses at t_c + 0.5 .. t_c + 4 s,
// from the initial state of the plan being executed (cycle 0: the scene's; then the previous warm plan's state and
// control at its step 1: the ego drives the plan it has). Every cycle solves the same input three times, in a
// rotating order: cold (no warm start), primal (the previous plan's controls shifted by one step, the last held:
// ShiftWarmStart without multipliers) and warm (the same with the previous solve's multipliers). The loop follows
// the warm plan, so all three see identical inputs.
// Reported per backend and variant: thread CPU and wall time per cycle (median, p95), iterations (median, mean),
// feasible share, how the backend solve was started, and the consistency between cycles: the distance between the
// new plan's positions and the executed previous plan's at the same times (the 4 s overlap, 40 samples), its mean
// per cycle (median / p95 over cycles) and the largest over all cycles.
#include <time.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "rewam/core/error.h"
#include "rewam/core/scene_io.h"
#include "harness.h"
#include "rewam/refine/refiner.h"

using namespace rewam;

namespace {

double ThreadCpu() { return rewam::bench::ThreadCpuSeconds(); }
using rewam::bench::LoadAverage;
// The benchmark's one Refiner (it refines on one thread): the solvers are set up once and reused, as a
// long-lived caller's are (refiner.h, Refiner).
rewam::refine::Refiner& BenchRefiner() {
  static rewam::refine::Refiner refiner;
  return refiner;
}

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  const double pos = q * static_cast<double>(v.size() - 1);
  const size_t i = static_cast<size_t>(std::floor(pos));
  const size_t j = std::min(i + 1, v.size() - 1);
  return v[i] + (pos - static_cast<double>(i)) * (v[j] - v[i]);
}

// The reference plan of a scene at 0.5 s from t = 0.5 to `horizon` s: the logged future, extended at its last
// speed and heading, perturbed as bench_refine does.
std::vector<TrajectoryPoint> ReferencePlan(const Scene& s, double horizon, std::mt19937_64& rng) {
  const Trajectory future = s.ego.FutureTrajectory();
  const double end = future.EndTime();
  const Pose2 last = future.PoseAt(end), before = future.PoseAt(end - 0.5);
  const double speed = std::hypot(last.x - before.x, last.y - before.y) / 0.5;
  std::normal_distribution<double> pos(0.0, 0.3), wobble(0.0, 1.0), jitter(0.0, 0.05);
  std::vector<TrajectoryPoint> out;
  out.push_back({0.0, future.PoseAt(0.0)});
  double along = 0.0;
  for (double t = 0.5; t <= horizon + 1e-9; t += 0.5) {
    Pose2 p = t <= end ? future.PoseAt(t)
                       : Pose2{last.x + speed * (t - end) * std::cos(last.heading),
                               last.y + speed * (t - end) * std::sin(last.heading), last.heading};
    along += wobble(rng) * 0.5;
    p.x += along * std::cos(p.heading) + pos(rng);
    p.y += along * std::sin(p.heading) + pos(rng);
    p.heading += jitter(rng);
    out.push_back({t, p});
  }
  return out;
}

// An obstacle seen from t_c: its trajectory's times lowered by t_c, the points before t_c dropped (the pose at t_c
// interpolated in their place); empty when it ends before t_c.
refine::Obstacle ShiftObstacle(const refine::Obstacle& o, double tc) {
  refine::Obstacle out = o;
  if (o.center.Empty() || o.center.EndTime() < tc + 0.05) {
    out.center = Trajectory();
    return out;
  }
  std::vector<TrajectoryPoint> pts;
  if (o.center.StartTime() <= tc) pts.push_back({0.0, o.center.PoseAt(tc)});
  for (const TrajectoryPoint& p : o.center.Points()) {
    if (p.t > tc + 1e-9) {
      TrajectoryPoint q = p;
      q.t = p.t - tc;
      pts.push_back(q);
    }
  }
  out.center = Trajectory(std::move(pts), "obstacle");
  return out;
}

enum Variant { kCold, kPrimal, kWarm, kVariants };
const char* kVariantName[kVariants] = {"cold", "primal (x only)", "warm (x + multipliers)"};

struct Stats {
  std::vector<double> cpu_ms, wall_ms, iterations, consistency_mean;
  double consistency_max = 0.0;
  int feasible = 0, cycles = 0, primal_dual = 0;
};

}  // namespace

int main(int argc, char** argv) {
  try {
    if (argc < 2) {
      std::cerr << "usage: bench_replan SCENES.jsonl [--scenes N] [--cycles C] [--backends ceres,ipopt] [--seed S] "
                   "[-o report.md]\n";
      return 2;
    }
    std::string path = argv[1], out_path, backends_arg = "ceres,ipopt";
    int max_scenes = 20, cycles = 30;
    double warm_mu_init = 0.0;  // > 0: Ipopt's mu_init for the warm variant (replaces the refiner's 1e-4)
    unsigned seed = 26;
    for (int i = 2; i < argc; ++i) {
      const std::string a = argv[i];
      const auto value = [&]() -> std::string {
        if (i + 1 >= argc) throw Error("bench_replan: " + a + " needs a value");
        return argv[++i];
      };
      if (a == "--scenes") {
        max_scenes = std::stoi(value());
      } else if (a == "--cycles") {
        cycles = std::stoi(value());
      } else if (a == "--backends") {
        backends_arg = value();
      } else if (a == "--seed") {
        seed = static_cast<unsigned>(std::stoul(value()));
      } else if (a == "--warm-mu-init") {
        warm_mu_init = std::stod(value());
      } else if (a == "-o") {
        out_path = value();
      } else {
        throw Error("bench_replan: unknown argument '" + a + "'");
      }
    }
    std::vector<refine::Backend> backends;
    {
      std::stringstream ss(backends_arg);
      std::string b;
      while (std::getline(ss, b, ',')) backends.push_back(refine::ParseBackend(b));
    }
    const std::vector<Scene> all = ReadScenes(path);
    std::vector<const Scene*> scenes;
    // Every k-th scene with a 4 s logged future, spread over the file.
    std::vector<const Scene*> usable;
    for (const Scene& s : all) {
      if (s.ego.HasFuture() && s.ego.future.back().t >= 4.0 - 1e-6) usable.push_back(&s);
    }
    const size_t stride = std::max<size_t>(1, usable.size() / static_cast<size_t>(std::max(1, max_scenes)));
    for (size_t i = 0; i < usable.size() && static_cast<int>(scenes.size()) < max_scenes; i += stride)
      scenes.push_back(usable[i]);
    const double horizon = 0.1 * cycles + 4.0;

    std::ostringstream report;
    std::vector<std::vector<Stats>> stats(backends.size(), std::vector<Stats>(kVariants));
    for (size_t b = 0; b < backends.size(); ++b) {
      refine::RefineOptions o;
      o.backend = backends[b];
      for (size_t si = 0; si < scenes.size(); ++si) {
        const Scene& sc = *scenes[si];
        std::mt19937_64 rng(seed + 7919 * si);
        const Trajectory plan(ReferencePlan(sc, horizon, rng), "reference");
        const double speed = refine::EgoInitialState(sc).speed;
        const refine::SceneContext ctx =
            refine::SceneContext::FromScene(sc, std::clamp(40.0 + speed * (horizon + 1.0), 40.0, 250.0));
        const std::vector<refine::Obstacle> obstacles = refine::SceneObstacles(sc);
        refine::InitialState init = refine::EgoInitialState(sc);
        refine::RefineResult previous;
        bool have_previous = false;
        if (si == 0) {  // untimed: first-use costs (allocations, Ipopt's application, the Eigen LDL^T module)
          refine::RefineInput in;
          in.trajectory = Trajectory::FromPoses(ToNavsimPoses(sc.ego.FutureTrajectory()), 0.5, 0.5);
          in.initial = init;
          in.vehicle = sc.ego.vehicle;
          in.obstacles = obstacles;
          (void)BenchRefiner().Refine(in, &ctx, o);
        }
        for (int c = 0; c < cycles; ++c) {
          const double tc = 0.1 * c;
          refine::RefineInput in;
          std::vector<TrajectoryPoint> ref;
          for (int k = 1; k <= 8; ++k) ref.push_back({0.5 * k, plan.PoseAt(tc + 0.5 * k)});
          in.trajectory = Trajectory(std::move(ref), "reference");
          in.initial = init;
          in.vehicle = sc.ego.vehicle;
          for (const refine::Obstacle& ob : obstacles) {
            refine::Obstacle shifted = ShiftObstacle(ob, tc);
            if (!shifted.center.Empty()) in.obstacles.push_back(std::move(shifted));
          }
          refine::RefineResult results[kVariants];
          std::optional<refine::RefineWarmStart> warm;
          if (have_previous) warm = refine::ShiftWarmStart(previous, 1);
          for (int q = 0; q < kVariants; ++q) {
            const int v = (q + c) % kVariants;  // rotating order
            refine::RefineInput vin = in;
            if (v != kCold && warm) {
              vin.warm_start = *warm;
              if (v == kPrimal) vin.warm_start->duals = refine::RefineDuals();
            }
            refine::RefineOptions vo = o;
            if (v == kWarm && warm_mu_init > 0.0) {
              for (auto& [name, val] : vo.solver.ipopt.numeric_options) {
                if (name == "mu_init") val = warm_mu_init;
              }
            }
            const auto w0 = std::chrono::steady_clock::now();
            const double c0 = ThreadCpu();
            results[v] = BenchRefiner().Refine(vin, &ctx, vo);
            const double cpu = 1e3 * (ThreadCpu() - c0);
            const double wall = 1e3 * std::chrono::duration<double>(std::chrono::steady_clock::now() - w0).count();
            Stats& st = stats[b][static_cast<size_t>(v)];
            st.cpu_ms.push_back(cpu);
            st.wall_ms.push_back(wall);
            st.iterations.push_back(results[v].iterations);
            st.feasible += results[v].feasible ? 1 : 0;
            st.primal_dual += results[v].warm_start == solvers::WarmStartUse::kPrimalDual ? 1 : 0;
            ++st.cycles;
            if (have_previous && results[v].states.size() == 41 && previous.states.size() == 41) {
              double sum = 0.0, worst = 0.0;
              for (int k = 0; k < 40; ++k) {
                const BicycleState& a = results[v].states[static_cast<size_t>(k)];
                const BicycleState& p = previous.states[static_cast<size_t>(k + 1)];
                const double d = std::hypot(a.x - p.x, a.y - p.y);
                sum += d;
                worst = std::max(worst, d);
              }
              st.consistency_mean.push_back(sum / 40.0);
              st.consistency_max = std::max(st.consistency_max, worst);
            }
          }
          // The ego drives the warm plan for 0.1 s.
          previous = results[kWarm];
          have_previous = previous.states.size() == 41 && previous.controls.size() == 40;
          if (!have_previous) break;  // no model trajectory to follow (the input was returned)
          const BicycleState& s1 = previous.states[1];
          init.pose = s1.Pose();
          init.speed = s1.v;
          init.steering = s1.steering;
          init.acceleration = previous.controls[1].acceleration;
        }
      }
      std::fprintf(stderr, "bench_replan: %s done (%zu scenes)\n", refine::ToString(backends[b]), scenes.size());
    }

    char buf[512];
    report << "| backend | variant | cycles | CPU ms median | CPU ms p95 | wall ms median | wall ms p95 | iterations "
              "median | iterations mean | feasible | primal-dual starts | consistency mean m (median / p95) | "
              "consistency max m |\n";
    report << "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n";
    for (size_t b = 0; b < backends.size(); ++b) {
      for (int v = 0; v < kVariants; ++v) {
        const Stats& st = stats[b][static_cast<size_t>(v)];
        double mean_it = 0.0;
        for (double x : st.iterations) mean_it += x;
        mean_it /= std::max<size_t>(1, st.iterations.size());
        std::snprintf(buf, sizeof(buf),
                      "| %s | %s | %d | %.2f | %.2f | %.2f | %.2f | %.0f | %.1f | %.1f%% | %d | %.3f / %.3f | %.3f |\n",
                      refine::ToString(backends[b]), kVariantName[v], st.cycles, Quantile(st.cpu_ms, 0.5),
                      Quantile(st.cpu_ms, 0.95), Quantile(st.wall_ms, 0.5), Quantile(st.wall_ms, 0.95),
                      Quantile(st.iterations, 0.5), mean_it, 100.0 * st.feasible / std::max(1, st.cycles),
                      st.primal_dual, Quantile(st.consistency_mean, 0.5), Quantile(st.consistency_mean, 0.95),
                      st.consistency_max);
        report << buf;
      }
    }
    report << "\nscenes: " << scenes.size() << " of " << path << ", cycles per scene: " << cycles << ", seed: " << seed
           << ", load average at the end: " << LoadAverage() << "\n";
    std::cout << report.str();
    if (!out_path.empty()) {
      std::ofstream f(out_path);
      f << report.str();
    }
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "bench_replan: " << e.what() << "\n";
    return 1;
  }
}
