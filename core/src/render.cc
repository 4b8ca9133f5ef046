#include "rewam/core/render.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "rewam/core/error.h"

namespace rewam {
namespace {
std::string Fmt(double v) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.2f", v);
  return buf;
}
std::string StrokeAttrs(const Stroke& s) {
  std::string out = " stroke=\"" + s.color + "\" stroke-width=\"" + Fmt(s.width) + "\"";
  if (s.opacity < 1) out += " stroke-opacity=\"" + Fmt(s.opacity) + "\"";
  if (!s.dash.empty()) out += " stroke-dasharray=\"" + s.dash + "\"";
  return out;
}
const char* AgentColor(AgentType t) {
  switch (t) {
    case AgentType::kVehicle: return "#e8833a";
    case AgentType::kPedestrian: return "#2ca25f";
    case AgentType::kBicycle: return "#8856a7";
    case AgentType::kStaticObject: return "#777777";
  }
  return "#e8833a";
}
}  // namespace

std::string XmlEscape(const std::string& text) {
  std::string out;
  for (char c : text) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      case '\'': out += "&apos;"; break;
      default: out += c;
    }
  }
  return out;
}

Viewport Viewport::Around(const Scene& scene, double margin) {
  Eigen::AlignedBox2d box;
  box.extend(Vec2(0, 0));
  for (const auto& s : scene.ego.history) box.extend(s.pose.Position());
  for (const auto& s : scene.ego.future) box.extend(s.pose.Position());
  for (size_t i = 0; i < scene.agents.size() && i < static_cast<size_t>(kMaxModelAgents); ++i) {
    for (const auto& s : scene.agents[i].history) box.extend(s.pose.Position());
    for (const auto& s : scene.agents[i].future) box.extend(s.pose.Position());
  }
  Viewport v{box.min().x() - margin, box.max().x() + margin, box.min().y() - margin, box.max().y() + margin};
  // At least 60 m x 40 m so that sparse scenes keep their context.
  const double cx = 0.5 * (v.x_min + v.x_max), cy = 0.5 * (v.y_min + v.y_max);
  const double hw = std::max(30.0, 0.5 * (v.x_max - v.x_min)), hh = std::max(20.0, 0.5 * (v.y_max - v.y_min));
  return {cx - hw, cx + hw, cy - hh, cy + hh};
}

SvgCanvas::SvgCanvas(const Viewport& view, double width_px) : view_(view), width_px_(width_px) {
  if (!(view.x_max > view.x_min) || !(view.y_max > view.y_min)) throw Error("render: empty viewport");
  if (!(width_px > 10)) throw Error("render: width must exceed 10 pixels");
  scale_ = width_px / (view.x_max - view.x_min);
  height_px_ = scale_ * (view.y_max - view.y_min);
}

std::string SvgCanvas::Point(const Vec2& p) const {
  return Fmt((p.x() - view_.x_min) * scale_) + "," + Fmt((view_.y_max - p.y()) * scale_);
}

void SvgCanvas::Polygon(const std::vector<Vec2>& ring, const std::string& fill, double fill_opacity,
                        const Stroke& stroke) {
  if (ring.size() < 3) return;
  body_ += "<polygon points=\"";
  for (const auto& p : ring) body_ += Point(p) + " ";
  body_ += "\" fill=\"" + fill + "\" fill-opacity=\"" + Fmt(fill_opacity) + "\"" + StrokeAttrs(stroke) + "/>\n";
}

void SvgCanvas::Polyline(const std::vector<Vec2>& points, const Stroke& stroke, bool arrow) {
  if (points.size() < 2) return;
  body_ += "<polyline points=\"";
  for (const auto& p : points) body_ += Point(p) + " ";
  body_ += "\" fill=\"none\"" + StrokeAttrs(stroke) + " stroke-linejoin=\"round\" stroke-linecap=\"round\"";
  if (arrow) body_ += " marker-mid=\"url(#arrow)\"";
  body_ += "/>\n";
}

void SvgCanvas::Circle(const Vec2& c, double radius_px, const std::string& fill, double opacity) {
  const std::string p = Point(c);
  const auto comma = p.find(',');
  body_ += "<circle cx=\"" + p.substr(0, comma) + "\" cy=\"" + p.substr(comma + 1) + "\" r=\"" + Fmt(radius_px) +
           "\" fill=\"" + fill + "\" fill-opacity=\"" + Fmt(opacity) + "\"/>\n";
}

void SvgCanvas::Box(const OrientedBox& box, const std::string& fill, const Stroke& stroke, bool heading_tick) {
  const auto c = box.Corners();
  Polygon({c[0], c[1], c[2], c[3]}, fill, 0.85, stroke);
  if (heading_tick) {
    const Vec2 front = 0.5 * (c[0] + c[3]);
    Polyline({box.center.Position(), front}, {"#ffffff", 1.5});
  }
}

void SvgCanvas::Text(const Vec2& at, const std::string& text, double size_px, const std::string& color) {
  TextPx((at.x() - view_.x_min) * scale_, (view_.y_max - at.y()) * scale_, text, size_px, color);
}

