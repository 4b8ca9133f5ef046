// Runs the `rewam` program built by this tree (REWAM_CLI) for the end-to-end CLI tests.
#pragma once

#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <fstream>
#include <string>

namespace rewam::testing {

struct RunResult {
  int code = -1;       // exit code; 128 + signal when killed by a signal
  std::string output;  // stdout and stderr together
};

inline RunResult Rewam(const std::string& args) {
  RunResult r;
  const std::string cmd = std::string(REWAM_CLI) + " " + args + " 2>&1";
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return r;
  std::array<char, 4096> buf{};
  size_t n;
  while ((n = fread(buf.data(), 1, buf.size(), p)) > 0) r.output.append(buf.data(), n);
  const int status = pclose(p);
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + (WIFSIGNALED(status) ? WTERMSIG(status) : 0);
  return r;
}

// Non-empty lines of a text file (0 when it cannot be read).
inline int Lines(const std::string& path) {
  std::ifstream f(path);
  int n = 0;
  std::string line;
  while (std::getline(f, line)) n += line.empty() ? 0 : 1;
  return n;
}

// Appends to a plans file a copy of its first line with the scene id replaced by `scene_id` (a plan for a scene
// the dataset does not have); false when the first line has no "scene_id".
inline bool AppendPlanForScene(const std::string& plans, const std::string& scene_id) {
  std::string first;
  {
    std::ifstream in(plans);
    if (!std::getline(in, first)) return false;
  }
  const size_t key = first.find("\"scene_id\"");
  if (key == std::string::npos) return false;
  const size_t open = first.find('"', first.find(':', key)) + 1;
  const size_t close = first.find('"', open);
  if (open == 0 || close == std::string::npos) return false;
  std::ofstream out(plans, std::ios::app);
  out << first.substr(0, open) << scene_id << first.substr(close) << "\n";
  return static_cast<bool>(out);
}

}  // namespace rewam::testing
