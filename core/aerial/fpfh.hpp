#pragma once
// The 3D comparison path: FPFH features (the shared PCL one,
// registration/pcl_methods.hpp) on voxel-thinned clouds, the
// voxel, normal and feature radii all set from each cloud's own point
// spacing (the scale between the clouds is unknown), matched mutually in
// feature space. The matches feed the same similarity RANSAC as the
// height-map path.
#include <Eigen/Core>
#include <vector>

namespace waymark::aerial {

struct FpfhOptions {
  double voxel_spacings = 2.0;  // voxel side, in point spacings
  double normal_voxels = 2.5;   // normal radius, in voxels
  double feature_voxels = 5.0;  // FPFH radius, in voxels
};

struct PointMatches {
  std::vector<Eigen::Vector3d> source, target;  // matched positions, pairwise
  std::size_t source_keypoints = 0, target_keypoints = 0;
  double source_voxel = 0.0, target_voxel = 0.0;
};

PointMatches fpfh_matches(const std::vector<Eigen::Vector3d>& source, double source_spacing,
                          const std::vector<Eigen::Vector3d>& target, double target_spacing,
                          const FpfhOptions& options = {});

}  // namespace waymark::aerial
