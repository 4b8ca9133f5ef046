// bindings_cli/python/convert.cc: NumPy <-> rewam conversions shared by the bindings (bindings.h).
#include <cmath>
#include <sstream>

#include "bindings.h"
#include "rewam/core/error.h"

namespace rewam::py {
namespace {

std::string ShapeOf(const pyb::array& a) {
  std::ostringstream s;
  s << '(';
  for (pyb::ssize_t i = 0; i < a.ndim(); ++i) s << (i ? ", " : "") << a.shape(i) << (a.ndim() == 1 ? "," : "");
  s << ')';
  return s.str();
}

}  // namespace

Array CheckedMatrix(const pyb::handle& obj, pyb::ssize_t cols, const std::string& what, pyb::ssize_t rows,
                    pyb::ssize_t min_rows) {
  const std::string expected = "(" + (rows < 0 ? std::string("N") : std::to_string(rows)) + ", " +
                               std::to_string(cols) + ")";
  if (obj.is_none()) throw Error(what + ": expected a " + expected + " float64 array, got None");
  Array a = Array::ensure(obj);
  if (!a) {
    PyErr_Clear();
    throw Error(what + ": expected a " + expected + " float64 array, got a " +
                std::string(pyb::str(pyb::type::handle_of(obj).attr("__name__"))) +
                " that NumPy cannot convert to float64");
  }
  if (a.ndim() != 2 || a.shape(1) != cols || (rows >= 0 && a.shape(0) != rows) || a.shape(0) < min_rows)
    throw Error(what + ": expected a " + expected + " float64 array" +
                (rows < 0 && min_rows > 1 ? " with N >= " + std::to_string(min_rows) : std::string()) +
                ", got shape " + ShapeOf(a));
  const double* d = a.data();
  for (pyb::ssize_t r = 0; r < a.shape(0); ++r)
    for (pyb::ssize_t c = 0; c < cols; ++c)
      if (!std::isfinite(d[r * cols + c])) {
        std::ostringstream s;
        s << what << ": row " << r << ", column " << c << " is " << d[r * cols + c] << " (every value must be finite)";
        throw Error(s.str());
      }
  return a;
}

std::vector<Pose2> PosesFromArray(const pyb::handle& obj, const std::string& what, pyb::ssize_t rows) {
  const Array a = CheckedMatrix(obj, 3, what, rows);
  std::vector<Pose2> poses;
  poses.reserve(static_cast<size_t>(a.shape(0)));
  const double* d = a.data();
  for (pyb::ssize_t r = 0; r < a.shape(0); ++r) poses.emplace_back(d[3 * r], d[3 * r + 1], d[3 * r + 2]);
  return poses;
}

double FiniteValue(const pyb::handle& obj, const std::string& what) {
  double v = 0.0;
  try {
    v = obj.cast<double>();
  } catch (const pyb::cast_error&) {
    throw Error(what + ": expected a number, got a " + std::string(pyb::str(pyb::type::handle_of(obj).attr("__name__"))));
  }
  if (!std::isfinite(v)) {
    std::ostringstream s;
    s << what << ": " << v << " is not finite";
    throw Error(s.str());
  }
  return v;
}

pyb::array_t<double> NewMatrix(pyb::ssize_t rows, pyb::ssize_t cols) {
  return pyb::array_t<double>(std::vector<pyb::ssize_t>{rows, cols});
}

double* WritePoses(double* dst, const std::vector<Pose2>& poses) {
  for (const Pose2& p : poses) {
    *dst++ = p.x;
    *dst++ = p.y;
    *dst++ = p.heading;
  }
  return dst;
}

pyb::array_t<double> PosesToArray(const std::vector<Pose2>& poses) {
  return RowsToArray<3>(poses, [](const Pose2& p) { return std::array<double, 3>{p.x, p.y, p.heading}; });
}

pyb::array_t<double> PointsToArray(const std::vector<Vec2>& points) {
  return RowsToArray<2>(points, [](const Vec2& p) { return std::array<double, 2>{p.x(), p.y()}; });
}

pyb::array_t<double> TrajectoryToArray(const Trajectory& trajectory) {
  return RowsToArray<4>(trajectory.Points(), [](const TrajectoryPoint& p) {
    return std::array<double, 4>{p.t, p.pose.x, p.pose.y, p.pose.heading};
  });
}

pyb::array_t<double> StatesToArray(const std::vector<ObjectState>& states) {
  return RowsToArray<7>(states, [](const ObjectState& s) {
    return std::array<double, 7>{s.t, s.pose.x, s.pose.y, s.pose.heading, s.vx, s.vy, s.acceleration};
  });
}

pyb::dict ComfortDict(const eval::ComfortResult& comfort) {
  pyb::dict d;
  for (int c = 0; c < eval::kNumComfortChecks; ++c) {
    pyb::dict item;
    item["pass"] = comfort.pass[static_cast<size_t>(c)];
    item["extreme"] = comfort.extreme[static_cast<size_t>(c)];
    d[eval::ToString(static_cast<eval::ComfortCheck>(c))] = item;
  }
  d["comfortable"] = comfort.Comfortable();
  return d;
}

pyb::dict SubScoresDict(const eval::SubScores& s, bool extended) {
  pyb::dict d;
  d["nc"] = s.nc;
  d["dac"] = s.dac;
  d["ddc"] = s.ddc;
  d["ttc"] = s.ttc;
  d["ep"] = s.ep;
  d["comfort"] = s.comfort;
  d["progress_m"] = s.progress;
  d["pdms"] = s.pdms;
  if (extended) {
    d["tlc"] = s.tlc;
    d["lk"] = s.lk;
    d["hc"] = s.hc;
    d["ddc_v2"] = s.ddc_v2;
    d["ep_v2"] = s.ep_v2;
    d["ttc_v2"] = s.ttc_v2;
    d["epdms"] = s.epdms;
  }
  d["collision_step"] = s.collision_step;
  d["ttc_step"] = s.ttc_step;
  d["comfort_detail"] = ComfortDict(s.comfort_detail);
  // Why each sub-score below 1 is (pdms.h states each rule).
  pyb::dict reasons;
  const auto at = [](int step) {
    std::ostringstream o;
    o << "step " << step << " (t = " << step * eval::kStep << " s)";
    return o.str();
  };
  if (s.nc < 1.0)
    reasons["nc"] = std::string("at-fault collision") + (s.nc > 0.0 ? " with a static object" : "") +
                    (s.collision_step >= 0 ? " first at " + at(s.collision_step) : std::string());
  if (s.dac < 1.0) reasons["dac"] = "a corner of the ego box leaves the drivable area";
  if (s.ddc < 1.0)
    reasons["ddc"] = std::string("driving against the traffic direction (") +
                     (s.ddc > 0.0 ? "2 to 6 m" : "6 m or more") + " within 1 s)";
  if (s.ttc < 1.0)
    reasons["ttc"] = "time to collision below 0.9 s" + (s.ttc_step >= 0 ? " first at " + at(s.ttc_step) : std::string());
  if (s.ep < 1.0)
    reasons["ep"] = s.nc * s.dac == 0.0 ? std::string("progress counts 0 when NC or DAC is 0")
                                        : "progress below the best proposal's (PDM-Closed's)";
  if (s.comfort < 1.0) {
    std::string failed;
    for (int c = 0; c < eval::kNumComfortChecks; ++c)
      if (!s.comfort_detail.pass[static_cast<size_t>(c)]) {
        std::ostringstream o;
        o << (failed.empty() ? "" : ", ") << eval::ToString(static_cast<eval::ComfortCheck>(c)) << " (extreme "
          << s.comfort_detail.extreme[static_cast<size_t>(c)] << ")";
        failed += o.str();
      }
    reasons["comfort"] = "comfort bounds exceeded: " + failed;
  }
  if (s.pdms == 0.0 && s.nc * s.dac > 0.0 && !reasons.contains("ep"))
    reasons["pdms"] = "every weighted term (TTC, EP, comfort) is 0";
  d["reasons"] = reasons;
  return d;
}

}  // namespace rewam::py
