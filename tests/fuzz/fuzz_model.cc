// libFuzzer harness: the model loader (Model::Load, rewam/core/model.h; a libtorch zip archive); properties in
// replay_model.h. The input is written to a file (Model::Load reads a path). libtorch itself is not instrumented
// (Debian's gcc build), so coverage guidance stops at its API: the fuzzer explores the archive container and
// rewam's checks of what libtorch returns.
//
// REWAM_FUZZ_WRITE_SEED=path: instead of fuzzing, write the seed model to path and exit.
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>

#include "replay_model.h"

namespace {
std::string& Path() {
  static std::string path;
  return path;
}
}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  rewam::model::SetThreads(1);
  if (const char* seed = std::getenv("REWAM_FUZZ_WRITE_SEED")) {
    rewam::fuzz::WriteSeedModel(seed);
    std::exit(0);
  }
  const char* dir = std::getenv("TMPDIR");
  Path() = std::string(dir && *dir ? dir : "/tmp") + "/rewam-fuzz-model-" + std::to_string(::getpid()) + ".pt";
  (void)rewam::fuzz::ModelScene();
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  {
    std::ofstream out(Path(), std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
    rewam::fuzz::Require(static_cast<bool>(out), "cannot write the fuzz input file " + Path());
  }
  try {
    rewam::fuzz::ReplayModel(Path());
  } catch (const rewam::Error&) {
  }
  std::remove(Path().c_str());
  return 0;
}
