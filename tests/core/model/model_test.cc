// Tests of the ReWAM model (spec rewam-model.md section 8): level weights, features, masking, parameter sharing,
// determinism, checkpoints, external world tokens, and a tiny model overfitting a few scenes.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numeric>
#include <random>
#include <thread>

#include "rewam/core/error.h"
#include "rewam/core/model.h"
#include "test_scenes.h"

namespace rewam::model {
namespace {

using testing::AgentSpec;
using testing::MakeScene;
using testing::ThreeAgentScene;

ModelConfig TinyConfig() { return testing::TinyModelConfig(); }

Eigen::MatrixXf Random(int rows, int cols, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> n(0.0f, 1.0f);
  Eigen::MatrixXf m(rows, cols);
  for (int i = 0; i < m.size(); ++i) m.data()[i] = n(rng);
  return m;
}

float MaxAbs(const Eigen::MatrixXf& m) { return m.cwiseAbs().maxCoeff(); }

TEST(LevelWeights, SumToOneAndUniformAtPZero) {
  for (int k = 1; k <= 5; ++k)
    for (double p : {0.0, 0.5, 1.0, 2.0, 3.0}) {
      const auto w = LevelWeights(k, p);
      ASSERT_EQ(static_cast<int>(w.size()), k);
      EXPECT_NEAR(std::accumulate(w.begin(), w.end(), 0.0), 1.0, 1e-12);
      if (p == 0.0) {
        for (double x : w) EXPECT_DOUBLE_EQ(x, 1.0 / k);
      } else {
        for (int i = 1; i < k; ++i) EXPECT_GT(w[i], w[i - 1]);
      }
    }
  const auto w = LevelWeights(2, 1.0);
  EXPECT_NEAR(w[0], 1.0 / 3.0, 1e-12);
  EXPECT_NEAR(w[1], 2.0 / 3.0, 1e-12);
  EXPECT_THROW((void)LevelWeights(0, 1.0), Error);
}

TEST(Features, SlotsFramesAndPadding) {
  const ModelConfig c = TinyConfig();
  const SceneFeatures f = ExtractFeatures(ThreeAgentScene(), c);
  ASSERT_EQ(f.valid.size(), 5);
  EXPECT_EQ(f.ids[0], "ego");
  EXPECT_EQ(f.ids[1], "a0");
  EXPECT_EQ(f.ids[3], "a2");
  EXPECT_FLOAT_EQ(f.valid(3), 1.0f);
  EXPECT_FLOAT_EQ(f.valid(4), 0.0f);
  EXPECT_FLOAT_EQ(f.state.row(4).cwiseAbs().sum(), 0.0f);
  // Ego at 8 m/s straight: own-frame future x = 4, 8, ..., 32.
  for (int t = 0; t < kFutureSteps; ++t) {
    EXPECT_NEAR(f.future(0, 3 * t), 4.0 * (t + 1), 1e-4);
    EXPECT_NEAR(f.future(0, 3 * t + 1), 0.0, 1e-5);
    EXPECT_FLOAT_EQ(f.future_valid(0, t), 1.0f);
  }
  // The oncoming agent (heading pi) moves +x in its own frame.
  EXPECT_NEAR(f.future(3, 0), 3.5, 1e-3);
  EXPECT_NEAR(f.current(3, 0), 25.0, 1e-4);
  EXPECT_GT(f.lane_valid.sum(), 0.0f);
  EXPECT_NEAR(f.command(1), 1.0f, 0.0f);
}

class LiveModel : public ::testing::Test {
 protected:
  LiveModel() : model_(TinyConfig(), 3) { model_.RandomizeParameters(11, 0.3f); }
  Model model_;
};

TEST_F(LiveModel, PaddedParticipantAndOwnTokenAreMasked) {
  SceneFeatures f = ExtractFeatures(ThreeAgentScene(), model_.Config());
  const int P = 5;
  VelocityQuery q;
  q.x = Random(P, 24, 1);
  q.strategy = Random(P, 24, 2) * 5.0f;
  q.r = 0.6f;
  const Eigen::MatrixXf v = model_.Velocity(f, q);
  ASSERT_TRUE(v.allFinite());
  ASSERT_GT(MaxAbs(v), 1e-3f);  // the model is live

  // Changing every input of the padded slot 4 leaves participants 0..3 unchanged.
  SceneFeatures g = f;
  g.history.row(4) = Random(1, g.history.cols(), 3);
  g.state.row(4) = Random(1, g.state.cols(), 4);
  g.current.row(4) << 3.0f, -2.0f, 1.0f;
  g.size.row(4) << 4.0f, 2.0f;
  g.type(4, 0) = 1.0f;
  VelocityQuery q2 = q;
  q2.x.row(4) = Random(1, 24, 5);
  q2.strategy.row(4) = Random(1, 24, 6) * 5.0f;
  const Eigen::MatrixXf v2 = model_.Velocity(g, q2);
  EXPECT_LT(MaxAbs(v2.topRows(4) - v.topRows(4)), 1e-6f);

  // Changing participant 1's own strategy changes the others' outputs but not its own.
  VelocityQuery q3 = q;
  q3.strategy.row(1) = Random(1, 24, 7) * 5.0f;
  const Eigen::MatrixXf v3 = model_.Velocity(f, q3);
  EXPECT_LT(MaxAbs(v3.row(1) - v.row(1)), 1e-6f);
  EXPECT_GT(MaxAbs(v3.row(0) - v.row(0)), 1e-4f);
  EXPECT_GT(MaxAbs(v3.row(2) - v.row(2)), 1e-4f);
}

TEST_F(LiveModel, AllMaskedRowGetsNoInteraction) {
  // A scene without agents: the ego has no visible strategy token, so interaction must change nothing.
  const SceneFeatures f = ExtractFeatures(MakeScene("alone", 6.0, {}), model_.Config());
  VelocityQuery q;
  q.x = Random(5, 24, 8);
  q.strategy = Random(5, 24, 9);
  const Eigen::MatrixXf with = model_.Velocity(f, q);
  q.interaction = false;
  const Eigen::MatrixXf without = model_.Velocity(f, q);
  ASSERT_TRUE(with.allFinite());
  EXPECT_LT(MaxAbs(with.row(0) - without.row(0)), 1e-6f);
  // With agents present, interaction does change the ego's velocity.
  const SceneFeatures g = ExtractFeatures(ThreeAgentScene(), model_.Config());
  q.interaction = true;
  const Eigen::MatrixXf gw = model_.Velocity(g, q);
  q.interaction = false;
  EXPECT_GT(MaxAbs(gw.row(0) - model_.Velocity(g, q).row(0)), 1e-4f);
}

TEST_F(LiveModel, PermutingAgentsPermutesOutputsAndKeepsEgo) {
  const SceneFeatures f = ExtractFeatures(ThreeAgentScene(), model_.Config());
  VelocityQuery q;
  q.x = Random(5, 24, 10);
  q.strategy = Random(5, 24, 11) * 5.0f;
  const Eigen::MatrixXf v = model_.Velocity(f, q);
  const std::vector<int> perm{0, 3, 1, 2, 4};  // new row i takes old row perm[i]
  SceneFeatures g = f;
  VelocityQuery qp = q;
  for (int i = 0; i < 5; ++i) {
    g.ids[i] = f.ids[perm[i]];
    g.valid(i) = f.valid(perm[i]);
    g.history.row(i) = f.history.row(perm[i]);
    g.state.row(i) = f.state.row(perm[i]);
    g.current.row(i) = f.current.row(perm[i]);
    g.size.row(i) = f.size.row(perm[i]);
    g.type.row(i) = f.type.row(perm[i]);
    g.future.row(i) = f.future.row(perm[i]);
    g.future_valid.row(i) = f.future_valid.row(perm[i]);
    qp.x.row(i) = q.x.row(perm[i]);
    qp.strategy.row(i) = q.strategy.row(perm[i]);
  }
  const Eigen::MatrixXf vp = model_.Velocity(g, qp);
  for (int i = 0; i < 4; ++i) EXPECT_LT(MaxAbs(vp.row(i) - v.row(perm[i])), 1e-4f) << "row " << i;
  EXPECT_GT(MaxAbs(v.row(1) - v.row(2)), 1e-3f);  // agents do differ, so the check is not vacuous
}

TEST_F(LiveModel, SamplingIsDeterministicBySeed) {
  const Scene s = ThreeAgentScene();
  PlanOptions o;
  o.seed = 42;
  const PlanResult a = model_.Plan(s, o), b = model_.Plan(s, o);
  o.seed = 43;
  const PlanResult c = model_.Plan(s, o);
  ASSERT_EQ(a.levels.size(), 3u);  // levels 0..2
  ASSERT_EQ(a.levels[2].poses.size(), 3u);
  double diff_same = 0, diff_other = 0, diff_modes = 0;
  for (int m = 0; m < 3; ++m)
    for (int t = 0; t < kFutureSteps; ++t) {
      diff_same += std::abs(a.levels[2].poses[m][0][t].x - b.levels[2].poses[m][0][t].x);
      diff_other += std::abs(a.levels[2].poses[m][0][t].x - c.levels[2].poses[m][0][t].x);
      diff_modes += std::abs(a.levels[2].poses[m][0][t].x - a.levels[2].poses[0][0][t].x);
    }
  EXPECT_EQ(diff_same, 0.0);
  EXPECT_GT(diff_other, 1e-3);
  EXPECT_GT(diff_modes, 1e-3);
  // Same construction seed -> same parameters.
  EXPECT_EQ(Model(TinyConfig(), 5).FlatParameters(), Model(TinyConfig(), 5).FlatParameters());
  EXPECT_NE(Model(TinyConfig(), 5).FlatParameters(), Model(TinyConfig(), 6).FlatParameters());
}

TEST_F(LiveModel, CheckpointRoundTripIsExact) {
  std::vector<SceneFeatures> fs{ExtractFeatures(ThreeAgentScene(), model_.Config())};
  model_.FitNormalisation(fs);
  const std::string path = ::testing::TempDir() + "rewam_model_roundtrip.pt";
  model_.Save(path);
  const Model back = Model::Load(path);
  EXPECT_EQ(back.FlatParameters(), model_.FlatParameters());
  EXPECT_EQ(ModelConfigToJson(back.Config()), ModelConfigToJson(model_.Config()));
  PlanOptions o;
  o.seed = 9;
  const PlanResult a = model_.Plan(fs[0], o), b = back.Plan(fs[0], o);
  for (size_t k = 0; k < a.levels.size(); ++k)
    for (int m = 0; m < 3; ++m)
      for (int i = 0; i < 5; ++i)
        for (int t = 0; t < kFutureSteps; ++t) {
          EXPECT_EQ(a.levels[k].poses[m][i][t].x, b.levels[k].poses[m][i][t].x);
          EXPECT_EQ(a.levels[k].poses[m][i][t].heading, b.levels[k].poses[m][i][t].heading);
        }
  std::remove(path.c_str());
  EXPECT_THROW((void)Model::Load(path), Error);
}

TEST_F(LiveModel, ExternalWorldTokensMatchTheEncoder) {
  const SceneFeatures f = ExtractFeatures(ThreeAgentScene(), model_.Config());
  const Eigen::MatrixXf w = model_.WorldTokens(f);
  ASSERT_EQ(w.rows(), model_.Config().NumWorldTokens());
  ASSERT_EQ(w.cols(), 16);
  const std::string path = ::testing::TempDir() + "rewam_world_tokens.pt";
  WriteWorldTokens(path, w);
  const Eigen::MatrixXf back = ReadWorldTokens(path);
  std::remove(path.c_str());
  EXPECT_EQ(MaxAbs(back - w), 0.0f);
  // Padded tokens are zero; feeding only the valid rows gives the encoder's result (masked keys = absent keys).
  std::vector<int> rows;
  for (int i = 0; i < w.rows(); ++i)
    if (w.row(i).cwiseAbs().sum() > 0) rows.push_back(i);
  Eigen::MatrixXf valid(rows.size(), w.cols());
  for (size_t i = 0; i < rows.size(); ++i) valid.row(i) = w.row(rows[i]);
  PlanOptions o;
  o.seed = 4;
  const PlanResult a = model_.Plan(f, o);
  o.world_tokens = &valid;
  const PlanResult b = model_.Plan(f, o);
  EXPECT_NEAR(a.levels[2].poses[1][0][7].x, b.levels[2].poses[1][0][7].x, 1e-4);
  EXPECT_NEAR(a.levels[2].poses[1][2][7].y, b.levels[2].poses[1][2][7].y, 1e-4);
  Eigen::MatrixXf wrong = Eigen::MatrixXf::Zero(3, 7);
  o.world_tokens = &wrong;
  EXPECT_THROW((void)model_.Plan(f, o), Error);
}

// Largest difference between two plans over every level, mode, participant and step (x, y and heading).
double PlanDifference(const PlanResult& a, const PlanResult& b) {
  double worst = 0;
  EXPECT_EQ(a.levels.size(), b.levels.size());
  for (size_t k = 0; k < std::min(a.levels.size(), b.levels.size()); ++k)
    worst = std::max(worst, testing::LevelGap(a, b, k));
  return worst;
}

double LevelDifference(const PlanResult& a, int k, int l) {
  double worst = 0;
  for (size_t m = 0; m < a.levels[k].poses.size(); ++m)
    for (size_t i = 0; i < a.levels[k].poses[m].size(); ++i)
      for (int t = 0; t < kFutureSteps; ++t)
        worst = std::max(worst, std::abs(a.levels[k].poses[m][i][t].x - a.levels[l].poses[m][i][t].x));
  return worst;
}

TEST_F(LiveModel, FastPathMatchesTheReferencePath) {
  std::vector<SceneFeatures> fs{ExtractFeatures(ThreeAgentScene(), model_.Config())};
  model_.FitNormalisation(fs);  // non-trivial normalisation statistics
  const SceneFeatures alone = ExtractFeatures(MakeScene("alone", 6.0, {}), model_.Config());
  const SceneFeatures full = ExtractFeatures(
      MakeScene("full", 7.0, {{12, 0, 0, 6}, {-10, 3.5, 0, 9}, {25, 3.5, 3.14159, 7}, {-20, 0, 0, 8}}),
      model_.Config());
  const Eigen::MatrixXf world = Random(5, 16, 21);
  struct Case {
    const char* name;
    const SceneFeatures* f;
    int levels, modes, steps, mid;
    int solver;
    bool interaction;
    double truncate;
    const Eigen::MatrixXf* world;
  };
  const std::vector<Case> cases{
      {"padded slot, euler", &fs[0], 3, 3, 2, 0, -1, true, 0.0, nullptr},
      {"all slots valid, heun, fewer mid steps", &full, 3, 2, 3, 1, static_cast<int>(Solver::kHeun), true, 0.0,
       nullptr},
      {"no agents (all-masked rows)", &alone, 2, 2, 2, 0, -1, true, 0.0, nullptr},
      {"no interaction", &fs[0], 2, 3, 2, 0, -1, false, 0.0, nullptr},
      {"truncated schedule", &fs[0], 3, 3, 2, 1, -1, true, 0.5, nullptr},
      {"external world tokens", &fs[0], 2, 2, 2, 0, -1, true, 0.0, &world},
      {"one mode, level 0 only", &full, 0, 1, 4, 0, -1, true, 0.0, nullptr},
  };
  for (const Case& c : cases) {
    PlanOptions o;
    o.levels = c.levels;
    o.modes = c.modes;
    o.flow_steps = c.steps;
    o.intermediate_flow_steps = c.mid;
    o.solver = c.solver;
    o.interaction = c.interaction;
    o.truncate_at = c.truncate;
    o.world_tokens = c.world;
    o.seed = 17;
    const PlanResult fast = model_.Plan(*c.f, o);
    o.reference_path = true;
    const PlanResult ref = model_.Plan(*c.f, o);
    ASSERT_EQ(fast.levels.size(), static_cast<size_t>(c.levels + 1)) << c.name;
    EXPECT_LT(PlanDifference(fast, ref), 1e-4) << c.name;
    EXPECT_GT(std::abs(fast.levels[0].poses[0][0][7].x), 1e-2) << c.name;  // the model moves things
    if (c.levels >= 2 && c.interaction && c.f != &alone) {
      EXPECT_GT(LevelDifference(fast, c.levels, 0), 1e-3) << c.name;  // the interaction is live
    }
  }
}

TEST_F(LiveModel, TruncatedScheduleKeepsLevelZeroAndChangesTheRest) {
  const SceneFeatures f = ExtractFeatures(ThreeAgentScene(), model_.Config());
  PlanOptions o;
  o.seed = 5;
  const PlanResult full = model_.Plan(f, o);
  o.truncate_at = 0.5;
  const PlanResult cut = model_.Plan(f, o);
  ASSERT_EQ(cut.levels.size(), full.levels.size());
  EXPECT_EQ(cut.levels[0].poses[1][2][7].x, full.levels[0].poses[1][2][7].x);  // level 0 starts from noise
  EXPECT_GT(std::abs(cut.levels[2].poses[1][2][7].x - full.levels[2].poses[1][2][7].x), 1e-4);
  for (double bad : {1.0, -0.1, 1.5, std::nan("")}) {
    o.truncate_at = bad;
    EXPECT_THROW((void)model_.Plan(f, o), Error) << bad;
  }
}

// A smaller initial noise brings the M modes closer together (the truncation trick); out-of-range scales are refused.
TEST_F(LiveModel, NoiseScaleShrinksTheSpreadBetweenModes) {
  const SceneFeatures f = ExtractFeatures(ThreeAgentScene(), model_.Config());
  PlanOptions o;
  o.seed = 5;
  o.modes = 6;
  auto spread = [&](const PlanResult& r) {  // mean distance of the modes' final ego positions to their centroid
    const auto& modes = r.levels.back().poses;
    double cx = 0, cy = 0;
    for (const auto& m : modes) cx += m[0][7].x, cy += m[0][7].y;
    cx /= modes.size(), cy /= modes.size();
    double s = 0;
    for (const auto& m : modes) s += std::hypot(m[0][7].x - cx, m[0][7].y - cy);
    return s / modes.size();
  };
  const PlanResult full = model_.Plan(f, o);
  o.noise_scale = 0.3;
  const PlanResult narrow = model_.Plan(f, o);
  ASSERT_EQ(narrow.levels.size(), full.levels.size());
  EXPECT_GT(spread(full), 1e-3);
  EXPECT_LT(spread(narrow), 0.8 * spread(full));
  o.noise_scale = 1.0;
  EXPECT_EQ(PlanDifference(model_.Plan(f, o), full), 0.0);  // 1 is the default sampler, bit for bit
  for (double bad : {0.0, -0.5, 1.5, std::nan("")}) {
    o.noise_scale = bad;
    EXPECT_THROW((void)model_.Plan(f, o), Error) << bad;
  }
}

// The oracle diagnostic conditions levels >= 1 on the logged futures: level 0 is unchanged, the others move; a
// scene without logged futures plans as without the oracle.
TEST_F(LiveModel, OracleStrategiesChangeOnlyLevelsThatRespond) {
  const Scene scene = ThreeAgentScene();
  const SceneFeatures f = ExtractFeatures(scene, model_.Config());
  ASSERT_GT(f.future_valid.sum(), 0.0f);
  PlanOptions o;
  o.seed = 5;
  const PlanResult plain = model_.Plan(f, o);
  o.oracle_strategies = true;
  const PlanResult oracle = model_.Plan(f, o);
  EXPECT_EQ(LevelDifference(plain, 0, 0), 0.0);
  double level0 = 0, level1 = 0;
  for (int m = 0; m < 3; ++m)
    for (int i = 0; i < 4; ++i)
      for (int t = 0; t < kFutureSteps; ++t) {
        level0 = std::max(level0, std::abs(plain.levels[0].poses[m][i][t].x - oracle.levels[0].poses[m][i][t].x));
        level1 = std::max(level1, std::abs(plain.levels[1].poses[m][i][t].x - oracle.levels[1].poses[m][i][t].x));
      }
  EXPECT_EQ(level0, 0.0);
  EXPECT_GT(level1, 1e-3);
  Scene present = scene;
  present.ego.future.clear();
  for (Agent& a : present.agents) a.future.clear();
  const SceneFeatures p = ExtractFeatures(present, model_.Config());
  o.oracle_strategies = false;
  const PlanResult p_plain = model_.Plan(p, o);
  o.oracle_strategies = true;
  const PlanResult p_oracle = model_.Plan(p, o);
  for (size_t k = 0; k < p_plain.levels.size(); ++k)
    EXPECT_EQ(p_plain.levels[k].poses[1][1][7].x, p_oracle.levels[k].poses[1][1][7].x) << "level " << k;
}

TEST_F(LiveModel, ConcurrentPlansOnOneModelMatchSerialPlans) {
  const std::vector<SceneFeatures> scenes{
      ExtractFeatures(ThreeAgentScene(), model_.Config()),
      ExtractFeatures(MakeScene("two", 5.0, {{8, 3.5, 0, 5}, {-6, 0, 0, 7}}), model_.Config())};
  auto options = [](int job) {
    PlanOptions o;
    o.seed = 100 + job;
    o.truncate_at = job % 3 == 2 ? 0.5 : 0.0;
    o.solver = job % 2 ? static_cast<int>(Solver::kHeun) : -1;
    return o;
  };
  const int jobs = 8;
  std::vector<PlanResult> serial;
  for (int j = 0; j < jobs; ++j) serial.push_back(model_.Plan(scenes[j % 2], options(j)));
  std::vector<PlanResult> parallel(jobs);
  const Model& shared = model_;
  auto worker = [&](int first) {
    for (int round = 0; round < 3; ++round)
      for (int j = first; j < jobs; j += 2) parallel[j] = shared.Plan(scenes[j % 2], options(j));
  };
  std::thread a(worker, 0), b(worker, 1);
  a.join();
  b.join();
  for (int j = 0; j < jobs; ++j) EXPECT_EQ(PlanDifference(parallel[j], serial[j]), 0.0) << "job " << j;
  EXPECT_GT(PlanDifference(serial[0], serial[2]), 1e-3);  // different seeds, so the comparison is not vacuous
}

TEST(TrainConfigJson, RoundTripAndUnknownKeys) {
  TrainConfig c;
  c.model.d_model = 32;
  c.k_train = 2;
  c.p = 0.0;
  c.model.solver = Solver::kHeun;
  const TrainConfig back = ParseTrainConfig(TrainConfigToJson(c));
  EXPECT_EQ(TrainConfigToJson(back), TrainConfigToJson(c));
  EXPECT_EQ(back.model.solver, Solver::kHeun);
  EXPECT_THROW((void)ParseTrainConfig(R"({"train": {"k_trian": 2}})"), Error);
  EXPECT_THROW((void)ParseTrainConfig(R"({"model": {"heads": 3}})"), Error);  // 64 % 3 != 0
  EXPECT_THROW((void)ParseTrainConfig("{"), Error);
}

std::vector<Scene> OverfitScenes() {
  return {MakeScene("o1", 4.0, {{15, 0, 0, 3}}), MakeScene("o2", 10.0, {{-12, 3.5, 0, 12}}),
          MakeScene("o3", 14.0, {{30, 3.5, 3.14159, 8}, {20, 0, 0, 10}}), MakeScene("o4", 7.0, {})};
}

TrainConfig OverfitConfig() {
  TrainConfig c;
  c.model = TinyConfig();
  c.model.d_model = 32;
  c.model.heads = 4;
  c.world_steps = 60;
  c.level1_steps = 120;
  c.log_every = 5;
  c.levelk_steps = 0;
  c.batch_size = 4;
  c.lr = 5e-3;
  c.world_lr = 5e-3;
  c.warmup_steps = 10;
  c.threads = 1;
  c.seed = 1;
  return c;
}

TEST(Training, TinyModelOverfitsAFewScenes) {
  const auto scenes = OverfitScenes();
  const TrainConfig c = OverfitConfig();
  std::vector<SceneFeatures> fs;
  for (const Scene& s : scenes) fs.push_back(ExtractFeatures(s, c.model));
  Trainer trainer(c, fs);
  PlanOptions o;
  o.seed = 3;
  const EvalReport before = Evaluate(trainer.model(), scenes, o);
  std::map<std::string, std::vector<double>> losses;
  trainer.Run([&losses](const TrainProgress& p) { losses[p.stage].push_back(p.loss); }, nullptr, "");
  std::printf("world loss %.4f -> %.6f, level-1 flow loss %.4f -> %.4f\n", losses["world"].front(),
              losses["world"].back(), losses["level1"].front(), losses["level1"].back());
  ASSERT_GE(losses["world"].size(), 10u);
  ASSERT_GE(losses["level1"].size(), 10u);
  // World forecast: a deterministic regression, falls by well over an order of magnitude.
  EXPECT_LT(losses["world"].back(), 0.05 * losses["world"].front());
  // Flow matching: the loss keeps the irreducible part near r = 0, so it falls less; the samples tell.
  EXPECT_LT(losses["level1"].back(), 0.2 * losses["level1"].front());
  const EvalReport after = Evaluate(trainer.model(), scenes, o);
  const auto& b1 = before.groups.at("all")[1];
  const auto& a1 = after.groups.at("all")[1];
  std::printf("ego ADE level 1: %.3f -> %.3f m, agent ADE %.3f -> %.3f m\n", b1.ego_ade, a1.ego_ade, b1.agent_ade,
              a1.agent_ade);
  EXPECT_LT(a1.ego_ade, 1.2);
  EXPECT_LT(a1.ego_ade, 0.15 * b1.ego_ade);
  EXPECT_LT(a1.agent_ade, 2.0);
  EXPECT_EQ(trainer.stage(), "done");
}

// The batched training path (TrainDits: role-split linear layers, fused projections, the set-attention
// operator) computes the same loss and the same gradient of every trained parameter as the op-by-op modules,
// on the same batch and random draws, for the world-encoder stage too: padded slots and lane chunks, a scene
// without agents (all-masked cross-agent rows), teacher forcing, level 0 and three levels, a live model
// (random weights, so every gate and path carries gradient). Head widths 8 and 16 (the vectorised kernels)
// and 6 (the generic loops).
TEST(Training, BatchedLossAndGradientsMatchTheReference) {
  for (const auto& [d, heads] : std::vector<std::pair<int, int>>{{16, 2}, {32, 2}, {12, 2}}) {
    SCOPED_TRACE("d = " + std::to_string(d) + ", heads = " + std::to_string(heads));
    TrainConfig c = OverfitConfig();
    c.model.d_model = d;
    c.model.heads = heads;
    c.teacher_forcing = 0.5;
    c.lambda_level0 = 0.5;
    c.p = 1.0;
    std::vector<SceneFeatures> fs;
    for (const Scene& s : OverfitScenes()) fs.push_back(ExtractFeatures(s, c.model));
    fs.push_back(ExtractFeatures(ThreeAgentScene(), c.model));
    Trainer t(c, fs);
    t.mutable_model().RandomizeParameters(5, 0.3f);
    for (const auto& [stage, k] :
         std::vector<std::pair<std::string, int>>{{"world", 1}, {"level1", 1}, {"levelk", 3}}) {
      std::vector<float> gb, gr;
      const double lb = t.LossForTest(stage, k, false, &gb);
      const double lr = t.LossForTest(stage, k, true, &gr);
      ASSERT_TRUE(std::isfinite(lb)) << stage;
      EXPECT_NEAR(lb, lr, 1e-5 * std::abs(lr)) << stage;
      ASSERT_EQ(gb.size(), gr.size());
      double worst = 0, scale = 0;
      for (size_t i = 0; i < gb.size(); ++i) {
        worst = std::max(worst, static_cast<double>(std::abs(gb[i] - gr[i])));
        scale = std::max(scale, static_cast<double>(std::abs(gr[i])));
      }
      std::printf("%s: loss %.8f (batched) vs %.8f (reference), largest gradient difference %.3g of %.3g\n",
                  stage.c_str(), lb, lr, worst, scale);
      EXPECT_GT(scale, 1e-3) << stage;
      EXPECT_LT(worst, 1e-4 * scale) << stage;
      // The RNG is restored: the same call gives the same loss bit for bit.
      EXPECT_EQ(t.LossForTest(stage, k, false), lb) << stage;
    }
  }
}

// The fused gradient clipping and AdamW update equal libtorch's clip_grad_norm_ and AdamW::step: from the same
// state (a resumed checkpoint: parameters, optimizer moments, RNG) and the same gradients, one step of each
// gives the same parameters to float rounding, in every stage, with the clip active and weight decay on.
// Whole steps of the batched path (loss and update) follow the op-by-op steps: the losses agree to float
// rounding. (Over several steps the parameters drift apart by more than rounding: Adam divides by the
// gradient's running RMS, which amplifies rounding differences in parameters whose gradient is near zero.)
TEST(Training, FusedOptimizerAndBatchedStepsMatchTheReference) {
  TrainConfig c = OverfitConfig();
  c.model.d_model = 16;
  c.model.heads = 2;
  c.grad_clip = 0.5;
  c.weight_decay = 0.01;
  c.teacher_forcing = 0.25;
  std::vector<SceneFeatures> fs;
  for (const Scene& s : OverfitScenes()) fs.push_back(ExtractFeatures(s, c.model));
  auto make = [&]() {
    Trainer t(c, fs);
    t.mutable_model().RandomizeParameters(8, 0.3f);
    return t;
  };
  Trainer fused = make(), batched = make(), reference = make();
  const std::string path = ::testing::TempDir() + "rewam_optimizer.ckpt";
  for (const auto& [stage, k] :
       std::vector<std::pair<std::string, int>>{{"world", 1}, {"level1", 1}, {"levelk", 2}}) {
    double worst = 0;
    for (int i = 0; i < 3; ++i) {
      fused.SaveCheckpoint(path);
      Trainer libtorch = Trainer::Resume(path, fs);
      EXPECT_EQ(fused.StepForTest(stage, k, true, false), libtorch.StepForTest(stage, k, true, true)) << stage;
      const std::vector<float> pa = fused.model().FlatParameters(), pb = libtorch.model().FlatParameters();
      for (size_t j = 0; j < pa.size(); ++j) worst = std::max(worst, static_cast<double>(std::abs(pa[j] - pb[j])));
      const double lb = batched.StepForTest(stage, k, false, false);
      const double lr = reference.StepForTest(stage, k, true, true);
      EXPECT_NEAR(lb, lr, 1e-4 * std::abs(lr)) << stage << " step " << i;
    }
    std::printf("%s: largest parameter difference of one step, fused vs libtorch optimizer: %.3g\n",
                stage.c_str(), worst);
    EXPECT_LT(worst, 1e-6) << stage;
  }
  std::remove(path.c_str());
}

TEST(Training, ResumedCheckpointContinuesExactly) {
  TrainConfig c = OverfitConfig();
  c.model.d_model = 16;
  c.model.heads = 2;
  std::vector<SceneFeatures> fs;
  for (const Scene& s : OverfitScenes()) fs.push_back(ExtractFeatures(s, c.model));
  Trainer a(c, fs);
  for (int i = 0; i < 3; ++i) (void)a.Step("level1", 2);
  const std::string path = ::testing::TempDir() + "rewam_trainer.ckpt";
  a.SaveCheckpoint(path);
  Trainer b = Trainer::Resume(path, fs);
  std::remove(path.c_str());
  EXPECT_EQ(b.model().FlatParameters(), a.model().FlatParameters());
  for (int i = 0; i < 2; ++i) EXPECT_EQ(a.Step("level1", 2), b.Step("level1", 2));
  EXPECT_EQ(b.model().FlatParameters(), a.model().FlatParameters());
}

}  // namespace
}  // namespace rewam::model
