// bench_refine: the refiner on inputs that look like generative samples (refiner.md section 6; issue 6).
//
// Inputs: the expert (logged) ego trajectories of synthetic scenes (SceneGenerator, seed --seed) and of the
// CommonRoad fixture scenes (data/commonroad-fixtures/*.xml cut with the default CutOptions), as NAVSIM's 8
// poses at 0.5 s, perturbed with a seeded std::mt19937_64 (documented perturbation, per pose i = 1..8):
//   position noise   x, y += N(0, sigma_pos = 0.3 m)
//   speed wobble     along-track offset += sum_{j <= i} w_j * 0.5 s, w_j ~ N(0, 1.0 m/s) (a random-walk
//   progress error) heading jitter   heading += N(0, 0.05 rad)
// Per backend (and the unrefined input, "none"): time per trajectory (wall and thread CPU: the machine is
// shared), iterations, share feasible (all hard limits + drivable + collision), returned source, worst
// violation per check (max over trajectories), displacement from the input, NAVSIM comfort (metric pipeline)
// pass rate before/after, PDMS and sub-scores (eval::SceneEvaluator) before/after. Sets (--sets S scenes): 8
// modes (8 perturbation draws of the ego) x (ego + up to 10 nearest agents, each agent's logged future
// perturbed the same way), RefineSet with one thread; time per set. Usage: bench_refine [--scenes N] [--sets
// S] [--seed K] [--budget SECONDS] [--backends a,b,...] [--data DIR]
#include <time.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "stats.h"
#include "rewam/core/commonroad.h"
#include "rewam/core/eval/pdms.h"
#include "rewam/core/synthetic.h"
#include "rewam/refine/refiner.h"

using namespace rewam;

namespace {

double ThreadCpu() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

using bench::Quantile;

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

struct Stats {
  std::vector<double> wall, cpu, iterations, mean_disp;
  double max_disp = 0.0;
  int n = 0, feasible = 0, comfort_before = 0, comfort_after = 0, limits_after = 0;
  std::map<std::string, int> sources;
  std::array<double, refine::kNumChecks> worst{};
  std::array<int, refine::kNumChecks> failing{};
  double pdms_before = 0, pdms_after = 0, nc_b = 0, nc_a = 0, dac_b = 0, dac_a = 0, ttc_b = 0, ttc_a = 0,
         ep_b = 0, ep_a = 0, c_b = 0, c_a = 0;
  int nc_worse = 0, dac_worse = 0, guarded = 0;
};

}  // namespace

