#include "mapping/odometry_edge.hpp"

#include <algorithm>
#include <cmath>

#include "odometry/se3.hpp"

namespace waymark::mapping {

namespace {

using odometry::Matrix6d;
using odometry::skew;

// Carries a right perturbation [translation; rotation] of the pose before
// `step` into the frame after it: Ad(step^-1).
Matrix6d adjoint_of_inverse(const Eigen::Isometry3d& step) {
  const Eigen::Matrix3d rt = step.linear().transpose();
  Matrix6d ad = Matrix6d::Zero();
  ad.topLeftCorner<3, 3>() = rt;
  ad.topRightCorner<3, 3>() = -rt * skew(step.translation());
  ad.bottomRightCorner<3, 3>() = rt;
  return ad;
}

}  // namespace

void OdometryStepNoise::restart(const Eigen::Isometry3d& pose) {
  start_ = last_ = pose;
  covariance_.setZero();
  started_ = true;
}

void OdometryStepNoise::add_scan(const Eigen::Isometry3d& pose, double weakest) {
  if (!started_) {
    restart(pose);
    return;
  }
  const Eigen::Isometry3d step = last_.inverse() * pose;
  const double moved = step.translation().norm();
  const double turned = Eigen::AngleAxisd(step.linear()).angle();
  const double sigma_t = noise_.translation_floor_m + noise_.translation_per_m * moved;
  const double sigma_r =
      noise_.rotation_floor_rad + noise_.rotation_per_m * moved + noise_.rotation_per_rad * turned;
  // A scan its planes barely held (a corridor) knows less in some direction;
  // which one is not reported, so it counts as less in every direction.
  double inflation = 1.0;
  if (std::isfinite(weakest) && weakest < noise_.observability_reference) {
    inflation = weakest > 0.0
                    ? std::min(noise_.max_inflation, noise_.observability_reference / weakest)
                    : noise_.max_inflation;
  }
  Matrix6d scan = Matrix6d::Zero();
  scan.diagonal() << Eigen::Vector3d::Constant(sigma_t * sigma_t * inflation),
      Eigen::Vector3d::Constant(sigma_r * sigma_r * inflation);
  const Matrix6d ad = adjoint_of_inverse(step);
  covariance_ = ad * covariance_ * ad.transpose() + scan;
  last_ = pose;
}

Matrix6d OdometryStepNoise::information() const {
  // The graph's translation residual is in the first keyframe's frame:
  // rotate the translation block by start_R_last.
  const Eigen::Matrix3d r = (start_.inverse() * last_).linear();
  Matrix6d to_residual = Matrix6d::Identity();
  to_residual.topLeftCorner<3, 3>() = r;
  Matrix6d covariance = to_residual * covariance_ * to_residual.transpose();
  covariance = 0.5 * (covariance + covariance.transpose()).eval();
  // Floors keep the inverse finite for a step of one scan.
  const double floor = std::pow(noise_.rotation_floor_rad, 2) * 1e-2;
  covariance.diagonal().array() += floor;
  Matrix6d information = covariance.ldlt().solve(Matrix6d::Identity());
  return 0.5 * (information + information.transpose());
}

}  // namespace waymark::mapping
