// Data-parallel training over c10d (Gloo) on loopback, the ranks as threads of this process (model.h, Trainer):
// two ranks compute the single-process step on the same global batch; resume restores every rank; ranks that
// disagree, or a rank that never joins, stop with a clear error.
//
// What is equal and what is not: the two ranks draw the same batches and the same random numbers per scene as the
// single process (slices of the global batch's draws) and divide by the same global mask totals, so the global
// loss and gradient are the same sums, added in another order (each rank's share, then the all-reduce; the
// network on half batches): equal to float rounding, not bit for bit. Over several AdamW steps the parameters
// then agree to float rounding except where the exact gradient is zero (e.g. attention key biases, which the
// softmax ignores): there the rounding noise is all the gradient there is, and Adam's m / sqrt(v) turns it into
// steps of up to about lr, in one run as in the other. Two two-rank runs (interrupted and resumed, or not) agree
// bit for bit.
//
// Model's constructor draws its initial weights from libtorch's global generator, which two ranks built at once
// in one process share; each rank therefore sets its parameters with RandomizeParameters (a seeded generator of
// its own), which also makes every path of the network live.
#include <unistd.h>

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <thread>

#include "rewam/core/error.h"
#include "rewam/core/model.h"
#include "../../free_port.h"
#include "test_scenes.h"

