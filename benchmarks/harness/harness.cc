#include "harness.h"

#include <poll.h>
#include <signal.h>
#include <sys/utsname.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <fstream>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <thread>

#ifndef REWAM_VERSION_STRING
#define REWAM_VERSION_STRING "unknown"
#endif
#include "git_commit.h"  // REWAM_GIT_COMMIT, written at build time (benchmarks/tools/git_commit.cmake)
#ifndef REWAM_GIT_COMMIT
#define REWAM_GIT_COMMIT "unknown"
#endif

namespace rewam::bench {
namespace {

using nlohmann::json;

json ValueToJson(const Value& v) {
  return std::visit(
      [](const auto& x) -> json {
        using T = std::decay_t<decltype(x)>;
        if constexpr (std::is_same_v<T, std::monostate>) {
          return nullptr;
        } else if constexpr (std::is_same_v<T, double>) {
          return std::isfinite(x) ? json(x) : json(nullptr);
        } else {
          return json(x);
        }
      },
      v);
}

Value ValueFromJson(const json& j) {
  if (j.is_null()) return std::monostate{};
  if (j.is_boolean()) return j.get<bool>();
  if (j.is_number_integer()) return j.get<long long>();
  if (j.is_number()) return j.get<double>();
  return j.get<std::string>();
}

std::string ValueToText(const Value& v) {
  return std::visit(
      [](const auto& x) -> std::string {
        using T = std::decay_t<decltype(x)>;
        if constexpr (std::is_same_v<T, std::monostate>) {
          return "";
        } else if constexpr (std::is_same_v<T, bool>) {
          return x ? "true" : "false";
        } else if constexpr (std::is_same_v<T, long long>) {
          return std::to_string(x);
        } else if constexpr (std::is_same_v<T, double>) {
          char buf[32];
          std::snprintf(buf, sizeof(buf), "%.6g", x);
          return buf;
        } else {
          return x;
        }
      },
      v);
}

std::string CsvField(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string out = "\"";
  for (char c : s) out += c == '"' ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}

std::string Fmt(double v) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.3g", v);
  return buf;
}

bool WriteAll(int fd, const std::string& s) {
  size_t done = 0;
  while (done < s.size()) {
    const ssize_t n = write(fd, s.data() + done, s.size() - done);
    if (n <= 0) return false;
    done += static_cast<size_t>(n);
  }
  return true;
}

}  // namespace

const char* ToString(RunStatus status) {
  switch (status) {
    case RunStatus::kOk: return "ok";
    case RunStatus::kFailed: return "failed";
    case RunStatus::kCrashed: return "crashed";
    case RunStatus::kTimeout: return "timeout";
  }
  return "?";
}

