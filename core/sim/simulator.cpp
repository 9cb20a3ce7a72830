#include "sim/simulator.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <ostream>

#include "cloud/io.hpp"
#include "common/error.hpp"
#include "common/png.hpp"
#include "sim/gnss.hpp"
#include "sim/preview.hpp"
#include "sim/random.hpp"

namespace waymark::sim {

namespace {

namespace fs = std::filesystem;
using Json = nlohmann::ordered_json;

constexpr double kGnssSkyReach = 150.0;
constexpr int kPreviewPixels = 1000;
constexpr std::uint64_t kFrameSalt = 0xF7A3Eull;

std::string frame_name(std::size_t i, const char* ext) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%06zu%s", i, ext);
  return buf;
}

void check_config(const SimConfig& c) {
  // Routes are sampled every 25 cm; 200 km keeps that within a few hundred MB.
  constexpr double kMaxLengthM = 200'000.0;
  if (!std::isfinite(c.length_m) || c.length_m <= 0 || c.length_m > kMaxLengthM) {
    throw InputError("--length-m", "must be a positive number of metres, at most 200 km");
  }
  if (c.rate_hz < 0 || !std::isfinite(c.rate_hz) || c.rate_hz > 1000) {
    throw InputError("--rate", "must be a sweep rate in (0, 1000] Hz");
  }
  if (c.gnss_rate_hz < 0 || !std::isfinite(c.gnss_rate_hz) || c.gnss_rate_hz > 100) {
    throw InputError("--gnss-rate", "must be in (0, 100] Hz");
  }
  if (!std::isfinite(c.noise_m) || c.noise_m > 10)
    throw InputError("--noise-m", "must be in [0, 10] m");
  if (!std::isfinite(c.dropout) || c.dropout > 1)
    throw InputError("--dropout", "must be in [0, 1]");
  if (!std::isfinite(c.speed_mps) || c.speed_mps < 0 || c.speed_mps > 100) {
    throw InputError("--speed", "must be in (0, 100] m/s");
  }
  if (c.threads < 1 || c.threads > 16) throw InputError("--threads", "must be 1..16");
  if (!std::isfinite(c.uav_density_per_m2) || c.uav_density_per_m2 <= 0 ||
      c.uav_density_per_m2 > 1000) {
    throw InputError("--uav-density", "must be in (0, 1000] points per square metre");
  }
  geo::check_geodetic(c.origin, "--origin");
  if (!std::isfinite(c.imu_rate_hz) || c.imu_rate_hz < 0 || c.imu_rate_hz > 2000) {
    throw InputError("--imu", "must be an IMU rate in (0, 2000] Hz");
  }
}

Json matrix_json(const Eigen::Matrix4d& m) {
  Json a = Json::array();
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) a.push_back(m(r, c));
  }
  return a;
}

Json classes_json() {
  Json j = Json::object();
  for (int c = 0; c < kSimClassCount; ++c)
    j[std::to_string(c)] = std::string(sim_class_name(static_cast<SimClass>(c)));
  return j;
}

void write_text(const fs::path& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) throw InputError(path.string(), "cannot open file for writing");
  out << text;
  if (!out) throw InputError(path.string(), "write failed (disk full or I/O error)");
}

void write_u32(std::ostream& out, std::uint32_t v) {
  const char b[4] = {static_cast<char>(v & 0xFF), static_cast<char>((v >> 8) & 0xFF),
                     static_cast<char>((v >> 16) & 0xFF), static_cast<char>((v >> 24) & 0xFF)};
  out.write(b, 4);
}

// Per-point times are written only for sweeps that still carry the motion:
// beside deskewed points they would make odometry deskew a second time.
void write_frame_truth(const fs::path& dir, std::size_t i, const PointCloud& cloud,
                       bool point_times) {
  io::write_cloud((dir / "velodyne" / frame_name(i, ".bin")).string(), cloud);
  const fs::path labels = dir / "labels" / frame_name(i, ".label");
  std::ofstream lout(labels, std::ios::binary | std::ios::trunc);
  if (!lout) throw InputError(labels.string(), "cannot open file for writing");
  for (std::size_t k = 0; k < cloud.size(); ++k)
    write_u32(lout, label_word(static_cast<SimClass>(cloud.label[k]), cloud.instance[k]));
  if (!lout) throw InputError(labels.string(), "write failed (disk full or I/O error)");
  if (!point_times) return;
  const fs::path times = dir / "times" / frame_name(i, ".bin");
  std::ofstream tout(times, std::ios::binary | std::ios::trunc);
  if (!tout) throw InputError(times.string(), "cannot open file for writing");
  for (std::size_t k = 0; k < cloud.size(); ++k) {
    const float t = static_cast<float>(cloud.time[k]);
    std::uint32_t bits = 0;
    std::memcpy(&bits, &t, sizeof(bits));
    write_u32(tout, bits);
  }
  if (!tout) throw InputError(times.string(), "write failed (disk full or I/O error)");
}

