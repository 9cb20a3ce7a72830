#pragma once
// The odometry's settings and its two profiles (spinning LiDAR, hand-held
// solid-state / depth camera). Only the small config-bearing headers of the
// parts it sets (deskew, normals, range image, the scan-to-map ICP).
#include <cstddef>
#include <optional>
#include <string>

#include "odometry/deskew.hpp"
#include "odometry/normals.hpp"
#include "odometry/range_image.hpp"
#include "odometry/scan_to_map_icp.hpp"

namespace waymark::odometry {

enum class Profile { kSpinning, kSolidState };
enum class Association { kNearestNeighbor, kProjective };
enum class NormalMethod { kRangeImage, kKnn };

struct OdometryConfig {
  Profile profile = Profile::kSpinning;

  // Preprocessing.
  double min_range_m = 1.0;
  double max_range_m = 100.0;
  // > max_range_m: once a frame's registration within the crop is
  // degenerate, it and the rest of the session are registered with this
  // wider crop (a depth camera's 3.5 m crop in a room can leave only the
  // floor and one wall; the far walls pin down the rest). The map keeps
  // points out to this range.
  double wide_max_range_m = 0.0;
  double voxel_size_m = 1.0;       // the local map's voxel
  double map_sample_factor = 0.5;  // the map takes the scan at voxel * this
  // ICP registers the scan at voxel * this. KISS-ICP's 1.5 leaves ~1900
  // points of a KITTI scan and ~600 of an HDL-32 one; 0.75 keeps 2.3-2.5 times
  // as many, which lowered the errors on the real data (bench_odometry:
  // KITTI 94->95 1.43 -> 0.84 cm, Ouster 20..29 0.223 -> 0.105 deg) for a
  // few ms more per frame.
  double source_sample_factor = 0.75;
  // > 0: when the session's first usable scan leaves fewer points than this
  // to register, the session registers on a finer grid: the source factor
  // comes down to the map's, then the voxel shrinks (down to a quarter),
  // until the scan keeps this many. Sparse sensors need it: at the default
  // grid a 32-beam HDL-32E scan keeps ~1400 points and its registration
  // over-rotates (the real hdl32 pair's yaw -0.95 deg against the references'
  // -0.62 / -0.70, about the same whichever way the grid cuts the scene;
  // bench_odometry --turns). The error falls steadily with more points
  // registered, while a denser map alone does not change it.
  // A 64-beam KITTI scan keeps ~4700, a 128-beam Ouster one ~2200; the
  // spinning profile asks for 4500, so a KITTI scan keeps the 1 m grid
  // (and its speed) and the others get ~5000 (docs/odometry-real-data.md).
  std::size_t min_source_points = 0;
  DeskewConfig deskew;
  // Registration deskews again (and refines) when the motion it found moves
  // a point 30 m away by more than this over the sweep, compared with the
  // predicted motion the scan was first deskewed with.
  double redeskew_threshold_m = 0.01;

  // Normals of the points the map takes.
  NormalMethod normals = NormalMethod::kRangeImage;
  RangeImageConfig range_image;
  RangeNormalConfig range_normals;
  KnnNormalConfig knn_normals;

  // Local map (its voxel size is voxel_size_m).
  int max_points_per_voxel = 10;
  std::size_t max_voxels = 400000;
  int map_max_age_frames = 0;  // > 0: sub-map of the last N map updates (solid-state)
  // > 0: a frame updates the map only once the sensor has moved this far
  // (or turned this much) since the last frame that did; the frames between
  // register against an unchanged map, so their errors do not pile up in it.
  // Set both: with only the distance, turning on the spot adds nothing new.
  double map_update_distance_m = 0.0;
  double map_update_angle_deg = 0.0;

