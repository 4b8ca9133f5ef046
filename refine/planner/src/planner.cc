// Plan-and-refine (planner.h; docs/planning.md).
#include "rewam/planner/planner.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <sstream>

#include "rewam/core/error.h"

namespace rewam::refine {
namespace {

constexpr double kWorldHorizon = 5.0;  // s, the log-replay observation's span
constexpr double kWorldStep = 0.1;

double CpuMs() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return 1e3 * static_cast<double>(ts.tv_sec) + 1e-6 * static_cast<double>(ts.tv_nsec);
}

class StageTimer {
 public:
  StageTimer() : wall_(std::chrono::steady_clock::now()), cpu_(CpuMs()) {}
  [[nodiscard]] StageTime Elapsed() const {
    return {std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - wall_).count(),
            CpuMs() - cpu_};
  }

 private:
  std::chrono::steady_clock::time_point wall_;
  double cpu_;
};

// A box-centre trajectory from t = 0 sampled every kWorldStep to kWorldHorizon (constant velocity after its end),
// with velocities by differences.
std::vector<ObjectState> FutureStates(const Trajectory& from_zero) {
  const auto& pts = from_zero.Points();
  Vec2 v_end(0, 0);
  if (pts.size() >= 2) {
    const auto& a = pts[pts.size() - 2];
    const auto& b = pts.back();
    v_end = (b.pose.Position() - a.pose.Position()) / (b.t - a.t);
  }
  const int n = static_cast<int>(std::lround(kWorldHorizon / kWorldStep));
  std::vector<Pose2> poses;
  for (int k = 0; k <= n; ++k) {
    const double t = kWorldStep * k;
    if (t <= from_zero.EndTime() + 1e-9) {
      poses.push_back(from_zero.PoseAt(t));
    } else {
      const Pose2& e = pts.back().pose;
      const Vec2 p = e.Position() + v_end * (t - from_zero.EndTime());
      poses.emplace_back(p.x(), p.y(), e.heading);
    }
  }
  std::vector<ObjectState> out;
  for (int k = 1; k <= n; ++k) {
    const int lo = k - 1, hi = std::min(k + 1, n);
    const Vec2 v = (poses[static_cast<size_t>(hi)].Position() - poses[static_cast<size_t>(lo)].Position()) /
                   (kWorldStep * (hi - lo));
    ObjectState s;
    s.t = kWorldStep * k;
    s.pose = poses[static_cast<size_t>(k)];
    s.vx = v.x();
    s.vy = v.y();
    out.push_back(s);
  }
  return out;
}

Trajectory ConstantVelocity(const ObjectState& s) {
  std::vector<TrajectoryPoint> pts{{0.0, s.pose}};
  pts.push_back(
      {kWorldHorizon, Pose2(s.pose.x + s.vx * kWorldHorizon, s.pose.y + s.vy * kWorldHorizon, s.pose.heading)});
  return Trajectory(std::move(pts), "constant-velocity forecast");
}

// An agent's sampled poses (8 at 0.5 s) after its pose at t = 0, as a box-centre trajectory.
Trajectory AgentTrajectory(const Pose2& at_zero, const std::vector<Pose2>& poses) {
  std::vector<TrajectoryPoint> pts{{0.0, at_zero}};
  for (size_t t = 0; t < poses.size(); ++t) pts.push_back({kNavsimInterval * static_cast<double>(t + 1), poses[t]});
  return Trajectory(std::move(pts), "agent prediction");
}

std::string Num(double v, int digits = 3) {
  std::ostringstream s;
  s.precision(digits);
  s << std::fixed << v;
  return s.str();
}

// NC DAC (5 TTC + 5 EP + 2 C) / 12 with the candidate's worst-case NC and the given TTC term (Aggregation).
double RuleScore(const CandidateScore& c, double ttc) {
  return c.worst_nc * c.dac * (5.0 * ttc + 5.0 * c.ep + 2.0 * c.comfort) / 12.0;
}

