// Writes the seed corpora of the stored-bytes decoders: small tiles encoded by
// our own codec with each method and attribute mix (OUT_DIR/tile), and
// keyframe cloud blobs with each field mix (OUT_DIR/cloud_blob).
#include <filesystem>
#include <fstream>
#include <iostream>
#include <random>

#include "map/cloud_blob.hpp"
#include "tiles/tile_codec.hpp"

namespace {

waymark::tiles::TilePoints sample_tile(int n, std::uint32_t fields, bool session, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> pos(0.0f, 32.0f);
  waymark::tiles::TilePoints t;
  t.cloud.origin = {320.0, -64.0, 0.0};
  for (int i = 0; i < n; ++i) t.cloud.xyz.emplace_back(pos(rng), pos(rng), pos(rng) / 8);
  t.cloud.enable(fields);
  for (int i = 0; i < n; ++i) {
    if (t.cloud.has_intensity()) t.cloud.intensity[i] = static_cast<float>(i % 300);
    if (t.cloud.has_label()) t.cloud.label[i] = static_cast<std::uint16_t>(i % 7);
    if (t.cloud.has_rgb())
      t.cloud.rgb[i] = {static_cast<std::uint16_t>(i * 257 % 65536), 40, 65535};
  }
  t.has_session = session;
  if (session) t.session.assign(static_cast<std::size_t>(n), 3);
  return t;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::cerr << "usage: fuzz_store_seeds OUT_DIR\n";
    return 2;
  }
  namespace tiles = waymark::tiles;
  const std::filesystem::path dir = std::filesystem::path(argv[1]) / "tile";
  std::filesystem::create_directories(dir);
  const std::uint32_t all = waymark::kIntensity | waymark::kLabel | waymark::kRgb;
  struct Seed {
    const char* name;
    tiles::TilePoints tile;
    tiles::TileMethod method;
  };
  const Seed seeds[] = {
      {"full_sequential.drc", sample_tile(40, all, true, 1), tiles::TileMethod::kSequential},
      {"full_kdtree.drc", sample_tile(40, all, true, 2), tiles::TileMethod::kKdTree},
      {"positions_only.drc", sample_tile(12, 0, false, 3), tiles::TileMethod::kSequential},
      {"one_point.drc", sample_tile(1, waymark::kIntensity, true, 4), tiles::TileMethod::kKdTree},
  };
  for (const Seed& s : seeds) {
    tiles::TileCodecOptions options;
    options.method = s.method;
    std::ofstream(dir / s.name, std::ios::binary) << tiles::encode_tile(s.tile, options);
  }
  const std::filesystem::path blobs = std::filesystem::path(argv[1]) / "cloud_blob";
  std::filesystem::create_directories(blobs);
  const std::uint32_t every = all | waymark::kRing | waymark::kTime | waymark::kInstance;
  const std::pair<const char*, std::uint32_t> mixes[] = {
      {"positions.blob", 0u}, {"intensity.blob", waymark::kIntensity}, {"every_field.blob", every}};
  for (const auto& [name, fields] : mixes) {
    waymark::tiles::TilePoints t = sample_tile(30, fields & all, false, 7);
    t.cloud.enable(fields);
    std::ofstream(blobs / name, std::ios::binary) << waymark::map::encode_cloud_blob(t.cloud);
  }
  return 0;
}
