#pragma once
// How well a transform aligns two clouds: the evidence behind `converged`.
//
// Plain overlap (the share of source points near a target point) cannot tell
// a right alignment from a wrong one outdoors: the ground overlaps under any
// heading. So the decision value, `fitness`, counts only "structure": source
// samples whose normal is away from the dominant normal direction (walls,
// poles, trunks when the ground dominates), split by the two principal axes
// of their normals across it, and it is the lower of the two shares that land
// on the target (a target point near, normals agreeing). A shift along a
// street keeps the walls along it matched, but not what faces along it.
// Measured on kitti00 95 -> 94: 0.86 at the GT, <= 0.1 at 3 degrees or 0.5 m
// off (0.29 at 1 degree); on the HDL-32 pair 0.75 vs <= 0.26.
// `constraint` says whether the matched surfaces pin down all six degrees of
// freedom (a flat floor leaves three free).
#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "registration/point_grid.hpp"

namespace waymark::registration {

struct AlignmentCheckOptions {
  float inlier_distance_m = 0.3f;
  float normal_agreement_cos = 0.7f;  // normals of a matched pair within ~45 degrees
  float structure_cos = 0.7f;         // |n . dominant| below this is structure
};

struct AlignmentQuality {
  // The lower of the structure inlier shares along the two principal
  // horizontal normal axes (a shift along a street leaves the walls along it
  // matched; the structures facing along it are what catch it).
  double fitness = 0.0;
  double axis_fitness[2] = {0.0, 0.0};
  std::size_t axis_samples[2] = {0, 0};  // structure samples per axis
  double overlap = 0.0;                  // inliers / samples (Open3D's "fitness")
  double rmse_m = 0.0;                   // RMS nearest-neighbour distance of the inliers
  std::size_t samples = 0;
  std::size_t inliers = 0;
  std::size_t structure_samples = 0;
  std::size_t structure_inliers = 0;
  // Smallest over largest eigenvalue of the inliers' point-to-plane
  // information (lever arms scaled to the inliers' spread): near 0 when some
  // motion is unconstrained, up to 1 when all are equally constrained.
  double constraint = 0.0;
};

// `samples` index points of `source`; `transform` maps source into target.
AlignmentQuality check_alignment(const PointGrid& source, const std::vector<std::uint32_t>& samples,
                                 const PointGrid& target, const Eigen::Matrix4d& transform,
                                 const AlignmentCheckOptions& options = {});

}  // namespace waymark::registration
