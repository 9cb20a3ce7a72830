#include "registration/plane_icp.hpp"

#include <algorithm>
#include <cmath>

#include "odometry/scan_to_map_icp.hpp"

namespace waymark::registration {

namespace {

// The grid as the odometry solver's plane target: nearest kept point within
// the gate, with its surface normal (points on a line have none).
class GridTarget final : public odometry::PlaneTarget {
 public:
  explicit GridTarget(const PointGrid& grid) : grid_(grid) {}
  bool match(const Eigen::Vector3f& query, float max_distance_sq, Eigen::Vector3f& point,
             Eigen::Vector3f& normal) const override {
    const int j = grid_.nearest(query, std::sqrt(max_distance_sq));
    if (j < 0 || !grid_.surface_normal(static_cast<std::size_t>(j), normal)) return false;
    point = grid_.point(static_cast<std::size_t>(j));
    return true;
  }

 private:
  const PointGrid& grid_;
};

}  // namespace

// One point-to-plane Gauss-Newton for the project: this is the odometry's
// solver (odometry/scan_to_map_icp.hpp) run in stages. What differs here is
// only policy: the correspondence distance starts wide and halves each time
// the pose settles, the Geman-McClure scale is a third of it (no adaptive
// kernel: a pair of clouds has no session noise to fit one to), partners are
// searched every iteration, and no direction is held (there is no prior to
// hold it at; only directions with no information at all are left alone).
PlaneIcpResult plane_icp(const std::vector<Eigen::Vector3f>& source, const PointGrid& target,
                         const Eigen::Matrix4d& initial, const PlaneIcpOptions& options) {
  PlaneIcpResult result;
  result.transform = initial;
  if (source.empty() || target.empty()) {
    result.degenerate = true;
    return result;
  }
  const GridTarget planes(target);
  odometry::IcpConfig config;
  config.kernel = odometry::RobustKernel::kGemanMcClure;
  config.kernel_mad_factor = 0.0;
  config.reassociate_m = 0.0;
  config.degeneracy_threshold = 0.0;
  config.min_correspondences = static_cast<int>(options.min_correspondences);
  odometry::Pose pose;
  pose.matrix() = initial;
  pose = odometry::normalized(pose);
  float distance = std::max(options.max_correspondence_m, options.min_correspondence_m);
  while (result.iterations < options.max_iterations) {
    const bool last_stage = distance <= options.min_correspondence_m;
    // Coarse stages only need to settle roughly before the distance shrinks.
    const double looseness = last_stage ? 1.0 : 10.0;
    config.converged_translation_m = looseness * options.translation_epsilon_m;
    config.converged_rotation_rad = looseness * options.rotation_epsilon_rad;
    config.max_iterations = options.max_iterations - result.iterations;
    const odometry::IcpResult stage =
        odometry::align_point_to_plane(source, planes, pose, static_cast<double>(distance),
                                       static_cast<double>(distance) / 3.0, config);
    result.iterations += std::max(stage.iterations, 1);
    result.correspondences = stage.correspondences;
    if (!stage.valid) {
      result.degenerate = true;
      return result;
    }
    pose = stage.pose;
    result.transform = pose.matrix();
    if (!stage.converged) break;  // the iteration budget ran out
    if (last_stage) {
      result.converged = true;
      break;
    }
    distance = std::max(0.5f * distance, options.min_correspondence_m);
  }
  return result;
}

}  // namespace waymark::registration
