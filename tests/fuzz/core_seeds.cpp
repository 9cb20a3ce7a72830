// Writes the seed corpora of the decoders of stored and typed-in values:
// store rows (row_codec), tile key names and packed keys, geodetic strings,
// LAS CRS records and per-point time files. Every seed comes from our own
// encoders, so fuzzing starts from what the program itself writes.
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>

#include "cloud/las.hpp"
#include "mapping/events.hpp"
#include "store/row_codec.hpp"
#include "tiles/tile_key.hpp"

namespace {

namespace fs = std::filesystem;

void write(const fs::path& dir, const std::string& name, const std::string& bytes) {
  fs::create_directories(dir);
  std::ofstream(dir / name, std::ios::binary) << bytes;
}

void row_codec_seeds(const fs::path& dir) {
  namespace store = waymark::store;
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.rotate(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()));
  pose.translation() = Eigen::Vector3d(12.5, -3.0, 0.25);
  write(dir, "pose.bin", store::pose_blob(pose));
  double information[36] = {};
  for (int i = 0; i < 6; ++i) information[7 * i] = 100.0 + i;
  write(dir, "information.bin", store::doubles_blob(information, 36));
  waymark::map::GnssFix fix;
  fix.time = 1700000000.5;
  fix.position = {48.1, 11.6, 520.0};
  write(dir, "gnss_one.bin", store::gnss_blob({fix}));
  write(dir, "gnss_two.bin", store::gnss_blob({fix, fix}));
  waymark::tiles::LodConfig lod;
  write(dir, "lod_default.txt", store::lod_text(lod));
  lod.voxel_m = {2.0, 0.5, 0.125};
  lod.resolution_m = 0.05;
  write(dir, "lod_resolution.txt", store::lod_text(lod));
}

void tile_key_seeds(const fs::path& dir) {
  namespace tiles = waymark::tiles;
  const tiles::TileKey keys[] = {
      {{0, 0, 0}, 0}, {{-17, 4, 1}, 2}, {{tiles::kMaxCellIndex, tiles::kMinCellIndex, 3}, 7}};
  int n = 0;
  for (const tiles::TileKey& key : keys) {
    write(dir, "name" + std::to_string(n) + ".txt", tiles::tile_key_name(key));
    const std::int64_t packed = tiles::pack_tile_key(key);
    std::string bytes(sizeof packed, '\0');
    std::memcpy(bytes.data(), &packed, sizeof packed);
    write(dir, "packed" + std::to_string(n) + ".bin", bytes);
    ++n;
  }
}

void remote_event_seeds(const fs::path& dir) {
  namespace mapping = waymark::mapping;
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.translate(Eigen::Vector3d(12.5, -3.25, 0.5));
  pose.rotate(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()));
  const mapping::MapEvent events[] = {
      mapping::KeyframeCommitted{3, 7, 42, 18, 1234.5, pose, std::nullopt},
      mapping::PosesOptimised{3, {{42, pose}, {43, Eigen::Isometry3d::Identity()}}},
      mapping::TilesChanged{3, 99, {{{{0, 0, 0}, 0}, 5, false}, {{{-2, 1, 0}, 1}, 0, true}}}};
  int n = 0;
  for (const mapping::MapEvent& event : events) {
    for (const std::string& payload : mapping::encode_remote_event(event))
      write(dir, "event" + std::to_string(n++) + ".txt", payload);
  }
}

void geodetic_seeds(const fs::path& dir) {
  write(dir, "munich.txt", "48.137154,11.576124,519.5");
  write(dir, "no_height.txt", "-33.8688, 151.2093");
  write(dir, "pole.txt", "90,0,0");
  write(dir, "exponent.txt", "4.5e1,-1.2e2,1e3");
}

std::string u16(std::uint16_t v) {
  return std::string{static_cast<char>(v & 0xff), static_cast<char>(v >> 8)};
}

// A GeoKey directory for UTM zone 33N on WGS84 in metres, with one double and
// one ascii parameter, in fuzz_las_vlrs' layout (two lengths, then payloads).
std::string geokey_seed() {
  std::string directory = u16(1) + u16(1) + u16(0) + u16(5);
  const std::uint16_t keys[5][4] = {{1024, 0, 1, 1},
                                    {3072, 0, 1, 32633},
                                    {3076, 0, 1, 9001},
                                    {2057, 34736, 1, 0},
                                    {1026, 34737, 10, 0}};
  for (const auto& key : keys)
    for (const std::uint16_t word : key) directory += u16(word);
  const double semi_major = 6378137.0;
  std::string doubles(sizeof semi_major, '\0');
  std::memcpy(doubles.data(), &semi_major, sizeof semi_major);
  const std::string ascii = "WGS 84 33N|";
  return u16(static_cast<std::uint16_t>(directory.size())) +
         u16(static_cast<std::uint16_t>(doubles.size())) + directory + doubles + ascii;
}

void las_vlr_seeds(const fs::path& dir) {
  write(dir, "geokeys.bin", geokey_seed());
  // A whole file with a WKT record, for the header and VLR parsers.
  waymark::PointCloud cloud;
  cloud.xyz = {{1, 2, 3}, {4, 5, 6}};
  cloud.resize(2);
  waymark::io::LasWriterOptions options;
  options.crs_wkt = "PROJCS[\"WGS 84 / UTM zone 33N\",UNIT[\"metre\",1]]";
  std::ostringstream out;
  waymark::io::LasWriter writer;
  writer.open(out, options);
  writer.write(cloud);
  writer.finish();
  write(dir, "wkt.las", out.str());
}

void point_time_seeds(const fs::path& dir) {
  for (const std::uint16_t points : {1, 4, 32}) {
    std::string bytes = u16(points);
    for (std::uint16_t i = 0; i < points; ++i) {
      const float t = static_cast<float>(i) * 1e-3f;
      bytes.append(reinterpret_cast<const char*>(&t), sizeof t);
    }
    write(dir, "times" + std::to_string(points) + ".bin", bytes);
  }
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::cerr << "usage: fuzz_core_seeds OUT_DIR\n";
    return 2;
  }
  const fs::path root = argv[1];
  row_codec_seeds(root / "row_codec");
  tile_key_seeds(root / "tile_key");
  geodetic_seeds(root / "geodetic");
  remote_event_seeds(root / "remote_event");
  las_vlr_seeds(root / "las_vlrs");
  point_time_seeds(root / "point_times");
  return 0;
}
