#pragma once
// Per-session LiDAR odometry: scans in, one pose and a keyframe decision per
// scan out.
//
//   Odometry odometry(OdometryConfig::spinning());
//   for (const PointCloud& scan : session) {
//     const FrameResult r = odometry.register_scan(scan);   // or (scan, prior)
//     if (r.failed()) log(r.error);   // the session goes on
//     use(r.pose, r.keyframe, r.flags);
//   }
//
// Per scan: validate, crop by range, voxel-downsample twice (a finer set for
// the map, a coarser one to register), deskew, predict by constant velocity
// (or take the caller's prior), point-to-plane ICP against the local map with
// an adaptive correspondence threshold, degeneracy fallback, then range-image
// normals for the points the map takes and the map update. Poses are
// world_T_sensor with the first scan's sensor frame as the world.
#include <Eigen/Core>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "cloud/point_cloud.hpp"
#include "odometry/adaptive_threshold.hpp"
#include "odometry/deskew.hpp"
#include "odometry/local_map.hpp"
#include "odometry/normals.hpp"
#include "odometry/range_image.hpp"
#include "odometry/registration.hpp"
#include "odometry/se3.hpp"
#include "odometry/voxel_hash.hpp"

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

// Per-frame flags (bits of FrameResult::flags).
enum FrameFlag : std::uint32_t {
  kFirstFrame = 1u << 0,          // started the map; pose is the initial value
  kUsedPrior = 1u << 1,           // the caller's pose prior was the initial value
  kDegenerate = 1u << 2,          // weak directions kept the prior / prediction
  kRegistrationFailed = 1u << 3,  // ICP found no consistent alignment; pose = initial value
  kRejected = 1u << 4,            // the scan was not usable (see error); pose = prediction
  kNotConverged = 1u << 5,        // ICP hit its iteration limit
  kDeskewed = 1u << 6,
  kGlobalInit = 1u << 7,     // FPFH + RANSAC found the initial value
  kSensorChanged = 1u << 8,  // fields or field of view differ from the session's first scan
  kInvalidPoints = 1u << 9,  // NaN / Inf points were skipped
  kBadTimestamp = 1u << 10,  // timestamp does not advance
  kWideRange = 1u << 11,     // registered with wide_max_range_m (the crop was degenerate)
  kMapRestarted = 1u << 12,  // registration kept failing: the map starts again from this scan
};

// Names of the flags set in `flags`, e.g. {"degenerate", "deskewed"}.
std::vector<std::string> flag_names(std::uint32_t flags);

struct FrameTimings {
  double preprocess_ms = 0.0;
  double registration_ms = 0.0;
  double map_update_ms = 0.0;
  double total_ms = 0.0;
  double cpu_ms = 0.0;  // CPU time of the calling thread: the cost on one core, whatever the load
};

struct FrameResult {
  std::size_t index = 0;
  double timestamp = 0.0;
  Pose pose = Pose::Identity();  // world_T_sensor
  bool keyframe = false;
  std::uint32_t flags = 0;
  std::string error;  // why the frame failed or was rejected; empty otherwise

  std::size_t input_points = 0;
  std::size_t valid_points = 0;
  std::size_t source_points = 0;
  std::size_t map_points = 0;
  int iterations = 0;
  std::size_t correspondences = 0;
  double inlier_ratio = 0.0;
  double rmse_m = 0.0;
  double threshold_m = 0.0;  // correspondence distance used
  Vector6d information = Vector6d::Zero();
  FrameTimings ms;

  bool has(FrameFlag f) const { return (flags & f) != 0; }
  // Rejected, or registration failed: the pose is only a prediction.
  bool failed() const { return (flags & (kRejected | kRegistrationFailed)) != 0; }
};

class Odometry {
 public:
  explicit Odometry(const OdometryConfig& config = OdometryConfig::spinning());

  // Registers one scan (sensor frame). `prior`, when given, is the scan's
  // world_T_sensor from another source (GNSS/INS, wheel odometry) and is
  // used as the initial value instead of the constant-velocity prediction.
  // Never throws for bad scan content: problems become flags and `error`.
  FrameResult register_scan(const PointCloud& scan,
                            const std::optional<Pose>& prior = std::nullopt);
  // As above, with the prior's uncertainty: prior.pose (world_T_sensor, the
  // reported convention) is the initial value and, when its sigmas are
  // positive, is fused into every ICP step like the motion prior (in place
  // of it), so directions the scan barely sees stay near the prior while
  // those it sees well follow the scan; no FPFH jump is tried away from it.
  // Zero sigmas: the initial value only.
  FrameResult register_scan(const PointCloud& scan, const PosePrior& prior);

