// tests/fuzz/replay_model.h: what the model-loader harness does with one file (see replay.h for the contract).
#pragma once

#include <string>

#include "replay.h"
#include "rewam/core/model.h"

namespace rewam::fuzz {

// The scene a loaded model plans: synthetic scene 0 of seed 1.
inline const Scene& ModelScene() {
  static const Scene scene = [] {
    GeneratorOptions options;
    options.seed = 1;
    return SceneGenerator(options).Generate(0);
  }();
  return scene;
}

// A model file (Model::Load). Property: a model that loads plans ModelScene() without error (its config and its
// weights agree).
inline void ReplayModel(const std::string& path) {
  const model::Model m = model::Model::Load(path);
  try {
    (void)m.Plan(ModelScene());
  } catch (const Error& e) {
    Require(false, std::string("a model that loaded cannot plan: ") + e.what());
  }
}

// The model seed: a tiny config with random weights (tests/fuzz/corpus/model/tiny.pt).
inline void WriteSeedModel(const std::string& path) {
  model::ModelConfig c;
  c.d_model = 8;
  c.heads = 2;
  c.dit_blocks = 1;
  c.world_blocks = 1;
  model::Model m(c, 1);
  m.RandomizeParameters(2, 0.3f);
  m.Save(path);
}

}  // namespace rewam::fuzz
