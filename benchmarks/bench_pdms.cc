// bench_pdms: PDMS scenes scored per second on one core (issue 4; aim: 1,000 scenes in under 10 s).
//
//   bench_pdms [SCENES.jsonl] [--n N] [--planner NAME] [--seed S]
// Without a file, N synthetic scenes (the default family mix, seed S) are generated first (not timed). Timed
// per scene: the planner, the scoring context (drivable map, log-replay observation, centreline, PDM-Closed
// with its 15 proposals) and the evaluation (simulation and scoring of PDM-Closed and the plan).
// Single-threaded. Reports wall and process CPU time, since the machine may be shared.
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <string>
#include <thread>

#include "rewam/core/error.h"
#include "rewam/core/eval/pdms.h"
#include "rewam/core/eval/planner.h"
#include "rewam/core/scene_io.h"
#include "rewam/core/synthetic.h"

namespace {

std::string CpuModel() {
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("model name", 0) == 0) return line.substr(line.find(':') + 2);
  return "unknown";
}

}  // namespace

int main(int argc, char** argv) {
  std::string file, planner_name = "human";
  int n = 1000;
  std::uint64_t seed = 7;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--n" && i + 1 < argc)
      n = std::stoi(argv[++i]);
    else if (a == "--planner" && i + 1 < argc)
      planner_name = argv[++i];
    else if (a == "--seed" && i + 1 < argc)
      seed = std::stoull(argv[++i]);
    else if (!a.empty() && a[0] != '-')
      file = a;
    else {
      std::fprintf(stderr, "usage: bench_pdms [SCENES.jsonl] [--n N] [--planner NAME] [--seed S]\n");
      return 2;
    }
  }
  try {
    std::vector<rewam::Scene> scenes;
    if (!file.empty()) {
      scenes = rewam::ReadScenes(file);
      if (static_cast<int>(scenes.size()) > n) scenes.resize(static_cast<size_t>(n));
    } else {
      rewam::GeneratorOptions go;
      go.seed = seed;
      rewam::SceneGenerator gen(go);
      for (int i = 0; i < n; ++i) scenes.push_back(gen.Generate(i));
    }
    const auto planner = rewam::eval::MakePlanner(planner_name);
    char host[256] = "?";
    gethostname(host, sizeof(host));
    std::printf("bench_pdms: %zu scenes from %s, planner %s\n", scenes.size(),
                file.empty() ? ("synthetic seed " + std::to_string(seed)).c_str() : file.c_str(),
                planner_name.c_str());
    std::printf("host %s, %s, %u hardware threads, 1 thread used\n", host, CpuModel().c_str(),
                std::thread::hardware_concurrency());
    double sum = 0.0;
    int invalid = 0;
    const std::clock_t c0 = std::clock();
    const auto t0 = std::chrono::steady_clock::now();
    for (const auto& scene : scenes) {
      try {
        const auto plan = planner->PlanScene(scene);
        const rewam::eval::SceneEvaluator ev(scene);
        sum += ev.Evaluate(plan.poses).pdms;
      } catch (const rewam::Error&) {
        ++invalid;
      }
    }
    const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const double cpu = static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC;
    const double m = static_cast<double>(scenes.size());
    std::printf("scored %zu scenes (%d invalid): wall %.3f s (%.1f scenes/s), cpu %.3f s (%.1f scenes/s)\n",
                scenes.size(), invalid, wall, m / wall, cpu, m / cpu);
    std::printf("per scene: %.3f ms cpu; 1,000 scenes: %.2f s cpu; mean PDMS %.4f\n", 1e3 * cpu / m,
                1e3 * cpu / m, sum / std::max(1.0, m - invalid));
  } catch (const rewam::Error& e) {
    std::fprintf(stderr, "bench_pdms: error: %s\n", e.what());
    return 1;
  }
  return 0;
}
