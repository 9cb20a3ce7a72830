#include "odometry/imu_odometry.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <limits>
#include <utility>

namespace waymark::odometry {

namespace {

double cpu_ms() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}

std::string at_time(double t) {
  char buffer[48];
  std::snprintf(buffer, sizeof buffer, "t=%.6f s", t);
  return buffer;
}

ImuNoise noise_from(const io::ImuCalib& calib, double inflation) {
  ImuNoise n;
  n.accel_noise_density = calib.accel_noise_density;
  n.gyro_noise_density = calib.gyro_noise_density;
  n.accel_random_walk = calib.accel_random_walk;
  n.gyro_random_walk = calib.gyro_random_walk;
  n.inflation = inflation;
  return n;
}

// The fraction of the sweep the odometry solves its pose at (report_frame.cpp).
double solve_fraction(const DeskewConfig& deskew) {
  return deskew.register_at >= 0.0 ? deskew.register_at : deskew.reference;
}

// The time (LiDAR clock) of the pose the odometry solves for this scan: its
// sweep's solve fraction, from per-point times (scan-relative ones also give
// where the sweep starts), from the frame interval for an azimuth sweep, and
// the scan's time when there is nothing to deskew by.
double solve_time(const PointCloud& scan, const DeskewConfig& deskew, double interval_s) {
  const double fraction = solve_fraction(deskew);
  if (!(fraction > 0.0) || deskew.mode == DeskewMode::kOff) return scan.timestamp;
  if (scan.has_time() && scan.time.size() == scan.size()) {
    double first = std::numeric_limits<double>::infinity();
    double last = -first;
    for (const double t : scan.time) {
      if (!std::isfinite(t)) continue;
      first = std::min(first, t);
      last = std::max(last, t);
    }
    if (!(last > first)) return scan.timestamp;
    const double start = std::abs(first) < 1.0 ? first : 0.0;  // scan-relative times
    return scan.timestamp + start + fraction * (last - first);
  }
  if (deskew.mode == DeskewMode::kAzimuth && interval_s > 0.0)
    return scan.timestamp + fraction * deskew.sweep_fraction * interval_s;
  return scan.timestamp;
}

bool saturated(const Eigen::Vector3d& v, double range) {
  return range > 0.0 && v.cwiseAbs().maxCoeff() >= 0.999 * range;
}

// The correspondence gate's sigma learns from the prediction error
// (adaptive_threshold.hpp), and the robust kernel is a third of it. An IMU
// predicts a walk to about half a millimetre a frame, where constant velocity
// is off by a few: the gate then shrank to 6-7 cm and the kernel to 1 cm,
// down-weighting the residuals that the scan's own noise and the map's point
// spacing give, and the registration got worse for the better prediction
// (simulated l515 walks, seeds 11-12, 120 frames: ATE 0.38 / 0.51 cm against
// 0.33 / 0.42 cm with the floor at one voxel). The floor keeps the gate at
// what the map's geometry needs, however good the prediction is.
OdometryConfig with_gate_floor(OdometryConfig config, const ImuOdometryConfig& imu) {
  config.min_threshold_m =
      std::max(config.min_threshold_m, imu.gate_floor_voxels * config.voxel_size_m);
  return config;
}

}  // namespace

std::vector<std::string> imu_flag_names(std::uint32_t flags) {
  static const std::pair<ImuFlag, const char*> kNames[] = {
      {kImuUsed, "imu_used"},
      {kImuInitialising, "imu_initialising"},
      {kImuMissing, "imu_missing"},
      {kImuGap, "imu_gap"},
      {kImuBadTimestamp, "imu_bad_timestamp"},
      {kImuInvalid, "imu_invalid"},
      {kImuSaturated, "imu_saturated"},
      {kImuStill, "imu_still_start"},
  };
  std::vector<std::string> names;
  for (const auto& [flag, name] : kNames) {
    if (flags & flag) names.emplace_back(name);
  }
  return names;
}

LidarInertialOdometry::LidarInertialOdometry(const OdometryConfig& config,
                                             const io::ImuCalib& calib,
                                             const ImuOdometryConfig& imu_config)
    : config_(config),
      calib_(calib),
      imu_config_(imu_config),
      odometry_(with_gate_floor(config, imu_config)),
      filter_(noise_from(calib, imu_config.noise_inflation), calib.lidar_from_imu) {}

void LidarInertialOdometry::add_samples(const std::vector<io::ImuSample>& samples) {
  for (io::ImuSample s : samples) {
    s.t -= calib_.time_offset_s;  // onto the LiDAR clock
    queue_.push_back(s);
  }
}

std::vector<io::ImuSample> LidarInertialOdometry::take_samples(double until) {
  std::vector<io::ImuSample> taken;
  // In arrival order: a stamp gone back (or NaN) is taken with its
  // neighbours and judged by check_samples, not reordered.
  while (!queue_.empty() && !(queue_.front().t >= until)) {
    taken.push_back(queue_.front());
    queue_.pop_front();
  }
  return taken;
}

