// Tiles: keys and grid, levels of detail, the Draco codec (error bound per
// point, attributes, bad input) and the incremental builder over a store.
#include <gtest/gtest.h>
#include <sqlite3.h>

#include <cmath>
#include <fstream>
#include <map>
#include <ostream>
#include <random>
#include <set>
#include <string>

#include "common/error.hpp"
#include "map/tile_builder.hpp"
#include "map_fixtures.hpp"
#include "store/sqlite_store.hpp"
#include "test_support.hpp"
#include "tiles/cloud_tiling.hpp"
#include "tiles/lod.hpp"
#include "tiles/tile_codec.hpp"
#include "tiles/tile_key.hpp"

namespace waymark::tiles {
namespace {

using map::TileBuilder;
using map::TileBuildStats;

// ---- keys and grid ----------------------------------------------------------

TEST(TileKey, PacksAndUnpacksEveryCorner) {
  for (std::int32_t x : {kMinCellIndex, -1, 0, 7, kMaxCellIndex}) {
    for (std::int32_t z : {kMinCellIndex, 0, kMaxCellIndex}) {
      for (int level : {0, 3, kMaxLevels - 1}) {
        const TileKey key{{x, -x - 1, z}, level};
        const std::int64_t packed = pack_tile_key(key);
        EXPECT_GE(packed, 0);
        EXPECT_EQ(unpack_tile_key(packed, "test"), key);
        EXPECT_EQ(parse_tile_key_name(tile_key_name(key)), key);
      }
    }
  }
}

TEST(TileKey, PackedKeysSortByLevelFirst) {
  EXPECT_LT(pack_tile_key({{kMaxCellIndex, kMaxCellIndex, kMaxCellIndex}, 0}),
            pack_tile_key({{kMinCellIndex, kMinCellIndex, kMinCellIndex}, 1}));
}

TEST(TileKey, OutOfRangeKeysAreRefused) {
  EXPECT_THROW(pack_tile_key({{kMaxCellIndex + 1, 0, 0}, 0}), InputError);
  EXPECT_THROW(pack_tile_key({{0, kMinCellIndex - 1, 0}, 0}), InputError);
  EXPECT_THROW(pack_tile_key({{0, 0, 0}, kMaxLevels}), InputError);
  EXPECT_THROW(pack_tile_key({{0, 0, 0}, -1}), InputError);
  EXPECT_THROW(unpack_tile_key(-5, "store"), InputError);
  EXPECT_THROW(unpack_tile_key(std::int64_t{kMaxLevels} << 60, "store"), InputError);
  try {
    check_tile_key({{1 << 20, 0, 0}, 0}, "request");
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("request: tile key out of range"), std::string::npos);
  }
  EXPECT_FALSE(parse_tile_key_name("L9_0_0_0"));
  EXPECT_FALSE(parse_tile_key_name("L0_0_0"));
  EXPECT_FALSE(parse_tile_key_name("L0_0_0_99999999"));
}

TEST(TileGrid, CellsFloorTowardsMinusInfinity) {
  const TileGrid grid(32.0);
  EXPECT_EQ(grid.cell_of({0.0, 31.999, -0.001}), (CellKey{0, 0, -1}));
  EXPECT_EQ(grid.cell_of({-32.0, 64.0, 100.0}), (CellKey{-1, 2, 3}));
  const Bounds b = grid.cell_bounds({-1, 2, 3});
  EXPECT_DOUBLE_EQ(b.min.x(), -32.0);
  EXPECT_DOUBLE_EQ(b.max.y(), 96.0);
}

TEST(TileGrid, PointsBeyondTheGridAreClearErrors) {
  const TileGrid grid(32.0);
  try {
    grid.cell_of({1e9, 0.0, 0.0});
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("tile key out of range"), std::string::npos);
  }
  EXPECT_THROW(grid.cell_of({std::nan(""), 0.0, 0.0}), InputError);
  EXPECT_FALSE(grid.find_cell({0.0, -1e12, 0.0}));
  EXPECT_THROW(TileGrid{0.0}, InputError);
  EXPECT_THROW(TileGrid{std::numeric_limits<double>::infinity()}, InputError);
}