namespace rewam::model {
namespace {

using testing::MakeScene;

int FreePort() {
  const int port = rewam::testing::FreeLoopbackPort();
  EXPECT_GT(port, 0);
  return port;
}

TrainConfig SmallConfig() {
  TrainConfig c;
  c.model.d_model = 16;
  c.model.heads = 2;
  c.model.dit_blocks = 2;
  c.model.world_blocks = 1;
  c.model.ffn_mult = 2;
  c.model.max_agents = 4;
  c.model.max_lane_chunks = 6;
  c.model.lane_points = 4;
  c.model.levels = 2;
  c.model.modes = 2;
  c.model.flow_steps = 2;
  c.batch_size = 5;  // split 2 + 3 over two ranks
  c.teacher_forcing = 0.5;
  c.lambda_level0 = 0.5;
  c.grad_clip = 0.5;
  c.weight_decay = 0.01;
  c.warmup_steps = 0;
  c.threads = 1;
  c.seed = 3;
  return c;
}

// Scenes with 0 to 3 agents, some with futures that end early, so the ranks' slices have different mask totals.
std::vector<SceneFeatures> Features(const TrainConfig& c) {
  std::vector<Scene> scenes = {MakeScene("a", 4.0, {{15, 0, 0, 3}}),
                               MakeScene("b", 10.0, {{-12, 3.5, 0, 12}, {30, 0, 0, 9}}),
                               MakeScene("c", 14.0, {{30, 3.5, 3.14159, 8}, {20, 0, 0, 10}, {-20, 3.5, 0, 11}}),
                               MakeScene("d", 7.0, {}),
                               MakeScene("e", 9.0, {{10, 3.5, 0, 6}}),
                               MakeScene("f", 12.0, {{40, 0, 0, 12}, {-8, 3.5, 0, 13}}),
                               MakeScene("g", 5.0, {{25, 3.5, 3.14159, 5}}),
                               MakeScene("h", 11.0, {{18, 0, 0, 7}, {35, 3.5, 0, 9}})};
  for (size_t i = 0; i < scenes.size(); i += 3)
    for (auto& a : scenes[i].agents)
      a.future.erase(std::remove_if(a.future.begin(), a.future.end(), [](const ObjectState& s) { return s.t > 2.2; }),
                     a.future.end());
  std::vector<SceneFeatures> fs;
  for (const Scene& s : scenes) fs.push_back(ExtractFeatures(s, c.model));
  return fs;
}

const std::vector<std::pair<std::string, int>> kStages = {{"world", 1}, {"level1", 1}, {"levelk", 2}};

// `body(rank)` on `world` threads; the first exception of any rank is rethrown.
void OnRanks(int world, const std::function<void(int)>& body) {
  std::vector<std::exception_ptr> errors(static_cast<size_t>(world));
  std::vector<std::thread> threads;
  for (int r = 0; r < world; ++r)
    threads.emplace_back([&, r] {
      try {
        body(r);
      } catch (...) {
        errors[static_cast<size_t>(r)] = std::current_exception();
      }
    });
  for (auto& t : threads) t.join();
  for (auto& e : errors)
    if (e) std::rethrow_exception(e);
}

DistributedOptions Rank(int rank, int world, int port, double timeout = 60) {
  DistributedOptions d;
  d.master_port = port;
  d.world_size = world;
  d.rank = rank;
  d.local_rank = rank;
  d.timeout_seconds = timeout;
  return d;
}

constexpr int kSteps = 3;

struct Trajectory {
  std::vector<std::vector<float>> gradients;  // per stage, at the initial parameters
  std::vector<double> initial_losses;
  std::vector<std::vector<double>> losses;    // per stage, per step
  std::vector<float> initial, final;
};

// From RandomizeParameters(11): each stage's gradient at the initial parameters, then kSteps steps of each stage.
Trajectory Train(Trainer& t) {
  Trajectory r;
  t.mutable_model().RandomizeParameters(11, 0.3f);
  r.initial = t.model().FlatParameters();
  for (const auto& [stage, k] : kStages) {
    r.gradients.emplace_back();
    r.initial_losses.push_back(t.LossForTest(stage, k, false, &r.gradients.back()));
  }
  for (const auto& [stage, k] : kStages) {
    r.losses.emplace_back();
    for (int i = 0; i < kSteps; ++i) r.losses.back().push_back(t.Step(stage, k));
  }
  r.final = t.model().FlatParameters();
  return r;
}

TEST(DataParallel, TwoRanksMatchOneProcessInEveryStage) {
  const TrainConfig c = SmallConfig();
  const auto fs = Features(c);
  Trainer one_trainer(c, fs);
  const Trajectory one = Train(one_trainer);
  const int port = FreePort();
  std::vector<Trajectory> two(2);
  OnRanks(2, [&](int r) {
    Trainer t(c, fs, Rank(r, 2, port));
    EXPECT_EQ(t.rank(), r);
    EXPECT_EQ(t.world_size(), 2);
    two[static_cast<size_t>(r)] = Train(t);
  });
  // Every rank holds the same gradients, losses and parameters (the same all-reduced sums, the same update).
  EXPECT_EQ(two[0].gradients, two[1].gradients);
  EXPECT_EQ(two[0].losses, two[1].losses);
  EXPECT_EQ(two[0].final, two[1].final);
  // The global batch's loss and gradient equal the single process's to float rounding, in every stage.
  for (size_t s = 0; s < kStages.size(); ++s) {
    const auto &g1 = one.gradients[s], &g2 = two[0].gradients[s];
    ASSERT_EQ(g1.size(), g2.size());
    double worst = 0, scale = 0;
    for (size_t i = 0; i < g1.size(); ++i) {
      worst = std::max(worst, static_cast<double>(std::abs(g1[i] - g2[i])));
      scale = std::max(scale, static_cast<double>(std::abs(g1[i])));
    }
    std::printf("%s: loss %.8f (one process) vs %.8f (two ranks); gradient differs by up to %.3g of %.3g\n",
                kStages[s].first.c_str(), one.initial_losses[s], two[0].initial_losses[s], worst, scale);
    EXPECT_NEAR(two[0].initial_losses[s], one.initial_losses[s], 1e-6 * std::abs(one.initial_losses[s]));
    EXPECT_GT(scale, 1e-2);
    EXPECT_LT(worst, 1e-5 * scale) << kStages[s].first;
    for (int i = 0; i < kSteps; ++i)
      EXPECT_NEAR(two[0].losses[s][static_cast<size_t>(i)], one.losses[s][static_cast<size_t>(i)],
                  1e-5 * std::abs(one.losses[s][static_cast<size_t>(i)]))
          << kStages[s].first << " step " << i;
  }
  // The parameters after the 3 x kSteps steps.
  ASSERT_EQ(one.initial, two[0].initial);
  double moved = 0, moved2 = 0, diff2 = 0, worst = 0;
  size_t off = 0;
  for (size_t i = 0; i < one.final.size(); ++i) {
    const double m = std::abs(one.final[i] - one.initial[i]), d = std::abs(one.final[i] - two[0].final[i]);
    moved = std::max(moved, m);
    moved2 += m * m;
    diff2 += d * d;
    worst = std::max(worst, d);
    off += d > 1e-5 ? 1 : 0;
  }
  std::printf("after %d steps of each stage: parameters moved by up to %.3g (L2 %.3g); two ranks vs one process: "
              "L2 difference %.3g, largest %.3g, %zu of %zu values differ by more than 1e-5\n",
              kSteps, moved, std::sqrt(moved2), std::sqrt(diff2), worst, off, one.final.size());
  EXPECT_GT(moved, 1e-3);
  EXPECT_LT(std::sqrt(diff2), 2e-3 * std::sqrt(moved2));
}

TEST(DataParallel, ResumeRestoresEveryRank) {
  TrainConfig c = SmallConfig();
  const auto fs = Features(c);
  const std::string path = ::testing::TempDir() + "rewam_ddp_resume_" + std::to_string(getpid()) + ".ckpt";
  // Uninterrupted: 4 level-1 steps on two ranks.
  std::vector<float> straight, resumed;
  int port = FreePort();
  OnRanks(2, [&](int r) {
    Trainer t(c, fs, Rank(r, 2, port));
    t.mutable_model().RandomizeParameters(11, 0.3f);
    for (int i = 0; i < 4; ++i) (void)t.Step("level1", 1);
    if (r == 0) straight = t.model().FlatParameters();
  });
  // Interrupted after 2 steps (rank 0 writes the checkpoint), resumed by both ranks in a new group.
  port = FreePort();
  OnRanks(2, [&](int r) {
    Trainer t(c, fs, Rank(r, 2, port));
    t.mutable_model().RandomizeParameters(11, 0.3f);
    for (int i = 0; i < 2; ++i) (void)t.Step("level1", 1);
    if (r == 0) t.SaveCheckpoint(path);
  });
  port = FreePort();
  OnRanks(2, [&](int r) {
    Trainer t = Trainer::Resume(path, fs, Rank(r, 2, port));
    for (int i = 0; i < 2; ++i) (void)t.Step("level1", 1);
    if (r == 0) resumed = t.model().FlatParameters();
  });
  std::remove(path.c_str());
  ASSERT_FALSE(straight.empty());
  EXPECT_EQ(resumed, straight);
}

TEST(DataParallel, RanksWithDifferentDataStopWithAClearError) {
  const TrainConfig c = SmallConfig();
  const auto fs = Features(c);
  auto fewer = fs;
  fewer.pop_back();
  const int port = FreePort();
  std::vector<std::string> messages(2);
  OnRanks(2, [&](int r) {
    try {
      Trainer t(c, r == 0 ? fs : fewer, Rank(r, 2, port));
      (void)t.Step("world", 1);
    } catch (const Error& e) {
      messages[static_cast<size_t>(r)] = e.what();
    }
  });
  for (const auto& m : messages) EXPECT_NE(m.find("the ranks disagree on the training scenes"), std::string::npos) << m;
}

TEST(DataParallel, ARankThatNeverJoinsIsAnErrorAfterTheTimeout) {
  const TrainConfig c = SmallConfig();
  try {
    Trainer t(c, Features(c), Rank(0, 2, FreePort(), 2.0));
    FAIL() << "rank 0 of 2 started alone";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("rank 0 of 2"), std::string::npos) << m;
    EXPECT_NE(m.find("the group did not assemble"), std::string::npos) << m;
  }
}

TEST(DataParallel, OptionsAreValidated) {
  const TrainConfig c = SmallConfig();
  const auto fs = Features(c);
  auto expect = [&](const DistributedOptions& d, const std::string& what) {
    try {
      Trainer t(c, fs, d);
      ADD_FAILURE() << "accepted: " << what;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
    }
  };
  expect(Rank(2, 2, 29500), "rank (RANK, --rank)");
  expect(Rank(0, 0, 29500), "world size");
  expect(Rank(0, 2, 70000), "master port");
  expect(Rank(0, 2, 29500, 0.0), "timeout");
  TrainConfig small = c;
  small.batch_size = 1;
  try {
    Trainer t(small, fs, Rank(0, 2, 29500));
    ADD_FAILURE() << "a global batch of 1 on 2 ranks";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("at least one scene per rank"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace rewam::model