std::uint32_t LidarInertialOdometry::check_samples(const std::vector<io::ImuSample>& samples,
                                                   double from, double until,
                                                   std::string& problem) const {
  std::uint32_t flags = 0;
  const auto note = [&](ImuFlag flag, const std::string& what) {
    if (problem.empty()) problem = what;
    flags |= flag;
  };
  if (samples.empty()) {
    note(kImuMissing, "no IMU sample between " + at_time(from) + " and " + at_time(until));
    return flags;
  }
  const double gap = imu_config_.max_gap_s;
  double previous = have_last_sample_ ? last_sample_.t : from;
  for (const io::ImuSample& s : samples) {
    if (!std::isfinite(s.t) || !s.accel.allFinite() || !s.gyro.allFinite()) {
      note(kImuInvalid, "IMU sample at " + at_time(s.t) + " is not finite");
      continue;
    }
    if (saturated(s.accel, calib_.accel_range_mps2) || saturated(s.gyro, calib_.gyro_range_radps)) {
      note(kImuSaturated, "IMU sample at " + at_time(s.t) + " is at its range");
    }
    if (have_last_sample_ || &s != &samples.front()) {
      if (!(s.t > previous)) {
        note(kImuBadTimestamp,
             "IMU stamp " + at_time(s.t) + " does not advance past " + at_time(previous));
        continue;
      }
    }
    if (s.t - previous > gap) {
      note(kImuGap, "IMU gap of " + std::to_string(s.t - previous) + " s before " + at_time(s.t));
    }
    previous = s.t;
  }
  if (until - previous > gap) {
    note(kImuGap, "IMU gap of " + std::to_string(until - previous) + " s before the scan at " +
                      at_time(until));
  }
  return flags;
}

LioFrameResult LidarInertialOdometry::register_scan(const PointCloud& scan,
                                                    const std::optional<PosePrior>& lidar_prior) {
  const auto lidar_alone = [&] {
    return lidar_prior ? odometry_.register_scan(scan, *lidar_prior)
                       : odometry_.register_scan(scan);
  };
  LioFrameResult out;
  const double cpu_start = cpu_ms();
  const double time = scan.timestamp;
  // The filter predicts and is updated at the instant the odometry solves
  // the pose for (mid-sweep for the solid-state profile), in its internal
  // convention: no constant-velocity shift between the two.
  const double interval = have_scan_time_ ? time - last_scan_time_ : 0.0;
  const double at_solve = solve_time(scan, config_.deskew, interval);
  std::vector<io::ImuSample> samples = take_samples(time);
  out.imu_samples = samples.size();
  const double from = have_scan_time_ ? last_scan_time_ : time;
  std::uint32_t flags = 0;
  if (have_scan_time_ && std::isfinite(time) && time > last_scan_time_) {
    flags = check_samples(samples, from, time, out.imu_problem);
  } else if (have_scan_time_) {
    flags = kImuBadTimestamp;  // the scan's own time: the odometry flags it
    out.imu_problem = "the scan's time does not advance";
  }
  const bool bad = (flags & kImuBadData) != 0;
  double imu_cpu = cpu_ms() - cpu_start;

  if (!filter_.started()) {
    flags |= kImuInitialising;
    out.frame = lidar_alone();
    const double after = cpu_ms();
    if (bad || out.frame.failed()) {
      init_poses_.clear();  // the window must be contiguous and measured
      init_samples_.clear();
    } else {
      if (!init_poses_.empty())
        init_samples_.insert(init_samples_.end(), samples.begin(), samples.end());
      init_poses_.push_back({at_solve, odometry_.pose()});
      try_start(out.frame);
    }
    imu_cpu += cpu_ms() - after;
  } else if (bad) {
    out.frame = lidar_alone();
    const double after = cpu_ms();
    restart_after_lidar_frame(out.frame, at_solve);
    imu_cpu += cpu_ms() - after;
  } else {
    const double propagate_start = cpu_ms();
    std::vector<io::ImuSample> span;
    span.reserve(samples.size() + 1);
    if (have_last_sample_) span.push_back(last_sample_);
    span.insert(span.end(), samples.begin(), samples.end());
    filter_.propagate(span, at_solve);
    PosePrior prior;
    prior.pose = filter_.lidar_pose();
    out.imu_prediction = prior.pose;
    prior.full_covariance = true;
    prior.covariance = filter_.lidar_covariance() / imu_config_.scan_information_scale;
    imu_cpu += cpu_ms() - propagate_start;
    out.frame = odometry_.register_scan_at_solve(scan, prior);
    const double update_start = cpu_ms();
    flags |= kImuUsed;
    if (!out.frame.failed()) {
      if (out.frame.scan_information.isZero(0.0)) {
        filter_.update_pose(odometry_.pose(), 0.005, 0.002);
      } else {
        filter_.update(odometry_.pose(),
                       imu_config_.scan_information_scale * out.frame.scan_information);
      }
      out.prediction_chi2 = filter_.last_prediction_chi2();
    }
    imu_cpu += cpu_ms() - update_start;
  }
  if (started_still_) {
    flags |= kImuStill;
    started_still_ = false;
  }

  if (bad) {
    have_last_sample_ = false;
  } else if (!samples.empty()) {
    last_sample_ = samples.back();
    have_last_sample_ = true;
  }
  if (std::isfinite(time) && (!have_scan_time_ || time > last_scan_time_)) {
    last_scan_time_ = time;
    have_scan_time_ = true;
  }
  if (out.frame.registered()) {
    recent_.push_back({at_solve, odometry_.pose()});
    if (recent_.size() > 2) recent_.erase(recent_.begin());
  }
  out.imu_flags = flags;
  out.imu_cpu_ms = imu_cpu;
  out.solve_time = at_solve;
  return out;
}

