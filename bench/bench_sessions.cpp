// bench_sessions: the map-level back end through the real pipeline
// (MapBuilder, Session odometry, LoopClosureStage, SQLite store) on
// simulated urban drives. Prints one JSON object.
//
//   bench_sessions --mode merge [--seed N] [--length-m L] [--sensor S]
//   bench_sessions --mode gnss  [--seed N] [--length-m L] [--gnss standard|rtk]
//                  [--outage-share F] [--outlier-share F]
//
// merge: one drive round the blocks (the second half the other way round, on
//   the other lane) cut into two sessions with a gap between them; each
//   session's odometry starts at its own identity (no shared origin, the
//   offset between the starts is unknown to the pipeline). The second session
//   must re-localise into the first by place recognition and the graph joins
//   them. Figures:
//     inter_session  for every keyframe of B, the keyframe of A nearest in
//                    truth (within `pair_m`): |truth(A^-1 B) - map(A^-1 B)|
//     cloud_to_cloud the two sessions' maps (keyframe clouds at their map
//                    poses), every B point to its nearest A point within
//                    0.5 m (eval::cloud_distance); peer: the same two maps at
//                    their true poses (the floor sampling and noise set)
// gnss: one session with fixes from sim::GnssSimulator, outages forced in
//   windows to `outage-share` of the time and multipath bursts (5-40 m, the
//   receiver's sigma unchanged) to `outlier-share` of the fixes kept, fed with
//   the scans (ScanExtras::gnss). Figures: the keyframes' ATE in the map's ENU
//   frame (absolute: no alignment) against the truth turned into that frame
//   through the geodetic origins; peer: the fixes alone against the truth; the
//   map exported in UTM (LAS) against the truth cloud in UTM.
// truth-check: two truth-posed simulated sweeps 2.4 m apart compared cloud to
//   cloud: the floor a sparse 32-beam scan's sampling puts under any C2C figure.
// Seeds: the tests use 8 (LoopClosure) and 41/43 (sessions); seed 5 here was
// not used to tune anything.
#include <unistd.h>
#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <set>
#include <string>
#include <vector>

#include "bench_record.hpp"
#include "bench_support.hpp"
#include "cloud/io.hpp"
#include "eval/cloud_distance.hpp"
#include "eval/metrics.hpp"
#include "geo/geo_frame.hpp"
#include "mapping/loop_closure.hpp"
#include "mapping/map_builder.hpp"
#include "sim/gnss.hpp"
#include "sim/simulator.hpp"

namespace {

using Json = nlohmann::ordered_json;
using Clock = std::chrono::steady_clock;
namespace fs = std::filesystem;
namespace mapping = waymark::mapping;
namespace map = waymark::map;
namespace sim = waymark::sim;
namespace geo = waymark::geo;
namespace eval = waymark::eval;
using waymark::PointCloud;
using waymark::bench::percentile;

double ms_since(Clock::time_point t) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t).count();
}

std::string arg(int argc, char** argv, const std::string& name, const std::string& fallback) {
  for (int i = 1; i + 1 < argc; ++i) {
    if (argv[i] == "--" + name) return argv[i + 1];
  }
  return fallback;
}

Json stats(std::vector<double> v) {
  Json j;
  j["n"] = v.size();
  if (v.empty()) return j;
  double sq = 0.0;
  for (double x : v) sq += x * x;
  j["mean"] = waymark::bench::mean(v);
  j["rmse"] = std::sqrt(sq / static_cast<double>(v.size()));
  j["median"] = percentile(v, 0.5);
  j["p95"] = percentile(v, 0.95);
  j["max"] = waymark::bench::max_of(v);
  return j;
}

