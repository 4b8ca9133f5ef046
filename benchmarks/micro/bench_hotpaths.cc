// Micro benchmarks of the per-scene hot paths (issue 9), on the bundled synthetic sample scenes
// (data/synthetic/sample.jsonl):
//   - the refiner's drivable field: building it for a scene, and one signed-distance query with gradient;
//   - PDMS: building a scene's scoring context (drivable map, observation, centreline, PDM-Closed and its 15
//     proposals) and scoring one plan with it;
//   - the model: one Action-DiT velocity evaluation (ego + 10 agents, with cross-agent attention) and one planning
//     call (K = 4, M = 8, 4 flow steps) of an untrained d = 32 model (latency does not depend on the weights).
// Run: build/benchmarks/bench_hotpaths [--benchmark_filter=...]; a program that reports, never a test.
// Set LD_LIBRARY_PATH=/usr/lib/x86_64-linux-gnu/openblas-serial for the model cases (docs/model-results.md).
#include <benchmark/benchmark.h>

#include <cstdio>
#include <string>
#include <vector>

#include "rewam/core/eval/pdms.h"
#include "rewam/core/model.h"
#include "rewam/core/scene_io.h"
#include "rewam/refine/refiner.h"

namespace {

const std::vector<rewam::Scene>& Scenes() {
  static const std::vector<rewam::Scene> scenes =
      rewam::ReadScenes(std::string(REWAM_SOURCE_DIR) + "/data/synthetic/sample.jsonl");
  return scenes;
}

const rewam::Scene& SceneAt(std::int64_t i) { return Scenes()[static_cast<size_t>(i) % Scenes().size()]; }

std::vector<rewam::Pose2> HumanPoses(const rewam::Scene& scene) {
  std::vector<rewam::Pose2> poses;
  for (const auto& s : scene.ego.future) poses.push_back(s.pose);
  poses.resize(8, poses.empty() ? rewam::Pose2() : poses.back());
  return poses;
}

void BM_DrivableFieldBuild(benchmark::State& state) {
  std::int64_t i = 0;
  for (auto _ : state) {
    auto c = rewam::refine::SceneContext::FromScene(SceneAt(i++));
    benchmark::DoNotOptimize(c.field.cell());
  }
  state.SetLabel("SceneContext::FromScene (70 m, 0.25 m cells)");
}
BENCHMARK(BM_DrivableFieldBuild)->Unit(benchmark::kMillisecond);

void BM_DrivableFieldDepth(benchmark::State& state) {
  const auto c = rewam::refine::SceneContext::FromScene(SceneAt(0));
  double x = 0.0;
  rewam::Vec2 g;
  for (auto _ : state) {
    x = x > 40.0 ? -10.0 : x + 0.37;
    benchmark::DoNotOptimize(c.field.Depth({x, 0.3 * x}, &g));
  }
}
BENCHMARK(BM_DrivableFieldDepth);

void BM_PdmsContext(benchmark::State& state) {
  std::int64_t i = 0;
  for (auto _ : state) {
    rewam::eval::SceneEvaluator e(SceneAt(i++));
    benchmark::DoNotOptimize(e.PdmClosedStates().size());
  }
  state.SetLabel("map, observation, centreline, PDM-Closed");
}
BENCHMARK(BM_PdmsContext)->Unit(benchmark::kMillisecond);

void BM_PdmsScoreOnePlan(benchmark::State& state) {
  const rewam::Scene& scene = SceneAt(0);
  const rewam::eval::SceneEvaluator e(scene);
  const auto poses = HumanPoses(scene);
  for (auto _ : state) benchmark::DoNotOptimize(e.Evaluate(poses).pdms);
  state.SetLabel("LQR + bicycle + every sub-score");
}
BENCHMARK(BM_PdmsScoreOnePlan)->Unit(benchmark::kMicrosecond);

rewam::model::ModelConfig SmallConfig() {
  rewam::model::ModelConfig c;
  c.d_model = 32;
  c.dit_blocks = 2;
  c.levels = 4;
  c.modes = 8;
  c.flow_steps = 4;
  c.intermediate_flow_steps = 4;
  return c;
}

void BM_ModelVelocity(benchmark::State& state) {
  rewam::model::Model model(SmallConfig(), 1);
  model.RandomizeParameters(1);
  const auto f = rewam::model::ExtractFeatures(SceneAt(0), model.Config());
  rewam::model::VelocityQuery q;
  const int p = model.Config().NumParticipants();
  q.x = Eigen::MatrixXf::Random(p, rewam::model::kFutureSteps * 3);
  q.strategy = Eigen::MatrixXf::Random(p, rewam::model::kFutureSteps * 3);
  q.interaction = true;
  for (auto _ : state) benchmark::DoNotOptimize(model.Velocity(f, q).sum());
  state.SetLabel("d=32, 2 blocks, 1 scene, world encoding included");
}
BENCHMARK(BM_ModelVelocity)->Unit(benchmark::kMillisecond);

void BM_ModelPlanningCall(benchmark::State& state) {
  rewam::model::Model model(SmallConfig(), 1);
  model.RandomizeParameters(1);
  const auto f = rewam::model::ExtractFeatures(SceneAt(0), model.Config());
  for (auto _ : state) benchmark::DoNotOptimize(model.Plan(f).levels.size());
  state.SetLabel("d=32, K=4, M=8, 4 Euler steps per level");
}
BENCHMARK(BM_ModelPlanningCall)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
