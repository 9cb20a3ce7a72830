// waymark odometry INPUT --out POSES: LiDAR odometry over a sequence of
// scans (a KITTI sequence folder with velodyne/*.bin, or a folder of clouds
// in natural name order). Writes one pose per scan; frames that cannot be
// registered are reported and dead-reckoned, and the session goes on.
// Frames whose registration failed its self-assessment and every recovery
// are `slid` (counted among the failed ones, and apart); frames a recovery
// saved are `recovered`. Exits 1 when no frame registered.
#include <algorithm>
#include <cctype>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <numbers>
#include <optional>

#include "args.hpp"
#include "cloud/imu_file.hpp"
#include "odometry/imu_odometry.hpp"
#include "cloud/sequence.hpp"
#include "commands.hpp"
#include "common/error.hpp"
#include "eval/trajectory.hpp"
#include "odometry/odometry.hpp"
#include "output.hpp"

namespace waymark::cli {

namespace {

using odometry::OdometryConfig;

OdometryConfig build_config(const ArgParser& parser) {
  const std::string profile = parser.get("profile").value_or("spinning");
  std::optional<OdometryConfig> config = odometry::config_for_profile(profile);
  if (!config) throw UsageError("unknown --profile '" + profile + "' (spinning or solid-state)");
  OdometryConfig c = *config;
  if (const auto a = parser.get("association")) {
    if (*a == "nn")
      c.association = odometry::Association::kNearestNeighbor;
    else if (*a == "projective")
      c.association = odometry::Association::kProjective;
    else
      throw UsageError("--association is nn or projective, got '" + *a + "'");
  }
  if (const auto n = parser.get("normals")) {
    if (*n == "range-image")
      c.normals = odometry::NormalMethod::kRangeImage;
    else if (*n == "knn")
      c.normals = odometry::NormalMethod::kKnn;
    else
      throw UsageError("--normals is range-image or knn, got '" + *n + "'");
  }
  if (const auto d = parser.get("deskew")) {
    if (*d == "auto")
      c.deskew.mode = odometry::DeskewMode::kAuto;
    else if (*d == "off")
      c.deskew.mode = odometry::DeskewMode::kOff;
    else if (*d == "time")
      c.deskew.mode = odometry::DeskewMode::kTime;
    else if (*d == "azimuth")
      c.deskew.mode = odometry::DeskewMode::kAzimuth;
    else
      throw UsageError("--deskew is auto, off, time or azimuth, got '" + *d + "'");
  }
  c.range_image.rows = static_cast<int>(parser.get_int("rows", c.range_image.rows));
  c.range_image.cols = static_cast<int>(parser.get_int("cols", c.range_image.cols));
  c.voxel_size_m = parser.get_double("voxel", c.voxel_size_m);
  c.min_range_m = parser.get_double("min-range", c.min_range_m);
  c.max_range_m = parser.get_double("max-range", c.max_range_m);
  c.deskew.reference = parser.get_double("deskew-reference", c.deskew.reference);
  if (!(c.deskew.reference >= 0.0 && c.deskew.reference <= 1.0)) {
    throw UsageError("--deskew-reference is a sweep fraction in [0, 1]");
  }
  if (c.range_image.rows < 1 || c.range_image.cols < 1 || c.range_image.rows > 4096 ||
      c.range_image.cols > 65536) {
    throw UsageError("--rows must be 1..4096 and --cols 1..65536");
  }
  if (!(c.voxel_size_m > 0.0) || !(c.max_range_m > c.min_range_m) || c.min_range_m < 0.0) {
    throw UsageError("need --voxel > 0 and 0 <= --min-range < --max-range");
  }
  return c;
}

double percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const double rank = q * static_cast<double>(v.size() - 1);
  const auto lo = static_cast<std::size_t>(rank);
  const std::size_t hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (rank - static_cast<double>(lo)) * (v[hi] - v[lo]);
}

}  // namespace

