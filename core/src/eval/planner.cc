#include "rewam/core/eval/planner.h"

#include <cmath>

#include "rewam/core/error.h"
#include "rewam/core/eval/pdm_closed.h"
#include "rewam/core/eval/pdms.h"
#include "rewam/core/trajectory.h"

namespace rewam::eval {
namespace {

// Rear-axle poses every 0.1 s from t = 0 (scene frame) -> the 8 NAVSIM poses in the ego frame.
std::vector<Pose2> EveryHalfSecond(const Scene& scene, const std::vector<Pose2>& poses) {
  const Pose2 inv = scene.ego.Current().pose.Inverse();
  std::vector<Pose2> out;
  for (int k = 1; k <= kNavsimPoses; ++k) out.push_back(Compose(inv, poses[static_cast<size_t>(5 * k)]));
  return out;
}

class ConstantVelocityPlanner final : public Planner {
 public:
  std::string Name() const override { return "constant_velocity"; }
  Plan PlanScene(const Scene& scene) const override {
    Plan p;
    for (int k = 1; k <= kNavsimPoses; ++k)
      p.poses.push_back({scene.ego.speed * kNavsimInterval * k, 0.0, 0.0});
    return p;
  }
};

class IdmPlanner final : public Planner {
 public:
  std::string Name() const override { return "idm"; }
  Plan PlanScene(const Scene& scene) const override {
    const Centerline c = BuildCenterline(scene);
    const auto poses = UnrollIdm(scene, c.path, c.speed_limit, ConstantVelocityObservation(scene));
    return {EveryHalfSecond(scene, poses), {}};
  }
};

class HumanPlanner final : public Planner {
 public:
  std::string Name() const override { return "human"; }
  Plan PlanScene(const Scene& scene) const override {
    if (!scene.ego.HasFuture() || scene.ego.future.back().t < kNavsimInterval * kNavsimPoses - 1e-6)
      throw Error("scene '" + scene.id + "': ego.future: the human planner needs 4 s of logged future");
    const Trajectory local = scene.ego.FutureTrajectory().ToLocal(scene.ego.Current().pose);
    return {ToNavsimPoses(local), {}};
  }
};

class PdmClosedPlanner final : public Planner {
 public:
  explicit PdmClosedPlanner(const TrackerParameters& tracker) { options_.tracker = tracker; }
  std::string Name() const override { return "pdm_closed"; }
  Plan PlanScene(const Scene& scene) const override {
    const Centerline c = BuildCenterline(scene);
    const PdmClosedResult r = RunPdmClosed(scene, DrivableMap::FromScene(scene), c, options_);
    std::vector<Pose2> poses;
    for (const auto& s : r.states) poses.push_back(s.Pose());
    return {EveryHalfSecond(scene, poses), {}};
  }

 private:
  PdmClosedOptions options_;
};

}  // namespace

std::vector<std::string> BaselinePlannerNames() {
  return {"constant_velocity", "idm", "human", "pdm_closed"};
}

std::unique_ptr<Planner> MakePlanner(const std::string& name, const TrackerParameters& tracker) {
  if (name == "constant_velocity") return std::make_unique<ConstantVelocityPlanner>();
  if (name == "idm") return std::make_unique<IdmPlanner>();
  if (name == "human") return std::make_unique<HumanPlanner>();
  if (name == "pdm_closed") return std::make_unique<PdmClosedPlanner>(tracker);
  std::string known;
  for (const auto& n : BaselinePlannerNames()) known += (known.empty() ? "" : ", ") + n;
  throw Error("planner: unknown name '" + name + "' (known: " + known + ")");
}

}  // namespace rewam::eval
