// waymark map SUBCOMMAND: work with the maps in a store.
//   build   run sequences through odometry into keyframes, sessions and tiles
//   export  write a map (or part of it) as LAS, PLY, PCD, Draco tiles or 3D Tiles
//   poses   write the optimised pose of every scan of a session
#include <algorithm>
#include <array>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <set>
#include <sstream>

#include "args.hpp"
#include "cloud/io.hpp"
#include "cloud/sequence.hpp"
#include "commands.hpp"
#include "common/error.hpp"
#include "eval/trajectory.hpp"
#include "map/export.hpp"
#include "mapping/loop_closure.hpp"
#include "mapping/map_builder.hpp"
#include "odometry/odometry.hpp"
#include "output.hpp"
#include "segment/segment.hpp"

namespace waymark::cli {

namespace {

std::vector<double> parse_numbers(const std::string& text, const std::string& option) {
  std::vector<double> values;
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, ',')) {
    char* end = nullptr;
    const double v = std::strtod(item.c_str(), &end);
    if (item.empty() || end != item.c_str() + item.size() || !std::isfinite(v)) {
      throw UsageError("--" + option + " expects comma-separated numbers, got '" + text + "'");
    }
    values.push_back(v);
  }
  return values;
}

mapping::StoreFactory existing_store(const ArgParser& parser) {
  map::StoreOptions options;
  options.create = false;
  return mapping::store_factory(parser.require("store"), options);
}

map::MapInfo find_map(mapping::MapBuilder& builder, const std::string& name) {
  const auto info = builder.find_map(name);
  if (!info) throw InputError(builder.location(), "no map named '" + name + "'");
  return *info;
}

map::ExportFilter parse_filter(const ArgParser& parser) {
  map::ExportFilter filter;
  if (const auto box = parser.get("bbox")) {
    const auto v = parse_numbers(*box, "bbox");
    if (v.size() != 6) throw UsageError("--bbox expects minx,miny,minz,maxx,maxy,maxz");
    Bounds b;
    b.min = Vec3d(v[0], v[1], v[2]);
    b.max = Vec3d(v[3], v[4], v[5]);
    b.empty = false;
    if ((b.min.array() > b.max.array()).any())
      throw UsageError("--bbox minimum exceeds its maximum");
    filter.bbox = b;
  }
  filter.max_level = static_cast<int>(parser.get_int("level", -1));
  if (filter.max_level < -1) throw UsageError("--level must be 0 or more");
  if (const auto sessions = parser.get("sessions")) {
    for (double s : parse_numbers(*sessions, "sessions")) {
      if (s != std::floor(s) || s < 1) throw UsageError("--sessions expects session ids");
      filter.sessions.push_back(static_cast<map::SessionId>(s));
    }
  }
  if (const auto time = parser.get("time")) {
    const auto v = parse_numbers(*time, "time");
    if (v.size() != 2 || v[0] > v[1])
      throw UsageError("--time expects START,END with START <= END");
    filter.time_min = v[0];
    filter.time_max = v[1];
  }
  return filter;
}

int run_export(const Args& args) {
  ArgParser parser(
      "map export",
      "--store FILE --map NAME --format las|ply|pcd|drc|3dtiles --out PATH [filters] [--json]");
  parser.flag("json", "print one JSON object on stdout")
      .option("store", "the map store (a file, or sqlite:FILE)")
      .option("map", "name of the map")
      .option("format", "las, ply, pcd, drc (a directory of Draco tiles) or 3dtiles (a directory)")
      .option("out", "output file (las, ply, pcd) or directory (drc, 3dtiles)")
      .option("bbox", "only points in this map-frame box: minx,miny,minz,maxx,maxy,maxz")
      .integer("level", "only levels of detail 0..N (0 is the coarsest)", std::nullopt, 0, 30)
      .option("sessions", "only these sessions: ID[,ID...]")
      .option("time", "only keyframes stamped in START,END (seconds)")
      .choice("crs", "coordinates: map (default) or utm (needs a geodetic origin)", "map",
              {"map", "utm"})
      .number("las-scale", "LAS quantisation step in metres", "0.001", 0.00001, 1);
  parser.parse(args);
  if (parser.help_requested()) {
    std::cout << parser.usage();
    return 0;
  }
  map::ExportOptions options;
  const std::string format = parser.require("format");
  const auto parsed = map::export_format_from_name(format);
  if (!parsed) throw UsageError("unknown --format '" + format + "'");
  options.format = *parsed;
  options.out = parser.require("out");
  options.filter = parse_filter(parser);
  const std::string crs = *parser.get("crs");
  if (crs != "map" && crs != "utm") throw UsageError("--crs must be map or utm");
  options.coordinates = crs == "utm" ? map::ExportCoordinates::kUtm : map::ExportCoordinates::kMap;
  options.las_scale = parser.get_double("las-scale", 0.001);
  if (!(options.las_scale > 0)) throw UsageError("--las-scale must be positive");
  const std::string map_name = parser.require("map");

  mapping::MapBuilder builder(existing_store(parser));
  const map::MapInfo info = find_map(builder, map_name);
  const map::ExportStats stats = builder.export_map(info.id, options);
  Json j;
  j["map"] = info.name;
  j["format"] = format;
  j["out"] = options.out;
  j["points"] = stats.points;
  j["bytes"] = stats.bytes;
  j["tiles"] = stats.tiles;
  j["map_version"] = info.version;
  if (parser.has("json")) {
    print_json(j);
  } else {
    std::printf("exported %llu points from %llu tiles to %s (%llu bytes)\n",
                static_cast<unsigned long long>(stats.points),
                static_cast<unsigned long long>(stats.tiles), options.out.c_str(),
                static_cast<unsigned long long>(stats.bytes));
  }
  return 0;
}

