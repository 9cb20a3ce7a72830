// Fuzz target: the IMU files beside a scan sequence (cloud/imu_file.hpp),
// imu.txt and imu_calib.txt, read by `waymark odometry --imu`.
// Contract: a parse returns or throws InputError; samples parsed are
// written out and parse back to as many; a calibration parsed holds a
// rotation and finite numbers and survives its own round trip.
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "cloud/imu_file.hpp"
#include "common/error.hpp"

namespace {

namespace io = waymark::io;

void parse_samples(std::string_view text) {
  std::vector<io::ImuSample> samples;
  try {
    samples = io::parse_imu_samples(text, "fuzz");
  } catch (const waymark::InputError&) {
    return;
  }
  const auto again = io::parse_imu_samples(io::format_imu_samples(samples), "fuzz-round-trip");
  if (again.size() != samples.size()) std::abort();
}

void parse_calib(std::string_view text) {
  io::ImuCalib calib;
  try {
    calib = io::parse_imu_calib(text, "fuzz");
  } catch (const waymark::InputError&) {
    return;
  }
  const Eigen::Matrix3d r = calib.lidar_from_imu.linear();
  if (!((r.transpose() * r - Eigen::Matrix3d::Identity()).norm() < 1e-6)) std::abort();
  if (!calib.lidar_from_imu.translation().allFinite() || !std::isfinite(calib.time_offset_s) ||
      !(calib.rate_hz > 0.0)) {
    std::abort();
  }
  const io::ImuCalib again = io::parse_imu_calib(io::format_imu_calib(calib), "fuzz-round-trip");
  if (!again.lidar_from_imu.isApprox(calib.lidar_from_imu, 1e-9)) std::abort();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  parse_samples(text);
  parse_calib(text);
  return 0;
}
