#include "harness.h"

#include <gtest/gtest.h>

#include <chrono>
#include <cstdlib>
#include <stdexcept>
#include <thread>

namespace rewam::bench {
namespace {

TEST(Harness, OkRowComesBackFromTheChild) {
  const RunResult r = RunCase([] {
    return Row{{"iterations", 12LL}, {"time_ms", 3.5}, {"solver", std::string("ipopt")}, {"feasible", true}};
  });
  ASSERT_EQ(r.status, RunStatus::kOk) << r.message;
  EXPECT_EQ(std::get<long long>(r.row.at("iterations")), 12);
  EXPECT_DOUBLE_EQ(std::get<double>(r.row.at("time_ms")), 3.5);
  EXPECT_EQ(std::get<std::string>(r.row.at("solver")), "ipopt");
  EXPECT_TRUE(std::get<bool>(r.row.at("feasible")));
}

TEST(Harness, FailuresBecomeStatuses) {
  const RunResult thrown = RunCase([]() -> Row { throw std::runtime_error("no convergence"); });
  EXPECT_EQ(thrown.status, RunStatus::kFailed);
  EXPECT_EQ(thrown.message, "no convergence");
  const RunResult crashed = RunCase([]() -> Row { std::abort(); });
  EXPECT_EQ(crashed.status, RunStatus::kCrashed);
  EXPECT_NE(crashed.message.find("signal"), std::string::npos);
  RunOptions quick;
  quick.timeout_seconds = 0.3;
  const RunResult hung = RunCase(
      []() -> Row {
        std::this_thread::sleep_for(std::chrono::seconds(30));
        return {};
      },
      quick);
  EXPECT_EQ(hung.status, RunStatus::kTimeout);
  EXPECT_LT(hung.wall_seconds, 10.0);  // it was killed, not waited for
  RunOptions inproc;
  inproc.isolate = false;
  EXPECT_EQ(RunCase([]() -> Row { throw std::runtime_error("x"); }, inproc).status, RunStatus::kFailed);
}

TEST(Harness, PercentilesMatchNumpy) {
  // numpy.percentile([1, 2, 3, 4, 10], 95) = 8.8; median 3; percentile([5], 95) = 5.
  EXPECT_DOUBLE_EQ(Percentile({10, 1, 3, 2, 4}, 95), 8.8);
  EXPECT_DOUBLE_EQ(Percentile({10, 1, 3, 2, 4}, 50), 3.0);
  EXPECT_DOUBLE_EQ(Percentile({5}, 95), 5.0);
  const Stats s = Summarize({1, 2, 3, 4});
  EXPECT_EQ(s.n, 4);
  EXPECT_DOUBLE_EQ(s.median, 2.5);
  EXPECT_DOUBLE_EQ(s.p95, 3.85);
  EXPECT_DOUBLE_EQ(s.mean, 2.5);
}

TEST(Harness, LogIsTypedAndSelfDescribing) {
  Log log("solver comparison", {{"solver", ColumnType::kText, ""}, {"time", ColumnType::kReal, "ms"}});
  log.SetMeta("seed", "7");
  RunResult a;
  a.row = {{"solver", std::string("ceres, fast")}, {"time", 2.0}};
  log.Add("case \"1\"", a);
  RunResult b;
  b.status = RunStatus::kTimeout;
  b.row = {{"solver", std::string("ceres, fast")}};
  log.Add("case 2", b);
  RunResult bad;
  bad.row = {{"time", std::string("slow")}};
  EXPECT_THROW(log.Add("bad", bad), std::invalid_argument);
  bad.row = {{"undeclared", 1.0}};
  EXPECT_THROW(log.Add("bad", bad), std::invalid_argument);
  const std::string csv = log.ToCsv();
  EXPECT_NE(csv.find("\"case \"\"1\"\"\",ok"), std::string::npos) << csv;
  EXPECT_NE(csv.find("\"ceres, fast\""), std::string::npos);
  EXPECT_NE(csv.find("time [ms]"), std::string::npos);
  const std::string json = log.ToJson();
  for (const char* key : {"git_commit", "cpu", "cores", "seed", "\"type\": \"real\"", "timeout"})
    EXPECT_NE(json.find(key), std::string::npos) << key;
  const std::string md = log.SummaryMarkdown("solver", {"time"});
  EXPECT_NE(md.find("| ceres, fast | 2 | 1 | 0 | 0 | 1 | 2 | 2 |"), std::string::npos) << md;
  EXPECT_NE(SvgBarChart("t", "ms", {"x"}, {Summarize({1, 2})}).find("<svg"), std::string::npos);
}

}  // namespace
}  // namespace rewam::bench
