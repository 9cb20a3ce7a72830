#pragma once
// The correspondence threshold of the odometry follows how wrong the motion
// prediction has been (the KISS-ICP idea): after each frame the deviation
// between predicted and registered pose is turned into the largest point
// displacement it causes within the sensor's range, and the RMS of those
// displacements (counting only frames that moved noticeably) is sigma. ICP
// then accepts partners within 3 sigma and scales its kernel by sigma / 3.
// A frame's displacement counts at most 3 sigma, so one wild registration
// cannot open the gate for the rest of the session.
#include <cstddef>

#include "odometry/se3.hpp"

namespace waymark::odometry {

class AdaptiveThreshold {
 public:
  AdaptiveThreshold(double initial_sigma_m, double min_motion_m, double max_range_m)
      : initial_sigma_(initial_sigma_m), min_motion_(min_motion_m), max_range_(max_range_m) {}

  // `deviation` = predicted^-1 * registered.
  void update(const Pose& deviation);

  double sigma() const;
  // The largest point displacement within the sensor's range that
  // `deviation` causes (what sigma is the RMS of).
  double displacement(const Pose& deviation) const;
  std::size_t samples() const { return samples_; }
  void reset() {
    sum_sq_ = 0.0;
    samples_ = 0;
  }

 private:
  double initial_sigma_;
  double min_motion_;
  double max_range_;
  double sum_sq_ = 0.0;
  std::size_t samples_ = 0;
};

}  // namespace waymark::odometry
