// The batched training evaluation of the Action DiTs (see batched.h for what is batched and why).
#include "batched.h"

#include <Eigen/Core>
#include <cmath>

namespace rewam::model::detail {
namespace {

namespace nn = torch::nn;
using torch::autograd::AutogradContext;
using torch::autograd::variable_list;

using RowMat = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using ConstMap = Eigen::Map<const RowMat, 0, Eigen::OuterStride<>>;
using MutMap = Eigen::Map<RowMat, 0, Eigen::OuterStride<>>;

// softmax(scale * Q K^T + mask) V per (set, head); probabilities are kept for the backward pass.
struct SetAttentionFn : torch::autograd::Function<SetAttentionFn> {
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& q, const torch::Tensor& k,
                               const torch::Tensor& v, const torch::Tensor& key_set, const torch::Tensor& mask,
                               int64_t heads, double scale) {
    TORCH_CHECK(q.dim() == 3 && k.dim() == 3 && v.dim() == 3 && q.stride(2) == 1 && k.stride(2) == 1 &&
                    v.stride(2) == 1 && k.sizes() == v.sizes() && q.size(2) == k.size(2) && q.size(2) % heads == 0,
                "SetAttention: shapes");
    const int64_t B = q.size(0), nq = q.size(1), d = q.size(2), nk = k.size(1), dh = d / heads, Bk = k.size(0);
    TORCH_CHECK(key_set.numel() == 0 ? Bk == B : key_set.numel() == B, "SetAttention: key sets");
    TORCH_CHECK(mask.numel() == 0 || (mask.is_contiguous() && mask.size(0) == Bk && mask.size(1) == nk),
                "SetAttention: mask");
    const auto ks = key_set.numel() ? key_set.contiguous() : key_set;
    const int64_t* pks = ks.numel() ? ks.data_ptr<int64_t>() : nullptr;
    auto probs = torch::empty({B, heads, nq, nk}, torch::kFloat);
    auto out = torch::empty({B, nq, d}, torch::kFloat);
    const float *pq = q.data_ptr<float>(), *pk = k.data_ptr<float>(), *pv = v.data_ptr<float>();
    const float* pm = mask.numel() ? mask.data_ptr<float>() : nullptr;
    float *pa = probs.data_ptr<float>(), *po = out.data_ptr<float>();
    const float s = static_cast<float>(scale);
    for (int64_t b = 0; b < B; ++b) {
      const int64_t c = pks ? pks[b] : b;
      TORCH_CHECK(c >= 0 && c < Bk, "SetAttention: key set out of range");
      for (int64_t h = 0; h < heads; ++h) {
        const ConstMap qh(pq + b * q.stride(0) + h * dh, nq, dh, Eigen::OuterStride<>(q.stride(1)));
        const ConstMap kh(pk + c * k.stride(0) + h * dh, nk, dh, Eigen::OuterStride<>(k.stride(1)));
        const ConstMap vh(pv + c * v.stride(0) + h * dh, nk, dh, Eigen::OuterStride<>(v.stride(1)));
        Eigen::Map<RowMat> a(pa + (b * heads + h) * nq * nk, nq, nk);
        a.noalias() = qh.lazyProduct(kh.transpose());
        a *= s;
        if (pm) a.rowwise() += Eigen::Map<const Eigen::RowVectorXf>(pm + c * nk, nk);
        for (int64_t r = 0; r < nq; ++r) {
          a.row(r).array() = (a.row(r).array() - a.row(r).maxCoeff()).exp();
          a.row(r) /= a.row(r).sum();
        }
        MutMap(po + b * nq * d + h * dh, nq, dh, Eigen::OuterStride<>(d)).noalias() = a.lazyProduct(vh);
      }
    }
    ctx->save_for_backward({q, k, v, ks, probs});
    ctx->saved_data["heads"] = heads;
    ctx->saved_data["scale"] = scale;
    return out;
  }