// The selection features of the final candidates (SelectionFeatureNames, planner.h).
void SelectionFeatures(const std::vector<std::vector<Pose2>>& candidates, const std::vector<bool>& kept_raw,
                       std::vector<CandidateScore>* scores) {
  const size_t M = scores->size();
  double best_worst = -1.0, max_progress = 0.0;
  std::vector<double> worst_score(M);
  for (size_t i = 0; i < M; ++i) {
    const CandidateScore& c = (*scores)[i];
    worst_score[i] = RuleScore(c, c.worst_ttc);
    best_worst = std::max(best_worst, worst_score[i]);
    max_progress = std::max(max_progress, c.progress_m);
  }
  for (size_t i = 0; i < M; ++i) {
    CandidateScore& c = (*scores)[i];
    double mean_nc = 0.0, min_ep = 1.0, fails = 0.0;
    for (const WorldScore& w : c.worlds) {
      mean_nc += w.scores.nc;
      min_ep = std::min(min_ep, w.scores.ep);
      if (w.scores.nc < 1.0) fails += 1.0;
    }
    const double n = static_cast<double>(c.worlds.size());
    double consensus = 0.0;
    for (size_t j = 0; j < M; ++j) {
      if (j == i) continue;
      const auto& a = candidates[i];
      const auto& b = candidates[j];
      double d = 0.0;
      for (size_t t = 0; t < a.size() && t < b.size(); ++t) d += (a[t].Position() - b[t].Position()).norm();
      consensus += d / static_cast<double>(std::max<size_t>(1, std::min(a.size(), b.size())));
    }
    if (M > 1) consensus /= static_cast<double>(M - 1);
    const eval::SubScores& own = c.worlds[static_cast<size_t>(c.mode)].scores;
    c.features = {c.worst_nc,
                  mean_nc / n,
                  c.worst_ttc,
                  c.mean_ttc,
                  c.ep,
                  min_ep,
                  c.dac,
                  c.ddc,
                  c.comfort,
                  c.expected_pdms,
                  own.pdms,
                  worst_score[i],
                  worst_score[i] - best_worst,
                  max_progress > 0.0 ? c.progress_m / max_progress : 0.0,
                  consensus,
                  fails / n,
                  c.constant_velocity.nc,
                  c.constant_velocity.ttc,
                  c.constant_velocity.pdms,
                  i < kept_raw.size() && kept_raw[i] ? 1.0 : 0.0};
  }
}

// Whether each agent of each mode can come near some mode's ego sample (PlannerOptions::agent_refine_radius):
// near[m][a] when its sample, or its constant-velocity path from its state at t = 0, comes near: at some t on a 0.1 s
// grid over [0, T] and some Delta in {0, 0.1, .., 0.9} s (the PDM Score's TTC compares the ego at t, moved ahead by v_t
// Delta, with the agents at t + Delta), the distance between the ego's rear axle at t and the agent's box centre at t +
// Delta is at most radius + v_t Delta + the ego's box diagonal + half the agent's. That sum bounds the distance between
// the two boxes from below (the rear axle lies in the ego's box), so an agent that is not near stays more than `radius`
// from every ego sample's box, TTC projection included. Poses between t = 0 (the initial states) and a trajectory's
// first point are interpolated linearly.
std::vector<std::vector<bool>> AgentsNearEgo(const std::vector<ModeInput>& inputs, const Pose2& ego0,
                                             const VehicleParameters& ego_vehicle, double radius, double horizon) {
  constexpr double kStep = 0.1, kTtcReach = 0.9;
  const auto pose_at = [](const Trajectory& tr, const Pose2& p0, double t) {
    if (tr.Empty()) return p0;
    const double t1 = tr.StartTime();
    if (t >= t1 || t1 <= 0.0) return tr.PoseAt(t);
    const Pose2 p1 = tr.PoseAt(t1);
    const double w = t / t1;
    return Pose2(p0.x + w * (p1.x - p0.x), p0.y + w * (p1.y - p0.y), p0.heading);
  };
  const int steps = static_cast<int>(std::lround(horizon / kStep));
  const int reach = static_cast<int>(std::lround(kTtcReach / kStep));
  const double ego_extent = std::hypot(ego_vehicle.length, ego_vehicle.width);
  // The ego samples on the grid, with their speed over the step ending at t (the first step: the next one).
  std::vector<std::vector<Pose2>> ego(inputs.size());
  for (size_t m = 0; m < inputs.size(); ++m)
    for (int k = 0; k <= steps; ++k) ego[m].push_back(pose_at(inputs[m].ego, ego0, k * kStep));
  const auto speed = [&](size_t m, int k) {
    const int k1 = std::max(k, 1);
    const Pose2& a = ego[m][static_cast<size_t>(k1 - 1)];
    const Pose2& b = ego[m][static_cast<size_t>(k1)];
    return std::hypot(b.x - a.x, b.y - a.y) / kStep;
  };
  std::vector<std::vector<bool>> near(inputs.size());
  for (size_t m = 0; m < inputs.size(); ++m) {
    for (const AgentTrack& track : inputs[m].agents) {
      const double bound0 = radius + ego_extent + 0.5 * std::hypot(track.agent.length, track.agent.width);
      // AgentTrack::initial is at the rear axle for vehicles (AgentInitialState); the prediction is of the centre.
      const Pose2 center0 = track.agent.type == AgentType::kPedestrian
                                ? track.initial.pose
                                : VehicleParameters::FromBox(track.agent.length, track.agent.width)
                                      .CenterFromRearAxle(track.initial.pose);
      // Two paths stand for the agent: its sample, and its constant-velocity path from its state at t = 0 (the
      // refinement starts from that state, so a sample it cannot follow is pulled towards it).
      std::vector<Pose2> agent, constant_velocity;
      const double v0 = track.initial.speed;
      for (int k = 0; k <= steps; ++k) {
        const double t = k * kStep;
        agent.push_back(pose_at(track.agent.center, center0, t));
        constant_velocity.emplace_back(center0.x + v0 * t * std::cos(center0.heading),
                                       center0.y + v0 * t * std::sin(center0.heading), center0.heading);
      }
      bool is_near = false;
      for (const std::vector<Pose2>* path : {&agent, &constant_velocity}) {
        for (size_t e = 0; e < ego.size() && !is_near; ++e) {
          for (int k = 0; k <= steps && !is_near; ++k) {
            const double v = speed(e, k);
            for (int d = 0; d <= reach && k + d <= steps && !is_near; ++d) {
              const Pose2& p = (*path)[static_cast<size_t>(k + d)];
              const Pose2& q = ego[e][static_cast<size_t>(k)];
              is_near = std::hypot(p.x - q.x, p.y - q.y) <= bound0 + v * d * kStep;
            }
          }
        }
      }
      near[m].push_back(is_near);
    }
  }
  return near;
}

}  // namespace