// ---- codec --------------------------------------------------------------------

// A tile whose points carry a unique id in (session, label), so decoded
// points can be matched to their originals whatever order Draco returns.
TilePoints identified_tile(std::size_t n, unsigned seed, const Vec3d& origin, double extent) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0.0f, static_cast<float>(extent));
  TilePoints t;
  t.cloud.origin = origin;
  for (std::size_t i = 0; i < n; ++i) t.cloud.xyz.emplace_back(u(rng), u(rng), u(rng) * 0.25f);
  t.cloud.enable(kIntensity | kLabel);
  t.has_session = true;
  t.session.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    t.cloud.label[i] = static_cast<std::uint16_t>(i & 0xFFFF);
    t.session[i] = static_cast<std::uint32_t>(i >> 16);
    t.cloud.intensity[i] = static_cast<float>(rng() % 4096);
  }
  return t;
}

std::size_t id_of(const TilePoints& t, std::size_t i) {
  return (static_cast<std::size_t>(t.session[i]) << 16) | t.cloud.label[i];
}

// Largest distance between a decoded point and its original; fails the test
// when ids or attributes do not survive.
double max_point_error(const TilePoints& original, const TilePoints& decoded) {
  EXPECT_EQ(decoded.size(), original.size());
  EXPECT_TRUE(decoded.has_session);
  std::vector<bool> seen(original.size(), false);
  double worst = 0.0;
  for (std::size_t i = 0; i < decoded.size(); ++i) {
    const std::size_t id = id_of(decoded, i);
    if (id >= original.size() || seen[id]) {
      ADD_FAILURE() << "decoded point " << i << " has a bad or repeated id " << id;
      return INFINITY;
    }
    seen[id] = true;
    worst = std::max(worst, (decoded.cloud.position(i) - original.cloud.position(id)).norm());
    EXPECT_EQ(decoded.cloud.intensity[i], original.cloud.intensity[id]);
  }
  return worst;
}

struct CodecCase {
  TileMethod method;
  double precision;
};

std::string codec_case_name(const ::testing::TestParamInfo<CodecCase>& info) {
  const char* method = info.param.method == TileMethod::kSequential ? "Sequential" : "KdTree";
  return std::string(method) + "_" + std::to_string(std::lround(info.param.precision * 1000)) +
         "mm";
}

void PrintTo(const CodecCase& c, std::ostream* os) {
  *os << codec_case_name(::testing::TestParamInfo<CodecCase>(c, 0));
}

class TileCodecError : public ::testing::TestWithParam<CodecCase> {};

TEST_P(TileCodecError, EveryPointWithinThePrecision) {
  const CodecCase c = GetParam();
  // Far from the map origin, as a georeferenced tile would be.
  const TilePoints tile = identified_tile(70000, 7, {512000.0, 5.4e6, 120.0}, 32.0);
  TileCodecOptions options;
  options.method = c.method;
  options.precision_m = c.precision;
  const std::string bytes = encode_tile(tile, options);
  const TilePoints decoded = decode_tile(bytes, "tile");
  const double worst = max_point_error(tile, decoded);
  EXPECT_LE(worst, c.precision);
  // The bound is used, not wasted: quantisation is at least a quarter of it.
  EXPECT_GT(worst, c.precision / 4);
  EXPECT_EQ(decoded.cloud.origin, tile.cloud.origin);
}

INSTANTIATE_TEST_SUITE_P(Precisions, TileCodecError,
                         ::testing::Values(CodecCase{TileMethod::kSequential, 0.01},
                                           CodecCase{TileMethod::kKdTree, 0.01},
                                           CodecCase{TileMethod::kSequential, 0.001},
                                           CodecCase{TileMethod::kKdTree, 0.05}),
                         codec_case_name);

