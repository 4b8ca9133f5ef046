// rewam/core/render.h: bird's-eye SVG pictures of scenes.
//
// SvgCanvas maps scene coordinates (metres, x forward, y left) to SVG pixels: u = (x - x_min) * scale,
// v = (y_max - y) * scale, so north-up pictures keep the scene's orientation (y up). DrawScene paints, bottom to
// top: the drivable area, lane boundaries and centrelines with direction arrows (route lanes tinted), agents'
// histories and futures, agent boxes at t = 0, the ego's logged future (dashed), the ego box, a scale bar, and a
// title. Callers (for example the planner's report) draw further trajectories on the same canvas.
#pragma once

#include <string>
#include <vector>

#include "rewam/core/scene.h"

namespace rewam {

struct Viewport {
  double x_min = -30.0, x_max = 90.0, y_min = -40.0, y_max = 40.0;
  [[nodiscard]] static Viewport Around(const Scene& scene, double margin = 15.0);
};

struct Stroke {
  std::string color;
  double width;  // pixels
  double opacity;
  std::string dash;  // SVG stroke-dasharray, "" = solid

  Stroke(std::string color_ = "#000000", double width_ = 1.0, double opacity_ = 1.0, std::string dash_ = "")
      : color(std::move(color_)), width(width_), opacity(opacity_), dash(std::move(dash_)) {}
};

class SvgCanvas {
 public:
  SvgCanvas(const Viewport& view, double width_px);

  void Polygon(const std::vector<Vec2>& ring, const std::string& fill, double fill_opacity, const Stroke& stroke);
  void Polyline(const std::vector<Vec2>& points, const Stroke& stroke, bool arrow = false);
  void Circle(const Vec2& c, double radius_px, const std::string& fill, double opacity = 1.0);
  void Box(const OrientedBox& box, const std::string& fill, const Stroke& stroke, bool heading_tick = true);
  void Text(const Vec2& at, const std::string& text, double size_px = 12.0, const std::string& color = "#222222");
  void TextPx(double u, double v, const std::string& text, double size_px = 12.0, const std::string& color = "#222222");
  void ScaleBar();
  [[nodiscard]] std::string ToString() const;

  [[nodiscard]] double Scale() const { return scale_; }
  [[nodiscard]] double WidthPx() const { return width_px_; }
  [[nodiscard]] double HeightPx() const { return height_px_; }

 private:
  [[nodiscard]] std::string Point(const Vec2& p) const;
  Viewport view_;
  double width_px_, height_px_, scale_;
  std::string body_;
};

struct RenderOptions {
  double width_px = 1000.0;
  bool auto_viewport = true;  // fit the ego and agents' futures; otherwise use `view`
  Viewport view;
  bool agent_ids = true;
};

// Escapes &, <, >, " and ' for SVG text.
[[nodiscard]] std::string XmlEscape(const std::string& text);

// Draws the scene on a fresh canvas (see the header comment for the layers).
[[nodiscard]] SvgCanvas DrawScene(const Scene& scene, const RenderOptions& options = {});
[[nodiscard]] std::string RenderSceneSvg(const Scene& scene, const RenderOptions& options = {});

}  // namespace rewam
