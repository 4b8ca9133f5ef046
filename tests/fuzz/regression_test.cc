// The fuzzers' seed corpora and the inputs they found, replayed in the normal test suite through the harnesses'
// own functions (replay.h, replay_model.h).
//
// tests/fuzz/corpus/NAME/*: every seed is valid input (it reads and keeps every property).
// tests/fuzz/regressions/NAME/CASE with CASE.expect: an input (found by a fuzzer or while writing the harnesses)
// that once crashed, hung, broke a property, raised an internal error or was silently misread. It must now raise
// rewam::Error whose message holds every non-empty line of CASE.expect (the field it names), or, when CASE.expect
// is the single line "ok", replay without error.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "replay_model.h"

namespace rewam::fuzz {
namespace {

namespace fs = std::filesystem;
const fs::path kFuzzDir = REWAM_FUZZ_DIR;

std::string Slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::vector<fs::path> Inputs(const fs::path& dir) {
  std::vector<fs::path> out;
  if (!fs::exists(dir)) return out;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.is_regular_file() && e.path().extension() != ".expect") out.push_back(e.path());
  std::sort(out.begin(), out.end());
  return out;
}

// Replays one input as harness `name` does; throws what the harness would see.
void Replay(const std::string& name, const fs::path& input) {
  if (name == "model") return ReplayModel(input.string());
  const std::string text = Slurp(input);
  if (name == "commonroad") {
    (void)ReplayCommonRoad(text);
    return;
  }
  for (const std::string& line : Lines(text)) {
    if (name == "scene") ReplaySceneLine(line);
    if (name == "plans") ReplayPlansLine(line);
  }
}

const char* const kHarnesses[] = {"scene", "plans", "commonroad", "model"};

TEST(FuzzCorpus, EverySeedIsValidInput) {
  for (const std::string name : kHarnesses) {
    const auto seeds = Inputs(kFuzzDir / "corpus" / name);
    EXPECT_FALSE(seeds.empty()) << "no seeds for " << name;
    for (const auto& seed : seeds) {
      SCOPED_TRACE(seed.string());
      try {
        Replay(name, seed);
      } catch (const std::exception& e) {
        ADD_FAILURE() << e.what();
      }
    }
  }
}

// The CommonRoad seeds reach the cutter's whole path: some cut scenes, one too short to cut any says why.
TEST(FuzzCorpus, CommonRoadSeedsCutScenes) {
  std::size_t total = 0;
  for (const auto& seed : Inputs(kFuzzDir / "corpus" / "commonroad")) {
    CutReport report;
    const std::size_t scenes = ReplayCommonRoad(Slurp(seed), &report);
    EXPECT_EQ(scenes == 0, !report.no_scene_reason.empty()) << seed << ": " << report.no_scene_reason;
    total += scenes;
  }
  EXPECT_GE(total, 2u);
}

TEST(FuzzRegressions, FoundInputsGetCleanErrors) {
  int cases = 0;
  for (const std::string name : kHarnesses)
    for (const auto& input : Inputs(kFuzzDir / "regressions" / name)) {
      SCOPED_TRACE(input.string());
      ++cases;
      const fs::path expect_file = input.string() + ".expect";
      ASSERT_TRUE(fs::exists(expect_file)) << "missing " << expect_file;
      const std::vector<std::string> expect = Lines(Slurp(expect_file));
      ASSERT_FALSE(expect.empty()) << expect_file << " is empty";
      try {
        Replay(name, input);
        if (expect.size() != 1 || expect[0] != "ok")
          ADD_FAILURE() << "accepted; expected an error naming: " << expect.front();
      } catch (const Error& e) {
        for (const std::string& want : expect)
          EXPECT_NE(std::string(e.what()).find(want), std::string::npos)
              << "message '" << e.what() << "' does not name '" << want << "'";
      } catch (const std::exception& e) {
        ADD_FAILURE() << "not a rewam::Error: " << e.what();
      }
    }
  std::printf("%d regression inputs replayed\n", cases);
}

}  // namespace
}  // namespace rewam::fuzz
