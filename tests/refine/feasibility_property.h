// The property test of the refiner's verdict (issue 28): perturbed ego trajectories over real (data/ngsim-sample)
// and synthetic (data/synthetic) scenes are refined as `rewam refine` does (RefineTrajectory against the scene's
// agents and map, then GuardWithMetric), and every claim of feasible (the input's `before` and the result's) is
// judged by the independent checker (feasibility_checker.h). Shared by tests/refine/feasibility_property_test.cc
// (a small run in ctest) and benchmarks/bench_feasible.cc (the long run, with counts).
#pragma once

#include <array>
#include <cmath>
#include <deque>
#include <map>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "feasibility_checker.h"
#include "rewam/core/commonroad.h"
#include "rewam/core/eval/pdms.h"
#include "rewam/core/scene_io.h"
#include "rewam/refine/refiner.h"

namespace rewam::refine::testing {

struct PropertyScene {
  Scene scene;
  std::string origin;  // "real" or "synthetic"
  SceneContext context;
  std::unique_ptr<eval::SceneEvaluator> evaluator;  // refers to `scene` (PropertyScene is not moved once built)
  std::vector<Polygon> area;
  std::vector<Obstacle> obstacles;
  InitialState initial;
  std::vector<Pose2> expert;  // the logged future at 0.5 .. 4 s (constant velocity where it is missing)
};

// A scene copy with one more vehicle standing across the ego's front at t = 0 (its box overlaps the ego's).
inline Scene WithOverlapAtZero(Scene scene) {
  Agent a;
  a.id = "overlap-at-zero";
  a.type = AgentType::kVehicle;
  a.length = 4.5;
  a.width = 1.8;
  ObjectState s;
  s.t = 0.0;
  s.pose = scene.ego.vehicle.CenterFromRearAxle(scene.ego.Current().pose);
  s.pose.heading += 1.2;
  a.history.push_back(s);
  scene.agents.push_back(a);
  scene.id += "+overlap";
  return scene;
}

inline void AddPropertyScene(std::deque<PropertyScene>* out, Scene scene, const std::string& origin) {
  PropertyScene& p = out->emplace_back();
  p.scene = std::move(scene);
  p.origin = origin;
  p.context = SceneContext::FromScene(p.scene);
  p.evaluator = std::make_unique<eval::SceneEvaluator>(p.scene);
  p.area = eval::DrivableMap::FromScene(p.scene, 250.0).drivable;
  p.obstacles = SceneObstacles(p.scene);
  p.initial = EgoInitialState(p.scene);
  const Trajectory future = p.scene.ego.HasFuture() ? p.scene.ego.FutureTrajectory() : Trajectory();
  const Pose2& o = p.initial.pose;
  for (int i = 1; i <= kNavsimPoses; ++i) {
    const double t = 0.5 * i;
    if (!future.Empty() && future.EndTime() >= t - 1e-9) {
      p.expert.push_back(future.PoseAt(t));
    } else {
      p.expert.push_back({o.x + p.initial.speed * t * std::cos(o.heading),
                          o.y + p.initial.speed * t * std::sin(o.heading), o.heading});
    }
  }
}

// Every scene of the bundled real sample (the three recordings that cut into scenes) and the synthetic sample,
// plus, for every `overlap_every`-th scene, a copy with a vehicle overlapping the ego at t = 0.
inline std::deque<PropertyScene> LoadPropertyScenes(const std::string& source_dir, int overlap_every = 6) {
  std::deque<PropertyScene> out;
  std::vector<std::pair<Scene, std::string>> scenes;
  for (const char* file : {"USA_US101-16_1_T-1.xml", "USA_Lanker-2_19_T-1.xml", "USA_Peach-4_2_T-1.xml"}) {
    for (Scene& s : CutScenes(ReadCommonRoad(source_dir + "/data/ngsim-sample/" + file))) {
      scenes.emplace_back(std::move(s), "real");
    }
  }
  for (Scene& s : ReadScenes(source_dir + "/data/synthetic/sample.jsonl")) scenes.emplace_back(std::move(s), "synthetic");
  for (size_t i = 0; i < scenes.size(); ++i) {
    if (overlap_every > 0 && i % static_cast<size_t>(overlap_every) == 0) {
      AddPropertyScene(&out, WithOverlapAtZero(scenes[i].first), scenes[i].second);
    }
    AddPropertyScene(&out, std::move(scenes[i].first), scenes[i].second);
  }
  return out;
}

// The i-th perturbation of a scene's expert plan (deterministic in `rng`): 8 poses at 0.5 .. 4 s.
inline std::vector<Pose2> Perturb(const PropertyScene& s, int kind, std::mt19937_64& rng) {  // kind in 0..7
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> gauss(0.0, 1.0);
  const Pose2& o = s.initial.pose;
  const Vec2 along(std::cos(o.heading), std::sin(o.heading)), normal(-along.y(), along.x());
  std::vector<Pose2> p = s.expert;
  switch (kind) {
    case 0:  // the expert as logged
      break;
    case 1: {  // faster or slower along its own path (scaled about the start)
      const double f = 1.6 * u(rng);
      for (Pose2& q : p) q = {o.x + f * (q.x - o.x), o.y + f * (q.y - o.y), q.heading};
      break;
    }
    case 2: {  // a lateral ramp of up to 4 m reached after T
      const double lat = 8.0 * u(rng) - 4.0, T = 0.5 + 3.5 * u(rng);
      for (int i = 0; i < kNavsimPoses; ++i) {
        const double f = std::min(1.0, 0.5 * (i + 1) / T);
        p[static_cast<size_t>(i)].x += f * lat * normal.x();
        p[static_cast<size_t>(i)].y += f * lat * normal.y();
      }
      break;
    }
    case 3:  // standing still where it is
      for (Pose2& q : p) q = o;
      break;
    case 4: {  // a sideways jump from the first pose on
      const double lat = 8.0 * u(rng) - 4.0;
      for (Pose2& q : p) q = {q.x + lat * normal.x(), q.y + lat * normal.y(), q.heading};
      break;
    }
    case 5: {  // noise on every pose
      const double sigma = u(rng), sh = 0.2 * u(rng);
      for (Pose2& q : p) q = {q.x + sigma * gauss(rng), q.y + sigma * gauss(rng), q.heading + sh * gauss(rng)};
      break;
    }
    case 6: {  // a constant-speed arc at a random speed and curvature
      const double v = s.initial.speed * (0.4 + 1.2 * u(rng)), kappa = 0.1 * (2.0 * u(rng) - 1.0);
      for (int i = 0; i < kNavsimPoses; ++i) {
        const double d = v * 0.5 * (i + 1), h = kappa * d;
        const double fx = std::abs(kappa) > 1e-9 ? std::sin(h) / kappa : d;
        const double fy = std::abs(kappa) > 1e-9 ? (1.0 - std::cos(h)) / kappa : 0.0;
        p[static_cast<size_t>(i)] = {o.x + fx * along.x() + fy * normal.x(), o.y + fx * along.y() + fy * normal.y(),
                                     o.heading + h};
      }
      break;
    }
    default: {  // rotated about the start
      const double a = u(rng) - 0.5, c = std::cos(a), sn = std::sin(a);
      for (Pose2& q : p) {
        const double dx = q.x - o.x, dy = q.y - o.y;
        q = {o.x + c * dx - sn * dy, o.y + sn * dx + c * dy, q.heading + a};
      }
      break;
    }
  }
  return p;
}

struct PropertyTally {
  int trajectories = 0;
  int claims = 0, rejected_claims = 0;                // the returned result's feasible
  int before_claims = 0, rejected_before_claims = 0;  // the input's before.Feasible()
  std::map<std::string, int> rejected_by_source;      // source -> rejected claims
  std::map<std::string, int> claims_by_source;
  std::vector<std::string> examples;  // the first rejected claims: scene, kind, source, why
  void Add(const PropertyTally& o) {
    trajectories += o.trajectories;
    claims += o.claims;
    rejected_claims += o.rejected_claims;
    before_claims += o.before_claims;
    rejected_before_claims += o.rejected_before_claims;
    for (const auto& [k, n] : o.rejected_by_source) rejected_by_source[k] += n;
    for (const auto& [k, n] : o.claims_by_source) claims_by_source[k] += n;
    for (const auto& e : o.examples) {
      if (examples.size() < 20) examples.push_back(e);
    }
  }
};

// Refines trajectory `index` (scene index % scenes, perturbation kind (index + index / scenes) % 8) as `rewam refine`
// does and judges its claims.
inline PropertyTally RunOne(const std::deque<PropertyScene>& scenes, int index, const RefineOptions& options,
                            std::uint64_t seed) {
  PropertyTally tally;
  const int n = static_cast<int>(scenes.size());
  const PropertyScene& s = scenes[static_cast<size_t>(index % n)];
  const int kind = (index + index / n) % 8;  // every kind on every scene within 8 rounds
  std::mt19937_64 rng(seed * 1000003ULL + static_cast<std::uint64_t>(index));
  const std::vector<Pose2> poses = Perturb(s, kind, rng);
  RefineInput input;
  input.trajectory = Trajectory::FromPoses(poses, kNavsimInterval, kNavsimInterval);
  input.initial = s.initial;
  input.vehicle = s.scene.ego.vehicle;
  input.obstacles = s.obstacles;
  RefineResult r = RefineTrajectory(input, &s.context, options);
  (void)GuardWithMetric(*s.evaluator, poses, &r);
  ++tally.trajectories;
  const std::string where = "#" + std::to_string(index) + " " + s.scene.id + " kind " + std::to_string(kind) + " (" + std::string(ToString(options.backend)) + ")";
  if (r.before.Feasible()) {
    ++tally.before_claims;
    RefineResult as_input;
    as_input.resampled = poses;
    const CheckerVerdict v = CheckIndependently(*s.evaluator, s.area, input, as_input, r.drivable_checked, options.limits);
    if (!v.Accepts()) {
      ++tally.rejected_before_claims;
      if (tally.examples.size() < 20) tally.examples.push_back(where + ": before claims feasible; " + v.why);
    }
  }
  if (r.feasible) {
    ++tally.claims;
    ++tally.claims_by_source[ToString(r.source)];
    const CheckerVerdict v = CheckIndependently(*s.evaluator, s.area, input, r, r.drivable_checked, options.limits);
    if (!v.Accepts()) {
      ++tally.rejected_claims;
      ++tally.rejected_by_source[ToString(r.source)];
      if (tally.examples.size() < 20) {
        tally.examples.push_back(where + ": " + ToString(r.source) + " claims feasible; " + v.why);
      }
    }
  }
  return tally;
}

}  // namespace rewam::refine::testing
