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
#include <sstream>

#include "args.hpp"
#include "cloud/io.hpp"
#include "commands.hpp"
#include "common/error.hpp"
#include "map/export.hpp"
#include "map/map_store.hpp"
#include "odometry/odometry.hpp"
#include "output.hpp"
#include "tiles/tile_builder.hpp"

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

std::unique_ptr<map::MapStore> open_existing_store(const ArgParser& parser) {
  map::StoreOptions options;
  options.create = false;
  return map::open_map_store(parser.require("store"), options);
}

map::MapInfo find_map(map::MapStore& store, const std::string& name) {
  const auto info = store.find_map(name);
  if (!info) throw InputError(store.location(), "no map named '" + name + "'");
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
      .option("level", "only levels of detail 0..N (0 is the coarsest)")
      .option("sessions", "only these sessions: ID[,ID...]")
      .option("time", "only keyframes stamped in START,END (seconds)")
      .option("crs", "coordinates: map (default) or utm (needs a geodetic origin)", "map")
      .option("las-scale", "LAS quantisation step in metres", "0.001");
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

  const auto store = open_existing_store(parser);
  const map::MapInfo info = find_map(*store, map_name);
  const map::ExportStats stats = map::export_map(*store, info.id, options);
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

void write_pose(std::ostream& out, const Eigen::Isometry3d& pose, double timestamp, bool tum) {
  char line[512];
  if (tum) {
    const Eigen::Quaterniond q(pose.rotation());
    const Eigen::Vector3d t = pose.translation();
    std::snprintf(line, sizeof line, "%.9f %.9f %.9f %.9f %.9f %.9f %.9f %.9f\n", timestamp, t.x(),
                  t.y(), t.z(), q.x(), q.y(), q.z(), q.w());
  } else {
    const Eigen::Matrix4d m = pose.matrix();
    std::snprintf(line, sizeof line,
                  "%.9e %.9e %.9e %.9e %.9e %.9e %.9e %.9e %.9e %.9e %.9e %.9e\n", m(0, 0), m(0, 1),
                  m(0, 2), m(0, 3), m(1, 0), m(1, 1), m(1, 2), m(1, 3), m(2, 0), m(2, 1), m(2, 2),
                  m(2, 3));
  }
  out << line;
}

int run_poses(const Args& args) {
  ArgParser parser(
      "map poses",
      "--store FILE --map NAME --session ID --out POSES [--format kitti|tum] [--frame first|map] "
      "[--json]");
  parser.flag("json", "print one JSON object on stdout")
      .option("store", "the map store (a file, or sqlite:FILE)")
      .option("map", "name of the map")
      .option("session", "session id")
      .option("out", "pose file to write")
      .option("format", "kitti (12 numbers a line) or tum (t tx ty tz qx qy qz qw)", "kitti")
      .option("frame",
              "first: relative to the session's first scan (KITTI convention); map: map frame",
              "first");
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

  const auto store = open_existing_store(parser);
  const map::MapInfo info = find_map(*store, map_name);
  const map::SessionInfo session = store->get_session(session_id);
  if (session.map != info.id) {
    throw InputError(store->location(),
                     "session " + std::to_string(session_id) + " is not in map '" + map_name + "'");
  }
  map::KeyframeFilter filter;
  filter.session = session.id;
  const auto keyframes = store->list_keyframes(info.id, filter);
  std::map<map::KeyframeId, Eigen::Isometry3d> keyframe_pose;
  for (const auto& k : keyframes) keyframe_pose[k.id] = k.pose;

  // Scan poses follow their keyframe; without recorded scans, keyframes stand in.
  std::vector<std::pair<double, Eigen::Isometry3d>> poses;
  for (const map::ScanPose& s : store->list_scans(session.id)) {
    const auto it = keyframe_pose.find(s.keyframe);
    if (it == keyframe_pose.end()) {
      throw InputError(store->location(),
                       "scan " + std::to_string(s.sequence) + " refers to a missing keyframe");
    }
    poses.emplace_back(s.timestamp, it->second * s.keyframe_T_scan);
  }
  if (poses.empty()) {
    for (const auto& k : keyframes) poses.emplace_back(k.timestamp, k.pose);
  }
  std::ofstream out(out_path);
  if (!out) throw InputError(out_path, "cannot create the pose file");
  const Eigen::Isometry3d first_inverse = frame == "first" && !poses.empty()
                                              ? poses.front().second.inverse()
                                              : Eigen::Isometry3d::Identity();
  for (const auto& [time, pose] : poses)
    write_pose(out, first_inverse * pose, time, format == "tum");
  out.close();
  if (!out) throw InputError(out_path, "write failed");

  Json j;
  j["map"] = info.name;
  j["session"] = session.id;
  j["keyframes"] = keyframes.size();
  j["poses"] = poses.size();
  j["out"] = out_path;
  if (parser.has("json")) {
    print_json(j);
  } else {
    std::printf("wrote %zu poses (%zu keyframes) of session %lld to %s\n", poses.size(),
                keyframes.size(), static_cast<long long>(session.id), out_path.c_str());
  }
  return 0;
}

// ---- map build ----------------------------------------------------------------

namespace fs = std::filesystem;

// Files of a sequence: KITTI layout (INPUT/velodyne/*.bin, INPUT/times.txt)
// or a folder of clouds, in name order with digit runs compared as numbers.
struct Sequence {
  std::vector<std::string> files;
  std::vector<double> times;
};

std::string digits_padded(const std::string& name) {
  std::string key;
  for (std::size_t i = 0; i < name.size();) {
    if (!std::isdigit(static_cast<unsigned char>(name[i]))) {
      key += name[i++];
      continue;
    }
    std::size_t end = i;
    while (end < name.size() && std::isdigit(static_cast<unsigned char>(name[end]))) ++end;
    const std::string run = name.substr(i, end - i);
    key += std::string(run.size() < 20 ? 20 - run.size() : 0, '0') + run;
    i = end;
  }
  return key;
}

Sequence list_sequence(const std::string& input) {
  std::error_code ec;
  if (!fs::is_directory(input, ec)) throw InputError(input, "not a directory of scans");
  Sequence s;
  fs::path folder = input;
  if (fs::is_directory(folder / "velodyne", ec)) {
    std::ifstream times(folder / "times.txt");
    for (double t; times >> t;) s.times.push_back(t);
    folder /= "velodyne";
  }
  for (const auto& entry : fs::directory_iterator(folder, ec)) {
    const std::string path = entry.path().string();
    if (entry.is_regular_file() && io::format_from_path(path) != io::Format::kUnknown)
      s.files.push_back(path);
  }
  std::sort(s.files.begin(), s.files.end(), [](const std::string& a, const std::string& b) {
    return digits_padded(fs::path(a).filename().string()) <
           digits_padded(fs::path(b).filename().string());
  });
  if (s.files.empty())
    throw InputError(folder.string(), "no point cloud files (.bin .pcd .ply .las)");
  return s;
}

// Keeps the first point of every voxel: keyframe clouds are the map's
// source of truth, kept at a density tiles at centimetre precision can use.
PointCloud voxel_downsample(const PointCloud& cloud, double voxel) {
  if (voxel <= 0.0) return cloud;
  std::vector<std::pair<std::array<std::int64_t, 3>, std::uint32_t>> keyed;
  keyed.reserve(cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const Vec3d p = cloud.position(i);
    if (!p.allFinite() || p.cwiseAbs().maxCoeff() > 1e7) continue;
    keyed.push_back({{static_cast<std::int64_t>(std::floor(p.x() / voxel)),
                      static_cast<std::int64_t>(std::floor(p.y() / voxel)),
                      static_cast<std::int64_t>(std::floor(p.z() / voxel))},
                     static_cast<std::uint32_t>(i)});
  }
  std::sort(keyed.begin(), keyed.end());
  PointCloud out = cloud.empty_like();
  for (std::size_t k = 0; k < keyed.size(); ++k) {
    if (k == 0 || keyed[k].first != keyed[k - 1].first) out.push_back_from(cloud, keyed[k].second);
  }
  return out;
}

struct SessionResult {
  map::SessionId id = 0;
  std::size_t scans = 0;
  std::size_t keyframes = 0;
  std::size_t failed = 0;
};

Eigen::Matrix<double, 6, 6> edge_information(const odometry::FrameResult& r) {
  if (!(r.information.array() > 0.0).all()) return Eigen::Matrix<double, 6, 6>::Identity();
  return r.information.asDiagonal();
}

// One sequence through odometry: every keyframe is committed together with
// the scans that precede it and the odometry edge to the previous keyframe.
SessionResult build_session(map::MapStore& store, map::MapId map, const std::string& input,
                            const std::string& profile, double keyframe_voxel) {
  const Sequence sequence = list_sequence(input);
  const auto config = odometry::config_for_profile(profile);
  odometry::Odometry odometry(*config);
  SessionResult result;
  result.id =
      store.create_session(map, fs::path(input).lexically_normal().filename().string(), profile).id;
  std::optional<map::KeyframeId> keyframe;
  Eigen::Isometry3d keyframe_pose = Eigen::Isometry3d::Identity();
  std::vector<map::ScanPose> pending;
  for (std::size_t i = 0; i < sequence.files.size(); ++i) {
    PointCloud scan;
    try {
      scan = io::read_cloud(sequence.files[i]).cloud;
    } catch (const InputError& e) {
      std::cerr << "warning: " << e.what() << " (scan skipped)\n";
    }
    if (i < sequence.times.size()) scan.timestamp = sequence.times[i];
    const odometry::FrameResult r = odometry.register_scan(scan);
    ++result.scans;
    if (r.failed()) ++result.failed;
    const auto sequence_number = static_cast<std::int64_t>(i);
    if (keyframe && !r.keyframe) {
      pending.push_back(
          {sequence_number, r.timestamp, *keyframe, keyframe_pose.inverse() * r.pose});
      continue;
    }
    if (r.failed() || scan.empty()) continue;  // a keyframe needs a registered scan
    map::Transaction tx(store);
    map::Keyframe k;
    k.session = result.id;
    k.sequence = sequence_number;
    k.timestamp = r.timestamp;
    k.pose = r.pose;
    k.cloud = voxel_downsample(scan, keyframe_voxel);
    const map::KeyframeId id = store.add_keyframe(k);
    if (keyframe) {
      map::Edge edge;
      edge.from = *keyframe;
      edge.to = id;
      edge.from_T_to = keyframe_pose.inverse() * r.pose;
      edge.information = edge_information(r);
      store.add_edge(edge);
    }
    pending.push_back({sequence_number, r.timestamp, id, Eigen::Isometry3d::Identity()});
    store.put_scans(result.id, pending);
    tx.commit();
    pending.clear();
    keyframe = id;
    keyframe_pose = r.pose;
    ++result.keyframes;
  }
  if (!pending.empty()) store.put_scans(result.id, pending);
  return result;
}

int run_build(const Args& args) {
  ArgParser parser(
      "map build",
      "INPUT... --store FILE --map NAME [--profile spinning|solid-state] [--keyframe-voxel M] "
      "[--edge M] [--precision M] [--resolution M] [--json]");
  parser.flag("json", "print one JSON object on stdout")
      .option("store", "the map store (a file, or sqlite:FILE); created when absent")
      .option("map", "name of the map; created when absent")
      .option("profile", "odometry profile: spinning or solid-state", "spinning")
      .option("keyframe-voxel", "keyframe clouds keep one point per voxel of this size (m; 0: all)",
              "0.05")
      .option("edge", "tile edge of a new map (m)", "32")
      .option("precision", "tile precision of a new map (m)", "0.01")
      .option("resolution",
              "tiles of a new map keep one point per voxel of this size across keyframes (m; 0: "
              "every keyframe point)",
              "0.05")
      .positionals(1, 1000, "INPUT...");
  parser.parse(args);
  if (parser.help_requested()) {
    std::cout << parser.usage();
    return 0;
  }
  const auto start = std::chrono::steady_clock::now();
  const std::string profile = *parser.get("profile");
  if (!odometry::config_for_profile(profile))
    throw UsageError("unknown --profile '" + profile + "'");
  const double keyframe_voxel = parser.get_double("keyframe-voxel", 0.05);
  if (keyframe_voxel < 0) throw UsageError("--keyframe-voxel must be 0 or more");
  const std::string map_name = parser.require("map");
  const auto store = map::open_map_store(parser.require("store"));
  map::MapInfo info;
  if (const auto existing = store->find_map(map_name)) {
    info = *existing;
  } else {
    map::TilingConfig tiling;
    tiling.tile_edge_m = parser.get_double("edge", 32.0);
    tiling.precision_m = parser.get_double("precision", 0.01);
    tiling.lod.resolution_m = parser.get_double("resolution", 0.05);
    if (!(tiling.lod.resolution_m >= 0.0)) throw UsageError("--resolution must be 0 or more");
    info = store->create_map(map_name, tiling);
  }
  Json session_ids = Json::array();
  std::size_t keyframes = 0, scans = 0, failed = 0;
  for (const std::string& input : parser.positional()) {
    const SessionResult s = build_session(*store, info.id, input, profile, keyframe_voxel);
    session_ids.push_back(s.id);
    keyframes += s.keyframes;
    scans += s.scans;
    failed += s.failed;
  }
  const tiles::TileBuildStats tiled = tiles::TileBuilder(*store, info.id).update();
  Json j;
  j["map"] = info.name;
  j["sessions"] = session_ids.size();
  j["session_ids"] = session_ids;
  j["keyframes"] = keyframes;
  j["scans"] = scans;
  j["failed_frames"] = failed;
  j["loops"] = 0;  // loop closure joins in a later issue
  j["tiles_written"] = tiled.tiles_written;
  j["tile_points"] = tiled.points;
  j["keyframe_points_tiled"] = tiled.gathered_points;
  j["ms_total"] =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  if (parser.has("json")) {
    print_json(j);
  } else {
    std::printf(
        "map '%s': %zu sessions, %zu scans, %zu keyframes (%zu frames failed), %zu tiles written\n",
        info.name.c_str(), session_ids.size(), scans, keyframes, failed, tiled.tiles_written);
  }
  return 0;
}

}  // namespace

int run_map(const Args& args) {
  const std::string usage =
      "usage: waymark map build|export|poses ...\n"
      "  build   odometry over sequences into keyframes and tiles (waymark map build --help)\n"
      "  export  write a map as las, ply, pcd, drc tiles or 3dtiles (waymark map export --help)\n"
      "  poses   write the optimised poses of a session's scans (waymark map poses --help)\n";
  if (args.empty() || args[0] == "--help" || args[0] == "-h") {
    (args.empty() ? std::cerr : std::cout) << usage;
    return args.empty() ? 2 : 0;
  }
  const Args rest(args.begin() + 1, args.end());
  if (args[0] == "build") return run_build(rest);
  if (args[0] == "export") return run_export(rest);
  if (args[0] == "poses") return run_poses(rest);
  throw UsageError("unknown map subcommand '" + args[0] + "'");
}

}  // namespace waymark::cli
