// The reported frame and the internal one. The odometry solves each pose
// at the sweep fraction deskew.register_at (mid-frame for the solid-state
// profile) in the frame of the first scan at that fraction, and reports it
// at deskew.reference (the sweep start by default) in the frame of the
// first scan at the reference; a caller's prior comes in reported and is
// moved to the internal convention.
#include "odometry/odometry_engine.hpp"

namespace waymark::odometry {

double OdometryEngine::solve_fraction() const {
  return config_.deskew.register_at >= 0.0 ? config_.deskew.register_at : config_.deskew.reference;
}

Pose OdometryEngine::reported(const Pose& solved, const Pose& frame_motion,
                              double sweep_ratio) const {
  const double shift = config_.deskew.reference - solve_fraction();
  if (shift == 0.0) return solved;
  const Pose to_reference = scale_motion(scale_motion(frame_motion, sweep_ratio), shift);
  return normalized(report_origin_inverse_ * solved * to_reference);
}

Pose OdometryEngine::internal_from_reported(const Pose& at_reference) const {
  const double shift = solve_fraction() - config_.deskew.reference;
  if (shift == 0.0) return at_reference;
  // The scan's own motion is not known yet: the last one stands in for it.
  const Pose to_solve =
      scale_motion(scale_motion(last_motion_, config_.deskew.sweep_fraction), shift);
  return normalized(report_origin_ * at_reference * to_solve);
}

void OdometryEngine::set_report_origin(const Pose& frame_motion, double sweep_ratio) {
  report_origin_set_ = true;
  const double shift = config_.deskew.reference - solve_fraction();
  if (shift == 0.0) return;
  // The first scan's own motion was not measured: constant velocity gives
  // it the motion of the first one that was.
  report_origin_ = scale_motion(scale_motion(frame_motion, sweep_ratio), shift);
  report_origin_inverse_ = report_origin_.inverse();
}

}  // namespace waymark::odometry