int run_poses(const Args& args) {
  ArgParser parser(
      "map poses",
      "--store FILE --map NAME --session ID --out POSES [--format kitti|tum] [--frame first|map] "
      "[--json]");
  parser.flag("json", "print one JSON object on stdout")
      .option("store", "the map store (a file, or sqlite:FILE)")
      .option("map", "name of the map")
      .integer("session", "session id", std::nullopt, 0, 9223372036854775807)
      .option("out", "pose file to write")
      .option("format", "kitti (12 numbers a line) or tum (t tx ty tz qx qy qz qw)", "kitti")
      .choice("frame",
              "first: relative to the session's first scan (KITTI convention); map: map frame",
              "first", {"first", "map"});
  parser.parse(args);
  if (parser.help_requested()) {
    std::cout << parser.usage();
    return 0;
  }
  const std::string format = *parser.get("format");
  if (format != "kitti" && format != "tum") throw UsageError("--format must be kitti or tum");
  const std::string frame = *parser.get("frame");
  if (frame != "first" && frame != "map") throw UsageError("--frame must be first or map");
  const long session_id = parser.get_int("session", -1);
  if (session_id < 1) throw UsageError("--session needs a session id");
  const std::string out_path = parser.require("out");
  const std::string map_name = parser.require("map");

  mapping::MapBuilder builder(existing_store(parser));
  const map::MapInfo info = find_map(builder, map_name);
  const std::vector<mapping::ScanPoseInMap> poses = builder.scan_poses(info.id, session_id);
  const Eigen::Isometry3d first_inverse = frame == "first" && !poses.empty()
                                              ? poses.front().pose.inverse()
                                              : Eigen::Isometry3d::Identity();
  eval::Trajectory trajectory;
  for (const mapping::ScanPoseInMap& p : poses) {
    trajectory.stamps.push_back(p.timestamp);
    trajectory.poses.push_back(first_inverse * p.pose);
  }
  eval::write_trajectory(out_path, trajectory,
                         format == "tum" ? eval::PoseFormat::kTum : eval::PoseFormat::kKitti);

  Json j;
  j["map"] = info.name;
  j["session"] = session_id;
  j["keyframes"] = builder.keyframe_count(info.id, session_id);
  j["poses"] = poses.size();
  j["out"] = out_path;
  if (parser.has("json")) {
    print_json(j);
  } else {
    std::printf("wrote %zu poses of session %ld to %s\n", poses.size(), session_id,
                out_path.c_str());
  }
  return 0;
}

// ---- map build ----------------------------------------------------------------

namespace fs = std::filesystem;

struct SessionRun {
  map::SessionId id = 0;
  std::string name;
  std::int64_t resumed_from = 0;
  std::size_t scans = 0;  // processed in this run
  std::size_t failed = 0;
  std::size_t keyframes = 0;  // the session holds, after this run
};

// One sequence into its session, resuming after the session's last durable
// scan: scan i of the folder is the session's sequence number i.
SessionRun build_session(mapping::MapBuilder& builder, map::MapId map, const std::string& input,
                         const mapping::SessionOptions& options) {
  const io::ScanSequence sequence(input);
  const auto session = builder.open_session(map, sequence.name(), options);
  SessionRun run;
  run.id = session->info().id;
  run.name = sequence.name();
  run.resumed_from = session->resumed_from();
  for (auto i = static_cast<std::size_t>(session->next_sequence()); i < sequence.size(); ++i) {
    io::SequenceScan scan;
    try {
      scan = sequence.read(i);
    } catch (const InputError& e) {
      std::cerr << "warning: " << e.what() << " (scan skipped)\n";
    }
    if (!scan.warning.empty() && i == 0) std::cerr << "warning: " << scan.warning << "\n";
    const mapping::ScanResult r = session->add_scan(scan.cloud);
    ++run.scans;
    if (r.frame.failed()) ++run.failed;
  }
  run.keyframes = session->keyframes();
  return run;
}

