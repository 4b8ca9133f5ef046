// Training: world-encoder pretraining (future-world forecast), then conditional flow matching of the Action DiTs
// over the level-k hierarchy (paper eqs. 13-17), with resumable checkpoints.
//
// Level k-1 hypotheses that condition level k are the model's own few-step Euler samples, drawn without gradient
// (spec section 5 default); with probability teacher_forcing per scene the demonstrated trajectories are used
// instead (only for participants whose logged future covers all 8 steps).
//
// Batches and data parallelism: see the Trainer comment in model.h. The random draws of a step (flow noise, flow
// times, hypothesis noise, teacher-forcing coins) are drawn for the whole global batch from the one training
// generator, which every rank advances identically, and each rank keeps its rows; the masked means divide by the
// global batch's mask totals (exact integers), so the ranks' losses add up to the global-batch loss.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <optional>

#include "batched.h"
#include "distributed.h"
#include "net.h"
#include "rewam/core/error.h"

namespace rewam::model {

using detail::Batch;
using detail::Strategy;
using detail::WorldContext;

namespace {

const char* kStages[] = {"world", "level1", "levelk"};

int StageIndex(const std::string& s) { return s == "world" ? 0 : s == "level1" ? 1 : s == "levelk" ? 2 : 3; }

std::uint64_t SplitMix64(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

// FNV-1a (64 bit) over bytes.
std::uint64_t Fnv1a(const void* data, size_t bytes, std::uint64_t h = 1469598103934665603ULL) {
  const auto* p = static_cast<const unsigned char*>(data);
  for (size_t i = 0; i < bytes; ++i) h = (h ^ p[i]) * 1099511628211ULL;
  return h;
}
std::uint64_t Fnv1a(const std::vector<torch::Tensor>& tensors) {
  std::uint64_t h = Fnv1a(nullptr, 0);
  for (const auto& t0 : tensors) {
    const auto t = t0.contiguous();
    h = Fnv1a(t.data_ptr(), static_cast<size_t>(t.numel()) * t.element_size(), h);
  }
  return h;
}

// Participants with a loss term in Flow: valid, with at least one logged future step. [S,P]
torch::Tensor FlowMask(const torch::Tensor& valid, const torch::Tensor& future_valid) {
  return valid * (future_valid.sum(-1) > 0).to(torch::kFloat);
}
// The world forecast's (scene, participant, step) terms. [S,P,T]
torch::Tensor WorldMask(const torch::Tensor& valid, const torch::Tensor& future_valid) {
  return future_valid * valid.unsqueeze(-1);
}

struct FlowTerms {
  torch::Tensor ego, other;
};

// torch::optim::AdamW::step of libtorch 1.13 (amsgrad off) as one loop per parameter over its memory instead of
// about ten tensor operators per parameter; the same update and the same state objects (so checkpoints of the
// optimizer are unchanged):
//   p <- p (1 - lr wd);  m <- b1 m + (1 - b1) g;  v <- b2 v + (1 - b2) g^2;
//   p <- p - lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps),
// each step in float with the scalars rounded to float, in the order of libtorch's operators.
void AdamWStep(torch::optim::AdamW& opt) {
  torch::NoGradGuard no_grad;
  auto& states = opt.state();
  for (auto& group : opt.param_groups()) {
    const auto& o = static_cast<const torch::optim::AdamWOptions&>(group.options());
    if (o.amsgrad()) throw Error("train: amsgrad is not supported");
    const double b1 = std::get<0>(o.betas()), b2 = std::get<1>(o.betas());
    for (auto& p : group.params()) {
      if (!p.grad().defined()) continue;
      const std::string key = c10::guts::to_string(p.unsafeGetTensorImpl());
      auto it = states.find(key);
      if (it == states.end()) {
        auto st = std::make_unique<torch::optim::AdamWParamState>();
        st->step(0);
        st->exp_avg(torch::zeros_like(p, torch::MemoryFormat::Preserve));
        st->exp_avg_sq(torch::zeros_like(p, torch::MemoryFormat::Preserve));
        it = states.emplace(key, std::move(st)).first;
      }
      auto& st = static_cast<torch::optim::AdamWParamState&>(*it->second);
      st.step(st.step() + 1);
      const auto g = p.grad().contiguous();
      auto &m = st.exp_avg(), &v = st.exp_avg_sq();
      if (!p.is_contiguous() || !m.is_contiguous() || !v.is_contiguous() || p.scalar_type() != torch::kFloat)
        throw Error("train: AdamW expects contiguous float parameters");
      const double bc1 = 1 - std::pow(b1, st.step()), bc2 = 1 - std::pow(b2, st.step());
      const float decay = static_cast<float>(1 - o.lr() * o.weight_decay());
      const float fb1 = static_cast<float>(b1), fb2 = static_cast<float>(b2);
      const float c1 = static_cast<float>(1 - b1), c2 = static_cast<float>(1 - b2);
      const float sq2 = static_cast<float>(std::sqrt(bc2)), eps = static_cast<float>(o.eps());
      const float step = static_cast<float>(-(o.lr() / bc1));
      float* __restrict pp = p.data_ptr<float>();
      float* __restrict pm = m.data_ptr<float>();
      float* __restrict pv = v.data_ptr<float>();
      const float* __restrict pg = g.data_ptr<float>();
      const int64_t n = p.numel();
      for (int64_t i = 0; i < n; ++i) {
        if (o.weight_decay() != 0) pp[i] *= decay;
        pm[i] = pm[i] * fb1 + c1 * pg[i];
        pv[i] = pv[i] * fb2 + c2 * pg[i] * pg[i];
        pp[i] += step * pm[i] / (std::sqrt(pv[i]) / sq2 + eps);
      }
    }
  }
}

// torch::nn::utils::clip_grad_norm_ (2-norm over every gradient, coefficient max_norm / (norm + 1e-6) clamped at
// 1) with one pass over each gradient's memory; the sum of squares is accumulated in double.
void ClipGradNorm(const std::vector<torch::Tensor>& params, double max_norm) {
  torch::NoGradGuard no_grad;
  double sum = 0;
  std::vector<torch::Tensor> grads;
  for (const auto& p : params) {
    if (!p.grad().defined()) continue;
    if (!p.grad().is_contiguous() || p.grad().scalar_type() != torch::kFloat)
      throw Error("train: gradients must be contiguous float tensors");
    grads.push_back(p.grad());
    const float* g = grads.back().data_ptr<float>();
    for (int64_t i = 0, n = grads.back().numel(); i < n; ++i) sum += static_cast<double>(g[i]) * g[i];
  }
  const float coef = static_cast<float>(max_norm / (std::sqrt(sum) + 1e-6));
  if (!(coef < 1.0f)) return;
  for (auto& g : grads) {
    float* __restrict pg = g.data_ptr<float>();
    for (int64_t i = 0, n = g.numel(); i < n; ++i) pg[i] *= coef;
  }
}

}  // namespace

struct Trainer::State {
  State(const TrainConfig& c, Model m) : cfg(c), model(std::move(m)), gen(at::make_generator<at::CPUGeneratorImpl>(c.seed)) {}
  TrainConfig cfg;
  Model model;
  Batch data;
  int64_t n = 0;
  std::string stage = "world";
  int step = 0;
  std::string opt_stage;
  std::unique_ptr<torch::optim::AdamW> opt;
  at::Generator gen;
  std::unique_ptr<detail::DistGroup> group;  // null: one process
  bool verified = false;                     // the ranks' state was compared (first step)
  int64_t cursor = 0;                        // global batches drawn in the current stage
  std::string perm_key;                      // stage and epoch of `perm`
  torch::Tensor perm;
  // The batch of the current loss: its rows [slice_begin, slice_begin + S) of a global batch of global_scenes, and
  // the global batch's mask totals [world, ego, other], each clamped at 1.
  int64_t global_scenes = 0, slice_begin = 0;
  torch::Tensor totals;

