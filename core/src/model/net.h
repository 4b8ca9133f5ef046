// Internal: the libtorch modules of the ReWAM model (see rewam/core/model.h for the maths). Only core/src/model/*.cc
// include this header, so libtorch never reaches the rest of the project.
#pragma once

#include <torch/torch.h>

#include <mutex>
#include <string>
#include <vector>

#include "rewam/core/model.h"

namespace rewam::model::detail {

inline constexpr int kStrategyInputDim = (kFutureSteps + 1) * 4 + 2 + 5;  // 43
inline constexpr float kMaskedLogit = -1e9f;

// S scenes as tensors (float32). P participants, L lane chunks.
struct Batch {
  torch::Tensor valid;          // [S,P]
  torch::Tensor history;        // [S,P,H*7]
  torch::Tensor state;          // [S,P,kStateDim]
  torch::Tensor current;        // [S,P,3]
  torch::Tensor size;           // [S,P,2]
  torch::Tensor type;           // [S,P,5]
  torch::Tensor lanes;          // [S,L,np,7]
  torch::Tensor lane_valid;     // [S,L]
  torch::Tensor command;        // [S,3]
  torch::Tensor future;         // [S,P,T,3] own frame, unnormalised
  torch::Tensor future_valid;   // [S,P,T]
  torch::Tensor rear_to_center; // [S]

  [[nodiscard]] int64_t Scenes() const { return valid.size(0); }
  [[nodiscard]] Batch Index(const torch::Tensor& idx) const;
  // Every scene repeated `m` times consecutively (scene-major joint modes: g = s * m + mode).
  [[nodiscard]] Batch Repeat(int64_t m) const;
};
[[nodiscard]] Batch MakeBatch(const std::vector<const SceneFeatures*>& scenes, const ModelConfig& config);

// Multi-head attention with separately callable projections (so keys and values can be cached).
struct AttentionImpl : torch::nn::Module {
  AttentionImpl(int d, int heads);
  // [..., N, d] -> [..., h, N, dh]
  [[nodiscard]] torch::Tensor Split(const torch::Tensor& x) const;
  [[nodiscard]] torch::Tensor Query(const torch::Tensor& x) { return Split(q->forward(x)); }
  [[nodiscard]] torch::Tensor Key(const torch::Tensor& x) { return Split(k->forward(x)); }
  [[nodiscard]] torch::Tensor Value(const torch::Tensor& x) { return Split(v->forward(x)); }
  // softmax(q k^T / sqrt(dh) + mask_add) v, heads merged and projected: [..., h, Nq, dh] -> [..., Nq, d].
  [[nodiscard]] torch::Tensor Attend(const torch::Tensor& qh, const torch::Tensor& kh, const torch::Tensor& vh,
                                     const torch::Tensor& mask_add);
  int d_, heads_;
  torch::nn::Linear q{nullptr}, k{nullptr}, v{nullptr}, o{nullptr};
};
TORCH_MODULE(Attention);

struct KeyValue {
  torch::Tensor k, v;  // [S,h,L,dh]
};

// World context shared by every branch, mode, level and flow step of one call.
struct WorldContext {
  torch::Tensor tokens;    // [S,L,d]
  torch::Tensor mask_add;  // [S,1,1,L] (0 valid, kMaskedLogit padded)
  std::vector<KeyValue> ego_kv, other_kv;  // per DiT block
};

// Strategy tokens of level k-1 for every (query i, key j) pair and the cross-agent mask.
struct Strategy {
  torch::Tensor z;         // [G,P,P,d]
  torch::Tensor mask_add;  // [G,P,1,1,P]
  torch::Tensor any;       // [G,P,1,1]: 1 when participant i has at least one visible key
  int level = 1;           // the level k (1..kMaxLevels) that responds to these strategies
};

struct DitBlockImpl : torch::nn::Module {
  DitBlockImpl(int d, int heads, int ffn_mult);
  // h [G,Pq,T,d], c [G,Pq,d]; world kv [S,h,L,dh]; strategy slices for the queries (or undefined z).
  torch::Tensor forward(torch::Tensor h, const torch::Tensor& c, const KeyValue& kv, const torch::Tensor& world_mask,
                        const torch::Tensor& z, const torch::Tensor& z_mask, const torch::Tensor& z_any);
  int d_;
  torch::nn::LayerNorm ln1{nullptr}, ln2{nullptr}, ln3{nullptr}, ln4{nullptr};
  Attention self_attn{nullptr}, world_attn{nullptr}, agent_attn{nullptr};
  torch::nn::Sequential ffn{nullptr};
  torch::nn::Linear ada{nullptr};  // c -> 12 d (shift, scale, gate) x 4, zero-initialised
};
TORCH_MODULE(DitBlock);

struct ActionDitImpl : torch::nn::Module {
  ActionDitImpl(int d, int heads, int blocks, int ffn_mult, bool level_embedding);
  [[nodiscard]] std::vector<KeyValue> WorldKeyValues(const torch::Tensor& tokens);
  // x [G,Pq,T,3], r [G,Pq], state [G,Pq,kStateDim] -> velocity [G,Pq,T,3]. Strategy tensors sliced to the queries
  // (z [G,Pq,P,d]) or undefined for level 0; `level` is the responding level (used with the level embedding).
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& r, const torch::Tensor& state,
                        const std::vector<KeyValue>& kv, const torch::Tensor& world_mask, const torch::Tensor& z,
                        const torch::Tensor& z_mask, const torch::Tensor& z_any, int level);
  // The conditioning offset of level k [d] (zeros without the embedding or at level 0).
  [[nodiscard]] torch::Tensor LevelOffset(int level) const;
  int d_;
  torch::nn::Linear in{nullptr};
  torch::Tensor pos;
  torch::nn::Sequential time_mlp{nullptr}, state_mlp{nullptr};
  torch::nn::ModuleList blocks{nullptr};
  torch::nn::LayerNorm final_ln{nullptr};
  torch::nn::Linear final_ada{nullptr}, out{nullptr};
  torch::Tensor level_emb;  // [kMaxLevels, d], row k-1 for level k; undefined without the embedding
};
TORCH_MODULE(ActionDit);

