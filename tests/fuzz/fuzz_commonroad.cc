// libFuzzer harness: the CommonRoad XML reader and the scene cutter (rewam/core/commonroad.h); properties in
// replay.h. Hangs are caught by libFuzzer's -timeout.
#include "replay.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  try {
    (void)rewam::fuzz::ReplayCommonRoad(std::string(reinterpret_cast<const char*>(data), size));
  } catch (const rewam::Error&) {
  }
  return 0;
}
