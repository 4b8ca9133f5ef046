#include "rewam/core/eval/comfort.h"

#include <algorithm>
#include <cmath>

#include "rewam/core/angles.h"
#include "rewam/core/error.h"
#include "rewam/core/eval/savgol.h"

namespace rewam::eval {

const char* ToString(ComfortCheck check) {
  switch (check) {
    case ComfortCheck::kLonAccel:
      return "lon_accel";
    case ComfortCheck::kLatAccel:
      return "lat_accel";
    case ComfortCheck::kJerk:
      return "jerk";
    case ComfortCheck::kLonJerk:
      return "lon_jerk";
    case ComfortCheck::kYawRate:
      return "yaw_rate";
    case ComfortCheck::kYawAccel:
      return "yaw_accel";
  }
  return "?";
}

bool ComfortResult::Comfortable() const {
  return std::all_of(pass.begin(), pass.end(), [](bool b) { return b; });
}

namespace {

Eigen::VectorXd Filter(const Eigen::VectorXd& x, int window, int poly, int deriv, double delta) {
  const int n = static_cast<int>(x.size());
  const Eigen::VectorXd y = CachedSavgolMatrix(n, {std::min(window, n), poly, deriv, delta}) * x;
  return y.unaryExpr([](double v) { return RoundDecimals(v, 8); });
}

void Check(ComfortResult& r, ComfortCheck c, const Eigen::VectorXd& v, double lo, double hi) {
  const auto i = static_cast<size_t>(c);
  bool ok = true;
  double extreme = 0.0;
  for (int k = 0; k < v.size(); ++k) {
    if (!(v(k) > lo && v(k) < hi)) ok = false;
    if (std::abs(v(k)) > std::abs(extreme)) extreme = v(k);
  }
  r.pass[i] = ok;
  r.extreme[i] = extreme;
}

}  // namespace

ComfortResult EvaluateComfort(const std::vector<EgoState>& states, double dt, ComfortVersion version,
                              double rear_axle_to_center) {
  const int n = static_cast<int>(states.size());
  if (n < 5) throw Error("comfort: need at least 5 states, got " + std::to_string(n));
  if (!(dt > 0.0)) throw Error("comfort: dt must be positive");
  Eigen::VectorXd ax(n), ay(n), mag(n);
  std::vector<double> heading(static_cast<size_t>(n));
  for (int k = 0; k < n; ++k) {
    ax(k) = states[k].ax;
    ay(k) = states[k].ay;
    mag(k) = std::hypot(ax(k), ay(k));
    heading[k] = states[k].heading;
  }
  const std::vector<double> unwrapped = UnwrapPhase(heading);
  const Eigen::VectorXd h = Eigen::Map<const Eigen::VectorXd>(unwrapped.data(), n);
  ComfortResult r;
  if (version == ComfortVersion::kV1) {
    Check(r, ComfortCheck::kLonAccel, Filter(ax, n, 2, 0, 1.0), -4.05, 2.40);
    Check(r, ComfortCheck::kLatAccel, Filter(ay, n, 2, 0, 1.0), -4.89, 4.89);
    Check(r, ComfortCheck::kJerk, Filter(Filter(mag, 8, 2, 0, 1.0), n, 2, 1, dt), -8.37, 8.37);
    Check(r, ComfortCheck::kLonJerk, Filter(Filter(ax, 8, 2, 0, 1.0), n, 2, 1, dt), -4.13, 4.13);
  } else {
    Eigen::VectorXd ax_center(n);
    for (int k = 0; k < n; ++k) {
      const double w = states[k].yaw_rate, wd = states[k].yaw_accel;
      ax_center(k) = ax(k) + rear_axle_to_center * (w * w + wd);
    }
    Check(r, ComfortCheck::kLonAccel, Filter(ax_center, 8, 2, 0, 1.0), -4.05, 2.40);
    Check(r, ComfortCheck::kLatAccel, Filter(ay, 8, 2, 0, 1.0), -4.89, 4.89);
    Check(r, ComfortCheck::kJerk, Filter(Filter(mag, 8, 2, 0, 1.0), 15, 2, 1, dt), -8.37, 8.37);
    Check(r, ComfortCheck::kLonJerk, Filter(Filter(ax, 8, 2, 0, 1.0), 15, 2, 1, dt), -4.13, 4.13);
  }
  Check(r, ComfortCheck::kYawRate, Filter(h, 5, 2, 1, dt), -0.95, 0.95);
  Check(r, ComfortCheck::kYawAccel, Filter(h, 5, 3, 2, dt), -1.93, 1.93);
  return r;
}

}  // namespace rewam::eval
