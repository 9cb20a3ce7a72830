// Writes a seed corpus for every fuzz target: small clouds encoded by our
// own writers in each encoding, so fuzzing starts from valid files.
#include <filesystem>
#include <fstream>
#include <iostream>
#include <random>
#include <sstream>

#include "cloud/formats.hpp"
#include "cloud/las.hpp"

namespace {

waymark::PointCloud sample_cloud(int n, std::uint32_t fields, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> pos(-50.0f, 50.0f);
  waymark::PointCloud c;
  c.enable(fields);
  for (int i = 0; i < n; ++i) {
    c.xyz.emplace_back(pos(rng), pos(rng), pos(rng));
  }
  c.resize(c.xyz.size());
  for (int i = 0; i < n; ++i) {
    if (c.has_intensity()) c.intensity[i] = static_cast<float>(i % 7);
    if (c.has_ring()) c.ring[i] = static_cast<std::uint16_t>(i % 16);
    if (c.has_time()) c.time[i] = i * 1e-4;
    if (c.has_rgb()) c.rgb[i] = {static_cast<std::uint16_t>(i * 257 % 65536), 0, 65535};
    if (c.has_label()) c.label[i] = static_cast<std::uint16_t>(i % 9);
  }
  return c;
}

void write(const std::filesystem::path& dir, const std::string& name, const std::string& bytes) {
  std::filesystem::create_directories(dir);
  std::ofstream(dir / name, std::ios::binary) << bytes;
}

template <typename Encode>
void seed(const std::filesystem::path& dir, const std::string& name, Encode&& encode) {
  std::ostringstream out;
  try {
    encode(out);
  } catch (const std::exception& e) {
    std::cerr << "seed " << name << " skipped: " << e.what() << "\n";
    return;
  }
  write(dir, name, out.str());
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::cerr << "usage: fuzz_seeds OUT_DIR\n";
    return 2;
  }
  namespace io = waymark::io;
  const std::filesystem::path root = argv[1];
  const auto small = sample_cloud(
      12, waymark::kIntensity | waymark::kRing | waymark::kTime | waymark::kRgb | waymark::kLabel,
      1);
  const auto plain = sample_cloud(5, 0, 2);
  for (const char* enc : {"ascii", "binary", "binary_compressed"}) {
    seed(root / "pcd", std::string("small_") + enc + ".pcd",
         [&](std::ostream& o) { io::encode_pcd(o, small, enc); });
    seed(root / "pcd", std::string("plain_") + enc + ".pcd",
         [&](std::ostream& o) { io::encode_pcd(o, plain, enc); });
  }
  for (const char* enc : {"ascii", "binary_little_endian", "binary_big_endian"}) {
    seed(root / "ply", std::string("small_") + enc + ".ply",
         [&](std::ostream& o) { io::encode_ply(o, small, enc); });
  }
  seed(root / "las", "small.las", [&](std::ostream& o) { io::encode_las(o, small, {}); });
  seed(root / "las", "plain.las", [&](std::ostream& o) { io::encode_las(o, plain, {}); });
  // A CRS record (OGC WKT VLR), so the VLR area is fuzzed through whole files too.
  seed(root / "las", "wkt.las", [&](std::ostream& o) {
    io::LasWriterOptions options;
    options.crs_wkt = "PROJCS[\"WGS 84 / UTM zone 32N\",UNIT[\"metre\",1]]";
    io::LasWriter writer;
    writer.open(o, options);
    writer.write(small);
    writer.finish();
  });
  seed(root / "kitti", "small.bin", [&](std::ostream& o) { io::encode_kitti_bin(o, small); });
  std::string nclt;
  for (int i = 0; i < 16; ++i) nclt += std::string("\x10\x4e\x20\x4e\x30\x4e\x05\x01", 8);
  write(root / "nclt", "small.bin", nclt);
  // Pose files, as `waymark eval` and the simulator read them.
  write(
      root / "trajectory", "kitti.txt",
      "1 0 0 0 0 1 0 0 0 0 1 0\n"
      "9.99e-01 -3.4e-02 1.2e-03 0.51 3.4e-02 9.99e-01 -2.1e-03 -0.02 -1.1e-03 2.2e-03 1 1.0e-2\n");
  write(root / "trajectory", "tum.txt",
        "# timestamp tx ty tz qx qy qz qw\n"
        "1305031102.175304 1.3405 0.6266 1.6575 0.6574 0.6126 -0.2949 -0.3248\n"
        "1305031102.211214 1.3303 0.6256 1.6464 0.6579 0.6161 -0.2932 -0.3189\n");
  // IMU samples and calibration, as `waymark simulate --imu` writes them.
  write(root / "imu", "imu.txt",
        "# t ax ay az gx gy gz\n"
        "0.003 -0.48 0.10 9.69 -0.037 -0.349 -0.101\n"
        "0.008 1.50 -0.09 9.63 -0.031 -0.345 -0.099\n"
        "0.013 nan 0 9.8 0 0 0\n");
  write(root / "imu", "imu_calib.txt",
        "T_lidar_imu 0.99998 -0.0050 -0.0030 0.012 0.0050 0.99998 -0.0040 -0.021 "
        "0.0030 0.0040 0.99999 0.006\n"
        "time_offset_s 0.003\nrate_hz 200\naccel_noise_density 0.00147\n"
        "gyro_noise_density 0.000244\naccel_random_walk 0.0004\ngyro_random_walk 3e-05\n"
        "accel_range_mps2 39.2\ngyro_range_radps 17.45\n");
  write(root / "trajectory", "calib.txt",
        "P0: 718.856 0 607.1928 0 0 718.856 185.2157 0 0 0 1 0\n"
        "Tr: 4.27e-04 -9.999e-01 -8.08e-03 -1.198e-02 -7.21e-03 8.08e-03 -9.999e-01 -5.40e-02 "
        "9.999e-01 4.85e-04 -7.21e-03 -2.92e-01\n");
  return 0;
}
