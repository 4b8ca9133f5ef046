// The libtorch modules of ReWAM: world encoder, Action DiT blocks, strategy encoder, sampler.
// Attention is written out (rather than torch::nn::MultiheadAttention) because the world keys and values are cached
// once per scene and the cross-agent attention needs a per-(query, key) token, an additive mask and the all-masked
// guard; torch's module offers none of the three.
#include "net.h"

#include <cmath>

#include "rewam/core/error.h"

namespace rewam::model::detail {
namespace {

namespace nn = torch::nn;

nn::Sequential Mlp(int in, int hidden, int out) {
  return nn::Sequential(nn::Linear(in, hidden), nn::SiLU(), nn::Linear(hidden, out));
}

nn::LayerNorm Norm(int d, bool affine) {
  return nn::LayerNorm(nn::LayerNormOptions({d}).elementwise_affine(affine).eps(1e-6));
}

void ZeroInit(nn::Linear& l) {
  torch::NoGradGuard g;
  l->weight.zero_();
  if (l->bias.defined()) l->bias.zero_();
}

torch::Tensor MaskAdd(const torch::Tensor& visible) {
  return torch::where(visible, torch::zeros({}, torch::kFloat), torch::full({}, kMaskedLogit, torch::kFloat));
}

torch::Tensor FromEigen(const Eigen::MatrixXf& m, std::vector<int64_t> shape) {
  Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> rm = m;
  auto t = torch::from_blob(rm.data(), {static_cast<int64_t>(rm.size())}, torch::kFloat).clone();
  return t.view(shape);
}

}  // namespace

// ---- helpers ---------------------------------------------------------------------------------------------------
torch::Tensor TimeFeatures(const torch::Tensor& r) {
  const int64_t half = 32;
  auto freqs = torch::exp(-std::log(10000.0) * torch::arange(half, torch::kFloat) / half);
  auto args = r.unsqueeze(-1) * 1000.0 * freqs;
  return torch::cat({torch::sin(args), torch::cos(args)}, -1);
}

torch::Tensor ToTensor(const Eigen::MatrixXf& m) { return FromEigen(m, {m.rows(), m.cols()}); }

Eigen::MatrixXf ToEigen(const torch::Tensor& t) {
  auto c = t.to(torch::kFloat).contiguous();
  if (c.dim() != 2) throw Error("model: expected a 2-D tensor");
  Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> rm(c.size(0), c.size(1));
  std::copy(c.data_ptr<float>(), c.data_ptr<float>() + c.numel(), rm.data());
  return rm;
}

torch::Tensor ConfigBytes(const std::string& text) {
  auto t = torch::empty({static_cast<int64_t>(text.size())}, torch::kUInt8);
  std::copy(text.begin(), text.end(), t.data_ptr<uint8_t>());
  return t;
}

std::string BytesToString(const torch::Tensor& t) {
  auto c = t.contiguous();
  const auto* p = c.data_ptr<uint8_t>();
  return std::string(p, p + c.numel());
}

torch::Tensor LocalToScene(const torch::Tensor& local, const torch::Tensor& current) {
  auto cx = current.select(-1, 0).unsqueeze(-1), cy = current.select(-1, 1).unsqueeze(-1);
  auto ch = current.select(-1, 2).unsqueeze(-1);
  auto lx = local.select(-1, 0), ly = local.select(-1, 1), lh = local.select(-1, 2);
  auto c = torch::cos(ch), s = torch::sin(ch);
  return torch::stack({cx + c * lx - s * ly, cy + s * lx + c * ly, ch + lh}, -1);
}

// ---- batch -----------------------------------------------------------------------------------------------------
Batch MakeBatch(const std::vector<const SceneFeatures*>& scenes, const ModelConfig& config) {
  const int64_t S = static_cast<int64_t>(scenes.size()), P = config.NumParticipants(), T = kFutureSteps;
  const int64_t L = config.max_lane_chunks, np = config.lane_points;
  std::vector<torch::Tensor> valid, history, state, current, size, type, lanes, lane_valid, command, future, fv, rc;
  for (const SceneFeatures* f : scenes) {
    if (f->valid.size() != P || f->lanes.rows() != L || f->lanes.cols() != np * kLanePointDim)
      throw Error("model: scene features do not match the model config (participants, lane chunks or points)");
    valid.push_back(FromEigen(f->valid, {P}));
    history.push_back(FromEigen(f->history, {P, kHistoryFrames * kHistoryDim}));
    state.push_back(FromEigen(f->state, {P, kStateDim}));
    current.push_back(FromEigen(f->current, {P, 3}));
    size.push_back(FromEigen(f->size, {P, 2}));
    type.push_back(FromEigen(f->type, {P, 5}));
    lanes.push_back(FromEigen(f->lanes, {L, np, kLanePointDim}));
    lane_valid.push_back(FromEigen(f->lane_valid, {L}));
    command.push_back(FromEigen(f->command, {3}));
    future.push_back(FromEigen(f->future, {P, T, 3}));
    fv.push_back(FromEigen(f->future_valid, {P, T}));
    rc.push_back(torch::full({1}, f->ego_rear_axle_to_center, torch::kFloat));
  }
  Batch b;
  b.valid = torch::stack(valid);
  b.history = torch::stack(history);
  b.state = torch::stack(state);
  b.current = torch::stack(current);
  b.size = torch::stack(size);
  b.type = torch::stack(type);
  b.lanes = torch::stack(lanes);
  b.lane_valid = torch::stack(lane_valid);
  b.command = torch::stack(command);
  b.future = torch::stack(future);
  b.future_valid = torch::stack(fv);
  b.rear_to_center = torch::cat(rc);
  (void)S;
  return b;
}

Batch Batch::Index(const torch::Tensor& idx) const {
  return {valid.index_select(0, idx),  history.index_select(0, idx),    state.index_select(0, idx),
          current.index_select(0, idx), size.index_select(0, idx),     type.index_select(0, idx),
          lanes.index_select(0, idx),   lane_valid.index_select(0, idx), command.index_select(0, idx),
          future.index_select(0, idx),  future_valid.index_select(0, idx), rear_to_center.index_select(0, idx)};
}

Batch Batch::Repeat(int64_t m) const {
  if (m == 1) return *this;
  auto r = [m](const torch::Tensor& t) { return t.repeat_interleave(m, 0); };
  return {r(valid), r(history), r(state),      r(current), r(size),         r(type),
          r(lanes), r(lane_valid), r(command), r(future),  r(future_valid), r(rear_to_center)};
}

// ---- attention -------------------------------------------------------------------------------------------------
AttentionImpl::AttentionImpl(int d, int heads) : d_(d), heads_(heads) {
  q = register_module("q", nn::Linear(d, d));
  k = register_module("k", nn::Linear(d, d));
  v = register_module("v", nn::Linear(d, d));
  o = register_module("o", nn::Linear(d, d));
}

torch::Tensor AttentionImpl::Split(const torch::Tensor& x) const {
  std::vector<int64_t> shape(x.sizes().begin(), x.sizes().end() - 1);
  shape.push_back(heads_);
  shape.push_back(d_ / heads_);
  return x.reshape(shape).transpose(-3, -2);
}

torch::Tensor AttentionImpl::Attend(const torch::Tensor& qh, const torch::Tensor& kh, const torch::Tensor& vh,
                                    const torch::Tensor& mask_add) {
  const double scale = 1.0 / std::sqrt(static_cast<double>(d_ / heads_));
  // Few keys (temporal self-attention over T = 8, cross-agent over P = 11): broadcast products instead of matmul.
  // A batched matmul of hundreds of 8 x 12 matrices makes one BLAS call per matrix, whose fixed cost dominates
  // (perf on ATLAS); the broadcast form is a handful of vectorised element-wise kernels.
  const bool small = kh.size(-2) <= 16;
  auto scores = small ? (qh.unsqueeze(-2) * kh.unsqueeze(-3)).sum(-1) * scale
                      : torch::matmul(qh, kh.transpose(-2, -1)) * scale;
  if (mask_add.defined()) scores = scores + mask_add;
  auto attn = torch::softmax(scores, -1);
  auto out = (small ? (attn.unsqueeze(-1) * vh.unsqueeze(-3)).sum(-2) : torch::matmul(attn, vh))
                 .transpose(-3, -2);  // [..., Nq, h, dh]
  std::vector<int64_t> shape(out.sizes().begin(), out.sizes().end() - 2);
  shape.push_back(d_);
  return o->forward(out.reshape(shape));
}

// ---- Action DiT ------------------------------------------------------------------------------------------------
DitBlockImpl::DitBlockImpl(int d, int heads, int ffn_mult) : d_(d) {
  ln1 = register_module("ln1", Norm(d, false));
  ln2 = register_module("ln2", Norm(d, false));
  ln3 = register_module("ln3", Norm(d, false));
  ln4 = register_module("ln4", Norm(d, false));
  self_attn = register_module("self_attn", Attention(d, heads));
  world_attn = register_module("world_attn", Attention(d, heads));
  agent_attn = register_module("agent_attn", Attention(d, heads));
  ffn = register_module("ffn", nn::Sequential(nn::Linear(d, ffn_mult * d), nn::GELU(), nn::Linear(ffn_mult * d, d)));
  ada = register_module("ada", nn::Linear(d, 12 * d));
  ZeroInit(ada);
}

torch::Tensor DitBlockImpl::forward(torch::Tensor h, const torch::Tensor& c, const KeyValue& kv,
                                    const torch::Tensor& world_mask, const torch::Tensor& z,
                                    const torch::Tensor& z_mask, const torch::Tensor& z_any) {
  auto m = ada->forward(torch::silu(c)).unsqueeze(-2).chunk(12, -1);  // each [G,Pq,1,d]
  auto mod = [&m](const torch::Tensor& x, int i) { return x * (1 + m[3 * i + 1]) + m[3 * i]; };
  // 1. temporal self-attention over the T action tokens.
  auto x = mod(ln1->forward(h), 0);
  h = h + m[2] * self_attn->Attend(self_attn->Query(x), self_attn->Key(x), self_attn->Value(x), {});
  // 2. cross-attention to the world tokens; queries of all modes and participants of a scene share its K/V.
  x = mod(ln2->forward(h), 1);
  const int64_t S = kv.k.size(0);
  auto xs = x.reshape({S, -1, d_});
  auto wa = world_attn->Attend(world_attn->Query(xs), kv.k, kv.v, world_mask).reshape(h.sizes());
  h = h + m[5] * wa;
  // 3. masked cross-agent attention to the level k-1 strategy tokens (skipped at level 0).
  if (z.defined()) {
    x = mod(ln3->forward(h), 2);
    auto qh = agent_attn->Query(x);  // [G,Pq,h,T,dh]
    auto a = agent_attn->Attend(qh, agent_attn->Key(z), agent_attn->Value(z), z_mask);  // [G,Pq,T,d]
    h = h + m[8] * (a * z_any);  // all-masked rows contribute nothing
  }
  // 4. feed-forward.
  x = mod(ln4->forward(h), 3);
  return h + m[11] * ffn->forward(x);
}

ActionDitImpl::ActionDitImpl(int d, int heads, int blocks_count, int ffn_mult, bool level_embedding) : d_(d) {
  in = register_module("input", nn::Linear(kActionDim, d));
  pos = register_parameter("pos", torch::randn({kFutureSteps, d}) * 0.02);
  time_mlp = register_module("time_mlp", Mlp(64, d, d));
  state_mlp = register_module("state_mlp", Mlp(kStateDim, d, d));
  blocks = register_module("blocks", nn::ModuleList());
  for (int i = 0; i < blocks_count; ++i) blocks->push_back(DitBlock(d, heads, ffn_mult));
  final_ln = register_module("final_ln", Norm(d, false));
  final_ada = register_module("final_ada", nn::Linear(d, 2 * d));
  out = register_module("out", nn::Linear(d, kActionDim));
  ZeroInit(final_ada);
  ZeroInit(out);
  if (level_embedding) level_emb = register_parameter("level_emb", torch::zeros({kMaxLevels, d}));
}

torch::Tensor ActionDitImpl::LevelOffset(int level) const {
  if (!level_emb.defined() || level == 0) return torch::zeros({d_});
  if (level < 0 || level > kMaxLevels) throw Error("level " + std::to_string(level) + ": must be in 0..5");
  return level_emb[level - 1];
}

std::vector<KeyValue> ActionDitImpl::WorldKeyValues(const torch::Tensor& tokens) {
  std::vector<KeyValue> kv;
  for (const auto& m : *blocks) {
    auto* b = m->as<DitBlockImpl>();
    kv.push_back({b->world_attn->Key(tokens), b->world_attn->Value(tokens)});
  }
  return kv;
}

torch::Tensor ActionDitImpl::forward(const torch::Tensor& x, const torch::Tensor& r, const torch::Tensor& state,
                                     const std::vector<KeyValue>& kv, const torch::Tensor& world_mask,
                                     const torch::Tensor& z, const torch::Tensor& z_mask, const torch::Tensor& z_any,
                                     int level) {
  auto h = in->forward(x) + pos;
  auto c = time_mlp->forward(TimeFeatures(r)) + state_mlp->forward(state);
  if (level_emb.defined() && z.defined()) c = c + LevelOffset(level);
  size_t i = 0;
  for (const auto& m : *blocks) h = m->as<DitBlockImpl>()->forward(h, c, kv[i++], world_mask, z, z_mask, z_any);
  auto f = final_ada->forward(torch::silu(c)).unsqueeze(-2).chunk(2, -1);
  return out->forward(final_ln->forward(h) * (1 + f[1]) + f[0]);
}

// ---- world encoder ---------------------------------------------------------------------------------------------
EncoderLayerImpl::EncoderLayerImpl(int d, int heads, int ffn_mult) {
  ln1 = register_module("ln1", Norm(d, true));
  ln2 = register_module("ln2", Norm(d, true));
  attn = register_module("attn", Attention(d, heads));
  ffn = register_module("ffn", nn::Sequential(nn::Linear(d, ffn_mult * d), nn::GELU(), nn::Linear(ffn_mult * d, d)));
}

torch::Tensor EncoderLayerImpl::forward(torch::Tensor x, const torch::Tensor& mask_add) {
  auto y = ln1->forward(x);
  x = x + attn->Attend(attn->Query(y), attn->Key(y), attn->Value(y), mask_add);
  return x + ffn->forward(ln2->forward(x));
}

WorldEncoderImpl::WorldEncoderImpl(const ModelConfig& c) : lanes_(c.max_lane_chunks), participants_(c.NumParticipants()) {
  const int d = c.d_model;
  lane_point = register_module("lane_point", Mlp(kLanePointDim, d, d));
  lane_out = register_module("lane_out", Mlp(d, d, d));
  agent_mlp = register_module("agent_mlp", Mlp(kHistoryFrames * kHistoryDim + 5 + 2, d, d));
  command = register_module("command", nn::Linear(3, d));
  kind = register_parameter("kind", torch::randn({3, d}) * 0.02);
  layers = register_module("layers", nn::ModuleList());
  for (int i = 0; i < c.world_blocks; ++i) layers->push_back(EncoderLayer(d, c.heads, c.ffn_mult));
  final_ln = register_module("final_ln", Norm(d, true));
  forecast = register_module("forecast", Mlp(d, 2 * d, kFutureSteps * kActionDim));
}

std::pair<torch::Tensor, torch::Tensor> WorldEncoderImpl::forward(const Batch& b) {
  const int64_t S = b.Scenes();
  auto lane = std::get<0>(lane_point->forward(b.lanes).max(2));
  lane = lane_out->forward(lane) + kind[0];
  auto scale = torch::tensor({0.2f, 0.5f});
  auto agent = agent_mlp->forward(torch::cat({b.history, b.type, b.size * scale}, -1)) + kind[1];
  auto cmd = (command->forward(b.command) + kind[2]).unsqueeze(1);
  auto tokens = torch::cat({lane, agent, cmd}, 1);
  auto valid = torch::cat({b.lane_valid, b.valid, torch::ones({S, 1})}, 1) > 0.5;
  auto mask_add = MaskAdd(valid).view({S, 1, 1, -1});
  for (const auto& m : *layers) tokens = m->as<EncoderLayerImpl>()->forward(tokens, mask_add);
  tokens = final_ln->forward(tokens) * valid.unsqueeze(-1).to(torch::kFloat);
  return {tokens, valid};
}

torch::Tensor WorldEncoderImpl::Forecast(const torch::Tensor& tokens) {
  auto agents = tokens.slice(1, lanes_, lanes_ + participants_);
  return forecast->forward(agents).view({tokens.size(0), participants_, kFutureSteps, kActionDim});
}

// ---- strategy encoder ------------------------------------------------------------------------------------------
StrategyEncoderImpl::StrategyEncoderImpl(int d) { mlp = register_module("mlp", Mlp(kStrategyInputDim, d, d)); }

Strategy StrategyEncoderImpl::forward(const torch::Tensor& traj, const torch::Tensor& current,
                                      const torch::Tensor& size, const torch::Tensor& type,
                                      const torch::Tensor& valid) {
  const int64_t G = traj.size(0), P = traj.size(1);
  auto full = torch::cat({current.unsqueeze(2), traj}, 2);  // [G,P,T+1,3], key j
  auto xj = full.select(-1, 0).unsqueeze(1), yj = full.select(-1, 1).unsqueeze(1);
  auto hj = full.select(-1, 2).unsqueeze(1);  // [G,1,P,T+1]
  auto xi = current.select(-1, 0).view({G, P, 1, 1}), yi = current.select(-1, 1).view({G, P, 1, 1});
  auto hi = current.select(-1, 2).view({G, P, 1, 1});
  auto c = torch::cos(hi), s = torch::sin(hi);
  auto dx = xj - xi, dy = yj - yi, dh = hj - hi;  // [G,P,P,T+1]: key j seen from query i
  auto rel = torch::stack({(c * dx + s * dy) / 50.0, (-s * dx + c * dy) / 50.0, torch::cos(dh), torch::sin(dh)}, -1)
                 .flatten(3);
  auto scale = torch::tensor({0.2f, 0.5f});
  auto sz = (size * scale).unsqueeze(1).expand({G, P, P, 2});
  auto ty = type.unsqueeze(1).expand({G, P, P, 5});
  Strategy out;
  out.z = mlp->forward(torch::cat({rel, sz, ty}, -1));
  auto eye = torch::eye(P, torch::kBool).unsqueeze(0);
  auto visible = (valid > 0.5).unsqueeze(1).expand({G, P, P}).logical_and(eye.logical_not());
  out.mask_add = MaskAdd(visible).view({G, P, 1, 1, P});
  out.any = visible.any(-1).to(torch::kFloat).view({G, P, 1, 1});
  return out;
}

// ---- the whole net ---------------------------------------------------------------------------------------------
NetImpl::NetImpl(const ModelConfig& c) : config(c) {
  c.Validate();
  world = register_module("world", WorldEncoder(c));
  ego = register_module("ego_dit", ActionDit(c.d_model, c.heads, c.dit_blocks, c.ffn_mult, c.level_embedding));
  other = register_module("other_dit", ActionDit(c.d_model, c.heads, c.dit_blocks, c.ffn_mult, c.level_embedding));
  strategy = register_module("strategy", StrategyEncoder(c.d_model));
  action_mean = register_buffer("action_mean", torch::zeros({2, kFutureSteps, kActionDim}));
  action_std = register_buffer("action_std", torch::ones({2, kFutureSteps, kActionDim}));
}

std::pair<torch::Tensor, torch::Tensor> NetImpl::RoleStats() const {
  const int64_t N = config.max_agents;
  auto mean = torch::cat({action_mean.slice(0, 0, 1), action_mean.slice(0, 1, 2).expand({N, kFutureSteps, 3})});
  auto std = torch::cat({action_std.slice(0, 0, 1), action_std.slice(0, 1, 2).expand({N, kFutureSteps, 3})});
  return {mean, std};
}

torch::Tensor NetImpl::Normalise(const torch::Tensor& local) const {
  auto [mean, std] = RoleStats();
  return (local - mean) / std;
}

torch::Tensor NetImpl::Denormalise(const torch::Tensor& x) const {
  auto [mean, std] = RoleStats();
  return x * std + mean;
}

WorldContext NetImpl::FromTokens(const torch::Tensor& tokens, const torch::Tensor& valid) {
  WorldContext w;
  w.tokens = tokens;
  w.mask_add = MaskAdd(valid).view({tokens.size(0), 1, 1, -1});
  w.ego_kv = ego->WorldKeyValues(tokens);
  w.other_kv = other->WorldKeyValues(tokens);
  return w;
}

WorldContext NetImpl::Encode(const Batch& b) {
  auto [tokens, valid] = world->forward(b);
  return FromTokens(tokens, valid);
}

torch::Tensor NetImpl::Velocity(const WorldContext& w, const Batch& bg, const torch::Tensor& x,
                                const torch::Tensor& r, const Strategy* s) {
  auto sl = [](const torch::Tensor& t, int64_t a, int64_t e) { return t.defined() ? t.slice(1, a, e) : t; };
  const int64_t P = x.size(1);
  torch::Tensor z, zm, za;
  int level = 0;
  if (s) z = s->z, zm = s->mask_add, za = s->any, level = s->level;
  auto ve = ego->forward(sl(x, 0, 1), sl(r, 0, 1), sl(bg.state, 0, 1), w.ego_kv, w.mask_add, sl(z, 0, 1),
                         sl(zm, 0, 1), sl(za, 0, 1), level);
  auto vo = other->forward(sl(x, 1, P), sl(r, 1, P), sl(bg.state, 1, P), w.other_kv, w.mask_add, sl(z, 1, P),
                           sl(zm, 1, P), sl(za, 1, P), level);
  return torch::cat({ve, vo}, 1);
}

torch::Tensor NetImpl::Sample(const WorldContext& w, const Batch& bg, const torch::Tensor& noise, int steps,
                              Solver solver, const Strategy* s, double r_start) {
  auto x = noise;
  const double dt = r_start / steps;
  const auto shape = std::vector<int64_t>{noise.size(0), noise.size(1)};
  for (int i = 0; i < steps; ++i) {
    const double r = r_start - i * dt;
    auto v = Velocity(w, bg, x, torch::full(shape, r), s);
    if (solver == Solver::kHeun) {
      auto xp = x - dt * v;
      auto v2 = Velocity(w, bg, xp, torch::full(shape, r - dt), s);
      x = x - dt * 0.5 * (v + v2);
    } else {
      x = x - dt * v;
    }
  }
  return x;
}

Strategy NetImpl::MakeStrategyFromScene(const Batch& bg, const torch::Tensor& scene_poses) {
  return strategy->forward(scene_poses, bg.current, bg.size, bg.type, bg.valid);
}

Strategy NetImpl::MakeStrategy(const Batch& bg, const torch::Tensor& x_norm) {
  return MakeStrategyFromScene(bg, LocalToScene(Denormalise(x_norm), bg.current));
}

}  // namespace rewam::model::detail
