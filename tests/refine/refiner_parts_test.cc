// The Refiner object (its solvers reused across calls and threads) and the parts of a refinement
// (refine/src/refine_parts.h): the candidate ranking and the retry policy on constructed verification outcomes.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <map>
#include <regex>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "refine_fixtures.h"
#include "refine_parts.h"
#include "rewam/core/angles.h"
#include "rewam/core/error.h"
#include "rewam/core/synthetic.h"
#include "rewam/refine/refiner.h"

namespace rewam::refine {
namespace {

using fixtures::Corridor;
using fixtures::JunctionTurn;
using fixtures::NavsimFrom;
using fixtures::Start;

using internal::Candidate;
using internal::Retry;
using internal::SolveFacts;

// One refinement to make: its input, map and options.
struct Case {
  std::string name;
  RefineInput input;
  const SceneContext* context = nullptr;
  RefineOptions options;
};

// Cases that take every path of a refinement: each backend kind, a point mass, the every-pair retry (a crossing
// car the pair screen misses), the deeper-drivable retry (a synthetic intersection), a fallback (a corridor
// narrower than the car, an emergency stop with Ceres).
std::vector<Case> Cases(const SceneContext* corridor, const SceneContext* narrow, const SceneContext* junction,
                        const Scene& junction_scene) {
  std::vector<Case> cases;
  const auto add = [&](const std::string& name, RefineInput in, const SceneContext* ctx, Backend backend) {
    Case c;
    c.name = name + " / " + ToString(backend);
    c.input = std::move(in);
    c.context = ctx;
    c.options.backend = backend;
    c.options.time_budget_s = 300.0;  // no deadline: the results must not depend on the machine's load
    cases.push_back(std::move(c));
  };
  const RefineInput parked = fixtures::StraightPastAParkedCar();
  for (const Backend b : {Backend::kIpopt, Backend::kCeres, Backend::kSmooth}) add("parked car", parked, corridor, b);

  RefineInput crossing;
  crossing.initial = Start(8.0);
  crossing.trajectory = NavsimFrom([](double t) { return Vec2(8 * t + 3 * t * t, 0.0); });
  Obstacle cross;
  cross.id = "crossing";
  cross.length = 4.5;
  cross.width = 1.9;
  cross.center = Trajectory({{0.0, {36.0, -32.0, kPi / 2}}, {5.0, {36.0, 18.0, kPi / 2}}});
  crossing.obstacles.push_back(cross);
  for (const Backend b : {Backend::kIpopt, Backend::kCeres}) add("crossing car", crossing, corridor, b);

  RefineInput turn;
  turn.trajectory = JunctionTurn();
  turn.initial = EgoInitialState(junction_scene);
  turn.vehicle = junction_scene.ego.vehicle;
  add("junction turn", turn, junction, Backend::kCeres);

  RefineInput narrow_road;  // a corridor narrower than the car: every candidate leaves it
  narrow_road.initial = Start(8.0);
  narrow_road.trajectory = NavsimFrom([](double t) { return Vec2(8 * t, 0.0); });
  add("narrow corridor", narrow_road, narrow, Backend::kIpopt);

  // Braking at 10 m/s^2: Ceres' penalty rounds stall at a profile whose filtered jerk fails the metric (the known
  // limitation of refiner_test's ComfortRepair), so the enforced input is returned.
  RefineInput stop;
  stop.initial = Start(12.0);
  stop.trajectory = NavsimFrom([](double t) { return Vec2(t < 1.2 ? 12 * t - 0.5 * 10 * t * t : 7.2, 0.0); });
  add("emergency stop", stop, corridor, Backend::kCeres);

  RefineInput walker;
  walker.point_mass = true;
  walker.initial = Start(1.2);
  walker.vehicle.length = 0.6;
  walker.vehicle.width = 0.6;
  walker.trajectory = NavsimFrom([](double t) { return Vec2(1.2 * t, 0.2 * std::sin(4 * t)); });
  add("pedestrian", walker, corridor, Backend::kIpopt);
  return cases;
}

// The solver message without its timings ("set-up 0.145 ms, solve 1.580 ms").
std::string Untimed(const std::string& message) {
  static const std::regex timing("[0-9.]+ ms");
  return std::regex_replace(message, timing, "T ms");
}

void ExpectSamePoses(const std::vector<Pose2>& a, const std::vector<Pose2>& b, const std::string& what) {
  ASSERT_EQ(a.size(), b.size()) << what;
  for (size_t k = 0; k < a.size(); ++k) {
    EXPECT_EQ(a[k].x, b[k].x) << what << " pose " << k;
    EXPECT_EQ(a[k].y, b[k].y) << what << " pose " << k;
    EXPECT_EQ(a[k].heading, b[k].heading) << what << " pose " << k;
  }
}

// Everything a result says, to the bit, but its timings.
void ExpectSameResult(const RefineResult& a, const RefineResult& b, const std::string& what) {
  EXPECT_EQ(a.source, b.source) << what;
  EXPECT_EQ(a.feasible, b.feasible) << what;
  EXPECT_EQ(a.fallback, b.fallback) << what;
  EXPECT_EQ(a.reason, b.reason) << what;
  EXPECT_EQ(a.solve_status, b.solve_status) << what;
  EXPECT_EQ(Untimed(a.solver_message), Untimed(b.solver_message)) << what;
  EXPECT_EQ(a.iterations, b.iterations) << what;
  EXPECT_EQ(a.deadline_hits, b.deadline_hits) << what;
  EXPECT_EQ(a.before.Summary(), b.before.Summary()) << what;
  EXPECT_EQ(a.after.Summary(), b.after.Summary()) << what;
  EXPECT_EQ(a.cost, b.cost) << what;
  EXPECT_EQ(a.cost_terms, b.cost_terms) << what;
  EXPECT_EQ(a.mean_displacement, b.mean_displacement) << what;
  EXPECT_EQ(a.max_displacement, b.max_displacement) << what;
  ExpectSamePoses(a.resampled, b.resampled, what + " resampled");
  ExpectSamePoses(a.dense.Poses(), b.dense.Poses(), what + " dense");
  ASSERT_EQ(a.controls.size(), b.controls.size()) << what;
  for (size_t k = 0; k < a.controls.size(); ++k) {
    EXPECT_EQ(a.controls[k].acceleration, b.controls[k].acceleration) << what << " control " << k;
    EXPECT_EQ(a.controls[k].steering_rate, b.controls[k].steering_rate) << what << " control " << k;
  }
  ASSERT_EQ(a.enforced.has_value(), b.enforced.has_value()) << what;
  if (a.enforced) ExpectSamePoses(a.enforced->resampled, b.enforced->resampled, what + " enforced");
  EXPECT_EQ(a.duals.rows.size(), b.duals.rows.size()) << what;
  EXPECT_EQ(a.duals.duals.ipopt.has_value(), b.duals.duals.ipopt.has_value()) << what;
  if (a.duals.duals.ipopt && b.duals.duals.ipopt) {
    EXPECT_EQ(a.duals.duals.ipopt->lambda, b.duals.duals.ipopt->lambda) << what;
  }
  EXPECT_EQ(a.duals.duals.ceres.has_value(), b.duals.duals.ceres.has_value()) << what;
  if (a.duals.duals.ceres && b.duals.duals.ceres) {
    EXPECT_EQ(a.duals.duals.ceres->upper, b.duals.duals.ceres->upper) << what;
    EXPECT_EQ(a.duals.duals.ceres->mu, b.duals.duals.ceres->mu) << what;
  }
}

class RefinerObject : public ::testing::Test {
 protected:
  void SetUp() override {
    GeneratorOptions g;
    g.seed = 3003;
    junction_scene_ = SceneGenerator(g).Generate(10);
    junction_ = SceneContext::FromScene(junction_scene_);
    cases_ = Cases(&corridor_, &narrow_, &junction_, junction_scene_);
  }
  SceneContext corridor_ = Corridor(-6.0, 6.0);
  SceneContext narrow_ = Corridor(-1.0, 1.0);  // 2.0 m < the car's 2.297 m
  Scene junction_scene_;
  SceneContext junction_;
  std::vector<Case> cases_;
};

// The cases take the paths they are meant to (else the comparisons below would compare less than they claim).
TEST_F(RefinerObject, TheCasesTakeTheRetriesAndFallbacksTheyStandFor) {
  Refiner refiner;
  std::map<std::string, RefineResult> r;
  for (const Case& c : cases_) r[c.name] = refiner.Refine(c.input, c.context, c.options);
  for (const char* name : {"crossing car / ipopt", "crossing car / ceres"}) {
    EXPECT_EQ(r[name].solver_message.rfind("second solve", 0), 0u) << name << ": " << r[name].solver_message;
  }
  EXPECT_NE(r["junction turn / ceres"].solver_message.find("drivable margin 0.35"), std::string::npos)
      << r["junction turn / ceres"].solver_message;
  EXPECT_FALSE(r["narrow corridor / ipopt"].feasible);
  EXPECT_TRUE(r["narrow corridor / ipopt"].fallback);
  const RefineResult& stop = r["emergency stop / ceres"];
  EXPECT_EQ(stop.source, Source::kEnforced) << stop.reason << " / " << stop.solver_message;
  EXPECT_EQ(r["pedestrian / ipopt"].solver_message, "point mass: smoothed and speed-clamped");
  EXPECT_EQ(r["parked car / smooth"].solve_status, solvers::SolveStatus::kNotSet);
}

// A Refiner that refined every case before (three rounds, its solvers reused: each backend's made once) gives what
// a new one gives.
TEST_F(RefinerObject, AReusedRefinerGivesTheResultsOfNewOnes) {
  std::vector<RefineResult> fresh;
  for (const Case& c : cases_) fresh.push_back(RefineTrajectory(c.input, c.context, c.options));
  Refiner refiner;
  for (int round = 0; round < 3; ++round) {
    for (size_t i = 0; i < cases_.size(); ++i) {
      const Case& c = cases_[i];
      ExpectSameResult(refiner.Refine(c.input, c.context, c.options), fresh[i],
                       c.name + ", round " + std::to_string(round));
    }
  }
}

// Two Refiners on two threads, each refining every case (in opposite orders), and the two workers of one Refiner
// on two threads, give what one thread gives.
TEST_F(RefinerObject, TwoThreadsGiveTheResultsOfOne) {
  std::vector<RefineResult> sequential;
  {
    Refiner refiner;
    for (const Case& c : cases_) sequential.push_back(refiner.Refine(c.input, c.context, c.options));
  }
  const size_t n = cases_.size();
  const auto run = [&](Refiner& refiner, int worker, bool reversed, std::vector<RefineResult>& out) {
    out.resize(n);
    for (size_t j = 0; j < n; ++j) {
      const size_t i = reversed ? n - 1 - j : j;
      out[i] = refiner.Refine(cases_[i].input, cases_[i].context, cases_[i].options, worker);
    }
  };
  std::vector<RefineResult> a, b, c, d;
  {
    Refiner first, second;
    std::thread ta([&] { run(first, 0, false, a); });
    std::thread tb([&] { run(second, 0, true, b); });
    ta.join();
    tb.join();
  }
  {
    Refiner shared(2);
    std::thread tc([&] { run(shared, 0, true, c); });
    std::thread td([&] { run(shared, 1, false, d); });
    tc.join();
    td.join();
  }
  for (size_t i = 0; i < n; ++i) {
    ExpectSameResult(a[i], sequential[i], cases_[i].name + ", thread a");
    ExpectSameResult(b[i], sequential[i], cases_[i].name + ", thread b");
    ExpectSameResult(c[i], sequential[i], cases_[i].name + ", worker 0");
    ExpectSameResult(d[i], sequential[i], cases_[i].name + ", worker 1");
  }
}

TEST(Refiner, BadWorkersAreNamed) {
  try {
    Refiner none(0);
    FAIL() << "a Refiner of 0 workers was made";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("workers must be >= 1 (got 0)"), std::string::npos) << e.what();
  }
  Refiner refiner(2);
  EXPECT_EQ(refiner.workers(), 2);
  RefineInput in;
  in.initial = Start(8.0);
  in.trajectory = NavsimFrom([](double t) { return Vec2(8 * t, 0.0); });
  try {
    (void)refiner.Refine(in, nullptr, RefineOptions(), 2);
    FAIL() << "worker 2 of 2 was used";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("worker 2 is not in [0, 2)"), std::string::npos) << e.what();
  }
  EXPECT_THROW((void)refiner.Refine(in, nullptr, RefineOptions(), -1), Error);
  ModeInput mode;
  mode.ego = in.trajectory;
  SetOptions options;
  options.threads = 3;
  try {
    (void)refiner.RefineSet({mode}, in.initial, VehicleParameters(), {}, nullptr, options);
    FAIL() << "3 threads ran on 2 workers";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("threads (3) exceed the Refiner's workers (2)"), std::string::npos)
        << e.what();
  }
  options.threads = 2;
  const SetResult set = refiner.RefineSet({mode}, in.initial, VehicleParameters(), {}, nullptr, options);
  ASSERT_EQ(set.modes.size(), 1u);
  EXPECT_TRUE(set.modes[0].ego.feasible) << set.modes[0].ego.reason;
}

