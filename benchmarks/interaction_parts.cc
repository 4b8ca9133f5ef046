// interaction_parts: the interaction-intensity score of every scene of one or more scene datasets with its parts
// (rewam/core/interaction.h), as CSV on stdout, so that the score's behaviour on two datasets can be compared (a
// reporting program; scripts/interaction_report.py summarises its output).
//
//   interaction_parts SCENES.jsonl... > parts.csv
//   interaction_parts --agents SCENES.jsonl... > agents.csv
//
// One row per scene: the file, the scene id, its family (synthetic) or source file (imported), the number of
// agents, the ego's speed at t = 0, the score and group, and for the strongest agent (the one that sets the score)
// its type, its position in the scene frame at t = 0 (absent: empty), its speed at t = 0, PET (and whether
// aligned), TTC, DMIN and the three parts. The last three columns are the scene score recomputed with one part set
// to 0 for every agent (score = max over agents of 1 - product of the two other (1 - part)), which tells which part
// puts a scene into its group.
// --agents: one row per (scene, agent) instead: file, scene id, agent id, PET, aligned, TTC, DMIN (the raw
// measures, from which the score can be recomputed under other ramps and cut points).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "rewam/core/error.h"
#include "rewam/core/interaction.h"
#include "rewam/core/scene_io.h"

using namespace rewam;

namespace {

std::string Num(double v) {
  if (!std::isfinite(v)) return v > 0 ? "inf" : "";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}

// The scene score with part `drop` (0 PET, 1 TTC, 2 DIST) removed from every agent.
double Without(const InteractionScore& s, int drop) {
  double best = 0.0;
  for (const AgentInteraction& a : s.agents) {
    const double parts[3] = {a.pet_part, a.ttc_part, a.dist_part};
    double keep = 1.0;
    for (int p = 0; p < 3; ++p)
      if (p != drop) keep *= 1.0 - parts[p];
    best = std::max(best, 1.0 - keep);
  }
  return best;
}

}  // namespace

int main(int argc, char** argv) {
  const bool per_agent = argc > 1 && std::string(argv[1]) == "--agents";
  if (argc < (per_agent ? 3 : 2)) {
    std::fprintf(stderr, "usage: interaction_parts [--agents] SCENES.jsonl... > parts.csv\n");
    return 2;
  }
  try {
    if (per_agent) {
      std::printf("file,id,agent,pet,pet_aligned,ttc,dmin\n");
      for (int f = 2; f < argc; ++f) {
        for (const Scene& scene : ReadScenes(argv[f])) {
          for (const AgentInteraction& a : ScoreInteraction(scene).agents) {
            std::printf("%s,%s,%s,%s,%d,%s,%s\n", argv[f], scene.id.c_str(), a.agent_id.c_str(), Num(a.pet).c_str(),
                        a.pet_aligned ? 1 : 0, Num(a.ttc).c_str(), Num(a.min_distance).c_str());
          }
        }
      }
      return 0;
    }
    std::printf(
        "file,id,origin,agents,ego_speed,score,group,agent,agent_type,agent_x,agent_y,agent_speed,pet,pet_aligned,"
        "ttc,dmin,pet_part,ttc_part,dist_part,score_no_pet,score_no_ttc,score_no_dist\n");
    for (int f = 1; f < argc; ++f) {
      for (const Scene& scene : ReadScenes(argv[f])) {
        const InteractionScore s = ScoreInteraction(scene);
        const AgentInteraction& a = s.strongest;
        const std::string origin = scene.provenance.family.empty() ? scene.provenance.source : scene.provenance.family;
        const Agent* agent = nullptr;
        for (const Agent& g : scene.agents)
          if (!a.agent_id.empty() && g.id == a.agent_id) agent = &g;
        std::string type, ax, ay, av;
        if (agent) {
          type = ToString(agent->type);
          if (agent->PresentAtZero()) {
            const ObjectState& c = agent->history.back();
            ax = Num(c.pose.x), ay = Num(c.pose.y), av = Num(c.Speed());
          }
        }
        std::printf("%s,%s,%s,%zu,%s,%s,%s,%s,%s,%s,%s,%s,%s,%d,%s,%s,%s,%s,%s,%s,%s,%s\n", argv[f],
                    scene.id.c_str(), origin.c_str(), scene.agents.size(), Num(scene.ego.speed).c_str(),
                    Num(s.score).c_str(), ToString(s.group), a.agent_id.c_str(), type.c_str(), ax.c_str(),
                    ay.c_str(), av.c_str(), Num(a.pet).c_str(), a.pet_aligned ? 1 : 0, Num(a.ttc).c_str(),
                    Num(a.min_distance).c_str(), Num(a.pet_part).c_str(), Num(a.ttc_part).c_str(),
                    Num(a.dist_part).c_str(), Num(Without(s, 0)).c_str(), Num(Without(s, 1)).c_str(),
                    Num(Without(s, 2)).c_str());
      }
    }
  } catch (const Error& e) {
    std::fprintf(stderr, "interaction_parts: error: %s\n", e.what());
    return 1;
  }
  return 0;
}
