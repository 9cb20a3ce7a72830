#pragma once
// The simulated IMU rigidly mounted beside the LiDAR: accelerometer and
// gyroscope at a fixed rate, sampled from the trajectory's truth with the
// noise, biases, mounting and clock of a real part.
//
// The part is Bosch's BMI055, the IMU inside an Intel RealSense L515 (and
// D435i); white noise densities, ranges and the bounds of the initial
// offsets are from its datasheet (BST-BMI055-DS000): accelerometer
// 150 ug/sqrt(Hz) in its +-4 g range, zero-g offset up to +-70 mg;
// gyroscope 0.014 deg/s/sqrt(Hz), zero-rate offset up to +-1 deg/s, here in
// its +-1000 deg/s range. A datasheet gives no bias random walk; the values
// below are of the order Allan-variance calibrations of this part report
// (they are an assumption, not a datasheet figure). The factory calibration
// of the camera leaves offsets well inside the datasheet's bounds: the
// initial biases are drawn with sigmas of about a tenth of them.
//
// Truth: the IMU's pose is the LiDAR's trajectory pose times T_lidar_imu
// (lever arm and a small misalignment), on the LiDAR's clock. Sample k is
// the mean motion over [t_k, t_k+1): the gyro the rotation from pose k to
// pose k+1 over the step, the accelerometer the change of the central-
// difference velocity over it minus gravity, in the IMU frame at t_k.
// Integrating the noise-free samples (R = R Exp(w dt), v += a dt) gives the
// truth's rotation and velocity back at every sample time, and its position
// to second order, whatever the trajectory's own sampling.
#include <cstdint>
#include <vector>

#include "cloud/imu_file.hpp"
#include "sim/trajectory.hpp"

namespace waymark::sim {

constexpr double kGravity = 9.80665;  // m/s^2, along -z of the world (ENU)

struct ImuModel {
  double rate_hz = 200.0;
  // BMI055 datasheet.
  double accel_noise_density = 150e-6 * kGravity;                // m/s^2/sqrt(Hz)
  double gyro_noise_density = 0.014 * 3.14159265358979 / 180.0;  // rad/s/sqrt(Hz)
  double accel_range_mps2 = 4.0 * kGravity;
  double gyro_range_radps = 1000.0 * 3.14159265358979 / 180.0;
  // Assumed (see above).
  double accel_random_walk = 4e-4;  // m/s^3/sqrt(Hz)
  double gyro_random_walk = 3e-5;   // rad/s^2/sqrt(Hz)
  // Initial bias sigmas: a tenth of the datasheet's offset bounds.
  double accel_bias_sigma = 0.07;   // m/s^2 (7 mg)
  double gyro_bias_sigma = 0.0017;  // rad/s (0.1 deg/s)
  // The L515's IMU sits a few centimetres from the depth origin; the
  // misalignment is what a mechanical mount leaves (a few tenths of a degree).
  Eigen::Vector3d lever_arm_m{0.012, -0.021, 0.006};       // IMU origin in the LiDAR frame
  Eigen::Vector3d misalignment_rad{0.004, -0.003, 0.005};  // rotation vector LiDAR -> IMU
  double time_offset_s = 0.003;                            // IMU stamp = LiDAR clock + offset
  bool noise = true;  // false: exact samples of the truth (tests)
};

struct ImuTruth {
  Eigen::Vector3d accel_bias_start = Eigen::Vector3d::Zero();
  Eigen::Vector3d gyro_bias_start = Eigen::Vector3d::Zero();
  Eigen::Vector3d accel_bias_end = Eigen::Vector3d::Zero();
  Eigen::Vector3d gyro_bias_end = Eigen::Vector3d::Zero();
  std::size_t saturated = 0;  // samples with an axis clipped to the range
};

// The calibration a user of the part would have (the true mounting, clock
// offset and noise figures).
io::ImuCalib imu_calib(const ImuModel& model);

// Samples from the trajectory's start to its end. Deterministic in `seed`.
std::vector<io::ImuSample> simulate_imu(const Trajectory& trajectory, const ImuModel& model,
                                        std::uint64_t seed, ImuTruth* truth = nullptr);

}  // namespace waymark::sim
