#include "rewam/core/plan_render.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "rewam/core/error.h"

namespace rewam {
namespace {

std::string Fmt(double v, const char* f = "%.2f") {
  char buf[32];
  std::snprintf(buf, sizeof(buf), f, v);
  return buf;
}

std::vector<Vec2> Positions(const Trajectory& t) {
  std::vector<Vec2> out;
  for (const auto& p : t.Points()) out.push_back(p.pose.Position());
  return out;
}

// One chart panel in pixel space at (u0, v0) with size (w, h).
class Panel {
 public:
  Panel(double u0, double v0, double w, double h, double t_max, double y_min, double y_max, std::string label)
      : u0_(u0), v0_(v0), w_(w), h_(h), t_max_(t_max), y_min_(y_min), y_max_(y_max), label_(std::move(label)) {
    if (!(y_max_ > y_min_)) y_max_ = y_min_ + 1.0;
  }
  double U(double t) const { return u0_ + w_ * t / t_max_; }
  double V(double y) const { return v0_ + h_ * (y_max_ - std::clamp(y, y_min_, y_max_)) / (y_max_ - y_min_); }

  std::string Frame() const {
    std::string s = "<rect x=\"" + Fmt(u0_) + "\" y=\"" + Fmt(v0_) + "\" width=\"" + Fmt(w_) + "\" height=\"" +
                    Fmt(h_) + "\" fill=\"#ffffff\" stroke=\"#888\"/>\n";
    s += Label(u0_ + 4, v0_ + 14, label_, 12);
    s += Label(u0_ - 36, V(y_max_) + 10, Fmt(y_max_, "%.1f"), 10);
    s += Label(u0_ - 36, V(y_min_), Fmt(y_min_, "%.1f"), 10);
    if (y_min_ < 0 && y_max_ > 0) s += HLine(0.0, "#bbbbbb", "2 2");
    for (int t = 0; t <= static_cast<int>(t_max_); ++t) s += Label(U(t) - 3, v0_ + h_ + 12, std::to_string(t), 10);
    return s;
  }
  std::string HLine(double y, const std::string& color, const std::string& dash) const {
    return "<line x1=\"" + Fmt(U(0)) + "\" y1=\"" + Fmt(V(y)) + "\" x2=\"" + Fmt(U(t_max_)) + "\" y2=\"" + Fmt(V(y)) +
           "\" stroke=\"" + color + "\" stroke-dasharray=\"" + dash + "\"/>\n";
  }
  std::string Series(const std::vector<std::pair<double, double>>& pts, const std::string& color, double width,
                     const std::string& dash = "") const {
    if (pts.size() < 2) return "";
    std::string s = "<polyline fill=\"none\" stroke=\"" + color + "\" stroke-width=\"" + Fmt(width) + "\"";
    if (!dash.empty()) s += " stroke-dasharray=\"" + dash + "\"";
    s += " points=\"";
    for (const auto& [t, y] : pts) s += Fmt(U(t)) + "," + Fmt(V(y)) + " ";
    return s + "\"/>\n";
  }
  static std::string Label(double u, double v, const std::string& text, double size) {
    return "<text x=\"" + Fmt(u) + "\" y=\"" + Fmt(v) + "\" font-family=\"sans-serif\" font-size=\"" + Fmt(size) +
           "\" fill=\"#333\">" + XmlEscape(text) + "</text>\n";
  }

