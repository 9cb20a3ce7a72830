// Map export: every format read back (LAS also by an independent reader,
// Python's struct against the LAS 1.4 layout), filters, UTM output, 3D Tiles
// structure, and the CLI commands around it.
#include <gtest/gtest.h>

#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <iterator>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "cloud/io.hpp"
#include "cloud/las.hpp"
#include "common/error.hpp"
#include "geo/geo_frame.hpp"
#include "map/export.hpp"
#include "map/tile_builder.hpp"
#include "map_fixtures.hpp"
#include "mapping/aerial_map.hpp"
#include "store/sqlite_store.hpp"
#include "test_support.hpp"
#include "tiles/tile_codec.hpp"

namespace waymark::map {
namespace {

using nlohmann::json;

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Runs a shell command and returns its stdout ("" when it fails to start).
std::string capture(const std::string& command) {
  std::string out;
  if (FILE* p = popen(command.c_str(), "r")) {
    char buffer[4096];
    std::size_t n;
    while ((n = fread(buffer, 1, sizeof buffer, p)) > 0) out.append(buffer, n);
    pclose(p);
  }
  return out;
}

class MapExport : public ::testing::Test {
 protected:
  void SetUp() override {
    store = std::make_unique<store::SqliteStore>(dir.file("map.db"));
    info = store->create_map("city");
    sessions[0] = store->create_session(info.id, "monday", "spinning").id;
    sessions[1] = store->create_session(info.id, "tuesday", "spinning").id;
    for (int i = 0; i < 4; ++i) {
      Keyframe k = test::synthetic_keyframe(
          sessions[i / 2], i, test::pose_at(25.0 * i, 3.0, 0.2 * i), 3000, 60 + i, true);
      k.id = store->add_keyframe(k);
      for (std::size_t p = 0; p < k.cloud.size(); ++p) {
        const Vec3d q = k.pose * k.cloud.position(p);
        expected.min = expected.empty ? q : expected.min.cwiseMin(q);
        expected.max = expected.empty ? q : expected.max.cwiseMax(q);
        expected.empty = false;
      }
      total += k.cloud.size();
      frames.push_back(std::move(k));
    }
    map::TileBuilder(*store, info.id).update();
  }

  ExportStats run(ExportFormat format, const std::string& out, ExportFilter filter = {},
                  ExportCoordinates coordinates = ExportCoordinates::kMap) {
    ExportOptions options;
    options.format = format;
    options.out = out;
    options.filter = filter;
    options.coordinates = coordinates;
    return export_map(*store, info.id, options);
  }

  void expect_bounds_near(const Bounds& got, const Bounds& want, double tolerance) {
    ASSERT_FALSE(got.empty);
    EXPECT_LT((got.min - want.min).cwiseAbs().maxCoeff(), tolerance);
    EXPECT_LT((got.max - want.max).cwiseAbs().maxCoeff(), tolerance);
  }

