#pragma once
// LiDAR-inertial odometry: the LiDAR odometry (odometry.hpp) with an IMU's
// samples between scans. Per scan:
//
//   1. the samples since the last scan are checked (NaN/Inf, stamps that
//      repeat or go back, gaps, saturation); any problem flags the frame and
//      it runs on the LiDAR alone, the filter restarting from its pose;
//   2. the error-state filter (imu_filter.hpp) integrates them to the scan's
//      time: the predicted LiDAR pose and its 6x6 covariance are the scan's
//      prior, fused into every ICP step (and the frame motion the points
//      are deskewed by, when the scan has per-point times);
//   3. the registration updates the filter: pose, velocity, gyro and
//      accelerometer biases and gravity's direction.
//
// The first init_frames scans run on the LiDAR alone; then gravity comes
// from the mean specific force over them against the LiDAR's own motion,
// the gyro bias from the gyro against the LiDAR's rotation rate (both hold
// standing still or moving), the velocity from the last LiDAR steps.
//
//   LidarInertialOdometry lio(OdometryConfig::solid_state(), calib);
//   lio.add_samples(imu);            // any time, in order; IMU clock
//   const LioFrameResult r = lio.register_scan(scan);
//
// Without samples this is the LiDAR odometry (every frame flagged
// imu_missing once the filter would have needed them).
#include <cstdint>
#include <deque>
#include <optional>
#include <string>
#include <vector>

#include "cloud/imu_file.hpp"
#include "odometry/imu_filter.hpp"
#include "odometry/odometry.hpp"

namespace waymark::odometry {

// Per-frame IMU flags (LioFrameResult::imu_flags).
enum ImuFlag : std::uint32_t {
  kImuUsed = 1u << 0,          // the IMU's prediction was the scan's prior
  kImuInitialising = 1u << 1,  // before the filter started: LiDAR alone
  kImuMissing = 1u << 2,       // no sample since the last scan
  kImuGap = 1u << 3,           // samples further apart than max_gap_s
  kImuBadTimestamp = 1u << 4,  // a stamp repeated or went back
  kImuInvalid = 1u << 5,       // NaN or infinite values
  kImuSaturated = 1u << 6,     // an axis at its range
  kImuStill = 1u << 7,         // the filter started standing still (gyro bias from the mean)
};
std::vector<std::string> imu_flag_names(std::uint32_t flags);
constexpr std::uint32_t kImuBadData =
    kImuMissing | kImuGap | kImuBadTimestamp | kImuInvalid | kImuSaturated;

struct ImuOdometryConfig {
  int init_frames = 10;
  // The start window also gives the gyro bias (gyro against the LiDAR's
  // rotation rate); off: the filter starts from zero and must find it.
  bool estimate_start_gyro_bias = true;  // registered LiDAR-only frames before the filter starts
  double max_gap_s = 0.02;               // longer between samples (or to the scan): a gap
  // The scan's information is trusted at this share in the filter's update,
  // and the prior handed to ICP is widened by its inverse: the point-to-plane
  // Hessian counts every point as independent, which neighbouring points
  // sharing map and normal errors are not. The two are NOT one weighing: ICP
  // sees the scan at 1/s of its information against the prediction, the
  // update at s, a factor 1/s^2 apart. Both consistent choices were measured
  // (bench_lio, l515 walks, 900 frames, seeds 1-3; ATE with the IMU, now
  // 6.4 / 4.2 / 4.4 cm): prior s*A gives 61.8 m / 17.7 m / 34.3 m, update
  // H/s gives 17.8 cm / 23.6 cm / 109 m. The prediction's covariance and the
  // scan's information are not calibrated enough for either (issue 19).
  double scan_information_scale = 0.05;
  double noise_inflation = 2.0;  // ImuNoise::inflation
  // The correspondence gate's sigma is kept at least this many map voxels
  // (OdometryConfig::min_threshold_m): see with_gate_floor in the .cpp.
  double gate_floor_voxels = 1.0;
  // Initial standard deviations of the filter.
  double initial_gyro_bias_sigma = 0.01;   // rad/s
  double initial_accel_bias_sigma = 0.15;  // m/s^2
  double initial_gravity_sigma = 0.03;     // rad
  double initial_velocity_sigma = 0.05;    // m/s
  // Standing still: every gyro sample below this rate and the LiDAR moved
  // less than still_motion_m over the window.
  double still_gyro_radps = 0.05;
  double still_motion_m = 0.01;
};

struct LioFrameResult {
  FrameResult frame;
  std::uint32_t imu_flags = 0;
  std::size_t imu_samples = 0;  // samples since the last scan
  std::string imu_problem;      // why the IMU was not used (bad data); empty otherwise
  double imu_cpu_ms = 0.0;      // checks, propagation and update (thread CPU)
  // With the IMU used: ImuFilter::last_prediction_chi2 of this frame's update.
  double prediction_chi2 = 0.0;
  // The instant (LiDAR clock) the pose was solved and predicted for, and,
  // with the IMU used, its prediction there (world_T_lidar, the odometry's
  // internal convention: Odometry::pose()).
  double solve_time = 0.0;
  Pose imu_prediction = Pose::Identity();
  bool has(ImuFlag f) const { return (imu_flags & f) != 0; }
};

class LidarInertialOdometry {
 public:
  LidarInertialOdometry(const OdometryConfig& config, const io::ImuCalib& calib,
                        const ImuOdometryConfig& imu_config = {});

  // Queues samples (IMU clock, as in imu.txt). Those before the last scan
  // already registered are dropped.
  void add_samples(const std::vector<io::ImuSample>& samples);
  // Registers the scan (its timestamp on the LiDAR clock) with the samples
  // queued up to its time. `lidar_prior` serves only a frame the IMU does
  // not (before the filter starts, bad IMU data): a resumed session's first
  // scans start from the motion it had.
  LioFrameResult register_scan(const PointCloud& scan,
                               const std::optional<PosePrior>& lidar_prior = std::nullopt);

  const ImuFilter& filter() const { return filter_; }
  const Odometry& odometry() const { return odometry_; }
  const io::ImuCalib& calib() const { return calib_; }

 private:
  struct Timed {
    double time;  // the solve instant (LiDAR clock)
    Pose pose;    // world_T_lidar there, the odometry's internal convention
  };
  std::vector<io::ImuSample> take_samples(double until);
  std::uint32_t check_samples(const std::vector<io::ImuSample>& samples, double from, double until,
                              std::string& problem) const;
  void try_start(const FrameResult& frame);
  void restart_after_lidar_frame(const FrameResult& frame, double at_solve);

  OdometryConfig config_;
  io::ImuCalib calib_;
  ImuOdometryConfig imu_config_;
  Odometry odometry_;
  ImuFilter filter_;
  std::deque<io::ImuSample> queue_;  // LiDAR clock
  bool have_last_sample_ = false;
  io::ImuSample last_sample_;  // held until the next one
  bool have_scan_time_ = false;
  double last_scan_time_ = 0.0;
  // Before the filter starts: the registered frames and the samples over them.
  std::vector<Timed> init_poses_;
  std::vector<io::ImuSample> init_samples_;
  bool started_still_ = false;
  std::vector<Timed> recent_;  // last two registered frames (velocity after a LiDAR-only frame)
};

}  // namespace waymark::odometry
