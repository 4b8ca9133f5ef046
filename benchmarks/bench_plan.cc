// bench_plan: time per scene of the plan-and-refine Planner (rewam/planner/planner.h), the whole call and each stage
// (features, model = world encoding + levels, refinement, selection), median and p95 of wall and CPU time
// (process CPU: one scene at a time, so it is this call's), after one warm-up call. A reporting program, not a test.
// Also the peak resident memory (getrusage) before the first call and after the last.
//
//   bench_plan --model MODEL.pt [--scenes SCENES.jsonl] [--n N] [--solver NAME|none] [--levels K] [--modes M]
//              [--threads T] [--no-refine-agents] [--agent-radius M|inf] [--seed S]
// Defaults: the Planner's defaults (the model's K and M, kDefaultPlanSolver, agents refined, 1 thread) on the first N =
// 12 scenes of data/synthetic/sample.jsonl. Run with LD_LIBRARY_PATH=/usr/lib/x86_64-linux-gnu/openblas-serial.
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>
#include <vector>

#include "harness.h"
#include "rewam/core/error.h"
#include "rewam/core/scene_io.h"
#include "rewam/planner/planner.h"

using namespace rewam;

namespace {

// Quantile q in [0, 1], by the harness's NumPy-default percentile.
double Quantile(const std::vector<double>& v, double q) { return bench::Percentile(v, 100.0 * q); }

// The process's peak resident set so far (getrusage; Linux reports KiB), in MiB.
double PeakResidentMiB() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_maxrss) / 1024.0;
}

using rewam::bench::LoadAverage;

std::string CpuName() {
  std::ifstream f("/proc/cpuinfo");
  std::string line;
  while (std::getline(f, line))
    if (line.rfind("model name", 0) == 0) return line.substr(line.find(':') + 2);
  return "unknown";
}

void Row(const char* name, const std::vector<double>& wall, const std::vector<double>& cpu) {
  if (cpu.empty()) {
    std::printf("  %-22s wall median %9.2f  p95 %9.2f ms\n", name, Quantile(wall, 0.5), Quantile(wall, 0.95));
  } else {
    std::printf("  %-22s wall median %9.2f  p95 %9.2f ms   cpu median %9.2f  p95 %9.2f ms\n", name,
                Quantile(wall, 0.5), Quantile(wall, 0.95), Quantile(cpu, 0.5), Quantile(cpu, 0.95));
  }
}

}  // namespace

int main(int argc, char** argv) {
  std::string model, scenes_path = std::string(REWAM_SOURCE_DIR) + "/data/synthetic/sample.jsonl";
  int n = 12;
  refine::PlannerOptions o;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "bench_plan: %s needs a value\n", a.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--model") model = next();
    else if (a == "--scenes") scenes_path = next();
    else if (a == "--n") n = std::stoi(next());
    else if (a == "--solver") o.solver = next();
    else if (a == "--levels") o.levels = std::stoi(next());
    else if (a == "--modes") o.modes = std::stoi(next());
    else if (a == "--threads") o.threads = std::stoi(next());
    else if (a == "--seed") o.seed = std::stoull(next());
    else if (a == "--no-refine-agents") o.refine_agents = false;
    else if (a == "--agent-radius")
      o.agent_refine_radius = std::stod(next());  // "inf" reads as infinity
    else {
      std::fprintf(stderr,
                   "usage: bench_plan --model MODEL.pt [--scenes F] [--n N] [--solver S] [--levels K] "
                   "[--modes M] [--threads T] [--no-refine-agents] [--agent-radius M|inf] [--seed S]\n");
      return 2;
    }
  }
  if (model.empty()) {
    std::fprintf(stderr, "bench_plan: --model is required\n");
    return 2;
  }
  try {
    model::SetThreads(1);
    const refine::Planner planner(model, o);
    std::vector<Scene> scenes;
    ForEachScene(scenes_path, [&](Scene&& s) {
      scenes.push_back(std::move(s));
      return static_cast<int>(scenes.size()) < n;
    });
    if (scenes.empty()) throw Error(scenes_path + ": no scenes");
    char host[256] = {0};
    gethostname(host, sizeof(host) - 1);
    const auto& cfg = planner.GetModel().Config();
    std::printf("# bench_plan  host %s, cpu %s, load before %s\n", host, CpuName().c_str(), LoadAverage().c_str());
    std::printf(
        "# model %s (d=%d, agents %d), K=%d M=%d flow steps %d, solver %s, refine agents %s (radius %g m), threads "
        "%d\n",
        model.c_str(), cfg.d_model, cfg.max_agents, o.levels < 0 ? cfg.levels : o.levels,
        o.modes < 0 ? cfg.modes : o.modes, o.flow_steps < 0 ? cfg.flow_steps : o.flow_steps, o.solver.c_str(),
        o.refine_agents ? "on" : "off", o.agent_refine_radius, o.threads);
    std::printf("# scenes: the first %zu of %s (one warm-up call on the first, not counted)\n", scenes.size(),
                scenes_path.c_str());
    const double peak_loaded = PeakResidentMiB();
    (void)planner.Plan(scenes.front());
    std::vector<double> tw, tc, fw, fc, mw, mc, rw, rc, sw, sc, world;
    std::vector<std::vector<double>> levels;
    int refined = 0, feasible = 0, agents = 0, agents_refined = 0;
    for (const Scene& s : scenes) {
      const refine::PlannerResult r = planner.Plan(s);
      const auto& t = r.timing;
      tw.push_back(t.total.wall_ms);
      tc.push_back(t.total.cpu_ms);
      fw.push_back(t.features.wall_ms);
      fc.push_back(t.features.cpu_ms);
      mw.push_back(t.model.wall_ms);
      mc.push_back(t.model.cpu_ms);
      rw.push_back(t.refine.wall_ms);
      rc.push_back(t.refine.cpu_ms);
      sw.push_back(t.select.wall_ms);
      sc.push_back(t.select.cpu_ms);
      world.push_back(t.world_ms);
      if (levels.size() < t.level_ms.size()) levels.resize(t.level_ms.size());
      for (size_t k = 0; k < t.level_ms.size(); ++k) levels[k].push_back(t.level_ms[k]);
      for (const auto& m : r.refined) {
        ++refined;
        feasible += m.ego.feasible ? 1 : 0;
        for (const auto& a : m.agents) {
          ++agents;
          agents_refined += a.reason == refine::kNotRefinedReason ? 0 : 1;
        }
      }
    }
    std::printf("per scene (%zu scenes):\n", scenes.size());
    Row("whole Plan call", tw, tc);
    Row("features", fw, fc);
    Row("model (world+levels)", mw, mc);
    Row("  world encoding", world, {});
    for (size_t k = 0; k < levels.size(); ++k) Row(("  level " + std::to_string(k)).c_str(), levels[k], {});
    Row("refinement", rw, rc);
    Row("selection", sw, sc);
    if (refined > 0) std::printf("refined ego plans feasible: %d of %d\n", feasible, refined);
    if (agents > 0)
      std::printf("agents refined: %d of %d (the others beyond --agent-radius)\n", agents_refined, agents);
    const double peak = PeakResidentMiB();
    std::printf("peak resident memory: %.1f MiB after loading the model and the scenes, %.1f MiB after planning "
                "(the calls add %.1f MiB)\n",
                peak_loaded, peak, peak - peak_loaded);
    std::printf("# load after %s\n", LoadAverage().c_str());
    return 0;
  } catch (const Error& e) {
    std::fprintf(stderr, "bench_plan: %s\n", e.what());
    return 1;
  }
}