// ---- ranking ---------------------------------------------------------------------------------------------------

// A verification on which every check holds.
Verification Holding() {
  Verification v;
  v.comfort_direct.pass.fill(true);
  v.comfort_metric.pass.fill(true);
  return v;
}

Candidate Made(Source source, int collisions, int off_drivable, int failed_limits, double displacement) {
  Candidate c;
  c.source = source;
  c.verification = Holding();
  c.verification[Check::kCollision].steps = collisions;
  c.verification[Check::kDrivable].steps = off_drivable;
  const Check limits[] = {Check::kLonAccel, Check::kLatAccel, Check::kLonJerk, Check::kJerk, Check::kYawRate};
  for (int i = 0; i < failed_limits; ++i) {
    c.verification[limits[i]].steps = 1;
    c.verification[limits[i]].worst = 0.5;
    c.verification[limits[i]].time = 1.0;
  }
  c.mean_displacement = displacement;
  return c;
}

const Candidate* Chosen(const std::vector<Candidate>& candidates) {
  const Candidate& input = candidates.back();
  return &internal::ChooseCandidate(candidates, input.verification);
}

TEST(CandidateRanking, AFeasibleRefinedResultIsReturned) {
  const std::vector<Candidate> c = {Made(Source::kRefined, 0, 0, 0, 0.9), Made(Source::kEnforced, 0, 0, 0, 0.1),
                                    Made(Source::kInput, 0, 0, 2, 0.0)};
  EXPECT_EQ(Chosen(c), &c[0]);  // before a closer enforced input: the refined result ties with nothing
  EXPECT_EQ(internal::ChoiceReason(c[0], c, true, ""), "");
}

