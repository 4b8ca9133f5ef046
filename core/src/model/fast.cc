// The inference-only fast evaluation of the Action DiTs (see fast.h for what is folded and why). Every tensor here
// is derived from the net's parameters at the start of the call, so a model that is being trained or re-loaded is
// always evaluated with its current weights.
#include "fast.h"

#include <Eigen/Core>
#include <cmath>
#include <unsupported/Eigen/SpecialFunctions>

namespace rewam::model::detail {
namespace {

namespace nn = torch::nn;

FastDits::Lin Of(const nn::LinearImpl& l) { return {l.weight.t(), l.bias}; }
FastDits::Lin Of(nn::Sequential& s, size_t i) { return Of(*s->ptr(i)->as<nn::LinearImpl>()); }

torch::Tensor Linear2d(const torch::Tensor& x, const nn::LinearImpl& l) {
  return torch::addmm(l.bias, x, l.weight.t());
}

// K [n, Lk, h, dh], W [h, dh, d] -> [n, h * Lk, d]: row (head, key) is K[key, head, :] W[head] (keys folded with a
// per-head projection, so that attention scores or outputs become one matrix product).
torch::Tensor HeadFold(const torch::Tensor& k, const torch::Tensor& w) {
  const int64_t n = k.size(0), lk = k.size(1), h = k.size(2), dh = k.size(3), d = w.size(2);
  auto kk = k.permute({2, 0, 1, 3}).reshape({h, n * lk, dh});
  return torch::bmm(kk, w).view({h, n, lk, d}).permute({1, 0, 2, 3}).reshape({n, h * lk, d});
}

// K [n, Lk, h, dh], b [h, dh] -> [n, h, Lk]: K[key, head, :] . b[head].
torch::Tensor HeadBias(const torch::Tensor& k, const torch::Tensor& b) {
  return (k * b).sum(-1).permute({0, 2, 1});
}

using RowMat = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using ConstMap = Eigen::Map<const RowMat, 0, Eigen::OuterStride<>>;

// Reuses `t` as a float buffer of `shape` (allocates it the first time). The fast path's temporaries are a few
// hundred kB each; allocating them afresh every step made glibc return and re-fault their pages (about 10,000
// page faults per planning call, perf stat).
void Workspace(torch::Tensor& t, const std::vector<int64_t>& shape) {
  if (!t.defined() || t.sizes() != c10::IntArrayRef(shape)) t = torch::empty(shape, torch::kFloat);
}

// Row-wise kernels on dense float memory. libtorch 1.13's softmax, layer norm and GELU cost 3-10 ns per element
// on these shapes (short rows of 8 to 44; the profile of one call put softmax first).

// softmax over the last dimension of a contiguous tensor, in place (the exponential is libtorch's vectorised one
// over the whole buffer; the row maxima and sums are Eigen's).
void SoftmaxLastDim(torch::Tensor& t) {
  TORCH_CHECK(t.is_contiguous(), "SoftmaxLastDim: contiguous");
  const int64_t n = t.size(-1), rows = t.numel() / n;
  Eigen::Map<RowMat> s(t.data_ptr<float>(), rows, n);
  for (int64_t r = 0; r < rows; ++r) s.row(r).array() -= s.row(r).maxCoeff();
  t.exp_();
  for (int64_t r = 0; r < rows; ++r) s.row(r) /= s.row(r).sum();
}

// Multi-head attention of B independent small sets: q [B, Nq, d] (pre-scaled), k, v [B, Nk, d] (dense last
// dimension, any row and batch strides, e.g. views of one fused QKV product), additive mask [B, Nk] (contiguous) or
// undefined -> [B, Nq, d], heads in channel blocks of dh, as AttentionImpl::Attend before its output projection.
// `scores` and `out` are workspaces, (re)allocated when undefined or of another size.
torch::Tensor& MultiHeadAttention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                                  const torch::Tensor& mask, int64_t heads, torch::Tensor& scores,
                                  torch::Tensor& out) {
  TORCH_CHECK(q.stride(2) == 1 && k.stride(2) == 1 && v.stride(2) == 1, "MultiHeadAttention: dense rows");
  const int64_t B = q.size(0), nq = q.size(1), d = q.size(2), nk = k.size(1), dh = d / heads;
  Workspace(scores, {B, heads, nq, nk});
  float* ps = scores.data_ptr<float>();
  const float *pq = q.data_ptr<float>(), *pk = k.data_ptr<float>(), *pv = v.data_ptr<float>();
  const float* pm = mask.defined() ? mask.data_ptr<float>() : nullptr;
  for (int64_t b = 0; b < B; ++b)
    for (int64_t h = 0; h < heads; ++h) {
      const ConstMap qh(pq + b * q.stride(0) + h * dh, nq, dh, Eigen::OuterStride<>(q.stride(1)));
      const ConstMap kh(pk + b * k.stride(0) + h * dh, nk, dh, Eigen::OuterStride<>(k.stride(1)));
      Eigen::Map<RowMat> sh(ps + (b * heads + h) * nq * nk, nq, nk);
      sh.noalias() = qh.lazyProduct(kh.transpose());
      if (pm) sh.rowwise() += Eigen::Map<const Eigen::RowVectorXf>(pm + b * nk, nk);
    }
  SoftmaxLastDim(scores);
  Workspace(out, {B, nq, d});
  float* po = out.data_ptr<float>();
  for (int64_t b = 0; b < B; ++b)
    for (int64_t h = 0; h < heads; ++h) {
      const ConstMap vh(pv + b * v.stride(0) + h * dh, nk, dh, Eigen::OuterStride<>(v.stride(1)));
      const Eigen::Map<const RowMat> a(ps + (b * heads + h) * nq * nk, nq, nk);
      Eigen::Map<RowMat, 0, Eigen::OuterStride<>>(po + b * nq * d + h * dh, nq, dh, Eigen::OuterStride<>(d))
          .noalias() = a.lazyProduct(vh);
    }
  return out;
}

// adaLN: LayerNorm(h) (no affine, eps 1e-6) * scale1p[p] + shift[p] for h [P, ..., d] contiguous, where the
// modulations [P, 1, 1, d] may be strided views (chunks of one [P, 12 d] product) with a dense last dimension.
torch::Tensor& NormModulate(const torch::Tensor& h, const torch::Tensor& shift, const torch::Tensor& scale1p,
                            torch::Tensor& out) {
  TORCH_CHECK(h.is_contiguous() && shift.stride(-1) == 1 && scale1p.stride(-1) == 1, "NormModulate: layout");
  const int64_t P = h.size(0), d = h.size(-1), per = h.numel() / (P * d);
  Workspace(out, h.sizes().vec());
  const Eigen::Map<const RowMat> x(h.data_ptr<float>(), P * per, d);
  Eigen::Map<RowMat> y(out.data_ptr<float>(), P * per, d);
  for (int64_t p = 0; p < P; ++p) {
    const Eigen::Map<const Eigen::RowVectorXf> sh(shift.data_ptr<float>() + p * shift.stride(0), d);
    const Eigen::Map<const Eigen::RowVectorXf> sc(scale1p.data_ptr<float>() + p * scale1p.stride(0), d);
    for (int64_t r = p * per; r < (p + 1) * per; ++r) {
      const auto row = x.row(r).array();
      const float mean = row.mean();
      const auto centred = row - mean;
      const float rstd = 1.0f / std::sqrt(centred.square().mean() + 1e-6f);
      y.row(r).array() = centred * (rstd * sc.array()) + sh.array();
    }
  }
  return out;
}

// Exact GELU, x Phi(x) = 0.5 x (1 + erf(x / sqrt 2)), in place (Eigen's vectorised erf).
void GeluInPlace(torch::Tensor& t) {
  TORCH_CHECK(t.is_contiguous(), "GeluInPlace: contiguous");
  Eigen::Map<Eigen::ArrayXf> a(t.data_ptr<float>(), t.numel());
  a = 0.5f * a * (1.0f + (a * static_cast<float>(M_SQRT1_2)).erf());
}

}  // namespace

