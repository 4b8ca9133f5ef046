// libFuzzer harness: the scene reader (JSON Lines, rewam/core/scene_io.h); properties in replay.h.
#include "replay.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  for (const std::string& line : rewam::fuzz::Lines({reinterpret_cast<const char*>(data), size})) {
    try {
      rewam::fuzz::ReplaySceneLine(line);
    } catch (const rewam::Error&) {
    }
  }
  return 0;
}
