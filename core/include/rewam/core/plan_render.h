// rewam/core/plan_render.h: pictures of a planning result, the way the paper shows its qualitative results.
//
// Left: the bird's-eye view of render.h (drivable area, lanes, agents) with the agents' predicted trajectories
// (thin, the agent's colour), the ego's sampled modes (thin blue), the chosen refined plan (bold) and the human
// trajectory (dashed). Right: three panels against time t in [0, horizon]: longitudinal speed, longitudinal
// acceleration and longitudinal jerk of the raw plan, the refined plan and the human trajectory, with the comfort
// limits drawn as horizontal lines. The profiles come from the poses by finite differences on the trajectory's own
// time grid: v_k = |p_{k+1} - p_k| / dt (signed by the heading), a = dv/dt, j = da/dt, each at the interval midpoint.
// No filtering is applied, so the panels show what the poses imply.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "rewam/core/render.h"
#include "rewam/core/trajectory.h"

namespace rewam {

struct ProfileLimits {
  double accel_min = 0.0, accel_max = 0.0;  // m/s^2
  double jerk_abs = 0.0;                    // m/s^3
};

struct PlanPicture {
  const Scene* scene = nullptr;
  std::vector<Trajectory> ego_modes;                      // sampled modes (thin)
  std::optional<Trajectory> raw_plan;                     // the chosen mode before refinement
  std::optional<Trajectory> refined_plan;                 // after refinement (bold)
  std::vector<std::vector<Trajectory>> agent_predictions; // [agent index in scene.agents][mode]
  std::optional<ProfileLimits> limits;                    // drawn when given
  std::string title;                                      // defaults to the scene id
};

// Longitudinal speed, acceleration and jerk of a trajectory (see the header comment): each series is (t, value).
struct Profile {
  std::vector<std::pair<double, double>> speed, accel, jerk;
};
[[nodiscard]] Profile LongitudinalProfile(const Trajectory& trajectory);

// Throws rewam::Error when picture.scene is null.
[[nodiscard]] std::string RenderPlanSvg(const PlanPicture& picture, double width_px = 1500.0);

struct IndexEntry {
  std::string title;
  std::string picture;                                   // file name relative to the index
  std::vector<std::pair<std::string, std::string>> facts; // shown as a small table next to the picture
};
// An HTML page listing pictures with their facts; text is escaped.
[[nodiscard]] std::string HtmlIndex(const std::string& title, const std::vector<IndexEntry>& entries,
                                    const std::string& preamble_html = "");

}  // namespace rewam