TEST(TileCodec, ExplicitStepKeepsGridPointsExactly) {
  // Points on a 0.01 grid relative to the origin, as LAS stores them.
  TilePoints tile;
  tile.cloud.origin = {636000.0, 848900.0, 400.0};
  std::mt19937 rng(3);
  for (int i = 0; i < 5000; ++i) {
    tile.cloud.xyz.emplace_back(static_cast<float>((rng() % 100000) * 0.01),
                                static_cast<float>((rng() % 50000) * 0.01),
                                static_cast<float>((rng() % 10000) * 0.01));
  }
  TileCodecOptions options;
  options.step = 0.01;
  const TilePoints decoded = decode_tile(encode_tile(tile, options), "tile");
  ASSERT_EQ(decoded.size(), tile.size());
  // Match by the grid cell each decoded point rounds to.
  std::multiset<std::array<long, 3>> expected, got;
  for (std::size_t i = 0; i < tile.size(); ++i) {
    expected.insert({std::lround(tile.cloud.xyz[i].x() / 0.01f),
                     std::lround(tile.cloud.xyz[i].y() / 0.01f),
                     std::lround(tile.cloud.xyz[i].z() / 0.01f)});
    for (int a = 0; a < 3; ++a) {
      const float v = decoded.cloud.xyz[i][a];
      EXPECT_NEAR(v, std::round(v / 0.01f) * 0.01f, 2e-4f) << "decoded point off the grid";
    }
    got.insert({std::lround(decoded.cloud.xyz[i].x() / 0.01f),
                std::lround(decoded.cloud.xyz[i].y() / 0.01f),
                std::lround(decoded.cloud.xyz[i].z() / 0.01f)});
  }
  EXPECT_EQ(expected, got);
}

TEST(TileCodec, AttributesSurvive) {
  TilePoints tile;
  tile.cloud.xyz = {{0, 0, 0}, {1, 2, 3}, {4, 5, 6}, {7, 8, 9}};
  tile.cloud.enable(kIntensity | kRgb | kLabel);
  tile.cloud.intensity = {0.0f, 0.25f, 0.5f, 1.0f};  // KITTI-style reflectance
  tile.cloud.rgb = {{{0, 65535, 1234}}, {{1, 2, 3}}, {{40000, 0, 7}}, {{9, 9, 9}}};  // 16-bit
  tile.cloud.label = {0, 300, 65535, 2};
  for (TileMethod method : {TileMethod::kSequential, TileMethod::kKdTree}) {
    TileCodecOptions options;
    options.method = method;
    const TilePoints d = decode_tile(encode_tile(tile, options), "tile");
    ASSERT_EQ(d.size(), 4u);
    EXPECT_FALSE(d.has_session);
    ASSERT_TRUE(d.cloud.has_rgb() && d.cloud.has_label() && d.cloud.has_intensity());
    for (std::size_t i = 0; i < 4; ++i) {
      // Points are far apart, so the nearest original is the right one.
      std::size_t j = 0;
      for (std::size_t k = 1; k < 4; ++k) {
        if ((tile.cloud.xyz[k] - d.cloud.xyz[i]).norm() <
            (tile.cloud.xyz[j] - d.cloud.xyz[i]).norm())
          j = k;
      }
      EXPECT_EQ(d.cloud.rgb[i], tile.cloud.rgb[j]);
      EXPECT_EQ(d.cloud.label[i], tile.cloud.label[j]);
      EXPECT_NEAR(d.cloud.intensity[i], tile.cloud.intensity[j], 1.0 / 65535);
    }
  }
}

TEST(TileCodec, EightBitColourScaledBy257IsKeptExactly) {
  TilePoints tile;
  tile.cloud.xyz = {{0, 0, 0}};
  tile.cloud.enable(kRgb);
  tile.cloud.rgb = {{{257 * 12, 257 * 255, 0}}};
  const TilePoints d = decode_tile(encode_tile(tile), "tile");
  EXPECT_EQ(d.cloud.rgb[0], tile.cloud.rgb[0]);
}

TEST(TileCodec, EmptyTilesAreRefused) {
  TilePoints tile;
  tile.has_session = true;
  EXPECT_THROW(encode_tile(tile), InputError);
}

TEST(TileCodec, RefusesWhatItCannotGuarantee) {
  TilePoints tile = identified_tile(10, 1, {0, 0, 0}, 1000.0);
  TileCodecOptions options;
  options.precision_m = 1e-7;  // 1000 m at 0.1 um needs more than 30 bits
  EXPECT_THROW(encode_tile(tile, options), InputError);
  options.precision_m = -1;
  EXPECT_THROW(encode_tile(tile, options), InputError);
  tile.session.pop_back();
  EXPECT_THROW(encode_tile(tile), InputError);
  TilePoints bad;
  bad.cloud.xyz = {{0, std::nanf(""), 0}};
  EXPECT_THROW(encode_tile(bad), InputError);
}