  test::TempDir dir;
  std::unique_ptr<store::SqliteStore> store;
  MapInfo info;
  SessionId sessions[2] = {0, 0};
  std::vector<Keyframe> frames;
  Bounds expected;
  std::size_t total = 0;
};

// Tile points are within the map precision of the originals, LAS adds half
// its 1 mm step.
constexpr double kTolerance = 0.0106;

TEST_F(MapExport, LasCarriesEveryPointAndAWktCrs) {
  const std::string path = dir.file("map.las");
  const ExportStats stats = run(ExportFormat::kLas, path);
  EXPECT_EQ(stats.points, total);
  EXPECT_GT(stats.tiles, 0u);
  EXPECT_EQ(stats.bytes, std::filesystem::file_size(path));
  const io::LasHeader h = io::read_las_header(path);
  EXPECT_EQ(h.version_minor, 4);
  EXPECT_EQ(h.point_format, 7);  // the keyframes carry RGB
  EXPECT_TRUE(h.wkt_crs());
  EXPECT_EQ(h.point_count, total);
  const io::ReadResult back = io::read_cloud(path);
  EXPECT_EQ(back.cloud.size(), total);
  expect_bounds_near(back.cloud.bounds(), expected, kTolerance);
  EXPECT_NE(back.cloud.meta.crs_wkt.find("LOCAL_CS"), std::string::npos);
  EXPECT_TRUE(back.cloud.has_rgb() && back.cloud.has_label() && back.cloud.has_intensity());
}

TEST_F(MapExport, LasOpensInAnIndependentReader) {
  if (capture("python3 -c 'print(1)' 2>/dev/null") != "1\n") GTEST_SKIP() << "python3 absent";
  const std::string path = dir.file("map.las");
  run(ExportFormat::kLas, path);
  // The LAS 1.4 R15 layout read with nothing but Python's struct module.
  const std::string script = dir.file("read_las.py");
  std::ofstream(script) << R"(import json, struct, sys
b = open(sys.argv[1], 'rb').read()
assert b[:4] == b'LASF'
major, minor = b[24], b[25]
offset, = struct.unpack_from('<I', b, 96)
fmt, rec_len = struct.unpack_from('<BH', b, 104)
legacy, = struct.unpack_from('<I', b, 107)
scale = struct.unpack_from('<3d', b, 131)
off = struct.unpack_from('<3d', b, 155)
hb = struct.unpack_from('<6d', b, 179)
count, = struct.unpack_from('<Q', b, 247)
lo = [float('inf')] * 3
hi = [float('-inf')] * 3
n = 0
for rec in struct.iter_unpack('<3i%dx' % (rec_len - 12), b[offset:offset + count * rec_len]):
    n += 1
    for a in range(3):
        v = rec[a] * scale[a] + off[a]
        lo[a] = min(lo[a], v)
        hi[a] = max(hi[a], v)
print(json.dumps({'version': [major, minor], 'format': fmt & 0x3f, 'count': count, 'legacy': legacy,
                  'records': n, 'min': lo, 'max': hi,
                  'header_min': [hb[1], hb[3], hb[5]], 'header_max': [hb[0], hb[2], hb[4]]}))
)";
  const json r = json::parse(capture("python3 '" + script + "' '" + path + "'"));
  EXPECT_EQ(r["version"], json({1, 4}));
  EXPECT_EQ(r["format"], 7);
  EXPECT_EQ(r["count"], total);
  EXPECT_EQ(r["records"], total);
  EXPECT_EQ(r["legacy"], 0);  // LAS 1.4: zero for point formats 6-10
  for (int a = 0; a < 3; ++a) {
    EXPECT_NEAR(r["min"][a].get<double>(), expected.min[a], kTolerance);
    EXPECT_NEAR(r["max"][a].get<double>(), expected.max[a], kTolerance);
    EXPECT_NEAR(r["header_min"][a].get<double>(), r["min"][a].get<double>(), 1e-6);
    EXPECT_NEAR(r["header_max"][a].get<double>(), r["max"][a].get<double>(), 1e-6);
  }
}

TEST_F(MapExport, PlyAndPcdReadBack) {
  const std::string ply = dir.file("map.ply");
  EXPECT_EQ(run(ExportFormat::kPly, ply).points, total);
  const PointCloud p = io::read_cloud(ply).cloud;
  EXPECT_EQ(p.size(), total);
  expect_bounds_near(p.bounds(), expected, 0.0101);
  EXPECT_TRUE(p.has_intensity() && p.has_label() && p.has_rgb());

  const std::string pcd = dir.file("map.pcd");
  EXPECT_EQ(run(ExportFormat::kPcd, pcd).points, total);
  const PointCloud c = io::read_cloud(pcd).cloud;
  EXPECT_EQ(c.size(), total);
  expect_bounds_near(c.bounds(), expected, 0.0102);  // float coordinates
  EXPECT_TRUE(c.has_intensity() && c.has_label() && c.has_rgb());
}

TEST_F(MapExport, DrcTilesAreTheStoredOnesWithAnIndex) {
  const std::string out = dir.file("drc");
  const ExportStats stats = run(ExportFormat::kDrc, out);
  const json index = json::parse(slurp(out + "/tiles.json"));
  const auto stored = store->list_tiles(info.id);
  ASSERT_EQ(index["tiles"].size(), stored.size());
  EXPECT_EQ(stats.tiles, stored.size());
  std::uint64_t points = 0;
  for (const auto& entry : index["tiles"]) {
    const std::string bytes = slurp(out + "/" + entry["file"].get<std::string>());
    const auto key = tiles::parse_tile_key_name(
        entry["file"].get<std::string>().substr(0, entry["file"].get<std::string>().size() - 4));
    ASSERT_TRUE(key);
    EXPECT_EQ(bytes, store->get_tile(info.id, *key)->data) << "a raw tile is the stored one";
    const tiles::TilePoints t = tiles::decode_tile(bytes, "drc");
    EXPECT_EQ(t.size(), entry["points"].get<std::uint64_t>());
    EXPECT_EQ(t.cloud.origin.x(), entry["origin"][0].get<double>());
    points += t.size();
  }
  EXPECT_EQ(points, total);
}

// Reads a .pnts tile, checks its layout against the 3D Tiles 1.0 spec and
// returns its point count.
std::uint64_t check_pnts(const std::string& bytes) {
  EXPECT_EQ(bytes.substr(0, 4), "pnts");
  std::uint32_t h[7];
  std::memcpy(h, bytes.data(), sizeof h);
  EXPECT_EQ(h[1], 1u);
  EXPECT_EQ(h[2], bytes.size());
  EXPECT_EQ(bytes.size() % 8, 0u);
  EXPECT_EQ((28 + h[3]) % 8, 0u) << "feature table JSON must end on an 8-byte boundary";
  EXPECT_EQ(h[4] % 8, 0u);
  EXPECT_EQ(28 + h[3] + h[4] + h[5] + h[6], bytes.size());
  const json feature = json::parse(bytes.substr(28, h[3]));
  const json& draco = feature["extensions"]["3DTILES_draco_point_compression"];
  const std::string payload = bytes.substr(28 + h[3] + draco["byteOffset"].get<std::size_t>(),
                                           draco["byteLength"].get<std::size_t>());
  const tiles::TilePoints t = tiles::decode_tile(payload, "pnts");
  EXPECT_EQ(t.size(), feature["POINTS_LENGTH"].get<std::uint64_t>());
  EXPECT_TRUE(draco["properties"].contains("POSITION"));
  EXPECT_TRUE(draco["properties"].contains("RGB"));
  for (const auto& c : t.cloud.rgb) EXPECT_LE(std::max({c[0], c[1], c[2]}), 255);
  const json batch = json::parse(bytes.substr(28 + h[3] + h[4], h[5]));
  EXPECT_EQ(batch["Classification"]["type"], "SCALAR");
  EXPECT_TRUE(
      batch["extensions"]["3DTILES_draco_point_compression"]["properties"].contains("Intensity"));
  return t.size();
}

std::uint64_t count_content(const json& node, const std::string& root, int& contents) {
  std::uint64_t points = 0;
  if (node.contains("content")) {
    ++contents;
    points += check_pnts(slurp(root + "/" + node["content"]["uri"].get<std::string>()));
  }
  EXPECT_EQ(node["boundingVolume"]["box"].size(), 12u);
  if (node.contains("children")) {
    for (const auto& child : node["children"]) {
      EXPECT_LE(child["geometricError"].get<double>(), node["geometricError"].get<double>());
      points += count_content(child, root, contents);
    }
  }
  return points;
}

TEST_F(MapExport, ThreeDTilesHaveAValidTilesetAndDracoPnts) {
  store->set_geodetic_origin(info.id, {44.0519, -123.0867, 130.0});
  info = store->get_map(info.id);
  const std::string out = dir.file("3d");
  const ExportStats stats = run(ExportFormat::k3dTiles, out);
  const json tileset = json::parse(slurp(out + "/tileset.json"));
  EXPECT_EQ(tileset["asset"]["version"], "1.0");
  EXPECT_EQ(tileset["root"]["refine"], "ADD");
  int contents = 0;
  EXPECT_EQ(count_content(tileset["root"], out, contents), total);
  EXPECT_EQ(static_cast<std::uint64_t>(contents), stats.tiles);
  // The root transform puts the ENU origin at its ECEF position.
  const json& m = tileset["root"]["transform"];
  ASSERT_EQ(m.size(), 16u);
  const Vec3d ecef = geo::geodetic_to_ecef({44.0519, -123.0867, 130.0});
  EXPECT_NEAR(m[12].get<double>(), ecef.x(), 1e-3);
  EXPECT_NEAR(m[14].get<double>(), ecef.z(), 1e-3);
  EXPECT_NEAR(m[15].get<double>(), 1.0, 0.0);
}

TEST_F(MapExport, LasKeepsSessionsAsExtraBytesForTheIndependentReader) {
  if (!std::filesystem::exists("/usr/bin/python3")) GTEST_SKIP() << "no /usr/bin/python3";
  const std::string script = std::string(WAYMARK_SOURCE_DIR) + "/tests/tools/las_check.py";
  const auto check = [&](const std::string& path) {
    return json::parse(capture("/usr/bin/python3 '" + script + "' '" + path + "' 2>&1"), nullptr,
                       false);
  };
  const std::string path = dir.file("sessions.las");
  run(ExportFormat::kLas, path);
  const json j = check(path);
  ASSERT_TRUE(j.is_object()) << "las_check.py failed";
  EXPECT_EQ(j["points"].get<std::uint64_t>(), total);
  Bounds got;
  got.empty = false;
  for (int a = 0; a < 3; ++a) {
    got.min[a] = j["bbox_min"][a].get<double>();
    got.max[a] = j["bbox_max"][a].get<double>();
  }
  expect_bounds_near(got, expected, kTolerance);
  ASSERT_EQ(j["extra_bytes"].size(), 1u);
  const json& field = j["extra_bytes"][0];
  EXPECT_EQ(field["name"], "session");
  EXPECT_EQ(field["data_type"], 5);  // unsigned 32-bit
  EXPECT_EQ(field["distinct"], json::array({sessions[0], sessions[1]}));

  // A session filter leaves only that session's ids.
  ExportFilter tuesday;
  tuesday.sessions = {sessions[1]};
  run(ExportFormat::kLas, dir.file("tuesday.las"), tuesday);
  const json t = check(dir.file("tuesday.las"));
  ASSERT_TRUE(t.is_object());
  EXPECT_EQ(t["points"].get<std::uint64_t>(), frames[2].cloud.size() + frames[3].cloud.size());
  EXPECT_EQ(t["extra_bytes"][0]["distinct"], json::array({sessions[1]}));
  // Our own reader still reads the longer records.
  EXPECT_EQ(io::read_cloud(dir.file("tuesday.las")).cloud.size(), t["points"].get<std::size_t>());
}

TEST_F(MapExport, ThreeDTilesOpenInAnIndependentReader) {
  if (!std::filesystem::exists("/usr/bin/python3")) GTEST_SKIP() << "no /usr/bin/python3";
  if (capture("command -v draco_decoder").empty())
    GTEST_SKIP() << "draco_decoder absent (Debian package 'draco')";
  const std::string out = dir.file("3d-check");
  const ExportStats stats = run(ExportFormat::k3dTiles, out);
  const std::string script = std::string(WAYMARK_SOURCE_DIR) + "/tests/tools/tiles_check.py";
  const json j =
      json::parse(capture("/usr/bin/python3 '" + script + "' '" + out + "' 2>&1"), nullptr, false);
  ASSERT_TRUE(j.is_object()) << "tiles_check.py failed";
  std::cout << "tiles_check.py: " << j.dump() << "\n";
  EXPECT_EQ(j["points"].get<std::uint64_t>(), total);
  EXPECT_EQ(j["tiles"].get<std::uint64_t>(), stats.tiles);
  Bounds got;
  got.empty = false;
  for (int a = 0; a < 3; ++a) {
    got.min[a] = j["bbox_min"][a].get<double>();
    got.max[a] = j["bbox_max"][a].get<double>();
  }
  expect_bounds_near(got, expected, kTolerance);
  // Hierarchical, not flat: the map has more cells than a quadtree node has
  // children, and no node has more than four (cells of one column aside).
  std::set<std::pair<int, int>> columns;
  for (const auto& t : store->list_tiles(info.id)) columns.insert({t.key.cell.x, t.key.cell.y});
  ASSERT_GT(columns.size(), 4u) << "the fixture should span more than one quadtree block";
  const json tileset = json::parse(slurp(out + "/tileset.json"));
  EXPECT_LE(tileset["root"]["children"].size(), 4u);
  EXPECT_GE(j["depth"].get<int>(), 4) << "quadtree blocks above the level chains";
}

TEST_F(MapExport, FiltersSelectPoints) {
  // Level 0 only: as many points as the stored level-0 tiles hold.
  std::uint64_t level0 = 0;
  for (const auto& t : store->list_tiles(info.id)) level0 += t.key.level == 0 ? t.points : 0;
  ExportFilter coarse;
  coarse.max_level = 0;
  EXPECT_EQ(run(ExportFormat::kPly, dir.file("coarse.ply"), coarse).points, level0);
  EXPECT_GT(level0, 0u);
  EXPECT_LT(level0, total);

  // One session: the points of its keyframes.
  ExportFilter monday;
  monday.sessions = {sessions[0]};
  EXPECT_EQ(run(ExportFormat::kPly, dir.file("monday.ply"), monday).points,
            frames[0].cloud.size() + frames[1].cloud.size());

  // A time range: rebuilt from the keyframes stamped in it (100 + sequence).
  ExportFilter window;
  window.time_min = 101.5;
  window.time_max = 103.0;
  EXPECT_EQ(run(ExportFormat::kPly, dir.file("window.ply"), window).points,
            frames[2].cloud.size() + frames[3].cloud.size());

  // A box: every point inside it, and as many as the full export has there.
  Bounds box;
  box.min = Vec3d(10.0, -5.0, -10.0);
  box.max = Vec3d(40.0, 10.0, 10.0);
  box.empty = false;
  ExportFilter boxed;
  boxed.bbox = box;
  run(ExportFormat::kPly, dir.file("box.ply"), boxed);
  const PointCloud inside = io::read_cloud(dir.file("box.ply")).cloud;
  run(ExportFormat::kPly, dir.file("all.ply"));
  const PointCloud everything = io::read_cloud(dir.file("all.ply")).cloud;
  std::size_t in_box = 0;
  for (std::size_t i = 0; i < everything.size(); ++i) {
    const Vec3d p = everything.position(i);
    in_box += (p.array() >= box.min.array()).all() && (p.array() <= box.max.array()).all();
  }
  EXPECT_EQ(inside.size(), in_box);
  EXPECT_GT(in_box, 0u);
  for (std::size_t i = 0; i < inside.size(); ++i) {
    const Vec3d p = inside.position(i);
    ASSERT_TRUE((p.array() >= box.min.array() - 1e-9).all() &&
                (p.array() <= box.max.array() + 1e-9).all());
  }
}

TEST_F(MapExport, UtmNeedsAnOriginAndLandsInTheRightZone) {
  EXPECT_THROW(run(ExportFormat::kLas, dir.file("utm.las"), {}, ExportCoordinates::kUtm),
               InputError);
  const geo::Geodetic origin{44.0519, -123.0867, 130.0};
  store->set_geodetic_origin(info.id, origin);
  const std::string path = dir.file("utm.las");
  run(ExportFormat::kLas, path, {}, ExportCoordinates::kUtm);
  const PointCloud back = io::read_cloud(path).cloud;
  EXPECT_EQ(back.size(), total);
  EXPECT_NE(back.meta.crs_wkt.find("UTM zone 10N"), std::string::npos);
  EXPECT_NE(back.meta.crs_wkt.find("32610"), std::string::npos);
  // The box corners land where GeographicLib puts them (UTM is conformal, so
  // a box rotates slightly: compare the centre).
  const geo::GeoFrame frame(origin);
  const geo::Utm centre = frame.enu_to_utm(0.5 * (expected.min + expected.max), 10);
  const Bounds b = back.bounds();
  EXPECT_NEAR(0.5 * (b.min.x() + b.max.x()), centre.easting_m, 0.5);
  EXPECT_NEAR(0.5 * (b.min.y() + b.max.y()), centre.northing_m, 0.5);
}

// A flat UAV-like cloud of 20 m x 20 m, `height_m` above the map frame's
// origin (above every point of the fixture's keyframes).
PointCloud raised_square(double height_m) {
  PointCloud cloud;
  for (int i = 0; i < 80; ++i) {
    for (int j = 0; j < 80; ++j) {
      cloud.xyz.emplace_back(static_cast<float>(10.0 + 0.25 * i), static_cast<float>(0.25 * j),
                             static_cast<float>(height_m));
    }
  }
  return cloud;
}

// The centre of the box of the points at or above `height_m` (above: true)
// or below it.
Vec3d centre_of(const PointCloud& cloud, double height_m, bool above) {
  Bounds b;
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const Vec3d p = cloud.position(i);
    if ((p.z() >= height_m) != above) continue;
    b.min = b.empty ? p : b.min.cwiseMin(p);
    b.max = b.empty ? p : b.max.cwiseMax(p);
    b.empty = false;
  }
  return 0.5 * (b.min + b.max);
}

