// Model: construction, planning (level-k recursion over M joint modes), checkpoints, external world tokens.
#include <cmath>
#include <cstring>
#include <dlfcn.h>
#include <zip.h>

#include <chrono>
#include <cstdio>
#include <memory>
#include <ctime>
#include <mutex>
#include <optional>

#include "fast.h"
#include "net.h"
#include "rewam/core/error.h"
#include "rewam/core/scene_io.h"

namespace rewam::model {

using detail::Batch;
using detail::Strategy;
using detail::WorldContext;

namespace {

double Ms(std::chrono::steady_clock::time_point a, std::chrono::steady_clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

// CPU time of the calling thread (ms): on a shared machine wall time also counts other processes' time slices.
double ThreadCpuMs() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return t.tv_sec * 1e3 + t.tv_nsec / 1e6;
}

void SaveArchive(torch::serialize::OutputArchive& archive, const std::string& path) {
  const std::string tmp = path + ".tmp";
  try {
    archive.save_to(tmp);
  } catch (const std::exception& e) {
    throw Error("cannot write '" + path + "': " + detail::FirstLine(e.what()));
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) throw Error("cannot rename '" + tmp + "' to '" + path + "'");
}

// Reads every entry of the zip archive at `path` to its end with libzip, which checks each entry's CRC-32 against
// the archive's directory (ZIP_CHECKCONS also checks the directory against the local headers). libtorch 1.13
// reads archives without checking CRCs and compiles the TorchScript sources inside them, so a damaged file would
// otherwise reach its parser (which can crash on it) before any of rewam's checks run.
void CheckArchiveIntegrity(const std::string& path, const std::string& what) {
  const std::string where = "cannot read " + what + " '" + path + "': ";
  auto message = [](int code) {
    zip_error_t e;
    zip_error_init_with_code(&e, code);
    const std::string text = zip_error_strerror(&e);
    zip_error_fini(&e);
    return text;
  };
  int code = 0;
  zip_t* raw = zip_open(path.c_str(), ZIP_RDONLY | ZIP_CHECKCONS, &code);
  if (!raw) throw Error(where + "not an intact archive (" + message(code) + ")");
  const std::unique_ptr<zip_t, void (*)(zip_t*)> archive(raw, zip_discard);
  const zip_int64_t n = zip_get_num_entries(raw, 0);
  std::vector<char> buffer(1 << 16);
  for (zip_int64_t i = 0; i < n; ++i) {
    const char* name = zip_get_name(raw, static_cast<zip_uint64_t>(i), 0);
    const std::string entry = name ? name : "#" + std::to_string(i);
    zip_file_t* f = zip_fopen_index(raw, static_cast<zip_uint64_t>(i), 0);
    if (!f) throw Error(where + "entry '" + entry + "': " + zip_strerror(raw));
    zip_int64_t got = 0;
    while ((got = zip_fread(f, buffer.data(), buffer.size())) > 0) {
    }
    const std::string why = got < 0 ? zip_file_strerror(f) : "";
    const int closed = zip_fclose(f);
    if (got < 0 || closed != 0)
      throw Error(where + "the file is corrupted (entry '" + entry + "': " + (got < 0 ? why : message(closed)) + ")");
  }
}

}  // namespace

void LoadArchive(torch::serialize::InputArchive& archive, const std::string& path, const std::string& what) {
  CheckArchiveIntegrity(path, what);
  try {
    archive.load_from(path);
  } catch (const std::exception& e) {
    throw Error("cannot read " + what + " '" + path + "': " + detail::FirstLine(e.what()));
  }
}

namespace detail {
// Debian's single-threaded OpenBLAS (libopenblas0-serial, which scripts/setup.sh installs for its speed on small
// matrices) is built without USE_LOCKING: sgemm calls from two threads at once share its buffers and return wrong
// results (OpenBLAS issues 2126 and 1755). LiveModel.ConcurrentPlansOnOneModelMatchSerialPlans failed 14 times in
// 20 on an AVX-512 machine with it, and 0 in 20 each with netlib's and ATLAS' BLAS preloaded. When a
// single-threaded OpenBLAS is loaded (openblas_get_parallel() == 0), inference calls on any model therefore run
// one at a time; the planner's refinement and selection stay parallel. Training steps take the same lock around
// their forward and backward passes (ranks run as threads of one process in the data-parallel tests).
std::unique_lock<std::mutex> SerialiseBlasIfNeeded() {
  static const bool needed = [] {
    using GetParallel = int (*)();
    const auto f = reinterpret_cast<GetParallel>(dlsym(RTLD_DEFAULT, "openblas_get_parallel"));
    return f != nullptr && f() == 0;
  }();
  static std::mutex m;
  return needed ? std::unique_lock<std::mutex>(m) : std::unique_lock<std::mutex>();
}
}  // namespace detail

void SetThreads(int threads) {
  if (threads < 1) throw Error("threads: must be >= 1");
  at::set_num_threads(threads);
}

Model::Model(const ModelConfig& config, std::uint64_t seed) {
  config.Validate();
  torch::manual_seed(seed);  // parameter initialisation draws from the global generator
  impl_ = std::make_unique<Impl>(config);
}
Model::Model(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Model::~Model() = default;
Model::Model(Model&&) noexcept = default;
Model& Model::operator=(Model&&) noexcept = default;

const ModelConfig& Model::Config() const { return impl_->config; }

namespace {
// FNV-1a (64 bit) over every parameter's and buffer's name and float32 bytes, in the module's order: the archive's
// "rewam_weights_checksum". A flipped byte in the weights changes it; the check runs on what was loaded.
std::int64_t WeightsChecksum(detail::Net& net, std::string* non_finite) {
  std::uint64_t h = 1469598103934665603ull;
  auto mix = [&h](const unsigned char* p, std::size_t n) {
    for (std::size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 1099511628211ull;
  };
  auto add = [&](const std::string& name, const torch::Tensor& t) {
    mix(reinterpret_cast<const unsigned char*>(name.data()), name.size());
    const torch::Tensor c = t.detach().contiguous().to(torch::kFloat);
    const float* f = c.data_ptr<float>();
    for (int64_t i = 0; i < c.numel(); ++i)
      if (!std::isfinite(f[i]) && non_finite != nullptr && non_finite->empty()) *non_finite = name;
    mix(reinterpret_cast<const unsigned char*>(f), static_cast<std::size_t>(c.numel()) * sizeof(float));
  };
  for (const auto& p : net->named_parameters()) add(p.key(), p.value());
  for (const auto& b : net->named_buffers()) add(b.key(), b.value());
  std::int64_t out = 0;
  std::memcpy(&out, &h, sizeof(out));
  return out;
}
}  // namespace

void WriteModelArchive(const Model& model, torch::serialize::OutputArchive& archive) {
  model.impl().net->save(archive);
  archive.write("rewam_format_version", torch::tensor(static_cast<int64_t>(kModelFormatVersion)));
  archive.write("rewam_model_config", detail::ConfigBytes(ModelConfigToJson(model.Config())));
  archive.write("rewam_weights_checksum", torch::tensor(WeightsChecksum(model.impl().net, nullptr)));
}

namespace {
// The archive's scalar integer `key` (a one-element integer tensor), else rewam::Error naming it.
std::int64_t ScalarInteger(const torch::Tensor& t, const char* key, const std::string& path) {
  if (t.numel() != 1 || !c10::isIntegralType(t.scalar_type(), /*includeBool=*/false))
    throw Error("'" + path + "': " + key + " must be one integer");
  return t.item<int64_t>();
}
}  // namespace

Model ReadModelArchive(torch::serialize::InputArchive& archive, const std::string& path) {
  torch::Tensor version, config_bytes;
  if (!archive.try_read("rewam_format_version", version) || !archive.try_read("rewam_model_config", config_bytes))
    throw Error("'" + path + "': not a rewam model (no format version or config)");
  const std::int64_t format = ScalarInteger(version, "rewam_format_version", path);
  if (format != kModelFormatVersion)
    throw Error("'" + path + "': model format version " + std::to_string(format) + " (this build reads " +
                std::to_string(kModelFormatVersion) + ")");
  if (config_bytes.dim() != 1 || config_bytes.scalar_type() != torch::kUInt8)
    throw Error("'" + path + "': rewam_model_config must be a byte string (1-d uint8 tensor)");
  const ModelConfig config = ModelConfigFromJson(detail::BytesToString(config_bytes), path + ": config");
  Model model(config);
  try {
    model.impl().net->load(archive);
  } catch (const std::exception& e) {
    throw Error("'" + path + "': weights do not match the config: " + detail::FirstLine(e.what()));
  }
  std::string non_finite;
  const std::int64_t computed = WeightsChecksum(model.impl().net, &non_finite);
  if (!non_finite.empty())
    throw Error("'" + path + "': the weights hold NaN or infinite values (first in '" + non_finite + "')");
  // Files written before the checksum existed have none and load as they are.
  torch::Tensor stored;
  if (archive.try_read("rewam_weights_checksum", stored) &&
      ScalarInteger(stored, "rewam_weights_checksum", path) != computed)
    throw Error("'" + path + "': the weights do not match their checksum: the file is corrupted");
  return model;
}

Model Model::Load(const std::string& path) {
  torch::serialize::InputArchive archive;
  LoadArchive(archive, path, "model");
  return ReadModelArchive(archive, path);
}

void Model::Save(const std::string& path) const {
  torch::serialize::OutputArchive archive;
  WriteModelArchive(*this, archive);
  SaveArchive(archive, path);
}

std::vector<float> Model::FlatParameters() const {
  std::vector<float> out;
  auto add = [&out](const torch::Tensor& t) {
    auto c = t.detach().contiguous().to(torch::kFloat);
    out.insert(out.end(), c.data_ptr<float>(), c.data_ptr<float>() + c.numel());
  };
  for (const auto& p : impl_->net->named_parameters()) add(p.value());
  for (const auto& b : impl_->net->named_buffers()) add(b.value());
  return out;
}

void Model::RandomizeParameters(std::uint64_t seed, float scale) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(seed);
  torch::NoGradGuard g;
  for (auto& p : impl_->net->parameters()) p.copy_(torch::randn(p.sizes(), gen, torch::kFloat) * scale);
}

std::int64_t Model::ParameterCount() const {
  std::int64_t n = 0;
  for (const auto& p : impl_->net->parameters()) n += p.numel();
  return n;
}

void Model::FitNormalisation(const std::vector<SceneFeatures>& scenes) {
  // Mean and standard deviation per role (ego, other), step and channel over valid steps; std floored at 0.01.
  double sum[2][kFutureSteps][3] = {}, sq[2][kFutureSteps][3] = {}, n[2][kFutureSteps] = {};
  for (const SceneFeatures& f : scenes)
    for (int i = 0; i < f.valid.size(); ++i) {
      if (f.valid(i) < 0.5f) continue;
      const int role = i == 0 ? 0 : 1;
      for (int t = 0; t < kFutureSteps; ++t) {
        if (f.future_valid(i, t) < 0.5f) continue;
        n[role][t] += 1;
        for (int c = 0; c < 3; ++c) {
          const double v = f.future(i, 3 * t + c);
          sum[role][t][c] += v;
          sq[role][t][c] += v * v;
        }
      }
    }
  auto mean = torch::zeros({2, kFutureSteps, 3}), std = torch::ones({2, kFutureSteps, 3});
  for (int role = 0; role < 2; ++role)
    for (int t = 0; t < kFutureSteps; ++t) {
      if (n[role][t] < 2) continue;
      for (int c = 0; c < 3; ++c) {
        const double m = sum[role][t][c] / n[role][t];
        const double var = std::max(0.0, sq[role][t][c] / n[role][t] - m * m);
        mean[role][t][c] = m;
        std[role][t][c] = std::max(0.01, std::sqrt(var));
      }
    }
  torch::NoGradGuard g;
  impl_->net->action_mean.copy_(mean);
  impl_->net->action_std.copy_(std);
}

Eigen::MatrixXf Model::WorldTokens(const SceneFeatures& features) const {
  c10::InferenceMode guard;
  const auto blas_lock = detail::SerialiseBlasIfNeeded();
  const Batch b = detail::MakeBatch({&features}, impl_->config);
  return detail::ToEigen(impl_->net->world->forward(b).first[0]);
}

namespace {

void CheckWorldTokens(const detail::NetImpl& net, const Eigen::MatrixXf& external) {
  if (external.cols() != net.config.d_model || external.rows() < 1)
    throw Error("world_tokens: expected L_v x " + std::to_string(net.config.d_model) + ", got " +
                std::to_string(external.rows()) + " x " + std::to_string(external.cols()));
  if (!external.allFinite()) throw Error("world_tokens: not finite");
}

WorldContext Context(detail::NetImpl& net, const Batch& b, const Eigen::MatrixXf* external) {
  if (!external) return net.Encode(b);
  CheckWorldTokens(net, *external);
  auto tokens = detail::ToTensor(*external).unsqueeze(0);
  return net.FromTokens(tokens, torch::ones({1, tokens.size(1)}, torch::kBool));
}

}  // namespace

Eigen::MatrixXf Model::Velocity(const SceneFeatures& features, const VelocityQuery& q) const {
  c10::InferenceMode guard;
  const auto blas_lock = detail::SerialiseBlasIfNeeded();
  auto& net = *impl_->net;
  const int P = impl_->config.NumParticipants();
  if (q.x.rows() != P || q.x.cols() != kFutureSteps * 3) throw Error("VelocityQuery.x: expected P x 24");
  const Batch b = detail::MakeBatch({&features}, impl_->config);
  const WorldContext w = net.Encode(b);
  auto x = detail::ToTensor(q.x).view({1, P, kFutureSteps, 3});
  auto r = torch::full({1, P}, q.r);
  Strategy s;
  if (q.interaction) {
    if (q.strategy.rows() != P || q.strategy.cols() != kFutureSteps * 3)
      throw Error("VelocityQuery.strategy: expected P x 24");
    s = net.MakeStrategyFromScene(b, detail::ToTensor(q.strategy).view({1, P, kFutureSteps, 3}));
  }
  auto v = net.Velocity(w, b, x, r, q.interaction ? &s : nullptr);
  return detail::ToEigen(v.view({P, kFutureSteps * 3}));
}

PlanResult Model::Plan(const Scene& scene, const PlanOptions& options) const {
  return Plan(ExtractFeatures(scene, impl_->config), options);
}

PlanResult Model::Plan(const SceneFeatures& f, const PlanOptions& o) const {
  c10::InferenceMode guard;
  const auto blas_lock = detail::SerialiseBlasIfNeeded();
  auto& net = *impl_->net;
  const ModelConfig& c = impl_->config;
  const int K = o.levels >= 0 ? o.levels : c.levels;
  const int M = o.modes > 0 ? o.modes : c.modes;
  const int S_last = o.flow_steps > 0 ? o.flow_steps : c.flow_steps;
  int S_mid = o.intermediate_flow_steps > 0 ? o.intermediate_flow_steps : c.intermediate_flow_steps;
  if (S_mid <= 0) S_mid = S_last;
  const Solver solver = o.solver >= 0 ? static_cast<Solver>(o.solver) : c.solver;
  if (K > kMaxLevels) throw Error("levels: must be in 0..5");
  if (!(o.truncate_at == 0.0 || (o.truncate_at > 0.0 && o.truncate_at < 1.0)))
    throw Error("truncate_at: must be 0 (off) or in (0, 1), got " + std::to_string(o.truncate_at));
  const int P = c.NumParticipants();

  PlanResult result;
  result.ids = f.ids;
  for (int i = 0; i < P; ++i) result.valid.push_back(f.valid(i) > 0.5f);

  auto t0 = std::chrono::steady_clock::now();
  const double c0 = ThreadCpuMs();
  const Batch b = detail::MakeBatch({&f}, c);
  const Batch bg = b.Repeat(M);
  auto gen = at::make_generator<at::CPUGeneratorImpl>(o.seed);
  if (!(o.noise_scale > 0.0 && o.noise_scale <= 1.0))
    throw Error("noise_scale: must be in (0, 1], got " + std::to_string(o.noise_scale));
  auto noise = torch::randn({M, P, kFutureSteps, 3}, gen, torch::kFloat);
  if (o.noise_scale != 1.0) noise.mul_(o.noise_scale);
  const double r0 = o.truncate_at;
  // Level k's start: mode m's noise at r = 1, or (truncated, k >= 1) level k-1's sample re-noised at r0.
  auto start = [&](int k, const torch::Tensor& prev, const torch::Tensor& eps) {
    return k >= 1 && r0 > 0 ? std::make_pair((1 - r0) * prev + r0 * eps, r0) : std::make_pair(eps, 1.0);
  };
  std::vector<torch::Tensor> levels;  // [M,P,T,3] per level
  // The reference path keeps the training modules' mode-major layout; the fast path is participant-major inside.
  std::optional<WorldContext> w;
  std::optional<detail::FastDits> dits;
  torch::Tensor eps = noise;
  if (o.reference_path) {
    w = Context(net, b, o.world_tokens);
  } else {
    torch::Tensor tokens, valid;
    if (o.world_tokens) {
      CheckWorldTokens(net, *o.world_tokens);
      tokens = detail::ToTensor(*o.world_tokens).unsqueeze(0);
      valid = torch::ones({1, tokens.size(1)}, torch::kBool);
    } else {
      std::tie(tokens, valid) = net.world->forward(b);
    }
    dits.emplace(net, tokens, valid, b.state[0], M);
    eps = noise.permute({1, 0, 2, 3}).contiguous();
  }
  result.world_ms = Ms(t0, std::chrono::steady_clock::now());
  result.world_cpu_ms = ThreadCpuMs() - c0;
  auto mode_major = [&](const torch::Tensor& t) { return o.reference_path ? t : t.permute({1, 0, 2, 3}); };
  torch::Tensor x;
  for (int k = 0; k <= K; ++k) {
    auto a = std::chrono::steady_clock::now();
    const double ca = ThreadCpuMs();
    const int steps = k == K ? S_last : S_mid;
    const auto [x_start, r_start] = start(k, x, eps);
    const bool interact = k > 0 && o.interaction;
    std::optional<Strategy> s;
    if (interact) {
      torch::Tensor hypotheses = mode_major(x);
      if (o.oracle_strategies) {
        const auto full =
            (bg.future_valid.sum(-1) >= kFutureSteps - 0.5).to(torch::kFloat).view({M, P, 1, 1});
        hypotheses = full * net.Normalise(bg.future) + (1 - full) * hypotheses;
      }
      s = net.MakeStrategy(bg, hypotheses);
      s->level = k;
    }
    if (o.reference_path) {
      x = net.Sample(*w, bg, x_start, steps, solver, s ? &*s : nullptr, r_start);
    } else {
      std::optional<detail::FastDits::Level> level;
      if (s) level = dits->PrepareLevel(*s);
      x = dits->Sample(x_start, r_start, steps, solver, level ? &*level : nullptr);
    }
    levels.push_back(mode_major(x));
    result.level_ms.push_back(Ms(a, std::chrono::steady_clock::now()));
    result.level_cpu_ms.push_back(ThreadCpuMs() - ca);
  }
  for (const auto& xl : levels) {
    auto scene = detail::LocalToScene(net.Denormalise(xl), bg.current).contiguous();
    const float* p = scene.data_ptr<float>();
    LevelPrediction lp;
    lp.poses.assign(M, std::vector<std::vector<Pose2>>(P, std::vector<Pose2>(kFutureSteps)));
    for (int m = 0; m < M; ++m)
      for (int i = 0; i < P; ++i)
        for (int t = 0; t < kFutureSteps; ++t) {
          const float* q = p + ((static_cast<int64_t>(m) * P + i) * kFutureSteps + t) * 3;
          lp.poses[m][i][t] = Pose2(q[0], q[1], q[2]);
        }
    result.levels.push_back(std::move(lp));
  }
  return result;
}

Eigen::MatrixXf ReadWorldTokens(const std::string& path) {
  torch::Tensor t;
  try {
    torch::load(t, path);
  } catch (const std::exception& e) {
    throw Error("cannot read world tokens '" + path + "': " + detail::FirstLine(e.what()));
  }
  if (t.dim() != 2) throw Error("world tokens '" + path + "': expected a 2-D tensor L_v x d");
  return detail::ToEigen(t);
}

void WriteWorldTokens(const std::string& path, const Eigen::MatrixXf& tokens) {
  const std::string tmp = path + ".tmp";
  try {
    torch::save(detail::ToTensor(tokens), tmp);
  } catch (const std::exception& e) {
    throw Error("cannot write world tokens '" + path + "': " + detail::FirstLine(e.what()));
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) throw Error("cannot rename '" + tmp + "'");
}

}  // namespace rewam::model