const char* ToString(Aggregation aggregation) {
  switch (aggregation) {
    case Aggregation::kExpected:
      return "expected";
    case Aggregation::kWorstCase:
      return "worst";
    case Aggregation::kLearned:
      return "learned";
    case Aggregation::kWorstCaseNc:
      break;
  }
  return "worst_nc";
}

const char* ToString(KeepRaw keep) {
  switch (keep) {
    case KeepRaw::kNever:
      return "never";
    case KeepRaw::kFeasible:
      return "feasible";
    case KeepRaw::kMetric:
      break;
  }
  return "metric";
}

KeepRaw ParseKeepRaw(const std::string& name) {
  if (name == "never") return KeepRaw::kNever;
  if (name == "feasible") return KeepRaw::kFeasible;
  if (name == "metric") return KeepRaw::kMetric;
  throw Error("selection: unknown keep-raw rule '" + name + "' (known: never, feasible, metric)");
}

Aggregation ParseAggregation(const std::string& name) {
  if (name == "worst_nc") return Aggregation::kWorstCaseNc;
  if (name == "expected") return Aggregation::kExpected;
  if (name == "worst") return Aggregation::kWorstCase;
  if (name == "learned") return Aggregation::kLearned;
  throw Error("selection: unknown aggregation '" + name + "' (known: worst_nc, worst, expected, learned)");
}

const std::vector<std::string>& SelectionFeatureNames() {
  static const std::vector<std::string> names{
      "worst_nc",    "mean_nc",       "worst_ttc",     "mean_ttc", "ep",          "min_ep",    "dac",
      "ddc",         "comfort",       "expected_pdms", "own_pdms", "worst_score", "worst_gap", "progress_rel",
      "consensus_m", "nc_fail_share", "cv_nc",         "cv_ttc",   "cv_pdms",     "kept_raw"};
  return names;
}

void LinearSelector::Validate() const {
  const std::vector<std::string>& names = SelectionFeatureNames();
  if (features != names) {
    std::string known;
    for (const auto& n : names) known += (known.empty() ? "" : ", ") + n;
    for (const auto& f : features)
      if (std::find(names.begin(), names.end(), f) == names.end())
        throw Error("selector: unknown feature '" + f + "' (this build's features, in order: " + known + ")");
    throw Error("selector: the features must be exactly, in order: " + known + " (got " +
                std::to_string(features.size()) + " names)");
  }
  const auto check = [&](const std::vector<double>& v, const char* field, bool positive) {
    if (v.size() != names.size())
      throw Error(std::string("selector: ") + field + ": " + std::to_string(v.size()) + " values for " +
                  std::to_string(names.size()) + " features");
    for (size_t k = 0; k < v.size(); ++k)
      if (!std::isfinite(v[k]) || (positive && !(v[k] > 0.0)))
        throw Error(std::string("selector: ") + field + "[" + std::to_string(k) + "] (" + names[k] + ") must be " +
                    (positive ? "finite and positive" : "finite"));
  };
  check(mean, "mean", false);
  check(scale, "scale", true);
  check(weights, "weights", false);
}