FastDits::FastDits(NetImpl& net, const torch::Tensor& world_tokens, const torch::Tensor& world_valid,
                   const torch::Tensor& state, int modes)
    : net_(net) {
  const ModelConfig& c = net.config;
  P_ = c.NumParticipants();
  G_ = modes;
  T_ = kFutureSteps;
  d_ = c.d_model;
  h_ = c.heads;
  dh_ = d_ / h_;
  R_ = P_ * G_ * T_;
  const double scale = 1.0 / std::sqrt(static_cast<double>(dh_));

  // Padded world tokens have exactly zero attention weight (exp of -1e9 underflows), so only valid keys are kept.
  const auto idx = world_valid.reshape({-1}).nonzero().reshape({-1});
  const auto tokens = world_tokens[0].index_select(0, idx);  // [Lv, d]
  ActionDitImpl* dits[2] = {net.ego.get(), net.other.get()};
  auto pick = [](RoleLin& r, int role) -> Lin& { return role == 0 ? r.ego : r.other; };
  const int blocks = c.dit_blocks;
  qkv_.resize(blocks);
  self_o_.resize(blocks);
  world_scores_.resize(blocks);
  world_out_.resize(blocks);
  ffn1_.resize(blocks);
  ffn2_.resize(blocks);
  ada_.resize(blocks);
  agent_q_.resize(blocks);
  agent_k_.resize(blocks);
  agent_v_.resize(blocks);
  agent_o_.resize(blocks);
  for (int b = 0; b < blocks; ++b)
    for (int role = 0; role < 2; ++role) {
      auto* blk = dits[role]->blocks->ptr(b)->as<DitBlockImpl>();
      const auto& sa = *blk->self_attn;
      pick(qkv_[b], role) = {torch::cat({sa.q->weight * scale, sa.k->weight, sa.v->weight}, 0).t(),
                             torch::cat({sa.q->bias * scale, sa.k->bias, sa.v->bias})};
      pick(self_o_[b], role) = Of(*sa.o);
      const auto& wa = *blk->world_attn;
      const auto wk = Linear2d(tokens, *wa.k).view({1, -1, h_, dh_});
      const auto wv = Linear2d(tokens, *wa.v).view({1, -1, h_, dh_});
      const auto wq_heads = (wa.q->weight * scale).view({h_, dh_, d_});
      const auto wo_heads = wa.o->weight.t().contiguous().view({h_, dh_, d_});
      pick(world_scores_[b], role) = {HeadFold(wk, wq_heads)[0].t(),
                                      HeadBias(wk, (wa.q->bias * scale).view({h_, dh_})).reshape({-1})};
      pick(world_out_[b], role) = {HeadFold(wv, wo_heads)[0], wa.o->bias};
      const auto& ag = *blk->agent_attn;
      pick(agent_q_[b], role) = {(ag.q->weight * scale).t(), ag.q->bias * scale};
      pick(agent_k_[b], role) = Of(*ag.k);
      pick(agent_v_[b], role) = Of(*ag.v);
      pick(agent_o_[b], role) = Of(*ag.o);
      pick(ffn1_[b], role) = Of(blk->ffn, 0);
      pick(ffn2_[b], role) = Of(blk->ffn, 2);
      pick(ada_[b], role) = Of(*blk->ada);
    }
  for (int role = 0; role < 2; ++role) {
    ActionDitImpl& dit = *dits[role];
    const int64_t rows = role == 0 ? G_ : (P_ - 1) * G_;  // (participant, mode) pairs of the role
    // The input projection's bias carries the learned position embedding of each of the T rows.
    pick(input_, role) = {dit.in->weight.t(), (dit.in->bias + dit.pos).repeat({rows, 1})};
    pick(final_ada_, role) = Of(*dit.final_ada);
    pick(out_, role) = Of(*dit.out);
  }
  RoleLin s1{Of(net.ego->state_mlp, 0), Of(net.other->state_mlp, 0)};
  RoleLin s2{Of(net.ego->state_mlp, 2), Of(net.other->state_mlp, 2)};
  state_emb_ = Apply(torch::silu(Apply(state, s1, 1)), s2, 1);
}

