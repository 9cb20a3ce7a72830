// Writes the seed corpora of what waymarkd unpacks from clients: Scan
// messages with packed arrays, a Draco stream, a prior and GNSS fixes, IMU
// samples and a session's IMU calibration (scan_message) and raw Draco streams (draco_scan), made
// with the server's and the tile codec's own encoders.
#include <filesystem>
#include <fstream>
#include <iostream>
#include <random>
#include <string>

#include "convert.hpp"
#include "tiles/tile_codec.hpp"

namespace {

namespace fs = std::filesystem;
namespace server = waymark::server;

void write(const fs::path& dir, const std::string& name, const std::string& bytes) {
  fs::create_directories(dir);
  std::ofstream(dir / name, std::ios::binary) << bytes;
}

waymark::PointCloud sample_scan(int n, std::uint32_t fields) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> pos(-20.0f, 20.0f);
  waymark::PointCloud c;
  for (int i = 0; i < n; ++i) c.xyz.emplace_back(pos(rng), pos(rng), pos(rng) / 10);
  c.resize(c.xyz.size());
  c.enable(fields);
  for (int i = 0; i < n; ++i) {
    if (c.has_intensity()) c.intensity[static_cast<std::size_t>(i)] = static_cast<float>(i % 50);
    if (c.has_ring()) c.ring[static_cast<std::size_t>(i)] = static_cast<std::uint16_t>(i % 32);
    if (c.has_time()) c.time[static_cast<std::size_t>(i)] = i * 1e-4;
  }
  return c;
}

std::string draco_stream(const waymark::PointCloud& cloud) {
  waymark::tiles::TilePoints tile;
  tile.cloud = cloud;
  return waymark::tiles::encode_tile(tile);
}

void scan_seeds(const fs::path& dir) {
  const waymark::PointCloud full =
      sample_scan(24, waymark::kIntensity | waymark::kRing | waymark::kTime);
  server::pb::Scan packed;
  packed.set_sequence(3);
  packed.set_timestamp_s(1700000000.25);
  server::encode_points(full, packed.mutable_cloud());
  write(dir, "packed.pb", packed.SerializeAsString());

  server::pb::Scan with_prior = packed;
  server::to_proto(Eigen::Isometry3d::Identity(), with_prior.mutable_prior());
  with_prior.set_prior_sigma_m(0.5);
  with_prior.set_prior_sigma_deg(2.0);
  waymark::map::GnssFix fix;
  fix.time = 1700000000.2;
  fix.position = {48.1, 11.6, 520.0};
  server::to_proto(fix, with_prior.add_gnss());
  write(dir, "prior_gnss.pb", with_prior.SerializeAsString());

  // IMU samples; and an IMU calibration (SessionStart.imu; the fuzz target
  // reads every input as a scan and as a calibration).
  server::pb::Scan with_imu = packed;
  for (int k = 0; k < 6; ++k) {
    server::pb::ImuSample* s = with_imu.add_imu();
    s->set_timestamp_s(1700000000.2 + 0.005 * k);
    s->mutable_accel_mps2()->set_z(9.81);
    s->mutable_gyro_radps()->set_x(0.01 * k);
  }
  write(dir, "imu.pb", with_imu.SerializeAsString());
  server::pb::ImuCalibration calib;
  Eigen::Isometry3d lever = Eigen::Isometry3d::Identity();
  lever.translation() = Eigen::Vector3d(0.012, -0.021, 0.006);
  server::to_proto(lever, calib.mutable_lidar_from_imu());
  calib.set_time_offset_s(0.003);
  calib.set_rate_hz(200.0);
  calib.set_accel_range_mps2(39.2);
  write(dir, "imu_calibration.pb", calib.SerializeAsString());

  server::pb::Scan draco;
  draco.set_sequence(0);
  draco.mutable_cloud()->set_draco(draco_stream(sample_scan(16, 0)));
  write(dir, "draco.pb", draco.SerializeAsString());
}

void draco_seeds(const fs::path& dir) {
  write(dir, "counted.drc", std::string(1, '\x10') + draco_stream(sample_scan(16, 0)));
  write(dir, "uncounted.drc", std::string(1, '\0') + draco_stream(sample_scan(40, 0)));
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::cerr << "usage: fuzz_server_seeds OUT_DIR\n";
    return 2;
  }
  const fs::path root = argv[1];
  scan_seeds(root / "scan_message");
  draco_seeds(root / "draco_scan");
  return 0;
}
