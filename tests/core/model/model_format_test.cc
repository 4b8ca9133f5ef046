// A checkpoint of another format version must be refused with a message naming the file and both versions. Writing
// such a file needs libtorch's archive API, so this one test file sees torch headers (like the model's sources).
#include <gtest/gtest.h>
#include <torch/torch.h>
#include <zlib.h>

#include <cstdint>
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
  // With `fix_crc`, the zip entry holding the weight gets the CRC-32 of its new bytes, as a tool that rewrites the
  // archive would: the archive is intact, the weights are not.
  auto write_with = [&](const std::string& four, bool fix_crc) {
    std::string b = bytes;
    b.replace(at, 4, four);
    if (fix_crc) {
      auto u16 = [&b](size_t i) { return static_cast<size_t>(static_cast<unsigned char>(b[i]) |
                                                             static_cast<unsigned char>(b[i + 1]) << 8); };
      auto u32 = [&](size_t i) { return static_cast<std::uint32_t>(u16(i) | u16(i + 2) << 16); };
      auto put32 = [&b](size_t i, std::uint32_t v) {
        for (int k = 0; k < 4; ++k) b[i + k] = static_cast<char>(v >> (8 * k) & 0xff);
      };
      // PyTorch writes each entry with a data descriptor (flag bit 3): the CRC is in the central directory and in
      // the descriptor after the data, the local header holds zeros.
      bool found = false;
      for (size_t c = b.find(std::string("PK\x01\x02", 4)); c != std::string::npos && !found;
           c = b.find(std::string("PK\x01\x02", 4), c + 4)) {
        const size_t local = u32(c + 42), size = u32(c + 20);
        const size_t data = local + 30 + u16(local + 26) + u16(local + 28);
        if (at < data || at >= data + size) continue;
        found = true;
        const auto crc = static_cast<std::uint32_t>(
            crc32(0L, reinterpret_cast<const Bytef*>(b.data() + data), static_cast<uInt>(size)));
        put32(c + 16, crc);
        if (u16(local + 6) & 0x8) {
          const bool signed_descriptor = b.compare(data + size, 4, std::string("PK\x07\x08", 4)) == 0;
          put32(data + size + (signed_descriptor ? 4 : 0), crc);
        } else {
          put32(local + 14, crc);
        }
      }
      ASSERT_TRUE(found);
    }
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
  // A flipped bit: the zip entry's CRC no longer matches, refused before libtorch parses the archive.
  write_with(flipped, false);
  EXPECT_NE(error_of().find("the file is corrupted (entry '"), std::string::npos) << error_of();
  EXPECT_NE(error_of().find("CRC error"), std::string::npos) << error_of();
  // The same bit with the CRC recomputed: the weights' own checksum refuses it.
  write_with(flipped, true);
  EXPECT_NE(error_of().find("the weights do not match their checksum: the file is corrupted"), std::string::npos)
      << error_of();
  const float nan = std::numeric_limits<float>::quiet_NaN();
  write_with(std::string(reinterpret_cast<const char*>(&nan), sizeof(nan)), true);
  EXPECT_NE(error_of().find("the weights hold NaN or infinite values"), std::string::npos) << error_of();
  std::remove(path.c_str());
  EXPECT_NO_THROW((void)Model::Load(std::string(REWAM_SOURCE_DIR) + "/models/rewam-small.pt"));
}

}  // namespace
}  // namespace rewam::model