TEST(TileCodec, ExtremeValuesStillEncode) {
  // Values Draco's sequential coder cannot take: ids near 2^32, and 27
  // quantisation bits (1000 m on a 0.01 mm step). The codec switches method.
  TilePoints tile = identified_tile(2000, 8, {0, 0, 0}, 1000.0);
  tile.session.back() = 0xFFFFFFFFu;
  const TilePoints d = decode_tile(encode_tile(tile), "tile");
  ASSERT_EQ(d.size(), tile.size());
  EXPECT_EQ(*std::max_element(d.session.begin(), d.session.end()), 0xFFFFFFFFu);
  tile.session.back() = 0;
  TileCodecOptions fine;
  fine.step = 0.00001;
  const TileQuantization q = plan_quantization(tile.cloud, fine);
  EXPECT_GT(q.bits, 22);
  EXPECT_LE(max_point_error(tile, decode_tile(encode_tile(tile, fine), "tile")), q.error_bound);
  // Float coordinates 1000 m out are 61 um apart, and Draco's quantise and
  // dequantise round about 2 ulp an axis (3.5 ulp in 3D): 0.1 mm cannot be
  // guaranteed there, so it is refused rather than promised.
  fine.step = 0.0;
  fine.precision_m = 0.0001;
  EXPECT_THROW(encode_tile(tile, fine), InputError);
  fine.precision_m = 0.001;
  EXPECT_LE(max_point_error(tile, decode_tile(encode_tile(tile, fine), "tile")), 0.001);
}

// Decodes without crashing: either a consistent tile or an InputError.
bool decodes_cleanly(const std::string& bytes) {
  try {
    const TilePoints t = decode_tile(bytes, "corrupt");
    t.cloud.check_consistent();
    return t.session.size() == (t.has_session ? t.size() : 0u);
  } catch (const InputError& e) {
    return std::string(e.what()).rfind("corrupt: ", 0) == 0;  // names the source
  }
}

TEST(TileCodec, CorruptBlobsGiveClearErrors) {
  const std::string good = encode_tile(identified_tile(3000, 5, {0, 0, 0}, 32.0));
  EXPECT_THROW(decode_tile("", "t"), InputError);
  EXPECT_THROW(decode_tile("not draco at all", "t"), InputError);
  EXPECT_THROW(decode_tile(good.substr(0, good.size() / 2), "t"), InputError);
  for (std::size_t cut = 0; cut < good.size(); cut += 97) {
    EXPECT_TRUE(decodes_cleanly(good.substr(0, cut))) << "truncated at " << cut;
  }
  std::mt19937 rng(11);
  for (int trial = 0; trial < 300; ++trial) {
    std::string bad = good;
    for (int flips = 0; flips < 3; ++flips) {
      bad[rng() % bad.size()] ^= static_cast<char>(1u << (rng() % 8));
    }
    EXPECT_TRUE(decodes_cleanly(bad)) << "trial " << trial;
  }
}

