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

}  // namespace rewam::testing
