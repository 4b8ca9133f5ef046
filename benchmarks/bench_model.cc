// bench_model: latency of one ReWAM planning call and training throughput (a reporting program, not a test).
//
//   bench_model [--threads N] [--d D] [--blocks B] [--levels K] [--modes M] [--steps S] [--mid-steps S']
//               [--calls C] [--model FILE]
// Defaults: the spec's planning call, K = 4, M = 8, 11 participants (ego + 10 agents), 4 flow steps, d = 64,
// 2 blocks per DiT, Euler. Prints the median and mean of C calls per stage (world encoding, each level) and the
// training samples/s of the level-1 and level-K stages. Weights are random (timing does not depend on them) unless
// --model is given.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <string>
#include <vector>

#include "rewam/core/model.h"
#include "rewam/core/scene.h"

using namespace rewam;
using namespace rewam::model;

namespace {

std::vector<ObjectState> Track(const Pose2& at_zero, double speed, double t0, double t1, double dt) {
  std::vector<ObjectState> out;
  for (int k = 0; t0 + k * dt <= t1 + 1e-9; ++k) {
    ObjectState s;
    s.t = t0 + k * dt;
    s.pose = at_zero.Advanced(speed * s.t);
    s.pose.heading = at_zero.heading;
    s.vx = speed * std::cos(at_zero.heading);
    s.vy = speed * std::sin(at_zero.heading);
    out.push_back(s);
  }
  return out;
}

Scene BusyScene(int seed) {
  Scene s;
  s.id = "bench" + std::to_string(seed);
  s.ego.history = Track(Pose2(0, 0, 0), 8.0, -1.5, 0.0, 0.5);
  s.ego.future = Track(Pose2(0, 0, 0), 8.0, 0.1, 5.0, 0.1);
  for (int i = 0; i < 10; ++i) {
    Agent a;
    a.id = "a" + std::to_string(i);
    a.length = 4.6;
    a.width = 1.9;
    const double x = -30.0 + 7.0 * i + seed, y = (i % 3) * 3.5;
    const double h = i % 4 == 3 ? 3.14159 : 0.0;
    a.history = Track(Pose2(x, y, h), 5.0 + i % 5, -1.5, 0.0, 0.5);
    a.future = Track(Pose2(x, y, h), 5.0 + i % 5, 0.5, 4.0, 0.5);
    s.agents.push_back(a);
  }
  for (int l = 0; l < 3; ++l) {
    Lane lane;
    lane.id = "l" + std::to_string(l);
    lane.centerline = Polyline({Vec2(-80, 3.5 * l), Vec2(0, 3.5 * l), Vec2(120, 3.5 * l)});
    s.map.lanes.push_back(lane);
  }
  Lane cross;
  cross.id = "cross";
  cross.centerline = Polyline({Vec2(30, -60), Vec2(30, 60)});
  s.map.lanes.push_back(cross);
  s.route.lane_ids = {"l0"};
  return s;
}

// CPU time of the whole process (all threads), ms: on a machine shared with other jobs, wall time overstates the
// cost of a call, so both are reported.
double CpuMs() {
  timespec t;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return t.tv_sec * 1e3 + t.tv_nsec / 1e6;
}

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[v.size() / 2];
}
double Mean(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return v.empty() ? 0.0 : s / v.size();
}

}  // namespace

