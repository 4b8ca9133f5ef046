// Per-level validation of the model against logged futures (no libtorch here: it only calls Model::Plan).
//   ADE = mean over the 8 steps of the position error, FDE = the error at 4.0 s, both averaged over modes;
//   minADE = the best mode's ADE. Ego: rear axle; agents: box centre; only participants whose logged future covers
//   all 8 steps count. Collision rate = share of (scene, mode) in which two valid participants' predicted boxes
//   overlap at some step, ignoring pairs whose boxes already overlap at t = 0 (annotation artefacts).
// Groups: "all"; the scene's interaction-intensity group (provenance.tags[group_tag] when present, else
// ScoreInteraction's group from the logged futures, interaction.h); and "family:<name>" when the family is known.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "rewam/core/interaction.h"
#include "rewam/core/model.h"

namespace rewam::model {
namespace {

struct Acc {
  double ego_ade = 0, ego_fde = 0, ego_min = 0, agent_ade = 0, agent_fde = 0, agent_min = 0, coll = 0;
  int ego_n = 0, agent_n = 0, coll_n = 0, scenes = 0;
};

OrientedBox BoxOf(const SceneFeatures& f, int i, const Pose2& pose) {
  const Pose2 c = i == 0 ? pose.Advanced(f.ego_rear_axle_to_center) : pose;
  return {c, f.size(i, 0), f.size(i, 1)};
}

bool Overlap(const OrientedBox& a, const OrientedBox& b) {
  const double ra = 0.5 * std::hypot(a.length, a.width), rb = 0.5 * std::hypot(b.length, b.width);
  if ((a.center.Position() - b.center.Position()).norm() > ra + rb) return false;
  return Polygon::FromBox(a).Intersects(Polygon::FromBox(b));
}

void Accumulate(const SceneFeatures& f, const LevelPrediction& lp, Acc& acc) {
  const int P = static_cast<int>(f.valid.size());
  const int M = static_cast<int>(lp.poses.size());
  ++acc.scenes;
  for (int i = 0; i < P; ++i) {
    if (f.valid(i) < 0.5f || f.future_valid.row(i).sum() < kFutureSteps - 0.5f) continue;
    const Pose2 cur(f.current(i, 0), f.current(i, 1), f.current(i, 2));
    double ade_sum = 0, fde_sum = 0, best = 1e18;
    for (int m = 0; m < M; ++m) {
      double ade = 0, fde = 0;
      for (int t = 0; t < kFutureSteps; ++t) {
        const Pose2 gt = cur.ToGlobal(Pose2(f.future(i, 3 * t), f.future(i, 3 * t + 1), f.future(i, 3 * t + 2)));
        const double e = (gt.Position() - lp.poses[m][i][t].Position()).norm();
        ade += e / kFutureSteps;
        if (t == kFutureSteps - 1) fde = e;
      }
      ade_sum += ade;
      fde_sum += fde;
      best = std::min(best, ade);
    }
    if (i == 0) {
      acc.ego_ade += ade_sum / M, acc.ego_fde += fde_sum / M, acc.ego_min += best, ++acc.ego_n;
    } else {
      acc.agent_ade += ade_sum / M, acc.agent_fde += fde_sum / M, acc.agent_min += best, ++acc.agent_n;
    }
  }
  for (int m = 0; m < M; ++m) {
    bool hit = false;
    for (int i = 0; i < P && !hit; ++i) {
      if (f.valid(i) < 0.5f) continue;
      const Pose2 ci(f.current(i, 0), f.current(i, 1), f.current(i, 2));
      for (int j = i + 1; j < P && !hit; ++j) {
        if (f.valid(j) < 0.5f) continue;
        const Pose2 cj(f.current(j, 0), f.current(j, 1), f.current(j, 2));
        if (Overlap(BoxOf(f, i, ci), BoxOf(f, j, cj))) continue;
        for (int t = 0; t < kFutureSteps && !hit; ++t)
          hit = Overlap(BoxOf(f, i, lp.poses[m][i][t]), BoxOf(f, j, lp.poses[m][j][t]));
      }
    }
    acc.coll += hit ? 1.0 : 0.0;
    ++acc.coll_n;
  }
}

LevelMetrics Finish(const Acc& a, int level) {
  LevelMetrics m;
  m.level = level;
  m.scenes = a.scenes;
  auto div = [](double x, int n) { return n > 0 ? x / n : std::nan(""); };
  m.ego_ade = div(a.ego_ade, a.ego_n), m.ego_fde = div(a.ego_fde, a.ego_n), m.ego_min_ade = div(a.ego_min, a.ego_n);
  m.agent_ade = div(a.agent_ade, a.agent_n), m.agent_fde = div(a.agent_fde, a.agent_n);
  m.agent_min_ade = div(a.agent_min, a.agent_n);
  m.collision_rate = div(a.coll, a.coll_n);
  m.agent_count = a.agent_n;
  return m;
}

}  // namespace

EvalReport Evaluate(const Model& model, const std::vector<Scene>& scenes, const PlanOptions& options,
                    const std::string& group_tag) {
  std::map<std::string, std::vector<Acc>> acc;
  EvalReport report;
  for (const Scene& scene : scenes) {
    const SceneFeatures f = ExtractFeatures(scene, model.Config());
    const PlanResult r = model.Plan(f, options);
    std::vector<std::string> groups{"all"};
    auto it = scene.provenance.tags.find(group_tag);
    groups.push_back(it != scene.provenance.tags.end() ? it->second : ToString(ScoreInteraction(scene).group));
    if (!scene.provenance.family.empty()) groups.push_back("family:" + scene.provenance.family);
    for (const std::string& g : groups) {
      auto& v = acc[g];
      v.resize(r.levels.size());
      for (size_t k = 0; k < r.levels.size(); ++k) Accumulate(f, r.levels[k], v[k]);
      ++report.group_scenes[g];
    }
  }
  for (const auto& [g, v] : acc)
    for (size_t k = 0; k < v.size(); ++k) report.groups[g].push_back(Finish(v[k], static_cast<int>(k)));
  return report;
}

std::string FormatReport(const EvalReport& report) {
  std::ostringstream os;
  const int total = report.group_scenes.count("all") ? report.group_scenes.at("all") : 0;
  char line[256];
  for (const auto& [g, levels] : report.groups) {
    const int n = report.group_scenes.at(g);
    std::snprintf(line, sizeof line, "group %s: %d scenes (%.1f%%)\n", g.c_str(), n, total ? 100.0 * n / total : 0.0);
    os << line;
    os << "  level  ego_ADE  ego_FDE  ego_minADE  agent_ADE  agent_FDE  agent_minADE  collision\n";
    for (const LevelMetrics& m : levels) {
      std::snprintf(line, sizeof line, "  %5d  %7.3f  %7.3f  %10.3f  %9.3f  %9.3f  %12.3f  %9.3f\n", m.level,
                    m.ego_ade, m.ego_fde, m.ego_min_ade, m.agent_ade, m.agent_fde, m.agent_min_ade,
                    m.collision_rate);
      os << line;
    }
  }
  return os.str();
}

}  // namespace rewam::model