Json describe(const Simulation& sim, std::size_t frames) {
  const SimConfig& c = sim.config();
  Json j;
  j["scene"] = c.scene;
  if (c.repeat_blocks) j["repeat_blocks"] = true;
  j["sensor"] = c.sensor;
  j["trajectory"] = c.trajectory;
  j["seed"] = c.seed;
  j["length_m"] = c.length_m;
  j["travelled_m"] = sim.trajectory().length_m();
  j["frames"] = frames;
  j["rate_hz"] = sim.sensor().rate_hz;
  j["deskewed"] = c.deskew;
  j["range_noise_m"] = sim.sensor().noise_sigma_m;
  j["origin"] = {
      {"lat_deg", c.origin.lat_deg}, {"lon_deg", c.origin.lon_deg}, {"h_m", c.origin.h_m}};
  j["world_frame"] = "local ENU at origin (x east, y north, z up)";
  j["sensor_frame"] = "x forward, y left, z up";
  j["T_world_frame0"] = matrix_json(sim.world_from_frame0().matrix());
  j["label_format"] = "uint32: class | instance << 16";
  j["classes"] = classes_json();
  if (c.imu_rate_hz > 0) {
    const ImuTruth& truth = sim.imu_truth();
    const auto vec = [](const Eigen::Vector3d& v) { return Json::array({v.x(), v.y(), v.z()}); };
    j["imu"] = {{"rate_hz", c.imu_rate_hz},
                {"part", "Bosch BMI055 (datasheet noise densities and ranges)"},
                {"accel_bias_start", vec(truth.accel_bias_start)},
                {"gyro_bias_start", vec(truth.gyro_bias_start)},
                {"saturated_samples", truth.saturated}};
  }
  return j;
}

}  // namespace

Simulation::Simulation(const SimConfig& config)
    : config_(config), sensor_(sensor_model(config.sensor)) {
  check_config(config_);
  if (config_.rate_hz > 0) sensor_.rate_hz = config_.rate_hz;
  if (config_.noise_m >= 0) {
    sensor_.noise_sigma_m = config_.noise_m;
    sensor_.noise_per_m = 0.0;
  }
  if (config_.dropout >= 0) sensor_.dropout = config_.dropout;
  const SceneKind kind = parse_scene_kind(config_.scene);
  parse_gnss_mode(config_.gnss);
  layout_ = route_layout(kind);
  plan_ = plan_route(
      TrajectoryRequest{config_.trajectory, config_.length_m, config_.speed_mps, config_.seed},
      layout_);
  auto path = std::make_shared<const PathIndex>(plan_.xy);
  SceneRequest request;
  request.kind = kind;
  request.seed = config_.seed;
  request.repeat_blocks = config_.repeat_blocks;
  request.clearance = clearance_for(plan_.platform, path);
  if (!plan_.kitti_poses.empty()) request.route_terrain = raster_from_route(plan_);
  scene_ = make_scene(request);
  trajectory_ = build_trajectory(plan_, scene_->ground(), layout_, config_.seed);
  if (config_.imu_rate_hz > 0) {
    config_.imu_model.rate_hz = config_.imu_rate_hz;
    imu_ = simulate_imu(trajectory_, config_.imu_model, config_.seed, &imu_truth_);
  }
}

std::vector<io::ImuSample> Simulation::imu_between(double t0, double t1) const {
  const double offset = config_.imu_model.time_offset_s;
  const auto first = std::lower_bound(
      imu_.begin(), imu_.end(), t0, [&](const io::ImuSample& s, double t) { return s.t - offset < t; });
  const auto last = std::lower_bound(
      first, imu_.end(), t1, [&](const io::ImuSample& s, double t) { return s.t - offset < t; });
  return {first, last};
}

Simulation::~Simulation() = default;

std::size_t Simulation::frame_count() const {
  if (sensor_.kind == SensorKind::kAerial) return 0;
  const double sweeps = std::floor(trajectory_.duration() / sensor_.period_s() + 1e-9);
  std::size_t n = sweeps > 0 ? static_cast<std::size_t>(sweeps) : 0;
  if (config_.max_frames >= 0) n = std::min(n, static_cast<std::size_t>(config_.max_frames));
  return n;
}