TEST(TileCodec, LyingHeadersAreRefusedBeforeDecoding) {
  const auto header = [](std::uint8_t major, std::uint8_t minor, std::uint8_t geometry) {
    std::string h = "DRACO";
    h += static_cast<char>(major);
    h += static_cast<char>(minor);
    h += static_cast<char>(geometry);
    h += '\0';                  // sequential
    h += std::string(2, '\0');  // no metadata
    return h;
  };
  std::string huge = header(2, 2, 0);
  const std::int32_t count = 0x7FFFFFFF;
  huge.append(reinterpret_cast<const char*>(&count), 4);
  try {
    decode_tile(huge, "tile.drc");
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("point count"), std::string::npos) << e.what();
  }
  EXPECT_THROW(decode_tile(header(2, 2, 1) + std::string(8, '\0'), "t"), InputError);  // a mesh
  EXPECT_THROW(decode_tile(header(9, 9, 0) + std::string(8, '\0'), "t"),
               InputError);  // future version
  // Metadata claiming an entry of 4 GB.
  std::string meta = header(2, 2, 0);
  meta[10] = static_cast<char>(0x80);  // flags high byte: metadata present
  meta += std::string("\x00\x01\x01n\xff\xff\xff\xff\x0f", 9);
  EXPECT_THROW(decode_tile(meta, "t"), InputError);
  // A kd-tree stream before 2.3 (its old decoder allocates sizes it reads).
  std::string old_kd = header(2, 2, 0);
  old_kd[8] = 1;
  old_kd += std::string("\x20\x00\x00\x00\x01\x01\x01\x09\x03\x00\x00", 11);
  try {
    decode_tile(old_kd, "scan.drc");
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("older than bitstream 2.3"), std::string::npos)
        << e.what();
  }
}

// Draco allocates every attribute's values for the header's point count
// before reading one: a few bytes claiming 16 M points of 16 float64
// components would ask for 2 GiB, and a real tile over a caller's limit
// should not be decoded at all.
TEST(TileCodec, AttributeDescriptorsAskingForTooMuchMemoryAreRefusedFirst) {
  std::string s = "DRACO";
  s += std::string("\x02\x02\x00\x00\x00\x00", 6);  // 2.2, point cloud, sequential
  const std::int32_t points = 1 << 24;
  s.append(reinterpret_cast<const char*>(&points), 4);
  s += std::string("\x01\x01", 2);                  // one decoder of one attribute
  s += std::string("\x04\x0a\x10\x00\x00\x00", 6);  // generic, float64 x16, id 0, decoder 0
  try {
    decode_tile(s, "tile.drc");
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("MiB of attribute values"), std::string::npos) << e.what();
  }
  s[19] = 3;  // three components: 384 MiB, within the budget
  EXPECT_EQ(inspect_draco(s, "t").decoded_bytes, std::uint64_t{1 << 24} * 3 * 8);
  s[19] = 0;
  EXPECT_THROW(inspect_draco(s, "t"), InputError);  // no components

  std::string wide = "DRACO";
  wide += std::string("\x02\x02\x00\x00\x00\x00", 6);
  const std::int32_t few = 1000;
  wide.append(reinterpret_cast<const char*>(&few), 4);
  wide += std::string("\x01\x02", 2);  // one decoder of two attributes
  wide += std::string("\x04\x0a\x10\x00\x00\x04\x0a\x10\x00\x01\x00\x00", 12);
  try {
    inspect_draco(wide, "scan.drc");  // 256 bytes a point, 256 kB in all
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("256 bytes a point"), std::string::npos) << e.what();
  }

  TilePoints tile = identified_tile(500, 1, {0, 0, 0}, 8.0);
  const std::string real = encode_tile(tile);
  EXPECT_LT(inspect_draco(real, "t").decoded_bytes,
            500u * 40u);  // as kMaxDecodedBytesPerPoint says
  EXPECT_EQ(decode_tile(real, "t", 500).size(), 500u);
  try {
    decode_tile(real, "scan.drc", 499);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("at most 499"), std::string::npos) << e.what();
  }
}

// ---- levels of detail -----------------------------------------------------