// The aerial layer lies in its map's frame. A map that gets its geodetic
// origin only after its layer was kept (the layer was made without one)
// exports the layer at the map's origin: in UTM the layer's points land
// where the map's frame puts them, and a directory export georeferences the
// layer's folder like the map's own.
TEST_F(MapExport, AnAerialLayerKeptBeforeItsMapHadAnOriginExportsAtTheMapsOrigin) {
  const double height = 60.0;
  const PointCloud uav = raised_square(height);
  const mapping::AerialLayerInfo layer =
      mapping::keep_aerial_layer(*store, info, uav, Eigen::Matrix4d::Identity());
  const geo::Geodetic origin{44.0519, -123.0867, 130.0};
  store->set_geodetic_origin(info.id, origin);
  info = store->get_map(info.id);
  ExportOptions options;
  options.layers = {{layer.layer.id, "aerial"}};

  // One LAS file in UTM: the map's points and the layer's, each where the
  // map's frame puts them.
  options.format = ExportFormat::kLas;
  options.out = dir.file("utm.las");
  options.coordinates = ExportCoordinates::kUtm;
  export_map(*store, info.id, options);
  const PointCloud back = io::read_cloud(options.out).cloud;
  ASSERT_EQ(back.size(), total + uav.size());
  const geo::GeoFrame frame(origin);
  const auto expect_at = [&](const Vec3d& got, const Vec3d& map_point, const char* what) {
    const geo::Utm want = frame.enu_to_utm(map_point, 10);
    EXPECT_NEAR(got.x(), want.easting_m, 0.05) << what;
    EXPECT_NEAR(got.y(), want.northing_m, 0.05) << what;
    EXPECT_NEAR(got.z(), want.h_m, 0.05) << what;
  };
  // Heights in UTM are above the ellipsoid: the map frame's plus about h_m.
  const double below_layer = height - 1.0;
  const double below_layer_utm = origin.h_m + below_layer;
  expect_at(centre_of(back, below_layer_utm, true), centre_of(uav, below_layer, true), "layer");
  expect_at(centre_of(back, below_layer_utm, false), 0.5 * (expected.min + expected.max), "map");

  // A directory export in UTM writes the layer as an export of its own.
  options.format = ExportFormat::kDrc;
  options.out = dir.file("drc");
  ASSERT_NO_THROW(export_map(*store, info.id, options));
  for (const std::string folder : {"", "/aerial"}) {
    const json index = json::parse(slurp(options.out + folder + "/tiles.json"));
    ASSERT_TRUE(index["geodetic_origin"].is_object()) << "no origin in '" << folder << "'";
    EXPECT_DOUBLE_EQ(index["geodetic_origin"]["lat_deg"].get<double>(), origin.lat_deg);
    EXPECT_DOUBLE_EQ(index["geodetic_origin"]["lon_deg"].get<double>(), origin.lon_deg);
  }

  // 3D Tiles: the layer's root transform is the map's.
  options.format = ExportFormat::k3dTiles;
  options.coordinates = ExportCoordinates::kMap;
  options.out = dir.file("3d");
  export_map(*store, info.id, options);
  const json map_root = json::parse(slurp(options.out + "/tileset.json"))["root"];
  const json layer_root = json::parse(slurp(options.out + "/aerial/tileset.json"))["root"];
  ASSERT_TRUE(map_root.contains("transform"));
  ASSERT_TRUE(layer_root.contains("transform")) << "the layer's tileset is not georeferenced";
  EXPECT_EQ(layer_root["transform"], map_root["transform"]);

  // Kept again, the layer's own row takes the map's origin.
  const mapping::AerialLayerInfo again =
      mapping::keep_aerial_layer(*store, info, uav, Eigen::Matrix4d::Identity());
  ASSERT_TRUE(again.layer.origin);
  EXPECT_DOUBLE_EQ(again.layer.origin->lat_deg, origin.lat_deg);
  EXPECT_DOUBLE_EQ(again.layer.origin->h_m, origin.h_m);
}

