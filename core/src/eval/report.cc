#include "rewam/core/eval/report.h"

#include <cmath>
#include <cstdio>
#include <map>
#include <sstream>

namespace rewam::eval {
namespace {

std::string Num(double v) {
  if (!std::isfinite(v)) return "";
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.6g", v);
  return buf;
}

std::string CsvField(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string out = "\"";
  for (char c : s) out += c == '"' ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}

SummaryRow Reduce(const std::string& by, const std::string& value, const std::vector<const SceneRow*>& rows,
                  size_t total) {
  SummaryRow s;
  s.by = by;
  s.value = value.empty() ? "unknown" : value;
  s.share = total ? static_cast<double>(rows.size()) / static_cast<double>(total) : 0.0;
  double n = 0;
  double ddc2 = 0, tlc = 0, ttc2 = 0, ep2 = 0, lk = 0, hc = 0, epdms = 0;
  bool extended = false;
  for (const SceneRow* r : rows) {
    if (!r->valid) {
      ++s.invalid;
      continue;
    }
    const SubScores& x = r->scores;
    n += 1;
    s.nc += x.nc, s.dac += x.dac, s.ddc += x.ddc, s.ttc += x.ttc, s.ep += x.ep, s.comfort += x.comfort;
    s.progress += x.progress, s.pdms += x.pdms;
    if (std::isfinite(x.epdms)) {
      extended = true;
      ddc2 += x.ddc_v2, tlc += x.tlc, ttc2 += x.ttc_v2, ep2 += x.ep_v2, lk += x.lk, hc += x.hc,
          epdms += x.epdms;
    }
  }
  s.scenes = static_cast<int>(n);
  if (n > 0) {
    for (double* v : {&s.nc, &s.dac, &s.ddc, &s.ttc, &s.ep, &s.comfort, &s.progress, &s.pdms}) *v /= n;
    if (extended) {
      s.ddc_v2 = ddc2 / n, s.tlc = tlc / n, s.ttc_v2 = ttc2 / n, s.ep_v2 = ep2 / n, s.lk = lk / n,
      s.hc = hc / n;
      s.epdms = epdms / n;
    }
  } else {
    for (double* v : {&s.nc, &s.dac, &s.ddc, &s.ttc, &s.ep, &s.comfort, &s.progress, &s.pdms}) *v = kNaN;
  }
  return s;
}

}  // namespace

std::vector<SummaryRow> Summarize(const std::vector<SceneRow>& rows) {
  std::vector<const SceneRow*> all;
  std::map<std::string, std::vector<const SceneRow*>> groups, families;
  for (const auto& r : rows) {
    all.push_back(&r);
    groups[r.interaction_group].push_back(&r);
    families[r.family].push_back(&r);
  }
  std::vector<SummaryRow> out{Reduce("all", "all", all, rows.size())};
  for (const auto& [k, v] : groups) out.push_back(Reduce("group", k, v, rows.size()));
  for (const auto& [k, v] : families) out.push_back(Reduce("family", k, v, rows.size()));
  return out;
}

std::string ScenesCsv(const std::vector<SceneRow>& rows, bool extended) {
  std::ostringstream o;
  o << "scene_id,family,interaction_group,valid,nc,dac,ddc,ttc,ep,comfort,progress_m,pdms,collision_step,ttc_"
       "step";
  for (int c = 0; c < kNumComfortChecks; ++c) o << ",c_" << ToString(static_cast<ComfortCheck>(c));
  if (extended) o << ",ddc_v2,tlc,ttc_v2,ep_v2,lk,hc,epdms";
  o << ",error\n";
  for (const auto& r : rows) {
    const SubScores& s = r.scores;
    o << CsvField(r.scene_id) << ',' << CsvField(r.family) << ',' << CsvField(r.interaction_group) << ','
      << (r.valid ? 1 : 0);
    if (r.valid) {
      o << ',' << Num(s.nc) << ',' << Num(s.dac) << ',' << Num(s.ddc) << ',' << Num(s.ttc) << ',' << Num(s.ep)
        << ',' << Num(s.comfort) << ',' << Num(s.progress) << ',' << Num(s.pdms) << ',' << s.collision_step
        << ',' << s.ttc_step;
      for (int c = 0; c < kNumComfortChecks; ++c)
        o << ',' << (s.comfort_detail.pass[static_cast<size_t>(c)] ? 1 : 0);
      if (extended)
        o << ',' << Num(s.ddc_v2) << ',' << Num(s.tlc) << ',' << Num(s.ttc_v2) << ',' << Num(s.ep_v2) << ','
          << Num(s.lk) << ',' << Num(s.hc) << ',' << Num(s.epdms);
    } else {
      for (int c = 0; c < 10 + kNumComfortChecks + (extended ? 7 : 0); ++c) o << ',';
    }
    o << ',' << CsvField(r.error) << '\n';
  }
  return o.str();
}

std::string SummaryCsv(const std::vector<SummaryRow>& rows, bool extended) {
  std::ostringstream o;
  o << "by,value,scenes,invalid,share,nc,dac,ddc,ttc,ep,comfort,progress_m,pdms";
  if (extended) o << ",ddc_v2,tlc,ttc_v2,ep_v2,lk,hc,epdms";
  o << '\n';
  for (const auto& s : rows) {
    o << s.by << ',' << CsvField(s.value) << ',' << s.scenes << ',' << s.invalid << ',' << Num(s.share) << ','
      << Num(s.nc) << ',' << Num(s.dac) << ',' << Num(s.ddc) << ',' << Num(s.ttc) << ',' << Num(s.ep) << ','
      << Num(s.comfort) << ',' << Num(s.progress) << ',' << Num(s.pdms);
    if (extended)
      o << ',' << Num(s.ddc_v2) << ',' << Num(s.tlc) << ',' << Num(s.ttc_v2) << ',' << Num(s.ep_v2) << ','
        << Num(s.lk) << ',' << Num(s.hc) << ',' << Num(s.epdms);
    o << '\n';
  }
  return o.str();
}

std::string SummaryTable(const std::vector<SummaryRow>& rows, bool extended) {
  std::ostringstream o;
  char buf[256];
  std::snprintf(buf, sizeof(buf), "%-8s %-22s %6s %6s %6s %6s %6s %6s %6s %6s %7s", "by", "value", "scenes",
                "share", "NC", "DAC", "DDC", "TTC", "EP", "C", "PDMS");
  o << buf;
  if (extended) o << "   LK     HC     EPDMS";
  o << '\n';
  for (const auto& s : rows) {
    std::snprintf(buf, sizeof(buf), "%-8s %-22s %6d %5.1f%% %6.3f %6.3f %6.3f %6.3f %6.3f %6.3f %7.2f",
                  s.by.c_str(), s.value.c_str(), s.scenes, 100.0 * s.share, s.nc, s.dac, s.ddc, s.ttc, s.ep,
                  s.comfort, 100.0 * s.pdms);
    o << buf;
    if (extended) {
      std::snprintf(buf, sizeof(buf), " %6.3f %6.3f %7.2f", s.lk, s.hc, 100.0 * s.epdms);
      o << buf;
    }
    if (s.invalid) o << "  (" << s.invalid << " invalid)";
    o << '\n';
  }
  return o.str();
}

}  // namespace rewam::eval