  // Registration.
  Association association = Association::kNearestNeighbor;
  IcpConfig icp;
  double initial_threshold_m = 2.0;  // correspondence sigma before any motion was seen
  double min_motion_m = 0.1;         // deviations below this do not shape the threshold
  double min_threshold_m = 0.0;      // floor of the correspondence sigma
  // Motion prior. > 0: the constant-velocity prediction is fused into ICP
  // as a Gaussian (IcpConfig, PosePrior) whose sigma is what this much
  // random acceleration (m/s^2; angular, rad/s^2) does to a constant-
  // velocity prediction over the scan's time step: sigma = a * dt * (dt +
  // dt_prev) / 2 (the velocity was measured half a previous step back). A
  // direction the scan barely sees (a corridor's axis) then keeps the
  // predicted motion instead of sliding, and one it sees well is left to
  // the scan. Needs timestamps; not used with a caller's prior.
  double prediction_acceleration_sigma = 0.0;
  double prediction_angular_acceleration_sigma = 0.0;

  // Failure handling.
  std::size_t min_points = 100;         // valid points a scan needs to be registered
  double min_inlier_ratio = 0.25;       // below: the registration failed
  bool global_init_on_failure = false;  // FPFH + RANSAC + SVD when ICP from the prior fails
  // ICP from the prior counts as failed for global initialisation below
  // this inlier ratio (the better of the two results is kept).
  double global_init_below_inlier_ratio = 0.6;
  double global_init_voxel_m = 0.0;  // its voxel; 0: 3 x voxel_size_m
  // > 0: after this many registrations in a row failed (rejected scans
  // neither count nor break the run; the sensor was
  // carried somewhere the map does not reach, the scene changed), the map
  // starts again from the scan at its dead-reckoned pose, so the session
  // does not stay lost. The poses go on from there (flagged map_restarted);
  // what the jump cost is not measured.
  int restart_map_after_failures = 10;

  // Self-assessment and recovery (odometry/frame_check.hpp). Every
  // registration is scored by the share of its points that lie on a map
  // surface within the session's residual noise (3 robust sigmas of the
  // accepted frames' residuals) and by the sigma of its residuals, and
  // judged against the median of the session's last accepted frames: a
  // share below check_min_share_ratio of it fails (the frame slid); a sigma
  // above check_max_sigma_ratio times it is suspect. Nothing on the sensor
  // or the scene is fixed here: both references are the session's own.
  // A failing or suspect frame, or one whose step deviates from the prediction by more
  // than check_step_sigmas adaptive-threshold sigmas, is registered again
  // from other starts (no motion, half and twice the predicted step, then
  // global registration against the previous frame and FPFH against the
  // map) and the best-fitting pose kept (kRecovered when it passes); one
  // that still fails is flagged kSlid: reported as not registered, not put
  // into the map, nor taken as a measured step: the constant-velocity model
  // goes on from the last step that was (one bad step does not poison the
  // next; a recovered one replaces the prediction it corrected).
  bool self_check = true;
  bool recovery = true;
  bool recovery_global = true;  // the global starts (link3d / bev / fpfh, FPFH vs the map)
  double check_min_share_ratio = 0.7;
  double check_max_sigma_ratio = 2.0;
  double check_step_sigmas = 3.0;
  // Accepted frames before the relative checks apply: one (the second
  // frame of a session), since a slide in the first frames poisons the map
  // the rest of the session registers against (Ouster 40-79 at a third of
  // its rate slid on its fourth frame).
  std::size_t check_min_history = 1;

  // Keyframes.
  double keyframe_distance_m = 1.0;
  double keyframe_angle_deg = 10.0;
  int keyframe_max_frames = 0;  // > 0: at least every N frames

  // Rotating 64/128-beam (or 16/32) LiDAR, KITTI-like defaults.
  static OdometryConfig spinning();
  // Hand-held depth cameras / solid-state LiDAR (the L515 thesis): range
  // crop 3.5 m (widened when degenerate), 3 cm voxels, deskew from per-point
  // time, the thesis' 3-frame sub-maps, the constant-velocity prediction
  // fused into ICP as a prior (hand-held acceleration noise), FPFH + RANSAC
  // initialisation when the motion prior fails.
  static OdometryConfig solid_state();
};

// Profile by name ("spinning", "solid-state"); nullopt for anything else.
std::optional<OdometryConfig> config_for_profile(const std::string& name);

}  // namespace waymark::odometry
