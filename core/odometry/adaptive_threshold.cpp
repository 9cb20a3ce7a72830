#include "odometry/adaptive_threshold.hpp"

#include <algorithm>
#include <cmath>

namespace waymark::odometry {

double AdaptiveThreshold::displacement(const Pose& deviation) const {
  // A rotation error of theta moves a point at range R by 2 R sin(theta/2).
  const double rotation_error = 2.0 * max_range_ * std::sin(rotation_angle(deviation) / 2.0);
  return translation_norm(deviation) + rotation_error;
}

void AdaptiveThreshold::update(const Pose& deviation) {
  const double error = displacement(deviation);
  if (!std::isfinite(error) || error <= min_motion_) return;
  // One frame adds at most 3 sigma (the gate before any floor the caller
  // puts under sigma): a
  // registration that slid metres off (into a place the map does not hold)
  // would otherwise open the gate so wide that every later scan finds
  // "partners" anywhere and no failure is ever seen again.
  const double gate = 3.0 * sigma();
  const double counted = std::min(error, gate);
  sum_sq_ += counted * counted;
  ++samples_;
}

double AdaptiveThreshold::sigma() const {
  if (samples_ == 0) return initial_sigma_;
  return std::sqrt(sum_sq_ / static_cast<double>(samples_));
}

}  // namespace waymark::odometry
