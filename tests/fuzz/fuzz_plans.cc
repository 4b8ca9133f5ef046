// libFuzzer harness: the plans reader (rewam/core/eval/plans_io.h) and scoring what it reads; properties in replay.h.
#include "replay.h"

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  (void)rewam::fuzz::PlansEvaluator();
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  for (const std::string& line : rewam::fuzz::Lines({reinterpret_cast<const char*>(data), size})) {
    try {
      rewam::fuzz::ReplayPlansLine(line);
    } catch (const rewam::Error&) {
    }
  }
  return 0;
}
