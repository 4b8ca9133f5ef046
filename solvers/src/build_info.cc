#include "rewam/solvers/build_info.h"

namespace rewam::solvers {

std::vector<BackendBuildInfo> BuiltBackends() {
  return {{"ipopt", REWAM_HAS_IPOPT != 0}, {"ceres", REWAM_HAS_CERES != 0}, {"nlopt", REWAM_HAS_NLOPT != 0}};
}

}  // namespace rewam::solvers
