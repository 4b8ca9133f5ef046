// rewam/solvers/build_info.h: which optimisation backends this build of rewam carries.
#pragma once

#include <string>
#include <vector>

namespace rewam::solvers {

struct BackendBuildInfo {
  std::string name;  // "ipopt", "ceres", "nlopt"
  bool built = false;
};

// One entry per known backend, in a fixed order, saying whether it was compiled in (REWAM_WITH_<NAME>).
[[nodiscard]] std::vector<BackendBuildInfo> BuiltBackends();

}  // namespace rewam::solvers
