// Tests of the level embedding (ModelConfig::level_embedding): the three evaluation paths agree with it, a
// zero embedding leaves the function of a net trained without it unchanged, level 0 never sees it, and
// fine-tuning from a model file (Trainer::InitialiseFrom) copies what matches and refuses what does not.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>

#include "rewam/core/error.h"
#include "rewam/core/model.h"
#include "test_scenes.h"

namespace rewam::model {
namespace {

using testing::MakeScene;

using testing::LevelGap;
using testing::ThreeAgentScene;

ModelConfig TinyConfig(bool level_embedding) {
  ModelConfig c = testing::TinyModelConfig();
  c.levels = 3;
  c.level_embedding = level_embedding;
  return c;
}

TrainConfig TrainTiny(bool level_embedding) {
  TrainConfig c;
  c.model = TinyConfig(level_embedding);
  c.world_steps = 0;
  c.level1_steps = 0;
  c.levelk_steps = 2;
  c.k_train = 3;
  c.batch_size = 4;
  c.teacher_forcing = 0.5;
  c.threads = 1;
  c.seed = 2;
  return c;
}

std::vector<SceneFeatures> Features(const ModelConfig& c) {
  std::vector<SceneFeatures> fs;
  for (const Scene& s : {ThreeAgentScene(), MakeScene("o2", 10.0, {{-12, 3.5, 0, 12}}), MakeScene("o4", 7.0, {})})
    fs.push_back(ExtractFeatures(s, c));
  return fs;
}

TEST(LevelEmbedding, ConfigKeyIsWrittenOnlyWhenOn) {
  const std::string off = ModelConfigToJson(TinyConfig(false)), on = ModelConfigToJson(TinyConfig(true));
  EXPECT_EQ(off.find("level_embedding"), std::string::npos);
  EXPECT_NE(on.find("\"level_embedding\":true"), std::string::npos);
  EXPECT_TRUE(ModelConfigFromJson(on, "test").level_embedding);
  EXPECT_FALSE(ModelConfigFromJson(off, "test").level_embedding);
  EXPECT_THROW((void)ModelConfigFromJson(R"({"level_embedding": 3})", "test"), Error);
  // The embedding is two [kMaxLevels, d] parameters, one per Action DiT.
  EXPECT_EQ(Model(TinyConfig(true), 1).ParameterCount() - Model(TinyConfig(false), 1).ParameterCount(),
            2 * kMaxLevels * 16);
}

// With a non-zero embedding, the fast inference path, the op-by-op reference path and (for the loss and every
// gradient, the embedding's included) the batched training path agree; the embedding changes levels >= 1.
TEST(LevelEmbedding, FastReferenceAndBatchedPathsAgree) {
  Model m(TinyConfig(true), 3);
  m.RandomizeParameters(11, 0.3f);
  const SceneFeatures f = ExtractFeatures(ThreeAgentScene(), m.Config());
  PlanOptions o;
  o.seed = 5;
  o.intermediate_flow_steps = 1;
  const PlanResult fast = m.Plan(f, o);
  o.reference_path = true;
  const PlanResult ref = m.Plan(f, o);
  ASSERT_EQ(fast.levels.size(), 4u);
  for (size_t k = 0; k < fast.levels.size(); ++k) EXPECT_LT(LevelGap(fast, ref, k), 1e-4) << "level " << k;

  TrainConfig c = TrainTiny(true);
  Trainer t(c, Features(c.model));
  t.mutable_model().RandomizeParameters(7, 0.3f);
  std::vector<float> gb, gr;
  const double lb = t.LossForTest("levelk", 3, false, &gb);
  const double lr = t.LossForTest("levelk", 3, true, &gr);
  EXPECT_NEAR(lb, lr, 1e-5 * std::abs(lr));
  ASSERT_EQ(gb.size(), gr.size());
  double worst = 0, scale = 0;
  for (size_t i = 0; i < gb.size(); ++i) {
    worst = std::max(worst, static_cast<double>(std::abs(gb[i] - gr[i])));
    scale = std::max(scale, static_cast<double>(std::abs(gr[i])));
  }
  EXPECT_GT(scale, 1e-3);
  EXPECT_LT(worst, 1e-4 * scale);
}

// A net with the embedding initialised from a model without it is the same function (the embedding starts at
// zero). Trained side by side from that model with the same draws (no gradient clipping, which would couple the
// embedding's gradient to the others'), the two nets keep identical shared weights while the embedding leaves
// zero: level 0 (no strategies) stays identical and every level >= 1 moves.
TEST(LevelEmbedding, ZeroEmbeddingKeepsTheFunctionAndLevelZeroNeverSeesIt) {
  Model base(TinyConfig(false), 3);
  base.RandomizeParameters(11, 0.3f);
  TrainConfig with_cfg = TrainTiny(true), without_cfg = TrainTiny(false);
  with_cfg.grad_clip = without_cfg.grad_clip = 0;
  with_cfg.lr = without_cfg.lr = 0.05;
  const std::vector<SceneFeatures> fs = Features(with_cfg.model);
  base.FitNormalisation(fs);
  Trainer with(with_cfg, fs), without(without_cfg, fs);
  std::vector<std::string> kept = with.InitialiseFrom(base);
  std::sort(kept.begin(), kept.end());
  EXPECT_EQ(kept, (std::vector<std::string>{"ego_dit.level_emb", "other_dit.level_emb"}));
  EXPECT_TRUE(without.InitialiseFrom(base).empty());
  PlanOptions o;
  o.seed = 9;
  const PlanResult a = base.Plan(fs[0], o), b = with.model().Plan(fs[0], o);
  for (size_t k = 0; k < a.levels.size(); ++k) EXPECT_EQ(LevelGap(a, b, k), 0.0) << "level " << k;

  EXPECT_EQ(with.Step("levelk", 3), without.Step("levelk", 3));  // the same function, the same loss
  const PlanResult pw = with.model().Plan(fs[0], o), po = without.model().Plan(fs[0], o);
  EXPECT_LT(LevelGap(pw, po, 0), 1e-6);
  for (size_t k = 1; k < pw.levels.size(); ++k) EXPECT_GT(LevelGap(pw, po, k), 1e-4) << "level " << k;
}

TEST(LevelEmbedding, InitialiseFromRefusesWhatDoesNotMatch) {
  Model with(TinyConfig(true), 1);
  Trainer plain(TrainTiny(false), Features(TinyConfig(false)));
  try {
    (void)plain.InitialiseFrom(with);
    ADD_FAILURE() << "a parameter the net lacks was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("'ego_dit.level_emb' does not exist in the configured net"),
              std::string::npos)
        << e.what();
  }
  ModelConfig wide = TinyConfig(false);
  wide.d_model = 32;
  try {
    (void)plain.InitialiseFrom(Model(wide, 1));
    ADD_FAILURE() << "a parameter of another shape was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("has shape"), std::string::npos) << e.what();
  }
}

// A checkpoint with the embedding round-trips with its config, and old-style files (no key) build no embedding.
TEST(LevelEmbedding, CheckpointRoundTrip) {
  Model m(TinyConfig(true), 4);
  m.RandomizeParameters(3, 0.3f);
  const std::string path = ::testing::TempDir() + "rewam_level_embedding.pt";
  m.Save(path);
  const Model back = Model::Load(path);
  EXPECT_TRUE(back.Config().level_embedding);
  EXPECT_EQ(back.FlatParameters(), m.FlatParameters());
  std::remove(path.c_str());
}

}  // namespace
}  // namespace rewam::model
