// libFuzzer harness: the plans reader (rewam/core/eval/plans_io.h) and scoring what it reads; properties in replay.h.
#include "replay.h"

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  (void)rewam::fuzz::PlansEvaluator();
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  rewam::fuzz::ReplayLinesOf(data, size, rewam::fuzz::ReplayPlansLine);
  return 0;
}
