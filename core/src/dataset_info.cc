#include "rewam/core/dataset_info.h"

#include <algorithm>
#include <cstdio>

namespace rewam {

void RunningStats::Add(double v) {
  min = count ? std::min(min, v) : v;
  max = count ? std::max(max, v) : v;
  sum += v;
  ++count;
}

void DatasetInfo::Add(const Scene& scene) {
  ++scenes;
  agents_per_scene.Add(static_cast<double>(scene.agents.size()));
  long model = 0;
  for (size_t i = 0; i < scene.agents.size() && i < static_cast<size_t>(kMaxModelAgents); ++i)
    model += scene.agents[i].PresentAtZero();
  model_agents_per_scene.Add(static_cast<double>(model));
  ego_speed.Add(scene.ego.speed);
  ego_future_seconds.Add(scene.ego.future.empty() ? 0.0 : scene.ego.future.back().t);
  ++commands[ToString(scene.route.command)];
  ++datasets[scene.provenance.dataset.empty() ? "(none)" : scene.provenance.dataset];
  if (!scene.provenance.family.empty()) ++families[scene.provenance.family];
  ++sources[scene.provenance.source];
  if (const auto it = scene.provenance.tags.find("repaired_lanelets"); it != scene.provenance.tags.end()) {
    ++scenes_with_repairs;
    const std::string& ids = it->second;
    for (size_t start = 0; start <= ids.size();) {
      const size_t end = std::min(ids.find(',', start), ids.size());
      if (end > start) repaired_lanelets[scene.provenance.source].insert(ids.substr(start, end - start));
      start = end + 1;
    }
  }
  if (scene.ego.HasFuture()) {
    const InteractionGroup g = ScoreInteraction(scene).group;
    groups.Add(g);
    if (!scene.provenance.family.empty()) groups_by_family[scene.provenance.family].Add(g);
  }
  auto count_centre = [&](const Vec2& p, bool ego) {
    if (p.norm() > kInfoMapRadius) return;  // beyond the cropped map
    const bool in = scene.map.InDrivableArea(p);
    ++centres_total;
    centres_inside += in;
    if (ego) {
      ++ego_centres_total;
      ego_centres_inside += in;
    }
  };
  const auto& veh = scene.ego.vehicle;
  for (const auto& s : scene.ego.history) count_centre(veh.CenterFromRearAxle(s.pose).Position(), true);
  for (const auto& s : scene.ego.future) count_centre(veh.CenterFromRearAxle(s.pose).Position(), true);
  for (const auto& a : scene.agents) {
    ++agent_types[ToString(a.type)];
    if (a.PresentAtZero()) agent_speed.Add(a.history.back().Speed());
    if (a.type == AgentType::kPedestrian) continue;  // pedestrians walk off the road
    for (const auto& s : a.history) count_centre(s.pose.Position(), false);
    for (const auto& s : a.future) count_centre(s.pose.Position(), false);
  }
}

std::string DatasetInfo::Report() const {
  std::string out;
  char line[512];
  auto add = [&](const char* fmt, auto... args) {
    std::snprintf(line, sizeof(line), fmt, args...);
    out += line;
  };
  add("scenes: %ld\n", scenes);
  if (!scenes) return out;
  add("agents per scene: mean %.2f, min %.0f, max %.0f (model inputs, present at t=0, first %d: mean %.2f)\n",
      agents_per_scene.Mean(), agents_per_scene.min, agents_per_scene.max, kMaxModelAgents,
      model_agents_per_scene.Mean());
  add("ego speed at t=0: mean %.2f m/s, max %.2f m/s\n", ego_speed.Mean(), ego_speed.max);
  if (agent_speed.count) add("agent speed at t=0: mean %.2f m/s, max %.2f m/s\n", agent_speed.Mean(), agent_speed.max);
  add("ego future: mean %.2f s, min %.2f s\n", ego_future_seconds.Mean(), ego_future_seconds.min);
  auto table = [&](const char* title, const std::map<std::string, long>& m, long total) {
    if (m.empty()) return;
    out += title;
    out += ":";
    for (const auto& [k, v] : m) add(" %s %ld (%.1f%%)", k.c_str(), v, 100.0 * static_cast<double>(v) / static_cast<double>(total));
    out += "\n";
  };
  table("commands", commands, scenes);
  table("datasets", datasets, scenes);
  table("families", families, scenes);
  table("sources", sources, scenes);
  long agents_total = 0;
  for (const auto& [k, v] : agent_types) agents_total += v;
  table("agent types", agent_types, std::max(1L, agents_total));
  if (groups.Total()) {
    out += "interaction groups: " + groups.Format() + "\n";
    for (const auto& [family, tally] : groups_by_family) out += "  " + family + ": " + tally.Format() + "\n";
  }
  if (centres_total)
    add("box centres inside the drivable area: %.2f%% of %ld (ego %.2f%% of %ld)\n",
        100.0 * static_cast<double>(centres_inside) / static_cast<double>(centres_total), centres_total,
        100.0 * static_cast<double>(ego_centres_inside) / static_cast<double>(std::max(1L, ego_centres_total)),
        ego_centres_total);
  if (scenes_with_repairs) {
    std::size_t lanelets = 0;
    for (const auto& [source, ids] : repaired_lanelets) lanelets += ids.size();
    add("map repairs: %zu lanelets of %zu recordings repaired at import (invalid outline), in the maps of %ld scenes\n",
        lanelets, repaired_lanelets.size(), scenes_with_repairs);
  }
  return out;
}

}  // namespace rewam