torch::Tensor FastDits::Apply(const torch::Tensor& x, const RoleLin& l, int64_t ego_rows, torch::Tensor* buffer) const {
  const int64_t rows = x.size(0);
  torch::Tensor local;
  torch::Tensor& out = buffer ? *buffer : local;
  Workspace(out, {rows, l.ego.w_t.size(1)});
  auto part = [&](const Lin& w, int64_t first, int64_t n) {
    auto o = out.narrow(0, first, n);
    torch::addmm_out(o, w.b, x.narrow(0, first, n), w.w_t);
  };
  part(l.ego, 0, ego_rows);
  part(l.other, ego_rows, rows - ego_rows);
  return out;
}

const FastDits::Cond& FastDits::Conditioning(double r, int level) {
  if (!net_.ego->level_emb.defined()) level = 0;
  for (const Cond& c : conds_)
    if (c.r == r && c.level == level) return c;
  Cond c;
  c.r = r;
  c.level = level;
  const auto tf = TimeFeatures(torch::full({1}, r));
  auto te = net_.ego->time_mlp->forward(tf), to = net_.other->time_mlp->forward(tf);  // [1, d]
  if (level > 0) {
    te = te + net_.ego->LevelOffset(level);
    to = to + net_.other->LevelOffset(level);
  }
  const auto cond = torch::silu(torch::cat({te + state_emb_.narrow(0, 0, 1), to + state_emb_.narrow(0, 1, P_ - 1)}));
  for (const RoleLin& ada : ada_) {
    const auto m = Apply(cond, ada, 1).view({P_, 1, 1, 12 * d_}).chunk(12, -1);
    for (int i = 0; i < 4; ++i) {
      c.shift.push_back(m[3 * i]);
      c.scale1p.push_back(1 + m[3 * i + 1]);
      c.gate.push_back(m[3 * i + 2]);
    }
  }
  const auto f = Apply(cond, final_ada_, 1).view({P_, 1, 1, 2 * d_}).chunk(2, -1);
  c.final_shift = f[0];
  c.final_scale1p = 1 + f[1];
  conds_.push_back(std::move(c));
  return conds_.back();
}

