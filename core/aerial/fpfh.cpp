#include "aerial/fpfh.hpp"

#include "registration/pcl_methods.hpp"

namespace waymark::aerial {

namespace {

std::vector<Eigen::Vector3f> as_float(const std::vector<Eigen::Vector3d>& points) {
  std::vector<Eigen::Vector3f> out;
  out.reserve(points.size());
  for (const Eigen::Vector3d& p : points) out.push_back(p.cast<float>());
  return out;
}

// The shared FPFH (registration/pcl_methods.hpp) with this cloud's radii.
// Airborne clouds are seen from above: normals are turned upwards.
registration::FpfhCloud describe_cloud(const std::vector<Eigen::Vector3d>& input, double voxel,
                                       const FpfhOptions& options) {
  registration::FpfhSettings settings;
  settings.voxel = voxel;
  settings.normal_radius = options.normal_voxels * voxel;
  settings.feature_radius = options.feature_voxels * voxel;
  settings.viewpoint = Eigen::Vector3f(0.0f, 0.0f, 1e7f);
  return registration::fpfh_features(as_float(input), settings);
}

}  // namespace

PointMatches fpfh_matches(const std::vector<Eigen::Vector3d>& source, double source_spacing,
                          const std::vector<Eigen::Vector3d>& target, double target_spacing,
                          const FpfhOptions& options) {
  PointMatches out;
  out.source_voxel = options.voxel_spacings * source_spacing;
  out.target_voxel = options.voxel_spacings * target_spacing;
  if (!(out.source_voxel > 0.0) || !(out.target_voxel > 0.0)) return out;
  const registration::FpfhCloud s = describe_cloud(source, out.source_voxel, options);
  const registration::FpfhCloud t = describe_cloud(target, out.target_voxel, options);
  // Points whose feature is not finite (normals fail on isolated points) are
  // no keypoints.
  out.source_keypoints = s.described();
  out.target_keypoints = t.described();
  if (out.source_keypoints == 0 || out.target_keypoints == 0) return out;
  for (const auto& [i, j] : registration::match_descriptors(s.descriptors, t.descriptors).mutual) {
    out.source.push_back(s.points[i].cast<double>());
    out.target.push_back(t.points[j].cast<double>());
  }
  return out;
}

}  // namespace waymark::aerial