TEST(CandidateRanking, CollisionsThenDrivableThenLimitsThenDisplacement) {
  {
    const std::vector<Candidate> c = {Made(Source::kRefined, 1, 0, 0, 0.1), Made(Source::kEnforced, 0, 3, 4, 0.1),
                                      Made(Source::kInput, 2, 3, 4, 0.0)};
    EXPECT_EQ(Chosen(c), &c[1]);  // fewer collision steps first, whatever else fails
  }
  {
    const std::vector<Candidate> c = {Made(Source::kRefined, 0, 2, 0, 0.1), Made(Source::kEnforced, 0, 1, 3, 0.1),
                                      Made(Source::kInput, 0, 2, 4, 0.0)};
    EXPECT_EQ(Chosen(c), &c[1]);  // then fewer off-drivable steps
  }
  {
    const std::vector<Candidate> c = {Made(Source::kRefined, 0, 0, 2, 0.1), Made(Source::kEnforced, 0, 0, 1, 0.9),
                                      Made(Source::kInput, 0, 0, 3, 0.0)};
    EXPECT_EQ(Chosen(c), &c[1]);  // then fewer failed limits
  }
  {
    const std::vector<Candidate> c = {Made(Source::kRefined, 0, 0, 1, 0.1), Made(Source::kEnforced, 0, 0, 1, 0.9),
                                      Made(Source::kInput, 0, 0, 1, 0.0)};
    EXPECT_EQ(Chosen(c), &c[0]);  // then the refined result before the others
    EXPECT_EQ(internal::ChoiceReason(c[0], c, false, ""),
              "returned refined (the best candidate) although it fails: " + c[0].verification.Summary());
  }
  {
    const std::vector<Candidate> c = {Made(Source::kEnforced, 0, 0, 1, 0.5), Made(Source::kStopping, 0, 0, 1, 0.4),
                                      Made(Source::kInput, 0, 0, 1, 0.0)};
    EXPECT_EQ(Chosen(c), &c[2]);  // then the smaller displacement (no refined result)
    EXPECT_EQ(internal::ChoiceReason(c[2], c, false, "ipopt: restoration failed"),
              "returned input: refined result missing (ipopt: restoration failed)");
  }
  {
    const std::vector<Candidate> c = {Made(Source::kEnforced, 0, 0, 0, 0.5), Made(Source::kStopping, 0, 0, 0, 0.5),
                                      Made(Source::kInput, 0, 0, 1, 0.0)};
    EXPECT_EQ(Chosen(c), &c[0]);  // equal ranks: the first in the order given
  }
}