FastDits::Level FastDits::PrepareLevel(const Strategy& s) const {
  const int64_t B = P_ * G_, ego_rows = G_ * P_;
  // Query-participant-major: rows (i, g, j).
  const auto z = s.z.permute({1, 0, 2, 3}).contiguous().view({B * P_, d_});
  Level out;
  out.level = s.level;
  out.mask = s.mask_add.view({G_, P_, P_}).permute({1, 0, 2}).contiguous().view({B, P_});
  out.any = s.any.view({G_, P_}).t().contiguous().view({P_, G_, 1, 1});
  for (size_t b = 0; b < agent_k_.size(); ++b) {
    out.k.push_back(Apply(z, agent_k_[b], ego_rows).view({B, P_, d_}));
    out.v.push_back(Apply(z, agent_v_[b], ego_rows).view({B, P_, d_}));
  }
  return out;
}

torch::Tensor FastDits::Velocity(const torch::Tensor& x, const Cond& c, const Level* level) {
  const int64_t ego = G_ * T_, B = P_ * G_;
  const std::vector<int64_t> shape{P_, G_, T_, d_};
  Buffers& w = buffers_;
  auto h = Apply(x.reshape({R_, kActionDim}), input_, ego, &w.h).view(shape);  // updated in place below
  for (size_t b = 0; b < qkv_.size(); ++b) {
    const size_t i = 4 * b;
    // 1. temporal self-attention.
    auto y = NormModulate(h, c.shift[i], c.scale1p[i], w.y).view({R_, d_});
    const auto qkv = Apply(y, qkv_[b], ego, &w.wide).view({B, T_, 3 * d_});
    auto& sa = MultiHeadAttention(qkv.narrow(2, 0, d_), qkv.narrow(2, d_, d_), qkv.narrow(2, 2 * d_, d_), {}, h_,
                                  w.self_scores, w.attended);
    h.addcmul_(Apply(sa.view({R_, d_}), self_o_[b], ego, &w.out).view(shape), c.gate[i]);
    // 2. cross-attention to the (valid) world tokens, keys and values folded into the two products.
    y = NormModulate(h, c.shift[i + 1], c.scale1p[i + 1], w.y).view({R_, d_});
    auto ws = Apply(y, world_scores_[b], ego, &w.wide);  // [R, h Lv]
    auto ws_rows = ws.view({R_ * h_, -1});
    SoftmaxLastDim(ws_rows);
    h.addcmul_(Apply(ws, world_out_[b], ego, &w.out).view(shape), c.gate[i + 1]);
    // 3. masked cross-agent attention to this level's strategy tokens (keys and values computed once per level);
    //    a participant without a visible key gets nothing from this step.
    if (level) {
      y = NormModulate(h, c.shift[i + 2], c.scale1p[i + 2], w.y).view({R_, d_});
      const auto q = Apply(y, agent_q_[b], ego, &w.out).view({B, T_, d_});
      auto& o = MultiHeadAttention(q, level->k[b], level->v[b], level->mask, h_, w.agent_scores, w.attended);
      auto ao = Apply(o.view({R_, d_}), agent_o_[b], ego, &w.out2);
      h.addcmul_(ao.view(shape).mul_(level->any), c.gate[i + 2]);
    }
    // 4. feed-forward.
    y = NormModulate(h, c.shift[i + 3], c.scale1p[i + 3], w.y).view({R_, d_});
    auto f = Apply(y, ffn1_[b], ego, &w.wide);
    GeluInPlace(f);
    h.addcmul_(Apply(f, ffn2_[b], ego, &w.out).view(shape), c.gate[i + 3]);
  }
  const auto y = NormModulate(h, c.final_shift, c.final_scale1p, w.y).view({R_, d_});
  return Apply(y, out_, ego).view({P_, G_, T_, kActionDim});
}

torch::Tensor FastDits::Sample(torch::Tensor x, double r_start, int steps, Solver solver, const Level* level) {
  // The same arithmetic as NetImpl::Sample.
  const double dt = r_start / steps;
  for (int i = 0; i < steps; ++i) {
    const double r = r_start - i * dt;
    const int k = level ? level->level : 0;
    auto v = Velocity(x, Conditioning(r, k), level);
    if (solver == Solver::kHeun) {
      auto xp = x - dt * v;
      auto v2 = Velocity(xp, Conditioning(r - dt, k), level);
      x = x - dt * 0.5 * (v + v2);
    } else {
      x = x - dt * v;
    }
  }
  return x;
}

}  // namespace rewam::model::detail
