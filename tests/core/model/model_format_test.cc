// A checkpoint of another format version must be refused with a message naming the file and both versions. Writing
// such a file needs libtorch's archive API, so this one test file sees torch headers (like the model's sources).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cstdio>
#include <cstring>
#include <fstream>
#include <iterator>
#include <limits>
#include <string>

#include "rewam/core/error.h"
#include "rewam/core/model.h"

namespace rewam::model {
namespace {

ModelConfig TinyConfig() {
  ModelConfig c;
  c.d_model = 8;
  c.heads = 2;
  c.dit_blocks = 1;
  c.world_blocks = 1;
  return c;
}

TEST(ModelFile, OtherFormatVersionIsRefusedByName) {
  const ModelConfig c = TinyConfig();
  const std::string path = ::testing::TempDir() + "rewam_other_version.pt";
  {
    // What a later build would write: this build's fields with another format version.
    Model(c, 1).Save(path);
    torch::serialize::InputArchive in;
    in.load_from(path);
    torch::Tensor config;
    ASSERT_TRUE(in.try_read("rewam_model_config", config));
    torch::serialize::OutputArchive out;
    out.write("rewam_format_version", torch::tensor(static_cast<int64_t>(kModelFormatVersion + 1)));
    out.write("rewam_model_config", config);
    out.save_to(path);
  }
  try {
    (void)Model::Load(path);
    FAIL() << "a model of format version " << kModelFormatVersion + 1 << " was accepted";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(path), std::string::npos) << what;
    EXPECT_NE(what.find("format version " + std::to_string(kModelFormatVersion + 1)), std::string::npos) << what;
    EXPECT_NE(what.find("this build reads " + std::to_string(kModelFormatVersion)), std::string::npos) << what;
  }
  std::remove(path.c_str());
}

// A checkpoint whose weight bytes were changed after saving is refused: a flipped bit by the checksum, a NaN by
// name. The shipped model, written before the checksum existed, loads as it is.
TEST(ModelFile, CorruptedWeightsAreRefused) {
  const ModelConfig c = TinyConfig();
  const std::string path = ::testing::TempDir() + "rewam_corrupt.pt";
  Model model(c, 7);
  model.RandomizeParameters(3, 0.5f);
  model.Save(path);
  ASSERT_NO_THROW((void)Model::Load(path));
  std::string bytes;
  {
    std::ifstream in(path, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  // Where one weight of the middle of the model is stored (random values: its 4 bytes occur once).
  const std::vector<float> flat = model.FlatParameters();
  const float w = flat[flat.size() / 2];
  const std::string pattern(reinterpret_cast<const char*>(&w), sizeof(w));
  const auto at = bytes.find(pattern);
  ASSERT_NE(at, std::string::npos);
  ASSERT_EQ(bytes.find(pattern, at + 1), std::string::npos);
  auto write_with = [&](const std::string& four) {
    std::string b = bytes;
    b.replace(at, 4, four);
    std::ofstream(path, std::ios::binary | std::ios::trunc) << b;
  };
  auto error_of = [&]() -> std::string {
    try {
      (void)Model::Load(path);
    } catch (const Error& e) {
      return e.what();
    }
    return "";
  };
  std::string flipped = pattern;
  flipped[1] = static_cast<char>(flipped[1] ^ 0x10);
  write_with(flipped);
  EXPECT_NE(error_of().find("the weights do not match their checksum: the file is corrupted"), std::string::npos)
      << error_of();
  const float nan = std::numeric_limits<float>::quiet_NaN();
  write_with(std::string(reinterpret_cast<const char*>(&nan), sizeof(nan)));
  EXPECT_NE(error_of().find("the weights hold NaN or infinite values"), std::string::npos) << error_of();
  std::remove(path.c_str());
  EXPECT_NO_THROW((void)Model::Load(std::string(REWAM_SOURCE_DIR) + "/models/rewam-small.pt"));
}

}  // namespace
}  // namespace rewam::model
