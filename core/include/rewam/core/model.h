// rewam/core/model.h: the ReWAM level-k generative model (spec rewam-model.md, paper section 2).
//
// Participants P = {ego, agent 1..N}, N = ModelConfig::max_agents (<= kMaxModelAgents), slot 0 is the ego, padded
// slots are masked. Every participant's action is T = 8 poses (x, y, heading) at t = 0.5..4.0 s, expressed in that
// participant's own frame at t = 0 (its current pose) and normalised per role, step and channel with training-set
// statistics: x0 = (local - mean) / std. Outputs are mapped back to the scene frame (ego rear axle at t = 0).
//
// World model: W_t = f_WM(map, agent histories, command) in R^{L_v x d}, a vectorised transformer encoder over lane
// chunks, participant histories and a command token, pretrained to forecast every participant's future (no action
// conditioning) and then frozen. W_t may also be supplied from outside (Plan's world_tokens).
//
// Action DiTs (ego theta_e, one shared other theta_o). Block l on the T action tokens H_i of participant i, each step
// pre-norm, residual and adaLN-Zero modulated by c_i = Emb(r) + MLP(s_t^i):
//   H += g1 * SelfAttn(mod1(LN H));  H += g2 * CrossAttn(mod2(LN H), W_t);
//   H += g3 * softmax(Q K(Z^{k-1})^T / sqrt(d_h) + M_i) V(Z^{k-1})   (zero when every key of i is masked);
//   H += g4 * FFN(mod4(LN H)),
// M_i masks padded participants and i itself. Strategy encoder: Z_{i<-j} = MLP(tau_j^{k-1} and s_t^j expressed in
// participant i's frame at t = 0): each querying participant sees the others relative to itself, so the shared Other
// DiT is invariant to where an agent stands in the scene frame (a pair token per (i, j), P x P per joint mode).
//
// Flow matching (paper eqs. 13-17): x_r = (1 - r) x0 + r eps, u = eps - x0, L = ||v(x_r, r | W, s, Z) - u||^2;
//   L_flow = sum_{k=1..K} alpha_k (lambda_ego L_ego^k + lambda_other L_other^k), alpha_k = k^p / sum_l l^p,
//   L_other = sum_i m_i L_i / sum_i m_i, plus (an extension, 0 reproduces the paper) lambda_level0 times the same
//   term at level 0, so that level 0 (cross-agent attention off) is itself a trained non-strategic hypothesis.
// Sampling integrates dx/dr = v from r = 1 to 0 with fixed Euler or Heun steps; level k's joint mode m reuses mode
// m's initial noise, so levels differ only through the interaction. Seeds fix every random choice.
//
// libtorch stays inside core/src/model/; this header uses only standard and Eigen types (pimpl).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "rewam/core/geometry.h"
#include "rewam/core/scene.h"

namespace rewam::model {

inline constexpr int kModelFormatVersion = 1;
inline constexpr int kHistoryFrames = 4;   // t = -1.5, -1.0, -0.5, 0
inline constexpr int kFutureSteps = 8;     // t = 0.5 .. 4.0
inline constexpr int kActionDim = 3;       // x, y, heading
inline constexpr int kHistoryDim = 7;      // per frame: x, y, cos h, sin h, vx, vy, present (scene frame, scaled)
inline constexpr int kStateDim = 33;       // participant state s_t^i, see ExtractFeatures
inline constexpr int kLanePointDim = 7;    // x, y, cos h, sin h, on route, in intersection, speed limit
inline constexpr int kMaxLevels = 5;

enum class Solver { kEuler, kHeun };
[[nodiscard]] const char* ToString(Solver solver);
[[nodiscard]] Solver ParseSolver(const std::string& name, const std::string& what = "solver");

struct ModelConfig {
  int d_model = 64;        // token width d (= d_v of the world tokens)
  int heads = 4;
  int dit_blocks = 2;      // blocks per Action DiT
  int world_blocks = 2;    // world-encoder transformer layers
  int ffn_mult = 4;
  int max_agents = kMaxModelAgents;
  int max_lane_chunks = 32;   // lane tokens; L_v = max_lane_chunks + 1 + max_agents + 1 (command)
  int lane_points = 8;        // points per lane chunk
  double lane_chunk_length = 20.0;  // m
  double map_radius = 60.0;         // m, lane chunks nearer than this
  double agent_radius = 80.0;       // m, agents nearer than this at t = 0
  int levels = 4;          // K used by Plan (0..5)
  int modes = 8;           // M joint modes
  int flow_steps = 4;      // S at the last level
  int intermediate_flow_steps = 0;  // S at levels < K; 0 = flow_steps
  Solver solver = Solver::kEuler;
  // A learned embedding of the level k >= 1 added to both Action DiTs' conditioning (next to the flow time and the
  // participant state), so the shared DiTs can answer level k-1's strategies differently at each level. Rows
  // 1..kMaxLevels, zero-initialised: a net with it starts as the same function as one without. Model files written
  // without the key build the net without the embedding.
  bool level_embedding = false;

