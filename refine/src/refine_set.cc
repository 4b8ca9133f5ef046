// Sets of modes x (ego + agents) on a small thread pool. Tasks write to fixed slots and each worker thread refines
// with its own solvers (the Refiner's worker of its index), so the results do not depend on the thread count or on
// scheduling (only a deadline can make them differ).
#include <algorithm>
#include <atomic>
#include <chrono>
#include <exception>
#include <functional>
#include <mutex>
#include <string>
#include <thread>

#include "rewam/core/error.h"
#include "rewam/refine/refiner.h"

namespace rewam::refine {
namespace {

// Runs fn(i, worker) for i = 0..n-1 on min(threads, n) threads (work stealing by an atomic counter), `worker` the
// index of the thread running it (0 when it runs on the caller's, for threads <= 1 or n <= 1). The first
// exception is rethrown.
void ParallelFor(int n, int threads, const std::function<void(int, int)>& fn) {
  if (threads <= 1 || n <= 1) {
    for (int i = 0; i < n; ++i) fn(i, 0);
    return;
  }
  std::atomic<int> next{0};
  std::exception_ptr error;
  std::mutex error_mutex;
  const auto worker = [&](int w) {
    for (int i = next++; i < n; i = next++) {
      try {
        fn(i, w);
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
      }
    }
  };
  std::vector<std::thread> pool;
  const int count = std::min(threads, n);
  for (int t = 0; t < count; ++t) pool.emplace_back(worker, t);
  for (auto& t : pool) t.join();
  if (error) std::rethrow_exception(error);
}

}  // namespace

// The obstacle a refined result stands for: the same agent on its refined (dense) path, as box centre.
Obstacle RefinedObstacle(const AgentTrack& track, const RefineResult& r) {
  Obstacle o = track.agent;
  if (r.dense.Empty()) return o;
  std::vector<TrajectoryPoint> pts;
  const bool point = track.agent.type == AgentType::kPedestrian;
  const VehicleParameters v = VehicleParameters::FromBox(track.agent.length, track.agent.width);
  for (const auto& p : r.dense.Points()) pts.push_back({p.t, point ? p.pose : v.CenterFromRearAxle(p.pose)});
  o.center = Trajectory(std::move(pts), "refined agent " + o.id);
  return o;
}

SetResult RefineSet(const std::vector<ModeInput>& modes, const InitialState& ego_initial,
                    const VehicleParameters& ego_vehicle, const std::vector<Obstacle>& extra_obstacles,
                    const SceneContext* context, const SetOptions& options) {
  if (options.threads < 1) throw Error("set options: threads must be >= 1");
  Refiner refiner(options.threads);
  return refiner.RefineSet(modes, ego_initial, ego_vehicle, extra_obstacles, context, options);
}

SetResult Refiner::RefineSet(const std::vector<ModeInput>& modes, const InitialState& ego_initial,
                             const VehicleParameters& ego_vehicle, const std::vector<Obstacle>& extra_obstacles,
                             const SceneContext* context, const SetOptions& options) {
  using Clock = std::chrono::steady_clock;
  const Clock::time_point start = Clock::now();
  if (options.threads < 1) throw Error("set options: threads must be >= 1");
  if (options.threads > workers()) {
    throw Error("set options: threads (" + std::to_string(options.threads) + ") exceed the Refiner's workers (" +
                std::to_string(workers()) + ")");
  }
  if (!(options.time_budget_s > 0.0)) throw Error("set options: time_budget_s must be positive");
  options.refine.Validate();
  SetResult out;
  out.modes.resize(modes.size());
  const auto budget = [&](double own) {
    if (!std::isfinite(options.time_budget_s)) return own;
    const double left = options.time_budget_s - std::chrono::duration<double>(Clock::now() - start).count();
    return std::max(1e-3, std::min(own, left));
  };

  // Phase 1: every agent of every mode.
  std::vector<std::pair<int, int>> agent_tasks;
  for (size_t m = 0; m < modes.size(); ++m) {
    out.modes[m].agents.resize(options.refine_agents ? modes[m].agents.size() : 0);
    if (!options.refine_agents) continue;
    for (size_t a = 0; a < modes[m].agents.size(); ++a) {
      if (modes[m].agents[a].refine) {
        agent_tasks.emplace_back(static_cast<int>(m), static_cast<int>(a));
        continue;
      }
      RefineResult& skipped = out.modes[m].agents[a];
      skipped.backend = "none";
      skipped.reason = kNotRefinedReason;
    }
  }
  ParallelFor(static_cast<int>(agent_tasks.size()), options.threads, [&](int i, int worker) {
    const auto [m, a] = agent_tasks[static_cast<size_t>(i)];
    const AgentTrack& track = modes[static_cast<size_t>(m)].agents[static_cast<size_t>(a)];
    RefineInput in;
    in.label = "agent " + track.agent.id;
    in.initial = track.initial;
    in.point_mass = track.agent.type == AgentType::kPedestrian;
    if (in.point_mass) {
      in.vehicle.length = std::max(track.agent.length, 0.1);
      in.vehicle.width = std::max(track.agent.width, 0.1);
      in.trajectory = track.agent.center;
    } else {
      in.vehicle = VehicleParameters::FromBox(track.agent.length, track.agent.width);
      std::vector<TrajectoryPoint> pts;
      for (const auto& p : track.agent.center.Points())
        pts.push_back({p.t, in.vehicle.RearAxleFromCenter(p.pose)});
      in.trajectory = Trajectory(std::move(pts), in.label);
    }
    RefineOptions o = options.refine;
    o.time_budget_s = budget(o.time_budget_s);
    o.metric_comfort = false;
    o.offer_enforced = false;  // no metric guard for agents
    // An agent whose prediction leaves the known map (recorded maps end where recorded traffic goes on) would
    // read the lanes missing beyond it as off-road and be pushed back in vain (freeway fixtures: 8 of 113
    // agents, 39% of the agents' time, mostly infeasible): it is refined without the map, for the limits alone
    // (no drivable constraint or check). "Leaves" by its box, within the drivable margin: an agent whose centre
    // stays on the map but whose front reaches its end is pushed back as much in vain (bench_refine's fixture
    // sets: 10 of 216 agents, up to 80 Ceres iterations each and often still 1 mm short; one set's agents took
    // 163 -> 94 ms, 68 -> 72 of 72 feasible).
    const bool leaves =
        context != nullptr &&
        (in.point_mass ? context->Leaves(track.agent.center)
                       : context->Leaves(track.agent.center, track.agent.length, track.agent.width, o.drivable_margin));
    const SceneContext* agent_context = leaves ? nullptr : context;
    out.modes[static_cast<size_t>(m)].agents[static_cast<size_t>(a)] = Refine(in, agent_context, o, worker);
  });

  // Phase 2: the ego of each mode against that mode's refined agents.
  ParallelFor(static_cast<int>(modes.size()), options.threads, [&](int m, int worker) {
    const ModeInput& mode = modes[static_cast<size_t>(m)];
    ModeResult& res = out.modes[static_cast<size_t>(m)];
    RefineInput in;
    in.label = "ego mode " + std::to_string(m);
    in.trajectory = mode.ego;
    in.initial = ego_initial;
    in.vehicle = ego_vehicle;
    for (size_t a = 0; a < mode.agents.size() && options.ego_clearance; ++a) {
      in.obstacles.push_back(options.refine_agents ? RefinedObstacle(mode.agents[a], res.agents[a])
                                                   : mode.agents[a].agent);
    }
    for (const Obstacle& o : options.ego_clearance ? extra_obstacles : std::vector<Obstacle>{}) {
      const bool dup = std::any_of(mode.agents.begin(), mode.agents.end(),
                                   [&](const AgentTrack& t) { return t.agent.id == o.id; });
      if (!dup) in.obstacles.push_back(o);
    }
    RefineOptions o = options.refine;
    o.time_budget_s = budget(o.time_budget_s);
    res.ego = Refine(in, context, o, worker);
  });
  out.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  return out;
}

}  // namespace rewam::refine