int run_odometry(const Args& args) {
  ArgParser parser(
      "odometry",
      "INPUT --out POSES [--profile spinning|solid-state] [--format kitti|tum] [--json]");
  parser.option("out", "pose file to write (one pose per scan, in the first scan's frame)")
      .choice("profile", "spinning (rotating LiDAR) or solid-state (hand-held depth camera)",
              "spinning", {"spinning", "solid-state"})
      .choice("format", "pose file format: kitti or tum", "kitti", {"kitti", "tum"})
      .option("prior", "KITTI pose file with one prior pose per scan (GNSS/INS, wheel odometry)")
      .number(
          "prior-sigma-m",
          "with --prior-sigma-deg: the prior's uncertainty; it is then fused into ICP, not only "
          "the initial value",
          std::nullopt, 0, 10000)
      .number("prior-sigma-deg", "the prior's rotation uncertainty (degrees)", std::nullopt, 0, 180)
      .option("imu", "IMU samples (imu.txt: t ax ay az gx gy gz) fused with the scans; "
                     "imu_calib.txt is read from beside it")
      .choice("association", "nn (voxel-map nearest neighbour) or projective (range image)",
              std::nullopt, {"nn", "projective"})
      .choice("normals", "range-image (edge-aware) or knn (PCA over nearest neighbours)",
              std::nullopt, {"range-image", "knn"})
      .choice("deskew", "auto, off, time (per-point time) or azimuth", std::nullopt,
              {"auto", "off", "time", "azimuth"})
      .number("deskew-reference",
              "sweep fraction the poses refer to: 0 sweep start (default), 0.5 middle, 1 end",
              std::nullopt, 0, 1)
      .integer("rows", "range image rows (about the number of beams)", std::nullopt, 1, 1024)
      .integer("cols", "range image columns", std::nullopt, 8, 16384)
      .number("voxel", "local map voxel size in metres", std::nullopt, 0.01, 10)
      .number("min-range", "drop points nearer than this (m)", std::nullopt, 0, 1000)
      .number("max-range", "drop points farther than this (m)", std::nullopt, 0.1, 100000)
      .flag("verbose", "one line per scan on stderr")
      .flag("json", "print one JSON object on stdout")
      .positionals(1, 1, "INPUT");
  parser.parse(args);
  if (parser.help_requested()) {
    std::cout << parser.usage();
    return 0;
  }
  const std::string out_path = parser.require("out");
  eval::PoseFormat format = eval::PoseFormat::kKitti;
  try {
    format = eval::pose_format_from_name(parser.get("format").value_or("kitti"));
  } catch (const std::invalid_argument& e) {
    throw UsageError(e.what());
  }
  const OdometryConfig config = build_config(parser);
  const io::ScanSequence sequence(parser.positional()[0]);
  std::optional<eval::Trajectory> priors;
  if (const auto prior_path = parser.get("prior")) {
    priors = eval::read_trajectory(*prior_path, eval::PoseFormat::kKitti);
    // One pose per scan: a shorter or longer file is most likely another sequence's.
    if (priors->size() != sequence.size()) {
      throw InputError(*prior_path, "has " + std::to_string(priors->size()) + " poses for " +
                                        std::to_string(sequence.size()) +
                                        " scans; --prior needs one pose per scan");
    }
  }
  const double prior_sigma_m = parser.get_double("prior-sigma-m", 0.0);
  const double prior_sigma_deg = parser.get_double("prior-sigma-deg", 0.0);
  const bool sigma_given = parser.has("prior-sigma-m") || parser.has("prior-sigma-deg");
  if (sigma_given && (!priors || !(prior_sigma_m > 0.0) || !(prior_sigma_deg > 0.0))) {
    throw UsageError("--prior-sigma-m and --prior-sigma-deg go together, both > 0, with --prior");
  }
  const bool verbose = parser.has("verbose");
  std::optional<odometry::LidarInertialOdometry> lio;
  if (const auto imu_path = parser.get("imu")) {
    if (priors) throw UsageError("--imu and --prior do not go together (each is the scan's prior)");
    const std::string calib_path =
        (std::filesystem::path(*imu_path).parent_path() / "imu_calib.txt").string();
    lio.emplace(config, io::read_imu_calib(calib_path));
    lio->add_samples(io::read_imu_file(*imu_path));
  }
  std::size_t imu_used = 0, imu_flagged = 0;
  Json imu_flag_counts = Json::object();
  Json imu_problems = Json::array();

  odometry::Odometry odometry(config);
  eval::Trajectory trajectory;
  std::vector<double> wall_ms;
  std::vector<double> cpu_ms;
  Json failed = Json::array();
  std::vector<std::size_t> keyframes;
  std::size_t degenerate = 0;
  std::size_t slid = 0;
  std::size_t recovered = 0;
  std::size_t registered = 0;
  std::vector<double> recovery_cpu_ms;
  for (std::size_t i = 0; i < sequence.size(); ++i) {
    const std::string& file = sequence.file(i);
    PointCloud scan;
    std::string read_error;
    try {
      io::SequenceScan read = sequence.read(i);
      if (!read.warning.empty() && i == 0)
        std::cerr << "warning: " << read.warning << "; not deskewing by time\n";
      scan = std::move(read.cloud);
    } catch (const InputError& e) {
      read_error = e.what();  // registered as an empty scan: flagged, dead-reckoned
    }
    std::optional<odometry::PosePrior> prior;
    if (priors) {
      prior = odometry::PosePrior{priors->poses[i], prior_sigma_m,
                                  prior_sigma_deg * std::numbers::pi / 180.0};
    }
    odometry::LioFrameResult inertial;
    if (lio) {
      inertial = lio->register_scan(scan);
      inertial.frame.ms.cpu_ms += inertial.imu_cpu_ms;
      if (inertial.has(odometry::kImuUsed)) ++imu_used;
      for (const auto& name : odometry::imu_flag_names(inertial.imu_flags)) {
        imu_flag_counts[name] = imu_flag_counts.value(name, 0) + 1;
      }
      if (inertial.imu_flags & odometry::kImuBadData) {
        ++imu_flagged;
        if (imu_problems.size() < 20) {
          imu_problems.push_back({{"frame", i},
                                  {"problem", inertial.imu_problem},
                                  {"flags", odometry::imu_flag_names(inertial.imu_flags)}});
        }
        if (verbose) std::cerr << "frame " << i << ": " << inertial.imu_problem << "; LiDAR alone\n";
      }
    }
    const odometry::FrameResult r = lio      ? inertial.frame
                                    : prior  ? odometry.register_scan(scan, *prior)
                                             : odometry.register_scan(scan);
    if (!r.has(odometry::kFirstFrame) && !r.has(odometry::kRejected)) {
      wall_ms.push_back(r.ms.total_ms);
      cpu_ms.push_back(r.ms.cpu_ms);
    }
    if (r.failed()) {
      failed.push_back({{"frame", i},
                        {"file", file},
                        {"error", read_error.empty() ? r.error : read_error},
                        {"flags", odometry::flag_names(r.flags)}});
      std::cerr << "frame " << i << " (" << file
                << "): " << (read_error.empty() ? r.error : read_error) << "\n";
    }
    if (r.keyframe) keyframes.push_back(i);
    if (r.has(odometry::kDegenerate)) ++degenerate;
    if (r.has(odometry::kSlid)) ++slid;
    if (r.has(odometry::kRecovered)) ++recovered;
    if (r.recovery_starts > 0) recovery_cpu_ms.push_back(r.ms.cpu_ms);
    if (r.registered()) ++registered;
    trajectory.poses.push_back(r.pose);
    trajectory.stamps.push_back(scan.timestamp != 0.0 ? scan.timestamp : static_cast<double>(i));
    if (verbose) {
      std::cerr << "frame " << i << ": " << r.ms.cpu_ms << " ms cpu (" << r.ms.total_ms
                << " wall: " << r.ms.preprocess_ms << " prepare, " << r.ms.registration_ms
                << " icp, " << r.ms.map_update_ms << " map), " << r.iterations
                << " iterations, inliers " << r.inlier_ratio << ", fit " << r.fit_share
                << " (session " << r.session_fit_share << "), " << r.recovery_starts
                << " recovery starts, map " << r.map_points;
      for (const auto& name : odometry::flag_names(r.flags)) std::cerr << " " << name;
      std::cerr << "\n";
    }
  }
  eval::write_trajectory(out_path, trajectory, format);

  Json j;
  j["frames"] = trajectory.size();
  j["ms_per_frame_median"] = percentile(wall_ms, 0.5);
  j["ms_per_frame_p99"] = percentile(wall_ms, 0.99);
  j["cpu_ms_per_frame_median"] = percentile(cpu_ms, 0.5);
  j["cpu_ms_per_frame_p99"] = percentile(cpu_ms, 0.99);
  j["failed_frames"] = failed.size();
  j["failed"] = failed;
  j["degenerate_frames"] = degenerate;
  j["slid_frames"] = slid;  // among failed_frames: registration failed its self-assessment
  j["recovered_frames"] = recovered;              // registered after a recovery from other starts
  j["recovery_frames"] = recovery_cpu_ms.size();  // frames a recovery ran on
  j["recovery_cpu_ms_median"] = percentile(recovery_cpu_ms, 0.5);
  j["registered_frames"] = registered;
  j["keyframes"] = keyframes.size();
  j["keyframe_indices"] = keyframes;
  j["profile"] = parser.get("profile").value_or("spinning");
  j["out"] = out_path;
  j["imu"] = lio.has_value();
  if (lio) {
    // Frames whose prior came from the IMU, frames whose IMU data was bad
    // (they ran on the LiDAR alone), counts per IMU flag and the first problems.
    j["imu_frames"] = imu_used;
    j["imu_flagged_frames"] = imu_flagged;
    j["imu_flags"] = imu_flag_counts;
    j["imu_problems"] = imu_problems;
    const odometry::ImuState& state = lio->filter().state();
    j["imu_gyro_bias"] = {state.gyro_bias.x(), state.gyro_bias.y(), state.gyro_bias.z()};
    j["imu_accel_bias"] = {state.accel_bias.x(), state.accel_bias.y(), state.accel_bias.z()};
  }
  // The CLI contract: 1 when the work failed, and with no frame registered
  // it did (the poses are still written: every one is a prediction).
  const int status = registered > 0 ? 0 : 1;
  if (registered == 0) std::cerr << "error: no frame registered\n";
  if (parser.has("json")) {
    print_json(j);
    return status;
  }
  std::printf(
      "frames    %zu (%zu failed, %zu of them slid; %zu recovered, %zu degenerate, %zu "
      "keyframes)\n",
      trajectory.size(), failed.size(), slid, recovered, degenerate, keyframes.size());
  std::printf("time      %.2f ms median, %.2f ms p99 per frame\n", percentile(wall_ms, 0.5),
              percentile(wall_ms, 0.99));
  std::printf("poses     %s\n", out_path.c_str());
  return status;
}

}  // namespace waymark::cli
