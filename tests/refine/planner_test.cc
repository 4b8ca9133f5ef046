// The plan-and-refine Planner (rewam/planner/planner.h) on a tiny model with live random weights and generated scenes.
#include "rewam/planner/planner.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <future>
#include <limits>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "rewam/core/error.h"
#include "rewam/core/synthetic.h"

namespace rewam::refine {
namespace {

model::ModelConfig TinyConfig() {
  model::ModelConfig c;
  c.d_model = 16;
  c.heads = 2;
  c.dit_blocks = 1;
  c.world_blocks = 1;
  c.ffn_mult = 2;
  c.max_agents = 1;  // most agents are left to constant velocity: their logged futures must not be used either
  c.max_lane_chunks = 6;
  c.lane_points = 4;
  c.levels = 2;
  c.modes = 3;
  c.flow_steps = 2;
  return c;
}

std::vector<Scene> Scenes(int n, std::uint64_t seed = 17) {
  GeneratorOptions o;
  o.seed = seed;
  SceneGenerator g(o);
  std::vector<Scene> out;
  for (int i = 0; i < n; ++i) out.push_back(g.Generate(i));
  return out;
}

// A model whose every path is live, with action statistics fitted to generated scenes (so samples look like
// trajectories rather than noise around zero).
model::Model TinyModel() {
  model::Model m(TinyConfig(), 3);
  m.RandomizeParameters(5, 0.05f);
  std::vector<model::SceneFeatures> f;
  for (const Scene& s : Scenes(8, 99)) f.push_back(model::ExtractFeatures(s, TinyConfig()));
  m.FitNormalisation(f);
  return m;
}

PlannerOptions Options(const std::string& solver) {
  PlannerOptions o;
  o.solver = solver;
  o.refine.time_budget_s = 0.5;
  return o;
}

void ExpectPoses(const std::vector<Pose2>& a, const std::vector<Pose2>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t t = 0; t < a.size(); ++t) {
    EXPECT_EQ(a[t].x, b[t].x) << "step " << t;
    EXPECT_EQ(a[t].y, b[t].y) << "step " << t;
    EXPECT_EQ(a[t].heading, b[t].heading) << "step " << t;
  }
}

void ExpectSame(const PlannerResult& a, const PlannerResult& b) {
  ASSERT_EQ(a.candidates.size(), b.candidates.size());
  for (size_t m = 0; m < a.candidates.size(); ++m)
    for (size_t t = 0; t < a.candidates[m].size(); ++t) {
      EXPECT_EQ(a.candidates[m][t].x, b.candidates[m][t].x) << "mode " << m << " step " << t;
      EXPECT_EQ(a.candidates[m][t].y, b.candidates[m][t].y) << "mode " << m << " step " << t;
      EXPECT_EQ(a.candidates[m][t].heading, b.candidates[m][t].heading) << "mode " << m << " step " << t;
    }
  EXPECT_EQ(a.chosen, b.chosen);
  ASSERT_EQ(a.scores.size(), b.scores.size());
  for (size_t m = 0; m < a.scores.size(); ++m) {
    EXPECT_EQ(a.scores[m].score, b.scores[m].score);
    EXPECT_EQ(a.scores[m].expected_pdms, b.scores[m].expected_pdms);
  }
  EXPECT_EQ(a.reason, b.reason);
}

// Changes everything the scene knows about t > 0: the ego's logged future is bent sideways, and every agent's logged
// future is moved onto the ego's logged path (so a planner that looked at it would see collisions everywhere).
Scene WithOtherFutures(Scene s) {
  const std::vector<ObjectState> ego_future = s.ego.future;
  for (auto& f : s.ego.future) f.pose.y += 0.3 * f.t * f.t;
  for (Agent& a : s.agents) {
    a.future.clear();
    for (const auto& f : ego_future) {
      ObjectState g = f;
      g.pose = s.ego.vehicle.CenterFromRearAxle(f.pose);
      a.future.push_back(g);
    }
  }
  return s;
}

Scene WithoutFutures(Scene s) {
  s.ego.future.clear();
  for (Agent& a : s.agents) a.future.clear();
  return s;
}

TEST(Planner, OutputDoesNotDependOnTheLoggedFuture) {
  for (const std::string solver : {"none", "smooth"}) {
    const Planner planner(TinyModel(), Options(solver));
    for (const Scene& scene : Scenes(3)) {
      SCOPED_TRACE(solver + " " + scene.id);
      ASSERT_TRUE(scene.ego.HasFuture());
      const PlannerResult base = planner.Plan(scene);
      ExpectSame(base, planner.Plan(WithoutFutures(scene)));
      ExpectSame(base, planner.Plan(WithOtherFutures(scene)));
    }
  }
}

TEST(Planner, ResultHoldsEveryStageAndChoosesTheBestScore) {
  const Planner planner(TinyModel(), Options("smooth"));
  const Scene scene = Scenes(1).front();
  const PlannerResult r = planner.Plan(scene);
  EXPECT_EQ(r.levels, 2);
  EXPECT_EQ(r.modes, 3);
  ASSERT_EQ(r.raw.size(), 3u);  // levels 0..2
  for (const auto& level : r.raw) ASSERT_EQ(level.poses.size(), 3u);
  ASSERT_EQ(r.refined.size(), 3u);
  ASSERT_EQ(r.candidates.size(), 3u);
  ASSERT_EQ(r.worlds.size(), 3u);
  for (const auto& w : r.worlds) EXPECT_EQ(w.size(), r.agent_slots.size());
  for (size_t m = 0; m < 3; ++m) {
    EXPECT_EQ(r.refined[m].agents.size(), r.agent_slots.size());
    EXPECT_EQ(r.candidates[m].size(), 8u);
    if (r.kept_raw[m]) {  // only a usable raw sample (KeepRaw::kMetric) may stand in for its refinement
      EXPECT_EQ(r.scores[m].comfort, 1.0);
      EXPECT_EQ(r.scores[m].dac, 1.0);
      EXPECT_EQ(r.scores[m].worst_nc, 1.0);
      ExpectPoses(r.candidates[m], r.raw.back().poses[m][0]);
    } else {
      ExpectPoses(r.candidates[m], r.refined[m].ego.resampled);
    }
    ASSERT_EQ(r.scores[m].worlds.size(), 3u);
  }
  for (const auto& c : r.scores) {
    EXPECT_LE(c.score, r.scores[static_cast<size_t>(r.chosen)].score);
    double worst = 1.0;
    for (const auto& w : c.worlds) worst = std::min(worst, w.scores.nc);
    EXPECT_EQ(c.worst_nc, worst);
  }
  ExpectPoses(r.plan, r.candidates[static_cast<size_t>(r.chosen)]);
  EXPECT_NE(r.reason.find("mode " + std::to_string(r.chosen) + " of 3"), std::string::npos) << r.reason;
  EXPECT_EQ(r.timing.level_ms.size(), 3u);
  EXPECT_GT(r.timing.total.wall_ms, 0.0);
  EXPECT_GE(r.timing.total.wall_ms + 1e-6, r.timing.model.wall_ms + r.timing.refine.wall_ms);
}

// Each aggregation ranks by its own formula over the per-world sub-scores, and the choice is the top score.
TEST(Planner, AggregationsScoreByTheirFormulas) {
  const Scene scene = Scenes(2).back();
  for (const char* name : {"worst_nc", "worst", "expected"}) {
    PlannerOptions o = Options("none");
    o.selection.aggregation = ParseAggregation(name);
    EXPECT_EQ(std::string(ToString(o.selection.aggregation)), name);
    const PlannerResult r = Planner(TinyModel(), o).Plan(scene);
    for (const auto& c : r.scores) {
      double nc = 1, min_ttc = 1, ttc = 0, ep = 0, pdms = 0;
      for (const auto& w : c.worlds) {
        nc = std::min(nc, w.scores.nc);
        min_ttc = std::min(min_ttc, w.scores.ttc);
        ttc += w.scores.ttc, ep += w.scores.ep, pdms += w.scores.pdms;
      }
      const double n = static_cast<double>(c.worlds.size());
      EXPECT_EQ(c.worst_ttc, min_ttc) << name;
      EXPECT_NEAR(c.mean_ttc, ttc / n, 1e-12) << name;
      const double t = std::string(name) == "worst" ? min_ttc : ttc / n;
      const double expected =
          std::string(name) == "expected" ? pdms / n : nc * c.dac * (5.0 * t + 5.0 * ep / n + 2.0 * c.comfort) / 12.0;
      EXPECT_NEAR(c.score, expected, 1e-12) << name;
      EXPECT_LE(c.score, r.scores[static_cast<size_t>(r.chosen)].score) << name;
    }
  }
  EXPECT_THROW((void)ParseAggregation("best"), Error);
}

// What f throws as rewam::Error ("no error" when it does not throw).
std::string ErrorMessage(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return std::string(e.what());
  }
  return std::string("no error");
}