  const OdometryConfig& config() const { return config_; }
  const LocalMap& local_map() const { return map_; }
  // The last pose at the solve fraction (deskew.register_at), internal.
  const Pose& pose() const { return last_pose_; }
  std::size_t frames() const { return frame_count_; }
  void reset();

 private:
  struct Prepared;

  FrameResult register_impl(const PointCloud& scan, const PosePrior* caller_prior);
  bool check_timestamp(const PointCloud& scan, FrameResult& out);
  void sample(Prepared& prepared);
  void fit_grid_to_scan(Prepared& prepared);
  bool prepare(const PointCloud& scan, const Pose& initial, double max_range_m, Prepared& prepared,
               FrameResult& out);
  void register_wide(const PointCloud& scan, const Pose& initial, const PosePrior* motion_prior,
                     Prepared& prepared, FrameResult& out);
  std::optional<PosePrior> motion_prior(const PointCloud& scan, const Pose& predicted) const;
  Pose predict(const PointCloud& scan) const;
  double sweep_ratio(const PointCloud& scan, const Prepared& prepared) const;
  void deskew(Prepared& prepared, const Pose& frame_motion) const;
  void register_frame(Prepared& prepared, const Pose& initial, const PosePrior* motion_prior,
                      FrameResult& out);
  bool map_wants_update(const Pose& pose) const;
  void restart_map(Prepared& prepared, const Pose& pose, FrameResult& out);
  void widen_first_frame_if_degenerate(const PointCloud& scan, const Pose& pose, Prepared& prepared,
                                       FrameResult& out);
  void update_map(Prepared& prepared, const Pose& pose);
  void redeskew_first_frame(const Pose& frame_motion);
  void check_sensor(const PointCloud& scan, const Prepared& prepared, FrameResult& out);
  bool is_keyframe(const Pose& pose);
  void advance(const Pose& pose, const PointCloud& scan, bool measured);
  double solve_fraction() const;
  // The internal pose (at the solve fraction, in the frame of the first
  // scan at that fraction) as reported: at deskew.reference, in the frame of
  // the first scan at deskew.reference.
  Pose reported(const Pose& solved, const Pose& frame_motion, double sweep_ratio) const;
  // A caller's prior (reported convention) as the internal initial value.
  Pose internal_from_reported(const Pose& at_reference) const;
  void set_report_origin(const Pose& frame_motion, double sweep_ratio);

  OdometryConfig requested_;  // as given; config_ may hold a finer grid (min_source_points)
  OdometryConfig config_;
  bool grid_fixed_ = false;  // the session's grid is chosen (first usable scan)
  LocalMap map_;
  AdaptiveThreshold threshold_;
  VoxelIndexTable scratch_table_;
  RangeImage image_;

  std::size_t frame_count_ = 0;
  Pose last_pose_ = Pose::Identity();
  Pose last_motion_ = Pose::Identity();  // last_pose of the previous frame ^-1 * last_pose
  Pose last_map_update_pose_ = Pose::Identity();
  double last_timestamp_ = 0.0;
  double last_interval_s_ = 0.0;  // timestamp step of the last measured motion
  std::uint32_t map_stamp_ = 0;
  int failures_in_a_row_ = 0;
  bool have_timestamp_ = false;
  bool have_pose_ = false;
  bool map_needs_update_ = false;  // the next registered frame updates the map whatever it moved
  bool wide_ = false;              // a frame was degenerate within the crop: use wide_max_range_m

  // World of the reported poses: the first scan at deskew.reference, found
  // from the first measured motion when the solve fraction differs.
  Pose report_origin_ = Pose::Identity();
  Pose report_origin_inverse_ = Pose::Identity();
  bool report_origin_set_ = false;

  Pose last_keyframe_pose_ = Pose::Identity();
  int frames_since_keyframe_ = 0;
  bool have_keyframe_ = false;

  // The first scan goes into the map before any motion is known to deskew
  // it; its map points are kept (sensor frame, with their sweep fractions)
  // until the second scan gives the motion, then re-inserted deskewed.
  struct PendingFirstFrame {
    std::vector<Eigen::Vector3f> points;
    std::vector<Eigen::Vector3f> normals;
    std::vector<float> fractions;
    double sweep_ratio = 1.0;
    Pose pose = Pose::Identity();
  };
  std::optional<PendingFirstFrame> pending_first_;

  std::uint32_t session_fields_ = 0;
  float session_fov_rad_ = 0.0f;
  bool have_session_sensor_ = false;
};

}  // namespace waymark::odometry