TEST(LevelsOfDetail, CoarseLevelsThinAndFinerLevelsAdd) {
  const TilePoints tile = identified_tile(40000, 9, {0, 0, 0}, 32.0);
  LodConfig lod;
  lod.voxel_m = {2.0, 0.5};
  const auto levels = assign_levels(tile.cloud, lod, {0, 0, 0});
  ASSERT_EQ(levels.size(), tile.size());
  const auto voxel = [&](std::size_t i, double size) {
    const Vec3f& p = tile.cloud.xyz[i];
    const Vec3d q = p.cast<double>() / size;
    return std::array<long, 3>{static_cast<long>(std::floor(q.x())),
                               static_cast<long>(std::floor(q.y())),
                               static_cast<long>(std::floor(q.z()))};
  };
  for (int l = 0; l < 2; ++l) {
    const double size = lod.voxel_m[static_cast<std::size_t>(l)];
    std::map<std::array<long, 3>, int> at_or_above;  // points of level <= l per voxel
    std::set<std::array<long, 3>> occupied;
    for (std::size_t i = 0; i < tile.size(); ++i) {
      occupied.insert(voxel(i, size));
      if (levels[i] <= l) ++at_or_above[voxel(i, size)];
    }
    // Every occupied voxel holds exactly one point of the coarser levels.
    EXPECT_EQ(at_or_above.size(), occupied.size()) << "level " << l;
    for (const auto& [v, count] : at_or_above) EXPECT_EQ(count, 1) << "level " << l;
  }
  // The full-density level holds exactly the points no thinned level kept.
  std::set<std::array<long, 3>> fine_voxels;
  std::size_t finest = 0;
  for (std::size_t i = 0; i < tile.size(); ++i) {
    fine_voxels.insert(voxel(i, 0.5));
    finest += levels[i] == 2;
  }
  EXPECT_EQ(finest, tile.size() - fine_voxels.size());
  EXPECT_GT(finest, 0u);
  const auto parts = tiles::split_levels(tile, levels, 3);
  EXPECT_EQ(parts[0].size() + parts[1].size() + parts[2].size(), tile.size());
  EXPECT_THROW(check_lod_config({{0.5, 1.0}}, "lod"), InputError);
}

TEST(LevelsOfDetail, TheResolutionKeepsOnePointPerFineVoxelAndDropsTheRest) {
  // Two copies of the same surface samples, as overlapping keyframes give.
  TilePoints tile = identified_tile(20000, 4, {0, 0, 0}, 32.0);
  const std::size_t n = tile.size();
  for (std::size_t i = 0; i < n; ++i) tile.cloud.push_back_from(tile.cloud, i);
  tile.session.insert(tile.session.end(), tile.session.begin(), tile.session.end());
  LodConfig lod;
  lod.voxel_m = {2.0, 0.5};
  lod.resolution_m = 0.1;
  const auto levels = assign_levels(tile.cloud, lod, {0, 0, 0});
  std::map<std::array<long, 3>, int> kept_per_voxel;
  std::set<std::array<long, 3>> occupied;
  std::size_t dropped = 0;
  for (std::size_t i = 0; i < tile.size(); ++i) {
    const Vec3d q = tile.cloud.xyz[i].cast<double>() / 0.1;
    const std::array<long, 3> v{static_cast<long>(std::floor(q.x())),
                                static_cast<long>(std::floor(q.y())),
                                static_cast<long>(std::floor(q.z()))};
    occupied.insert(v);
    if (levels[i] == tiles::kDroppedLevel) {
      ++dropped;
    } else {
      ++kept_per_voxel[v];
    }
  }
  // Every occupied fine voxel keeps exactly one point, whatever level it is in.
  EXPECT_EQ(kept_per_voxel.size(), occupied.size());
  for (const auto& [v, count] : kept_per_voxel) EXPECT_EQ(count, 1);
  EXPECT_GE(dropped, n);  // at least every duplicate
  const auto parts = tiles::split_levels(tile, levels, 3);
  EXPECT_EQ(parts[0].size() + parts[1].size() + parts[2].size(), occupied.size());
  EXPECT_EQ(parts[2].session.size(), parts[2].size());
  LodConfig bad = lod;
  bad.resolution_m = 0.5;  // not below the finest thinned voxel
  EXPECT_THROW(check_lod_config(bad, "lod"), InputError);
  bad.resolution_m = -0.1;
  EXPECT_THROW(check_lod_config(bad, "lod"), InputError);
}

// A plane of points on a 1 m lattice (one a 2 m voxel at level 0, the other
// three at level 1) plus `extra` points 1 cm beside lattice points, which
// only the full-density level can take.
PointCloud lattice_with_neighbours(int side, int extra) {
  PointCloud cloud;
  for (int x = 0; x < side; ++x) {
    for (int y = 0; y < side; ++y) cloud.xyz.emplace_back(x + 0.25f, y + 0.25f, 0.25f);
  }
  for (int i = 0; i < extra; ++i) {
    cloud.xyz.emplace_back(static_cast<float>(i % side) + 0.26f,
                           static_cast<float>(i / side) + 0.25f, 0.25f);
  }
  return cloud;
}