RunResult RunCase(const std::function<Row()>& body, const RunOptions& options) {
  RunResult result;
  const auto start = std::chrono::steady_clock::now();
  auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(); };
  if (!options.isolate) {
    try {
      result.row = body();
    } catch (const std::exception& e) {
      result.status = RunStatus::kFailed;
      result.message = e.what();
    }
    result.wall_seconds = elapsed();
    return result;
  }
  int fds[2];
  if (pipe(fds) != 0) throw std::runtime_error("bench: pipe() failed");
  std::fflush(nullptr);
  const pid_t pid = fork();
  if (pid < 0) throw std::runtime_error("bench: fork() failed");
  if (pid == 0) {  // child: run, send {"ok": row} or {"error": message}, exit without destructors
    close(fds[0]);
    json out;
    try {
      json row = json::object();
      for (const auto& [k, v] : body()) row[k] = ValueToJson(v);
      out["row"] = row;
    } catch (const std::exception& e) {
      out["error"] = e.what();
    } catch (...) {
      out["error"] = "unknown exception";
    }
    const bool ok = WriteAll(fds[1], out.dump());
    close(fds[1]);
    _exit(ok ? 0 : 3);
  }
  close(fds[1]);
  std::string payload;
  char buf[65536];
  bool timed_out = false;
  while (true) {
    const double left = options.timeout_seconds - elapsed();
    if (left <= 0) {
      timed_out = true;
      break;
    }
    pollfd p{fds[0], POLLIN, 0};
    const int r = poll(&p, 1, static_cast<int>(std::min(left, 1.0) * 1000) + 1);
    if (r < 0 && errno != EINTR) break;
    if (r <= 0) continue;
    const ssize_t n = read(fds[0], buf, sizeof(buf));
    if (n <= 0) break;  // EOF: the child finished or died
    payload.append(buf, static_cast<size_t>(n));
  }
  close(fds[0]);
  if (timed_out) kill(pid, SIGKILL);
  int status = 0;
  waitpid(pid, &status, 0);
  result.wall_seconds = elapsed();
  if (timed_out) {
    result.status = RunStatus::kTimeout;
    result.message = "killed after " + Fmt(options.timeout_seconds) + " s";
  } else if (WIFSIGNALED(status)) {
    result.status = RunStatus::kCrashed;
    result.message = std::string("signal ") + strsignal(WTERMSIG(status));
  } else {
    json out = json::parse(payload, nullptr, false);
    if (out.is_discarded() || (!out.contains("row") && !out.contains("error"))) {
      result.status = RunStatus::kCrashed;
      result.message = "no result from the child (exit code " + std::to_string(WEXITSTATUS(status)) + ")";
    } else if (out.contains("error")) {
      result.status = RunStatus::kFailed;
      result.message = out["error"].get<std::string>();
    } else {
      for (const auto& [k, v] : out["row"].items()) result.row[k] = ValueFromJson(v);
    }
  }
  return result;
}

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  const double h = (static_cast<double>(v.size()) - 1.0) * q / 100.0;
  const auto lo = static_cast<size_t>(std::floor(h));
  const size_t hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (h - static_cast<double>(lo)) * (v[hi] - v[lo]);
}

Stats Summarize(const std::vector<double>& values) {
  Stats s;
  s.n = static_cast<long>(values.size());
  if (values.empty()) {
    s.mean = s.min = s.max = s.median = s.p95 = std::nan("");
    return s;
  }
  double sum = 0;
  for (double v : values) sum += v;
  s.mean = sum / static_cast<double>(values.size());
  s.min = *std::min_element(values.begin(), values.end());
  s.max = *std::max_element(values.begin(), values.end());
  s.median = Percentile(values, 50);
  s.p95 = Percentile(values, 95);
  return s;
}

double ThreadCpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

std::string LoadAverage() {
  double l[3] = {0, 0, 0};
  if (getloadavg(l, 3) != 3) return "unknown";
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.2f %.2f %.2f", l[0], l[1], l[2]);
  return buf;
}

MachineInfo DescribeMachine() {
  MachineInfo m;
  char host[256] = {0};
  if (gethostname(host, sizeof(host) - 1) == 0) m.host = host;
  utsname u{};
  if (uname(&u) == 0) m.kernel = std::string(u.sysname) + " " + u.release + " " + u.machine;
  m.cores = static_cast<int>(std::thread::hardware_concurrency());
  std::ifstream cpu("/proc/cpuinfo");
  for (std::string line; std::getline(cpu, line);) {
    if (line.rfind("model name", 0) == 0) {
      m.cpu_model = line.substr(line.find(':') + 2);
      break;
    }
  }
  std::ifstream mem("/proc/meminfo");
  for (std::string line; std::getline(mem, line);) {
    if (line.rfind("MemTotal:", 0) == 0) {
      m.memory_gib = std::stod(line.substr(9)) / (1024.0 * 1024.0);
      break;
    }
  }
  return m;
}

