// A checkpoint of another format version must be refused with a message naming the file and both versions. Writing
// such a file needs libtorch's archive API, so this one test file sees torch headers (like the model's sources).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cstdio>
#include <string>

#include "rewam/core/error.h"
#include "rewam/core/model.h"

namespace rewam::model {
namespace {

TEST(ModelFile, OtherFormatVersionIsRefusedByName) {
  ModelConfig c;
  c.d_model = 8;
  c.heads = 2;
  c.dit_blocks = 1;
  c.world_blocks = 1;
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

}  // namespace
}  // namespace rewam::model