Scan Simulation::frame(std::size_t i) {
  const double t0 = frame_time(i);
  const double reach = config_.gnss != "none" ? kGnssSkyReach : 0.0;
  prepare_sweep(*scene_, sensor_, trajectory_, t0, reach);
  ScanOptions options;
  options.deskew = config_.deskew;
  options.threads = config_.threads;
  return simulate_sweep(*scene_, sensor_, trajectory_, t0, hash_key(config_.seed, kFrameSalt, i),
                        options);
}

PointCloud Simulation::uav(Similarity* uav_from_world) {
  Eigen::Vector2d lo = trajectory_.positions().front().head<2>(), hi = lo;
  for (const auto& p : trajectory_.positions()) {
    lo = lo.cwiseMin(p.head<2>());
    hi = hi.cwiseMax(p.head<2>());
  }
  UavOptions o;
  o.area_lo = lo - Eigen::Vector2d(config_.uav_margin_m, config_.uav_margin_m);
  o.area_hi = hi + Eigen::Vector2d(config_.uav_margin_m, config_.uav_margin_m);
  o.density_per_m2 = config_.uav_density_per_m2;
  o.noise_m = config_.noise_m >= 0 ? config_.noise_m : sensor_.noise_sigma_m;
  o.seed = hash_key(config_.seed, 0x0A5ull);
  *uav_from_world = random_similarity(config_.seed);
  return simulate_uav(*scene_, o, *uav_from_world, config_.threads);
}

namespace {

// imu.txt (the samples up to the end of the last sweep written, on the IMU
// clock, so the stamps line up with times.txt's frame-0 origin) and
// imu_calib.txt.
void write_imu(const fs::path& dir, const Simulation& sim, std::size_t frames) {
  const double origin = sim.frame_time(0);
  const double end = sim.frame_time(frames - 1) + sim.sensor().period_s();
  std::vector<io::ImuSample> samples = sim.imu_between(origin, end + 1e-9);
  for (io::ImuSample& s : samples) s.t -= origin;
  write_text(dir / "imu.txt", io::format_imu_samples(samples));
  write_text(dir / "imu_calib.txt", io::format_imu_calib(sim.imu_calib()));
}

}  // namespace