// A selector with one weight on one feature and zero elsewhere.
std::shared_ptr<const LinearSelector> OneFeature(const std::string& name, double weight) {
  LinearSelector sel;
  sel.features = SelectionFeatureNames();
  const size_t n = sel.features.size();
  sel.mean.assign(n, 0.0);
  sel.scale.assign(n, 1.0);
  sel.weights.assign(n, 0.0);
  const auto it = std::find(sel.features.begin(), sel.features.end(), name);
  EXPECT_NE(it, sel.features.end()) << name;
  sel.weights[static_cast<size_t>(it - sel.features.begin())] = weight;
  sel.Validate();
  return std::make_shared<const LinearSelector>(sel);
}

double Feature(const CandidateScore& c, const std::string& name) {
  const auto& names = SelectionFeatureNames();
  return c.features.at(static_cast<size_t>(std::find(names.begin(), names.end(), name) - names.begin()));
}

// The features are what their names say (planner.h), the constant-velocity world is scored for every candidate, and
// the learned rule ranks by the selector: on the worst rule's score alone it chooses what the worst rule chooses; on
// minus consensus_m, the candidate nearest the others.
TEST(Planner, LearnedSelectionRanksByTheSelectorsFeatures) {
  for (const Scene& scene : Scenes(3)) {
    PlannerOptions o = Options("smooth");
    const PlannerResult worst = Planner(TinyModel(), o).Plan(scene);
    const size_t M = worst.scores.size();
    ASSERT_GT(M, 1u);
    double best_worst = 0.0, max_progress = 0.0;
    for (const CandidateScore& c : worst.scores) best_worst = std::max(best_worst, c.score);
    for (const CandidateScore& c : worst.scores) max_progress = std::max(max_progress, c.progress_m);
    const Scene cv = PredictedWorld(PresentScene(scene), {});
    for (size_t i = 0; i < M; ++i) {
      const CandidateScore& c = worst.scores[i];
      ASSERT_EQ(c.features.size(), SelectionFeatureNames().size());
      EXPECT_EQ(c.worlds.size(), M);  // the constant-velocity world is not a world of the selection here
      EXPECT_EQ(Feature(c, "worst_score"), c.score);
      EXPECT_NEAR(Feature(c, "worst_gap"), c.score - best_worst, 1e-12);
      EXPECT_EQ(Feature(c, "worst_nc"), c.worst_nc);
      EXPECT_EQ(Feature(c, "own_pdms"), c.worlds[static_cast<size_t>(c.mode)].scores.pdms);
      EXPECT_NEAR(Feature(c, "progress_rel"), max_progress > 0 ? c.progress_m / max_progress : 0.0, 1e-12);
      EXPECT_EQ(Feature(c, "cv_nc"), c.constant_velocity.nc);
      EXPECT_EQ(Feature(c, "kept_raw"), worst.kept_raw[i] ? 1.0 : 0.0);
      double consensus = 0.0;
      for (size_t j = 0; j < M; ++j) {
        if (j == i) continue;
        double d = 0.0;
        for (size_t t = 0; t < 8; ++t)
          d += std::hypot(worst.candidates[i][t].x - worst.candidates[j][t].x,
                          worst.candidates[i][t].y - worst.candidates[j][t].y);
        consensus += d / 8.0;
      }
      EXPECT_NEAR(Feature(c, "consensus_m"), consensus / static_cast<double>(M - 1), 1e-9);
    }
    o.selection.aggregation = Aggregation::kLearned;
    o.selection.selector = OneFeature("worst_score", 1.0);
    const PlannerResult same = Planner(TinyModel(), o).Plan(scene);
    EXPECT_EQ(same.chosen, worst.chosen);
    o.selection.selector = OneFeature("consensus_m", -1.0);
    const PlannerResult central = Planner(TinyModel(), o).Plan(scene);
    for (const CandidateScore& c : central.scores) {
      EXPECT_EQ(c.score, -Feature(c, "consensus_m"));
      EXPECT_LE(Feature(central.scores[static_cast<size_t>(central.chosen)], "consensus_m"), Feature(c, "consensus_m"));
    }
  }
}