  int rank() const { return group ? group->rank() : 0; }
  int world() const { return group ? group->size() : 1; }

  detail::NetImpl& net() { return *model.impl().net; }

  int StageSteps(const std::string& s) const {
    return s == "world" ? cfg.world_steps : s == "level1" ? cfg.level1_steps : s == "levelk" ? cfg.levelk_steps : 0;
  }

  std::vector<torch::Tensor> StageParameters(const std::string& s) {
    auto& n_ = net();
    std::vector<torch::Tensor> p;
    if (s == "world") {
      p = n_.world->parameters();
    } else {
      for (auto* m : {static_cast<torch::nn::Module*>(n_.ego.get()), static_cast<torch::nn::Module*>(n_.other.get()),
                      static_cast<torch::nn::Module*>(n_.strategy.get())})
        for (auto& t : m->parameters()) p.push_back(t);
    }
    return p;
  }

  void EnsureOptimizer(const std::string& s) {
    if (opt && opt_stage == s) return;
    const double lr = s == "world" ? cfg.world_lr : cfg.lr;
    opt = std::make_unique<torch::optim::AdamW>(StageParameters(s),
                                                torch::optim::AdamWOptions(lr).weight_decay(cfg.weight_decay));
    opt_stage = s;
    // The world encoder is frozen outside its own stage.
    for (auto& t : net().world->parameters()) t.set_requires_grad(s == "world");
  }

