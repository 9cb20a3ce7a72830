// The simulated IMU, its files, and the LiDAR-inertial odometry on the
// simulated hand-held l515 walk (odometry/imu_odometry.hpp).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "cloud/imu_file.hpp"
#include "common/error.hpp"
#include "eval/metrics.hpp"
#include "odometry/imu_odometry.hpp"
#include "sim/imu.hpp"
#include "sim/simulator.hpp"

namespace waymark {
namespace {

using odometry::Pose;

sim::SimConfig walk_config(std::uint64_t seed, long frames) {
  sim::SimConfig c;
  c.scene = "indoor";
  c.sensor = "l515";
  c.trajectory = "random";
  c.length_m = 80.0;
  c.seed = seed;
  c.max_frames = frames;
  c.imu_rate_hz = 200.0;
  return c;
}

// Noise-free samples integrated from the truth's state come back to the
// truth: the samples are the trajectory's own motion, lever arm, clock
// offset and gravity included.
TEST(ImuSim, NoiseFreeSamplesIntegrateBackToTheTruth) {
  sim::SimConfig config = walk_config(3, 10);
  config.imu_model.noise = false;
  const sim::Simulation sim(config);
  const io::ImuCalib calib = sim.imu_calib();
  const double t0 = sim.frame_time(0) + 1.0, t1 = t0 + 3.0;
  const auto imu_pose = [&](double t) { return sim.trajectory().at(t) * calib.lidar_from_imu; };

  odometry::ImuFilter filter({}, calib.lidar_from_imu);
  odometry::ImuState start;
  start.rotation = imu_pose(t0).linear();
  start.position = imu_pose(t0).translation();
  const double h = 1.0 / config.imu_rate_hz;
  start.velocity = (imu_pose(t0 + h).translation() - imu_pose(t0 - h).translation()) / (2 * h);
  start.gravity = Eigen::Vector3d(0, 0, -sim::kGravity);
  start.time = t0;
  filter.start(start, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01);
  std::vector<io::ImuSample> samples = sim.imu_between(t0 - h, t1);
  ASSERT_GT(samples.size(), 550u);
  for (io::ImuSample& s : samples) s.t -= calib.time_offset_s;
  filter.propagate(samples, t1);

  const Pose lidar = filter.lidar_pose();
  const Pose truth = sim.trajectory().at(t1);
  EXPECT_LT((lidar.translation() - truth.translation()).norm(), 0.02);  // 3 s of a 1.2 m/s walk
  EXPECT_LT(Eigen::AngleAxisd(lidar.linear().transpose() * truth.linear()).angle(), 1e-3);
  // And the truth has a walk's motion in it (a still IMU would pass the above trivially).
  EXPECT_GT((truth.translation() - sim.trajectory().at(t0).translation()).norm(), 2.0);
}

TEST(ImuFile, WhatIsWrittenParsesBackAndBadLinesAreNamed) {
  sim::SimConfig config = walk_config(2, 5);
  const sim::Simulation sim(config);
  const std::vector<io::ImuSample> samples = sim.imu_between(0.0, 0.2);
  ASSERT_EQ(samples.size(), 40u);
  const auto back = io::parse_imu_samples(io::format_imu_samples(samples), "imu.txt");
  ASSERT_EQ(back.size(), samples.size());
  EXPECT_EQ(back[7].t, samples[7].t);
  EXPECT_NEAR(back[7].gyro.y(), samples[7].gyro.y(), 1e-8);
  const io::ImuCalib calib = io::parse_imu_calib(io::format_imu_calib(sim.imu_calib()), "c");
  EXPECT_TRUE(calib.lidar_from_imu.isApprox(sim.imu_calib().lidar_from_imu, 1e-12));
  EXPECT_EQ(calib.time_offset_s, sim.imu_calib().time_offset_s);

  const auto message = [](const std::string& text, bool calib_file) {
    try {
      if (calib_file) {
        io::parse_imu_calib(text, "imu_calib.txt");
      } else {
        io::parse_imu_samples(text, "imu.txt");
      }
    } catch (const InputError& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_EQ(message("0 0 0 9.8 0 0 0\n# c\n0.1 0 0 9.8 0 zero 0\n", false),
            "imu.txt: line 3: 'zero' is not an angular rate in rad/s");
  EXPECT_EQ(message("0 0 0 9.8 0 0\n", false),
            "imu.txt: line 1: 6 values, expected 7: t ax ay az gx gy gz");
  // NaN is data, not syntax: the odometry flags it per frame.
  EXPECT_EQ(message("0 nan 0 9.8 0 0 0\n", false), "accepted");
  EXPECT_EQ(message("rate_hz 200\n", true),
            "imu_calib.txt: no T_lidar_imu line (the IMU's pose in the LiDAR frame)");
  EXPECT_EQ(message("T_lidar_imu 2 0 0 0 0 1 0 0 0 0 1 0\n", true),
            "imu_calib.txt: line 1: T_lidar_imu's rotation is not a rotation");
  EXPECT_EQ(message("T_lidar_imu 1 0 0 0 0 1 0 0 0 0 1 0\nrate 5\n", true),
            "imu_calib.txt: line 2: unknown key 'rate'");
}

// A simulated walk kept in memory: scans with their times, the truth, and
// the IMU samples before each scan (since the previous one).
struct Walk {
  std::vector<PointCloud> scans;
  std::vector<Pose> truth;  // in the first scan's frame
  std::vector<std::vector<io::ImuSample>> imu;
  io::ImuCalib calib;
  sim::ImuTruth imu_truth;
};

Walk simulate_walk(const sim::SimConfig& config, std::size_t first, std::size_t count) {
  sim::Simulation sim(config);
  Walk walk;
  walk.calib = sim.imu_calib();
  walk.imu_truth = sim.imu_truth();
  Pose first_inverse = Pose::Identity();
  for (std::size_t i = first; i < first + count && i < sim.frame_count(); ++i) {
    sim::Scan scan = sim.frame(i);
    if (i == first) first_inverse = scan.pose.inverse();
    scan.cloud.timestamp = scan.time;
    walk.truth.push_back(first_inverse * scan.pose);
    walk.imu.push_back(i == first ? std::vector<io::ImuSample>{}
                                  : sim.imu_between(sim.frame_time(i - 1), sim.frame_time(i)));
    walk.scans.push_back(std::move(scan.cloud));
  }
  return walk;
}

struct WalkRun {
  double ate_m = 0.0;
  std::size_t failed = 0;
  std::vector<odometry::LioFrameResult> frames;
  odometry::ImuState final_state;
};

WalkRun run_lidar_only(const Walk& walk) {
  odometry::Odometry odometry(odometry::OdometryConfig::solid_state());
  WalkRun run;
  std::vector<Pose> estimate;
  for (const PointCloud& scan : walk.scans) {
    const odometry::FrameResult r = odometry.register_scan(scan);
    run.failed += r.failed() ? 1 : 0;
    estimate.push_back(r.pose);
  }
  run.ate_m = eval::absolute_trajectory_error(walk.truth, estimate).rmse_m;
  return run;
}

WalkRun run_inertial(const Walk& walk, const odometry::ImuOdometryConfig& imu_config = {}) {
  odometry::LidarInertialOdometry lio(odometry::OdometryConfig::solid_state(), walk.calib,
                                      imu_config);
  WalkRun run;
  std::vector<Pose> estimate;
  for (std::size_t i = 0; i < walk.scans.size(); ++i) {
    lio.add_samples(walk.imu[i]);
    run.frames.push_back(lio.register_scan(walk.scans[i]));
    run.failed += run.frames.back().frame.failed() ? 1 : 0;
    estimate.push_back(run.frames.back().frame.pose);
  }
  run.ate_m = eval::absolute_trajectory_error(walk.truth, estimate).rmse_m;
  run.final_state = lio.filter().state();
  return run;
}

// Seed 1, frames 1280-1479 (the corridor stretch of the odometry's note):
// along the axis only door jambs; the IMU carries the axis the scan barely sees.
TEST(LidarInertial, CorridorWalkBeatsTheLidarAlone) {
  const Walk walk = simulate_walk(walk_config(1, 1480), 1280, 200);
  ASSERT_EQ(walk.scans.size(), 200u);
  const WalkRun lidar = run_lidar_only(walk);
  const WalkRun inertial = run_inertial(walk);
  EXPECT_EQ(inertial.failed, 0u);
  std::size_t used = 0;
  for (const auto& f : inertial.frames) used += f.has(odometry::kImuUsed) ? 1 : 0;
  EXPECT_GE(used, 185u);
  std::printf("corridor ATE: LiDAR alone %.4f m, with the IMU %.4f m\n", lidar.ate_m,
              inertial.ate_m);
  // Measured (this build, load ~10): 6.36 cm alone, 5.43 cm with the IMU,
  // the first 10 frames of the fresh session being LiDAR-only while the
  // filter starts. The goal (1 cm) is not met; this holds the gain.
  EXPECT_LT(inertial.ate_m, 0.9 * lidar.ate_m);
}

// The filter starts with no gyro bias at all (not the one the start window
// gives) and no accelerometer bias, on a part whose biases are several
// times the simulated default: within 5 s both come near the truth.
TEST(LidarInertial, WrongInitialBiasesConverge) {
  sim::SimConfig config = walk_config(5, 160);
  config.imu_model.gyro_bias_sigma = 0.01;  // ~0.6 deg/s a axis
  config.imu_model.accel_bias_sigma = 0.2;
  const Walk walk = simulate_walk(config, 0, 160);
  odometry::ImuOdometryConfig imu_config;
  imu_config.estimate_start_gyro_bias = false;
  imu_config.initial_gyro_bias_sigma = 0.02;
  imu_config.initial_accel_bias_sigma = 0.3;
  const WalkRun run = run_inertial(walk, imu_config);
  EXPECT_EQ(run.failed, 0u);
  const Eigen::Vector3d gyro_truth =
      0.5 * (walk.imu_truth.gyro_bias_start + walk.imu_truth.gyro_bias_end);
  const Eigen::Vector3d accel_truth =
      0.5 * (walk.imu_truth.accel_bias_start + walk.imu_truth.accel_bias_end);
  const double gyro_error = (run.final_state.gyro_bias - gyro_truth).norm();
  const double accel_error = (run.final_state.accel_bias - accel_truth).norm();
  std::printf("gyro bias truth %.5f rad/s, error %.5f; accel bias truth %.3f m/s^2, error %.3f\n",
              gyro_truth.norm(), gyro_error, accel_truth.norm(), accel_error);
  EXPECT_GT(gyro_truth.norm(), 0.008);
  EXPECT_LT(gyro_error, 0.25 * gyro_truth.norm());
  EXPECT_LT(accel_error, 0.5 * accel_truth.norm());
}

// NaN, a gap, a stamp going back and a saturated sample, each in its own
// frame: each frame is flagged and runs on the LiDAR alone, the next one
// uses the IMU again, and nothing fails.
TEST(LidarInertial, BadImuDataIsFlaggedAndTheSessionGoesOn) {
  Walk walk = simulate_walk(walk_config(6, 120), 0, 120);
  walk.imu[40][2].gyro.x() = std::numeric_limits<double>::quiet_NaN();
  walk.imu[55].erase(walk.imu[55].begin() + 1, walk.imu[55].end());  // a gap of most of a frame
  walk.imu[70][3].t = walk.imu[70][1].t;                             // back in time
  walk.imu[85][4].accel.z() = walk.calib.accel_range_mps2;           // saturated
  const WalkRun run = run_inertial(walk);
  EXPECT_EQ(run.failed, 0u);
  const auto flags = [&](std::size_t i) { return run.frames[i].imu_flags; };
  EXPECT_TRUE(flags(40) & odometry::kImuInvalid);
  EXPECT_TRUE(flags(55) & odometry::kImuGap);
  EXPECT_TRUE(flags(70) & odometry::kImuBadTimestamp);
  EXPECT_TRUE(flags(85) & odometry::kImuSaturated);
  for (const std::size_t i : {40u, 55u, 70u, 85u}) {
    EXPECT_FALSE(flags(i) & odometry::kImuUsed) << i;
    EXPECT_FALSE(run.frames[i].imu_problem.empty()) << i;
    EXPECT_TRUE(flags(i + 1) & odometry::kImuUsed) << i + 1;
  }
  std::size_t flagged = 0;
  for (const auto& f : run.frames) flagged += (f.imu_flags & odometry::kImuBadData) ? 1 : 0;
  EXPECT_EQ(flagged, 4u);
  EXPECT_LT(run.ate_m, 0.05);
}

// A hand-held sensor swung fast about its vertical (peak 270 deg/s, 15
// rad/s^2, as the Ouster-style turns of the odometry issue) while walking,
// with its IMU 15 cm from the LiDAR. A LiDAR registering each 10 Hz frame to
// 5 mm / 0.1 deg (the truth plus that much noise) updates the filter; the residual is how far each
// update moves the IMU's prediction, in the prediction's own sigmas (6-DoF chi^2). Under such turns
// a lever arm left out puts metres per second squared of centripetal and tangential acceleration
// into the prediction.
struct SwingResidual {
  double median_chi2 = 0.0;
  double median_position_error_m = 0.0;  // prediction against the truth, before each update
};

SwingResidual swing_residual(const Eigen::Vector3d& calibrated_lever_arm_m, std::uint64_t seed) {
  const double duration = 8.0, knot = 0.001;
  std::vector<double> times;
  std::vector<Pose> poses;
  for (double t = 0.0; t <= duration; t += knot) {
    Pose p = Pose::Identity();
    p.translation() = Eigen::Vector3d(1.0 * t, 0.3 * std::sin(1.3 * t), 0.05 * std::sin(2.0 * t));
    const double yaw = 1.5 * std::sin(std::numbers::pi * t);  // 0.5 Hz swing
    p.linear() = (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
                  Eigen::AngleAxisd(0.1 * std::sin(1.7 * t), Eigen::Vector3d::UnitY()) *
                  Eigen::AngleAxisd(0.08 * std::sin(2.3 * t), Eigen::Vector3d::UnitX()))
                     .toRotationMatrix();
    times.push_back(t);
    poses.push_back(p);
  }
  const sim::Trajectory lidar(times, poses);
  sim::ImuModel model;
  model.lever_arm_m = Eigen::Vector3d(0.15, 0.0, 0.0);
  std::vector<io::ImuSample> samples = sim::simulate_imu(lidar, model, seed);
  io::ImuCalib calib = sim::imu_calib(model);
  for (io::ImuSample& s : samples) s.t -= calib.time_offset_s;  // onto the LiDAR clock
  calib.lidar_from_imu.translation() = calibrated_lever_arm_m;

  // Started as the odometry would, from the LiDAR's pose and motion through
  // the calibration under test.
  const auto imu_pose = [&](double t) { return lidar.at(t) * calib.lidar_from_imu; };
  odometry::ImuNoise noise;
  noise.accel_noise_density = calib.accel_noise_density;
  noise.gyro_noise_density = calib.gyro_noise_density;
  noise.accel_random_walk = calib.accel_random_walk;
  noise.gyro_random_walk = calib.gyro_random_walk;
  odometry::ImuFilter filter(noise, calib.lidar_from_imu);
  const double t0 = 0.5, h = 0.005;
  odometry::ImuState start;
  start.rotation = imu_pose(t0).linear();
  start.position = imu_pose(t0).translation();
  start.velocity = (imu_pose(t0 + h).translation() - imu_pose(t0 - h).translation()) / (2 * h);
  start.gravity = Eigen::Vector3d(0, 0, -sim::kGravity);
  start.time = t0;
  const odometry::ImuOdometryConfig defaults;
  filter.start(start, 0.002, 0.002, defaults.initial_velocity_sigma,
               defaults.initial_gyro_bias_sigma, defaults.initial_accel_bias_sigma,
               defaults.initial_gravity_sigma);

  std::mt19937 rng(static_cast<std::uint32_t>(seed) + 6);
  std::normal_distribution<double> gauss(0.0, 1.0);
  std::vector<double> chi2, position_error;
  // As the odometry hands them over: the sample held from the last frame,
  // then those up to this one.
  std::size_t next = 0;
  while (next + 1 < samples.size() && samples[next + 1].t <= t0) ++next;
  for (double frame = t0 + 0.1; frame < duration - 0.2; frame += 0.1) {
    std::vector<io::ImuSample> span;
    for (; next < samples.size() && samples[next].t < frame; ++next) span.push_back(samples[next]);
    filter.propagate(span, frame);
    if (next > 0) --next;  // the last sample is held into the next frame
    const Pose truth = lidar.at(frame);
    const double error = (filter.lidar_pose().translation() - truth.translation()).norm();
    // The registration: the truth with a LiDAR's error (5 mm, 0.1 deg).
    Pose registered = truth;
    registered.translation() += 0.005 * Eigen::Vector3d(gauss(rng), gauss(rng), gauss(rng));
    registered.linear() =
        odometry::so3_exp(0.002 * Eigen::Vector3d(gauss(rng), gauss(rng), gauss(rng))) *
        registered.linear();
    filter.update_pose(registered, 0.005, 0.002);
    if (frame < t0 + 1.0) continue;  // the first second settles the biases
    chi2.push_back(filter.last_prediction_chi2());
    position_error.push_back(error);
  }
  const auto median = [](std::vector<double> v) {
    std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
    return v[v.size() / 2];
  };
  return {median(chi2), median(position_error)};
}

TEST(LidarInertial, AWrongLeverArmShowsInThePredictionResidualUnderFastTurns) {
  for (const std::uint64_t seed : {17u, 18u, 19u}) {  // IMU and registration noise
    const SwingResidual calibrated = swing_residual(Eigen::Vector3d(0.15, 0.0, 0.0), seed);
    const SwingResidual zeroed = swing_residual(Eigen::Vector3d::Zero(), seed);
    std::printf(
        "seed %u: median chi2 %.2f (calibrated) / %.2f (lever arm zeroed); prediction"
        " error %.4f / %.4f m\n",
        static_cast<unsigned>(seed), calibrated.median_chi2, zeroed.median_chi2,
        calibrated.median_position_error_m, zeroed.median_position_error_m);
    // chi^2 with 6 degrees of freedom: 12.6 is its 95th percentile. The right
    // lever arm keeps the median residual below it, the missing one does not.
    constexpr double kChi2Bound = 12.6;
    // Measured (seed 17): 1.0 against 23.6; the prediction 4.9 mm against 57 mm off.
    EXPECT_LT(calibrated.median_chi2, kChi2Bound) << seed;
    EXPECT_GT(zeroed.median_chi2, kChi2Bound) << seed;
    EXPECT_LT(calibrated.median_position_error_m, 0.015) << seed;
    EXPECT_GT(zeroed.median_position_error_m, 0.03) << seed;
  }
}

}  // namespace
}  // namespace waymark