// Whether the odometry edges' information says what the odometry really
// does: for every stored odometry edge, its residual against the truth in
// the graph's convention (translation in the first keyframe's frame,
// rotation in the second's), whitened by the edge's information (NEES per
// degree of freedom: about 1 when the weight is right, far above when the
// edge claims too much, far below when it claims too little).
Json odometry_edge_consistency(map::MapStore& store, map::MapId m,
                               const std::map<map::KeyframeId, Eigen::Isometry3d>& truth) {
  std::vector<double> nees, error_m, error_deg, claimed_m, claimed_deg;
  for (const map::Edge& e : store.list_edges(m)) {
    if (e.kind != map::EdgeKind::kOdometry) continue;
    const auto a = truth.find(e.from), b = truth.find(e.to);
    if (a == truth.end() || b == truth.end()) continue;
    const Eigen::Isometry3d real = a->second.inverse() * b->second;
    Eigen::Matrix<double, 6, 1> r;
    r.head<3>() = real.translation() - e.from_T_to.translation();
    const Eigen::Quaterniond dq(Eigen::Quaterniond(e.from_T_to.linear()).conjugate() *
                                Eigen::Quaterniond(real.linear()));
    r.tail<3>() = (dq.w() < 0 ? -2.0 : 2.0) * dq.vec();
    nees.push_back(r.dot(e.information * r) / 6.0);
    error_m.push_back(r.head<3>().norm());
    error_deg.push_back(r.tail<3>().norm() * 180.0 / M_PI);
    const Eigen::Matrix<double, 6, 6> cov =
        e.information.ldlt().solve(Eigen::Matrix<double, 6, 6>::Identity());
    claimed_m.push_back(std::sqrt(cov.topLeftCorner<3, 3>().trace()));
    claimed_deg.push_back(std::sqrt(cov.bottomRightCorner<3, 3>().trace()) * 180.0 / M_PI);
  }
  return Json{{"edges", nees.size()},          {"nees_per_dof", stats(nees)},
              {"error_m", stats(error_m)},     {"claimed_sigma_m", stats(claimed_m)},
              {"error_deg", stats(error_deg)}, {"claimed_sigma_deg", stats(claimed_deg)}};
}

// A scratch folder for the store and exports, removed at the end.
struct Scratch {
  fs::path dir;
  Scratch() {
    dir = fs::temp_directory_path() / ("bench_sessions_" + std::to_string(::getpid()));
    fs::create_directories(dir);
  }
  ~Scratch() {
    std::error_code ec;
    fs::remove_all(dir, ec);
  }
};

mapping::MapBuilderOptions builder_options() {
  mapping::MapBuilderOptions options;
  options.stages = [](map::MapId m) {
    std::vector<std::unique_ptr<mapping::KeyframeStage>> stages;
    stages.push_back(std::make_unique<mapping::LoopClosureStage>(m));
    return stages;
  };
  return options;
}

// What one session kept: per keyframe the simulator frame it came from.
struct SessionRun {
  map::SessionId id = 0;
  std::vector<map::KeyframeId> keyframes;
  std::vector<Eigen::Isometry3d> truth;  // world frame, at each keyframe
  double cpu_ms = 0.0;
  std::size_t scans = 0;
};

PointCloud scan_cloud(const sim::Scan& scan) {
  PointCloud cloud = scan.cloud;
  cloud.timestamp = scan.time;
  return cloud;
}

std::map<map::KeyframeId, Eigen::Isometry3d> map_poses(map::MapStore& store, map::MapId m) {
  std::map<map::KeyframeId, Eigen::Isometry3d> out;
  for (const map::KeyframeMeta& k : store.list_keyframes(m)) out[k.id] = k.pose;
  return out;
}

// Keyframe clouds of one session at the given poses, in one cloud.
// Keyframe clouds of one session at the given poses, in one cloud: every
// `stride`-th point (the compared cloud is thinned, the reference is not).
PointCloud session_cloud(map::MapStore& store, const SessionRun& run,
                         const std::vector<Eigen::Isometry3d>& poses, std::size_t stride) {
  PointCloud all;
  for (std::size_t i = 0; i < run.keyframes.size(); ++i) {
    const PointCloud c = store.get_keyframe(run.keyframes[i]).cloud;
    for (std::size_t p = 0; p < c.size(); p += stride)
      all.xyz.push_back((poses[i] * c.position(p)).cast<float>());
  }
  return all;
}