  // Linear warm-up, then cosine decay to 10% over the stage.
  double LearningRate(const std::string& s, int k) const {
    const double base = s == "world" ? cfg.world_lr : cfg.lr;
    const int total = std::max(1, StageSteps(s));
    if (k < cfg.warmup_steps) return base * (k + 1) / (cfg.warmup_steps + 1);
    const double f = std::min(1.0, static_cast<double>(k - cfg.warmup_steps) / std::max(1, total - cfg.warmup_steps));
    return base * (0.1 + 0.9 * 0.5 * (1.0 + std::cos(3.14159265358979323846 * f)));
  }

  // Global batch c of stage s (model.h): positions [(c mod E) B, (c mod E) B + B) of epoch floor(c / E)'s
  // permutation, E = floor(n / B) batches per epoch.
  torch::Tensor GlobalBatch(const std::string& s, int64_t c) {
    const int64_t B = std::min<int64_t>(cfg.batch_size, n), per_epoch = n / B;
    const int64_t epoch = c / per_epoch;
    const std::string key = s + "/" + std::to_string(epoch);
    if (key != perm_key) {
      auto g = at::make_generator<at::CPUGeneratorImpl>(
          SplitMix64(SplitMix64(SplitMix64(cfg.seed) ^ static_cast<std::uint64_t>(StageIndex(s))) ^
                     static_cast<std::uint64_t>(epoch)));
      perm = torch::randperm(n, g, torch::kLong);
      perm_key = key;
    }
    return perm.narrow(0, (c % per_epoch) * B, B);
  }

  // A normal (or uniform) draw for the current batch: the global batch's draw (first dimension global_scenes)
  // from the training generator, rows [slice_begin, slice_begin + sizes[0]).
  torch::Tensor Draw(c10::IntArrayRef sizes, bool normal) {
    std::vector<int64_t> g = sizes.vec();
    g[0] = global_scenes;
    auto t = normal ? torch::randn(g, gen, torch::kFloat) : torch::rand(g, gen, torch::kFloat);
    return g[0] == sizes[0] ? t : t.narrow(0, slice_begin, sizes[0]);
  }

  // One flow-matching term (paper eqs. 13-16) of every participant; `velocity` evaluates the DiTs on (x_r, r).
  FlowTerms Flow(const Batch& b, const torch::Tensor& x0,
                 const std::function<torch::Tensor(const torch::Tensor&, const torch::Tensor&)>& velocity) {
    const int64_t S = b.Scenes(), P = x0.size(1);
    auto eps = Draw(x0.sizes(), true);
    auto r = Draw({S, P}, false);
    auto rr = r.view({S, P, 1, 1});
    auto xr = (1 - rr) * x0 + rr * eps;
    auto u = eps - x0;
    auto v = velocity(xr, r);
    auto err = (v - u).pow(2).mean(-1);  // [S,P,T]
    auto fv = b.future_valid;
    auto li = (err * fv).sum(-1) / fv.sum(-1).clamp_min(1.0);  // [S,P]
    auto m = FlowMask(b.valid, fv);
    auto me = m.slice(1, 0, 1), mo = m.slice(1, 1, P);
    FlowTerms t;
    t.ego = (li.slice(1, 0, 1) * me).sum() / totals[1];
    t.other = (li.slice(1, 1, P) * mo).sum() / totals[2];
    return t;
  }