double LinearSelector::Score(const std::vector<double>& f) const {
  if (f.size() != weights.size())
    throw Error("selector: " + std::to_string(f.size()) + " features for " + std::to_string(weights.size()) +
                " weights");
  double s = 0.0;
  for (size_t k = 0; k < f.size(); ++k) s += weights[k] * (f[k] - mean[k]) / scale[k];
  return s;
}

LinearSelector ParseSelector(const std::string& json_text, const std::string& where) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(json_text);
  } catch (const nlohmann::json::exception& e) {
    throw Error(where + ": not valid JSON (" + e.what() + ")");
  }
  if (!j.is_object() || j.value("schema", "") != "rewam.selector")
    throw Error(where + ": not a selector file (schema must be \"rewam.selector\")");
  if (!j.contains("version") || j["version"] != 1) throw Error(where + ": version must be 1");
  LinearSelector sel;
  try {
    sel.features = j.at("features").get<std::vector<std::string>>();
    sel.mean = j.at("mean").get<std::vector<double>>();
    sel.scale = j.at("scale").get<std::vector<double>>();
    sel.weights = j.at("weights").get<std::vector<double>>();
    sel.description = j.value("fitted_on", "");
  } catch (const nlohmann::json::exception& e) {
    throw Error(where + ": features, mean, scale and weights must be arrays of names / numbers (" + e.what() + ")");
  }
  try {
    sel.Validate();
  } catch (const Error& e) {
    throw Error(where + ": " + e.what());
  }
  return sel;
}

LinearSelector LoadSelector(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::error_code ec;
  if (!in || !std::filesystem::is_regular_file(path, ec))
    throw Error("selector file '" + path + "' does not exist or cannot be read");
  std::ostringstream text;
  text << in.rdbuf();
  return ParseSelector(text.str(), path);
}

std::string CompanionSelectorPath(const std::string& model_path) {
  std::filesystem::path p(model_path);
  if (p.extension() == ".pt") p.replace_extension();
  return p.string() + ".selector.json";
}

void ResolveSelection(const std::string& aggregation, const std::string& selector_path, const std::string& model_path,
                      SelectionOptions* selection) {
  if (aggregation != "auto" && aggregation != "learned") {
    if (!selector_path.empty())
      throw Error("selection: a selector file is used only by the learned aggregation (got aggregation '" +
                  aggregation + "')");
    selection->aggregation = ParseAggregation(aggregation);
    selection->selector.reset();
    return;
  }
  std::string path = selector_path.empty() ? CompanionSelectorPath(model_path) : selector_path;
  std::error_code ec;
  if (aggregation == "auto" && selector_path.empty() && !std::filesystem::exists(path, ec)) {
    selection->aggregation = Aggregation::kWorstCase;
    selection->selector.reset();
    return;
  }
  if (selector_path.empty() && !std::filesystem::exists(path, ec))
    throw Error("selection: the learned aggregation needs a selector: '" + path +
                "' (the model's companion file) does not exist; give one with --selector");
  selection->aggregation = Aggregation::kLearned;
  selection->selector = std::make_shared<const LinearSelector>(LoadSelector(path));
}

void PlannerOptions::Validate() const {
  if (levels < -1 || levels > model::kMaxLevels)
    throw Error("planner options: levels must be in 0.." + std::to_string(model::kMaxLevels) + " (got " +
                std::to_string(levels) + ")");
  if (modes == 0 || modes < -1 || modes > 256)
    throw Error("planner options: modes must be in 1..256 (got " + std::to_string(modes) + ")");
  if (flow_steps == 0 || flow_steps < -1 || flow_steps > 1000)
    throw Error("planner options: flow steps must be in 1..1000 (got " + std::to_string(flow_steps) + ")");
  if (intermediate_flow_steps == 0 || intermediate_flow_steps < -1 || intermediate_flow_steps > 1000)
    throw Error("planner options: intermediate flow steps must be in 1..1000 (got " +
                std::to_string(intermediate_flow_steps) + ")");
  if (!(noise_scale > 0.0 && noise_scale <= 1.0))
    throw Error("planner options: noise scale must be in (0, 1] (got " + std::to_string(noise_scale) + ")");
  if (threads < 1) throw Error("planner options: threads must be >= 1 (got " + std::to_string(threads) + ")");
  if (!(agent_refine_radius >= 0.0))
    throw Error("planner options: agent_refine_radius must be >= 0 m (got " + std::to_string(agent_refine_radius) +
                ")");
  if (!(time_budget_s > 0.0)) throw Error("planner options: the refinement time budget must be positive");
  if (selection.aggregation == Aggregation::kLearned && !selection.selector)
    throw Error("planner options: the learned aggregation needs a selector (rewam plan --selector FILE)");
  if (selection.selector) selection.selector->Validate();
  if (solver != kNoRefinement) {
    try {
      (void)ParseBackend(solver);
    } catch (const Error&) {
      std::string names;
      for (const auto& n : BackendNames()) names += n + ", ";
      throw Error("planner options: unknown solver '" + solver + "' (known: " + names + kNoRefinement + ")");
    }
  }
  refine.Validate();
  // The model plans NAVSIM's 4 s (8 poses at 0.5 s), which the selection scores: the refiner's grid must cover it.
  if (refine.Horizon() < kNavsimPoses * kNavsimInterval - 1e-9)
    throw Error("planner options: refine.steps x refine.step must cover the plans' 4 s (got " +
                std::to_string(refine.steps) + " x " + std::to_string(refine.step) + " s)");
}

