#pragma once
// Point-to-plane ICP refinement against a PointGrid, for a registration that
// already has a coarse pose (from RANSAC, FPFH or a user guess).
//
// Gauss-Newton on n . (R p + t - q) with a Geman-McClure weight (the
// odometry's solver, odometry/scan_to_map_icp.hpp, run in stages); the
// correspondence distance starts wide and halves each time the pose settles,
// down to the finest stage.
#include <Eigen/Core>
#include <vector>

#include "registration/point_grid.hpp"

namespace waymark::registration {

struct PlaneIcpOptions {
  float max_correspondence_m = 1.0f;  // first stage
  float min_correspondence_m = 0.3f;  // last stage
  int max_iterations = 40;            // over all stages
  double translation_epsilon_m = 1e-4;
  double rotation_epsilon_rad = 1e-5;
  std::size_t min_correspondences = 30;
};

struct PlaneIcpResult {
  Eigen::Matrix4d transform = Eigen::Matrix4d::Identity();
  int iterations = 0;
  bool converged = false;           // the last stage settled before max_iterations
  std::size_t correspondences = 0;  // in the last iteration
  bool degenerate = false;          // too few correspondences to solve
};

PlaneIcpResult plane_icp(const std::vector<Eigen::Vector3f>& source, const PointGrid& target,
                         const Eigen::Matrix4d& initial, const PlaneIcpOptions& options = {});

}  // namespace waymark::registration