  torch::Tensor WorldLoss(const Batch& b, bool reference) {
    auto& n_ = net();
    auto tokens = reference ? n_.world->forward(b).first : detail::TrainWorldTokens(*n_.world, b).first;
    auto pred = n_.world->Forecast(tokens);
    auto target = n_.Normalise(b.future);
    auto mask = WorldMask(b.valid, b.future_valid);
    return ((pred - target).pow(2).mean(-1) * mask).sum() / totals[0];
  }

  // L_flow of one batch (header comment). `reference` evaluates the DiTs op by op with the modules of net.cc
  // instead of the batched TrainDits; both consume the same random draws in the same order.
  torch::Tensor ActionLoss(const Batch& b, int k_train, bool reference) {
    auto& n_ = net();
    torch::Tensor tokens, valid;
    {
      torch::NoGradGuard g;
      std::tie(tokens, valid) = reference ? n_.world->forward(b) : detail::TrainWorldTokens(*n_.world, b);
    }
    // The DiTs' world keys and values (and, batched, the state embedding) keep their gradient and are shared by
    // every term below.
    std::optional<WorldContext> w;
    std::optional<detail::TrainDits> dits;
    if (reference) w = n_.FromTokens(tokens, valid);
    else dits.emplace(n_, tokens, valid, b.state);
    const auto x0 = n_.Normalise(b.future) * b.future_valid.unsqueeze(-1);
    const auto alpha = LevelWeights(k_train, cfg.p);
    auto total = torch::zeros({});
    auto add = [&](const FlowTerms& t, double weight) {
      total = total + weight * (cfg.lambda_ego * t.ego + cfg.lambda_other * t.other);
    };
    // Level k's velocity and detached samples, given level k-1's strategy (null at level 0).
    auto term = [&](const Strategy* s, const detail::TrainDits::Level* lv) {
      return Flow(b, x0, [&](const torch::Tensor& x, const torch::Tensor& r) {
        return reference ? n_.Velocity(*w, b, x, r, s) : dits->Velocity(x, r, lv);
      });
    };
    auto sample = [&](const Strategy* s, const detail::TrainDits::Level* lv) {
      torch::NoGradGuard g;
      const auto noise = Draw(x0.sizes(), true);
      return reference ? n_.Sample(*w, b, noise, cfg.hypothesis_steps, Solver::kEuler, s)
                       : dits->Sample(noise, cfg.hypothesis_steps, Solver::kEuler, lv);
    };
    if (cfg.lambda_level0 > 0) add(term(nullptr, nullptr), cfg.lambda_level0);
    // Level 0 hypotheses (no interaction), detached.
    torch::Tensor hyp = sample(nullptr, nullptr);
    // Demonstrations in the scene frame, for teacher forcing.
    const auto full = (b.future_valid.sum(-1) >= kFutureSteps - 0.5).to(torch::kFloat).view(
        {b.Scenes(), -1, 1, 1});
    const auto demo = detail::LocalToScene(b.future, b.current);
    for (int k = 1; k <= k_train; ++k) {
      auto poses = detail::LocalToScene(n_.Denormalise(hyp), b.current).detach();
      if (cfg.teacher_forcing > 0) {
        auto use = (Draw({b.Scenes(), 1, 1, 1}, false) < cfg.teacher_forcing)
                       .to(torch::kFloat) * full;
        poses = use * demo + (1 - use) * poses;
      }
      Strategy s = n_.MakeStrategyFromScene(b, poses);
      s.level = k;
      std::optional<detail::TrainDits::Level> lv;
      if (!reference) lv = dits->PrepareLevel(s);
      const detail::TrainDits::Level* lp = lv ? &*lv : nullptr;
      add(term(&s, lp), alpha[k - 1]);
      if (k < k_train) hyp = sample(&s, lp);
    }
    return total;
  }

