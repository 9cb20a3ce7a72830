// bench_tiles: map tile compression and incremental rebuilds. Prints one
// JSON object.
//
// 1. Real airborne LiDAR (../shared/data/airborne/autzen_trim.las, 110,000
//    points, 0.01 ft scale): the points encoded as map tiles at the file's own
//    0.01 ft step with intensity, classification and RGB, against the file as
//    raw LAS and as LAZ (autzen_trim.laz, its size on disk). Throughput is
//    thread CPU time on one core.
// 2. A simulated 2 km urban loop (streets, facades, poles) as keyframes in a
//    store: tiles at 1 cm, then a loop closure moving half the keyframes and
//    the incremental rebuild (only dirty cells).
#include <time.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <nlohmann/json.hpp>
#include <random>
#include <set>

#include "bench_record.hpp"
#include "cloud/io.hpp"
#include "map/tile_builder.hpp"
#include "store/sqlite_store.hpp"
#include "tiles/cloud_tiling.hpp"

namespace {

using nlohmann::ordered_json;
using namespace waymark;

constexpr double kFeetPerMetre = 1.0 / 0.3048;
// LASzip's published decoding speed, million points per second (1-3).
constexpr double kLaszipDecodeMptsHigh = 3.0;

std::filesystem::path shared_data() {
  if (const char* env = std::getenv("WAYMARK_SHARED_DATA")) return env;
  return std::filesystem::path(WAYMARK_SOURCE_DIR) / ".." / "shared" / "data";
}

std::uint64_t bytes_on_disk(const std::filesystem::path& p) {
  std::error_code ec;
  const auto n = std::filesystem::file_size(p, ec);
  return ec ? 0 : static_cast<std::uint64_t>(n);
}

double per_point(std::uint64_t bytes, std::uint64_t points) {
  return points ? static_cast<double>(bytes) / static_cast<double>(points) : 0.0;
}

ordered_json report_json(const tiles::CloudTilingReport& r, bool breakdown) {
  ordered_json j;
  j["tiles"] = r.tiles;
  j["bytes"] = r.bytes;
  j["bytes_per_point"] = per_point(r.bytes, r.points);
  if (breakdown) {
    const tiles::TileByteBreakdown& b = r.breakdown;
    j["bytes_per_point_by_attribute"] = {{"position_with_header", per_point(b.position, r.points)},
                                         {"rgb", per_point(b.rgb, r.points)},
                                         {"intensity", per_point(b.intensity, r.points)},
                                         {"classification", per_point(b.label, r.points)},
                                         {"session", per_point(b.session, r.points)}};
  }
  j["encode_mpts_s"] = r.encode_mpts_s();
  j["decode_mpts_s"] = r.decode_mpts_s();
  j["max_error_ft"] = r.max_error;
  j["unmatched_points"] = r.unmatched;
  return j;
}

ordered_json airborne() {
  const auto las = shared_data() / "airborne" / "autzen_trim.las";
  const auto laz = shared_data() / "airborne" / "autzen_trim.laz";
  ordered_json j;
  j["data"] = "airborne/autzen_trim.las";
  if (!std::filesystem::exists(las)) {
    j["skipped"] = "shared data absent";
    return j;
  }
  PointCloud cloud = io::read_cloud(las.string()).cloud;
  // The map keeps intensity, label and RGB; GPS time is not a tile attribute.
  cloud.fields &= ~kTime;
  cloud.time.clear();
  const double n = static_cast<double>(cloud.size());
  j["points"] = cloud.size();
  j["fields"] = cloud.field_names();
  j["precision"] = "the file's own 0.01 ft quantisation step (lossless re-quantisation)";
  j["raw_las_bytes"] = bytes_on_disk(las);
  j["raw_las_bytes_per_point"] = static_cast<double>(bytes_on_disk(las)) / n;
  j["laz_bytes"] = bytes_on_disk(laz);
  j["laz_bytes_per_point"] = static_cast<double>(bytes_on_disk(laz)) / n;
  j["laz_carries_more"] = "GPS time, returns, scan angle, user data, point source id";
  j["tiles_carry_more"] = "a session id a point (one session: costs next to nothing)";

  tiles::CloudTilingOptions base;
  base.codec.step = cloud.meta.las_scale.x();                      // 0.01 ft
  base.codec.grid_anchor = cloud.meta.las_offset;                  // the file's own grid
  base.lod.voxel_m = {1.0 * kFeetPerMetre, 0.25 * kFeetPerMetre};  // the map's levels, in feet
  base.timing_passes = 5;
  using tiles::TileMethod;
  using tiles::TileOrder;
  struct Variant {
    const char* name;
    double edge_ft;
    bool lod;
    TileMethod method;
    TileOrder order;
    int speed;
    bool breakdown;
  };
  constexpr double k32 = 32.0 * kFeetPerMetre, k128 = 128.0 * kFeetPerMetre, kAll = 1200.0;
  const Variant variants[] = {
      {"one_tile", kAll, false, TileMethod::kSequential, TileOrder::kChain, 5, true},
      {"one_tile_hilbert", kAll, false, TileMethod::kSequential, TileOrder::kHilbert, 5, true},
      {"one_tile_speed0", kAll, false, TileMethod::kSequential, TileOrder::kChain, 0, false},
      {"one_tile_speed10", kAll, false, TileMethod::kSequential, TileOrder::kChain, 10, false},
      {"one_tile_kd_tree_speed0", kAll, false, TileMethod::kKdTree, TileOrder::kChain, 0, true},
      {"map_tiles_128m", k128, false, TileMethod::kSequential, TileOrder::kChain, 5, true},
      {"map_tiles_128m_hilbert", k128, false, TileMethod::kSequential, TileOrder::kHilbert, 5,
       false},
      {"map_tiles_32m", k32, false, TileMethod::kSequential, TileOrder::kChain, 5, true},
      {"map_tiles_32m_hilbert", k32, false, TileMethod::kSequential, TileOrder::kHilbert, 5, false},
      {"map_tiles_32m_lod", k32, true, TileMethod::kSequential, TileOrder::kChain, 5, true},
      {"map_tiles_32m_lod_hilbert", k32, true, TileMethod::kSequential, TileOrder::kHilbert, 5,
       true},
  };
  ordered_json results;
  const auto run = [&](const Variant& v, const std::vector<double>& voxels) {
    tiles::CloudTilingOptions o = base;
    o.lod.voxel_m = voxels;
    o.tile_edge = v.edge_ft;
    o.levels_of_detail = v.lod;
    o.codec.method = v.method;
    o.codec.order = v.order;
    o.codec.speed = v.speed;
    o.measure_attributes = v.breakdown;
    ordered_json r = report_json(tiles::encode_cloud_as_tiles(cloud, o), v.breakdown);
    r["edge_ft"] = v.edge_ft;
    r["levels_of_detail"] = v.lod;
    r["method"] = v.method == TileMethod::kKdTree ? "kd-tree" : "sequential";
    if (v.method == TileMethod::kSequential)
      r["order"] = v.order == TileOrder::kChain ? "chain" : "hilbert";
    r["draco_speed"] = v.speed;
    r["no_larger_than_laz"] =
        r["bytes"].get<std::uint64_t>() <= j["laz_bytes"].get<std::uint64_t>();
    r["decode_vs_laszip_3mpts"] = r["decode_mpts_s"].get<double>() / kLaszipDecodeMptsHigh;
    r["level_voxels_ft"] = voxels;
    results[v.name] = r;
  };
  for (const Variant& v : variants) run(v, base.lod.voxel_m);
  // What `waymark tile-encode --step 0.01 --edge 105` measures: the map's
  // voxel sizes read in the file's unit (1 ft and 0.25 ft), the tiling the
  // web figure of issue 15 is quoted at.
  run({"map_tiles_105ft_lod_ft_voxels", 105.0, true, TileMethod::kSequential, TileOrder::kChain, 5,
       true},
      {1.0, 0.25});
  j["tiles"] = results;
  j["laszip_published_decode_mpts_s"] = "1-3";
  return j;
}

// ---- a simulated urban loop ---------------------------------------------------

struct Street {
  // A rectangular loop, 600 x 400 m (2 km), buildings set back 12 m.
  static constexpr double kWidth = 600.0, kHeight = 400.0, kSetback = 12.0;

