// rewam generate: synthetic interactive scenes (data.md section 3), streamed to a JSON Lines file.
#include <unistd.h>

#include <array>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>
#include <sstream>
#include <string>

#include "commands.h"
#include "rewam/core/error.h"
#include "rewam/core/interaction.h"
#include "rewam/core/scene_io.h"
#include "rewam/core/synthetic.h"

namespace rewam::cli {
namespace {

struct GenerateArgs {
  std::string family = "all";
  long long count = 100;
  unsigned long long seed = 0;
  long long first = 0;
  std::string output;
  bool quiet = false;
  bool verbose = false;
  bool keep_dropped = false;
  std::string scores_csv;
  std::string groups;  // comma-separated interaction groups to keep; empty: every scene
};

// "Strong,Critical" -> the groups to keep (rewam::Error naming an unknown one).
std::array<bool, kNumInteractionGroups> ParseGroups(const std::string& text) {
  std::array<bool, kNumInteractionGroups> keep{};
  std::stringstream in(text);
  std::string name;
  std::string known;
  for (int g = 0; g < kNumInteractionGroups; ++g)
    known += (g ? ", " : "") + std::string(ToString(static_cast<InteractionGroup>(g)));
  bool any = false;
  while (std::getline(in, name, ',')) {
    bool found = false;
    for (int g = 0; g < kNumInteractionGroups; ++g) {
      if (name == ToString(static_cast<InteractionGroup>(g))) {
        keep[static_cast<size_t>(g)] = found = any = true;
      }
    }
    if (!found) throw Error("--groups: unknown interaction group '" + name + "' (known: " + known + ")");
  }
  if (!any) throw Error("--groups: no interaction group given");
  return keep;
}

std::string Seconds(double s) {
  char buf[32];
  if (s >= 3600)
    std::snprintf(buf, sizeof buf, "%dh%02dm", static_cast<int>(s / 3600), static_cast<int>(s / 60) % 60);
  else if (s >= 60)
    std::snprintf(buf, sizeof buf, "%dm%02ds", static_cast<int>(s / 60), static_cast<int>(s) % 60);
  else
    std::snprintf(buf, sizeof buf, "%.1fs", s);
  return buf;
}

int RunGenerate(const GenerateArgs& args) {
  if (args.count < 1) throw Error("--count: must be >= 1");
  if (args.first < 0) throw Error("--first: must be >= 0");
  GeneratorOptions options;
  options.seed = args.seed;
  options.keep_dropped = args.keep_dropped;
  if (args.family != "all") options.family = ParseSyntheticFamily(args.family, "--family");
  std::array<bool, kNumInteractionGroups> keep;
  keep.fill(true);
  if (!args.groups.empty()) keep = ParseGroups(args.groups);
  SceneGenerator generator(options);
  long long written = 0;

  const std::string tmp = args.output + ".tmp";
  std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
  if (!out) throw Error("-o: cannot write '" + tmp + "'");
  const bool tty = isatty(fileno(stderr)) != 0;
  const auto start = std::chrono::steady_clock::now();
  auto last_report = start;
  IntensityTally tally;
  std::ofstream csv;
  if (!args.scores_csv.empty()) {
    csv.open(args.scores_csv, std::ios::trunc);
    if (!csv) throw Error("--scores-csv: cannot write '" + args.scores_csv + "'");
    csv << "id,family,score,group,agent,pet,pet_aligned,ttc,min_distance,first_at_conflicts\n";
  }
  for (long long k = 0; k < args.count; ++k) {
    const Scene scene = generator.Generate(args.first + k);
    const InteractionScore score = ScoreInteraction(scene);
    tally.Add(score.group);
    if (keep[static_cast<size_t>(score.group)]) {  // else: generated (the next indices stay), not written
      ++written;
      if (csv.is_open()) {
        const auto& a = score.strongest;
        const auto tags = scene.provenance.tags.find("first_at_conflicts");
        csv << scene.id << ',' << scene.provenance.family << ',' << score.score << ',' << ToString(score.group)
            << ',' << a.agent_id << ',' << a.pet << ',' << a.pet_aligned << ',' << a.ttc << ','
            << a.min_distance << ',' << (tags == scene.provenance.tags.end() ? "" : tags->second) << '\n';
      }
      out << SceneToJson(scene) << '\n';
      if (!out) throw Error("-o: write to '" + tmp + "' failed");
    }
    const auto now = std::chrono::steady_clock::now();
    const double elapsed = std::chrono::duration<double>(now - start).count();
    const bool last = k + 1 == args.count;
    const double since = std::chrono::duration<double>(now - last_report).count();
    if (!args.quiet && (last || (tty ? since > 0.2 : since > 10.0))) {
      last_report = now;
      const double rate = static_cast<double>(k + 1) / std::max(elapsed, 1e-9);
      const double eta = static_cast<double>(args.count - k - 1) / rate;
      std::ostringstream line;
      line << "generate: " << (k + 1) << "/" << args.count << " scenes, "
           << static_cast<long long>(rate * 10) / 10.0 << " scenes/s, dropped "
           << generator.Stats().TotalDropped() << ", ETA " << Seconds(eta);
      if (tty)
        std::cerr << "\r" << line.str() << "\033[K" << (last ? "\n" : "") << std::flush;
      else
        std::cerr << line.str() << "\n";
    }
  }
  out.close();
  if (!out) throw Error("-o: closing '" + tmp + "' failed");
  if (std::rename(tmp.c_str(), args.output.c_str()) != 0)
    throw Error("-o: cannot rename '" + tmp + "' to '" + args.output + "'");
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();

  const GeneratorStats& st = generator.Stats();
  std::cout << "wrote " << written << " scenes to " << args.output << " in " << Seconds(elapsed) << " ("
            << static_cast<double>(st.generated) / std::max(elapsed, 1e-9) << " scenes/s, seed " << args.seed
            << ")\n";
  if (!args.groups.empty())
    std::cout << "kept " << written << " of " << st.generated << " scenes (--groups " << args.groups << ")\n";
  std::cout << "attempts " << st.attempts << ", dropped " << st.TotalDropped();
  for (int r = 0; r < kNumDropReasons; ++r)
    std::cout << (r ? ", " : " (") << ToString(static_cast<DropReason>(r)) << " "
              << st.dropped[static_cast<size_t>(r)];
  std::cout << ")\n";
  for (SyntheticFamily f : AllSyntheticFamilies()) {
    const size_t i = static_cast<size_t>(f);
    if (st.per_family[i] == 0 && st.dropped_per_family[i] == std::array<std::int64_t, kNumDropReasons>{})
      continue;
    std::cout << "  " << ToString(f) << ": " << st.per_family[i] << " scenes, dropped";
    for (int r = 0; r < kNumDropReasons; ++r)
      std::cout << " " << ToString(static_cast<DropReason>(r)) << " "
                << st.dropped_per_family[i][static_cast<size_t>(r)];
    std::cout << "\n";
  }
  if (args.verbose)
    for (const auto& e : st.drop_examples) std::cout << "  dropped: " << e << "\n";
  std::cout << "interaction intensity: " << tally.Format() << "\n";
  return 0;
}

}  // namespace

void AddGenerateCommands(CLI::App& app, Action& run) {
  auto args = std::make_shared<GenerateArgs>();
  CLI::App* cmd = app.add_subcommand("generate", "Generate synthetic interactive scenes (JSON Lines)");
  cmd->add_option("--family", args->family,
                  "car_following, narrow_road, unprotected_left, four_way, merge, pedestrian_crossing or all "
                  "(the default mix)")
      ->capture_default_str();
  cmd->add_option("--count,-n", args->count, "number of scenes")->capture_default_str();
  cmd->add_option("--seed", args->seed, "random seed (same seed, same bytes)")->capture_default_str();
  cmd->add_option("--first", args->first, "index of the first scene (to split a run into parts)")
      ->capture_default_str();
  cmd->add_option("-o,--output", args->output, "output file (.jsonl)")->required();
  cmd->add_flag("--quiet,-q", args->quiet, "no progress line");
  cmd->add_option("--scores-csv", args->scores_csv,
                  "also write each scene's interaction score and its parts (CSV)");
  cmd->add_option("--groups", args->groups,
                  "write only scenes of these interaction groups, comma-separated (None, Weak, Medium, Strong, "
                  "Critical): a stress split; the indices, and so the scenes, stay those of the full run");
  cmd->add_flag("--keep-dropped", args->keep_dropped,
                "debugging: write the first attempt of every scene, sane or not");
  cmd->add_flag("--verbose,-v", args->verbose, "print the first dropped scenes and why");
  cmd->callback([args, &run] { run = [args] { return RunGenerate(*args); }; });
}

}  // namespace rewam::cli
