#pragma once
// The odometry edge's weight between two keyframes, in the pose graph's
// units (graph/pose_graph.hpp: 1/m^2 for the translation, 1/rad^2 for the
// rotation, the same as a loop edge's place::Verification::information).
//
// Scan-to-map ICP reports how well each scan's planes pin its pose
// (FrameResult::information: unitless eigenvalues in [0, 1]), not a
// covariance, and its Gauss-Newton Hessian over-states what a scan knows
// (neighbouring residuals share map and normal errors). What the graph needs
// is how far the odometry wanders between two keyframes, so each registered
// scan adds a random-walk noise for its own motion,
//   sigma_t = translation_floor_m + translation_per_m * |step|,
//   sigma_r = rotation_floor_rad + rotation_per_m * |step| + rotation_per_rad * |turn|,
// grown by how weakly the scan's planes held it (the weakest eigenvalue
// below `observability_reference`: a corridor), and the noises are carried
// through the composed motion to the next keyframe (the SE(3) adjoint: a
// rotation error early in the step levers into the translation at its end).
#include <Eigen/Geometry>

namespace waymark::mapping {

struct OdometryNoise {
  double translation_floor_m = 0.002;
  double translation_per_m = 0.004;
  double rotation_floor_rad = 2e-4;
  double rotation_per_m = 2e-4;
  double rotation_per_rad = 0.01;
  double observability_reference = 0.05;
  double max_inflation = 100.0;
};

class OdometryStepNoise {
 public:
  explicit OdometryStepNoise(const OdometryNoise& noise = {}) : noise_(noise) {}

  // A new keyframe at the odometry pose `pose`: the step starts there.
  void restart(const Eigen::Isometry3d& pose);
  // A registered scan at `pose` (the odometry's world), whose weakest
  // observability eigenvalue was `weakest` (FrameResult::information[0]).
  void add_scan(const Eigen::Isometry3d& pose, double weakest);
  // The edge from the step's keyframe to the latest scan: its 6x6
  // information (translation in the first keyframe's frame, rotation in the
  // last one's: the graph's residual).
  Eigen::Matrix<double, 6, 6> information() const;
  // The same as a covariance (the right perturbation in the latest scan's
  // frame, translation first).
  const Eigen::Matrix<double, 6, 6>& covariance() const { return covariance_; }

 private:
  OdometryNoise noise_;
  Eigen::Isometry3d start_ = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d last_ = Eigen::Isometry3d::Identity();
  Eigen::Matrix<double, 6, 6> covariance_ = Eigen::Matrix<double, 6, 6>::Zero();
  bool started_ = false;
};

}  // namespace waymark::mapping