Log::Log(std::string experiment, std::vector<Column> columns)
    : experiment_(std::move(experiment)), columns_(std::move(columns)) {
  const MachineInfo m = DescribeMachine();
  meta_["rewam_version"] = REWAM_VERSION_STRING;
  meta_["git_commit"] = REWAM_GIT_COMMIT;
  meta_["host"] = m.host;
  meta_["cpu"] = m.cpu_model;
  meta_["cores"] = std::to_string(m.cores);
  char mem[32];
  std::snprintf(mem, sizeof(mem), "%.1f GiB", m.memory_gib);
  meta_["memory"] = mem;
  meta_["kernel"] = m.kernel;
  const std::time_t now = std::time(nullptr);
  char date[64];
  std::strftime(date, sizeof(date), "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&now));
  meta_["date"] = date;
}

void Log::Add(const std::string& case_name, const RunResult& result) {
  for (const auto& [k, v] : result.row) {
    const auto c = std::find_if(columns_.begin(), columns_.end(), [&](const Column& col) { return col.name == k; });
    if (c == columns_.end()) throw std::invalid_argument("bench log: undeclared column '" + k + "'");
    const bool ok = std::holds_alternative<std::monostate>(v) ||
                    (c->type == ColumnType::kInteger && std::holds_alternative<long long>(v)) ||
                    (c->type == ColumnType::kReal &&
                     (std::holds_alternative<double>(v) || std::holds_alternative<long long>(v))) ||
                    (c->type == ColumnType::kText && std::holds_alternative<std::string>(v)) ||
                    (c->type == ColumnType::kBool && std::holds_alternative<bool>(v));
    if (!ok) throw std::invalid_argument("bench log: column '" + k + "' has a value of the wrong type");
  }
  rows_.push_back({case_name, result});
}

std::vector<double> Log::Values(const std::string& column, const std::string& group_column,
                                const std::string& group) const {
  std::vector<double> out;
  for (const auto& e : rows_) {
    if (e.result.status != RunStatus::kOk) continue;
    if (!group_column.empty()) {
      const auto g = e.result.row.find(group_column);
      if (g == e.result.row.end() || ValueToText(g->second) != group) continue;
    }
    const auto it = e.result.row.find(column);
    if (it == e.result.row.end()) continue;
    if (const auto* d = std::get_if<double>(&it->second)) {
      if (std::isfinite(*d)) out.push_back(*d);
    } else if (const auto* i = std::get_if<long long>(&it->second)) {
      out.push_back(static_cast<double>(*i));
    } else if (const auto* b = std::get_if<bool>(&it->second)) {
      out.push_back(*b ? 1.0 : 0.0);
    }
  }
  return out;
}

std::vector<std::string> Log::Groups(const std::string& group_column) const {
  std::vector<std::string> out;
  for (const auto& e : rows_) {
    const auto g = e.result.row.find(group_column);
    const std::string name = g == e.result.row.end() ? "" : ValueToText(g->second);
    if (std::find(out.begin(), out.end(), name) == out.end()) out.push_back(name);
  }
  return out;
}

std::string Log::ToJson() const {
  json j;
  j["experiment"] = experiment_;
  j["meta"] = meta_;
  json cols = json::array();
  for (const auto& c : columns_) {
    static const char* kTypes[] = {"integer", "real", "text", "bool"};
    cols.push_back({{"name", c.name}, {"type", kTypes[static_cast<int>(c.type)]}, {"unit", c.unit}});
  }
  j["columns"] = cols;
  json rows = json::array();
  for (const auto& e : rows_) {
    json r = {{"case", e.case_name},
              {"status", ToString(e.result.status)},
              {"message", e.result.message},
              {"wall_seconds", e.result.wall_seconds}};
    json values = json::object();
    for (const auto& [k, v] : e.result.row) values[k] = ValueToJson(v);
    r["values"] = values;
    rows.push_back(r);
  }
  j["rows"] = rows;
  return j.dump(1);
}

std::string Log::ToCsv() const {
  std::string out = "case,status,message,wall_seconds";
  for (const auto& c : columns_) out += "," + CsvField(c.unit.empty() ? c.name : c.name + " [" + c.unit + "]");
  out += "\n";
  for (const auto& e : rows_) {
    out += CsvField(e.case_name) + "," + ToString(e.result.status) + "," + CsvField(e.result.message) + "," +
           Fmt(e.result.wall_seconds);
    for (const auto& c : columns_) {
      const auto it = e.result.row.find(c.name);
      out += "," + (it == e.result.row.end() ? std::string() : CsvField(ValueToText(it->second)));
    }
    out += "\n";
  }
  return out;
}

std::string Log::SummaryMarkdown(const std::string& group_column, const std::vector<std::string>& metrics) const {
  std::string out = "| " + group_column + " | n | ok | failed | crashed | timeout |";
  std::string sep = "|---|---|---|---|---|---|";
  for (const auto& m : metrics) {
    const auto c = std::find_if(columns_.begin(), columns_.end(), [&](const Column& col) { return col.name == m; });
    const std::string unit = c != columns_.end() && !c->unit.empty() ? " [" + c->unit + "]" : "";
    out += " " + m + unit + " median | p95 |";
    sep += "---|---|";
  }
  out += "\n" + sep + "\n";
  for (const auto& g : Groups(group_column)) {
    long counts[4] = {0, 0, 0, 0}, n = 0;
    for (const auto& e : rows_) {
      const auto it = e.result.row.find(group_column);
      if ((it == e.result.row.end() ? std::string() : ValueToText(it->second)) != g) continue;
      ++counts[static_cast<int>(e.result.status)];
      ++n;
    }
    out += "| " + g + " | " + std::to_string(n);
    for (long c : counts) out += " | " + std::to_string(c);
    out += " |";
    for (const auto& m : metrics) {
      const Stats s = Summarize(Values(m, group_column, g));
      out += " " + (s.n ? Fmt(s.median) : "-") + " | " + (s.n ? Fmt(s.p95) : "-") + " |";
    }
    out += "\n";
  }
  return out;
}

std::string Log::MetaMarkdown() const {
  std::string out = "| key | value |\n|---|---|\n| experiment | " + experiment_ + " |\n";
  for (const auto& [k, v] : meta_) out += "| " + k + " | " + v + " |\n";
  return out;
}

std::string SvgBarChart(const std::string& title, const std::string& unit, const std::vector<std::string>& labels,
                        const std::vector<Stats>& stats) {
  const double row = 26, left = 180, width = 720, top = 40;
  const double height = top + row * static_cast<double>(labels.size()) + 40;
  double vmax = 0;
  for (const auto& s : stats)
    if (s.n) vmax = std::max({vmax, s.median, s.p95});
  if (!(vmax > 0)) vmax = 1;
  auto x = [&](double v) { return left + (width - left - 20) * v / vmax; };
  std::string svg = "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" + Fmt(width) + "\" height=\"" +
                    Fmt(height) + "\">\n<rect width=\"100%\" height=\"100%\" fill=\"#fff\"/>\n";
  auto text = [&](double u, double v, const std::string& t, const char* anchor = "start") {
    std::string esc;
    for (char c : t) esc += c == '<' ? "&lt;" : c == '&' ? "&amp;" : std::string(1, c);
    svg += "<text x=\"" + Fmt(u) + "\" y=\"" + Fmt(v) + "\" font-family=\"sans-serif\" font-size=\"12\" text-anchor=\"" +
           anchor + "\">" + esc + "</text>\n";
  };
  text(10, 22, title + " (median bar, p95 whisker" + (unit.empty() ? "" : ", " + unit) + ")");
  for (size_t i = 0; i < labels.size(); ++i) {
    const double y = top + row * static_cast<double>(i);
    text(left - 8, y + 15, labels[i], "end");
    const Stats& s = stats[i];
    if (!s.n) {
      text(left + 4, y + 15, "no successful runs");
      continue;
    }
    svg += "<rect x=\"" + Fmt(left) + "\" y=\"" + Fmt(y + 4) + "\" width=\"" + Fmt(x(s.median) - left) +
           "\" height=\"16\" fill=\"#6baed6\"/>\n";
    svg += "<line x1=\"" + Fmt(x(s.median)) + "\" y1=\"" + Fmt(y + 12) + "\" x2=\"" + Fmt(x(s.p95)) + "\" y2=\"" +
           Fmt(y + 12) + "\" stroke=\"#08306b\" stroke-width=\"2\"/>\n";
    text(x(std::max(s.median, s.p95)) + 6, y + 15, Fmt(s.median) + " / " + Fmt(s.p95));
  }
  return svg + "</svg>\n";
}

}  // namespace rewam::bench