  // This rank's share of the loss of global batch `cursor` (its slice, the global mask totals).
  torch::Tensor Loss(const std::string& s, int k_train, bool reference) {
    const torch::Tensor global = GlobalBatch(s, cursor);
    global_scenes = global.size(0);
    slice_begin = global_scenes * rank() / world();
    const int64_t slice_end = global_scenes * (rank() + 1) / world();
    {
      torch::NoGradGuard g;
      const auto valid = data.valid.index_select(0, global), fv = data.future_valid.index_select(0, global);
      const auto m = FlowMask(valid, fv);
      totals = torch::stack({WorldMask(valid, fv).sum(), m.slice(1, 0, 1).sum(), m.slice(1, 1).sum()})
                   .clamp_min(1.0);
    }
    const Batch b = data.Index(global.narrow(0, slice_begin, slice_end - slice_begin));
    return s == "world" ? WorldLoss(b, reference) : ActionLoss(b, k_train, reference);
  }

  // Before the first step of a group: every rank must hold the same training scenes, train config, position and
  // parameters (a rank that resumed from another checkpoint, or started fresh, is an error on every rank).
  void VerifyGroup() {
    if (!group || verified) return;
    std::vector<std::pair<std::string, std::uint64_t>> facts = {
        {"the training scenes (every rank must read the same --train files)",
         Fnv1a({data.valid, data.history, data.state, data.lanes, data.future, data.future_valid})},
        {"the train config (thread counts aside)", [this] {
           TrainConfig c = cfg;
           c.threads = 1;
           const std::string j = TrainConfigToJson(c);
           return Fnv1a(j.data(), j.size());
         }()},
        {"the training position (stage, step)",
         static_cast<std::uint64_t>(StageIndex(stage)) << 48 ^ static_cast<std::uint64_t>(step) << 24 ^
             static_cast<std::uint64_t>(cursor)},
        {"the parameters and optimizer (every rank must resume from the same checkpoint; with --resume each rank "
         "reads --output)",
         Fnv1a([this] {
           std::vector<torch::Tensor> t;
           for (const auto& p : net().parameters()) t.push_back(p);
           for (const auto& p : net().buffers()) t.push_back(p);
           if (opt)
             for (const auto& p : StageParameters(opt_stage)) {
               const auto it = opt->state().find(c10::guts::to_string(p.unsafeGetTensorImpl()));
               if (it == opt->state().end()) continue;
               const auto& st = static_cast<const torch::optim::AdamWParamState&>(*it->second);
               t.push_back(st.exp_avg());
               t.push_back(st.exp_avg_sq());
             }
           return t;
         }())}};
    // Each 64-bit fact as four exact 16-bit doubles; the maximum of (x, -x) over the ranks is (max, -min).
    auto v = torch::zeros({2, static_cast<int64_t>(facts.size()), 4}, torch::kDouble);
    for (size_t i = 0; i < facts.size(); ++i)
      for (int q = 0; q < 4; ++q) {
        const double part = static_cast<double>((facts[i].second >> (16 * q)) & 0xffff);
        v[0][static_cast<int64_t>(i)][q] = part;
        v[1][static_cast<int64_t>(i)][q] = -part;
      }
    group->AllReduceMax(v, "comparing the ranks' state");
    for (size_t i = 0; i < facts.size(); ++i)
      if (!torch::equal(v[0][static_cast<int64_t>(i)], -v[1][static_cast<int64_t>(i)]))
        throw Error("distributed training: rank " + std::to_string(rank()) + ": the ranks disagree on " +
                    facts[i].first);
    verified = true;
  }

