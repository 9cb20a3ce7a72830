#pragma once
// UAV-to-LiDAR coarse alignment: the 7-parameter similarity (scale, three
// rotations, three translations) that maps a UAV photogrammetry cloud, in
// its own frame and units, onto a metric LiDAR map, with no initial guess.
//
// Method (after Persad & Armenakis, "Comparison of 2D and 3D approaches for
// the alignment of UAV and lidar point clouds", 2017; docs/aerial.md):
//  1. both clouds are rasterised to height maps, each with a cell chosen
//     from its own point density, holes filled by interpolation;
//  2. blobs are detected across scales (scale-normalised Hessian) and
//     described by log-polar samples whose 2D Fourier magnitude removes the
//     rotation and scale differences (see descriptor.hpp);
//  3. descriptors are matched bidirectionally (a few nearest each way);
//  4. RANSAC over the matched 3D points (horizontal position from the raster,
//     height from the cloud): gravity-aligned two-pair seeds, re-fitted by
//     the closed-form Umeyama similarity on their inliers;
//  5. among the best distinct hypotheses, the one whose smoothed surfaces
//     agree best (see surface_correlation);
//  6. refinement: the smoothed surfaces aligned, then a scale-aware
//     point-to-plane refinement on the full clouds, and for sparse clouds
//     a last stage against triangulated surfaces (tin_refine.hpp);
//  7. checks that the surfaces constrain every parameter and agree at the
//     end, so a wrong answer is reported as a failure, not returned.
//
// Assumption: gravity is roughly known for BOTH clouds. Their z axes must
// point up to within a few degrees (UAV photogrammetry levelled from the
// camera's IMU or GNSS tags, LiDAR maps in a local ENU or projected frame).
// Heading, scale and position are free; hypotheses that tilt the source by
// more than `max_tilt_deg` are rejected, and the height-map method itself
// needs both clouds seen from above. A cloud lying on its side is out of
// scope.
//
// When the height maps share nothing (a street-level LiDAR map has no
// roofs), the open-ground path (open_ground.hpp) matches the street
// network's shape instead; the height-map path falls back to it when it
// declines, and the result's `method` says which answered.
//
// A 3D comparison path (PCL FPFH features with the same RANSAC, checks and
// refinement) is selectable for benchmarks; its features need no gravity.
#include <Eigen/Core>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "aerial/height_map_features.hpp"
#include "aerial/open_ground.hpp"
#include "cloud/point_cloud.hpp"

namespace waymark::aerial {

// kOpenGround: the street network's shape (see open_ground.hpp), for a
// street-level LiDAR map that sees no roofs; also the height-map path's
// fallback when it declines (AerialOptions::open_ground_fallback).
enum class AerialMethod { kHeightMap, kFpfh, kOpenGround };

// "height_map", "fpfh", "open_ground": the names AerialResult::method reports.
const char* aerial_method_name(AerialMethod method);
// Those names and the command line's spellings (heightmap, height-map,
// open-ground, openground); nothing for any other text.
std::optional<AerialMethod> aerial_method_from_name(std::string_view name);

struct AerialOptions {
  AerialMethod method = AerialMethod::kHeightMap;
  FeatureOptions features;          // raster, keypoints, descriptors (per cloud)
  int candidates_per_keypoint = 3;  // nearest descriptors kept each way
  double inlier_cells = 3.0;        // RANSAC threshold, in target cells
  double scale_tolerance = 0.25;    // extra RANSAC tolerance, in keypoint scales
  double min_scale = 0.05;          // of the similarity (target units per source unit)
  double max_scale = 20.0;
  double max_tilt_deg = 10.0;  // both clouds gravity-aligned within a few degrees
  int ransac_iterations = 40000;
  int min_inliers = 5;  // distinct keypoint pairs that must agree
  bool refine = true;
  bool surface_stage = true;  // smoothed-surface alignment first (see surface_refine.hpp)
  bool point_stage = true;    // then point-to-plane on the full clouds
  // Sparse clouds (the target's point spacing at least tin_min_spacing, in
  // target units): a last stage against triangulated surfaces, symmetric and
  // on planar triangles only (tin_refine.hpp). Local planes of ten points
  // then span more than most roofs; a TIN reproduces each plane exactly.
  bool tin_stage = true;
  double tin_min_spacing = 4.0;
  double tin_planar_tolerance = 1.0;  // target units
  double min_correlation = 0.8;       // aligned surfaces (see surface_correlation)
  // Choose among RANSAC hypotheses by surface agreement and require it at
  // the end. Off: the best feature consensus is taken on trust (as plain
  // feature pipelines do; for comparison only).
  bool verify_surfaces = true;
  double min_observability = 3e-4;  // see RefineResult::observability
  std::size_t min_points = 500;     // per cloud
  std::uint64_t seed = 1;
  // When the height-map path declines, try the open-ground path (a UAV cloud
  // against a street-level map); the result's `method` says which answered.
  bool open_ground_fallback = true;
  OpenGroundOptions open_ground;
  // Skip the coarse stage and refine from this T_target_source (absolute
  // coordinates, a similarity): refinement only, and the benchmark's measure
  // of what the refinement reaches from the truth.
  std::optional<Eigen::Matrix4d> initial;
};

struct AerialResult {
  // p_target = scale * rotation * p_source + translation, absolute coordinates.
  double scale = 1.0;
  Eigen::Matrix4d transform = Eigen::Matrix4d::Identity();  // T_target_source, scale in the 3x3
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
  std::size_t matches = 0;  // distinct keypoint pairs agreeing with the coarse similarity
  bool converged = false;   // true only when every check passed
  std::string reason;       // why not, when converged is false
  double ms = 0.0;

  // Diagnostics.
  std::string method;
  Eigen::Matrix4d coarse = Eigen::Matrix4d::Identity();         // before refinement
  Eigen::Matrix4d after_surface = Eigen::Matrix4d::Identity();  // after the surface stage
  double source_cell = 0.0, target_cell = 0.0;  // raster cells (height map) or voxels
  std::size_t source_keypoints = 0, target_keypoints = 0;
  std::size_t candidate_matches = 0;
  double coarse_correlation = 0.0;  // surface agreement of the chosen coarse hypothesis
  double correlation = 0.0;         // surface agreement, final
  std::size_t overlap_cells = 0;    // surface samples compared
  double fitness = 0.0;             // fraction of refined source points on target surfaces
  double rms = 0.0;                 // their point-to-plane residual, target units
  double observability = 0.0;
  double open_agreement = 0.0;  // open-ground path: street-map open cells on UAV open cells
  double runner_up = 0.0;       // and the best other placement's evidence over the answer's
  int refine_iterations = 0;
  std::size_t tin_residuals = 0;  // of the TIN stage, 0 when it did not run or was dropped
  double coarse_ms = 0.0, refine_ms = 0.0;
};

// Throws nothing for bad data: too few points, no overlap or a featureless
// area give converged = false with the reason.
AerialResult align_aerial(const PointCloud& source_uav, const PointCloud& target_lidar,
                          const AerialOptions& options = {});

}  // namespace waymark::aerial
