// rewam/core/dataset_info.h: summary statistics of a scene dataset (`rewam info`).
//
// Counts scenes, agents per scene (mean, min, max, and how many the model sees: at most kMaxModelAgents), ego and
// agent speeds at t = 0 (mean, max), commands, datasets and families, and the share of recorded box centres (ego
// and agents, at every recorded frame, within kInfoMapRadius of the ego at t = 0, since maps are cropped to that
// radius) that lie strictly inside a drivable-area polygon, which checks the map import; and the shares of the
// interaction-intensity groups (interaction.h) over the scenes that have a logged ego future; and the map repairs
// of the import (lanelets whose outline was not a valid polygon: provenance tag "repaired_lanelets").
#pragma once

#include <map>
#include <set>
#include <string>
#include <vector>

#include "rewam/core/interaction.h"
#include "rewam/core/scene.h"

namespace rewam {

inline constexpr double kInfoMapRadius = 100.0;

struct RunningStats {
  long count = 0;
  double sum = 0.0, min = 0.0, max = 0.0;
  void Add(double v);
  [[nodiscard]] double Mean() const { return count ? sum / static_cast<double>(count) : 0.0; }
};

struct DatasetInfo {
  long scenes = 0;
  RunningStats agents_per_scene;
  RunningStats model_agents_per_scene;
  RunningStats ego_speed, agent_speed, ego_future_seconds;
  std::map<std::string, long> commands, datasets, families, sources, agent_types;
  long centres_total = 0, centres_inside = 0;  // box centres in the drivable area
  long ego_centres_total = 0, ego_centres_inside = 0;
  IntensityTally groups;                                    // scenes with a logged ego future
  std::map<std::string, IntensityTally> groups_by_family;  // synthetic scenes
  std::map<std::string, std::set<std::string>> repaired_lanelets;  // source -> repaired lanelet ids, over all scenes
  long scenes_with_repairs = 0;

  void Add(const Scene& scene);
  [[nodiscard]] std::string Report() const;
};

}  // namespace rewam
