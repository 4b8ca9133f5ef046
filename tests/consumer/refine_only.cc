// A refiner-only application against the installed package: links rewam::refine alone (no model, no libtorch;
// run_consumer_test.cmake checks it with ldd) and refines one trajectory, a gentle lane change at 8 m/s, with the
// Ipopt backend (the Eigen LDL^T module from the private folder lib/rewam/).
#include <cmath>
#include <iostream>
#include <vector>

#include "rewam/core/error.h"
#include "rewam/core/version.h"
#include "rewam/refine/refiner.h"

int main() {
  try {
    rewam::refine::RefineInput input;
    input.initial.speed = 8.0;
    std::vector<rewam::TrajectoryPoint> points;
    for (int i = 1; i <= 8; ++i) {
      const double t = 0.5 * i;
      const double y = 1.75 * (1.0 - std::cos(M_PI * t / 4.0));  // 3.5 m over 4 s
      const double heading = std::atan2(1.75 * M_PI / 4.0 * std::sin(M_PI * t / 4.0), 8.0);
      points.push_back({t, {8.0 * t, y, heading}});
    }
    input.trajectory = rewam::Trajectory(std::move(points));
    rewam::refine::RefineOptions options;
    options.backend = rewam::refine::Backend::kIpopt;
    const rewam::refine::RefineResult r = rewam::refine::RefineTrajectory(input, nullptr, options);
    std::cout << "rewam " << rewam::Version() << " refine_only: " << rewam::refine::ToString(r.source)
              << (r.feasible ? ", feasible" : ", infeasible") << ", " << r.iterations << " iterations ("
              << r.solver_message << ")\n";
    return r.source == rewam::refine::Source::kRefined && r.feasible ? 0 : 1;
  } catch (const rewam::Error& e) {
    std::cerr << "refine_only: " << e.what() << "\n";
    return 1;
  }
}