TEST_F(MapExport, BadRequestsAreClearErrors) {
  ExportFilter deep;
  deep.max_level = 7;
  EXPECT_THROW(run(ExportFormat::kLas, dir.file("x.las"), deep), InputError);
  EXPECT_THROW(run(ExportFormat::kLas, dir.file("no/such/dir/x.las")), InputError);
  ExportFilter backwards;
  backwards.time_min = 5;
  backwards.time_max = 1;
  EXPECT_THROW(run(ExportFormat::kPly, dir.file("x.ply"), backwards), InputError);
  EXPECT_FALSE(export_format_from_name("obj"));
  EXPECT_EQ(export_format_from_name("3dtiles"), ExportFormat::k3dTiles);
}

TEST_F(MapExport, CliExportsAndWritesPoses) {
  store->put_scans(sessions[0], {{0, 100.0, frames[0].id, Eigen::Isometry3d::Identity()},
                                 {1, 100.5, frames[0].id, test::pose_at(1.0, 0.0)},
                                 {2, 101.0, frames[1].id, Eigen::Isometry3d::Identity()}});
  const std::string db = dir.file("map.db");
  const auto e = test::run_cli("map export --store '" + db + "' --map city --format las --out '" +
                               dir.file("cli.las") + "' --json");
  ASSERT_EQ(e.exit_code, 0) << e.err;
  const json j = json::parse(e.out);
  EXPECT_EQ(j["points"], total);
  EXPECT_GT(j["bytes"].get<std::uint64_t>(), 0u);
  EXPECT_GT(j["tiles"].get<std::uint64_t>(), 0u);

  const auto p =
      test::run_cli("map poses --store '" + db + "' --map city --session " +
                    std::to_string(sessions[0]) + " --out '" + dir.file("poses.txt") + "' --json");
  ASSERT_EQ(p.exit_code, 0) << p.err;
  EXPECT_EQ(json::parse(p.out)["keyframes"], 2);
  std::ifstream poses(dir.file("poses.txt"));
  std::vector<std::vector<double>> rows;
  for (std::string line; std::getline(poses, line);) {
    std::istringstream in(line);
    rows.emplace_back(std::istream_iterator<double>(in), std::istream_iterator<double>());
  }
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_EQ(rows[0].size(), 12u);
  EXPECT_NEAR(rows[0][3], 0.0, 1e-9);  // relative to the first scan
  EXPECT_NEAR(rows[1][3], 1.0, 1e-9);
  // The third scan sits at keyframe 1: 25 m along x, turned by 0.2 rad.
  EXPECT_NEAR(rows[2][3], 25.0, 1e-6);

  EXPECT_EQ(test::run_cli("map export --store '" + db + "' --map nowhere --format las --out x.las")
                .exit_code,
            1);
  EXPECT_EQ(test::run_cli("map export --store '" + dir.file("absent.db") +
                          "' --map city --format las --out x.las")
                .exit_code,
            1);
  EXPECT_EQ(
      test::run_cli("map export --store '" + db + "' --map city --format obj --out x").exit_code,
      2);
  EXPECT_EQ(test::run_cli("map fly").exit_code, 2);
}