TEST(CandidateRanking, NothingCollidingOrLeavingTheRoadMoreThanTheInputIsReturned) {
  // The refined result mends every limit but meets an agent the input missed; the enforced input leaves the road
  // where the input stays on it: the input is returned (the NC/DAC rule), though it fails more limits.
  const std::vector<Candidate> c = {Made(Source::kRefined, 1, 0, 0, 0.1), Made(Source::kEnforced, 0, 1, 0, 0.1),
                                    Made(Source::kInput, 0, 0, 5, 0.0)};
  EXPECT_EQ(Chosen(c), &c[2]);
  EXPECT_EQ(internal::ChoiceReason(c[2], c, false, ""),
            "returned input: refined result fails: " + c[0].verification.Summary());
  // Without the input among them, no candidate qualifies: a programming error, not a silent pick.
  const std::vector<Candidate> without(c.begin(), c.end() - 1);
  EXPECT_THROW((void)internal::ChooseCandidate(without, c[2].verification), std::logic_error);
}

TEST(CandidateRanking, APointMassKeepsItsSmoothedPathUnlessItCollidesMore) {
  const Candidate input = Made(Source::kInput, 1, 0, 2, 0.0);
  const Candidate same = Made(Source::kRefined, 1, 0, 0, 0.3);
  const Candidate more = Made(Source::kRefined, 2, 0, 0, 0.3);
  EXPECT_EQ(&internal::ChoosePointMass(same, input), &same);
  EXPECT_EQ(&internal::ChoosePointMass(more, input), &input);
}