void SvgCanvas::TextPx(double u, double v, const std::string& text, double size_px, const std::string& color) {
  body_ += "<text x=\"" + Fmt(u) + "\" y=\"" + Fmt(v) + "\" font-family=\"sans-serif\" font-size=\"" + Fmt(size_px) +
           "\" fill=\"" + color + "\">" + XmlEscape(text) + "</text>\n";
}

void SvgCanvas::ScaleBar() {
  double len = 10.0;
  for (double c : {5.0, 10.0, 20.0, 50.0, 100.0})
    if (c * scale_ <= 0.2 * width_px_) len = c;
  const double u0 = 20, v0 = height_px_ - 20, u1 = u0 + len * scale_;
  body_ += "<line x1=\"" + Fmt(u0) + "\" y1=\"" + Fmt(v0) + "\" x2=\"" + Fmt(u1) + "\" y2=\"" + Fmt(v0) +
           "\" stroke=\"#000\" stroke-width=\"3\"/>\n";
  TextPx(u0, v0 - 6, Fmt(len).substr(0, Fmt(len).find('.')) + " m", 12);
}

std::string SvgCanvas::ToString() const {
  std::string out = "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" + Fmt(width_px_) + "\" height=\"" +
                    Fmt(height_px_) + "\" viewBox=\"0 0 " + Fmt(width_px_) + " " + Fmt(height_px_) + "\">\n";
  out +=
      "<defs><marker id=\"arrow\" viewBox=\"0 0 10 10\" refX=\"5\" refY=\"5\" markerWidth=\"5\" markerHeight=\"5\" "
      "orient=\"auto\"><path d=\"M 0 0 L 10 5 L 0 10 z\" fill=\"#9aa5b1\"/></marker></defs>\n";
  out += "<rect width=\"100%\" height=\"100%\" fill=\"#f7f7f2\"/>\n";
  return out + body_ + "</svg>\n";
}

SvgCanvas DrawScene(const Scene& scene, const RenderOptions& options) {
  SvgCanvas c(options.auto_viewport ? Viewport::Around(scene) : options.view, options.width_px);
  for (const auto& a : scene.map.areas) {
    if (!IsDrivable(a.type)) continue;
    c.Polygon(a.polygon.Ring(), a.type == AreaType::kIntersection ? "#c9ccd1" : "#d9dce1", 1.0, {"#b5bac2", 0.8});
  }
  for (const auto& l : scene.map.lanes) {
    const bool on_route =
        std::find(scene.route.lane_ids.begin(), scene.route.lane_ids.end(), l.id) != scene.route.lane_ids.end();
    if (on_route) c.Polygon(l.Outline(), "#9ecae1", 0.45, {"none", 0});
    c.Polyline(l.left_boundary.Points(), {"#ffffff", 1.2});
    c.Polyline(l.right_boundary.Points(), {"#ffffff", 1.2});
    // Direction: arrows along a thinned centreline (one vertex every 10 m).
    c.Polyline(l.centerline.Resampled(10.0).Points(), {"#9aa5b1", 1.0, 1.0, "4 4"}, true);
  }
  for (size_t i = 0; i < scene.agents.size(); ++i) {
    const Agent& a = scene.agents[i];
    const std::string color = AgentColor(a.type);
    std::vector<Vec2> hist, fut;
    for (const auto& s : a.history) hist.push_back(s.pose.Position());
    for (const auto& s : a.history) c.Circle(s.pose.Position(), 2.0, color, 0.6);
    if (a.PresentAtZero()) fut.push_back(a.history.back().pose.Position());
    for (const auto& s : a.future) fut.push_back(s.pose.Position());
    c.Polyline(hist, {color, 1.5, 0.6});
    c.Polyline(fut, {color, 2.0, 0.8});
    if (a.PresentAtZero()) {
      const bool modelled = i < static_cast<size_t>(kMaxModelAgents);
      c.Box(a.BoxAt(a.history.back()), color, {modelled ? "#7a3b0c" : "#999999", 1.0});
      if (options.agent_ids) c.Text(a.history.back().pose.Position() + Vec2(0, 0.5 * a.width + 1.0), a.id, 10);
    }
  }
  std::vector<Vec2> ego_hist, ego_fut{Vec2(0, 0)};
  for (const auto& s : scene.ego.history) ego_hist.push_back(s.pose.Position());
  for (const auto& s : scene.ego.future) ego_fut.push_back(s.pose.Position());
  c.Polyline(ego_hist, {"#08519c", 2.0, 0.7});
  for (const auto& s : scene.ego.history) c.Circle(s.pose.Position(), 2.5, "#08519c", 0.7);
  c.Polyline(ego_fut, {"#08519c", 2.0, 0.9, "6 4"});
  c.Box(scene.ego.vehicle.BoxAt(Pose2()), "#3182bd", {"#08306b", 1.5});
  c.ScaleBar();
  char title[256];
  std::snprintf(title, sizeof(title), "%s  |  v = %.1f m/s  |  command: %s  |  %zu agents", scene.id.c_str(),
                scene.ego.speed, ToString(scene.route.command), scene.agents.size());
  c.TextPx(10, 18, title, 14);
  return c;
}

std::string RenderSceneSvg(const Scene& scene, const RenderOptions& options) {
  return DrawScene(scene, options).ToString();
}

}  // namespace rewam