int run_build(const Args& args) {
  ArgParser parser(
      "map build",
      "INPUT... --store FILE --map NAME [--profile spinning|solid-state] [--keyframe-voxel M] "
      "[--edge M] [--precision M] [--resolution M] [--segment road|boat|handheld] [--json]");
  parser.flag("json", "print one JSON object on stdout")
      .option("store", "the map store (a file, or sqlite:FILE); created when absent")
      .option("map", "name of the map; created when absent")
      .choice("profile", "odometry profile: spinning or solid-state", "spinning",
              {"spinning", "solid-state"})
      .number("keyframe-voxel", "keyframe clouds keep one point per voxel of this size (m; 0: all)",
              "0.05", 0, 10)
      .choice("segment",
              "label every keyframe (core/segment, this profile): tiles and exports carry LAS "
              "classification codes",
              std::nullopt, {"road", "boat", "handheld"})
      .number("edge", "tile edge of a new map (m)", "32", 1, 10000)
      .number("precision", "tile precision of a new map (m)", "0.01", 0.0001, 0.5)
      .number("resolution",
              "tiles of a new map keep one point per voxel of this size across keyframes (m; 0: "
              "every keyframe point)",
              "0.05", 0, 10)
      .choice("loops",
              "on: place recognition closes loops across all sessions of the map and the pose "
              "graph moves keyframes; off: odometry only",
              "on", {"on", "off"})
      .positionals(1, 1000, "INPUT...");
  parser.parse(args);
  if (parser.help_requested()) {
    std::cout << parser.usage();
    return 0;
  }
  const auto start = std::chrono::steady_clock::now();
  std::set<std::string> session_names;
  for (const std::string& input : parser.positional()) {
    const std::string name = io::ScanSequence::name_of(input);
    if (!session_names.insert(name).second) {
      throw UsageError("INPUT '" + input + "' names session '" + name +
                       "' twice (a session is named after its folder)");
    }
  }
  const std::string profile = *parser.get("profile");
  if (!odometry::config_for_profile(profile))
    throw UsageError("unknown --profile '" + profile + "'");
  const double keyframe_voxel = parser.get_double("keyframe-voxel", 0.05);
  if (keyframe_voxel < 0) throw UsageError("--keyframe-voxel must be 0 or more");
  const std::string map_name = parser.require("map");
  map::TilingConfig tiling;  // for a new map; an existing one keeps its own
  tiling.tile_edge_m = parser.get_double("edge", 32.0);
  tiling.precision_m = parser.get_double("precision", 0.01);
  tiling.lod.resolution_m = parser.get_double("resolution", 0.05);
  if (!(tiling.lod.resolution_m >= 0.0)) throw UsageError("--resolution must be 0 or more");
  mapping::SessionOptions options;
  options.profile = profile;
  options.keyframe_voxel_m = keyframe_voxel;
  if (const auto segment_profile = parser.get("segment")) {
    options.segment = segment::profile_by_name(*segment_profile);
    if (!options.segment) {
      throw UsageError("unknown --segment '" + *segment_profile + "' (expected " +
                       segment::profile_list() + ")");
    }
  }
  const std::string loops = *parser.get("loops");
  if (loops != "on" && loops != "off") throw UsageError("--loops is on or off");
  mapping::MapBuilderOptions builder_options;
  if (loops == "on") {
    builder_options.stages = [](map::MapId map) {
      std::vector<std::unique_ptr<mapping::KeyframeStage>> stages;
      stages.push_back(std::make_unique<mapping::LoopClosureStage>(map));
      return stages;
    };
  }
  mapping::MapBuilder builder(mapping::store_factory(parser.require("store")), builder_options);
  const map::MapInfo info = builder.open_map(map_name, tiling);
  Json session_ids = Json::array();
  Json per_session = Json::array();
  std::size_t keyframes = 0, scans = 0, failed = 0;
  for (const std::string& input : parser.positional()) {
    const SessionRun s = build_session(builder, info.id, input, options);
    session_ids.push_back(s.id);
    per_session.push_back({{"id", s.id},
                           {"name", s.name},
                           {"scans", s.scans},
                           {"keyframes", s.keyframes},
                           {"resumed_from", s.resumed_from}});
    keyframes += s.keyframes;
    scans += s.scans;
    failed += s.failed;
  }
  builder.flush(info.id);
  const mapping::MapWorkStats work = builder.work_stats(info.id);
  Json j;
  j["map"] = info.name;
  j["sessions"] = session_ids.size();
  j["session_ids"] = session_ids;
  j["per_session"] = per_session;
  j["resumed_from"] = per_session.front()["resumed_from"];
  j["keyframes"] = keyframes;
  j["scans"] = scans;
  j["failed_frames"] = failed;
  if (work.counts_loops) {  // only once a stage closes loops
    j["loops"] = work.loops_accepted;
    j["loops_rejected"] = work.loops_rejected;
  }
  j["tiles_written"] = work.last_tiling.tiles_written;
  j["tile_points"] = work.last_tiling.points;
  j["keyframe_points_tiled"] = work.last_tiling.gathered_points;
  j["ms_total"] =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  if (parser.has("json")) {
    print_json(j);
  } else {
    std::printf(
        "map '%s': %zu sessions, %zu scans, %zu keyframes (%zu frames failed), %zu tiles written\n",
        info.name.c_str(), session_ids.size(), scans, keyframes, failed,
        work.last_tiling.tiles_written);
  }
  return 0;
}