Scene PresentScene(const Scene& scene) {
  if (scene.ego.history.empty())
    throw Error("scene '" + scene.id + "': ego.history: empty; the planner needs the ego's history up to t = 0");
  if (std::abs(scene.ego.history.back().t) > 1e-9)
    throw Error("scene '" + scene.id + "': ego.history: the last frame is at t = " +
                std::to_string(scene.ego.history.back().t) + ", not t = 0");
  Scene s = scene;
  s.ego.future.clear();
  for (Agent& a : s.agents) a.future.clear();
  return s;
}

Scene PredictedWorld(const Scene& present, const std::vector<std::pair<std::string, Trajectory>>& predictions) {
  Scene s = present;
  s.ego.future.clear();
  for (Agent& a : s.agents) {
    a.future.clear();
    if (!a.PresentAtZero()) continue;
    const auto it =
        std::find_if(predictions.begin(), predictions.end(), [&](const auto& p) { return p.first == a.id; });
    a.future = FutureStates(it != predictions.end() ? it->second : ConstantVelocity(a.history.back()));
  }
  return s;
}

struct Planner::Impl {
  model::Model model;
  PlannerOptions options;
  Impl(model::Model m, PlannerOptions o) : model(std::move(m)), options(std::move(o)) {}

  // The Refiners no call is using (planner.h, thread safety).
  std::mutex refiners_mutex;
  std::vector<std::unique_ptr<Refiner>> idle_refiners;
  // A Refiner of options.threads workers for one call, back to idle_refiners when the lease ends.
  class RefinerLease {
   public:
    explicit RefinerLease(Impl& impl) : impl_(impl) {
      {
        const std::lock_guard<std::mutex> lock(impl_.refiners_mutex);
        if (!impl_.idle_refiners.empty()) {
          refiner_ = std::move(impl_.idle_refiners.back());
          impl_.idle_refiners.pop_back();
        }
      }
      if (refiner_ == nullptr) refiner_ = std::make_unique<Refiner>(impl_.options.threads);
    }
    ~RefinerLease() {
      const std::lock_guard<std::mutex> lock(impl_.refiners_mutex);
      impl_.idle_refiners.push_back(std::move(refiner_));
    }
    RefinerLease(const RefinerLease&) = delete;
    RefinerLease& operator=(const RefinerLease&) = delete;
    Refiner& operator*() const { return *refiner_; }

   private:
    Impl& impl_;
    std::unique_ptr<Refiner> refiner_;
  };
};

Planner::Planner(const std::string& model_path, PlannerOptions options) {
  options.Validate();
  std::error_code ec;
  if (!std::filesystem::is_regular_file(model_path, ec))
    throw Error("model file '" + model_path + "' does not exist or is not a file");
  impl_ = std::make_unique<Impl>(model::Model::Load(model_path), std::move(options));
}

Planner::Planner(model::Model model, PlannerOptions options) {
  options.Validate();
  impl_ = std::make_unique<Impl>(std::move(model), std::move(options));
}

Planner::~Planner() = default;
Planner::Planner(Planner&&) noexcept = default;
Planner& Planner::operator=(Planner&&) noexcept = default;

const PlannerOptions& Planner::Options() const { return impl_->options; }
const model::Model& Planner::GetModel() const { return impl_->model; }

