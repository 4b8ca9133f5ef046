// rewam merge plans SHARD_0.jsonl ... SHARD_{N-1}.jsonl -o plans.jsonl: the plans files of `--shard I/N` runs (of
// rewam plan, rewam refine or rewam eval --write-plans) back in the unsharded order, byte for byte what one
// unsharded run writes. Shard I holds the scenes at positions I, I + N, I + 2N, ... of the scene file, so record j
// of shard I is the plan of position j N + I.
#include <cerrno>
#include <cstdlib>
#include <iostream>
#include <memory>

#include "commands.h"
#include "rewam/core/error.h"
#include "rewam/core/eval/plans_io.h"

namespace rewam::cli {

Shard ParseShard(const std::string& text, const std::string& option) {
  const auto slash = text.find('/');
  auto number = [&](const std::string& part) {
    char* end = nullptr;
    errno = 0;
    const long long v = std::strtoll(part.c_str(), &end, 10);
    if (part.empty() || end == part.c_str() || *end != '\0' || errno == ERANGE || v < 0)
      throw Error(option + ": '" + text + "' is not I/N with integers 0 <= I < N");
    return static_cast<std::size_t>(v);
  };
  if (slash == std::string::npos) throw Error(option + ": '" + text + "' is not I/N with integers 0 <= I < N");
  Shard s;
  s.index = number(text.substr(0, slash));
  s.count = number(text.substr(slash + 1));
  if (s.count == 0 || s.index >= s.count)
    throw Error(option + ": '" + text + "' is not I/N with integers 0 <= I < N");
  return s;
}

void AddShardOption(CLI::App* cmd, std::string* text) {
  cmd->add_option("--shard", *text,
                  "Process only shard I of N: the scenes at positions I, I+N, ... of the file (merge the plans "
                  "files with `rewam merge plans`)");
}

namespace {

struct MergeArgs {
  std::vector<std::string> shards;
  std::string output;
};

int RunMergePlans(const MergeArgs& a) {
  std::vector<std::vector<eval::PlanRecord>> shards;
  for (const auto& f : a.shards) shards.push_back(eval::ReadPlans(f));
  // Round-robin shards of one file: sizes non-increasing in the shard index, by at most one from first to last.
  for (std::size_t i = 1; i < shards.size(); ++i) {
    if (shards[i].size() > shards[i - 1].size() || shards[i].size() + 1 < shards.front().size())
      throw Error("merge plans: " + a.shards[i] + " holds " + std::to_string(shards[i].size()) + " plans and " +
                  a.shards[0] + " " + std::to_string(shards.front().size()) +
                  ": not the shards 0..N-1 of one --shard run, in order");
  }
  std::vector<eval::PlanRecord> out;
  for (std::size_t j = 0; j < shards.front().size(); ++j)
    for (auto& s : shards)
      if (j < s.size()) out.push_back(std::move(s[j]));
  eval::WritePlans(a.output, out);
  std::cerr << "merged " << out.size() << " plans from " << shards.size() << " shards into " << a.output << "\n";
  return 0;
}

}  // namespace

void AddMergeCommands(CLI::App& app, Action& run) {
  auto* merge = app.add_subcommand("merge", "Merge the outputs of --shard I/N runs");
  merge->require_subcommand(1);
  auto args = std::make_shared<MergeArgs>();
  auto* plans = merge->add_subcommand("plans", "Interleave the plans files of shards 0..N-1 into the unsharded order");
  plans->add_option("shards", args->shards, "The shards' plans files, shard 0 first")
      ->required()
      ->check(CLI::ExistingFile);
  plans->add_option("-o,--output", args->output, "Merged plans file")->required();
  plans->callback([args, &run] { run = [args] { return RunMergePlans(*args); }; });
}

}  // namespace rewam::cli
