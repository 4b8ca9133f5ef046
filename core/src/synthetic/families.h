// Private: the six scene families as worlds (map + participants in a world frame) ready to simulate.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "rewam/core/scene.h"
#include "rewam/core/synthetic.h"
#include "synthetic/random.h"
#include "synthetic/sim.h"

namespace rewam::synthetic {

struct World {
  Map map;
  std::vector<Participant> participants;  // participants[0] is the ego
  std::vector<std::string> route;         // the ego's lanes
  Command command = Command::kStraight;
  std::map<std::string, std::string> tags;
};

[[nodiscard]] World BuildWorld(SyntheticFamily family, Rng& rng);

}  // namespace rewam::synthetic