PlannerResult Planner::Plan(const Scene& scene) const {
  const PlannerOptions& opt = impl_->options;
  const StageTimer total;
  PlannerResult r;
  r.scene_id = scene.id;
  r.solver = opt.solver;

  // 1-2. Only what is known at t = 0.
  StageTimer stage;
  const Scene present = PresentScene(scene);
  const model::SceneFeatures features = model::ExtractFeatures(present, impl_->model.Config());
  r.timing.features = stage.Elapsed();

  // 3. Level-k sampling.
  stage = StageTimer();
  model::PlanOptions po;
  po.levels = opt.levels;
  po.modes = opt.modes;
  po.flow_steps = opt.flow_steps;
  po.intermediate_flow_steps = opt.intermediate_flow_steps;
  po.noise_scale = opt.noise_scale;
  po.seed = opt.seed;
  model::PlanResult pr = impl_->model.Plan(features, po);
  r.timing.model = stage.Elapsed();
  r.timing.world_ms = pr.world_ms;
  r.timing.level_ms = pr.level_ms;
  if (pr.levels.empty() || pr.levels.back().poses.empty()) throw Error("planner: the model returned no modes");
  r.ids = pr.ids;
  r.valid = pr.valid;
  r.levels = static_cast<int>(pr.levels.size()) - 1;
  const auto& last = pr.levels.back().poses;
  const int M = static_cast<int>(last.size());
  r.modes = M;

  // Participants -> agents of the scene.
  std::vector<const Agent*> agents;
  for (size_t i = 1; i < r.ids.size(); ++i) {
    if (!r.valid[i]) continue;
    const auto it =
        std::find_if(present.agents.begin(), present.agents.end(), [&](const Agent& a) { return a.id == r.ids[i]; });
    if (it == present.agents.end() || !it->PresentAtZero())
      throw Error("planner: scene '" + scene.id + "': model participant '" + r.ids[i] + "' is not an agent at t = 0");
    r.agent_slots.push_back(static_cast<int>(i));
    agents.push_back(&*it);
  }
  const size_t A = agents.size();
  std::vector<ModeInput> inputs(static_cast<size_t>(M));
  for (int m = 0; m < M; ++m) {
    ModeInput& in = inputs[static_cast<size_t>(m)];
    in.ego = Trajectory::FromPoses(last[static_cast<size_t>(m)][0], kNavsimInterval, kNavsimInterval);
    for (size_t a = 0; a < A; ++a) {
      const ObjectState& s0 = agents[a]->history.back();
      AgentTrack track;
      track.agent.id = agents[a]->id;
      track.agent.type = agents[a]->type;
      track.agent.length = agents[a]->length;
      track.agent.width = agents[a]->width;
      track.agent.center =
          AgentTrajectory(s0.pose, last[static_cast<size_t>(m)][static_cast<size_t>(r.agent_slots[a])]);
      track.initial = AgentInitialState(track.agent, s0.pose, s0.Speed());
      in.agents.push_back(std::move(track));
    }
  }
  r.raw = std::move(pr.levels);
  const InitialState ego_initial = EgoInitialState(present);
  // Which agents the refinement needs (only when agents are refined: with a solver, in the predicted worlds).
  if (std::isfinite(opt.agent_refine_radius) && opt.refine_agents && opt.solver != kNoRefinement &&
      opt.selection.predicted_worlds) {
    const std::vector<std::vector<bool>> near =
        AgentsNearEgo(inputs, ego_initial.pose, present.ego.vehicle, opt.agent_refine_radius, opt.refine.Horizon());
    for (int m = 0; m < M; ++m)
      for (size_t a = 0; a < A; ++a) inputs[static_cast<size_t>(m)].agents[a].refine = near[static_cast<size_t>(m)][a];
  }

  // 4. Refinement of the last level.
  stage = StageTimer();
  r.candidates.resize(static_cast<size_t>(M));
  r.worlds.assign(static_cast<size_t>(M), {});
  r.guarded.assign(static_cast<size_t>(M), false);
  for (int m = 0; m < M; ++m) {
    r.candidates[static_cast<size_t>(m)] = inputs[static_cast<size_t>(m)].ego.Poses();
    for (const AgentTrack& t : inputs[static_cast<size_t>(m)].agents)
      r.worlds[static_cast<size_t>(m)].push_back(t.agent.center);
  }
  const bool predicted = opt.selection.predicted_worlds;
  const auto world_scene = [&](int m) {
    std::vector<std::pair<std::string, Trajectory>> predictions;
    if (!predicted) return PredictedWorld(present, predictions);  // every agent at constant velocity
    for (size_t a = 0; a < A; ++a) predictions.emplace_back(agents[a]->id, r.worlds[static_cast<size_t>(m)][a]);
    return PredictedWorld(present, predictions);
  };
  if (opt.solver != kNoRefinement) {
    const SceneContext context = SceneContext::FromScene(present, 0.0, 0.25, opt.refine.Horizon());
    SetOptions so;
    so.refine = opt.refine;
    so.refine.backend = ParseBackend(opt.solver);
    so.threads = opt.threads;
    so.time_budget_s = opt.time_budget_s;
    so.refine_agents = opt.refine_agents;
    // Agents the model does not take: constant velocity from t = 0 (RefineSet skips those among a mode's agents).
    const std::vector<Obstacle> others = SceneObstacles(PredictedWorld(present, {}));
    so.ego_clearance = opt.ego_clearance;
    std::vector<ModeInput> ego_only;  // the ego-only ablation: no sampled agents, all at constant velocity
    if (!predicted) {
      ego_only = inputs;
      for (ModeInput& in : ego_only) in.agents.clear();
    }
    const Impl::RefinerLease refiner(*impl_);
    SetResult set = (*refiner).RefineSet(predicted ? inputs : ego_only, ego_initial, present.ego.vehicle, others,
                                         context.HasMap() ? &context : nullptr, so);
    for (int m = 0; m < M; ++m) {
      ModeResult& mr = set.modes[static_cast<size_t>(m)];
      if (opt.refine_agents && predicted) {
        for (size_t a = 0; a < A; ++a)
          r.worlds[static_cast<size_t>(m)][a] =
              RefinedObstacle(inputs[static_cast<size_t>(m)].agents[a], mr.agents[a]).center;
      }
      // The NC/DAC rule on the metric, in this mode's own predicted world.
      const Scene world = world_scene(m);
      const eval::SceneEvaluator evaluator(world, opt.selection.pdms);
      r.guarded[static_cast<size_t>(m)] = GuardWithMetric(evaluator, r.candidates[static_cast<size_t>(m)], &mr.ego);
      r.candidates[static_cast<size_t>(m)] = mr.ego.resampled;
    }
    r.refined = std::move(set.modes);
  }
  r.timing.refine = stage.Elapsed();

  // 5. Selection: every candidate in every mode's world, scored together (EP normalised over them and PDM-Closed).
  stage = StageTimer();
  // Map, centreline and the PDM-Closed reference (constant-velocity forecast) need only t = 0.
  const eval::SceneEvaluator present_eval(present, opt.selection.pdms);
  // Proposals: the M candidates, then the raw sample of every mode whose refinement returned something else (see
  // KeepRaw for when it may replace its refinement).
  std::vector<int> alternates;  // mode of each extra proposal
  const KeepRaw keep = opt.selection.keep_raw;
  for (int m = 0; m < M && !r.refined.empty() && keep != KeepRaw::kNever; ++m) {
    const RefineResult& e = r.refined[static_cast<size_t>(m)].ego;
    if (e.source != Source::kInput && (keep == KeepRaw::kMetric || e.before.Feasible())) alternates.push_back(m);
  }
  std::vector<std::vector<eval::EgoState>> proposals{present_eval.PdmClosedStates()};
  const eval::TrackerParameters& tracker = opt.selection.pdms.tracker;
  for (const auto& c : r.candidates) proposals.push_back(eval::SimulatePoses(present, c, tracker));
  for (int m : alternates)
    proposals.push_back(eval::SimulatePoses(present, inputs[static_cast<size_t>(m)].ego.Poses(), tracker));
  std::vector<CandidateScore> all(proposals.size() - 1);
  // Worlds 0..M-1 are the modes' predicted worlds; world M is the constant-velocity one, a world of the selection
  // only with constant_velocity_world, always a source of features.
  const bool cv_is_world = opt.selection.constant_velocity_world;
  for (int w = 0; w <= M; ++w) {
    const Scene world = w < M ? world_scene(w) : PredictedWorld(present, {});
    const eval::Observation observation = eval::LogReplayObservation(world);
    const std::vector<eval::SubScores> s =
        eval::ScoreProposals(proposals, observation, present_eval.Map(), present_eval.GetCenterline().path,
                             opt.selection.pdms, {}, present.ego.vehicle);
    for (size_t i = 0; i < all.size(); ++i) {
      if (w == M) all[i].constant_velocity = s[i + 1];
      if (w < M || cv_is_world) all[i].worlds.push_back({w, s[i + 1]});
    }
  }
  for (size_t i = 0; i < all.size(); ++i) {
    CandidateScore& c = all[i];
    c.mode = i < static_cast<size_t>(M) ? static_cast<int>(i) : alternates[i - static_cast<size_t>(M)];
    double ttc = 0, ep = 0, pdms = 0, nc = 1, min_ttc = 1;
    for (const WorldScore& ws : c.worlds) {
      nc = std::min(nc, ws.scores.nc);
      min_ttc = std::min(min_ttc, ws.scores.ttc);
      ttc += ws.scores.ttc;
      ep += ws.scores.ep;
      pdms += ws.scores.pdms;
    }
    const double n = static_cast<double>(c.worlds.size());
    const eval::SubScores& own = c.worlds[static_cast<size_t>(c.mode)].scores;
    c.worst_nc = nc;
    c.mean_ttc = ttc / n;
    c.worst_ttc = min_ttc;
    c.ep = ep / n;
    c.expected_pdms = pdms / n;
    c.dac = own.dac;
    c.ddc = own.ddc;
    c.comfort = own.comfort;
    c.progress_m = own.progress;
    // The learned rule ranks the final candidates below; the KeepRaw decisions it follows use the worst rule.
    const bool worst_ttc =
        opt.selection.aggregation == Aggregation::kWorstCase || opt.selection.aggregation == Aggregation::kLearned;
    const double ttc_term = worst_ttc ? c.worst_ttc : c.mean_ttc;
    c.score = opt.selection.aggregation == Aggregation::kExpected ? c.expected_pdms : RuleScore(c, ttc_term);
  }
  r.scores.assign(all.begin(), all.begin() + M);
  r.kept_raw.assign(static_cast<size_t>(M), false);
  for (size_t j = 0; j < alternates.size(); ++j) {
    const size_t m = static_cast<size_t>(alternates[j]);
    const CandidateScore& raw = all[static_cast<size_t>(M) + j];
    // kMetric: as the score sees it, the raw sample is comfortable, drivable and at fault in no predicted world.
    const bool usable = keep == KeepRaw::kFeasible || (raw.comfort == 1.0 && raw.dac == 1.0 && raw.worst_nc == 1.0);
    if (usable && raw.score > r.scores[m].score) {  // and it scores higher than its refinement
      r.scores[m] = raw;
      r.candidates[m] = inputs[m].ego.Poses();
      r.kept_raw[m] = true;
    }
  }
  SelectionFeatures(r.candidates, r.kept_raw, &r.scores);
  if (opt.selection.aggregation == Aggregation::kLearned)
    for (CandidateScore& c : r.scores) c.score = opt.selection.selector->Score(c.features);
  std::vector<int> order(static_cast<size_t>(M));
  for (int i = 0; i < M; ++i) order[static_cast<size_t>(i)] = i;
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) {
    const CandidateScore& x = r.scores[static_cast<size_t>(a)];
    const CandidateScore& y = r.scores[static_cast<size_t>(b)];
    if (x.score != y.score) return x.score > y.score;
    return x.expected_pdms > y.expected_pdms;
  });
  r.chosen = order.front();
  r.plan = r.candidates[static_cast<size_t>(r.chosen)];
  const CandidateScore& best = r.scores[static_cast<size_t>(r.chosen)];
  std::ostringstream why;
  why << "mode " << r.chosen << " of " << M << " by " << ToString(opt.selection.aggregation) << ": score "
      << Num(best.score) << " (worst-case NC " << Num(best.worst_nc, 2) << ", DAC " << Num(best.dac, 0)
      << ", worst-case TTC " << Num(best.worst_ttc, 2) << ", mean TTC " << Num(best.mean_ttc, 2) << ", EP "
      << Num(best.ep, 2) << ", C " << Num(best.comfort, 0) << ", expected PDMS " << Num(best.expected_pdms) << ")";
  if (M > 1) {
    const CandidateScore& next = r.scores[static_cast<size_t>(order[1])];
    why << "; runner-up mode " << next.mode << " " << Num(next.score);
    if (next.score == best.score)
      why << (next.expected_pdms == best.expected_pdms ? " (tie: model order)" : " (tie: expected PDMS)");
  }
  if (opt.solver != kNoRefinement && r.guarded[static_cast<size_t>(r.chosen)])
    why << "; the raw sample was kept (metric guard)";
  if (!r.kept_raw.empty() && r.kept_raw[static_cast<size_t>(r.chosen)])
    why << "; the raw sample was kept (" << ToString(keep) << ": it scored higher than its refinement)";
  r.reason = why.str();
  r.timing.select = stage.Elapsed();
  r.timing.total = total.Elapsed();
  return r;
}

}  // namespace rewam::refine