  // Throws rewam::Error naming the field when a value is out of range.
  void Validate() const;
  [[nodiscard]] int NumParticipants() const { return 1 + max_agents; }
  [[nodiscard]] int NumWorldTokens() const { return max_lane_chunks + NumParticipants() + 1; }
};

// One scene as model inputs. Rows are participants (0 = ego), padded rows are zero with valid = 0.
// Inputs use fixed physical scales (positions / 50 m, speeds / 10 m/s, ...); only the actions use data statistics.
struct SceneFeatures {
  std::vector<std::string> ids;   // "ego", then agent ids; "" for padded slots
  Eigen::VectorXf valid;          // P
  Eigen::MatrixXf history;        // P x (kHistoryFrames * kHistoryDim), scene frame
  Eigen::MatrixXf state;          // P x kStateDim (own-frame history, speed, size, type, scene pose, command)
  Eigen::MatrixXf current;        // P x 3: pose at t = 0 in the scene frame (ego rear axle, agent box centre)
  Eigen::MatrixXf size;           // P x 2: box length, width
  Eigen::MatrixXf type;           // P x 5: vehicle, pedestrian, bicycle, static, is-ego
  Eigen::MatrixXf lanes;          // max_lane_chunks x (lane_points * kLanePointDim)
  Eigen::VectorXf lane_valid;     // max_lane_chunks
  Eigen::Vector3f command = Eigen::Vector3f::Zero();  // one-hot left, straight, right
  Eigen::MatrixXf future;         // P x (T * 3): logged future in the participant's own frame (unnormalised)
  Eigen::MatrixXf future_valid;   // P x T: 1 where the logged future covers the step
  float ego_rear_axle_to_center = 1.461f;
};

// Feature extraction (the model's data contract): ego first, then the first config.max_agents agents of
// scene.agents (nearest first) present at t = 0 within agent_radius; lane centrelines cut into chunks of
// lane_chunk_length, resampled to lane_points points, the nearest max_lane_chunks within map_radius.
[[nodiscard]] SceneFeatures ExtractFeatures(const Scene& scene, const ModelConfig& config);

// alpha_k = k^p / sum_{l=1..K} l^p, k = 1..K (paper eq. 17). Throws rewam::Error for K < 1 or non-finite p.
[[nodiscard]] std::vector<double> LevelWeights(int k_train, double p);

struct PlanOptions {
  int levels = -1;      // -1: config
  int modes = -1;
  int flow_steps = -1;
  int intermediate_flow_steps = -1;
  int solver = -1;      // -1: config, else static_cast<int>(Solver)
  std::uint64_t seed = 0;
  bool interaction = true;   // false: every level without cross-agent attention (ablation)
  const Eigen::MatrixXf* world_tokens = nullptr;  // L_v x d from outside instead of the world encoder
  // Truncated schedule (off at 0): every level k >= 1 starts from level k-1's sample re-noised at flow time r0,
  // x = (1 - r0) x^(k-1) + r0 eps_m (eps_m: mode m's initial noise), and integrates r0 -> 0 with that level's steps
  // (so its step size is r0 / steps). Level 0 always starts from noise at r = 1. Must be 0 or in (0, 1).
  double truncate_at = 0.0;
  // Scale of the initial Gaussian noise, eps = noise_scale * N(0, I), in (0, 1]. Below 1 the samples move towards the
  // modes of the learned distribution (the truncation trick of generative models): fewer implausible samples, less
  // spread between the M modes. 1 samples the distribution as trained.
  double noise_scale = 1.0;
  // true: evaluate the DiTs op by op as in training (net.cc) instead of the fused inference path (fast.h); the two
  // agree to about 1e-5 (tests), the reference path is slower. For tests and benchmarks.
  bool reference_path = false;
  // Diagnostic (the value of perfect information about the others' strategies): every level k >= 1 is conditioned
  // on the logged futures (SceneFeatures::future) of the participants whose logged future covers all 8 steps
  // instead of their level k-1 samples; the others keep their samples. Changes nothing for scenes without
  // logged futures.
  bool oracle_strategies = false;
};

struct LevelPrediction {
  // poses[m][i][t]: mode m, participant i, step t (scene frame; ego rear axle, agents box centre).
  std::vector<std::vector<std::vector<Pose2>>> poses;
};

struct PlanResult {
  std::vector<std::string> ids;
  std::vector<bool> valid;
  std::vector<LevelPrediction> levels;   // levels 0..K
  double world_ms = 0.0;                 // world encoding and the per-call weight folding (fast path) or K/V cache
  std::vector<double> level_ms;          // per level (strategy tokens and their folding included)
  double world_cpu_ms = 0.0;             // the same stages in CPU time of the calling thread
  std::vector<double> level_cpu_ms;
};

// One velocity evaluation of the Action DiTs for a single joint mode (tests, ablations).
struct VelocityQuery {
  Eigen::MatrixXf x;             // P x (T*3) normalised noisy actions
  float r = 0.5f;
  Eigen::MatrixXf strategy;      // P x (T*3) level k-1 poses in the scene frame (x, y, heading)
  bool interaction = true;       // false: level 0
};

// Validation metrics of one level (metres; rates in [0, 1]).
struct LevelMetrics {
  int level = 0;
  int scenes = 0;
  double ego_ade = 0, ego_fde = 0, ego_min_ade = 0;
  double agent_ade = 0, agent_fde = 0, agent_min_ade = 0;
  double collision_rate = 0;      // share of (scene, mode) with two predicted boxes overlapping
  int agent_count = 0;
};
struct EvalReport {
  std::map<std::string, std::vector<LevelMetrics>> groups;  // "all" and each value of the group tag
  std::map<std::string, int> group_scenes;
};

class Model {
 public:
  explicit Model(const ModelConfig& config, std::uint64_t seed = 0);
  ~Model();
  Model(Model&&) noexcept;
  Model& operator=(Model&&) noexcept;

