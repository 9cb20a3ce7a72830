#pragma once
// The PCL-backed methods. PCL headers stay in pcl_methods.cpp; this
// interface speaks Eigen only.
//
// FPFH (Rusu et al. 2009) lives here once, PCL's implementation, for every
// caller: registration (`fpfh`, the prerejective peer), the aerial 3D path
// (aerial/fpfh.hpp) and odometry's global initialisation
// (odometry/global_init.hpp).
#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

namespace waymark::registration {

// 33 bins: the three Darboux-frame angles, 11 bins each, each part summing to
// 100. All zero: the point has no descriptor (no normal or no neighbours).
using FpfhDescriptor = Eigen::Matrix<float, 33, 1>;

struct FpfhSettings {
  double voxel = 0.0;           // downsampling leaf first; 0 keeps every point
  double normal_radius = 0.0;   // normals from the neighbours within this
  double feature_radius = 0.0;  // FPFH from the neighbours within this
  Eigen::Vector3f viewpoint = Eigen::Vector3f::Zero();  // normals are turned towards it
  int threads = 1;
};

struct FpfhCloud {
  std::vector<Eigen::Vector3f> points;      // the (downsampled) points
  std::vector<FpfhDescriptor> descriptors;  // parallel to points; NaN where PCL gave none
  std::size_t described() const;            // how many are finite
};

// Non-finite input points are skipped.
FpfhCloud fpfh_features(const std::vector<Eigen::Vector3f>& points, const FpfhSettings& settings);

// Descriptors of points whose normals are known (zero where unknown: such
// points get no descriptor and are nobody's neighbour), one per point.
std::vector<FpfhDescriptor> fpfh_features(const std::vector<Eigen::Vector3f>& points,
                                          const std::vector<Eigen::Vector3f>& normals,
                                          float feature_radius, int threads = 1);

// Nearest descriptors (exact, L2) between two sets, finite descriptors only:
// (source index, target index) pairs, one per finite source descriptor, and
// those of them that are mutual.
struct DescriptorMatches {
  std::vector<std::pair<std::uint32_t, std::uint32_t>> one_way;
  std::vector<std::pair<std::uint32_t, std::uint32_t>> mutual;
};
DescriptorMatches match_descriptors(const std::vector<FpfhDescriptor>& source,
                                    const std::vector<FpfhDescriptor>& target);

struct PclOutcome {
  bool ok = false;
  Eigen::Matrix4d transform = Eigen::Matrix4d::Identity();
  std::string problem;
  std::size_t correspondences = 0;  // feature correspondences (fpfh)
};

struct FpfhOptions {
  double voxel_m = 0.5;  // downsampling; normals use 2 voxels, FPFH 5
  int iterations = 20000;
  int threads = 1;
  std::uint32_t seed = 1;
};

// FPFH features and PCL's own RANSAC (SampleConsensusPrerejective): the
// all-PCL pipeline, slow (it validates hypotheses on the whole cloud).
PclOutcome pcl_fpfh_prerejective(const std::vector<Eigen::Vector3f>& source,
                                 const std::vector<Eigen::Vector3f>& target,
                                 const FpfhOptions& options);

struct FeatureMatches {
  std::vector<Eigen::Vector3f> source;  // downsampled keypoint positions, paired by index
  std::vector<Eigen::Vector3f> target;
  std::size_t source_points = 0;  // after downsampling
  std::size_t target_points = 0;
};

// FPFH features of both (downsampled) clouds and their mutual nearest
// neighbours in feature space (one-way nearest when too few are mutual), for
// a RANSAC over correspondences.
FeatureMatches pcl_fpfh_matches(const std::vector<Eigen::Vector3f>& source,
                                const std::vector<Eigen::Vector3f>& target,
                                const FpfhOptions& options);

struct PclIcpOptions {
  double voxel_m = 0.5;
  double max_correspondence_m = 1.0;
  int iterations = 50;
  bool generalized = false;  // GICP instead of point-to-point ICP
};

PclOutcome pcl_icp(const std::vector<Eigen::Vector3f>& source,
                   const std::vector<Eigen::Vector3f>& target, const Eigen::Matrix4d& initial,
                   const PclIcpOptions& options);

}  // namespace waymark::registration