std::array<std::size_t, 3> level_counts(const std::vector<std::uint8_t>& levels) {
  std::array<std::size_t, 3> counts{0, 0, 0};
  for (std::uint8_t l : levels) ++counts.at(l);
  return counts;
}

TEST(LevelsOfDetail, ALevelTooSmallForItsOwnTileJoinsTheCoarserOne) {
  LodConfig lod;
  lod.voxel_m = {2.0, 0.5};
  // 30 x 30 lattice: 225 points at level 0, 675 at level 1.
  const auto kept = level_counts(assign_levels(lattice_with_neighbours(30, 300), lod, {0, 0, 0}));
  EXPECT_EQ(kept, (std::array<std::size_t, 3>{225, 675, 300}));
  // 100 fine points are too few for a tile of their own: they join level 1.
  const auto folded = level_counts(assign_levels(lattice_with_neighbours(30, 100), lod, {0, 0, 0}));
  EXPECT_EQ(folded, (std::array<std::size_t, 3>{225, 775, 0}));
  // A 10 x 10 lattice: level 1 (75) and level 2 (50) are both too small, and
  // fold finest first, so everything ends in level 0.
  const auto all = level_counts(assign_levels(lattice_with_neighbours(10, 50), lod, {0, 0, 0}));
  EXPECT_EQ(all, (std::array<std::size_t, 3>{150, 0, 0}));
}

// ---- builder over a store ---------------------------------------------------

// The cells a keyframe covers, computed here independently of the builder.
std::set<CellKey> expected_cells(const map::Keyframe& k, double edge) {
  std::set<CellKey> cells;
  for (std::size_t i = 0; i < k.cloud.size(); ++i) {
    const Vec3d p = k.pose * k.cloud.position(i);
    cells.insert({static_cast<std::int32_t>(std::floor(p.x() / edge)),
                  static_cast<std::int32_t>(std::floor(p.y() / edge)),
                  static_cast<std::int32_t>(std::floor(p.z() / edge))});
  }
  return cells;
}

TEST(TileBuilder, RebuildsOnlyCellsTouchedByNewOrMovedKeyframes) {
  test::TempDir dir;
  store::SqliteStore store(dir.file("map.db"));
  const map::MapInfo info = store.create_map("m");
  const map::SessionInfo session = store.create_session(info.id, "run", "spinning");
  std::vector<map::Keyframe> frames;
  std::size_t total_points = 0;
  for (int i = 0; i < 5; ++i) {
    frames.push_back(
        test::synthetic_keyframe(session.id, i, test::pose_at(70.0 * i, 5.0), 4000, 20 + i));
    frames.back().id = store.add_keyframe(frames.back());
    total_points += frames.back().cloud.size();
  }
  TileBuilder builder(store, info.id);
  std::set<CellKey> all_cells;
  for (const auto& f : frames) {
    const auto c = expected_cells(f, info.tiling.tile_edge_m);
    all_cells.insert(c.begin(), c.end());
  }
  const TileBuildStats first = builder.update();
  EXPECT_EQ(first.dirty_keyframes, 5u);
  EXPECT_EQ(first.cells_rebuilt, all_cells.size());
  EXPECT_EQ(first.points, total_points);

  const auto tiles_before = store.list_tiles(info.id);
  // Every tile written is reported with the version the store gave it.
  ASSERT_EQ(first.changes.size(), tiles_before.size());
  std::map<TileKey, std::int64_t> stored_versions;
  for (const auto& t : tiles_before) stored_versions[t.key] = t.version;
  for (const map::TileChange& change : first.changes) {
    ASSERT_TRUE(stored_versions.contains(change.key));
    EXPECT_EQ(change.version, stored_versions[change.key]);
    EXPECT_FALSE(change.removed);
  }
  std::uint64_t stored_points = 0;
  for (const auto& t : tiles_before) {
    stored_points += t.points;
    const TilePoints decoded = decode_tile(store.get_tile(info.id, t.key)->data, "tile");
    EXPECT_EQ(decoded.size(), t.points);
    for (std::uint32_t s : decoded.session) EXPECT_EQ(s, static_cast<std::uint32_t>(session.id));
  }
  EXPECT_EQ(stored_points, total_points);

  EXPECT_EQ(builder.update().cells_rebuilt, 0u) << "nothing moved, nothing rebuilt";

  // A loop closure moves keyframe 2 by 3 m: its old and new cells are rebuilt.
  std::set<CellKey> touched = expected_cells(frames[2], info.tiling.tile_edge_m);
  frames[2].pose = test::pose_at(143.0, 5.0);
  const auto moved = expected_cells(frames[2], info.tiling.tile_edge_m);
  touched.insert(moved.begin(), moved.end());
  store.update_poses({{frames[2].id, frames[2].pose}});
  const TileBuildStats second = builder.update();
  EXPECT_EQ(second.dirty_keyframes, 1u);
  EXPECT_EQ(second.cells_rebuilt, touched.size());
  EXPECT_LT(second.cells_rebuilt, all_cells.size());

  std::map<TileKey, std::int64_t> version_before;
  for (const auto& t : tiles_before) version_before[t.key] = t.version;
  stored_points = 0;
  for (const auto& t : store.list_tiles(info.id)) {
    stored_points += t.points;
    const auto before = version_before.find(t.key);
    if (touched.count(t.key.cell)) {
      EXPECT_TRUE(before == version_before.end() || t.version > before->second);
    } else {
      ASSERT_NE(before, version_before.end());
      EXPECT_EQ(t.version, before->second) << "untouched tile was rewritten";
    }
  }
  EXPECT_EQ(stored_points, total_points);
  EXPECT_TRUE(store.untiled_keyframes(info.id).empty());
}