// ---- retry policy ----------------------------------------------------------------------------------------------

RefineResult Returned(Source source, const Verification& after) {
  RefineResult r;
  r.source = source;
  r.after = after;
  r.feasible = after.Feasible();
  return r;
}

TEST(RetryPolicy, EveryPairWhenTheResultCollidesOrFailsAfterAShortcut) {
  const RefineOptions o;
  const RefineResult first = Returned(Source::kRefined, Made(Source::kRefined, 1, 0, 0, 0.0).verification);
  SolveFacts collides;
  collides.refined_fails = collides.refined_collides = true;
  collides.at_limit = true;  // a collision is solved again even after the iteration limit
  EXPECT_FALSE(internal::RetryOptions(Retry::kEveryPair, o, first, collides));  // ... when pairs were screened
  collides.screened = true;
  const std::optional<RefineOptions> every = internal::RetryOptions(Retry::kEveryPair, o, first, collides);
  ASSERT_TRUE(every);
  EXPECT_EQ(every->clearance_screen, kEveryDiscPair);
  EXPECT_EQ(every->solver.ipopt.acceptable_iterations, 15);
  EXPECT_EQ(every->margin, o.margin);
  EXPECT_EQ(internal::RetryWhy(Retry::kEveryPair, o, *every),
            "second solve, every disc pair and full acceptance (the first result failed)");

  SolveFacts fails;
  fails.refined_fails = true;
  EXPECT_FALSE(internal::RetryOptions(Retry::kEveryPair, o, first, fails));  // no shortcut was taken
  fails.accepted_early = true;
  EXPECT_TRUE(internal::RetryOptions(Retry::kEveryPair, o, first, fails));
  fails.at_limit = true;  // an infeasible problem would only take as long again
  EXPECT_FALSE(internal::RetryOptions(Retry::kEveryPair, o, first, fails));
  EXPECT_FALSE(internal::RetryOptions(Retry::kEveryPair, o, first, SolveFacts{}));

  // Replaces the first result when it is no worse: collisions, drivable, limits, refined before others.
  const RefineResult worse = Returned(Source::kRefined, Made(Source::kRefined, 2, 0, 0, 0.0).verification);
  const RefineResult equal = Returned(Source::kRefined, Made(Source::kRefined, 1, 0, 0, 0.0).verification);
  const RefineResult clear = Returned(Source::kEnforced, Made(Source::kEnforced, 0, 0, 3, 0.0).verification);
  EXPECT_FALSE(internal::RetryReplaces(Retry::kEveryPair, worse, first));
  EXPECT_TRUE(internal::RetryReplaces(Retry::kEveryPair, equal, first));
  EXPECT_TRUE(internal::RetryReplaces(Retry::kEveryPair, clear, first));
  const RefineResult enforced_equal = Returned(Source::kEnforced, equal.after);
  EXPECT_FALSE(internal::RetryReplaces(Retry::kEveryPair, enforced_equal, first));
}