Json run_merge(int argc, char** argv, Json& settings) {
  sim::SimConfig config;
  config.scene = "urban";
  config.sensor = arg(argc, argv, "sensor", "hdl32");
  config.trajectory = "loop";
  config.length_m = std::stod(arg(argc, argv, "length-m", "800"));
  config.seed = std::stoull(arg(argc, argv, "seed", "5"));
  config.deskew = true;
  config.threads = 2;
  const double pair_m = 6.0;  // the second half drives the other lane
  settings["scene"] = config.scene;
  settings["sensor"] = config.sensor;
  settings["trajectory"] = config.trajectory;
  settings["length_m"] = config.length_m;
  settings["seed"] = config.seed;
  settings["session_a_frames"] = "[0, 0.45 N)";
  settings["session_b_frames"] = "[0.55 N, N)";
  settings["pair_m"] = pair_m;
  settings["c2c_max_distance_m"] = 0.5;

  sim::Simulation s(config);
  const std::size_t n = s.frame_count();
  Scratch scratch;
  mapping::MapBuilder builder(mapping::store_factory("sqlite:" + (scratch.dir / "map.db").string(),
                                                     {.create = true, .sync_every_commit = false}),
                              builder_options());
  const map::MapInfo m = builder.open_map("merge");
  const auto feed = [&](const std::string& name, std::size_t first, std::size_t last) {
    SessionRun run;
    auto session = builder.open_session(m.id, name);
    run.id = session->info().id;
    const double cpu0 = waymark::bench::thread_cpu_ms();
    for (std::size_t i = first; i < last; ++i) {
      const sim::Scan scan = s.frame(i);
      const mapping::ScanResult r = session->add_scan(scan_cloud(scan));
      ++run.scans;
      if (r.keyframe) {
        run.keyframes.push_back(*r.keyframe);
        run.truth.push_back(scan.pose);
      }
    }
    session->close();
    run.cpu_ms = waymark::bench::thread_cpu_ms() - cpu0;
    return run;
  };
  const auto t0 = Clock::now();
  const SessionRun a = feed("a", 0, n * 45 / 100);
  const SessionRun b = feed("b", n * 55 / 100, n);
  const double build_ms = ms_since(t0);

  auto store = map::open_map_store("sqlite:" + (scratch.dir / "map.db").string());
  const auto poses = map_poses(*store, m.id);
  std::vector<Eigen::Isometry3d> a_map, b_map;
  for (map::KeyframeId id : a.keyframes) a_map.push_back(poses.at(id));
  for (map::KeyframeId id : b.keyframes) b_map.push_back(poses.at(id));

  std::vector<double> error_m, error_deg;
  for (std::size_t j = 0; j < b.keyframes.size(); ++j) {
    std::size_t best = 0;
    double best_d = 1e18;
    for (std::size_t i = 0; i < a.keyframes.size(); ++i) {
      const double d = (a.truth[i].translation() - b.truth[j].translation()).norm();
      if (d < best_d) best_d = d, best = i;
    }
    if (best_d > pair_m) continue;
    const Eigen::Isometry3d truth = a.truth[best].inverse() * b.truth[j];
    const Eigen::Isometry3d est = a_map[best].inverse() * b_map[j];
    const Eigen::Isometry3d delta = truth.inverse() * est;
    error_m.push_back(delta.translation().norm());
    error_deg.push_back(Eigen::AngleAxisd(delta.linear()).angle() * 180.0 / M_PI);
  }
  std::size_t loops = 0, cross = 0;
  std::set<map::KeyframeId> in_a(a.keyframes.begin(), a.keyframes.end());
  for (const map::Edge& e : store->list_edges(m.id)) {
    if (e.kind != map::EdgeKind::kLoop) continue;
    ++loops;
    if (in_a.count(e.from) != in_a.count(e.to)) ++cross;
  }

  Json out;
  out["frames"] = n;
  out["scans"] = {{"a", a.scans}, {"b", b.scans}};
  out["keyframes"] = {{"a", a.keyframes.size()}, {"b", b.keyframes.size()}};
  const Eigen::Isometry3d start_offset = a.truth.front().inverse() * b.truth.front();
  out["unknown_start_offset"] = {
      {"m", start_offset.translation().norm()},
      {"deg", Eigen::AngleAxisd(start_offset.linear()).angle() * 180.0 / M_PI}};
  const mapping::MapWorkStats work = builder.work_stats(m.id);
  std::map<map::KeyframeId, Eigen::Isometry3d> truth_of;
  for (const SessionRun* run : {&a, &b})
    for (std::size_t i = 0; i < run->keyframes.size(); ++i)
      truth_of[run->keyframes[i]] = run->truth[i];
  out["odometry_edges"] = odometry_edge_consistency(*store, m.id, truth_of);
  out["loops_kept"] = loops;
  out["loops_between_sessions"] = cross;
  out["loops_rejected"] = work.loops_rejected;
  Json inter = stats(error_m);
  inter["rotation_deg"] = stats(error_deg);
  inter["goal_m"] = 0.10;
  out["inter_session"] = inter;

  // Cloud to cloud: B onto A, both at their map poses; peer: true poses,
  // expressed in A's first keyframe frame like the map.
  const Eigen::Isometry3d to_map = a_map.front() * a.truth.front().inverse();
  std::vector<Eigen::Isometry3d> a_true, b_true;
  for (const auto& p : a.truth) a_true.push_back(to_map * p);
  for (const auto& p : b.truth) b_true.push_back(to_map * p);
  std::vector<double> a_off, b_off;  // map poses against the truth in the map frame
  for (std::size_t i = 0; i < a_true.size(); ++i)
    a_off.push_back((a_true[i].translation() - a_map[i].translation()).norm());
  for (std::size_t i = 0; i < b_true.size(); ++i)
    b_off.push_back((b_true[i].translation() - b_map[i].translation()).norm());
  out["map_vs_truth_m"] = {{"a", stats(a_off)}, {"b", stats(b_off)}};
  eval::CloudDistanceOptions c2c;
  c2c.max_distance_m = 0.5;
  const auto cloud_json = [&](const eval::CloudDistanceResult& r) {
    return Json{{"points", r.points}, {"outside", r.outside},   {"mean_m", r.mean_m},
                {"std_m", r.std_m},   {"median_m", r.median_m}, {"p95_m", r.p95_m}};
  };
  const auto c0 = Clock::now();
  const eval::CloudDistanceResult mapped = eval::cloud_distance(
      session_cloud(*store, a, a_map, 1), session_cloud(*store, b, b_map, 10), c2c);
  const eval::CloudDistanceResult truth = eval::cloud_distance(
      session_cloud(*store, a, a_true, 1), session_cloud(*store, b, b_true, 10), c2c);
  out["cloud_to_cloud"] = {{"map_poses", cloud_json(mapped)},
                           {"true_poses_peer", cloud_json(truth)},
                           {"sensor_range_noise_sigma_m", s.sensor().noise_sigma_m},
                           {"ms", ms_since(c0)}};
  out["build"] = {{"wall_ms", build_ms},
                  {"cpu_ms_a", a.cpu_ms},
                  {"cpu_ms_b", b.cpu_ms},
                  {"cpu_ms_per_scan", (a.cpu_ms + b.cpu_ms) / double(a.scans + b.scans)}};
  return out;
}

