// rewam import commonroad | info | render
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>

#include "commands.h"
#include "rewam/core/commonroad.h"
#include "rewam/core/dataset_info.h"
#include "rewam/core/error.h"
#include "rewam/core/plan_render.h"
#include "rewam/core/render.h"
#include "rewam/core/scene_io.h"

namespace rewam::cli {
namespace {

struct ImportArgs {
  std::vector<std::string> files;
  std::string output;
  CutOptions cut;
  bool skip_invalid = false;
};

int RunImport(const ImportArgs& args) {
  args.cut.Validate();
  std::vector<Scene> all;
  std::vector<std::string> skipped;
  int repairs = 0;
  for (const auto& f : args.files) {
    CommonRoadRecording rec;
    try {
      rec = ReadCommonRoad(f);
    } catch (const Error& e) {
      if (!args.skip_invalid) throw;
      std::cerr << "rewam: skipped: " << e.what() << "\n";
      skipped.push_back(f);
      continue;
    }
    for (const auto& w : rec.warnings) std::cerr << "rewam: warning: " << w << "\n";
    repairs += static_cast<int>(rec.warnings.size());
    CutReport report;
    CutOptions opts = args.cut;
    if (opts.max_scenes > 0) opts.max_scenes -= static_cast<int>(all.size());
    if (args.cut.max_scenes > 0 && opts.max_scenes <= 0) break;
    auto scenes = CutScenes(rec, opts, &report);
    std::cerr << f << ": CommonRoad " << rec.version << ", " << rec.lanelets.size() << " lanelets, "
              << rec.obstacles.size() << " dynamic obstacles, " << rec.planning_problems << " planning problems -> "
              << report.candidates << " candidate instants, " << report.scenes << " scenes";
    if (report.dropped_invalid) std::cerr << ", " << report.dropped_invalid << " dropped as invalid";
    if (!rec.warnings.empty()) std::cerr << ", " << rec.warnings.size() << " lanelets repaired";
    if (!report.no_scene_reason.empty()) std::cerr << " (no scene: " << report.no_scene_reason << ")";
    std::cerr << "\n";
    for (size_t i = 0; i < report.problems.size() && i < 3; ++i) std::cerr << "  dropped: " << report.problems[i] << "\n";
    for (auto& s : scenes) all.push_back(std::move(s));
  }
  WriteScenes(args.output, all);
  std::cerr << "wrote " << all.size() << " scenes to " << args.output;
  if (repairs) std::cerr << " (" << repairs << " lanelets repaired)";
  std::cerr << "\n";
  if (!skipped.empty()) {
    std::cerr << "rewam: skipped " << skipped.size() << " invalid file" << (skipped.size() == 1 ? "" : "s") << ":";
    for (const auto& f : skipped) std::cerr << " " << f;
    std::cerr << "\n";
  }
  return 0;
}

int RunInfo(const std::vector<std::string>& files) {
  for (const auto& f : files) {
    DatasetInfo info;
    ForEachScene(f, [&](Scene&& s) {
      info.Add(s);
      return true;
    });
    std::cout << f << "\n" << info.Report();
  }
  return 0;
}

struct RenderArgs {
  std::string file, scene_id, output;
  int first = 0;
  double width = 1000;
};

int RunRender(const RenderArgs& args) {
  RenderOptions opts;
  opts.width_px = args.width;
  if (args.first > 0) {  // render the first N scenes into a folder
    std::filesystem::create_directories(args.output);
    int n = 0;
    std::vector<IndexEntry> entries;
    ForEachScene(args.file, [&](Scene&& s) {
      std::string name = s.id;
      for (char& c : name)
        if (c == '/' || c == '\\' || c == ' ') c = '_';
      WriteFileAtomically((std::filesystem::path(args.output) / (name + ".svg")).string(), RenderSceneSvg(s, opts));
      char speed[32];
      std::snprintf(speed, sizeof(speed), "%.1f m/s", s.ego.speed);
      entries.push_back({s.id, name + ".svg",
                         {{"source", s.provenance.source},
                          {"ego speed", speed},
                          {"agents", std::to_string(s.agents.size())},
                          {"command", ToString(s.route.command)}}});
      return ++n < args.first;
    });
    WriteFileAtomically((std::filesystem::path(args.output) / "index.html").string(),
                        HtmlIndex("rewam: " + args.file, entries));
    std::cerr << "rendered " << n << " scenes into " << args.output << " (index.html)\n";
    return 0;
  }
  if (args.scene_id.empty()) throw Error("render: give --scene ID (or --first N with -o FOLDER)");
  WriteFileAtomically(args.output, RenderSceneSvg(ReadScene(args.file, args.scene_id), opts));
  std::cerr << "wrote " << args.output << "\n";
  return 0;
}

}  // namespace

void AddDataCommands(CLI::App& app, Action& run) {
  auto* imp = app.add_subcommand("import", "Import recorded traffic into scenes");
  imp->require_subcommand(1);
  auto* cr = imp->add_subcommand("commonroad", "Cut scenes from CommonRoad XML recordings (2020a, 2018b)");
  auto ia = std::make_shared<ImportArgs>();
  cr->add_option("files", ia->files, "CommonRoad XML files")->required()->check(CLI::ExistingFile);
  cr->add_option("-o,--output", ia->output, "Output dataset (JSON Lines)")->required();
  cr->add_option("--stride", ia->cut.stride, "Seconds between two scenes of the same ego")->capture_default_str();
  cr->add_option("--min-future", ia->cut.min_future, "Seconds of recorded ego future required")->capture_default_str();
  cr->add_option("--agent-radius", ia->cut.agent_radius, "Agents within this many metres")->capture_default_str();
  cr->add_option("--map-radius", ia->cut.map_radius, "Map within this many metres")->capture_default_str();
  cr->add_option("--max-scenes", ia->cut.max_scenes, "Stop after this many scenes (0 = all)")->capture_default_str();
  cr->add_flag("--skip-invalid", ia->skip_invalid, "Import the valid files and list the invalid ones instead of failing");
  cr->callback([&run, ia] { run = [ia] { return RunImport(*ia); }; });

  auto* info = app.add_subcommand("info", "Summarise scene datasets");
  auto files = std::make_shared<std::vector<std::string>>();
  info->add_option("files", *files, "Scene datasets (JSON Lines)")->required()->check(CLI::ExistingFile);
  info->callback([&run, files] { run = [files] { return RunInfo(*files); }; });

  auto* render = app.add_subcommand("render", "Draw a scene as SVG (bird's-eye view)");
  auto ra = std::make_shared<RenderArgs>();
  render->add_option("file", ra->file, "Scene dataset (JSON Lines)")->required()->check(CLI::ExistingFile);
  render->add_option("--scene", ra->scene_id, "Scene id");
  render->add_option("--first", ra->first, "Render the first N scenes into the folder given by -o");
  render->add_option("-o,--output", ra->output, "Output SVG file (or folder with --first)")->required();
  render->add_option("--width", ra->width, "Picture width in pixels")->capture_default_str();
  render->callback([&run, ra] { run = [ra] { return RunRender(*ra); }; });
}

}  // namespace rewam::cli
