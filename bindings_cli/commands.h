// The rewam command line: each subcommand lives in its own cmd_*.cc and registers itself here.
#pragma once

#include <CLI/CLI.hpp>
#include <cstddef>
#include <functional>
#include <set>
#include <string>

namespace rewam::cli {

// The keys of `plans` (a map by scene id) missing from `seen`, quoted and comma-separated, at most five and then
// ", ...": for the messages of eval and refine about plans whose scene was not used.
template <typename PlansById>
std::string UnseenSceneIds(const PlansById& plans, const std::set<std::string>& seen) {
  std::string ids;
  std::size_t listed = 0;
  for (const auto& entry : plans) {
    if (seen.count(entry.first) != 0) continue;
    if (listed == 5) return ids + ", ...";
    ids += (listed++ == 0 ? "'" : ", '") + entry.first + "'";
  }
  return ids;
}

// A deterministic slice of a scene dataset for batch jobs run as many processes (a Slurm array, a Kubernetes indexed
// job): shard I of N takes the scenes whose 0-based position in the file is I mod N. `rewam merge plans` interleaves
// the N shards' plans files back into the unsharded order.
struct Shard {
  std::size_t index = 0, count = 1;
  [[nodiscard]] bool Takes(std::size_t position) const { return position % count == index; }
};
// "I/N" with 0 <= I < N; throws rewam::Error naming `option` otherwise.
[[nodiscard]] Shard ParseShard(const std::string& text, const std::string& option = "--shard");
// Adds --shard to a subcommand.
void AddShardOption(CLI::App* cmd, std::string* text);

// A subcommand's body. It returns the process exit code; rewam::Error thrown from it is reported by main as
// "rewam: error: <message>" with exit code 1.
using Action = std::function<int()>;

// Adds subcommands to `app`; `run` receives the action of the one the user chose.
void AddDataCommands(CLI::App& app, Action& run);  // import, info, render
void AddEvalCommands(CLI::App& app, Action& run);  // eval
void AddSolverCommands(CLI::App& app, Action& run);  // solvers
void AddTrainCommands(CLI::App& app, Action& run);  // train, model-eval
void AddMergeCommands(CLI::App& app, Action& run);  // merge (cmd_merge.cc)

}  // namespace rewam::cli

namespace rewam::cli {
void AddGenerateCommands(CLI::App& app, Action& run);  // generate (cmd_generate.cc)
}  // namespace rewam::cli

namespace rewam::cli {
void AddRefineCommands(CLI::App& app, Action& run);  // refine (cmd_refine.cc, issue 6)
}  // namespace rewam::cli

namespace rewam::cli {
void AddPlanCommands(CLI::App& app, Action& run);  // plan (cmd_plan.cc, issue 8)
}  // namespace rewam::cli
