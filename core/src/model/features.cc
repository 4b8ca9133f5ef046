// Feature extraction from a rewam::Scene into the model's fixed-size arrays (no libtorch here).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <set>
#include <string>
#include <utility>

#include "rewam/core/angles.h"
#include "rewam/core/error.h"
#include "rewam/core/model.h"

namespace rewam::model {
namespace {

constexpr float kPosScale = 50.0f;    // m
constexpr float kLocalScale = 10.0f;  // m, own-frame history
constexpr float kSpeedScale = 10.0f;  // m/s

int HistorySlot(double t) {
  const double slot = (t + 1.5) / 0.5;
  const int s = static_cast<int>(std::lround(slot));
  if (s < 0 || s >= kHistoryFrames || std::abs(slot - s) > 1e-3) return -1;
  return s;
}

int TypeIndex(AgentType type) {
  switch (type) {
    case AgentType::kVehicle: return 0;
    case AgentType::kPedestrian: return 1;
    case AgentType::kBicycle: return 2;
    case AgentType::kStaticObject: return 3;
  }
  return 0;
}

// Fills one participant row from its history (scene frame) and current state.
void FillParticipant(SceneFeatures& f, int row, const std::vector<ObjectState>& history, int type_index,
                     bool is_ego, double length, double width, const Eigen::Vector3f& command) {
  const ObjectState& cur = history.back();
  f.valid(row) = 1.0f;
  f.current.row(row) << static_cast<float>(cur.pose.x), static_cast<float>(cur.pose.y),
      static_cast<float>(cur.pose.heading);
  f.size.row(row) << static_cast<float>(length), static_cast<float>(width);
  f.type(row, type_index) = 1.0f;
  if (is_ego) f.type(row, 4) = 1.0f;
  Eigen::RowVectorXf state = Eigen::RowVectorXf::Zero(kStateDim);
  for (const ObjectState& s : history) {
    const int slot = HistorySlot(s.t);
    if (slot < 0) continue;
    const int o = slot * kHistoryDim;
    f.history(row, o + 0) = static_cast<float>(s.pose.x) / kPosScale;
    f.history(row, o + 1) = static_cast<float>(s.pose.y) / kPosScale;
    f.history(row, o + 2) = static_cast<float>(std::cos(s.pose.heading));
    f.history(row, o + 3) = static_cast<float>(std::sin(s.pose.heading));
    f.history(row, o + 4) = static_cast<float>(s.vx) / kSpeedScale;
    f.history(row, o + 5) = static_cast<float>(s.vy) / kSpeedScale;
    f.history(row, o + 6) = 1.0f;
    const Pose2 local = cur.pose.ToLocal(s.pose);
    const double dh = WrapAngle(s.pose.heading - cur.pose.heading);
    state(slot * 4 + 0) = static_cast<float>(local.x) / kLocalScale;
    state(slot * 4 + 1) = static_cast<float>(local.y) / kLocalScale;
    state(slot * 4 + 2) = static_cast<float>(std::cos(dh));
    state(slot * 4 + 3) = static_cast<float>(std::sin(dh));
  }
  int k = 16;
  const Vec2 v_local = cur.pose.VectorToLocal(Vec2(cur.vx, cur.vy));
  state(k++) = static_cast<float>(std::hypot(cur.vx, cur.vy)) / kSpeedScale;
  state(k++) = static_cast<float>(v_local.x()) / kSpeedScale;
  state(k++) = static_cast<float>(v_local.y()) / kSpeedScale;
  state(k++) = static_cast<float>(length) / 5.0f;
  state(k++) = static_cast<float>(width) / 2.0f;
  for (int i = 0; i < 5; ++i) state(k++) = f.type(row, i);
  state(k++) = static_cast<float>(cur.pose.x) / kPosScale;
  state(k++) = static_cast<float>(cur.pose.y) / kPosScale;
  state(k++) = static_cast<float>(std::cos(cur.pose.heading));
  state(k++) = static_cast<float>(std::sin(cur.pose.heading));
  for (int i = 0; i < 3; ++i) state(k++) = is_ego ? command(i) : 0.0f;
  if (k != kStateDim) throw Error("model: internal state layout mismatch");
  f.state.row(row) = state;
}

// The logged future at t = 0.5..4.0 in the participant's own frame; heading unwrapped along time.
void FillFuture(SceneFeatures& f, int row, const Trajectory& traj) {
  if (traj.Size() < 2) return;
  const Pose2 cur = traj[0].pose;
  std::vector<double> headings;
  std::vector<Pose2> locals;
  for (int t = 0; t < kFutureSteps; ++t) {
    const double time = kNavsimInterval * (t + 1);
    if (time > traj.EndTime() + 1e-6) break;
    locals.push_back(cur.ToLocal(traj.PoseAt(time)));
    headings.push_back(WrapAngle(locals.back().heading));
  }
  if (locals.empty()) return;
  std::vector<double> with_zero{0.0};
  with_zero.insert(with_zero.end(), headings.begin(), headings.end());
  const std::vector<double> unwrapped = UnwrapAngles(with_zero);
  for (size_t t = 0; t < locals.size(); ++t) {
    f.future(row, 3 * t + 0) = static_cast<float>(locals[t].x);
    f.future(row, 3 * t + 1) = static_cast<float>(locals[t].y);
    f.future(row, 3 * t + 2) = static_cast<float>(unwrapped[t + 1]);
    f.future_valid(row, t) = 1.0f;
  }
}

Trajectory AgentFuture(const Agent& agent) {
  std::vector<TrajectoryPoint> pts;
  pts.push_back({0.0, agent.history.back().pose});
  for (const ObjectState& s : agent.future) {
    if (s.t <= pts.back().t) continue;
    pts.push_back({s.t, s.pose});
  }
  if (pts.size() < 2) return {};
  return Trajectory(pts, "agent '" + agent.id + "' future");
}

}  // namespace

SceneFeatures ExtractFeatures(const Scene& scene, const ModelConfig& config) {
  config.Validate();
  const int P = config.NumParticipants();
  const int L = config.max_lane_chunks;
  SceneFeatures f;
  f.ids.assign(P, "");
  f.valid = Eigen::VectorXf::Zero(P);
  f.history = Eigen::MatrixXf::Zero(P, kHistoryFrames * kHistoryDim);
  f.state = Eigen::MatrixXf::Zero(P, kStateDim);
  f.current = Eigen::MatrixXf::Zero(P, 3);
  f.size = Eigen::MatrixXf::Zero(P, 2);
  f.type = Eigen::MatrixXf::Zero(P, 5);
  f.lanes = Eigen::MatrixXf::Zero(L, config.lane_points * kLanePointDim);
  f.lane_valid = Eigen::VectorXf::Zero(L);
  f.future = Eigen::MatrixXf::Zero(P, kFutureSteps * kActionDim);
  f.future_valid = Eigen::MatrixXf::Zero(P, kFutureSteps);
  f.command.setZero();
  f.command(scene.route.command == Command::kLeft ? 0 : scene.route.command == Command::kStraight ? 1 : 2) = 1.0f;
  f.ego_rear_axle_to_center = static_cast<float>(scene.ego.vehicle.RearAxleToCenter());

  if (scene.ego.history.empty()) throw Error("scene '" + scene.id + "': ego.history: empty");
  f.ids[0] = "ego";
  FillParticipant(f, 0, scene.ego.history, 0, true, scene.ego.vehicle.length, scene.ego.vehicle.width, f.command);
  if (scene.ego.HasFuture()) FillFuture(f, 0, scene.ego.FutureTrajectory());

  int row = 1;
  for (const Agent& agent : scene.agents) {
    if (row >= P) break;
    if (!agent.PresentAtZero()) continue;
    const Pose2& p = agent.history.back().pose;
    if (std::hypot(p.x, p.y) > config.agent_radius) continue;
    f.ids[row] = agent.id;
    FillParticipant(f, row, agent.history, TypeIndex(agent.type), false, agent.length, agent.width, f.command);
    if (!agent.future.empty()) FillFuture(f, row, AgentFuture(agent));
    ++row;
  }

  // Lane chunks, nearest first.
  const std::set<std::string> route(scene.route.lane_ids.begin(), scene.route.lane_ids.end());
  struct Chunk {
    double distance;
    Eigen::RowVectorXf row;
  };
  std::vector<Chunk> chunks;
  const int np = config.lane_points;
  for (const Lane& lane : scene.map.lanes) {
    const Polyline& c = lane.centerline;
    if (c.Size() < 2) continue;
    const double length = c.Length();
    const int pieces = std::max(1, static_cast<int>(std::ceil(length / config.lane_chunk_length - 1e-9)));
    for (int piece = 0; piece < pieces; ++piece) {
      const double s0 = length * piece / pieces, s1 = length * (piece + 1) / pieces;
      Chunk chunk{1e18, Eigen::RowVectorXf::Zero(np * kLanePointDim)};
      for (int j = 0; j < np; ++j) {
        const double s = s0 + (s1 - s0) * j / (np - 1);
        const Pose2 q = c.PoseAt(s);
        chunk.distance = std::min(chunk.distance, std::hypot(q.x, q.y));
        const int o = j * kLanePointDim;
        chunk.row(o + 0) = static_cast<float>(q.x) / kPosScale;
        chunk.row(o + 1) = static_cast<float>(q.y) / kPosScale;
        chunk.row(o + 2) = static_cast<float>(std::cos(q.heading));
        chunk.row(o + 3) = static_cast<float>(std::sin(q.heading));
        chunk.row(o + 4) = route.count(lane.id) ? 1.0f : 0.0f;
        chunk.row(o + 5) = lane.in_intersection ? 1.0f : 0.0f;
        chunk.row(o + 6) = std::isfinite(lane.speed_limit) ? static_cast<float>(lane.speed_limit) / 20.0f : 0.0f;
      }
      if (chunk.distance <= config.map_radius) chunks.push_back(std::move(chunk));
    }
  }
  std::stable_sort(chunks.begin(), chunks.end(),
                   [](const Chunk& a, const Chunk& b) { return a.distance < b.distance; });
  for (int i = 0; i < L && i < static_cast<int>(chunks.size()); ++i) {
    f.lanes.row(i) = chunks[i].row;
    f.lane_valid(i) = 1.0f;
  }
  return f;
}

std::vector<double> LevelWeights(int k_train, double p) {
  if (k_train < 1) throw Error("k_train: must be >= 1, got " + std::to_string(k_train));
  if (!std::isfinite(p)) throw Error("p: must be finite");
  std::vector<double> w(k_train);
  double sum = 0.0;
  for (int k = 1; k <= k_train; ++k) sum += (w[k - 1] = std::pow(static_cast<double>(k), p));
  for (double& x : w) x /= sum;
  return w;
}

const char* ToString(Solver solver) { return solver == Solver::kHeun ? "heun" : "euler"; }

Solver ParseSolver(const std::string& name, const std::string& what) {
  if (name == "euler") return Solver::kEuler;
  if (name == "heun") return Solver::kHeun;
  throw Error(what + ": unknown solver '" + name + "' (euler, heun)");
}

void ModelConfig::Validate() const {
  auto check = [](bool ok, const std::string& field, const std::string& why) {
    if (!ok) throw Error("model config: " + field + ": " + why);
  };
  check(d_model >= 8, "d_model", "must be >= 8");
  check(heads >= 1 && d_model % heads == 0, "heads", "must divide d_model");
  check(dit_blocks >= 1, "dit_blocks", "must be >= 1");
  check(world_blocks >= 0, "world_blocks", "must be >= 0");
  check(ffn_mult >= 1, "ffn_mult", "must be >= 1");
  check(max_agents >= 1 && max_agents <= kMaxModelAgents, "max_agents", "must be in 1..10");
  check(max_lane_chunks >= 1, "max_lane_chunks", "must be >= 1");
  check(lane_points >= 2, "lane_points", "must be >= 2");
  check(lane_chunk_length > 0, "lane_chunk_length", "must be positive");
  check(map_radius > 0, "map_radius", "must be positive");
  check(agent_radius > 0, "agent_radius", "must be positive");
  check(levels >= 0 && levels <= kMaxLevels, "levels", "must be in 0..5");
  check(modes >= 1, "modes", "must be >= 1");
  check(flow_steps >= 1, "flow_steps", "must be >= 1");
  check(intermediate_flow_steps >= 0, "intermediate_flow_steps", "must be >= 0");
  // Upper bounds, so that a config read from a file cannot ask for more memory or time than a machine has: each
  // size at most kMaxConfigSize (d_model kMaxConfigWidth), and the transformer weights, estimated as
  // (2 dit_blocks + world_blocks) * (10 + 2 ffn_mult) * d_model^2 (attention, feed-forward, adaLN), at most
  // kMaxConfigWeights floats.
  constexpr int kMaxConfigWidth = 4096, kMaxConfigSize = 1024;
  constexpr double kMaxConfigWeights = 2.5e8, kMaxConfigLength = 1e4;  // floats; m
  const std::string at_most = "must be <= ";
  check(d_model <= kMaxConfigWidth, "d_model", at_most + std::to_string(kMaxConfigWidth));
  for (const auto& [field, v] : {std::pair<const char*, int>{"dit_blocks", dit_blocks}, {"world_blocks", world_blocks},
                                 {"ffn_mult", ffn_mult}, {"max_lane_chunks", max_lane_chunks},
                                 {"lane_points", lane_points}, {"modes", modes}, {"flow_steps", flow_steps},
                                 {"intermediate_flow_steps", intermediate_flow_steps}})
    check(v <= kMaxConfigSize, field, at_most + std::to_string(kMaxConfigSize));
  for (const auto& [field, v] : {std::pair<const char*, double>{"lane_chunk_length", lane_chunk_length},
                                 {"map_radius", map_radius}, {"agent_radius", agent_radius}})
    check(v <= kMaxConfigLength, field, at_most + "1e4 m");
  const double weights = (2.0 * dit_blocks + world_blocks) * (10.0 + 2.0 * ffn_mult) * d_model * d_model;
  char estimate[96];
  std::snprintf(estimate, sizeof(estimate), "about %.3g transformer weights (at most %.3g)", weights,
                kMaxConfigWeights);
  check(weights <= kMaxConfigWeights, "d_model", std::string("with these block counts and ffn_mult: ") + estimate);
}

}  // namespace rewam::model
