// rewam/core/vehicle.h: vehicle parameters and the kinematic bicycle model (rear-axle reference point).
//
// Parameters default to nuPlan's Chrysler Pacifica (get_pacifica_parameters): width 2.297, front length (rear axle
// to front bumper) 4.049, rear length (rear axle to back) 1.127, length 5.176, wheel base 3.089.
//   rear_axle_to_center = length / 2 - rear_length = 1.461.
// Kinematic bicycle, state (x, y, h, v, delta) at the rear axle, controls (a, delta_dot):
//   x' = v cos h,  y' = v sin h,  h' = v tan(delta) / L,  v' = a,  delta' = delta_dot.
// StepEuler advances one explicit Euler step with the old v and delta (as NAVSIM's propagation does);
// StepRk4 the classical fourth-order Runge-Kutta step.
#pragma once

#include <cmath>

#include "rewam/core/geometry.h"

namespace rewam {

struct VehicleParameters {
  double length = 5.176;
  double width = 2.297;
  double rear_length = 1.127;  // rear axle to the back of the box
  double wheel_base = 3.089;
  double max_steering = 1.0471975511965976;  // pi / 3, as in NAVSIM's bicycle model

  [[nodiscard]] static VehicleParameters Pacifica() { return {}; }
  // A vehicle of the given box size, with the Pacifica's ratios for the rear overhang and the wheel base.
  [[nodiscard]] static VehicleParameters FromBox(double length, double width);
  [[nodiscard]] double FrontLength() const { return length - rear_length; }
  [[nodiscard]] double RearAxleToCenter() const { return 0.5 * length - rear_length; }
  // Box of the vehicle whose rear axle is at `rear_axle`.
  [[nodiscard]] OrientedBox BoxAt(const Pose2& rear_axle) const;
  [[nodiscard]] Pose2 CenterFromRearAxle(const Pose2& rear_axle) const { return rear_axle.Advanced(RearAxleToCenter()); }
  [[nodiscard]] Pose2 RearAxleFromCenter(const Pose2& center) const { return center.Advanced(-RearAxleToCenter()); }
  // Throws rewam::Error naming the field when a parameter is not positive and finite or the axle is off the box.
  void Validate(const std::string& what = "vehicle") const;
};

struct BicycleState {
  double x = 0.0, y = 0.0, heading = 0.0, v = 0.0, steering = 0.0;
  [[nodiscard]] Pose2 Pose() const { return {x, y, heading}; }
};

struct BicycleControl {
  double acceleration = 0.0;
  double steering_rate = 0.0;
};

[[nodiscard]] BicycleState BicycleDerivative(const BicycleState& s, const BicycleControl& u, double wheel_base);

// The same model on raw arrays, templated so that optimisation problems can evaluate it on automatic-differentiation
// scalars: s = (x, y, heading, v, steering), u = (acceleration, steering rate). Maths through ADL (`using std::cos`),
// so Eigen's AutoDiffScalar and ceres::Jet work.
template <typename T>
void KinematicBicycleDerivative(const T* s, const T* u, double wheel_base, T* d) {
  using std::cos;
  using std::sin;
  using std::tan;
  d[0] = s[3] * cos(s[2]);
  d[1] = s[3] * sin(s[2]);
  d[2] = s[3] * tan(s[4]) / wheel_base;
  d[3] = u[0];
  d[4] = u[1];
}

// One classical RK4 step of length dt with the control held (heading not wrapped).
template <typename T>
void KinematicBicycleRk4(const T* s, const T* u, double wheel_base, double dt, T* next) {
  T k1[5], k2[5], k3[5], k4[5], tmp[5];
  KinematicBicycleDerivative(s, u, wheel_base, k1);
  for (int i = 0; i < 5; ++i) tmp[i] = s[i] + 0.5 * dt * k1[i];
  KinematicBicycleDerivative(tmp, u, wheel_base, k2);
  for (int i = 0; i < 5; ++i) tmp[i] = s[i] + 0.5 * dt * k2[i];
  KinematicBicycleDerivative(tmp, u, wheel_base, k3);
  for (int i = 0; i < 5; ++i) tmp[i] = s[i] + dt * k3[i];
  KinematicBicycleDerivative(tmp, u, wheel_base, k4);
  for (int i = 0; i < 5; ++i) next[i] = s[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
}
[[nodiscard]] BicycleState StepEuler(const BicycleState& s, const BicycleControl& u, double wheel_base, double dt);
[[nodiscard]] BicycleState StepRk4(const BicycleState& s, const BicycleControl& u, double wheel_base, double dt);

}  // namespace rewam
