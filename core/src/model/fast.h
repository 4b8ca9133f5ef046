// Internal: the inference-only fast evaluation of the two Action DiTs for one planning call (Model::Plan).
//
// It computes the maths of ActionDitImpl / DitBlockImpl (net.cc: the reference path, still used by training,
// Model::Velocity and PlanOptions::reference_path) to float rounding (about 1e-5), with fewer, larger operators:
// - participant-major token layout [P, G, T, d]: the ego's rows come first and are contiguous, so every
//   element-wise step, layer norm, softmax and the cross-agent attention run once for both DiT stacks, and each
//   linear layer is two matrix products (ego rows, other rows) written into one output;
// - fused Q/K/V weights of the self-attention (scale folded into Q);
// - world cross-attention folded per call into two products: scores = x (K W_q)^T + K b_q and out =
//   softmax(scores) (V W_o^T) + b_o, over the valid world tokens only (padded keys have exactly zero weight);
// - cross-agent attention: the strategy tokens' keys and values once per level instead of once per flow step;
// - the small per-sequence attentions (self-attention over T = 8, cross-agent over P) and the short-row softmax,
//   layer norm and GELU in Eigen on the tensors' memory: libtorch 1.13's CPU bmm without MKL runs one addmm_ (with
//   several view operators) per matrix, and its softmax / layer norm / GELU cost 3-10 ns per element on rows this
//   short (profile in docs/model-results.md);
// - adaLN-Zero modulations, which depend only on the flow time r and the participant state, once per distinct r
//   and per participant instead of per mode.
// All of it lives in one FastDits object per call: nothing shared is written, so concurrent calls are safe.
#pragma once

#include <vector>

#include "net.h"

namespace rewam::model::detail {

class FastDits {
 public:
  // World tokens [1, L, d] and their validity [1, L] (bool); participant states [P, kStateDim]; `modes` joint
  // modes G. The net must outlive this object and stay unchanged while it is used.
  FastDits(NetImpl& net, const torch::Tensor& world_tokens, const torch::Tensor& world_valid,
           const torch::Tensor& state, int modes);

  // Per-level precomputation of the cross-agent attention from a Strategy of G-major tensors.
  struct Level;
  [[nodiscard]] Level PrepareLevel(const Strategy& s) const;

  // Integrates x [P,G,T,3] (participant-major, contiguous) from r = r_start to 0 with `steps` fixed steps.
  [[nodiscard]] torch::Tensor Sample(torch::Tensor x, double r_start, int steps, Solver solver,
                                     const Level* level);

  struct Lin {
    torch::Tensor w_t, b;  // [in, out] (possibly a transposed view), [out] (or [rows, out])
  };
  struct RoleLin {
    Lin ego, other;
  };
  struct Level {
    // Per block: the strategy tokens' keys and values [B, P, d] (B = P * G query rows, participant-major); the
    // additive cross-agent mask [B, P]; 1 for a participant with at least one visible key, else 0 [P, G, 1, 1].
    std::vector<torch::Tensor> k, v;
    torch::Tensor mask, any;
    int level = 0;  // the responding level, for the level embedding (0: none)
  };

 private:
  struct Cond {  // adaLN modulations of one flow time and level: per block 4 x (shift, 1 + scale, gate), [P,1,1,d]
    double r = 0;
    int level = 0;
    std::vector<torch::Tensor> shift, scale1p, gate;  // index 4 * block + step
    torch::Tensor final_shift, final_scale1p;
  };
  // `level` selects the level embedding's row (0, or a net without the embedding: none).
  const Cond& Conditioning(double r, int level);
  [[nodiscard]] torch::Tensor Velocity(const torch::Tensor& x, const Cond& c, const Level* level);
  // x [R, in] (participant-major rows, the first `ego_rows` are the ego's) -> [R, out], written into *buffer when
  // given (reused across steps).
  [[nodiscard]] torch::Tensor Apply(const torch::Tensor& x, const RoleLin& l, int64_t ego_rows,
                                    torch::Tensor* buffer = nullptr) const;
  struct Buffers {  // temporaries of one velocity evaluation, reused by every step of the call
    torch::Tensor h, y, wide, out, out2, self_scores, agent_scores, attended;
  };
  Buffers buffers_;

  NetImpl& net_;
  int64_t P_, G_, T_, d_, h_, dh_, R_;
  std::vector<RoleLin> qkv_, self_o_, world_scores_, world_out_, agent_q_, agent_k_, agent_v_, agent_o_, ffn1_, ffn2_,
      ada_;
  RoleLin input_, final_ada_, out_;
  torch::Tensor state_emb_;   // [P, d] state MLP output (ego row from the ego DiT)
  std::vector<Cond> conds_;
};

}  // namespace rewam::model::detail