  static variable_list backward(AutogradContext* ctx, variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const auto &q = saved[0], &k = saved[1], &v = saved[2], &ks = saved[3], &probs = saved[4];
    const int64_t heads = ctx->saved_data["heads"].toInt();
    const float s = static_cast<float>(ctx->saved_data["scale"].toDouble());
    const auto go = grads[0].contiguous();
    const int64_t B = q.size(0), nq = q.size(1), d = q.size(2), nk = k.size(1), dh = d / heads, Bk = k.size(0);
    auto gq = torch::empty({B, nq, d}, torch::kFloat);
    auto gk = torch::zeros({Bk, nk, d}, torch::kFloat), gv = torch::zeros({Bk, nk, d}, torch::kFloat);
    const int64_t* pks = ks.numel() ? ks.data_ptr<int64_t>() : nullptr;
    const float *pq = q.data_ptr<float>(), *pk = k.data_ptr<float>(), *pv = v.data_ptr<float>();
    const float *pa = probs.data_ptr<float>(), *pgo = go.data_ptr<float>();
    float *pgq = gq.data_ptr<float>(), *pgk = gk.data_ptr<float>(), *pgv = gv.data_ptr<float>();
    RowMat da(nq, nk);
    Eigen::VectorXf rowdot(nq);
    for (int64_t b = 0; b < B; ++b) {
      const int64_t c = pks ? pks[b] : b;
      for (int64_t h = 0; h < heads; ++h) {
        const ConstMap qh(pq + b * q.stride(0) + h * dh, nq, dh, Eigen::OuterStride<>(q.stride(1)));
        const ConstMap kh(pk + c * k.stride(0) + h * dh, nk, dh, Eigen::OuterStride<>(k.stride(1)));
        const ConstMap vh(pv + c * v.stride(0) + h * dh, nk, dh, Eigen::OuterStride<>(v.stride(1)));
        const ConstMap goh(pgo + b * nq * d + h * dh, nq, dh, Eigen::OuterStride<>(d));
        const Eigen::Map<const RowMat> a(pa + (b * heads + h) * nq * nk, nq, nk);
        // dV += A^T dO; dA = dO V^T; dS = A (dA - rowsum(A dA)) (softmax); dQ = s dS K; dK += s dS^T Q.
        MutMap(pgv + c * nk * d + h * dh, nk, dh, Eigen::OuterStride<>(d)).noalias() += a.transpose().lazyProduct(goh);
        da.noalias() = goh.lazyProduct(vh.transpose());
        rowdot = (da.array() * a.array()).rowwise().sum();
        da = (a.array() * (da.array().colwise() - rowdot.array())) * s;
        MutMap(pgq + b * nq * d + h * dh, nq, dh, Eigen::OuterStride<>(d)).noalias() = da.lazyProduct(kh);
        MutMap(pgk + c * nk * d + h * dh, nk, dh, Eigen::OuterStride<>(d)).noalias() += da.transpose().lazyProduct(qh);
      }
    }
    return {gq, gk, gv, torch::Tensor(), torch::Tensor(), torch::Tensor(), torch::Tensor()};
  }
};

// y[:E] = x[:E] We^T + be, y[E:] = x[E:] Wo^T + bo.
struct RoleLinearFn : torch::autograd::Function<RoleLinearFn> {
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& x, int64_t ego_rows,
                               const torch::Tensor& we, const torch::Tensor& be, const torch::Tensor& wo,
                               const torch::Tensor& bo) {
    TORCH_CHECK(x.dim() == 2 && ego_rows >= 0 && ego_rows <= x.size(0), "RoleLinear: shapes");
    const int64_t R = x.size(0), E = ego_rows;
    auto y = torch::empty({R, we.size(0)}, torch::kFloat);
    if (E > 0) {
      auto ye = y.narrow(0, 0, E);
      torch::addmm_out(ye, be, x.narrow(0, 0, E), we.t());
    }
    if (R > E) {
      auto yo = y.narrow(0, E, R - E);
      torch::addmm_out(yo, bo, x.narrow(0, E, R - E), wo.t());
    }
    ctx->save_for_backward({x, we, wo});
    ctx->saved_data["ego"] = ego_rows;
    return y;
  }

  static variable_list backward(AutogradContext* ctx, variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const auto &x = saved[0], &we = saved[1], &wo = saved[2];
    const int64_t E = ctx->saved_data["ego"].toInt(), R = x.size(0);
    const auto gy = grads[0].contiguous();
    const auto ge = gy.narrow(0, 0, E), gother = gy.narrow(0, E, R - E);
    const auto xe = x.narrow(0, 0, E), xo = x.narrow(0, E, R - E);
    torch::Tensor gx;
    if (ctx->needs_input_grad(0)) {
      gx = torch::empty(x.sizes(), torch::kFloat);
      auto gxe = gx.narrow(0, 0, E), gxo = gx.narrow(0, E, R - E);
      torch::mm_out(gxe, ge, we);
      torch::mm_out(gxo, gother, wo);
    }
    return {gx, torch::Tensor(), ge.t().mm(xe), ge.sum(0), gother.t().mm(xo), gother.sum(0)};
  }
};