TEST(TileEncodeCli, ReportsSizeSpeedAndAnErrorWithinThePrecision) {
  test::TempDir dir;
  PointCloud cloud = test::synthetic_cloud(20000, 5, true);
  cloud.origin = {1000.0, 2000.0, 50.0};
  const std::string path = dir.file("cloud.ply");
  io::write_cloud(path, cloud);
  const auto r = test::run_cli("tile-encode '" + path + "' --precision 0.005 --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json j = json::parse(r.out);
  EXPECT_EQ(j["points"], 20000);
  EXPECT_GT(j["bytes"].get<std::uint64_t>(), 0u);
  EXPECT_LE(j["max_error_m"].get<double>(), 0.005);
  EXPECT_GT(j["max_error_m"].get<double>(), 0.0);
  EXPECT_EQ(j["unmatched_points"], 0);
  EXPECT_GT(j["encode_mpts_s"].get<double>(), 0.0);
  EXPECT_GT(j["decode_mpts_s"].get<double>(), 0.0);
  EXPECT_EQ(test::run_cli("tile-encode '" + path + "' --precision -1").exit_code, 2);
  EXPECT_EQ(test::run_cli("tile-encode '" + dir.file("missing.ply") + "'").exit_code, 1);
}

}  // namespace
}  // namespace waymark::map

