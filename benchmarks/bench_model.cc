// bench_model: latency of one ReWAM planning call and training throughput (a reporting program, not a test).
//
//   bench_model [--threads N] [--d D] [--blocks B] [--levels K] [--modes M] [--steps S] [--mid-steps S']
//               [--calls C] [--model FILE] [--truncate R0] [--path fast|reference|both] [--train 0|1]
//               [--train-steps N]
// Defaults: the spec's planning call, K = 4, M = 8, 11 participants (ego + 10 agents), 4 flow steps, d = 64,
// 2 blocks per DiT, Euler, the fast inference path. Prints the median and p95 of C calls, wall and CPU time, of the
// whole call and per stage (world encoding and per-call preparation, each level); --path both interleaves the fast
// and the reference path call by call (same load for both). Then, unless --train 0, the training samples/s of the
// world, level-1 and level-K stages (batch 16; wall and CPU time of N steps, default 5) with the
// products' FLOPs per step counted from the layer shapes (TrainFlopsPerStep) and the GFLOP/s they imply. Weights are random (timing does not depend on them) unless --model is given.
// BLAS: run with LD_LIBRARY_PATH=/usr/lib/x86_64-linux-gnu/openblas-serial and, on CPUs newer than OpenBLAS
// 0.3.21 knows, OPENBLAS_CORETYPE=SkylakeX (docs/model-results.md).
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

// CPU time of the calling thread, ms (training runs on this thread with one intra-op thread).
double ThreadCpuMs() {
  timespec t;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return t.tv_sec * 1e3 + t.tv_nsec / 1e6;
}

// Floating-point operations of the matrix products of one training step, from the layer shapes: 2 m n k per
// product (multiply and add), attention's Q K^T and A V as products over every (query, key) pair, forward +
// backward = 3 x forward for everything that is differentiated; element-wise work (norms, softmax, GELU, adaLN,
// the optimizer) is not counted. Every participant slot and world token is computed, valid or padded.
double TrainFlopsPerStep(const TrainConfig& t, const std::string& stage, int k_train) {
  const ModelConfig& c = t.model;
  const double S = t.batch_size, P = c.NumParticipants(), T = kFutureSteps, d = c.d_model, f = c.ffn_mult;
  const double L = c.NumWorldTokens(), nb = c.dit_blocks, lanes = c.max_lane_chunks, np = c.lane_points;
  const double hist = kHistoryFrames * kHistoryDim + 5 + 2;
  // World encoder forward (MACs).
  const double world = S * lanes * np * (kLanePointDim * d + d * d) + S * lanes * 2 * d * d +
                       S * P * (hist * d + d * d) + S * 3 * d +
                       c.world_blocks * S * (4 * L * d * d + 2 * L * L * d + 2 * L * d * f * d);
  const double forecast = S * P * (d * 2 * d + 2 * d * kFutureSteps * kActionDim);
  if (stage == "world") return 2 * 3 * (world + forecast);
  const double R = S * P * T;
  // One velocity evaluation of both DiTs (MACs), without and with the cross-agent attention.
  auto velocity = [&](bool agent) {
    double m = R * kActionDim * d + S * P * (64 * d + d * d) + S * P * 2 * d * d + R * d * kActionDim;
    m += nb * (S * P * 12 * d * d + R * (3 * d * d + d * d) + 2 * R * T * d +  // adaLN, self-attention
               R * 2 * d * d + 2 * R * L * d +                                 // world attention
               2 * R * d * f * d);                                             // feed-forward
    if (agent) m += nb * (R * 2 * d * d + 2 * R * P * d);
    return m;
  };
  const double once = nb * 2 * S * L * d * 2 * d + S * P * (kStateDim * d + d * d);  // world K/V, state MLP
  const double level = S * P * P * (43 * d + d * d) + nb * S * P * P * d * 2 * d;       // strategy tokens, K/V
  const double h = t.hypothesis_steps;
  double fwd_only = world + h * velocity(false);                // world tokens (no gradient), level-0 hypotheses
  double trained = once + (t.lambda_level0 > 0 ? velocity(false) : 0.0);
  for (int k = 1; k <= k_train; ++k) {
    trained += level + velocity(true);
    if (k < k_train) fwd_only += h * velocity(true);
  }
  return 2 * (fwd_only + 3 * trained);
}