TrainDits::Role Of(const nn::LinearImpl& e, const nn::LinearImpl& o) { return {e.weight, e.bias, o.weight, o.bias}; }
TrainDits::Role Of(nn::Sequential& e, nn::Sequential& o, size_t i) {
  return Of(*e->ptr(i)->as<nn::LinearImpl>(), *o->ptr(i)->as<nn::LinearImpl>());
}
// Layers stacked along the output dimension (fused projections).
TrainDits::Role Stack(const std::vector<TrainDits::Role>& parts) {
  std::vector<torch::Tensor> we, be, wo, bo;
  for (const auto& p : parts) we.push_back(p.we), be.push_back(p.be), wo.push_back(p.wo), bo.push_back(p.bo);
  return {torch::cat(we), torch::cat(be), torch::cat(wo), torch::cat(bo)};
}

torch::Tensor LayerNorm(const torch::Tensor& h) { return torch::layer_norm(h, {h.size(-1)}, {}, {}, 1e-6); }

}  // namespace

torch::Tensor SetAttention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                           const torch::Tensor& key_set, const torch::Tensor& mask, int64_t heads, double scale) {
  return SetAttentionFn::apply(q, k, v, key_set, mask, heads, scale);
}

torch::Tensor RoleLinear(const torch::Tensor& x, int64_t ego_rows, const torch::Tensor& w_ego,
                         const torch::Tensor& b_ego, const torch::Tensor& w_other, const torch::Tensor& b_other) {
  return RoleLinearFn::apply(x, ego_rows, w_ego, b_ego, w_other, b_other);
}

TrainDits::TrainDits(NetImpl& net, const torch::Tensor& tokens, const torch::Tensor& valid,
                     const torch::Tensor& state) {
  const ModelConfig& c = net.config;
  S_ = tokens.size(0);
  P_ = c.NumParticipants();
  T_ = kFutureSteps;
  d_ = c.d_model;
  heads_ = c.heads;
  scale_ = 1.0 / std::sqrt(static_cast<double>(d_ / heads_));
  ActionDitImpl &e = *net.ego, &o = *net.other;
  const int64_t L = tokens.size(1);
  // Both DiTs' world keys and values: rows [0, S L) through the ego's projections, the copy after it the others'.
  const auto tok2 = torch::cat({tokens, tokens}).reshape({2 * S_ * L, d_});
  for (size_t b = 0; b < e.blocks->size(); ++b) {
    auto &be = *e.blocks->ptr(b)->as<DitBlockImpl>(), &bo = *o.blocks->ptr(b)->as<DitBlockImpl>();
    qkv_.push_back(Stack({Of(*be.self_attn->q, *bo.self_attn->q), Of(*be.self_attn->k, *bo.self_attn->k),
                          Of(*be.self_attn->v, *bo.self_attn->v)}));
    self_o_.push_back(Of(*be.self_attn->o, *bo.self_attn->o));
    world_q_.push_back(Of(*be.world_attn->q, *bo.world_attn->q));
    world_o_.push_back(Of(*be.world_attn->o, *bo.world_attn->o));
    agent_q_.push_back(Of(*be.agent_attn->q, *bo.agent_attn->q));
    agent_kv_.push_back(Stack({Of(*be.agent_attn->k, *bo.agent_attn->k), Of(*be.agent_attn->v, *bo.agent_attn->v)}));
    agent_o_.push_back(Of(*be.agent_attn->o, *bo.agent_attn->o));
    ffn1_.push_back(Of(be.ffn, bo.ffn, 0));
    ffn2_.push_back(Of(be.ffn, bo.ffn, 2));
    ada_.push_back(Of(*be.ada, *bo.ada));
    const auto kv = Lin(tok2, S_ * L, Stack({Of(*be.world_attn->k, *bo.world_attn->k),
                                              Of(*be.world_attn->v, *bo.world_attn->v)}))
                        .view({2 * S_, L, 2 * d_});
    world_k_.push_back(kv.narrow(2, 0, d_));
    world_v_.push_back(kv.narrow(2, d_, d_));
  }
  in_ = Of(*e.in, *o.in);
  time1_ = Of(e.time_mlp, o.time_mlp, 0);
  time2_ = Of(e.time_mlp, o.time_mlp, 2);
  final_ada_ = Of(*e.final_ada, *o.final_ada);
  out_ = Of(*e.out, *o.out);
  pos_ = torch::cat({e.pos.unsqueeze(0), o.pos.unsqueeze(0).expand({P_ - 1, T_, d_})}).unsqueeze(1);
  const auto sm1 = Of(e.state_mlp, o.state_mlp, 0), sm2 = Of(e.state_mlp, o.state_mlp, 2);
  const auto st = state.transpose(0, 1).reshape({P_ * S_, kStateDim});
  state_emb_ = Lin(torch::silu(Lin(st, S_, sm1)), S_, sm2);
  const auto m = torch::where(valid, torch::zeros({}, torch::kFloat), torch::full({}, kMaskedLogit, torch::kFloat));
  world_mask_ = torch::cat({m, m}).contiguous();
  const auto sets = torch::arange(P_ * S_, torch::kLong);
  world_set_ = torch::where(sets < S_, sets, S_ + sets.remainder(S_));
}