  [[nodiscard]] static Model Load(const std::string& path);
  // Writes the model (config, normalisation statistics, weights, format version) atomically.
  void Save(const std::string& path) const;

  [[nodiscard]] const ModelConfig& Config() const;
  // Thread safety: Plan, WorldTokens, Velocity, Config, FlatParameters, ParameterCount and Save only read the model
  // and may run concurrently from any number of threads on one Model (every per-call tensor is local to the call;
  // the intra-op thread count is the process-wide SetThreads). Load, the constructor, FitNormalisation,
  // RandomizeParameters, a Trainer step and moving the Model write it and must not overlap any other call.
  [[nodiscard]] PlanResult Plan(const Scene& scene, const PlanOptions& options = {}) const;
  [[nodiscard]] PlanResult Plan(const SceneFeatures& features, const PlanOptions& options = {}) const;
  // World tokens of the encoder (L_v x d) for a scene; padded tokens are zero rows.
  [[nodiscard]] Eigen::MatrixXf WorldTokens(const SceneFeatures& features) const;
  [[nodiscard]] Eigen::MatrixXf Velocity(const SceneFeatures& features, const VelocityQuery& query) const;
  // Sets the action normalisation statistics from training scenes (valid steps only).
  void FitNormalisation(const std::vector<SceneFeatures>& scenes);
  // Every parameter and buffer, flattened in registration order (for exact comparisons).
  [[nodiscard]] std::vector<float> FlatParameters() const;
  [[nodiscard]] std::int64_t ParameterCount() const;
  // Overwrites every parameter with N(0, scale^2) draws (seeded). A fresh model's adaLN-Zero gates make its
  // velocity identically zero; tests of masking and sharing need a model whose every path is live.
  void RandomizeParameters(std::uint64_t seed, float scale = 0.2f);

