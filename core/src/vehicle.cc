#include "rewam/core/vehicle.h"

#include <cmath>

#include "rewam/core/angles.h"
#include "rewam/core/error.h"

namespace rewam {

VehicleParameters VehicleParameters::FromBox(double length, double width) {
  const VehicleParameters p;
  VehicleParameters v;
  v.length = length;
  v.width = width;
  v.rear_length = p.rear_length / p.length * length;
  v.wheel_base = p.wheel_base / p.length * length;
  return v;
}

OrientedBox VehicleParameters::BoxAt(const Pose2& rear_axle) const {
  return {CenterFromRearAxle(rear_axle), length, width};
}

void VehicleParameters::Validate(const std::string& what) const {
  auto check = [&](double v, const char* name) {
    if (!std::isfinite(v) || v <= 0) throw Error(what + "." + name + ": must be positive and finite");
  };
  check(length, "length");
  check(width, "width");
  check(wheel_base, "wheel_base");
  check(max_steering, "max_steering");
  if (!std::isfinite(rear_length) || rear_length < 0 || rear_length > length)
    throw Error(what + ".rear_length: must lie in [0, length]");
  if (max_steering >= kPi / 2) throw Error(what + ".max_steering: must be below pi/2");
}

BicycleState BicycleDerivative(const BicycleState& s, const BicycleControl& u, double wheel_base) {
  BicycleState d;
  d.x = s.v * std::cos(s.heading);
  d.y = s.v * std::sin(s.heading);
  d.heading = s.v * std::tan(s.steering) / wheel_base;
  d.v = u.acceleration;
  d.steering = u.steering_rate;
  return d;
}

namespace {
BicycleState Add(const BicycleState& s, const BicycleState& d, double h) {
  return {s.x + h * d.x, s.y + h * d.y, s.heading + h * d.heading, s.v + h * d.v, s.steering + h * d.steering};
}
}  // namespace

BicycleState StepEuler(const BicycleState& s, const BicycleControl& u, double wheel_base, double dt) {
  BicycleState n = Add(s, BicycleDerivative(s, u, wheel_base), dt);
  n.heading = WrapAngle(n.heading);
  return n;
}

BicycleState StepRk4(const BicycleState& s, const BicycleControl& u, double wheel_base, double dt) {
  const BicycleState k1 = BicycleDerivative(s, u, wheel_base);
  const BicycleState k2 = BicycleDerivative(Add(s, k1, dt / 2), u, wheel_base);
  const BicycleState k3 = BicycleDerivative(Add(s, k2, dt / 2), u, wheel_base);
  const BicycleState k4 = BicycleDerivative(Add(s, k3, dt), u, wheel_base);
  BicycleState n = s;
  n.x += dt / 6 * (k1.x + 2 * k2.x + 2 * k3.x + k4.x);
  n.y += dt / 6 * (k1.y + 2 * k2.y + 2 * k3.y + k4.y);
  n.heading = WrapAngle(n.heading + dt / 6 * (k1.heading + 2 * k2.heading + 2 * k3.heading + k4.heading));
  n.v += dt * u.acceleration;
  n.steering += dt * u.steering_rate;
  return n;
}

}  // namespace rewam
