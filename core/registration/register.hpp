#pragma once
// Registration of two clouds: the one entry point behind `waymark register`,
// the server's Register RPC and loop verification.
//
// Methods:
//   link3d  LinK3D keypoints -> RANSAC (Kabsch) -> point-to-plane ICP. Global
//           (no initial guess needed); both clouds must be single scans in
//           their own sensor frames.
//   fpfh    PCL FPFH features on a downsampled copy -> mutual feature matches
//           -> RANSAC (Kabsch) -> point-to-plane ICP. Global and general (any
//           cloud), but tens of times slower than link3d.
//   bev     bird's-eye view (bev.hpp): yaw from the directions of wall
//           normals, shift by phase correlation of height-range rasters ->
//           wide point-to-plane ICP -> the usual refinement. Global for
//           clouds with z up (roll/pitch within a few degrees), any offset
//           within ~40 m; the path for scans metres apart and sparse rings.
//   icp     PCL point-to-point ICP from the initial guess (identity if none).
//   gicp    PCL generalized ICP from the initial guess.
//   auto    with an initial guess: point-to-plane ICP from it (and the global
//           path if that fails, unless allow_global_fallback is off); without
//           one: link3d when both clouds are sensor-frame scans; when that is
//           refused (or the clouds are not scans) bev; when that is refused
//           too, fpfh. The first pose that passes the check is returned.
// Every method ends with the same alignment check (alignment.hpp), which
// decides `converged`: a result that fails it says why in `reason`, and its
// transform is the best found but not to be trusted.
#include <Eigen/Core>
#include <optional>
#include <string>
#include <string_view>

#include "cloud/point_cloud.hpp"
#include "features/link3d.hpp"
#include "registration/bev.hpp"

namespace waymark::registration {

enum class Method { kAuto, kLink3d, kBev, kFpfh, kIcp, kGicp };

const char* method_name(Method method);
// "auto", "link3d", "bev", "fpfh", "icp", "gicp"; nullopt for anything else.
std::optional<Method> method_from_name(std::string_view name);

struct RegisterOptions {
  Method method = Method::kAuto;
  // Guess of T_target_source (absolute coordinates); local methods start here.
  std::optional<Eigen::Matrix4d> initial;
  bool allow_global_fallback = true;  // auto with `initial`: go global if refinement fails
  // Working resolution: target thinning, and the unit of every distance below
  // that is not given in metres. 0 picks it from the clouds' extent (0.2 m for
  // a street scan, a few cm for a room).
  double voxel_m = 0.0;
  // Decision thresholds (see alignment.hpp).
  double min_fitness = 0.4;
  // Applies instead of min_fitness to a refined pose that source->target and
  // target->source refinement agree on (every global and `auto` result).
  // Structure fitness drops with sparse rings and with the overlap of scans
  // metres apart, while the two-way agreement already refuses near misses;
  // this floor only has to refuse gross errors. Calibrated on the bench's
  // sim pairs (5-20 m apart): right poses 0.09-0.79 (vlp16 and hdl64),
  // gross errors (> 1 m or > 3 degrees) at most 0.091 (vlp16) and 0.054
  // (hdl64); KITTI right 0.85+. Set it to min_fitness to disable.
  double min_fitness_two_way = 0.15;
  double min_constraint = 1e-3;
  std::size_t min_structure_samples = 25;  // on each of the two structure axes
  // LinK3D path.
  features::Link3dOptions link3d;
  double ransac_threshold_m = 0.5;
  int ransac_iterations = 2000;
  // BEV path (bev.hpp); auto tries it after link3d.
  BevOptions bev;
  bool auto_bev = true;
  // A BEV pose whose correlation peak is this sharp and this distinct (over
  // the next candidate's) has its horizontal pose from the rasters; its
  // structure fitness only has to show overlap, not separate right from wrong
  // (16-beam pairs metres apart score 0.02-0.15 when right). Calibrated on
  // the bench's sim pairs: right peaks 10-79, wrong ones <= 11.6. A BEV
  // pose without a sure peak is held to min_fitness.
  double bev_sure_sharpness = 20.0;
  double bev_sure_ratio = 1.6;
  double min_fitness_bev_sure = 0.05;
  // FPFH path (PCL features, RANSAC over their matches). 0: 5 voxels.
  double fpfh_voxel_m = 0.0;
  int fpfh_iterations = 50000;
  int threads = 1;
  std::uint32_t seed = 1;
};

struct RegisterResult {
  Eigen::Matrix4d transform = Eigen::Matrix4d::Identity();  // T_target_source
  double fitness = 0.0;  // structure overlap (alignment.hpp); `converged` needs min_fitness
  double rmse_m = 0.0;   // RMS distance of the inlier samples to their nearest target point
  std::size_t inliers = 0;
  bool converged = false;
  std::string reason;  // why not converged (empty when converged)
  std::string method;  // the method that produced `transform`
  double ms = 0.0;     // whole registration

  // Diagnostics.
  double overlap = 0.0;                  // share of all source samples near the target
  double constraint = 0.0;               // see AlignmentQuality
  double axis_fitness[2] = {0.0, 0.0};   // per horizontal structure axis
  std::size_t axis_samples[2] = {0, 0};  // structure samples per axis
  std::size_t samples = 0;
  bool has_coarse = false;  // a global stage ran and found a pose
  Eigen::Matrix4d coarse_transform = Eigen::Matrix4d::Identity();  // before refinement
  std::size_t source_keypoints = 0;
  std::size_t target_keypoints = 0;
  std::size_t keypoint_matches = 0;
  std::size_t ransac_inliers = 0;
  std::size_t edge_pairs = 0;
  double voxel_m = 0.0;
  double features_ms = 0.0;  // extraction (both clouds)
  double matching_ms = 0.0;
  double ransac_ms = 0.0;
  double refine_ms = 0.0;
  int refine_iterations = 0;
  std::string notes;  // what auto tried and why it moved on
};

// Registers `source` onto `target`. Never throws for hard geometry (it
// reports converged == false); throws InputError only for unusable input
// (an empty cloud, a non-finite initial guess). Calls share no state, so
// concurrent registrations (server RPCs, loop verification) are safe.
RegisterResult register_clouds(const PointCloud& source, const PointCloud& target,
                               const RegisterOptions& options = {});

// The alignment check alone, for a given T_target_source.
RegisterResult evaluate_registration(const PointCloud& source, const PointCloud& target,
                                     const Eigen::Matrix4d& transform,
                                     const RegisterOptions& options = {});

}  // namespace waymark::registration
