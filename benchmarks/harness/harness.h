// benchmarks/harness/harness.h: the scenario-benchmark harness (in the manner of OMPL's Benchmark).
//
// A benchmark is a list of cases; each case runs in a child process (fork) with a time limit, so that a crash, an
// abort or a hang of one case becomes a recorded status instead of ending the run. A case returns one Row of typed
// values. The Log is self-describing: it records what ran (experiment name, rewam version and git commit, host,
// CPU model, cores, memory, date, seed and configuration) and the declared columns with their types and units, and
// writes JSON (the log itself), CSV and Markdown summaries.
//
// Statistics: Summarize() gives n, mean, min, max, median and p95, with percentiles by linear interpolation between
// order statistics (NumPy's default): q-th percentile = x[floor(h)] + (h - floor(h)) (x[floor(h)+1] - x[floor(h)]),
// h = (n - 1) q / 100.
#pragma once

#include <functional>
#include <map>
#include <string>
#include <variant>
#include <vector>

namespace rewam::bench {

enum class ColumnType { kInteger, kReal, kText, kBool };

struct Column {
  std::string name;
  ColumnType type = ColumnType::kReal;
  std::string unit;  // "ms", "m", "" ...
};

using Value = std::variant<std::monostate, long long, double, std::string, bool>;
using Row = std::map<std::string, Value>;

enum class RunStatus { kOk, kFailed, kCrashed, kTimeout };
[[nodiscard]] const char* ToString(RunStatus status);

struct RunOptions {
  double timeout_seconds = 120.0;  // wall-clock limit per case
  bool isolate = true;             // false: run in this process (debugging; a crash ends the run)
};

struct RunResult {
  RunStatus status = RunStatus::kOk;
  std::string message;  // exception text, signal name or timeout note
  Row row;
  double wall_seconds = 0.0;
};

// Runs `body` (see the header comment). An exception in `body` gives kFailed with its message.
[[nodiscard]] RunResult RunCase(const std::function<Row()>& body, const RunOptions& options = {});

struct Stats {
  long n = 0;
  double mean = 0, min = 0, max = 0, median = 0, p95 = 0;
};
[[nodiscard]] double Percentile(std::vector<double> values, double q);
[[nodiscard]] Stats Summarize(const std::vector<double>& values);

// This thread's CPU time, seconds (CLOCK_THREAD_CPUTIME_ID).
[[nodiscard]] double ThreadCpuSeconds();
// The 1, 5 and 15 minute load averages as "a b c" (two decimals), or "unknown".
[[nodiscard]] std::string LoadAverage();

struct MachineInfo {
  std::string host, cpu_model, kernel;
  int cores = 0;
  double memory_gib = 0.0;
};
[[nodiscard]] MachineInfo DescribeMachine();

class Log {
 public:
  Log(std::string experiment, std::vector<Column> columns);

  void SetMeta(const std::string& key, const std::string& value) { meta_[key] = value; }
  // Adds a result; its row must only use declared columns of the declared types (throws std::invalid_argument).
  void Add(const std::string& case_name, const RunResult& result);

  [[nodiscard]] const std::vector<Column>& Columns() const { return columns_; }
  [[nodiscard]] size_t Size() const { return rows_.size(); }
  // The numeric values of `column` in the rows where `group_column` equals `group` and the case ran (status ok).
  [[nodiscard]] std::vector<double> Values(const std::string& column, const std::string& group_column = "",
                                           const std::string& group = "") const;
  [[nodiscard]] std::vector<std::string> Groups(const std::string& group_column) const;

  [[nodiscard]] std::string ToJson() const;
  [[nodiscard]] std::string ToCsv() const;
  // A Markdown table: one line per group, with n, the count of each status, and median / p95 of each metric.
  [[nodiscard]] std::string SummaryMarkdown(const std::string& group_column,
                                            const std::vector<std::string>& metrics) const;
  [[nodiscard]] std::string MetaMarkdown() const;

 private:
  struct Entry {
    std::string case_name;
    RunResult result;
  };
  std::string experiment_;
  std::vector<Column> columns_;
  std::map<std::string, std::string> meta_;
  std::vector<Entry> rows_;
};

// A horizontal bar chart (median with a p95 whisker per label) as SVG.
[[nodiscard]] std::string SvgBarChart(const std::string& title, const std::string& unit,
                                      const std::vector<std::string>& labels, const std::vector<Stats>& stats);

}  // namespace rewam::bench