  struct Impl;
  [[nodiscard]] Impl& impl() const { return *impl_; }

 private:
  explicit Model(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// Evaluates predictions per level against the logged futures (ADE/FDE over 8 steps, mean over modes; minADE over
// modes; collision rate between predicted boxes of the same mode). Groups: "all"; the interaction-intensity group
// (provenance.tags[group_tag] when present, else ScoreInteraction's group, interaction.h); "family:<name>".
[[nodiscard]] EvalReport Evaluate(const Model& model, const std::vector<Scene>& scenes, const PlanOptions& options,
                                  const std::string& group_tag = "interaction");
[[nodiscard]] std::string FormatReport(const EvalReport& report);

// ---- training -----------------------------------------------------------------------------------------------
struct TrainConfig {
  ModelConfig model;
  int world_steps = 300;    // stage (a): world encoder pretraining
  int level1_steps = 300;   // stage (b): K_train = 1
  int levelk_steps = 300;   // stage (c): K_train = k_train, initialised from (b)
  int k_train = 3;
  double p = 1.0;
  double lambda_ego = 1.0;
  double lambda_other = 0.5;
  double lambda_level0 = 0.5;
  double teacher_forcing = 0.0;  // probability that Z^{k-1} comes from the demonstrations instead of samples
  int hypothesis_steps = 2;      // Euler steps of the detached level k-1 samples during training
  int batch_size = 16;
  double lr = 1e-3;
  double world_lr = 1e-3;
  double weight_decay = 1e-4;
  double grad_clip = 1.0;
  int warmup_steps = 20;
  int threads = 2;
  std::uint64_t seed = 0;
  int log_every = 10;
  int checkpoint_every = 100;
  int val_every = 0;     // 0: only at the end of each stage
  int val_scenes = 64;   // validation scenes used during training (0 = all)
  int val_modes = 4;
  std::string group_tag = "interaction";

  void Validate() const;
};
// The JSON config format (docs/model-config.md): {"model": {...ModelConfig fields...}, "train": {...}}; unknown
// keys are errors.
[[nodiscard]] TrainConfig ParseTrainConfig(const std::string& json_text, const std::string& where = "config");
[[nodiscard]] std::string TrainConfigToJson(const TrainConfig& config);
[[nodiscard]] std::string ModelConfigToJson(const ModelConfig& config);
[[nodiscard]] ModelConfig ModelConfigFromJson(const std::string& json_text, const std::string& where = "model");

struct TrainProgress {
  std::string stage;   // "world", "level1", "levelk"
  int step = 0, total = 0;
  double loss = 0.0, samples_per_second = 0.0, eta_seconds = 0.0, lr = 0.0;
  // Parameters the stage trains, i.e. the floats each rank's gradient all-reduce carries per step.
  std::int64_t trained_parameters = 0;
};

// One rank of a data-parallel training group (the torchrun conventions MASTER_ADDR, MASTER_PORT, WORLD_SIZE,
// RANK, LOCAL_RANK). world_size 1 is single-process training (no group, nothing is connected).
struct DistributedOptions {
  std::string master_addr = "127.0.0.1";
  int master_port = 29500;
  int world_size = 1;
  int rank = 0;
  int local_rank = 0;
  double timeout_seconds = 600;  // rendezvous and every collective: a peer silent for longer is an error

  // Throws rewam::Error naming the field when a value is out of range.
  void Validate() const;
};

// Staged training with resumable checkpoints. A checkpoint holds the model file's content plus the stage, step,
// optimizer state, train config and the training RNG state; resuming continues where it stopped.
//
// Batches: each stage walks epochs of the training set; epoch e of a stage is a permutation of the scenes seeded
// by (seed, stage, e) and is cut into floor(n / B) global batches of B = min(batch_size, n) scenes (the remainder
// is dropped for that epoch). Data parallel (world_size W > 1): rank r takes the slice [r B / W, (r + 1) B / W)
// of every global batch, and draws its random numbers as slices of the global batch's draws, so the W ranks
// together compute the single-process step on the same global batch: each rank's loss is its share of the
// global-batch loss (its masked sums over the global masks' totals), the gradients are summed over the ranks by
// c10d (Gloo) all-reduce, and clipping and AdamW then run identically on every rank. The result equals the
// single-process run up to the order of floating-point sums. Only rank 0 logs, validates and writes
// checkpoints; every rank must be given the same training scenes and the same checkpoint (checked at the
// first step).
class Trainer {
 public:
  Trainer(const TrainConfig& config, std::vector<SceneFeatures> train, const DistributedOptions& dist = {});
  ~Trainer();
  Trainer(Trainer&&) noexcept;
  Trainer& operator=(Trainer&&) noexcept;
  [[nodiscard]] static Trainer Resume(const std::string& checkpoint, std::vector<SceneFeatures> train,
                                      const DistributedOptions& dist = {});
  // Fine-tuning: copies every parameter and buffer of `from` into the net being trained, matched by name (the
  // normalisation buffers included, so they replace the ones fitted on the training scenes). A parameter of this
  // net that `from` lacks keeps its initial value and is returned by name (e.g. the level embedding added to a
  // model trained without it); a parameter of `from` that this net lacks, or a shape that differs, is an Error.
  // Call before Run (on every rank, with the same file).
  std::vector<std::string> InitialiseFrom(const Model& from);

  // Runs the remaining schedule. `progress` every log_every steps, `validate` at the end of stages (and every
  // val_every steps), `checkpoint_path` written every checkpoint_every steps and at stage ends ("" = never).
  void Run(const std::function<void(const TrainProgress&)>& progress,
           const std::function<void(const std::string& stage, const Model&)>& validate,
           const std::string& checkpoint_path);
  // One optimisation step of `stage` with K_train = k_train; returns the loss (tests).
  double Step(const std::string& stage, int k_train);
  // The loss of the batch that the next Step(stage, k_train) would draw, without an optimisation step, evaluated
  // by the batched training path or (reference = true) op by op with the modules that Velocity uses; when
  // `gradients` is given, the gradient of every parameter the stage trains, flattened in Step's order. The training
  // RNG is restored, so the two paths see the same batch and random draws. In a group (every rank calls it) the
  // loss and gradients are the global batch's, all-reduced as in Step (tests).
  double LossForTest(const std::string& stage, int k_train, bool reference,
                     std::vector<float>* gradients = nullptr);
  // Step with, optionally, the op-by-op loss (reference_loss) and libtorch's clip_grad_norm_ and
  // torch::optim::AdamW::step (reference_optimizer) in place of the batched loss and the fused update (tests).
  double StepForTest(const std::string& stage, int k_train, bool reference_loss, bool reference_optimizer);
  void SaveCheckpoint(const std::string& path) const;
  [[nodiscard]] const Model& model() const;
  [[nodiscard]] Model& mutable_model();
  [[nodiscard]] std::string stage() const;
  [[nodiscard]] int step() const;
  [[nodiscard]] int rank() const;
  [[nodiscard]] int world_size() const;

 private:
  struct State;
  std::unique_ptr<State> state_;
};

// at::set_num_threads: the intra-op threads of every model call in this process.
void SetThreads(int threads);

// Reads an L_v x d tensor written by WriteWorldTokens (a torch-serialized float tensor).
[[nodiscard]] Eigen::MatrixXf ReadWorldTokens(const std::string& path);
void WriteWorldTokens(const std::string& path, const Eigen::MatrixXf& tokens);

}  // namespace rewam::model
