// Micro benchmarks of the per-scene hot paths (issue 9), on the bundled synthetic sample scenes
// (data/synthetic/sample.jsonl):
//   - the refiner's drivable field: building it for a scene, and one signed-distance query with gradient;
//   - PDMS: building a scene's scoring context (drivable map, observation, centreline, PDM-Closed and its 15
//     proposals) and scoring one plan with it;
//   - the refiner: one ego trajectory (the logged future in NAVSIM form, perturbed as in bench_refine: position
//     noise, heading jitter) per backend, against the scene's agents and drivable field; the grid is fixed at
//     40 steps of 0.1 s by refiner.md (the horizon sweep is bench_horizon, on the bicycle example);
//   - the model (the shipped models/rewam-small.pt): one Action-DiT velocity evaluation (ego + 10 agents, with
//     cross-agent attention) and one planning call (K = 4, M = 8, 4 flow steps at the last level, 1 or 4 before).
// Run: build/benchmarks/bench_hotpaths [--benchmark_filter=...]; a program that reports, never a test.
// Set LD_LIBRARY_PATH=/usr/lib/x86_64-linux-gnu/openblas-serial for the model cases (docs/model-results.md).
#include <benchmark/benchmark.h>

#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "rewam/core/eval/pdms.h"
#include "rewam/core/model.h"
#include "rewam/core/scene_io.h"
#include "rewam/refine/refiner.h"

namespace {
// The benchmark's one Refiner (it refines on one thread): the solvers are set up once and reused, as a
// long-lived caller's are (refiner.h, Refiner).
rewam::refine::Refiner& BenchRefiner() {
  static rewam::refine::Refiner refiner;
  return refiner;
}

const std::vector<rewam::Scene>& Scenes() {
  static const std::vector<rewam::Scene> scenes =
      rewam::ReadScenes(std::string(REWAM_SOURCE_DIR) + "/data/synthetic/sample.jsonl");
  return scenes;
}

const rewam::Scene& SceneAt(std::int64_t i) { return Scenes()[static_cast<size_t>(i) % Scenes().size()]; }

// The logged human future in NAVSIM form (8 poses at 0.5 s).
std::vector<rewam::Pose2> HumanPoses(const rewam::Scene& scene) {
  return rewam::ToNavsimPoses(scene.ego.FutureTrajectory());
}

void BM_DrivableFieldBuild(benchmark::State& state) {
  std::int64_t i = 0;
  for (auto _ : state) {
    auto c = rewam::refine::SceneContext::FromScene(SceneAt(i++));
    benchmark::DoNotOptimize(c.field.cell());
  }
  state.SetLabel("SceneContext::FromScene (radius sized to the horizon, 0.25 m cells)");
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

void BM_RefineEgo(benchmark::State& state, const char* backend) {
  const rewam::Scene& scene = SceneAt(1);
  const auto context = rewam::refine::SceneContext::FromScene(scene);
  std::vector<rewam::Pose2> poses = HumanPoses(scene);
  for (size_t k = 0; k < poses.size(); ++k) {  // fixed, reproducible perturbation
    poses[k].x += 0.3 * std::sin(1.7 * static_cast<double>(k));
    poses[k].y += 0.3 * std::cos(2.3 * static_cast<double>(k));
    poses[k].heading += 0.05 * std::sin(3.1 * static_cast<double>(k));
  }
  rewam::refine::RefineInput in;
  in.trajectory = rewam::Trajectory::FromPoses(poses, 0.5, 0.5);
  in.initial = rewam::refine::EgoInitialState(scene);
  in.vehicle = scene.ego.vehicle;
  in.obstacles = rewam::refine::SceneObstacles(scene);
  rewam::refine::RefineOptions o;
  o.backend = rewam::refine::ParseBackend(backend);
  bool feasible = true;
  for (auto _ : state) {
    const auto r = BenchRefiner().Refine(in, &context, o);
    feasible = feasible && r.feasible;
    benchmark::DoNotOptimize(r.states.data());  // not r.cost: Google Benchmark 1.7 garbles a double in place
  }
  state.SetLabel(feasible ? "feasible" : "NOT feasible");
}
BENCHMARK_CAPTURE(BM_RefineEgo, ceres, "ceres")->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_RefineEgo, smooth, "smooth")->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_RefineEgo, ipopt, "ipopt")->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_RefineEgo, nlopt_slsqp, "nlopt-slsqp")->Unit(benchmark::kMillisecond);

// The shipped model (models/rewam-small.pt: d = 32, 2 blocks, K = 4, M = 8).
const rewam::model::Model& ShippedModel() {
  static const rewam::model::Model model =
      rewam::model::Model::Load(std::string(REWAM_SOURCE_DIR) + "/models/rewam-small.pt");
  return model;
}

void BM_ModelVelocity(benchmark::State& state) {
  rewam::model::SetThreads(1);  // one torch thread, as everywhere in rewam (two spin-wait on this machine)
  const auto& model = ShippedModel();
  const auto f = rewam::model::ExtractFeatures(SceneAt(0), model.Config());
  rewam::model::VelocityQuery q;
  const int p = model.Config().NumParticipants();
  q.x = Eigen::MatrixXf::Random(p, rewam::model::kFutureSteps * 3);
  q.strategy = Eigen::MatrixXf::Random(p, rewam::model::kFutureSteps * 3);
  q.interaction = true;
  for (auto _ : state) benchmark::DoNotOptimize(model.Velocity(f, q).sum());
  state.SetLabel("shipped model, reference path, 1 scene, world encoding included");
}
BENCHMARK(BM_ModelVelocity)->Unit(benchmark::kMillisecond);

void BM_ModelPlanningCall(benchmark::State& state) {
  rewam::model::SetThreads(1);
  const auto& model = ShippedModel();
  const auto f = rewam::model::ExtractFeatures(SceneAt(0), model.Config());
  rewam::model::PlanOptions o;
  o.intermediate_flow_steps = static_cast<int>(state.range(0));
  for (auto _ : state) benchmark::DoNotOptimize(model.Plan(f, o).levels.size());
  state.SetLabel("shipped model, K=4, M=8, 4 steps at the last level");
}
BENCHMARK(BM_ModelPlanningCall)->ArgName("mid_steps")->Arg(1)->Arg(4)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