Json transform_json(const Eigen::Isometry3d& pose) {
  Json t = Json::array();
  for (int k = 0; k < 16; ++k) t.push_back(pose.matrix()(k / 4, k % 4));
  return t;
}

int run_query(const Args& args) {
  ArgParser parser("map query", "--store FILE --map NAME SCAN [--top K] [--json]");
  parser.flag("json", "print one JSON object on stdout")
      .option("store", "the map store (a file, or sqlite:FILE)")
      .option("map", "name of the map")
      .integer("top", "at most this many verified matches", "5", 1, 1000)
      .positionals(1, 1, "SCAN");
  parser.parse(args);
  if (parser.help_requested()) {
    std::cout << parser.usage();
    return 0;
  }
  const long top = parser.get_int("top", 5);
  if (top < 1) throw UsageError("--top must be 1 or more");
  const std::string map_name = parser.require("map");
  const std::string scan_path = parser.positional()[0];
  const auto start = std::chrono::steady_clock::now();
  mapping::MapBuilder builder(existing_store(parser));
  const map::MapInfo info = find_map(builder, map_name);
  const PointCloud scan = io::read_cloud(scan_path).cloud;
  const auto matches = builder.query_place(info.id, scan, static_cast<int>(top));
  Json list = Json::array();
  for (const mapping::PlaceMatch& m : matches) {
    list.push_back({{"session", m.session},
                    {"keyframe", m.keyframe},
                    {"score", m.score},
                    {"fitness", m.fitness},
                    {"rmse_m", m.rmse_m},
                    {"method", m.method},
                    {"transform", transform_json(m.T_map_scan)}});
  }
  Json j;
  j["map"] = info.name;
  j["scan"] = scan_path;
  j["matches"] = list;
  j["ms"] =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  if (parser.has("json")) {
    print_json(j);
  } else if (matches.empty()) {
    std::printf("no place of map '%s' verifies for %s\n", info.name.c_str(), scan_path.c_str());
  } else {
    for (const auto& m : matches) {
      const Eigen::Vector3d t = m.T_map_scan.translation();
      std::printf("session %lld keyframe %lld: score %.3f fitness %.3f at (%.2f, %.2f, %.2f)\n",
                  static_cast<long long>(m.session), static_cast<long long>(m.keyframe), m.score,
                  m.fitness, t.x(), t.y(), t.z());
    }
  }
  return 0;
}

}  // namespace

int run_map(const Args& args) {
  const std::string usage =
      "usage: waymark map build|query|export|poses ...\n"
      "  build   odometry over sequences into keyframes and tiles (waymark map build --help)\n"
      "  query   where in the map a scan was taken (waymark map query --help)\n"
      "  export  write a map as las, ply, pcd, drc tiles or 3dtiles (waymark map export --help)\n"
      "  poses   write the optimised poses of a session's scans (waymark map poses --help)\n";
  if (args.empty() || args[0] == "--help" || args[0] == "-h") {
    (args.empty() ? std::cerr : std::cout) << usage;
    return args.empty() ? 2 : 0;
  }
  const Args rest(args.begin() + 1, args.end());
  if (args[0] == "build") return run_build(rest);
  if (args[0] == "export") return run_export(rest);
  if (args[0] == "query") return run_query(rest);
  if (args[0] == "poses") return run_poses(rest);
  throw UsageError("unknown map subcommand '" + args[0] + "'");
}

}  // namespace waymark::cli
