// Internal: the batched training evaluation of the two Action DiTs (Trainer's flow-matching loss and its
// detached level k-1 hypotheses), with gradients.
//
// It computes the maths of ActionDitImpl / DitBlockImpl (net.cc, the reference, which Trainer can still use:
// Trainer::LossForTest) with fewer, larger operators, for S scenes of one joint mode each:
// - participant-major rows [P, S, T, d]: the ego's S * T rows come first and are contiguous, so every
//   element-wise step (adaLN, residuals, GELU) runs once for both DiT stacks, and each linear layer is one
//   autograd operator (RoleLinear: two matrix products into one output, ego rows with the Ego DiT's
//   weights, the rest with the Other DiT's; its backward is the matching four products);
// - fused Q/K/V of the self-attention, fused K/V of the world and cross-agent attentions;
// - the three attentions (temporal self-attention over T, world cross-attention over L_v, masked
//   cross-agent over P) as one autograd operator each (SetAttention: per set and head
//   softmax(s Q K^T + mask) V and its exact backward, on the tensors' memory), instead of broadcast
//   products or libtorch's per-matrix bmm; adaLN (layer norm and modulation) and GELU as one operator each;
// - everything that depends only on the batch (world keys and values, the state embedding, the fused
//   weights) once per loss evaluation and shared by every level and flow-matching term (their gradients add
//   up in one backward); the strategy tokens' keys and values once per level.
#pragma once

#include <vector>

#include "net.h"

namespace rewam::model::detail {

// Multi-head attention of B independent small sets, differentiable in q, k and v:
//   out[b] = concat_h softmax(scale * Q_bh K_ch^T + mask[c]) V_ch,  c = key_set[b] (b if key_set is empty),
// q [B, Nq, d], k, v [Bk, Nk, d] (dense last dimension, any row and batch strides), key_set [B] int64 or
// empty, mask [Bk, Nk] additive (contiguous, no gradient) or empty; heads are channel blocks of d / heads.
// Returns [B, Nq, d].
[[nodiscard]] torch::Tensor SetAttention(const torch::Tensor& q, const torch::Tensor& k,
                                         const torch::Tensor& v, const torch::Tensor& key_set,
                                         const torch::Tensor& mask, int64_t heads, double scale);

// Rows [0, ego_rows) of x [R, in] through (w_ego, b_ego), the rest through (w_other, b_other) (nn::Linear
// layout [out, in]), one output [R, out]; differentiable in every tensor argument.
[[nodiscard]] torch::Tensor RoleLinear(const torch::Tensor& x, int64_t ego_rows, const torch::Tensor& w_ego,
                                       const torch::Tensor& b_ego, const torch::Tensor& w_other,
                                       const torch::Tensor& b_other);

// WorldEncoderImpl::forward (tokens [S, L_v, d] and validity [S, L_v]) with fused Q/K/V, SetAttention and the
// GELU operator; the same maths to float rounding, used by training (Model::Plan keeps the module's forward).
[[nodiscard]] std::pair<torch::Tensor, torch::Tensor> TrainWorldTokens(WorldEncoderImpl& world,
                                                                       const Batch& b);

class TrainDits {
 public:
  // World tokens [S, L, d] and validity [S, L] (bool); participant states [S, P, kStateDim]. Parameters are
  // read (with their autograd graph) at construction; the net must outlive this object.
  TrainDits(NetImpl& net, const torch::Tensor& tokens, const torch::Tensor& valid,
            const torch::Tensor& state);

  struct Level {
    std::vector<torch::Tensor> k, v;  // per block [P * S, P, d] (query-participant-major sets, views)
    torch::Tensor mask;               // [P * S, P] additive
    torch::Tensor any;                // [P, S, 1, 1]: 1 when the participant has a visible key
    torch::Tensor offset;             // [P * S, d] level embedding added to the conditioning, or undefined
  };
  // Cross-agent keys and values of a Strategy (z [S, P, P, d], scene-major as StrategyEncoder makes it).
  [[nodiscard]] Level PrepareLevel(const Strategy& s) const;

  // x [S, P, T, 3] normalised noisy actions, r [S, P] -> velocity [S, P, T, 3] (as NetImpl::Velocity; level
  // null: no cross-agent attention).
  [[nodiscard]] torch::Tensor Velocity(const torch::Tensor& x, const torch::Tensor& r,
                                       const Level* level) const;
  // As NetImpl::Sample from r = 1.
  [[nodiscard]] torch::Tensor Sample(const torch::Tensor& noise, int steps, Solver solver,
                                     const Level* level) const;

  struct Role {  // one linear layer of both DiTs
    torch::Tensor we, be, wo, bo;
  };

 private:
  [[nodiscard]] torch::Tensor Lin(const torch::Tensor& x, int64_t ego_rows, const Role& w) const {
    return RoleLinear(x, ego_rows, w.we, w.be, w.wo, w.bo);
  }
  int64_t S_, P_, T_, d_, heads_;
  double scale_;
  std::vector<Role> qkv_, self_o_, world_q_, world_o_, agent_q_, agent_kv_, agent_o_, ffn1_, ffn2_, ada_;
  Role in_, time1_, time2_, final_ada_, out_;
  torch::Tensor pos_;        // [P, 1, T, d]
  const ActionDitImpl *ego_dit_, *other_dit_;  // for their level embeddings (ActionDitImpl::LevelOffset)
  torch::Tensor state_emb_;  // [P * S, d]
  std::vector<torch::Tensor> world_k_,
      world_v_;               // per block [2 S, L, d]: ego DiT's keys, then the Other DiT's
  torch::Tensor world_mask_;  // [2 S, L]
  torch::Tensor world_set_;   // [P * S]: set (p, s) -> s (ego) or S + s (others)
};

}  // namespace rewam::model::detail
