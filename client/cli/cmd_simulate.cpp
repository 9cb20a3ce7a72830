// waymark simulate: LiDAR scans with ground truth from a procedural scene.
#include <cstdio>
#include <iostream>

#include "args.hpp"
#include "commands.hpp"
#include "common/error.hpp"
#include "geo/geo_frame.hpp"
#include "output.hpp"
#include "sim/gnss.hpp"
#include "sim/simulator.hpp"

namespace waymark::cli {

namespace {

// Names on the command line are usage, not input data: a wrong one is exit 2.
void check_names(const sim::SimConfig& c) {
  try {
    sim::parse_scene_kind(c.scene);
    sim::sensor_model(c.sensor);
    sim::parse_gnss_mode(c.gnss);
  } catch (const InputError& e) {
    throw UsageError(e.what());
  }
  const bool known = c.trajectory == "loop" || c.trajectory == "figure8" ||
                     c.trajectory == "random" ||
                     (c.trajectory.rfind("kitti:", 0) == 0 && c.trajectory.size() > 6);
  if (!known) {
    throw UsageError("unknown --trajectory '" + c.trajectory +
                     "' (expected loop, figure8, random or kitti:POSES)");
  }
}

sim::SimConfig config_from(const ArgParser& parser) {
  sim::SimConfig c;
  c.scene = *parser.get("scene");
  c.sensor = *parser.get("sensor");
  c.trajectory = *parser.get("trajectory");
  c.length_m = parser.get_double("length-m", c.length_m);
  const long seed = parser.get_int("seed", 1);
  if (seed < 0) throw UsageError("--seed must be a non-negative integer");
  c.seed = static_cast<std::uint64_t>(seed);
  c.out = parser.get("out").value_or("");
  c.rate_hz = parser.get_double("rate", 0.0);
  c.max_frames = parser.get_int("frames", -1);
  c.speed_mps = parser.get_double("speed", 0.0);
  c.gnss = *parser.get("gnss");
  c.gnss_rate_hz = parser.get_double("gnss-rate", 0.0);
  if (const auto origin = parser.get("origin")) c.origin = geo::parse_geodetic(*origin, "--origin");
  c.deskew = parser.has("deskew");
  c.noise_m = parser.get_double("noise-m", -1.0);
  c.dropout = parser.get_double("dropout", -1.0);
  c.preview_png = parser.get("preview").value_or("");
  c.preview_frame = parser.get_int("preview-frame", 0);
  c.preview_half_extent_m = parser.get_double("preview-extent", 0.0);
  c.threads = static_cast<int>(parser.get_int("threads", 2));
  c.uav_density_per_m2 = parser.get_double("uav-density", c.uav_density_per_m2);
  c.imu_rate_hz = parser.get_double("imu", 0.0);
  if (c.out.empty() && !parser.has("dry-run"))
    throw UsageError("missing required option --out (or --dry-run)");
  if (parser.has("dry-run")) c.out.clear();
  if (c.max_frames < -1) throw UsageError("--frames must be a positive count");
  check_names(c);
  return c;
}

}  // namespace

int run_simulate(const Args& args) {
  ArgParser parser(
      "simulate",
      "--scene urban|campus|indoor|river --sensor hdl64|hdl32|vlp16|os0|l515|uav "
      "--trajectory loop|figure8|random|kitti:POSES --length-m L --seed N --out DIR [--json]");
  parser.choice("scene", "procedural scene", "urban", {"urban", "campus", "indoor", "river"})
      .choice("sensor", "simulated sensor", "hdl64",
              {"hdl64", "hdl32", "vlp16", "os0", "l515", "uav"})
      .option("trajectory", "loop, figure8, random (hand-held walk) or kitti:POSES_FILE", "loop")
      .number("length-m", "length of the trajectory in metres", "200", 1, 100000)
      .integer("seed", "scene and noise seed (same seed, same bytes)", "1", 0, 2147483647)
      .option("out", "output directory (KITTI layout plus ground truth)")
      .integer("frames", "stop after this many sweeps", std::nullopt, 1, 10000000)
      .number("rate", "sweep rate in Hz (default: the sensor's, 10 or 30)", std::nullopt, 0.1, 1000)
      .number("speed", "platform speed in m/s (default: car 8, boat 3, walker 1.2)", std::nullopt,
              0.01, 100)
      .choice("gnss", "GNSS fixes into gnss.csv: none, standard or rtk", "none",
              {"none", "standard", "rtk"})
      .number("gnss-rate", "GNSS fix rate in Hz (default 1 standard, 5 rtk)", std::nullopt, 0.01,
              100)
      .option("origin", "geodetic origin of the world frame: LAT,LON[,H]", "49.0110,8.4240,115")
      .flag("deskew", "report points in the sweep-start frame (no motion distortion)")
      .number("noise-m", "range noise sigma in metres (default: the sensor's)", std::nullopt, 0, 1)
      .number("dropout", "share of beams lost at random (default: the sensor's)", std::nullopt, 0,
              0.99)
      .option("preview", "write a top-view PNG of one frame")
      .integer("preview-frame", "the frame to draw with --preview", "0", 0, 10000000)
      .number("preview-extent", "half width of the --preview picture in metres (default: by scene)",
              std::nullopt, 1, 100000)
      .integer("threads", "ray-casting threads", "2", 1, 256)
      .number("uav-density", "uav: points per square metre", "10", 0.01, 10000)
      .number("imu", "also simulate an IMU (BMI055) at this rate: imu.txt, imu_calib.txt",
              std::nullopt, 50, 2000)
      .flag("dry-run", "simulate without writing files (timing)")
      .flag("json", "print one JSON object on stdout");
  parser.parse(args);
  if (parser.help_requested()) {
    std::cout << parser.usage();
    return 0;
  }
  const sim::SimConfig config = config_from(parser);
  const bool json = parser.has("json");
  const sim::SimSummary s = sim::run_simulation(config, &std::cerr);

  Json j;
  j["frames"] = s.frames;
  j["points_per_frame"] = s.points_per_frame;
  j["out"] = s.out;
  j["points"] = s.points;
  j["scene"] = config.scene;
  j["sensor"] = config.sensor;
  j["trajectory"] = config.trajectory;
  j["seed"] = config.seed;
  j["travelled_m"] = s.travelled_m;
  if (config.imu_rate_hz > 0) j["imu_samples"] = s.imu_samples;
  j["duration_s"] = s.duration_s;
  j["seconds"] = s.seconds;
  j["frames_per_second"] = s.frames_per_second;
  if (config.gnss != "none") {
    j["gnss_fixes"] = s.gnss_fixes;
    j["gnss_outages"] = s.gnss_outages;
    j["gnss_outliers"] = s.gnss_outliers;
  }
  if (json) {
    print_json(j);
    return 0;
  }
  std::printf(
      "simulated %zu frames (%.0f points each) of %s/%s along %.1f m in %.1f s (%.2f frames/s)\n",
      s.frames, s.points_per_frame, config.scene.c_str(), config.sensor.c_str(), s.travelled_m,
      s.seconds, s.frames_per_second);
  if (!s.out.empty()) std::printf("wrote %s\n", s.out.c_str());
  return 0;
}

}  // namespace waymark::cli
