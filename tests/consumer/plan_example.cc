// The README's embedding example: plan-and-refine with an installed rewam (find_package(rewam), rewam::refine).
//   plan_example MODEL.pt SCENES.jsonl
#include <iostream>

#include "rewam/core/error.h"
#include "rewam/core/scene_io.h"
#include "rewam/planner/planner.h"

int main(int argc, char** argv) {
  if (argc != 3) {
    std::cerr << "usage: plan_example MODEL.pt SCENES.jsonl\n";
    return 2;
  }
  try {
    rewam::refine::PlannerOptions options;  // the model's levels and modes, the default refiner (ipopt)
    options.modes = 2;
    const rewam::refine::Planner planner(argv[1], options);  // loads the model once
    for (const rewam::Scene& scene : rewam::ReadScenes(argv[2])) {
      const rewam::refine::PlannerResult r = planner.Plan(scene);  // thread-safe; uses only t <= 0
      const rewam::Pose2& end = r.plan.back();                     // 8 poses, ego rear axle, t = 0.5 .. 4 s
      std::cout << scene.id << ": mode " << r.chosen << " of " << r.modes << ", end (" << end.x << ", " << end.y
                << "), " << r.timing.total.wall_ms << " ms; " << r.reason << "\n";
    }
    return 0;
  } catch (const rewam::Error& e) {
    std::cerr << "plan_example: " << e.what() << "\n";
    return 1;
  }
}