int main(int argc, char** argv) {
  int num_scenes = 30, num_sets = 3;
  std::uint64_t seed = 7;
  double budget = 1.0;
  std::string data = std::string(REWAM_SOURCE_DIR) + "/data/commonroad-fixtures";
  std::vector<std::string> backends = {"smooth", "ipopt", "ceres", "nlopt-auglag", "nlopt-slsqp"};
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string a = argv[i], v = argv[i + 1];
    if (a == "--scenes")
      num_scenes = std::stoi(v);
    else if (a == "--sets")
      num_sets = std::stoi(v);
    else if (a == "--seed")
      seed = std::stoull(v);
    else if (a == "--budget")
      budget = std::stod(v);
    else if (a == "--data")
      data = v;
    else if (a == "--backends") {
      backends.clear();
      std::stringstream ss(v);
      std::string b;
      while (std::getline(ss, b, ',')) backends.push_back(b);
    }
  }
  // Scenes: synthetic, then CommonRoad fixtures.
  std::vector<Scene> scenes;
  {
    GeneratorOptions g;
    g.seed = seed;
    SceneGenerator gen(g);
    for (int i = 0; i < num_scenes; ++i) scenes.push_back(gen.Generate(i));
    int cr = 0;
    if (std::filesystem::exists(data)) {
      std::vector<std::string> files;
      for (const auto& e : std::filesystem::directory_iterator(data)) {
        if (e.path().extension() == ".xml") files.push_back(e.path().string());
      }
      std::sort(files.begin(), files.end());
      for (const auto& f : files) {
        for (auto& s : CutScenes(ReadCommonRoad(f))) {
          scenes.push_back(std::move(s));
          ++cr;
        }
      }
    }
    std::printf("scenes: %d synthetic (seed %llu) + %d CommonRoad fixture scenes\n", num_scenes,
                static_cast<unsigned long long>(seed), cr);
  }
  struct Item {
    size_t scene;
    std::vector<Pose2> input;
  };
  std::vector<Item> items;
  std::mt19937_64 rng(seed);
  for (size_t s = 0; s < scenes.size(); ++s) {
    const Scene& sc = scenes[s];
    if (!sc.ego.HasFuture() || sc.ego.future.back().t < 4.0 - 1e-6) continue;
    items.push_back({s, Perturb(ToNavsimPoses(sc.ego.FutureTrajectory()), rng)});
  }
  std::printf(
      "trajectories: %zu (expert futures, perturbed: pos 0.3 m, speed wobble 1.0 m/s random walk, heading "
      "0.05 rad)\n",
      items.size());
  std::vector<refine::SceneContext> contexts;
  std::vector<std::unique_ptr<eval::SceneEvaluator>> evaluators;
  std::vector<std::vector<refine::Obstacle>> obstacles;
  const double t_ctx = ThreadCpu();
  for (const Scene& sc : scenes) {
    contexts.push_back(refine::SceneContext::FromScene(sc));
    obstacles.push_back(refine::SceneObstacles(sc));
  }
  std::printf("scene context (map + drivable field) build: %.1f ms CPU per scene\n",
              1e3 * (ThreadCpu() - t_ctx) / static_cast<double>(scenes.size()));
  for (const Scene& sc : scenes) evaluators.push_back(std::make_unique<eval::SceneEvaluator>(sc));

  std::vector<eval::SubScores> before(items.size());
  for (size_t i = 0; i < items.size(); ++i) before[i] = evaluators[items[i].scene]->Evaluate(items[i].input);

  std::printf("\n== single ego trajectories (one thread, budget %.2f s) ==\n", budget);
  std::printf("%-13s %5s %8s %8s %8s %8s %6s %6s %8s %8s %7s %7s %6s %6s %6s %6s %6s %6s  sources\n",
              "backend", "n", "wall_med", "wall_p95", "cpu_med", "cpu_p95", "iters", "feas%", "disp_mu",
              "disp_max", "comfB%", "comfA%", "PDMSb", "PDMSa", "NCb/a", "", "DACb/a", "");
  std::map<std::string, Stats> all;
  for (const std::string& name : std::vector<std::string>{"none"}) (void)name;
  for (const std::string& b : backends) {
    Stats st;
    refine::RefineOptions o;
    o.backend = refine::ParseBackend(b);
    o.time_budget_s = budget;
    for (size_t i = 0; i < items.size(); ++i) {
      const Scene& sc = scenes[items[i].scene];
      refine::RefineInput in;
      in.trajectory = Trajectory::FromPoses(items[i].input, 0.5, 0.5);
      in.initial = refine::EgoInitialState(sc);
      in.vehicle = sc.ego.vehicle;
      in.obstacles = obstacles[items[i].scene];
      const auto w0 = std::chrono::steady_clock::now();
      const double c0 = ThreadCpu();
      refine::RefineResult r = refine::RefineTrajectory(in, &contexts[items[i].scene], o);
      st.cpu.push_back(1e3 * (ThreadCpu() - c0));
      st.wall.push_back(1e3 * std::chrono::duration<double>(std::chrono::steady_clock::now() - w0).count());
      // The NC/DAC rule on the metric (not timed: the guard runs the PDMS simulation twice).
      eval::SubScores a;
      if (refine::GuardWithMetric(*evaluators[items[i].scene], items[i].input, &r, nullptr, &a)) ++st.guarded;
      st.iterations.push_back(r.iterations);
      st.mean_disp.push_back(r.mean_displacement);
      st.max_disp = std::max(st.max_disp, r.max_displacement);
      ++st.n;
      st.feasible += r.feasible ? 1 : 0;
      st.limits_after += r.after.LimitsHold() ? 1 : 0;
      st.comfort_before += r.before.comfort_metric.Comfortable() ? 1 : 0;
      st.comfort_after += r.after.comfort_metric.Comfortable() ? 1 : 0;
      st.sources[refine::ToString(r.source)]++;  // after the metric guard
      for (int c = 0; c < refine::kNumChecks; ++c) {
        st.worst[c] = std::max(st.worst[c], r.after.items[c].worst);
        st.failing[c] += r.after.items[c].Holds() ? 0 : 1;
      }
      const eval::SubScores& bf = before[i];
      st.pdms_before += bf.pdms;
      st.pdms_after += a.pdms;
      st.nc_b += bf.nc;
      st.nc_a += a.nc;
      st.dac_b += bf.dac;
      st.dac_a += a.dac;
      st.ttc_b += bf.ttc;
      st.ttc_a += a.ttc;
      st.ep_b += bf.ep;
      st.ep_a += a.ep;
      st.c_b += bf.comfort;
      st.c_a += a.comfort;
      st.nc_worse += a.nc < bf.nc ? 1 : 0;
      st.dac_worse += a.dac < bf.dac ? 1 : 0;
    }
    const double n = std::max(1, st.n);
    std::string sources;
    for (const auto& [k, v] : st.sources) sources += k + ":" + std::to_string(v) + " ";
    sources += "metric-guarded:" + std::to_string(st.guarded);
    std::printf(
        "%-13s %5d %8.2f %8.2f %8.2f %8.2f %6.0f %6.1f %8.3f %8.3f %7.1f %7.1f %6.3f %6.3f %6.3f %6.3f %6.3f "
        "%6.3f  %s\n",
        b.c_str(), st.n, Quantile(st.wall, 0.5), Quantile(st.wall, 0.95), Quantile(st.cpu, 0.5),
        Quantile(st.cpu, 0.95), Quantile(st.iterations, 0.5), 100.0 * st.feasible / n,
        Quantile(st.mean_disp, 0.5), st.max_disp, 100.0 * st.comfort_before / n, 100.0 * st.comfort_after / n,
        st.pdms_before / n, st.pdms_after / n, st.nc_b / n, st.nc_a / n, st.dac_b / n, st.dac_a / n,
        sources.c_str());
    all[b] = st;
  }
  std::printf("\nsub-scores before -> after (means) and where refinement made NC / DAC worse (must be 0):\n");
  std::printf("%-13s %13s %13s %13s %13s %13s %13s  %s  %s\n", "backend", "NC", "DAC", "TTC", "EP", "C",
              "PDMS", "NC_worse", "DAC_worse");
  for (const auto& b : backends) {
    const Stats& st = all[b];
    const double n = std::max(1, st.n);
    std::printf(
        "%-13s %6.3f->%5.3f %6.3f->%5.3f %6.3f->%5.3f %6.3f->%5.3f %6.3f->%5.3f %6.3f->%5.3f  %8d  %9d\n",
        b.c_str(), st.nc_b / n, st.nc_a / n, st.dac_b / n, st.dac_a / n, st.ttc_b / n, st.ttc_a / n,
        st.ep_b / n, st.ep_a / n, st.c_b / n, st.c_a / n, st.pdms_before / n, st.pdms_after / n, st.nc_worse,
        st.dac_worse);
  }
  std::printf(
      "\nworst violation after refinement per check (max over trajectories; failing trajectories):\n%-13s",
      "backend");
  for (int c = 0; c < refine::kNumChecks; ++c)
    std::printf(" %15s", refine::ToString(static_cast<refine::Check>(c)));
  std::printf("\n");
  for (const auto& b : backends) {
    const Stats& st = all[b];
    std::printf("%-13s", b.c_str());
    for (int c = 0; c < refine::kNumChecks; ++c) std::printf(" %9.3g (%3d)", st.worst[c], st.failing[c]);
    std::printf("\n");
  }

  // Sets.
  if (num_sets > 0) {
    std::printf("\n== sets: 8 modes x (ego + up to 10 agents), one thread, budget %.2f s per trajectory ==\n",
                budget);
    std::printf("%-13s %4s %12s %10s %10s %10s %8s %8s\n", "backend", "sets", "participants", "wall_med",
                "wall_p95", "cpu_med", "ego_feas%", "agt_feas%");
    for (const auto& b : backends) {
      std::vector<double> wall, cpu;
      int ego_ok = 0, ego_n = 0, agent_ok = 0, agent_n = 0, participants = 0;
      std::mt19937_64 srng(seed + 1);
      int done = 0;
      for (size_t s = 0; s < scenes.size() && done < num_sets; ++s) {
        const Scene& sc = scenes[s];
        if (!sc.ego.HasFuture() || sc.ego.future.back().t < 4.0 - 1e-6) continue;
        const auto& obs = obstacles[s];
        std::vector<refine::ModeInput> modes;
        const auto expert = ToNavsimPoses(sc.ego.FutureTrajectory());
        for (int m = 0; m < 8; ++m) {
          refine::ModeInput mode;
          mode.ego = Trajectory::FromPoses(Perturb(expert, srng), 0.5, 0.5);
          int count = 0;
          for (const refine::Obstacle& o : obs) {
            if (count >= 10 || o.center.EndTime() < 4.0 - 1e-6 || o.center.StartTime() > 1e-9) continue;
            if (o.type == AgentType::kStaticObject) continue;
            std::vector<Pose2> poses;
            for (int i = 1; i <= 8; ++i) poses.push_back(o.center.PoseAt(0.5 * i));
            refine::AgentTrack t;
            t.agent = o;
            t.agent.center = Trajectory::FromPoses(Perturb(poses, srng), 0.5, 0.5);
            const Pose2 c0 = o.center.PoseAt(0.0);
            const Pose2 c1 = o.center.PoseAt(0.1);
            t.initial = refine::AgentInitialState(o, c0, std::hypot(c1.x - c0.x, c1.y - c0.y) / 0.1);
            mode.agents.push_back(t);
            ++count;
          }
          modes.push_back(std::move(mode));
        }
        refine::SetOptions so;
        so.refine.backend = refine::ParseBackend(b);
        so.refine.time_budget_s = budget;
        so.threads = 1;
        const auto w0 = std::chrono::steady_clock::now();
        const double c0 = ThreadCpu();
        const refine::SetResult r =
            refine::RefineSet(modes, refine::EgoInitialState(sc), sc.ego.vehicle, obs, &contexts[s], so);
        cpu.push_back(1e3 * (ThreadCpu() - c0));
        wall.push_back(1e3 * std::chrono::duration<double>(std::chrono::steady_clock::now() - w0).count());
        participants = 0;
        for (const auto& m : r.modes) {
          ego_ok += m.ego.feasible ? 1 : 0;
          ++ego_n;
          for (const auto& a : m.agents) {
            agent_ok += a.feasible ? 1 : 0;
            ++agent_n;
          }
          participants = std::max(participants, 1 + static_cast<int>(m.agents.size()));
        }
        ++done;
      }
      std::printf("%-13s %4d %12d %10.1f %10.1f %10.1f %8.1f %8.1f\n", b.c_str(), done, participants,
                  Quantile(wall, 0.5), Quantile(wall, 0.95), Quantile(cpu, 0.5),
                  100.0 * ego_ok / std::max(1, ego_n), 100.0 * agent_ok / std::max(1, agent_n));
    }
  }
  return 0;
}