// Nearest-rank quantile (q = 0.5: median, 0.95: p95).
double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const size_t i = static_cast<size_t>(std::ceil(q * static_cast<double>(v.size()))) - 1;
  return v[std::min(i, v.size() - 1)];
}

struct Samples {
  std::vector<double> wall, cpu;
  void Print(const char* what) const {
    std::printf("  %-22s wall median %7.2f p95 %7.2f ms | CPU median %7.2f p95 %7.2f ms\n", what,
                Quantile(wall, 0.5), Quantile(wall, 0.95), Quantile(cpu, 0.5), Quantile(cpu, 0.95));
  }
};

}  // namespace

int main(int argc, char** argv) {
  int threads = 1, d = 64, blocks = 2, levels = 4, modes = 8, steps = 4, mid_steps = 0, calls = 30, do_train = 1;
  int train_steps = 5;
  double truncate = 0.0;
  std::string model_path, path = "fast";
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
    else if (k == "--train") do_train = v;
    else if (k == "--train-steps") train_steps = std::max(1, v);
    else if (k == "--truncate") truncate = std::atof(argv[i + 1]);
    else if (k == "--path") path = argv[i + 1];
    else if (k == "--model") model_path = argv[i + 1];
    else {
      std::fprintf(stderr, "unknown option %s\n", k.c_str());
      return 2;
    }
  }
  if (path != "fast" && path != "reference" && path != "both") {
    std::fprintf(stderr, "--path: fast, reference or both\n");
    return 2;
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
  int participants = 0, world_valid = 0;
  for (int i = 0; i < f.valid.size(); ++i) participants += f.valid(i) > 0.5f;
  for (int i = 0; i < f.lane_valid.size(); ++i) world_valid += f.lane_valid(i) > 0.5f;
  world_valid += participants + 1;
  PlanOptions o;
  o.levels = levels;
  o.modes = modes;
  o.flow_steps = steps;
  o.intermediate_flow_steps = mid_steps;
  o.truncate_at = truncate;
  std::printf("bench_model: d=%d blocks=%d K=%d M=%d S=%d S_mid=%d truncate_at=%.2f participants=%d "
              "world_tokens=%d (valid %d) threads=%d params=%lld\n",
              c.d_model, c.dit_blocks, levels, modes, steps,
              mid_steps > 0 ? mid_steps : (c.intermediate_flow_steps > 0 ? c.intermediate_flow_steps : steps),
              truncate, participants, c.NumWorldTokens(), world_valid, threads,
              static_cast<long long>(model.ParameterCount()));
  std::vector<bool> paths;  // reference_path values, interleaved call by call when both
  if (path != "reference") paths.push_back(false);
  if (path != "fast") paths.push_back(true);
  for (bool ref : paths) {
    o.reference_path = ref;
    for (int w = 0; w < 3; ++w) (void)model.Plan(f, o);  // warm-up
  }
  struct PathSamples {
    Samples total, extraction, world;
    std::vector<Samples> level;
  };
  std::vector<PathSamples> ps(paths.size());
  for (auto& p : ps) p.level.resize(levels + 1);
  for (int i = 0; i < calls; ++i)
    for (size_t j = 0; j < paths.size(); ++j) {
      o.seed = static_cast<std::uint64_t>(i);
      o.reference_path = paths[j];
      PathSamples& p = ps[j];
      const double c0 = CpuMs();
      const auto a = std::chrono::steady_clock::now();
      const SceneFeatures fi = ExtractFeatures(scene, c);
      const double c1 = CpuMs();
      const auto b = std::chrono::steady_clock::now();
      const PlanResult r = model.Plan(fi, o);
      const auto e = std::chrono::steady_clock::now();
      p.total.cpu.push_back(CpuMs() - c0);
      p.total.wall.push_back(std::chrono::duration<double, std::milli>(e - a).count());
      p.extraction.cpu.push_back(c1 - c0);
      p.extraction.wall.push_back(std::chrono::duration<double, std::milli>(b - a).count());
      p.world.wall.push_back(r.world_ms);
      p.world.cpu.push_back(r.world_cpu_ms);
      for (int k = 0; k <= levels; ++k) {
        p.level[k].wall.push_back(r.level_ms[k]);
        p.level[k].cpu.push_back(r.level_cpu_ms[k]);
      }
    }
  if (paths.size() == 2) {  // the two paths on the same call: largest pose difference over levels, modes, steps
    o.seed = 7;
    o.reference_path = false;
    const PlanResult a = model.Plan(f, o);
    o.reference_path = true;
    const PlanResult b = model.Plan(f, o);
    double worst = 0;
    for (size_t k = 0; k < a.levels.size(); ++k)
      for (size_t m = 0; m < a.levels[k].poses.size(); ++m)
        for (size_t i = 0; i < a.levels[k].poses[m].size(); ++i)
          for (size_t t = 0; t < a.levels[k].poses[m][i].size(); ++t) {
            const Pose2 &p = a.levels[k].poses[m][i][t], &q = b.levels[k].poses[m][i][t];
            worst = std::max({worst, std::abs(p.x - q.x), std::abs(p.y - q.y), std::abs(p.heading - q.heading)});
          }
    std::printf("fast vs reference path: largest pose difference %.3g (m / rad)\n", worst);
  }
  for (size_t j = 0; j < paths.size(); ++j) {
    std::printf("%s path, planning call (%d calls, features + Plan):\n", paths[j] ? "reference" : "fast", calls);
    ps[j].total.Print("whole call");
    ps[j].extraction.Print("feature extraction");
    ps[j].world.Print("world encoding+prep");
    for (int k = 0; k <= levels; ++k) ps[j].level[k].Print(("level " + std::to_string(k)).c_str());
  }
  if (!do_train) return 0;

  // Training throughput on copies of the scene (the content does not change the cost).
  TrainConfig t;
  t.model = c;
  t.batch_size = 16;
  t.threads = threads;
  t.k_train = std::max(1, std::min(levels, 3));
  std::vector<SceneFeatures> train;
  for (int i = 0; i < 32; ++i) train.push_back(ExtractFeatures(BusyScene(i), c));
  Trainer trainer(t, train);
  std::printf("training FLOP model: products only (2 m n k per matrix product, attention's Q K^T and A V included, "
              "every participant slot and world token computed), forward + backward = 3 x forward; element-wise "
              "work not counted\n");
  for (const auto& [stage, k] : std::vector<std::pair<std::string, int>>{{"world", 1}, {"level1", 1},
                                                                           {"levelk", t.k_train}}) {
    (void)trainer.Step(stage, k);
    const int n = train_steps;
    const double c0 = ThreadCpuMs();
    const auto a = std::chrono::steady_clock::now();
    for (int i = 0; i < n; ++i) (void)trainer.Step(stage, k);
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - a).count();
    const double cpu = (ThreadCpuMs() - c0) / 1e3;
    const double flops = TrainFlopsPerStep(t, stage, k);
    std::printf("training %-6s (K_train=%d, batch %d): %.1f samples/s (%.0f ms/step) wall, %.1f samples/s "
                "(%.0f ms/step) CPU; %.3f GFLOP/step, %.1f GFLOP/s (CPU)\n",
                stage.c_str(), k, t.batch_size, n * t.batch_size / s, 1000.0 * s / n, n * t.batch_size / cpu,
                1000.0 * cpu / n, flops / 1e9, flops * n / cpu / 1e9);
  }
  return 0;
}