void LidarInertialOdometry::restart_after_lidar_frame(const FrameResult& frame, double at_solve) {
  if (!frame.registered() || recent_.empty()) return;  // the prediction stands; next frame resumes
  const Timed& previous = recent_.back();
  const Pose& pose = odometry_.pose();
  const double dt = at_solve - previous.time;
  Eigen::Vector3d velocity = filter_.state().velocity;
  if (dt > 1e-3) velocity = (pose.translation() - previous.pose.translation()) / dt;
  filter_.reset_to(pose, velocity, at_solve);
}

void LidarInertialOdometry::try_start(const FrameResult& frame) {
  if (init_poses_.size() < static_cast<std::size_t>(std::max(imu_config_.init_frames, 3))) return;
  const std::size_t n = init_poses_.size();
  std::vector<Pose> imu(n);
  for (std::size_t i = 0; i < n; ++i) imu[i] = init_poses_[i].pose * calib_.lidar_from_imu;
  Eigen::Vector3d sum_world_force = Eigen::Vector3d::Zero();
  Eigen::Vector3d sum_gyro = Eigen::Vector3d::Zero(), sum_gyro_error = Eigen::Vector3d::Zero();
  double max_rate = 0.0;
  std::size_t count = 0, interval = 0;
  for (const io::ImuSample& s : init_samples_) {
    if (s.t < init_poses_.front().time || !(s.t < init_poses_.back().time)) continue;
    while (interval + 2 < n && s.t >= init_poses_[interval + 1].time) ++interval;
    const double t0 = init_poses_[interval].time, t1 = init_poses_[interval + 1].time;
    const double u = (s.t - t0) / (t1 - t0);
    const Eigen::Quaterniond q0(imu[interval].linear()), q1(imu[interval + 1].linear());
    const Eigen::Matrix3d r = q0.slerp(u, q1).toRotationMatrix();
    const Eigen::Vector3d lidar_rate =
        so3_log(imu[interval].linear().transpose() * imu[interval + 1].linear()) / (t1 - t0);
    sum_world_force += r * s.accel;
    sum_gyro += s.gyro;
    sum_gyro_error += s.gyro - lidar_rate;
    max_rate = std::max(max_rate, s.gyro.norm());
    ++count;
  }
  if (count < 10) return;  // too few samples over the window: wait for more frames
  const auto velocity = [&](std::size_t i) {
    return Eigen::Vector3d((imu[i + 1].translation() - imu[i].translation()) /
                           (init_poses_[i + 1].time - init_poses_[i].time));
  };
  const double mid_start = 0.5 * (init_poses_[0].time + init_poses_[1].time);
  const double mid_end = 0.5 * (init_poses_[n - 2].time + init_poses_[n - 1].time);
  const Eigen::Vector3d v_start = velocity(0), v_end = velocity(n - 2);
  const Eigen::Vector3d mean_accel = (v_end - v_start) / std::max(mid_end - mid_start, 1e-3);
  const double c = static_cast<double>(count);
  // f = R^T (a - g): g = a - mean(R f) over the window.
  Eigen::Vector3d gravity = mean_accel - sum_world_force / c;
  if (!(gravity.norm() > 1.0)) return;
  gravity = gravity.normalized() * 9.80665;
  const bool still =
      max_rate < imu_config_.still_gyro_radps &&
      (imu[n - 1].translation() - imu[0].translation()).norm() < imu_config_.still_motion_m;

  ImuState state;
  state.rotation = imu[n - 1].linear();
  state.position = imu[n - 1].translation();
  state.velocity = still
                       ? Eigen::Vector3d::Zero()
                       : Eigen::Vector3d(v_end + mean_accel * (init_poses_[n - 1].time - mid_end));
  state.gyro_bias = !imu_config_.estimate_start_gyro_bias ? Eigen::Vector3d::Zero()
                    : still                               ? Eigen::Vector3d(sum_gyro / c)
                                                          : Eigen::Vector3d(sum_gyro_error / c);
  state.gravity = gravity;
  state.time = init_poses_[n - 1].time;
  filter_.start(state, 0.002, 0.002, still ? 0.01 : imu_config_.initial_velocity_sigma,
                imu_config_.initial_gyro_bias_sigma, imu_config_.initial_accel_bias_sigma,
                imu_config_.initial_gravity_sigma);
  started_still_ = still;
  (void)frame;
  init_poses_.clear();
  init_samples_.clear();
}

}  // namespace waymark::odometry