TrainDits::Level TrainDits::PrepareLevel(const Strategy& s) const {
  const int64_t B = P_ * S_;
  const auto z = s.z.transpose(0, 1).reshape({B * P_, d_});  // rows (query i, scene, key j)
  Level out;
  for (const Role& w : agent_kv_) {
    const auto kv = Lin(z, S_ * P_, w).view({B, P_, 2 * d_});
    out.k.push_back(kv.narrow(2, 0, d_));
    out.v.push_back(kv.narrow(2, d_, d_));
  }
  out.mask = s.mask_add.view({S_, P_, P_}).transpose(0, 1).reshape({B, P_}).contiguous();
  out.any = s.any.view({S_, P_}).t().reshape({P_, S_, 1, 1});
  return out;
}

torch::Tensor TrainDits::Velocity(const torch::Tensor& x, const torch::Tensor& r, const Level* level) const {
  const int64_t R = P_ * S_ * T_, E = S_ * T_, B = P_ * S_;
  const std::vector<int64_t> shape{P_, S_, T_, d_};
  const auto empty = torch::empty({0}, torch::kLong);
  auto h = (Lin(x.transpose(0, 1).reshape({R, kActionDim}), E, in_).view(shape) + pos_);
  const auto tf = TimeFeatures(r.t().reshape({B}));
  const auto cond = torch::silu(Lin(torch::silu(Lin(tf, S_, time1_)), S_, time2_) + state_emb_);
  for (size_t b = 0; b < qkv_.size(); ++b) {
    const auto m = Lin(cond, S_, ada_[b]).view({P_, S_, 1, 12 * d_}).chunk(12, -1);
    auto mod = [&](const torch::Tensor& t, int i) {
      return torch::addcmul(m[3 * i], LayerNorm(t), 1 + m[3 * i + 1]).view({R, d_});
    };
    // 1. temporal self-attention.
    const auto qkv = Lin(mod(h, 0), E, qkv_[b]).view({B, T_, 3 * d_});
    auto a = SetAttention(qkv.narrow(2, 0, d_), qkv.narrow(2, d_, d_), qkv.narrow(2, 2 * d_, d_), empty, empty,
                          heads_, scale_);
    h = torch::addcmul(h, m[2], Lin(a.view({R, d_}), E, self_o_[b]).view(shape));
    // 2. cross-attention to the world tokens of the set's scene, with its DiT's keys and values.
    a = SetAttention(Lin(mod(h, 1), E, world_q_[b]).view({B, T_, d_}), world_k_[b], world_v_[b], world_set_,
                     world_mask_, heads_, scale_);
    h = torch::addcmul(h, m[5], Lin(a.view({R, d_}), E, world_o_[b]).view(shape));
    // 3. masked cross-agent attention; nothing for a participant without a visible key.
    if (level) {
      a = SetAttention(Lin(mod(h, 2), E, agent_q_[b]).view({B, T_, d_}), level->k[b], level->v[b], empty,
                       level->mask, heads_, scale_);
      h = torch::addcmul(h, m[8], Lin(a.view({R, d_}), E, agent_o_[b]).view(shape) * level->any);
    }
    // 4. feed-forward.
    const auto f = torch::gelu(Lin(mod(h, 3), E, ffn1_[b]));
    h = torch::addcmul(h, m[11], Lin(f, E, ffn2_[b]).view(shape));
  }
  const auto f = Lin(cond, S_, final_ada_).view({P_, S_, 1, 2 * d_}).chunk(2, -1);
  const auto y = torch::addcmul(f[0], LayerNorm(h), 1 + f[1]).view({R, d_});
  return Lin(y, E, out_).view({P_, S_, T_, kActionDim}).transpose(0, 1);
}

torch::Tensor TrainDits::Sample(const torch::Tensor& noise, int steps, Solver solver, const Level* level) const {
  // The same arithmetic as NetImpl::Sample with r_start = 1.
  auto x = noise;
  const double dt = 1.0 / steps;
  const std::vector<int64_t> shape{noise.size(0), noise.size(1)};
  for (int i = 0; i < steps; ++i) {
    const double r = 1.0 - i * dt;
    auto v = Velocity(x, torch::full(shape, r), level);
    if (solver == Solver::kHeun) {
      auto xp = x - dt * v;
      auto v2 = Velocity(xp, torch::full(shape, r - dt), level);
      x = x - dt * 0.5 * (v + v2);
    } else {
      x = x - dt * v;
    }
  }
  return x;
}

}  // namespace rewam::model::detail