 private:
  double u0_, v0_, w_, h_, t_max_, y_min_, y_max_;
  std::string label_;
};

void Range(const std::vector<std::pair<double, double>>& s, double* lo, double* hi) {
  for (const auto& [t, y] : s) {
    if (!std::isfinite(y)) continue;
    *lo = std::min(*lo, y);
    *hi = std::max(*hi, y);
  }
}

}  // namespace

Profile LongitudinalProfile(const Trajectory& trajectory) {
  Profile p;
  const auto& pts = trajectory.Points();
  for (size_t k = 0; k + 1 < pts.size(); ++k) {
    const double dt = pts[k + 1].t - pts[k].t;
    const Vec2 d = pts[k + 1].pose.Position() - pts[k].pose.Position();
    const double along = d.dot(pts[k].pose.Direction());
    p.speed.emplace_back(0.5 * (pts[k].t + pts[k + 1].t), (along >= 0 ? 1.0 : -1.0) * d.norm() / dt);
  }
  auto derive = [](const std::vector<std::pair<double, double>>& in) {
    std::vector<std::pair<double, double>> out;
    for (size_t k = 0; k + 1 < in.size(); ++k)
      out.emplace_back(0.5 * (in[k].first + in[k + 1].first),
                       (in[k + 1].second - in[k].second) / (in[k + 1].first - in[k].first));
    return out;
  };
  p.accel = derive(p.speed);
  p.jerk = derive(p.accel);
  return p;
}

std::string RenderPlanSvg(const PlanPicture& pic, double width_px) {
  if (pic.scene == nullptr) throw Error("plan picture: no scene");
  const Scene& scene = *pic.scene;
  const double bev_width = 0.62 * width_px;
  RenderOptions opts;
  opts.width_px = bev_width;
  opts.auto_viewport = false;
  opts.view = Viewport::Around(scene);
  for (const auto& t : pic.ego_modes)  // keep every sampled mode in view
    for (const auto& p : t.Points()) {
      opts.view.x_min = std::min(opts.view.x_min, p.pose.x - 5);
      opts.view.x_max = std::max(opts.view.x_max, p.pose.x + 5);
      opts.view.y_min = std::min(opts.view.y_min, p.pose.y - 5);
      opts.view.y_max = std::max(opts.view.y_max, p.pose.y + 5);
    }
  // No flatter than 3:2, so the picture matches the height of the profile panels.
  const double min_height = (opts.view.x_max - opts.view.x_min) / 1.5;
  if (opts.view.y_max - opts.view.y_min < min_height) {
    const double cy = 0.5 * (opts.view.y_min + opts.view.y_max);
    opts.view.y_min = cy - 0.5 * min_height;
    opts.view.y_max = cy + 0.5 * min_height;
  }
  SvgCanvas bev = DrawScene(scene, opts);
  const char* agent_color = "#e8833a";
  for (const auto& modes : pic.agent_predictions)
    for (const auto& t : modes) bev.Polyline(Positions(t), {agent_color, 1.0, 0.55});
  for (const auto& t : pic.ego_modes) bev.Polyline(Positions(t), {"#6baed6", 1.2, 0.8});
  if (pic.raw_plan) bev.Polyline(Positions(*pic.raw_plan), {"#2171b5", 1.8, 0.9, "2 3"});
  if (pic.refined_plan) bev.Polyline(Positions(*pic.refined_plan), {"#08306b", 3.5, 1.0});

  const double height = std::max(bev.HeightPx(), 480.0);
  std::string svg = "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" + Fmt(width_px) + "\" height=\"" +
                    Fmt(height) + "\" viewBox=\"0 0 " + Fmt(width_px) + " " + Fmt(height) + "\">\n";
  svg += "<rect width=\"100%\" height=\"100%\" fill=\"#ffffff\"/>\n";
  // The bird's-eye view as a nested SVG element.
  std::string inner = bev.ToString();
  svg += inner.insert(4, " x=\"0\" y=\"0\"");

  // Profiles.
  std::optional<Trajectory> human;
  if (scene.ego.HasFuture()) human = scene.ego.FutureTrajectory();
  std::vector<std::pair<const Trajectory*, std::pair<const char*, const char*>>> series;  // traj, (colour, dash)
  if (pic.raw_plan) series.push_back({&*pic.raw_plan, {"#2171b5", "2 3"}});
  if (pic.refined_plan) series.push_back({&*pic.refined_plan, {"#08306b", ""}});
  if (human) series.push_back({&*human, {"#555555", "6 4"}});
  std::vector<Profile> profiles;
  double t_max = 4.0;
  for (const auto& s : series) {
    profiles.push_back(LongitudinalProfile(*s.first));
    t_max = std::max(t_max, std::ceil(s.first->EndTime()));
  }
  t_max = std::min(t_max, 6.0);
  double v_lo = 0, v_hi = 1, a_lo = -1, a_hi = 1, j_lo = -1, j_hi = 1;
  for (const auto& p : profiles) {
    Range(p.speed, &v_lo, &v_hi);
    Range(p.accel, &a_lo, &a_hi);
    Range(p.jerk, &j_lo, &j_hi);
  }
  if (pic.limits) {
    a_lo = std::min(a_lo, pic.limits->accel_min * 1.2);
    a_hi = std::max(a_hi, pic.limits->accel_max * 1.2);
    j_lo = std::min(j_lo, -pic.limits->jerk_abs * 1.2);
    j_hi = std::max(j_hi, pic.limits->jerk_abs * 1.2);
  }
  // Clip runaway finite differences so the limits stay readable.
  a_lo = std::max(a_lo, -15.0);
  a_hi = std::min(a_hi, 15.0);
  j_lo = std::max(j_lo, -40.0);
  j_hi = std::min(j_hi, 40.0);
  const double u0 = bev_width + 60, w = width_px - u0 - 20, ph = (height - 90) / 3;
  const Panel speed(u0, 30, w, ph, t_max, v_lo, v_hi * 1.05, "speed [m/s]");
  const Panel accel(u0, 30 + ph + 25, w, ph, t_max, a_lo, a_hi, "longitudinal acceleration [m/s^2]");
  const Panel jerk(u0, 30 + 2 * (ph + 25), w, ph, t_max, j_lo, j_hi, "longitudinal jerk [m/s^3]");
  svg += speed.Frame() + accel.Frame() + jerk.Frame();
  if (pic.limits) {
    svg += accel.HLine(pic.limits->accel_min, "#d62728", "5 3") + accel.HLine(pic.limits->accel_max, "#d62728", "5 3");
    svg += jerk.HLine(-pic.limits->jerk_abs, "#d62728", "5 3") + jerk.HLine(pic.limits->jerk_abs, "#d62728", "5 3");
  }
  for (size_t i = 0; i < profiles.size(); ++i) {
    const auto& [color, dash] = series[i].second;
    const double wd = series[i].first == (pic.refined_plan ? &*pic.refined_plan : nullptr) ? 2.5 : 1.5;
    svg += speed.Series(profiles[i].speed, color, wd, dash);
    svg += accel.Series(profiles[i].accel, color, wd, dash);
    svg += jerk.Series(profiles[i].jerk, color, wd, dash);
  }
  // Legend.
  double lu = u0;
  const double lv = height - 12;
  auto legend = [&](const char* color, const char* dash, const std::string& text) {
    svg += "<line x1=\"" + Fmt(lu) + "\" y1=\"" + Fmt(lv - 4) + "\" x2=\"" + Fmt(lu + 24) + "\" y2=\"" + Fmt(lv - 4) +
           "\" stroke=\"" + color + "\" stroke-width=\"2\" stroke-dasharray=\"" + dash + "\"/>\n";
    svg += Panel::Label(lu + 28, lv, text, 11);
    lu += 40 + 7.0 * static_cast<double>(text.size());
  };
  legend("#2171b5", "2 3", "raw");
  legend("#08306b", "", "refined");
  legend("#555555", "6 4", "human");
  if (pic.limits) legend("#d62728", "5 3", "comfort limit");
  svg += Panel::Label(u0, 18, pic.title.empty() ? scene.id : pic.title, 13);
  return svg + "</svg>\n";
}

std::string HtmlIndex(const std::string& title, const std::vector<IndexEntry>& entries, const std::string& preamble) {
  std::string html = "<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>" + XmlEscape(title) +
                     "</title>\n<style>body{font-family:sans-serif;margin:20px}table{border-collapse:collapse;"
                     "font-size:13px}td{border:1px solid #ccc;padding:2px 6px}.e{margin:18px 0}</style></head>"
                     "<body>\n<h1>" + XmlEscape(title) + "</h1>\n" + preamble + "\n";
  for (const auto& e : entries) {
    html += "<div class=\"e\"><h3>" + XmlEscape(e.title) + "</h3>\n<img src=\"" + XmlEscape(e.picture) +
            "\" style=\"max-width:100%\" alt=\"" + XmlEscape(e.title) + "\">\n";
    if (!e.facts.empty()) {
      html += "<table>";
      for (const auto& [k, v] : e.facts) html += "<tr><td>" + XmlEscape(k) + "</td><td>" + XmlEscape(v) + "</td></tr>";
      html += "</table>\n";
    }
    html += "</div>\n";
  }
  return html + "</body></html>\n";
}

}  // namespace rewam