TEST(TileBuilder, FullRebuildMatchesIncrementalContent) {
  test::TempDir dir;
  store::SqliteStore store(dir.file("map.db"));
  const map::MapInfo info = store.create_map("m");
  const auto session = store.create_session(info.id, "run", "spinning");
  for (int i = 0; i < 3; ++i) {
    store.add_keyframe(test::synthetic_keyframe(
        session.id, i, test::pose_at(20.0 * i, 0.0, 0.3 * i), 3000, 40 + i, true));
  }
  TileBuilder builder(store, info.id);
  builder.update();
  std::map<TileKey, std::uint64_t> incremental;
  for (const auto& t : store.list_tiles(info.id)) incremental[t.key] = t.points;
  const TileBuildStats full = builder.rebuild_all();
  EXPECT_EQ(full.dirty_keyframes, 3u);
  std::map<TileKey, std::uint64_t> rebuilt;
  for (const auto& t : store.list_tiles(info.id)) rebuilt[t.key] = t.points;
  EXPECT_EQ(incremental, rebuilt);
}

// ---- store files that are not ours ------------------------------------------

TEST(StoreFiles, AnotherSchemaVersionIsAClearError) {
  test::TempDir dir;
  const std::string path = dir.file("old.db");
  { store::SqliteStore store(path); }
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(db, "UPDATE waymark_schema SET version = 99", nullptr, nullptr, nullptr),
            SQLITE_OK);
  sqlite3_close(db);
  try {
    store::SqliteStore store(path);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(path + ": store schema version 99"), std::string::npos)
        << e.what();
  }
}

TEST(StoreFiles, AFileThatIsNotAStoreIsAClearError) {
  test::TempDir dir;
  const std::string text = dir.file("notes.db");
  std::ofstream(text) << "these are not the tiles you are looking for\n" << std::string(2000, 'x');
  try {
    store::SqliteStore store(text);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("not a waymark store"), std::string::npos) << e.what();
  }
  // An SQLite database of some other application.
  const std::string other = dir.file("other.db");
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(other.c_str(), &db), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(db, "CREATE TABLE t (x)", nullptr, nullptr, nullptr), SQLITE_OK);
  sqlite3_close(db);
  EXPECT_THROW(store::SqliteStore store(other), InputError);
  map::StoreOptions no_create;
  no_create.create = false;
  EXPECT_THROW(store::SqliteStore(dir.file("absent.db"), no_create), InputError);
}

}  // namespace
}  // namespace waymark::tiles