struct EncoderLayerImpl : torch::nn::Module {
  EncoderLayerImpl(int d, int heads, int ffn_mult);
  torch::Tensor forward(torch::Tensor x, const torch::Tensor& mask_add);
  torch::nn::LayerNorm ln1{nullptr}, ln2{nullptr};
  Attention attn{nullptr};
  torch::nn::Sequential ffn{nullptr};
};
TORCH_MODULE(EncoderLayer);

struct WorldEncoderImpl : torch::nn::Module {
  explicit WorldEncoderImpl(const ModelConfig& config);
  // tokens [S,L_v,d] (lanes, participants, command) and validity [S,L_v] (bool).
  std::pair<torch::Tensor, torch::Tensor> forward(const Batch& b);
  // Future-world pretraining head: normalised own-frame futures of every participant [S,P,T,3].
  torch::Tensor Forecast(const torch::Tensor& tokens);
  int lanes_, participants_;
  torch::nn::Sequential lane_point{nullptr}, lane_out{nullptr}, agent_mlp{nullptr}, forecast{nullptr};
  torch::nn::Linear command{nullptr};
  torch::Tensor kind;  // [3,d] learned token-kind embeddings
  torch::nn::ModuleList layers{nullptr};
  torch::nn::LayerNorm final_ln{nullptr};
};
TORCH_MODULE(WorldEncoder);

struct StrategyEncoderImpl : torch::nn::Module {
  explicit StrategyEncoderImpl(int d);
  // traj [G,P,T,3] scene frame; current [G,P,3]; size [G,P,2]; type [G,P,5]; valid [G,P] -> Strategy.
  Strategy forward(const torch::Tensor& traj, const torch::Tensor& current, const torch::Tensor& size,
                   const torch::Tensor& type, const torch::Tensor& valid);
  torch::nn::Sequential mlp{nullptr};
};
TORCH_MODULE(StrategyEncoder);

