// Links against the installed rewam package: reads a CommonRoad recording, cuts scenes, round-trips one through
// the JSON form, and prints what it found.
#include <iostream>

#include "rewam/core/commonroad.h"
#include "rewam/core/error.h"
#include "rewam/core/scene_io.h"
#include "rewam/core/version.h"

int main(int argc, char** argv) {
  if (argc != 2) {
    std::cerr << "usage: consumer RECORDING.xml\n";
    return 2;
  }
  try {
    const auto scenes = rewam::CutScenes(rewam::ReadCommonRoad(argv[1]));
    if (scenes.empty()) return 3;
    const auto back = rewam::SceneFromJson(rewam::SceneToJson(scenes.front()));
    std::cout << "rewam " << rewam::Version() << ": " << scenes.size() << " scenes, first " << back.id << " with "
              << back.agents.size() << " agents\n";
    return 0;
  } catch (const rewam::Error& e) {
    std::cerr << "consumer: " << e.what() << "\n";
    return 1;
  }
}