// The refiner's grid (issue 26) must cover the model's 4 s plans, which the selection scores.
TEST(Planner, RefinementGridMustCoverThePlans) {
  PlannerOptions o = Options("ceres");
  o.refine.steps = 20;
  EXPECT_NE(ErrorMessage([&] { o.Validate(); }).find("must cover the plans' 4 s"), std::string::npos);
  o.refine.steps = 80;
  o.refine.step = 0.05;
  EXPECT_EQ(ErrorMessage([&] { o.Validate(); }), "no error");
  o.refine.steps = 80;
  o.refine.step = 0.1;
  EXPECT_EQ(ErrorMessage([&] { o.Validate(); }), "no error");
}

TEST(Planner, SelectorFilesAreCheckedFieldByField) {
  PlannerOptions o = Options("none");
  o.selection.aggregation = Aggregation::kLearned;
  EXPECT_NE(ErrorMessage([&] { o.Validate(); }).find("needs a selector"), std::string::npos);
  EXPECT_EQ(std::string(ToString(ParseAggregation("learned"))), "learned");
  nlohmann::json j{
      {"schema", "rewam.selector"}, {"version", 1}, {"features", SelectionFeatureNames()}, {"fitted_on", "test"}};
  const size_t n = SelectionFeatureNames().size();
  j["mean"] = std::vector<double>(n, 0.0);
  j["scale"] = std::vector<double>(n, 1.0);
  j["weights"] = std::vector<double>(n, 0.5);
  EXPECT_EQ(ParseSelector(j.dump(), "s.json").description, "test");
  auto bad = j;
  bad["schema"] = "rewam.model";
  EXPECT_NE(ErrorMessage([&] { (void)ParseSelector(bad.dump(), "s.json"); }).find("s.json: not a selector"),
            std::string::npos);
  bad = j;
  bad["features"][3] = "speed";
  EXPECT_NE(ErrorMessage([&] { (void)ParseSelector(bad.dump(), "s.json"); }).find("unknown feature 'speed'"),
            std::string::npos);
  bad = j;
  bad["scale"][2] = 0.0;
  EXPECT_NE(ErrorMessage([&] { (void)ParseSelector(bad.dump(), "s.json"); }).find("scale[2] (worst_ttc)"),
            std::string::npos);
  bad = j;
  bad["weights"] = std::vector<double>(n - 1, 0.5);
  EXPECT_NE(ErrorMessage([&] { (void)ParseSelector(bad.dump(), "s.json"); }).find("weights: " + std::to_string(n - 1)),
            std::string::npos);
  EXPECT_NE(ErrorMessage([&] { (void)ParseSelector("{", "s.json"); }).find("s.json: not valid JSON"), std::string::npos);
  EXPECT_NE(ErrorMessage([&] { (void)LoadSelector("/nonexistent/selector.json"); }).find("/nonexistent/selector.json"),
            std::string::npos);

  // The companion file of a model, and how the names resolve against it.
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("rewam-selector-" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string model = (dir / "m.pt").string();
  EXPECT_EQ(CompanionSelectorPath(model), (dir / "m.selector.json").string());
  SelectionOptions sel;
  ResolveSelection("auto", "", model, &sel);  // no companion: worst
  EXPECT_EQ(sel.aggregation, Aggregation::kWorstCase);
  EXPECT_FALSE(sel.selector);
  EXPECT_NE(ErrorMessage([&] { ResolveSelection("learned", "", model, &sel); }).find("m.selector.json"), std::string::npos);
  EXPECT_NE(ErrorMessage([&] { ResolveSelection("worst", model, model, &sel); }).find("only by the learned"),
            std::string::npos);
  {
    std::ofstream f(CompanionSelectorPath(model));
    f << j.dump();
  }
  ResolveSelection("auto", "", model, &sel);
  EXPECT_EQ(sel.aggregation, Aggregation::kLearned);
  ASSERT_TRUE(sel.selector);
  EXPECT_EQ(sel.selector->description, "test");
  ResolveSelection("expected", "", model, &sel);
  EXPECT_EQ(sel.aggregation, Aggregation::kExpected);
  EXPECT_FALSE(sel.selector);
  std::filesystem::remove_all(dir);
}

TEST(Planner, KeepRawNeverReturnsWhatTheRefinerReturned) {
  PlannerOptions o = Options("smooth");
  o.selection.keep_raw = KeepRaw::kNever;
  const Planner planner(TinyModel(), o);
  for (const Scene& scene : Scenes(3)) {
    const PlannerResult r = planner.Plan(scene);
    for (size_t m = 0; m < r.candidates.size(); ++m) {
      EXPECT_FALSE(r.kept_raw[m]);
      ExpectPoses(r.candidates[m], r.refined[m].ego.resampled);
    }
  }
  EXPECT_EQ(ParseKeepRaw("metric"), KeepRaw::kMetric);
  EXPECT_THROW((void)ParseKeepRaw("always"), Error);
}

TEST(Planner, SolverNoneKeepsTheRawSamples) {
  const Planner planner(TinyModel(), Options("none"));
  const PlannerResult r = planner.Plan(Scenes(1).front());
  EXPECT_TRUE(r.refined.empty());
  for (size_t m = 0; m < r.candidates.size(); ++m) ExpectPoses(r.candidates[m], r.raw.back().poses[m][0]);
}

// The extra constant-velocity world: one more world per candidate, scored exactly as the scorer scores the candidate
// against every agent kept at its t = 0 velocity; it counts in the worst-case NC. The ego-only ablation refines
// against no sampled agent and scores every candidate in that same world only.
TEST(Planner, ConstantVelocityWorldIsScoredLikeThePdmScorerDoes) {
  PlannerOptions o = Options("none");
  o.selection.constant_velocity_world = true;
  const Planner planner(TinyModel(), o);
  for (const Scene& scene : Scenes(3)) {
    const PlannerResult r = planner.Plan(scene);
    const Scene present = PresentScene(scene);
    const Scene cv = PredictedWorld(present, {});
    const eval::SceneEvaluator present_eval(present);
    std::vector<std::vector<eval::EgoState>> proposals{present_eval.PdmClosedStates()};
    for (const auto& c : r.candidates) proposals.push_back(eval::SimulatePoses(present, c));
    const auto expected = eval::ScoreProposals(proposals, eval::LogReplayObservation(cv), present_eval.Map(),
                                               present_eval.GetCenterline().path, eval::PdmsOptions{}, {},
                                               present.ego.vehicle);
    for (size_t m = 0; m < r.scores.size(); ++m) {
      const CandidateScore& c = r.scores[m];
      ASSERT_EQ(c.worlds.size(), r.candidates.size() + 1) << "mode " << m;
      EXPECT_EQ(c.worlds.back().world, static_cast<int>(r.candidates.size()));
      EXPECT_EQ(c.worlds.back().scores.nc, expected[m + 1].nc) << "mode " << m;
      EXPECT_EQ(c.worlds.back().scores.pdms, expected[m + 1].pdms) << "mode " << m;
      EXPECT_LE(c.worst_nc, c.worlds.back().scores.nc);
    }
  }
  PlannerOptions ego_only = Options("smooth");
  ego_only.selection.predicted_worlds = false;
  const PlannerResult e = Planner(TinyModel(), ego_only).Plan(Scenes(1).front());
  for (const ModeResult& m : e.refined) EXPECT_TRUE(m.agents.empty());
  for (const CandidateScore& c : e.scores)
    for (const WorldScore& w : c.worlds) EXPECT_EQ(w.scores.nc, c.worlds.front().scores.nc);  // one world, M times
}

TEST(Planner, ConcurrentScenesGiveTheSequentialResults) {
  const Planner planner(TinyModel(), Options("smooth"));
  const std::vector<Scene> scenes = Scenes(4);
  std::vector<PlannerResult> sequential;
  for (const Scene& s : scenes) sequential.push_back(planner.Plan(s));
  std::vector<std::future<PlannerResult>> jobs;
  for (const Scene& s : scenes) jobs.push_back(std::async(std::launch::async, [&] { return planner.Plan(s); }));
  for (size_t i = 0; i < scenes.size(); ++i) ExpectSame(sequential[i], jobs[i].get());
}

// agent_refine_radius: a radius no agent is beyond refines every agent, exactly as infinity does; at radius 0 an agent
// left as sampled is flagged, and stays farther from every mode's ego sample than the two boxes' extents at the
// samples' own times (a necessary condition of the planner's rule, checked here without its code).
TEST(Planner, AgentRadiusRefinesOnlyAgentsNearSomeEgoSample) {
  PlannerOptions all = Options("ceres");
  all.agent_refine_radius = std::numeric_limits<double>::infinity();
  PlannerOptions huge = all;
  huge.agent_refine_radius = 1e9;
  PlannerOptions none = all;
  none.agent_refine_radius = 0.0;
  const Planner p_all(TinyModel(), all), p_huge(TinyModel(), huge), p_none(TinyModel(), none);
  int left = 0, agents = 0;
  for (const Scene& scene : Scenes(6)) {
    SCOPED_TRACE(scene.id);
    const PlannerResult a = p_all.Plan(scene);
    ExpectSame(a, p_huge.Plan(scene));
    for (const ModeResult& m : a.refined)
      for (const RefineResult& r : m.agents) EXPECT_NE(r.reason, kNotRefinedReason);
    const PlannerResult z = p_none.Plan(scene);
    const double ego_extent = std::hypot(scene.ego.vehicle.length, scene.ego.vehicle.width);
    for (size_t m = 0; m < z.refined.size(); ++m) {
      for (size_t k = 0; k < z.refined[m].agents.size(); ++k) {
        ++agents;
        const RefineResult& r = z.refined[m].agents[k];
        if (r.reason != kNotRefinedReason) continue;
        ++left;
        EXPECT_EQ(r.backend, "none");
        const Agent& agent = *std::find_if(scene.agents.begin(), scene.agents.end(), [&](const Agent& g) {
          return g.id == z.ids[static_cast<size_t>(z.agent_slots[k])];
        });
        const double bound = ego_extent + 0.5 * std::hypot(agent.length, agent.width);
        const Trajectory& world = z.worlds[m][k];
        for (const auto& ego : z.raw.back().poses)
          for (size_t t = 0; t < ego[0].size(); ++t) {
            const Pose2 q = world.PoseAt(0.5 * static_cast<double>(t + 1));
            EXPECT_GT(std::hypot(q.x - ego[0][t].x, q.y - ego[0][t].y), bound) << "mode " << m << " step " << t;
          }
      }
    }
  }
  EXPECT_GT(agents, 0);
  RecordProperty("agents_left_as_sampled_at_radius_0", std::to_string(left) + " of " + std::to_string(agents));
  PlannerOptions bad = Options("none");
  bad.agent_refine_radius = -1.0;
  EXPECT_NE(ErrorMessage([&] { bad.Validate(); }).find("agent_refine_radius"), std::string::npos);
  bad.agent_refine_radius = std::nan("");
  EXPECT_NE(ErrorMessage([&] { bad.Validate(); }).find("agent_refine_radius"), std::string::npos);
}

TEST(Planner, BadInputNamesWhatIsWrong) {
  PlannerOptions o = Options("lbfgs");
  EXPECT_NE(ErrorMessage([&] { o.Validate(); }).find("unknown solver 'lbfgs'"), std::string::npos);
  EXPECT_NE(ErrorMessage([&] { o.Validate(); }).find("none"), std::string::npos);
  o = Options("none");
  o.levels = 6;
  EXPECT_NE(ErrorMessage([&] { o.Validate(); }).find("levels must be in 0..5"), std::string::npos);
  o.levels = 2;
  o.modes = 0;
  EXPECT_NE(ErrorMessage([&] { o.Validate(); }).find("modes"), std::string::npos);
  o.modes = 2;
  o.intermediate_flow_steps = 0;
  EXPECT_NE(ErrorMessage([&] { o.Validate(); }).find("intermediate flow steps"), std::string::npos);
  o.intermediate_flow_steps = -1;
  o.noise_scale = 1.5;
  EXPECT_NE(ErrorMessage([&] { o.Validate(); }).find("noise scale"), std::string::npos);
  o.noise_scale = 1.0;
  EXPECT_NE(ErrorMessage([&] { Planner p("/nonexistent/model.pt"); }).find("/nonexistent/model.pt"), std::string::npos);
  Scene s = Scenes(1).front();
  s.ego.history.clear();
  const Planner planner(TinyModel(), Options("none"));
  EXPECT_NE(ErrorMessage([&] { (void)planner.Plan(s); }).find("ego.history"), std::string::npos);
}

TEST(PredictedWorld, PredictionsAndConstantVelocityTo5Seconds) {
  const Scene present = PresentScene(Scenes(1).front());
  ASSERT_FALSE(present.agents.empty());
  const Agent& a0 = present.agents.front();
  ASSERT_TRUE(a0.PresentAtZero());
  const Pose2 p0 = a0.history.back().pose;
  // A straight prediction at 4 m/s along x, to 4 s.
  const Trajectory pred({{0.0, p0}, {4.0, Pose2(p0.x + 16.0, p0.y, p0.heading)}});
  const Scene w = PredictedWorld(present, {{a0.id, pred}});
  ASSERT_EQ(w.agents.front().future.size(), 50u);
  EXPECT_NEAR(w.agents.front().future[19].pose.x, p0.x + 8.0, 1e-9);  // t = 2 s
  EXPECT_NEAR(w.agents.front().future.back().pose.x, p0.x + 20.0, 1e-9);  // extended at 4 m/s to 5 s
  EXPECT_NEAR(w.agents.front().future[30].vx, 4.0, 1e-9);
  EXPECT_FALSE(w.ego.HasFuture());
  for (size_t i = 1; i < w.agents.size(); ++i) {
    if (!w.agents[i].PresentAtZero()) continue;
    const ObjectState& s = w.agents[i].history.back();
    EXPECT_NEAR(w.agents[i].future.back().pose.x, s.pose.x + 5.0 * s.vx, 1e-9);
    EXPECT_NEAR(w.agents[i].future.back().pose.y, s.pose.y + 5.0 * s.vy, 1e-9);
  }
}

}  // namespace
}  // namespace rewam::refine