int main(int argc, char** argv) {
  int threads = 1, d = 64, blocks = 2, levels = 4, modes = 8, steps = 4, mid_steps = 0, calls = 30;
  std::string model_path;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string k = argv[i];
    const int v = std::atoi(argv[i + 1]);
    if (k == "--threads") threads = v;
    else if (k == "--d") d = v;
    else if (k == "--blocks") blocks = v;
    else if (k == "--levels") levels = v;
    else if (k == "--modes") modes = v;
    else if (k == "--steps") steps = v;
    else if (k == "--mid-steps") mid_steps = v;
    else if (k == "--calls") calls = v;
    else if (k == "--model") model_path = argv[i + 1];
    else {
      std::fprintf(stderr, "unknown option %s\n", k.c_str());
      return 2;
    }
  }
  SetThreads(threads);
  ModelConfig c;
  c.d_model = d;
  c.dit_blocks = blocks;
  c.levels = levels;
  c.modes = modes;
  c.flow_steps = steps;
  c.intermediate_flow_steps = mid_steps;
  Model model = model_path.empty() ? Model(c, 1) : Model::Load(model_path);
  if (model_path.empty()) model.RandomizeParameters(2, 0.05f);
  c = model.Config();
  const Scene scene = BusyScene(0);
  const SceneFeatures f = ExtractFeatures(scene, c);
  int participants = 0;
  for (int i = 0; i < f.valid.size(); ++i) participants += f.valid(i) > 0.5f;
  PlanOptions o;
  o.levels = levels;
  o.modes = modes;
  o.flow_steps = steps;
  o.intermediate_flow_steps = mid_steps;
  std::printf("bench_model: d=%d blocks=%d K=%d M=%d S=%d S_mid=%d participants=%d world_tokens=%d threads=%d "
              "params=%lld\n",
              c.d_model, c.dit_blocks, levels, modes, steps,
              mid_steps > 0 ? mid_steps : (c.intermediate_flow_steps > 0 ? c.intermediate_flow_steps : steps),
              participants,
              c.NumWorldTokens(), threads, static_cast<long long>(model.ParameterCount()));
  for (int w = 0; w < 3; ++w) (void)model.Plan(f, o);  // warm-up
  std::vector<double> total, world, extraction, cpu;
  std::vector<std::vector<double>> level(levels + 1);
  for (int i = 0; i < calls; ++i) {
    o.seed = static_cast<std::uint64_t>(i);
    const double c0 = CpuMs();
    const auto a = std::chrono::steady_clock::now();
    const SceneFeatures fi = ExtractFeatures(scene, c);
    const auto b = std::chrono::steady_clock::now();
    const PlanResult r = model.Plan(fi, o);
    const auto e = std::chrono::steady_clock::now();
    cpu.push_back(CpuMs() - c0);
    extraction.push_back(std::chrono::duration<double, std::milli>(b - a).count());
    total.push_back(std::chrono::duration<double, std::milli>(e - a).count());
    world.push_back(r.world_ms);
    for (int k = 0; k <= levels; ++k) level[k].push_back(r.level_ms[k]);
  }
  std::printf("planning call (%d calls): wall median %.1f ms, mean %.1f ms; process CPU time median %.1f ms\n",
              calls, Median(total), Mean(total), Median(cpu));
  std::printf("  feature extraction  median %6.2f ms\n", Median(extraction));
  std::printf("stage wall times:\n  world encoding+K/V  median %6.2f ms\n", Median(world));
  for (int k = 0; k <= levels; ++k) std::printf("  level %d             median %6.2f ms\n", k, Median(level[k]));

  // Training throughput on copies of the scene (the content does not change the cost).
  TrainConfig t;
  t.model = c;
  t.batch_size = 16;
  t.threads = threads;
  t.k_train = std::max(1, std::min(levels, 3));
  std::vector<SceneFeatures> train;
  for (int i = 0; i < 32; ++i) train.push_back(ExtractFeatures(BusyScene(i), c));
  Trainer trainer(t, train);
  for (const auto& [stage, k] : std::vector<std::pair<std::string, int>>{{"world", 1}, {"level1", 1},
                                                                           {"levelk", t.k_train}}) {
    (void)trainer.Step(stage, k);
    const int n = 5;
    const auto a = std::chrono::steady_clock::now();
    for (int i = 0; i < n; ++i) (void)trainer.Step(stage, k);
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - a).count();
    std::printf("training %-6s (K_train=%d, batch %d): %.1f samples/s (%.0f ms/step)\n", stage.c_str(), k,
                t.batch_size, n * t.batch_size / s, 1000.0 * s / n);
  }
  return 0;
}
