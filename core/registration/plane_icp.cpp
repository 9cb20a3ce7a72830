#include "registration/plane_icp.hpp"

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <cmath>

namespace waymark::registration {

namespace {

// Left-multiplied update exp([omega, delta]) as a 4x4 (rotation from the
// axis-angle vector, translation applied after it).
Eigen::Matrix4d update_matrix(const Eigen::Matrix<double, 6, 1>& x) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  const Eigen::Vector3d omega = x.head<3>();
  const double angle = omega.norm();
  if (angle > 1e-12) {
    m.topLeftCorner<3, 3>() = Eigen::AngleAxisd(angle, omega / angle).toRotationMatrix();
  }
  m.topRightCorner<3, 1>() = x.tail<3>();
  return m;
}

}  // namespace

PlaneIcpResult plane_icp(const std::vector<Eigen::Vector3f>& source, const PointGrid& target,
                         const Eigen::Matrix4d& initial, const PlaneIcpOptions& options) {
  PlaneIcpResult result;
  result.transform = initial;
  if (source.empty() || target.empty()) {
    result.degenerate = true;
    return result;
  }
  float distance = std::max(options.max_correspondence_m, options.min_correspondence_m);
  for (int iteration = 0; iteration < options.max_iterations; ++iteration) {
    result.iterations = iteration + 1;
    const Eigen::Matrix3f rotation = result.transform.topLeftCorner<3, 3>().cast<float>();
    const Eigen::Vector3f translation = result.transform.topRightCorner<3, 1>().cast<float>();
    // Geman-McClure scale: a third of the correspondence distance.
    const double scale_sq = static_cast<double>(distance) * static_cast<double>(distance) / 9.0;
    Eigen::Matrix<double, 6, 6> hessian = Eigen::Matrix<double, 6, 6>::Zero();
    Eigen::Matrix<double, 6, 1> gradient = Eigen::Matrix<double, 6, 1>::Zero();
    std::size_t used = 0;
    for (const Eigen::Vector3f& p : source) {
      const Eigen::Vector3f q = rotation * p + translation;
      const int j = target.nearest(q, distance);
      Eigen::Vector3f n;
      if (j < 0 || !target.surface_normal(static_cast<std::size_t>(j), n)) continue;
      const double r = n.dot(q - target.point(static_cast<std::size_t>(j)));
      const double g = scale_sq + r * r;
      const double w = scale_sq * scale_sq / (g * g);
      Eigen::Matrix<double, 6, 1> jac;
      jac.head<3>() = q.cross(n).cast<double>();
      jac.tail<3>() = n.cast<double>();
      hessian.noalias() += w * jac * jac.transpose();
      gradient.noalias() += w * r * jac;
      ++used;
    }
    result.correspondences = used;
    if (used < options.min_correspondences) {
      result.degenerate = true;
      return result;
    }
    const Eigen::Matrix<double, 6, 1> step = hessian.ldlt().solve(-gradient);
    if (!step.allFinite()) {
      result.degenerate = true;
      return result;
    }
    result.transform = update_matrix(step) * result.transform;
    // Coarse stages only need to settle roughly before the distance shrinks.
    const bool last_stage = distance <= options.min_correspondence_m;
    const double looseness = last_stage ? 1.0 : 10.0;
    const bool settled = step.head<3>().norm() < looseness * options.rotation_epsilon_rad &&
                         step.tail<3>().norm() < looseness * options.translation_epsilon_m;
    if (!settled) continue;
    if (last_stage) {
      result.converged = true;
      return result;
    }
    distance = std::max(0.5f * distance, options.min_correspondence_m);
  }
  return result;
}

}  // namespace waymark::registration