TEST(RetryPolicy, TighterMarginWhenOnlyTheMetricComfortFails) {
  Verification metric_uncomfortable = Holding();
  metric_uncomfortable.metric_computed = true;
  metric_uncomfortable.comfort_metric.pass[0] = false;
  const RefineResult first = Returned(Source::kRefined, metric_uncomfortable);
  RefineOptions o;
  const std::optional<RefineOptions> tighter = internal::RetryOptions(Retry::kTighterMargin, o, first, {});
  ASSERT_TRUE(tighter);
  EXPECT_EQ(tighter->margin, 0.9 * 0.85);
  EXPECT_EQ(tighter->drivable_margin, o.drivable_margin);
  EXPECT_EQ(internal::RetryWhy(Retry::kTighterMargin, o, *tighter),
            "margin " + std::to_string(0.9 * 0.85) + " (metric comfort failed at " + std::to_string(0.9) + ")");
  o.margin = 0.7;  // 0.595 < 0.6: no further
  EXPECT_FALSE(internal::RetryOptions(Retry::kTighterMargin, o, first, {}));
  o.margin = 0.9;
  EXPECT_FALSE(internal::RetryOptions(Retry::kTighterMargin, o, Returned(Source::kEnforced, metric_uncomfortable), {}));
  Verification plan_fails = metric_uncomfortable;
  plan_fails[Check::kYawRate].steps = 1;
  EXPECT_FALSE(internal::RetryOptions(Retry::kTighterMargin, o, Returned(Source::kRefined, plan_fails), {}));
  Verification not_computed = metric_uncomfortable;
  not_computed.metric_computed = false;
  EXPECT_FALSE(internal::RetryOptions(Retry::kTighterMargin, o, Returned(Source::kRefined, not_computed), {}));
  EXPECT_FALSE(internal::RetryOptions(Retry::kTighterMargin, o, Returned(Source::kRefined, Holding()), {}));

  EXPECT_TRUE(internal::RetryReplaces(Retry::kTighterMargin, Returned(Source::kRefined, Holding()), first));
  EXPECT_FALSE(internal::RetryReplaces(Retry::kTighterMargin, first, first));
  EXPECT_FALSE(internal::RetryReplaces(Retry::kTighterMargin, Returned(Source::kEnforced, Holding()), first));
}

TEST(RetryPolicy, DeeperDrivableWhenTheMetricsSimulationLeavesTheRoad) {
  Verification leaves = Holding();
  leaves.metric_computed = true;
  leaves.metric_off_drivable_steps = 3;
  const RefineResult first = Returned(Source::kRefined, leaves);
  RefineOptions o;
  const std::optional<RefineOptions> deeper = internal::RetryOptions(Retry::kDeeperDrivable, o, first, {});
  ASSERT_TRUE(deeper);
  EXPECT_EQ(deeper->drivable_margin, 0.1 + 0.25);
  EXPECT_EQ(deeper->margin, o.margin);
  o.drivable_margin = 0.35;  // 0.6 is the deepest
  EXPECT_TRUE(internal::RetryOptions(Retry::kDeeperDrivable, o, first, {}));
  o.drivable_margin = 0.4;
  EXPECT_FALSE(internal::RetryOptions(Retry::kDeeperDrivable, o, first, {}));
  o.drivable_margin = 0.1;
  EXPECT_FALSE(internal::RetryOptions(Retry::kDeeperDrivable, o, Returned(Source::kInput, leaves), {}));
  EXPECT_FALSE(internal::RetryOptions(Retry::kDeeperDrivable, o, Returned(Source::kRefined, Holding()), {}));

  EXPECT_TRUE(internal::RetryReplaces(Retry::kDeeperDrivable, Returned(Source::kRefined, Holding()), first));
  EXPECT_FALSE(internal::RetryReplaces(Retry::kDeeperDrivable, first, first));
}

TEST(RetryPolicy, ARetryNeedsMoreTimeLeftThanTheFirstCallSpentOutsideItsBackend) {
  // budget 1 s, 0.5 s spent of which 0.25 s in the backend: 0.5 s left > 0.25 s.
  EXPECT_TRUE(internal::TimeLeftForRetry(1.0, 0.5, 0.25));
  // 0.5 s spent outside the backend: 0.5 s left is not more.
  EXPECT_FALSE(internal::TimeLeftForRetry(1.0, 0.5, 0.0));
  EXPECT_FALSE(internal::TimeLeftForRetry(1.0, 1.25, 1.0));  // over the budget
}

}  // namespace
}  // namespace rewam::refine