namespace waymark::map {
namespace {

TEST(MapBuildCli, TwoSessionsOfRealScansBecomeKeyframesAndTiles) {
  WAYMARK_SHARED_FILE(kitti, "kitti00/velodyne");
  test::TempDir dir;
  const std::string db = dir.file("map.db");
  // Two sessions of the same scans: a session is named after its folder, so
  // the one sequence is reached through two folders of different names.
  const std::string first_dir = dir.file("first"), second_dir = dir.file("second");
  std::filesystem::create_directory_symlink(kitti.parent_path(), first_dir);
  std::filesystem::create_directory_symlink(kitti.parent_path(), second_dir);
  const auto r = test::run_cli("map build '" + first_dir + "' '" + second_dir + "' --store '" + db +
                               "' --map kitti --keyframe-voxel 0.2 --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json j = json::parse(r.out);
  EXPECT_EQ(j["sessions"], 2);
  EXPECT_EQ(j["scans"], 4);
  EXPECT_EQ(j["failed_frames"], 0);
  EXPECT_GE(j["keyframes"].get<int>(), 2);
  EXPECT_GT(j["tile_points"].get<std::uint64_t>(), 10000u);

  store::SqliteStore store(db);
  const MapInfo info = *store.find_map("kitti");
  EXPECT_EQ(store.list_sessions(info.id).size(), 2u);
  EXPECT_EQ(store.list_scans(j["session_ids"][0].get<SessionId>()).size(), 2u);
  EXPECT_TRUE(store.untiled_keyframes(info.id).empty());
  std::uint64_t keyframe_points = 0;
  for (const auto& k : store.list_keyframes(info.id)) keyframe_points += k.points;
  EXPECT_EQ(j["keyframe_points_tiled"].get<std::uint64_t>(), keyframe_points);
  // Both sessions are the same scans at the same poses: the map resolution
  // (5 cm) keeps one of each pair of coinciding points, and keyframes thinned
  // at 20 cm have few other points within 5 cm of each other.
  const auto tile_points = j["tile_points"].get<std::uint64_t>();
  EXPECT_LE(tile_points, keyframe_points / 2);
  // One folder twice is one session twice: refused.
  const auto twice = test::run_cli("map build '" + first_dir + "' '" + first_dir + "' --store '" +
                                   db + "' --map kitti");
  EXPECT_EQ(twice.exit_code, 2);
  EXPECT_NE(twice.err.find("twice"), std::string::npos) << twice.err;
  EXPECT_GT(tile_points, keyframe_points * 2 / 5);
  // Each session's second scan moved forward by about a metre (KITTI at 10 Hz).
  const auto scans = store.list_scans(j["session_ids"][1].get<SessionId>());
  const auto first = store.get_keyframe(scans[0].keyframe).pose * scans[0].keyframe_T_scan;
  const auto second = store.get_keyframe(scans[1].keyframe).pose * scans[1].keyframe_T_scan;
  EXPECT_GT((second.translation() - first.translation()).norm(), 0.3);
  EXPECT_LT((second.translation() - first.translation()).norm(), 3.0);
}

}  // namespace
}  // namespace waymark::map