  // After backward of this rank's share `loss`: in a group, the stage's gradients become the global batch's (the
  // sums of the ranks' shares, one bucketed all-reduce, the loss in the last bucket). Returns the global loss.
  double GlobalLoss(const std::string& s, const torch::Tensor& loss, const std::string& what) {
    if (!group) return loss.item<double>();
    std::vector<torch::Tensor> sums;
    for (const auto& p : StageParameters(s))
      if (p.grad().defined()) sums.push_back(p.grad());
    sums.push_back(loss.detach().reshape({1}).clone());
    group->AllReduceSum(sums, what);
    return sums.back().item<double>();
  }

  // reference_loss: the op-by-op loss; reference_optimizer: libtorch's clip_grad_norm_ and AdamW::step (tests).
  double Step(const std::string& s, int k_train, int k, bool reference_loss = false,
              bool reference_optimizer = false) {
    EnsureOptimizer(s);
    const double lr = LearningRate(s, k);
    for (auto& g : opt->param_groups()) static_cast<torch::optim::AdamWOptions&>(g.options()).lr(lr);
    auto& n_ = net();
    n_.train();
    VerifyGroup();
    opt->zero_grad();
    torch::Tensor loss;
    {
      const auto blas_lock = detail::SerialiseBlasIfNeeded();  // released before the all-reduce below
      loss = Loss(s, k_train, reference_loss);
      loss.backward();
    }
    ++cursor;
    const double value = GlobalLoss(s, loss, "stage " + s + ", step " + std::to_string(k + 1) + ": the gradients");
    if (reference_optimizer) {
      if (cfg.grad_clip > 0) torch::nn::utils::clip_grad_norm_(StageParameters(s), cfg.grad_clip);
      opt->step();
    } else {
      if (cfg.grad_clip > 0) ClipGradNorm(StageParameters(s), cfg.grad_clip);
      AdamWStep(*opt);
    }
    return value;
  }
};

Trainer::Trainer(const TrainConfig& config, std::vector<SceneFeatures> train, const DistributedOptions& dist)
    : state_(std::make_unique<State>(config, Model(config.model, config.seed))) {
  config.Validate();
  dist.Validate();
  if (train.empty()) throw Error("train: no training scenes");
  if (static_cast<int64_t>(std::min<size_t>(static_cast<size_t>(config.batch_size), train.size())) <
      dist.world_size)
    throw Error("distributed training: the global batch (batch_size " + std::to_string(config.batch_size) +
                ", " + std::to_string(train.size()) + " training scenes) must have at least one scene per rank (" +
                std::to_string(dist.world_size) + " ranks)");
  at::set_num_threads(config.threads);
  state_->model.FitNormalisation(train);
  std::vector<const SceneFeatures*> ptrs;
  for (const auto& f : train) ptrs.push_back(&f);
  state_->data = detail::MakeBatch(ptrs, config.model);
  state_->n = static_cast<int64_t>(train.size());
  while (state_->stage != "done" && state_->StageSteps(state_->stage) == 0) {
    state_->stage = state_->stage == "world" ? "level1" : state_->stage == "level1" ? "levelk" : "done";
  }
  if (dist.world_size > 1) state_->group = std::make_unique<detail::DistGroup>(dist);
}

Trainer::~Trainer() = default;
Trainer::Trainer(Trainer&&) noexcept = default;
Trainer& Trainer::operator=(Trainer&&) noexcept = default;

const Model& Trainer::model() const { return state_->model; }
Model& Trainer::mutable_model() { return state_->model; }
std::string Trainer::stage() const { return state_->stage; }
int Trainer::step() const { return state_->step; }
int Trainer::rank() const { return state_->rank(); }
int Trainer::world_size() const { return state_->world(); }

double Trainer::Step(const std::string& stage, int k_train) { return state_->Step(stage, k_train, state_->step); }

double Trainer::StepForTest(const std::string& stage, int k_train, bool reference_loss,
                            bool reference_optimizer) {
  return state_->Step(stage, k_train, state_->step, reference_loss, reference_optimizer);
}

double Trainer::LossForTest(const std::string& stage, int k_train, bool reference, std::vector<float>* gradients) {
  State& st = *state_;
  st.EnsureOptimizer(stage);
  const auto rng = st.gen.get_state();
  st.VerifyGroup();
  st.opt->zero_grad();
  torch::Tensor loss;
  double value = 0;
  {
    const auto blas_lock = detail::SerialiseBlasIfNeeded();  // released before the all-reduce below
    loss = st.Loss(stage, k_train, reference);
    value = loss.item<double>();
    if (gradients || st.group) loss.backward();
  }
  if (gradients || st.group) value = st.GlobalLoss(stage, loss, "LossForTest");
  if (gradients) {
    gradients->clear();
    for (const auto& p : st.StageParameters(stage)) {
      const auto g = p.grad().defined() ? p.grad().contiguous() : torch::zeros_like(p);
      gradients->insert(gradients->end(), g.data_ptr<float>(), g.data_ptr<float>() + g.numel());
    }
  }
  st.opt->zero_grad();
  st.gen.set_state(rng);
  return value;
}

void Trainer::SaveCheckpoint(const std::string& path) const {
  torch::serialize::OutputArchive archive;
  WriteModelArchive(state_->model, archive);
  archive.write("trainer_config", detail::ConfigBytes(TrainConfigToJson(state_->cfg)));
  archive.write("trainer_stage", detail::ConfigBytes(state_->stage));
  archive.write("trainer_step", torch::tensor(static_cast<int64_t>(state_->step)));
  archive.write("trainer_rng", state_->gen.get_state());
  archive.write("trainer_cursor", torch::tensor(state_->cursor));
  if (state_->opt) {
    torch::serialize::OutputArchive opt_archive;
    state_->opt->save(opt_archive);
    archive.write("trainer_optimizer", opt_archive);
    archive.write("trainer_optimizer_stage", detail::ConfigBytes(state_->opt_stage));
  }
  const std::string tmp = path + ".tmp";
  try {
    archive.save_to(tmp);
  } catch (const std::exception& e) {
    throw Error("cannot write checkpoint '" + path + "': " + detail::FirstLine(e.what()));
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) throw Error("cannot rename '" + tmp + "' to '" + path + "'");
}

Trainer Trainer::Resume(const std::string& path, std::vector<SceneFeatures> train,
                        const DistributedOptions& dist) {
  torch::serialize::InputArchive archive;
  LoadArchive(archive, path, "checkpoint");
  torch::Tensor cfg_bytes, stage, step, rng;
  if (!archive.try_read("trainer_config", cfg_bytes) || !archive.try_read("trainer_stage", stage) ||
      !archive.try_read("trainer_step", step) || !archive.try_read("trainer_rng", rng))
    throw Error("'" + path + "': not a training checkpoint (a model file without trainer state)");
  const TrainConfig cfg = ParseTrainConfig(detail::BytesToString(cfg_bytes), path + ": trainer_config");
  Trainer t(cfg, std::move(train), dist);
  Model loaded = ReadModelArchive(archive, path);
  {
    torch::NoGradGuard g;
    auto dst = t.state_->net().named_parameters();
    for (const auto& p : loaded.impl().net->named_parameters()) dst[p.key()].copy_(p.value());
    auto dstb = t.state_->net().named_buffers();
    for (const auto& p : loaded.impl().net->named_buffers()) dstb[p.key()].copy_(p.value());
  }
  t.state_->stage = detail::BytesToString(stage);
  t.state_->step = static_cast<int>(step.item<int64_t>());
  t.state_->gen.set_state(rng);
  torch::Tensor cursor;
  t.state_->cursor = archive.try_read("trainer_cursor", cursor) ? cursor.item<int64_t>() : t.state_->step;
  torch::Tensor opt_stage;
  if (archive.try_read("trainer_optimizer_stage", opt_stage)) {
    const std::string s = detail::BytesToString(opt_stage);
    t.state_->EnsureOptimizer(s);
    torch::serialize::InputArchive opt_archive;
    archive.read("trainer_optimizer", opt_archive);
    t.state_->opt->load(opt_archive);
  }
  return t;
}

std::vector<std::string> Trainer::InitialiseFrom(const Model& from) {
  torch::NoGradGuard g;
  auto& net = state_->net();
  std::vector<std::string> kept;
  auto copy = [&](torch::OrderedDict<std::string, torch::Tensor> dst,
                  const torch::OrderedDict<std::string, torch::Tensor>& src, const char* what) {
    for (const auto& p : src) {
      const torch::Tensor* d = dst.find(p.key());
      if (!d)
        throw Error(std::string("init model: ") + what + " '" + p.key() + "' does not exist in the configured net");
      if (d->sizes() != p.value().sizes())
        throw Error(std::string("init model: ") + what + " '" + p.key() + "' has shape " +
                    c10::str(p.value().sizes()) + ", the configured net " + c10::str(d->sizes()));
      d->detach().copy_(p.value());
    }
    for (const auto& p : dst)
      if (!src.find(p.key())) kept.push_back(p.key());
  };
  copy(net.named_parameters(), from.impl().net->named_parameters(), "parameter");
  copy(net.named_buffers(), from.impl().net->named_buffers(), "buffer");
  return kept;
}

void Trainer::Run(const std::function<void(const TrainProgress&)>& progress,
                  const std::function<void(const std::string&, const Model&)>& validate,
                  const std::string& checkpoint_path) {
  State& st = *state_;
  auto remaining_total = [&st]() {
    int r = 0;
    bool after = false;
    for (const char* s : kStages) {
      if (s == st.stage) after = true, r += st.StageSteps(s) - st.step;
      else if (after) r += st.StageSteps(s);
    }
    return r;
  };
  bool ran = false;
  while (st.stage != "done") {
    ran = true;
    const std::string s = st.stage;
    const int total = st.StageSteps(s);
    const int k_train = s == "levelk" ? st.cfg.k_train : 1;
    auto start = std::chrono::steady_clock::now();
    int done_here = 0;
    double loss_acc = 0.0;
    int loss_n = 0;
    const bool lead = st.rank() == 0;  // logs, validates and writes checkpoints
    while (st.step < total) {
      st.cursor = st.step;
      loss_acc += st.Step(s, k_train, st.step);
      ++loss_n;
      ++st.step;
      ++done_here;
      const bool last = st.step == total;
      if (lead && progress && (st.step % st.cfg.log_every == 0 || last)) {
        const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
        TrainProgress p;
        p.stage = s;
        p.step = st.step;
        p.total = total;
        p.loss = loss_acc / loss_n;
        p.lr = st.LearningRate(s, st.step - 1);
        p.samples_per_second = secs > 0 ? done_here * std::min<double>(st.cfg.batch_size, st.n) / secs : 0.0;
        p.eta_seconds = done_here > 0 ? secs / done_here * remaining_total() : 0.0;
        for (const auto& t : st.StageParameters(s)) p.trained_parameters += t.numel();
        progress(p);
        loss_acc = 0.0;
        loss_n = 0;
      }
      if (lead && !checkpoint_path.empty() && st.cfg.checkpoint_every > 0 && st.step % st.cfg.checkpoint_every == 0 &&
          !last)
        SaveCheckpoint(checkpoint_path);
      if (lead && validate && st.cfg.val_every > 0 && st.step % st.cfg.val_every == 0 && !last)
        validate(s, st.model);
    }
    st.stage = s == "world" ? "level1" : s == "level1" ? "levelk" : "done";
    st.step = 0;
    while (st.stage != "done" && st.StageSteps(st.stage) == 0)
      st.stage = st.stage == "world" ? "level1" : st.stage == "level1" ? "levelk" : "done";
    st.cursor = 0;
    if (lead && validate) validate(s, st.model);
    if (lead && !checkpoint_path.empty()) SaveCheckpoint(checkpoint_path);
  }
  // A schedule with nothing left (every stage 0 steps, or resumed when done) still leaves its model file.
  if (!ran && st.rank() == 0 && !checkpoint_path.empty()) SaveCheckpoint(checkpoint_path);
  // No rank reports success before rank 0 has written the final checkpoint.
  if (st.group) st.group->Barrier("end of training");
}

}  // namespace rewam::model
