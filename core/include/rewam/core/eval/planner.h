// rewam/core/eval/planner.h: the planner interface every planner (baselines here, ReWAM and the refiner
// later) implements, and the baseline planners.
//
// A planner maps a Scene to NAVSIM's submission: 8 poses (x, y, heading) at t = 0.5..4.0 s in the ego
// rear-axle frame at t = 0, optionally with further modes (each 8 poses, with an optional score). The first
// trajectory, `poses`, is the one that is scored. Baselines:
//   constant_velocity  x = v t along the current heading (y = 0, heading 0)
//   idm                IDM (pdm_closed.h) along the route centreline at the lane speed limit, leaders
//   forecast at
//                      constant velocity; the unrolled poses, not simulated
//   human              the logged future (Scene::ego.future); Error when the scene has no 4 s future
//   pdm_closed         PDM-Closed's chosen proposal (simulated states) at 0.5 s
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "rewam/core/eval/simulator.h"
#include "rewam/core/geometry.h"
#include "rewam/core/scene.h"

namespace rewam::eval {

struct PlanMode {
  std::vector<Pose2> poses;
  double score = kNaN;
};

struct Plan {
  std::vector<Pose2> poses;     // the scored trajectory: 8 poses
  std::vector<PlanMode> modes;  // optional alternatives
};

class Planner {
 public:
  virtual ~Planner() = default;
  [[nodiscard]] virtual std::string Name() const = 0;
  // Must be safe to call concurrently on different scenes. Bad input -> rewam::Error.
  [[nodiscard]] virtual Plan PlanScene(const Scene& scene) const = 0;
};

// The names MakePlanner knows.
[[nodiscard]] std::vector<std::string> BaselinePlannerNames();
// Throws rewam::Error naming the known planners when `name` is unknown. `tracker` is the LQR tracker
// pdm_closed simulates its proposals with (simulator.h; rewam eval passes the scorer's, PdmsOptions::tracker).
[[nodiscard]] std::unique_ptr<Planner> MakePlanner(const std::string& name, const TrackerParameters& tracker = {});

}  // namespace rewam::eval