struct NetImpl : torch::nn::Module {
  explicit NetImpl(const ModelConfig& config);
  ModelConfig config;
  WorldEncoder world{nullptr};
  ActionDit ego{nullptr}, other{nullptr};
  StrategyEncoder strategy{nullptr};
  torch::Tensor action_mean, action_std;  // buffers [2,T,3]: role 0 ego, 1 other

  // Per-participant normalisation [P,T,3].
  [[nodiscard]] std::pair<torch::Tensor, torch::Tensor> RoleStats() const;
  [[nodiscard]] torch::Tensor Normalise(const torch::Tensor& local) const;    // [G,P,T,3]
  [[nodiscard]] torch::Tensor Denormalise(const torch::Tensor& x) const;      // [G,P,T,3]
  [[nodiscard]] WorldContext Encode(const Batch& b);
  [[nodiscard]] WorldContext FromTokens(const torch::Tensor& tokens, const torch::Tensor& valid);
  // Velocity of every participant: x [G,P,T,3], r [G,P]; bg is the batch repeated to G rows; s may be null.
  torch::Tensor Velocity(const WorldContext& w, const Batch& bg, const torch::Tensor& x, const torch::Tensor& r,
                         const Strategy* s);
  // Integrates from `noise` at r = r_start (1: pure noise) to r = 0 with `steps` fixed steps.
  torch::Tensor Sample(const WorldContext& w, const Batch& bg, const torch::Tensor& noise, int steps, Solver solver,
                       const Strategy* s, double r_start = 1.0);
  [[nodiscard]] Strategy MakeStrategy(const Batch& bg, const torch::Tensor& x_norm);
  [[nodiscard]] Strategy MakeStrategyFromScene(const Batch& bg, const torch::Tensor& scene_poses);
};
TORCH_MODULE(Net);

// Sinusoidal embedding of the flow time r in [0, 1] (64 channels), as DiT's timestep embedding: [...] -> [..., 64].
[[nodiscard]] torch::Tensor TimeFeatures(const torch::Tensor& r);
// Own-frame poses [G,P,T,3] -> scene frame, given current poses [G,P,3].
[[nodiscard]] torch::Tensor LocalToScene(const torch::Tensor& local, const torch::Tensor& current);
[[nodiscard]] torch::Tensor ToTensor(const Eigen::MatrixXf& m);
[[nodiscard]] Eigen::MatrixXf ToEigen(const torch::Tensor& t);  // 2-D float
[[nodiscard]] torch::Tensor ConfigBytes(const std::string& text);
[[nodiscard]] std::string BytesToString(const torch::Tensor& t);
// A lock that serialises BLAS work across threads when the loaded OpenBLAS is single-threaded and so not
// thread-safe (model.cc has the reasons); an empty lock otherwise.
[[nodiscard]] std::unique_lock<std::mutex> SerialiseBlasIfNeeded();
// The first line of an exception message (torch appends backtraces).
[[nodiscard]] inline std::string FirstLine(const std::string& s) { return s.substr(0, s.find('\n')); }

}  // namespace rewam::model::detail

namespace rewam::model {
struct Model::Impl {
  // The net is put in eval mode once here; Plan and the other const methods never change the module state.
  explicit Impl(const ModelConfig& c) : config(c), net(c) { net->eval(); }
  ModelConfig config;
  detail::Net net;
};
// The model's part of a checkpoint archive (weights, buffers, format version, config).
void WriteModelArchive(const Model& model, torch::serialize::OutputArchive& archive);
[[nodiscard]] Model ReadModelArchive(torch::serialize::InputArchive& archive, const std::string& path);
// archive.load_from(path) after checking that the file is an intact zip archive (every entry's CRC); a damaged or
// unreadable file is an Error "cannot read WHAT 'PATH': ...".
void LoadArchive(torch::serialize::InputArchive& archive, const std::string& path, const std::string& what);
}  // namespace rewam::model