// Outages in windows: `share` of every 60 s, at a phase drawn from the seed.
bool in_forced_outage(double t, double share, double phase) {
  const double period = 60.0;
  const double u = std::fmod(t + phase, period) / period;
  return u < share;
}

Json run_gnss(int argc, char** argv, Json& settings) {
  sim::SimConfig config;
  config.scene = "urban";
  config.sensor = arg(argc, argv, "sensor", "hdl32");
  config.trajectory = "loop";
  config.length_m = std::stod(arg(argc, argv, "length-m", "2000"));
  config.seed = std::stoull(arg(argc, argv, "seed", "5"));
  config.deskew = true;
  config.threads = 2;
  const std::string mode = arg(argc, argv, "gnss", "standard");
  const double outage_share = std::stod(arg(argc, argv, "outage-share", "0.3"));
  const double outlier_share = std::stod(arg(argc, argv, "outlier-share", "0.05"));
  const double rate = mode == "rtk" ? 5.0 : 1.0;
  settings["scene"] = config.scene;
  settings["sensor"] = config.sensor;
  settings["trajectory"] = config.trajectory;
  settings["length_m"] = config.length_m;
  settings["seed"] = config.seed;
  settings["gnss"] = mode;
  settings["gnss_rate_hz"] = rate;
  settings["outage_share"] = outage_share;
  settings["outlier_share"] = outlier_share;
  settings["outage_windows_s"] = 60.0;
  settings["burst_s"] = "2-8";
  settings["burst_offset_m"] = "5-40";
  settings["origin"] = {config.origin.lat_deg, config.origin.lon_deg, config.origin.h_m};

  sim::Simulation s(config);
  const geo::GeoFrame world(config.origin);
  sim::GnssSimulator receiver(sim::parse_gnss_mode(mode), config.seed * 7919 + 11, world);
  std::mt19937_64 rng(config.seed * 104729 + 3);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const double phase = 60.0 * unit(rng);

  Scratch scratch;
  const std::string uri = "sqlite:" + (scratch.dir / "map.db").string();
  mapping::MapBuilder builder(
      mapping::store_factory(uri, {.create = true, .sync_every_commit = false}), builder_options());
  const map::MapInfo m = builder.open_map("gnss");
  auto session = builder.open_session(m.id, "drive");

  std::size_t fixes = 0, forced_out = 0, sim_out = 0, outliers = 0, bursts = 0;
  double burst_until = -1.0;
  Eigen::Vector3d burst_offset = Eigen::Vector3d::Zero();
  std::vector<double> fix_error_h;  // the fixes alone against the truth
  std::vector<map::KeyframeId> keyframes;
  std::vector<Eigen::Isometry3d> truth;
  std::size_t gnss_index = 0;
  const double period = s.sensor().period_s();
  // A burst starts with this chance per kept fix (mean burst 5 s).
  const double burst_start = outlier_share / (5.0 * rate);
  const double cpu0 = waymark::bench::thread_cpu_ms();
  const auto t0 = Clock::now();
  for (std::size_t i = 0; i < s.frame_count(); ++i) {
    const sim::Scan scan = s.frame(i);
    mapping::ScanExtras extras;
    while (true) {
      const double t = s.trajectory().start_time() + gnss_index / rate;
      if (t >= scan.time + period - 1e-9) break;
      ++gnss_index;
      const Eigen::Vector3d truth_enu = s.trajectory().at(t).translation();
      auto f = receiver.fix(t, truth_enu, s.scene());
      if (!f) {
        ++sim_out;
        continue;
      }
      if (in_forced_outage(t, outage_share, phase)) {
        ++forced_out;
        continue;
      }
      Eigen::Vector3d reported = world.to_enu(f->position);
      if (t >= burst_until && unit(rng) < burst_start) {
        burst_until = t + 2.0 + 6.0 * unit(rng);
        const double a = 2.0 * M_PI * unit(rng);
        const double r = 5.0 + 35.0 * unit(rng);
        burst_offset = Eigen::Vector3d(r * std::cos(a), r * std::sin(a), 0.3 * r * unit(rng));
        ++bursts;
      }
      if (t < burst_until) reported += burst_offset;
      if (t < burst_until || f->truth_outlier) ++outliers;
      ++fixes;
      fix_error_h.push_back((reported - truth_enu).head<2>().norm());
      map::GnssFix fix;
      fix.time = t;
      fix.position = world.to_geodetic(reported);
      fix.sigma_enu_m = Eigen::Vector3d(f->sigma_h_m, f->sigma_h_m, f->sigma_v_m);
      extras.gnss.push_back(fix);
    }
    const mapping::ScanResult r = session->add_scan(scan_cloud(scan), extras);
    if (r.keyframe) {
      keyframes.push_back(*r.keyframe);
      truth.push_back(scan.pose);
    }
  }
  session->close();
  const double cpu_ms = waymark::bench::thread_cpu_ms() - cpu0;
  const double build_ms = ms_since(t0);

  auto store = map::open_map_store(uri);
  const map::MapInfo info = store->get_map(m.id);
  Json out;
  out["frames"] = s.frame_count();
  out["keyframes"] = keyframes.size();
  const std::size_t attempted = fixes + forced_out + sim_out;
  out["fixes"] = {{"epochs", attempted},
                  {"kept", fixes},
                  {"outage_share", double(forced_out + sim_out) / double(attempted)},
                  {"simulator_outages", sim_out},
                  {"outlier_share", double(outliers) / double(std::max<std::size_t>(fixes, 1))},
                  {"bursts", bursts}};
  out["fixes_alone_horizontal_error_m"] = stats(fix_error_h);
  if (!info.origin) {
    out["error"] = "the map has no geodetic origin: GNSS never anchored it";
    return out;
  }
  const geo::GeoFrame map_frame(*info.origin);
  const auto poses = map_poses(*store, m.id);
  std::vector<double> ate3, ateh;
  std::vector<double> utm_h;
  const geo::Utm zone = geo::geodetic_to_utm(*info.origin);
  for (std::size_t k = 0; k < keyframes.size(); ++k) {
    const Eigen::Vector3d truth_world = truth[k].translation();
    const Eigen::Vector3d truth_map = map_frame.to_enu(world.to_geodetic(truth_world));
    const Eigen::Vector3d est = poses.at(keyframes[k]).translation();
    ate3.push_back((est - truth_map).norm());
    ateh.push_back((est - truth_map).head<2>().norm());
    const geo::Utm a = map_frame.enu_to_utm(est, zone.zone);
    const geo::Utm b = world.enu_to_utm(truth_world, zone.zone);
    utm_h.push_back(std::hypot(a.easting_m - b.easting_m, a.northing_m - b.northing_m));
  }
  Json ate;
  ate["3d"] = stats(ate3);
  ate["horizontal"] = stats(ateh);
  ate["goal_rmse_m"] = mode == "rtk" ? 0.05 : 0.3;
  out["ate_enu"] = ate;
  out["keyframes_utm_horizontal_m"] = stats(utm_h);

  // The map exported in UTM (LAS) against the truth: the keyframe clouds at
  // their true poses turned into the same UTM zone, point by point.
  map::ExportOptions ex;
  ex.format = map::ExportFormat::kLas;
  ex.coordinates = map::ExportCoordinates::kUtm;
  ex.out = (scratch.dir / "map_utm.las").string();
  const map::ExportStats exported = builder.export_map(m.id, ex);
  const PointCloud las = waymark::io::read_cloud(ex.out).cloud;
  PointCloud reference;
  const Eigen::Vector3d utm_origin = las.origin;
  reference.origin = utm_origin;
  for (std::size_t k = 0; k < keyframes.size(); k += 4) {
    const PointCloud c = store->get_keyframe(keyframes[k]).cloud;
    for (std::size_t p = 0; p < c.size(); p += 2) {
      const Eigen::Vector3d w = truth[k] * c.position(p);
      const geo::Utm u = world.enu_to_utm(w, zone.zone);
      reference.xyz.emplace_back(
          (Eigen::Vector3d(u.easting_m, u.northing_m, u.h_m) - utm_origin).cast<float>());
    }
  }
  eval::CloudDistanceOptions c2c;
  c2c.max_distance_m = 2.0;
  const eval::CloudDistanceResult landed = eval::cloud_distance(reference, las, c2c);
  out["utm_export"] = {{"points", exported.points},
                       {"zone", zone.zone},
                       {"c2c_to_truth_mean_m", landed.mean_m},
                       {"c2c_to_truth_median_m", landed.median_m},
                       {"c2c_to_truth_p95_m", landed.p95_m},
                       {"c2c_points", landed.points},
                       {"c2c_outside", landed.outside}};
  const mapping::MapWorkStats work = builder.work_stats(m.id);
  std::map<map::KeyframeId, Eigen::Isometry3d> truth_of;
  for (std::size_t k = 0; k < keyframes.size(); ++k) truth_of[keyframes[k]] = truth[k];
  out["odometry_edges"] = odometry_edge_consistency(*store, m.id, truth_of);
  out["loops_kept"] = work.loops_accepted;
  out["loops_rejected"] = work.loops_rejected;
  out["build"] = {{"wall_ms", build_ms}, {"cpu_ms_per_scan", cpu_ms / double(s.frame_count())}};
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    const std::string mode = arg(argc, argv, "mode", "merge");
    Json out;
    out["bench"] = "sessions";
    out["mode"] = mode;
    out["invocation"] = waymark::bench::invocation<Json>(argc, argv);
    Json settings;
    settings["load_before"] = waymark::bench::load_average();
    settings["files"] = Json::array();  // everything simulated in-process
    settings["store"] = "sqlite, sync_every_commit off (a scratch file)";
    Json result;
    if (mode == "merge") {
      result = run_merge(argc, argv, settings);
    } else if (mode == "truth-check") {
      sim::SimConfig config;
      config.sensor = "hdl32";
      config.length_m = 100;
      config.seed = 5;
      config.deskew = true;
      sim::Simulation s(config);
      const sim::Scan a = s.frame(10), b = s.frame(13);
      PointCloud pa, pb;
      for (std::size_t p = 0; p < a.cloud.size(); ++p)
        pa.xyz.push_back((a.pose * a.cloud.position(p)).cast<float>());
      for (std::size_t p = 0; p < b.cloud.size(); ++p)
        pb.xyz.push_back((b.pose * b.cloud.position(p)).cast<float>());
      eval::CloudDistanceOptions o;
      o.max_distance_m = 0.5;
      const auto r = eval::cloud_distance(pa, pb, o);
      const auto q = eval::cloud_distance(pa, a.cloud.size() ? pa : pb, o);
      result = Json{{"mean", r.mean_m},
                    {"median", r.median_m},
                    {"outside", r.outside},
                    {"points", r.points},
                    {"self", q.mean_m},
                    {"t_a", a.time},
                    {"t_b", b.time},
                    {"moved_m", (a.pose.translation() - b.pose.translation()).norm()}};
    } else if (mode == "gnss") {
      result = run_gnss(argc, argv, settings);
    } else {
      std::cerr << "bench_sessions: --mode is merge or gnss\n";
      return 2;
    }
    out["settings"] = settings;
    out["result"] = result;
    out["load_after"] = waymark::bench::load_average();
    std::cout << out.dump(2) << "\n";
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "bench_sessions: " << e.what() << "\n";
    return 1;
  }
}