  static Eigen::Vector3d at(double s, double& heading) {
    const double legs[4] = {kWidth, kHeight, kWidth, kHeight};
    const Eigen::Vector3d corners[4] = {
        {0, 0, 0}, {kWidth, 0, 0}, {kWidth, kHeight, 0}, {0, kHeight, 0}};
    s = std::fmod(s, 2 * (kWidth + kHeight));
    for (int leg = 0; leg < 4; ++leg) {
      if (s <= legs[leg] || leg == 3) {
        heading = leg * M_PI / 2;
        return corners[leg] + s * Eigen::Vector3d(std::cos(heading), std::sin(heading), 0);
      }
      s -= legs[leg];
    }
    return corners[0];
  }
};

// One keyframe's points in its own frame: ground, both facades, some poles.
PointCloud street_scan(std::mt19937& rng, std::size_t n) {
  std::uniform_real_distribution<double> along(-30.0, 30.0),
      across(-Street::kSetback, Street::kSetback), height(0.0, 15.0), unit(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.01);
  PointCloud c;
  c.enable(kIntensity | kLabel);
  for (std::size_t i = 0; i < n; ++i) {
    const double kind = unit(rng);
    Eigen::Vector3d p;
    std::uint16_t label = 1;
    if (kind < 0.5) {
      p = {along(rng), across(rng), -1.8 + noise(rng)};  // road and pavement, sensor 1.8 m up
    } else if (kind < 0.95) {
      const double side = unit(rng) < 0.5 ? -1.0 : 1.0;
      p = {along(rng), side * Street::kSetback + noise(rng), -1.8 + height(rng)};
      label = 2;
    } else {
      const double pole = std::floor(along(rng) / 10.0) * 10.0;  // every 10 m
      p = {pole + noise(rng), 8.0 + noise(rng), -1.8 + 6.0 * unit(rng)};
      label = 3;
    }
    c.xyz.push_back(p.cast<float>());
    c.intensity.push_back(static_cast<float>(20 + 60 * label + static_cast<int>(unit(rng) * 30)));
    c.label.push_back(label);
  }
  return c;
}

double thread_cpu_seconds() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

ordered_json urban(tiles::TileOrder order) {
  constexpr double kLoopM = 2 * (Street::kWidth + Street::kHeight);
  constexpr double kSpacingM = 10.0;
  constexpr std::size_t kPointsPerKeyframe = 12000;
  std::string dir_template =
      (std::filesystem::temp_directory_path() / "waymark-bench-tiles-XXXXXX").string();
  if (mkdtemp(dir_template.data()) == nullptr)
    throw std::runtime_error("cannot create a temporary directory");
  const std::filesystem::path dir = dir_template;
  ordered_json j;
  {
    map::StoreOptions fast;
    fast.sync_every_commit = false;  // a benchmark, not a crash test
    store::SqliteStore store((dir / "urban.db").string(), fast);
    const map::MapInfo info = store.create_map("urban-loop");
    const map::SessionId session = store.create_session(info.id, "sim", "spinning").id;
    std::mt19937 rng(2024);
    std::vector<map::KeyframeId> ids;
    std::uint64_t points = 0;
    {
      map::Transaction tx(store);
      for (double s = 0; s < kLoopM; s += kSpacingM) {
        map::Keyframe k;
        k.session = session;
        k.sequence = static_cast<std::int64_t>(ids.size());
        k.timestamp = static_cast<double>(ids.size());
        double heading = 0;
        k.pose.translation() = Street::at(s, heading);
        k.pose.linear() = Eigen::AngleAxisd(heading, Eigen::Vector3d::UnitZ()).toRotationMatrix();
        k.cloud = street_scan(rng, kPointsPerKeyframe);
        points += k.cloud.size();
        ids.push_back(store.add_keyframe(k));
      }
      tx.commit();
    }
    map::TileBuilderOptions build_options;
    build_options.order = order;
    map::TileBuilder builder(store, info.id, build_options);
    double cpu_start = thread_cpu_seconds();
    const map::TileBuildStats build = builder.update();
    const double build_cpu = thread_cpu_seconds() - cpu_start;
    std::uint64_t bytes = 0;
    std::set<tiles::CellKey> cells;
    for (const auto& t : store.list_tiles(info.id)) {
      bytes += t.bytes;
      cells.insert(t.key.cell);
    }
    j["loop_m"] = kLoopM;
    j["keyframes"] = ids.size();
    j["points"] = points;
    j["precision_m"] = info.tiling.precision_m;
    j["tile_edge_m"] = info.tiling.tile_edge_m;
    j["cells"] = cells.size();
    j["tiles"] = build.tiles_written;
    j["bytes"] = bytes;
    j["bytes_per_point"] = static_cast<double>(bytes) / static_cast<double>(points);
    j["order"] = order == tiles::TileOrder::kChain ? "chain" : "hilbert";
    j["build_s"] = build.ms / 1000.0;
    j["build_cpu_s"] = build_cpu;

    // A loop closure: the second half of the loop bends by up to 0.8 m and 0.3 deg.
    std::vector<std::pair<map::KeyframeId, Eigen::Isometry3d>> moved;
    for (std::size_t i = ids.size() / 2; i < ids.size(); ++i) {
      const double f =
          static_cast<double>(i - ids.size() / 2) / static_cast<double>(ids.size() / 2);
      Eigen::Isometry3d correction = Eigen::Isometry3d::Identity();
      correction.translation() = Eigen::Vector3d(0.8 * f, -0.5 * f, 0.0);
      correction.linear() =
          Eigen::AngleAxisd(0.3 * M_PI / 180 * f, Eigen::Vector3d::UnitZ()).toRotationMatrix();
      moved.emplace_back(ids[i], correction * store.get_keyframe(ids[i]).pose);
    }
    store.update_poses(moved);
    cpu_start = thread_cpu_seconds();
    const map::TileBuildStats rebuild = builder.update();
    const double rebuild_cpu = thread_cpu_seconds() - cpu_start;
    j["loop_closure"] = {
        {"keyframes_moved", moved.size()},        {"dirty_keyframes", rebuild.dirty_keyframes},
        {"cells_rebuilt", rebuild.cells_rebuilt}, {"cells_total", cells.size()},
        {"tiles_written", rebuild.tiles_written}, {"rebuild_s", rebuild.ms / 1000.0},
        {"rebuild_cpu_s", rebuild_cpu},           {"points_rebuilt", rebuild.points}};
  }
  std::error_code ec;
  std::filesystem::remove_all(dir, ec);
  return j;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    ordered_json out;
    out["invocation"] = bench::invocation<ordered_json>(argc, argv);
    out["benchmark"] = "tiles";
    out["airborne"] = airborne();
    out["urban_loop"] = urban(tiles::TileOrder::kChain);
    out["urban_loop_hilbert"] = urban(tiles::TileOrder::kHilbert);
    std::cout << out.dump(2) << std::endl;
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "bench_tiles: " << e.what() << "\n";
    return 1;
  }
}
