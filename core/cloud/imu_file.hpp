#pragma once
// IMU samples and the IMU's calibration as files beside a scan sequence
// (the CLI contract, docs/imu.md):
//
//   imu.txt        one sample a line: t ax ay az gx gy gz
//                  (seconds on the IMU's clock, m/s^2 specific force, rad/s,
//                  in the IMU's own frame); '#' starts a comment.
//   imu_calib.txt  "key value..." lines: T_lidar_imu (12 numbers, row-major
//                  3x4, the IMU's pose in the LiDAR frame), time_offset_s
//                  (IMU stamp = LiDAR clock + offset), rate_hz, the noise
//                  densities and bias random walks, the ranges.
//
// Both are outside bytes: the parsers refuse what is malformed with an
// InputError naming the file and the line. What is well-formed but bad as
// data (NaN values, stamps that repeat or go back, gaps, saturation) is
// kept: the odometry judges it frame by frame and goes on without it.
#include <Eigen/Geometry>
#include <string>
#include <string_view>
#include <vector>

namespace waymark::io {

struct ImuSample {
  double t = 0.0;                                   // seconds, IMU clock
  Eigen::Vector3d accel = Eigen::Vector3d::Zero();  // specific force, m/s^2, IMU frame
  Eigen::Vector3d gyro = Eigen::Vector3d::Zero();   // rad/s, IMU frame
};

struct ImuCalib {
  Eigen::Isometry3d lidar_from_imu = Eigen::Isometry3d::Identity();  // T_lidar_imu
  double time_offset_s = 0.0;  // IMU stamp = LiDAR clock + time_offset_s
  double rate_hz = 200.0;
  double accel_noise_density = 1.5e-3;  // m/s^2/sqrt(Hz)
  double gyro_noise_density = 2.5e-4;   // rad/s/sqrt(Hz)
  double accel_random_walk = 4e-4;      // m/s^3/sqrt(Hz)
  double gyro_random_walk = 3e-5;       // rad/s^2/sqrt(Hz)
  double accel_range_mps2 = 0.0;        // saturation magnitude per axis; 0: unknown
  double gyro_range_radps = 0.0;
};

// Throws InputError(source, "line N: ...") for anything malformed.
std::vector<ImuSample> parse_imu_samples(std::string_view text, const std::string& source);
ImuCalib parse_imu_calib(std::string_view text, const std::string& source);

// Text that parses back: times and calibration round-trip exactly (%.17g);
// accelerations and rates keep 9 significant digits (%.9g), more than any
// IMU resolves.
std::string format_imu_samples(const std::vector<ImuSample>& samples);
std::string format_imu_calib(const ImuCalib& calib);

// Files; throw InputError naming the path.
std::vector<ImuSample> read_imu_file(const std::string& path);
ImuCalib read_imu_calib(const std::string& path);

}  // namespace waymark::io
