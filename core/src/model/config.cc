// The JSON form of ModelConfig and TrainConfig (docs/model-config.md). Unknown keys are errors, so a typo in a
// config never silently falls back to a default.
#include <cmath>
#include <set>
#include <nlohmann/json.hpp>

#include "rewam/core/error.h"
#include "rewam/core/model.h"

namespace rewam::model {
namespace {

using nlohmann::json;

template <typename T>
void Get(const json& j, const char* key, T& out, const std::string& where, std::set<std::string>& seen) {
  seen.insert(key);
  if (!j.contains(key)) return;
  try {
    out = j.at(key).get<T>();
  } catch (const json::exception& e) {
    throw Error(where + ": " + key + ": " + e.what());
  }
}

void CheckKeys(const json& j, const std::set<std::string>& seen, const std::string& where) {
  for (auto it = j.begin(); it != j.end(); ++it)
    if (!seen.count(it.key())) throw Error(where + ": unknown key '" + it.key() + "'");
}

ModelConfig ModelFromJson(const json& j, const std::string& where) {
  if (!j.is_object()) throw Error(where + ": must be an object");
  ModelConfig c;
  std::set<std::string> seen;
  Get(j, "d_model", c.d_model, where, seen);
  Get(j, "heads", c.heads, where, seen);
  Get(j, "dit_blocks", c.dit_blocks, where, seen);
  Get(j, "world_blocks", c.world_blocks, where, seen);
  Get(j, "ffn_mult", c.ffn_mult, where, seen);
  Get(j, "max_agents", c.max_agents, where, seen);
  Get(j, "max_lane_chunks", c.max_lane_chunks, where, seen);
  Get(j, "lane_points", c.lane_points, where, seen);
  Get(j, "lane_chunk_length", c.lane_chunk_length, where, seen);
  Get(j, "map_radius", c.map_radius, where, seen);
  Get(j, "agent_radius", c.agent_radius, where, seen);
  Get(j, "levels", c.levels, where, seen);
  Get(j, "modes", c.modes, where, seen);
  Get(j, "flow_steps", c.flow_steps, where, seen);
  Get(j, "intermediate_flow_steps", c.intermediate_flow_steps, where, seen);
  Get(j, "level_embedding", c.level_embedding, where, seen);
  std::string solver = ToString(c.solver);
  Get(j, "solver", solver, where, seen);
  c.solver = ParseSolver(solver, where + ": solver");
  CheckKeys(j, seen, where);
  c.Validate();
  return c;
}

json ModelToJson(const ModelConfig& c) {
  json j{{"d_model", c.d_model},
              {"heads", c.heads},
              {"dit_blocks", c.dit_blocks},
              {"world_blocks", c.world_blocks},
              {"ffn_mult", c.ffn_mult},
              {"max_agents", c.max_agents},
              {"max_lane_chunks", c.max_lane_chunks},
              {"lane_points", c.lane_points},
              {"lane_chunk_length", c.lane_chunk_length},
              {"map_radius", c.map_radius},
              {"agent_radius", c.agent_radius},
              {"levels", c.levels},
              {"modes", c.modes},
              {"flow_steps", c.flow_steps},
              {"intermediate_flow_steps", c.intermediate_flow_steps},
              {"solver", ToString(c.solver)}};
  // Written only when on, so the configs of nets without it keep their bytes.
  if (c.level_embedding) j["level_embedding"] = true;
  return j;
}

}  // namespace

std::string ModelConfigToJson(const ModelConfig& config) { return ModelToJson(config).dump(); }

ModelConfig ModelConfigFromJson(const std::string& json_text, const std::string& where) {
  json j;
  try {
    j = json::parse(json_text);
  } catch (const json::exception& e) {
    throw Error(where + ": " + e.what());
  }
  return ModelFromJson(j, where);
}

TrainConfig ParseTrainConfig(const std::string& json_text, const std::string& where) {
  json j;
  try {
    j = json::parse(json_text);
  } catch (const json::exception& e) {
    throw Error(where + ": " + e.what());
  }
  if (!j.is_object()) throw Error(where + ": must be an object");
  TrainConfig c;
  std::set<std::string> top{"model", "train"};
  CheckKeys(j, top, where);
  if (j.contains("model")) c.model = ModelFromJson(j["model"], where + ": model");
  if (j.contains("train")) {
    const json& t = j["train"];
    const std::string w = where + ": train";
    if (!t.is_object()) throw Error(w + ": must be an object");
    std::set<std::string> seen;
    Get(t, "world_steps", c.world_steps, w, seen);
    Get(t, "level1_steps", c.level1_steps, w, seen);
    Get(t, "levelk_steps", c.levelk_steps, w, seen);
    Get(t, "k_train", c.k_train, w, seen);
    Get(t, "p", c.p, w, seen);
    Get(t, "lambda_ego", c.lambda_ego, w, seen);
    Get(t, "lambda_other", c.lambda_other, w, seen);
    Get(t, "lambda_level0", c.lambda_level0, w, seen);
    Get(t, "teacher_forcing", c.teacher_forcing, w, seen);
    Get(t, "hypothesis_steps", c.hypothesis_steps, w, seen);
    Get(t, "batch_size", c.batch_size, w, seen);
    Get(t, "lr", c.lr, w, seen);
    Get(t, "world_lr", c.world_lr, w, seen);
    Get(t, "weight_decay", c.weight_decay, w, seen);
    Get(t, "grad_clip", c.grad_clip, w, seen);
    Get(t, "warmup_steps", c.warmup_steps, w, seen);
    Get(t, "threads", c.threads, w, seen);
    Get(t, "seed", c.seed, w, seen);
    Get(t, "log_every", c.log_every, w, seen);
    Get(t, "checkpoint_every", c.checkpoint_every, w, seen);
    Get(t, "val_every", c.val_every, w, seen);
    Get(t, "val_scenes", c.val_scenes, w, seen);
    Get(t, "val_modes", c.val_modes, w, seen);
    Get(t, "group_tag", c.group_tag, w, seen);
    CheckKeys(t, seen, w);
  }
  c.Validate();
  return c;
}

std::string TrainConfigToJson(const TrainConfig& c) {
  json t{{"world_steps", c.world_steps},
         {"level1_steps", c.level1_steps},
         {"levelk_steps", c.levelk_steps},
         {"k_train", c.k_train},
         {"p", c.p},
         {"lambda_ego", c.lambda_ego},
         {"lambda_other", c.lambda_other},
         {"lambda_level0", c.lambda_level0},
         {"teacher_forcing", c.teacher_forcing},
         {"hypothesis_steps", c.hypothesis_steps},
         {"batch_size", c.batch_size},
         {"lr", c.lr},
         {"world_lr", c.world_lr},
         {"weight_decay", c.weight_decay},
         {"grad_clip", c.grad_clip},
         {"warmup_steps", c.warmup_steps},
         {"threads", c.threads},
         {"seed", c.seed},
         {"log_every", c.log_every},
         {"checkpoint_every", c.checkpoint_every},
         {"val_every", c.val_every},
         {"val_scenes", c.val_scenes},
         {"val_modes", c.val_modes},
         {"group_tag", c.group_tag}};
  return json{{"model", ModelToJson(c.model)}, {"train", t}}.dump(2);
}

void TrainConfig::Validate() const {
  model.Validate();
  auto check = [](bool ok, const std::string& field, const std::string& why) {
    if (!ok) throw Error("train config: " + field + ": " + why);
  };
  check(world_steps >= 0 && level1_steps >= 0 && levelk_steps >= 0, "*_steps", "must be >= 0");
  check(k_train >= 1 && k_train <= kMaxLevels, "k_train", "must be in 1..5");
  check(std::isfinite(p), "p", "must be finite");
  check(lambda_ego >= 0 && lambda_other >= 0 && lambda_level0 >= 0, "lambda_*", "must be >= 0");
  check(teacher_forcing >= 0 && teacher_forcing <= 1, "teacher_forcing", "must be in [0, 1]");
  check(hypothesis_steps >= 1, "hypothesis_steps", "must be >= 1");
  check(batch_size >= 1, "batch_size", "must be >= 1");
  check(lr > 0 && world_lr > 0, "lr", "must be positive");
  check(weight_decay >= 0, "weight_decay", "must be >= 0");
  check(grad_clip >= 0, "grad_clip", "must be >= 0 (0 = off)");
  check(warmup_steps >= 0, "warmup_steps", "must be >= 0");
  check(threads >= 1, "threads", "must be >= 1");
  check(log_every >= 1, "log_every", "must be >= 1");
  check(checkpoint_every >= 0 && val_every >= 0 && val_scenes >= 0, "checkpoint_every/val_every/val_scenes",
        "must be >= 0");
  check(val_modes >= 1, "val_modes", "must be >= 1");
}

}  // namespace rewam::model

namespace rewam::model {

void DistributedOptions::Validate() const {
  auto check = [](bool ok, const std::string& field, const std::string& why) {
    if (!ok) throw Error("distributed training: " + field + ": " + why);
  };
  check(world_size >= 1, "world size (WORLD_SIZE, --world-size)", "must be >= 1");
  check(rank >= 0 && rank < world_size, "rank (RANK, --rank)",
        "must be in 0.." + std::to_string(world_size - 1) + " for a world size of " + std::to_string(world_size));
  check(local_rank >= 0, "local rank (LOCAL_RANK, --local-rank)", "must be >= 0");
  check(master_port >= 1 && master_port <= 65535, "master port (MASTER_PORT, --master-port)", "must be in 1..65535");
  check(world_size == 1 || !master_addr.empty(), "master address (MASTER_ADDR, --master-addr)", "must not be empty");
  check(std::isfinite(timeout_seconds) && timeout_seconds > 0 && timeout_seconds <= 86400,
        "timeout (--dist-timeout)", "must be in (0, 86400] seconds");
}

}  // namespace rewam::model
