// Fuzz target: a Scan message as waymarkd unpacks it from StreamScans and
// UploadScans: the protobuf parse, then the decoders session_handlers'
// scan_item calls (server/convert.hpp): the packed point arrays or the Draco
// stream (decode_points), the prior transform and the GNSS fixes (from_proto),
// the IMU samples (decode_imu_samples); and, when the same bytes read as an
// ImuCalibration (SessionStart.imu), the calibration (from_proto), then the
// samples' stream.
// Contract: each part either decodes to finite values within the point limit
// (samples: within their bounds, rising, at most the per-scan limit; the
// calibration: rigid, within 10 m and 1 s, positive figures) or is refused
// with InvalidRequest naming the field; nothing else escapes.
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "convert.hpp"

namespace {

namespace server = waymark::server;

template <typename Decode>
void refused_cleanly_or(Decode&& decode) {
  try {
    decode();
  } catch (const server::InvalidRequest& e) {
    if (std::string_view(e.what()).empty()) std::abort();  // a refusal must say why
  }
}

// The session's IMU calibration, when the bytes read as one (it holds no
// strings, so a parse logs nothing).
server::ImuStream imu_stream_of(const std::uint8_t* data, std::size_t size) {
  server::ImuStream imu;
  server::pb::ImuCalibration given;
  if (!given.ParseFromArray(data, static_cast<int>(size))) return imu;
  refused_cleanly_or([&] {
    const waymark::io::ImuCalib calib = server::from_proto(given, "start.imu");
    const Eigen::Matrix3d r = calib.lidar_from_imu.linear();
    if (!((r.transpose() * r - Eigen::Matrix3d::Identity()).norm() < 1e-6)) std::abort();
    if (!(calib.lidar_from_imu.translation().norm() <= 10.0)) std::abort();
    if (!(std::abs(calib.time_offset_s) <= 1.0)) std::abort();
    const double figures[] = {calib.rate_hz, calib.accel_noise_density, calib.gyro_noise_density,
                              calib.accel_random_walk, calib.gyro_random_walk};
    for (const double f : figures)
      if (!(f > 0.0) || !std::isfinite(f)) std::abort();
    if (!(calib.accel_range_mps2 >= 0.0) || !(calib.gyro_range_radps >= 0.0)) std::abort();
    imu.calib = calib;
  });
  return imu;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const server::ImuStream imu = imu_stream_of(data, size);
  server::pb::Scan scan;
  if (!scan.ParseFromArray(data, static_cast<int>(size))) return 0;
  server::Limits limits;
  limits.max_points_per_scan = 100000;  // keeps each run short; the check is the same
  refused_cleanly_or([&] {
    const waymark::PointCloud cloud = server::decode_points(scan.cloud(), limits, "scan.cloud");
    cloud.check_consistent();
    if (cloud.empty() || cloud.size() > limits.max_points_per_scan) std::abort();
    for (const auto& p : cloud.xyz)
      if (!p.allFinite()) std::abort();
    if (cloud.has_time()) {
      for (const double t : cloud.time)
        if (!std::isfinite(t)) std::abort();
    }
  });
  if (scan.has_prior()) {
    refused_cleanly_or([&] {
      const Eigen::Matrix4d m = server::from_proto(scan.prior(), "scan.prior", true);
      if (!m.allFinite()) std::abort();
    });
  }
  for (int i = 0; i < scan.gnss_size(); ++i) {
    refused_cleanly_or([&] {
      const waymark::map::GnssFix fix = server::from_proto(scan.gnss(i), "scan.gnss");
      if (!std::isfinite(fix.time) || !(fix.sigma_enu_m.array() > 0.0).all()) std::abort();
      if (std::abs(fix.position.lat_deg) > 90.0 || std::abs(fix.position.lon_deg) > 180.0)
        std::abort();
    });
  }
  if (std::isfinite(scan.timestamp_s())) {
    refused_cleanly_or([&] {
      const auto samples =
          server::decode_imu_samples(scan.imu(), imu, scan.timestamp_s(), limits, "scan.imu");
      if (samples.size() > limits.max_imu_samples_per_scan) std::abort();
      for (std::size_t i = 0; i < samples.size(); ++i) {
        const waymark::io::ImuSample& s = samples[i];
        if (!std::isfinite(s.t) || (i > 0 && !(s.t > samples[i - 1].t))) std::abort();
        if (!(s.accel.cwiseAbs().maxCoeff() <= server::kMaxImuAccelMps2)) std::abort();
        if (!(s.gyro.cwiseAbs().maxCoeff() <= server::kMaxImuGyroRadps)) std::abort();
      }
    });
  }
  return 0;
}
