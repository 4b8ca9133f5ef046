// libFuzzer harness: the scene reader (JSON Lines, rewam/core/scene_io.h); properties in replay.h.
#include "replay.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  rewam::fuzz::ReplayLinesOf(data, size, rewam::fuzz::ReplaySceneLine);
  return 0;
}
