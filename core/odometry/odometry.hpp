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
//
// This is the public header: the settings (odometry/config.hpp), the
// per-frame result and the session object. The pipeline itself lives in
// odometry/odometry_engine.hpp, which callers do not need.
#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "cloud/point_cloud.hpp"
#include "odometry/config.hpp"
#include "odometry/se3.hpp"

namespace waymark::odometry {

class LocalMap;
class OdometryEngine;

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
  // The registration failed its self-assessment (too few points with a
  // partner, residuals far above the session's noise, a step far outside
  // the motion model) and no recovery start passed it either: the pose is
  // the best found but not to be trusted, and the map did not take the scan.
  kSlid = 1u << 13,
  // The first registration failed its self-assessment and one from another
  // start (no motion, the previous step, global registration) passed it.
  kRecovered = 1u << 14,
};

// Names of the flags set in `flags`, e.g. {"degenerate", "deskewed"}.
std::vector<std::string> flag_names(std::uint32_t flags);

struct FrameTimings {
  double preprocess_ms = 0.0;
  double registration_ms = 0.0;
  double map_update_ms = 0.0;
  double recovery_ms = 0.0;      // re-registration from other starts (wall), 0 when none ran
  double recovery_cpu_ms = 0.0;  // the same, CPU time of the calling thread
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
  // With a fused prior (PosePrior with sigmas or a covariance): the scan's
  // own information about the pose, IcpResult::scan_information.
  Matrix6d scan_information = Matrix6d::Zero();
  // Self-assessment of the pose kept (frame_check.hpp): the share of the
  // registered points on a map surface within the session's noise, their
  // residual sigma, and the session's medians they were judged against.
  double fit_share = 0.0;
  double fit_sigma_m = 0.0;
  double session_fit_share = 0.0;
  double session_fit_sigma_m = 0.0;
  int recovery_starts = 0;  // registrations tried beyond the first (0: no recovery ran)
  FrameTimings ms;

  bool has(FrameFlag f) const { return (flags & f) != 0; }
  // Rejected, registration failed, or slid: the pose is not a registration
  // to rely on (a prediction, or the best of a failed search).
  bool failed() const { return (flags & (kRejected | kRegistrationFailed | kSlid)) != 0; }
  bool registered() const { return !failed(); }
};

class Odometry {
 public:
  explicit Odometry(const OdometryConfig& config = OdometryConfig::spinning());
  ~Odometry();
  Odometry(Odometry&&) noexcept;
  Odometry& operator=(Odometry&&) noexcept;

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
  // As above with prior.pose in the internal convention of pose(): at the
  // solve fraction (deskew.register_at) of this scan's sweep, in the
  // odometry's own world. A predictor that knows the motion within the
  // sweep (the IMU) gives the pose there itself instead of having it moved
  // from the reference along the last frame's motion.
  FrameResult register_scan_at_solve(const PointCloud& scan, const PosePrior& prior);

  // The session's settings (min_source_points may have refined the grid).
  const OdometryConfig& config() const;
  const LocalMap& local_map() const;
  // The last pose at the solve fraction (deskew.register_at), internal.
  const Pose& pose() const;
  std::size_t frames() const;
  void reset();

 private:
  std::unique_ptr<OdometryEngine> engine_;
};

}  // namespace waymark::odometry