SimSummary run_simulation(const SimConfig& config, std::ostream* log) {
  const auto started = std::chrono::steady_clock::now();
  Simulation sim(config);
  SimSummary summary;
  summary.out = config.out;
  summary.travelled_m = sim.trajectory().length_m();
  summary.duration_s = sim.trajectory().duration();
  const bool write = !config.out.empty();
  const fs::path dir(config.out);
  const auto make_dir = [&](const fs::path& p) {
    std::error_code ec;
    fs::create_directories(p, ec);
    if (ec) throw InputError(p.string(), "cannot create directory: " + ec.message());
  };
  if (write) make_dir(dir);
  const auto elapsed = [&] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  };

  if (sim.sensor().kind == SensorKind::kAerial) {
    Similarity uav_from_world;
    const PointCloud cloud = sim.uav(&uav_from_world);
    summary.frames = 1;
    summary.points = cloud.size();
    summary.points_per_frame = static_cast<double>(cloud.size());
    if (write) {
      io::write_cloud((dir / "uav.ply").string(), cloud);
      const Similarity world_from_uav = uav_from_world.inverse();
      const Pose frame0 = sim.world_from_frame0();
      Similarity world_from_frame0;
      world_from_frame0.rotation = frame0.linear();
      world_from_frame0.translation = frame0.translation();
      const Similarity frame0_from_uav = world_from_frame0.inverse().compose(world_from_uav);
      Json truth;
      truth["convention"] = "p_target = scale * R * p_uav + t; matrices 4x4 row-major";
      truth["target"] =
          "frame 0 of the drive (poses.txt frame of the same scene, seed and trajectory)";
      truth["scale"] = frame0_from_uav.scale;
      Json rotation = Json::array(), translation = Json::array();
      for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 3; ++c) rotation.push_back(frame0_from_uav.rotation(r, c));
        translation.push_back(frame0_from_uav.translation[r]);
      }
      truth["rotation"] = rotation;
      truth["translation"] = translation;
      truth["transform"] = matrix_json(frame0_from_uav.matrix());
      truth["T_world_uav"] = matrix_json(world_from_uav.matrix());
      truth["T_world_frame0"] = matrix_json(frame0.matrix());
      truth["uav_file"] = "uav.ply";
      truth["points"] = cloud.size();
      write_text(dir / "truth.json", truth.dump(2) + "\n");
      write_text(dir / "sim.json", describe(sim, 0).dump(2) + "\n");
    }
    summary.seconds = elapsed();
    summary.frames_per_second = 1.0 / std::max(summary.seconds, 1e-9);
    return summary;
  }

  const std::size_t frames = sim.frame_count();
  if (frames == 0) {
    throw InputError("--length-m", "the trajectory is too short for one sweep of the sensor");
  }
  // Checked before the first sweep: a preview that can never be drawn is a
  // mistake to report, not a silent omission after minutes of simulation.
  if (!config.preview_png.empty() &&
      (config.preview_frame < 0 || static_cast<std::size_t>(config.preview_frame) >= frames)) {
    throw InputError("--preview-frame", "frame " + std::to_string(config.preview_frame) +
                                            " is past the last of the " + std::to_string(frames) +
                                            " sweeps (0 to " + std::to_string(frames - 1) + ")");
  }
  const GnssMode gnss_mode = parse_gnss_mode(config.gnss);
  const geo::GeoFrame geo_frame(config.origin);
  GnssSimulator gnss(gnss_mode, hash_key(config.seed, 0x6E5ull), geo_frame);
  const double gnss_rate = config.gnss_rate_hz > 0       ? config.gnss_rate_hz
                           : gnss_mode == GnssMode::kRtk ? 5.0
                                                         : 1.0;
  std::size_t gnss_index = 0;
  std::string poses_text, times_text, gnss_text = GnssSimulator::csv_header() + "\n";
  if (write) {
    make_dir(dir / "velodyne");
    make_dir(dir / "labels");
    if (!config.deskew) make_dir(dir / "times");
  }
  const Pose frame0_inverse = sim.world_from_frame0().inverse();
  const double period = sim.sensor().period_s();
  for (std::size_t i = 0; i < frames; ++i) {
    const Scan scan = sim.frame(i);
    summary.points += scan.cloud.size();
    if (write) write_frame_truth(dir, i, scan.cloud, !config.deskew);
    poses_text += kitti_pose_line(frame0_inverse * scan.pose) + "\n";
    // %.17g round-trips: a reader gets the very double the simulator used.
    char buf[40];
    std::snprintf(buf, sizeof(buf), "%.17g\n", scan.time - sim.frame_time(0));
    times_text += buf;
    if (gnss_mode != GnssMode::kNone) {
      // Fixes falling inside this sweep, against the tiles it prepared.
      while (true) {
        const double t = sim.trajectory().start_time() + gnss_index / gnss_rate;
        if (t >= scan.time + period - 1e-9) break;  // the next sweep owns its start instant
        ++gnss_index;
        if (const auto f = gnss.fix(t, sim.trajectory().at(t).translation(), sim.scene())) {
          gnss_text += GnssSimulator::csv_row(*f) + "\n";
        }
      }
    }
    if (!config.preview_png.empty() && static_cast<long>(i) == config.preview_frame) {
      const double half_extent = config.preview_half_extent_m > 0 ? config.preview_half_extent_m
                                 : config.scene == "indoor"
                                     ? 12.0
                                     : std::min(60.0, sim.sensor().max_range_m);
      write_png(config.preview_png, render_top_view(scan.cloud, half_extent, kPreviewPixels));
    }
    if (log && (i % 20 == 0 || i + 1 == frames)) {
      *log << "simulate: frame " << i + 1 << "/" << frames << ", " << scan.cloud.size()
           << " points\n";
    }
  }
  summary.frames = frames;
  summary.points_per_frame = static_cast<double>(summary.points) / static_cast<double>(frames);
  summary.gnss_fixes = gnss.fixes();
  summary.gnss_outages = gnss.outages();
  summary.gnss_outliers = gnss.outliers();
  if (write) {
    write_text(dir / "poses.txt", poses_text);
    write_text(dir / "times.txt", times_text);
    if (gnss_mode != GnssMode::kNone) write_text(dir / "gnss.csv", gnss_text);
    write_text(dir / "sim.json", describe(sim, frames).dump(2) + "\n");
    if (config.imu_rate_hz > 0) write_imu(dir, sim, frames);
  }
  summary.imu_samples = sim.imu().size();
  summary.seconds = elapsed();
  summary.frames_per_second = static_cast<double>(frames) / std::max(summary.seconds, 1e-9);
  return summary;
}

}  // namespace waymark::sim
