// The property test of the refiner's verdict (issue 28), the small run: 1,000 perturbed trajectories over the real
// and synthetic samples, every claim of feasible judged by the independent checker (feasibility_checker.h). The
// long run (10,000) is benchmarks/bench_feasible.cc.
#include <gtest/gtest.h>

#include <deque>
#include <string>

#include "feasibility_property.h"

namespace rewam::refine::testing {
namespace {

const std::deque<PropertyScene>& Scenes() {
  static const std::deque<PropertyScene> scenes = LoadPropertyScenes(REWAM_SOURCE_DIR);
  return scenes;
}

void ExpectNoFalseClaim(Backend backend, int first, int count) {
  RefineOptions options;
  options.backend = backend;
  PropertyTally tally;
  for (int i = first; i < first + count; ++i) tally.Add(RunOne(Scenes(), i, options, 1));
  std::string examples;
  for (const std::string& e : tally.examples) examples += "\n  " + e;
  EXPECT_EQ(tally.trajectories, count);
  EXPECT_EQ(tally.rejected_claims, 0) << "of " << tally.claims << " claims" << examples;
  EXPECT_EQ(tally.rejected_before_claims, 0) << "of " << tally.before_claims << " input claims" << examples;
  // The test can fail: some claims are made (the expert and mild perturbations verify), and not all are.
  EXPECT_GT(tally.claims, count / 10);
  EXPECT_LT(tally.claims, count);
}

TEST(FeasibilityProperty, ScenesCoverRealSyntheticAndOverlaps) {
  int real = 0, synthetic = 0, overlap = 0;
  for (const PropertyScene& s : Scenes()) {
    real += s.origin == "real" ? 1 : 0;
    synthetic += s.origin == "synthetic" ? 1 : 0;
    overlap += s.scene.id.find("+overlap") != std::string::npos ? 1 : 0;
  }
  EXPECT_GT(real, 100);
  EXPECT_GT(synthetic, 20);
  EXPECT_GT(overlap, 20);
}

// 1,000 in all: 350 with Ceres (the planner's default backend), 650 with the smoothing baseline (the kinematic
// enforcer after a filter: fast), over every scene and every kind of perturbation.
TEST(FeasibilityProperty, CeresClaimsHoldForTheIndependentChecker) { ExpectNoFalseClaim(Backend::kCeres, 0, 350); }
TEST(FeasibilityProperty, SmoothClaimsHoldForTheIndependentChecker) {
  ExpectNoFalseClaim(Backend::kSmooth, 350, 650);
}

}  // namespace
}  // namespace rewam::refine::testing
