// bench_lio: LiDAR-inertial against LiDAR-only odometry on simulated
// hand-held walks, the same scans fed to both in the same run.
//
//   bench_lio [--scene indoor] [--sensor l515] [--trajectory random] [--length-m 80]
//             [--frames 1800] [--seeds 1,2,3] [--imu-rate 200] [--profile solid-state]
//             [--window FIRST:LAST] [--imu-set KEY=VALUE]...
//
// Per seed: ATE (SE(3)-aligned RMSE over the whole walk, and over the
// window's frames alone), CPU per frame (thread CPU time of the calling
// thread: simulation excluded), failed frames, IMU-flagged frames. The
// walks and the IMU are simulated in memory (sim/imu.hpp: BMI055 noise).
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "bench_record.hpp"
#include "bench_support.hpp"
#include "eval/metrics.hpp"
#include "odometry/imu_odometry.hpp"
#include "sim/simulator.hpp"

namespace {

using waymark::odometry::Pose;
using Json = nlohmann::ordered_json;
namespace bench = waymark::bench;
namespace odometry = waymark::odometry;
namespace sim = waymark::sim;
namespace eval = waymark::eval;

struct Options {
  sim::SimConfig sim;
  std::vector<std::uint64_t> seeds{1, 2, 3};
  std::string profile = "solid-state";
  long window_first = -1, window_last = -1;
  odometry::ImuOdometryConfig imu;
  Json sets = Json::object();  // every --imu-set, recorded
  // --truth-prior T_SIGMA_M,R_SIGMA_RAD: a third odometry whose prior is the
  // true pose with these sigmas (0,0: no such run), the ceiling a perfect
  // prediction would give the same registration.
  double truth_translation_sigma = 0.0, truth_rotation_sigma = 0.0;
};

// --imu-set KEY=VALUE: the inertial settings a run may change.
void apply_imu_set(Options& o, const std::string& text) {
  const auto eq = text.find('=');
  if (eq == std::string::npos) throw std::invalid_argument("--imu-set KEY=VALUE");
  const std::string key = text.substr(0, eq);
  const double v = std::stod(text.substr(eq + 1));
  if (key == "scan_information_scale")
    o.imu.scan_information_scale = v;
  else if (key == "noise_inflation")
    o.imu.noise_inflation = v;
  else if (key == "init_frames")
    o.imu.init_frames = static_cast<int>(v);
  else if (key == "max_gap_s")
    o.imu.max_gap_s = v;
  else if (key == "initial_accel_bias_sigma")
    o.imu.initial_accel_bias_sigma = v;
  else if (key == "gate_floor_voxels")
    o.imu.gate_floor_voxels = v;
  else if (key == "initial_gyro_bias_sigma")
    o.imu.initial_gyro_bias_sigma = v;
  else
    throw std::invalid_argument("unknown --imu-set key " + key);
  o.sets[key] = v;
}

struct Series {
  std::vector<Pose> poses;
  std::vector<double> cpu_ms;
  std::vector<double> threshold_m;  // the correspondence gate (FrameResult::threshold_m)
  std::size_t failed = 0;
  std::size_t imu_used = 0, imu_flagged = 0;
  // Frame-to-frame motion errors of the IMU's prediction and of constant
  // velocity from the same (LiDAR-inertial) poses, against the truth at
  // the solve instants.
  std::vector<double> imu_motion_error_m, cv_motion_error_m;
  std::vector<double> imu_motion_error_rad, cv_motion_error_rad;
};

double ate(const std::vector<Pose>& truth, const std::vector<Pose>& estimate, long first,
           long last) {
  if (first < 0) return eval::absolute_trajectory_error(truth, estimate).rmse_m;
  const auto b = static_cast<std::size_t>(first);
  const auto e = std::min(truth.size(), static_cast<std::size_t>(last) + 1);
  if (b + 2 > e) return -1.0;
  const std::vector<Pose> t(truth.begin() + b, truth.begin() + e);
  const std::vector<Pose> s(estimate.begin() + b, estimate.begin() + e);
  return eval::absolute_trajectory_error(t, s).rmse_m;
}

Json summary(const Series& s, const std::vector<Pose>& truth, const Options& o) {
  Json j;
  j["ate_m"] = ate(truth, s.poses, -1, -1);
  if (o.window_first >= 0) j["window_ate_m"] = ate(truth, s.poses, o.window_first, o.window_last);
  j["cpu_ms_per_frame_median"] = bench::median(s.cpu_ms);
  j["cpu_ms_per_frame_p99"] = bench::percentile(s.cpu_ms, 0.99);
  j["cpu_ms_per_frame_mean"] = bench::mean(s.cpu_ms);
  j["failed_frames"] = s.failed;
  j["gate_m_median"] = bench::median(s.threshold_m);
  return j;
}

Json run_seed(const Options& o, std::uint64_t seed) {
  sim::SimConfig config = o.sim;
  config.seed = seed;
  sim::Simulation simulation(config);
  const auto base = *odometry::config_for_profile(o.profile);
  odometry::Odometry lidar(base);
  odometry::LidarInertialOdometry inertial(base, simulation.imu_calib(), o.imu);
  odometry::Odometry truth_fed(base);
  const bool with_truth = o.truth_translation_sigma > 0.0 && o.truth_rotation_sigma > 0.0;
  Series alone, fused, ceiling;
  std::vector<Pose> solve_truth, solved;  // world_T_lidar at the solve instants
  std::vector<Pose> truth;
  Pose first_inverse = Pose::Identity();
  const std::size_t frames = simulation.frame_count();
  for (std::size_t i = 0; i < frames; ++i) {
    sim::Scan scan = simulation.frame(i);
    if (i == 0) first_inverse = scan.pose.inverse();
    scan.cloud.timestamp = scan.time;
    truth.push_back(first_inverse * scan.pose);
    if (i > 0)
      inertial.add_samples(
          simulation.imu_between(simulation.frame_time(i - 1), simulation.frame_time(i)));

    double start = bench::thread_cpu_ms();
    const odometry::FrameResult a = lidar.register_scan(scan.cloud);
    alone.cpu_ms.push_back(bench::thread_cpu_ms() - start);
    alone.poses.push_back(a.pose);
    alone.failed += a.failed() ? 1 : 0;
    alone.threshold_m.push_back(a.threshold_m);

    start = bench::thread_cpu_ms();
    const odometry::LioFrameResult b = inertial.register_scan(scan.cloud);
    fused.cpu_ms.push_back(bench::thread_cpu_ms() - start);
    fused.poses.push_back(b.frame.pose);
    fused.failed += b.frame.failed() ? 1 : 0;
    fused.threshold_m.push_back(b.frame.threshold_m);
    fused.imu_used += b.has(odometry::kImuUsed) ? 1 : 0;
    solve_truth.push_back(simulation.trajectory().at(b.solve_time));
    solved.push_back(inertial.odometry().pose());
    if (b.has(odometry::kImuUsed) && solved.size() >= 3) {
      const std::size_t k = solved.size() - 1;
      const Pose true_motion = solve_truth[k - 1].inverse() * solve_truth[k];
      const Pose imu_motion = solved[k - 1].inverse() * b.imu_prediction;
      const Pose cv_motion = solved[k - 2].inverse() * solved[k - 1];
      const Pose ei = imu_motion.inverse() * true_motion, ec = cv_motion.inverse() * true_motion;
      fused.imu_motion_error_m.push_back(ei.translation().norm());
      fused.cv_motion_error_m.push_back(ec.translation().norm());
      fused.imu_motion_error_rad.push_back(Eigen::AngleAxisd(ei.linear()).angle());
      fused.cv_motion_error_rad.push_back(Eigen::AngleAxisd(ec.linear()).angle());
    }
    fused.imu_flagged += (b.imu_flags & odometry::kImuBadData) ? 1 : 0;
    if (with_truth) {
      start = bench::thread_cpu_ms();
      odometry::PosePrior prior;
      // The truth at the instant the odometry solves for, in its internal
      // world (the first scan's sensor frame at that instant).
      prior.pose = solve_truth.front().inverse() * solve_truth.back();
      prior.translation_sigma_m = o.truth_translation_sigma;
      prior.rotation_sigma_rad = o.truth_rotation_sigma;
      const odometry::FrameResult c = i == 0 ? truth_fed.register_scan(scan.cloud)
                                             : truth_fed.register_scan_at_solve(scan.cloud, prior);
      ceiling.cpu_ms.push_back(bench::thread_cpu_ms() - start);
      ceiling.poses.push_back(c.pose);
      ceiling.failed += c.failed() ? 1 : 0;
    }

    if (i % 300 == 0)
      std::cerr << "bench_lio: seed " << seed << " frame " << i << "/" << frames << "\n";
  }
  Json j;
  j["seed"] = seed;
  j["frames"] = frames;
  j["travelled_m"] = simulation.trajectory().length_m();
  j["lidar_only"] = summary(alone, truth, o);
  Json with_imu = summary(fused, truth, o);
  with_imu["imu_frames"] = fused.imu_used;
  with_imu["imu_flagged_frames"] = fused.imu_flagged;
  with_imu["motion_error_median"] = {
      {"imu_prediction_m", bench::median(fused.imu_motion_error_m)},
      {"constant_velocity_m", bench::median(fused.cv_motion_error_m)},
      {"imu_prediction_rad", bench::median(fused.imu_motion_error_rad)},
      {"constant_velocity_rad", bench::median(fused.cv_motion_error_rad)}};
  const auto& state = inertial.filter().state();
  const auto& imu_truth = simulation.imu_truth();
  with_imu["gyro_bias_error_radps"] = (state.gyro_bias - imu_truth.gyro_bias_end).norm();
  with_imu["accel_bias_error_mps2"] = (state.accel_bias - imu_truth.accel_bias_end).norm();
  j["lidar_inertial"] = with_imu;
  if (with_truth) j["truth_prior"] = summary(ceiling, truth, o);
  return j;
}

std::vector<std::uint64_t> parse_seeds(const std::string& text) {
  std::vector<std::uint64_t> seeds;
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, ',')) seeds.push_back(std::stoull(item));
  return seeds;
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  o.sim.scene = "indoor";
  o.sim.sensor = "l515";
  o.sim.trajectory = "random";
  o.sim.length_m = 80.0;
  o.sim.max_frames = 1800;
  o.sim.imu_rate_hz = 200.0;
  try {
    for (int i = 1; i < argc; ++i) {
      const std::string arg = argv[i];
      const auto value = [&]() -> std::string {
        if (i + 1 >= argc) throw std::invalid_argument(arg + " needs a value");
        return argv[++i];
      };
      if (arg == "--scene")
        o.sim.scene = value();
      else if (arg == "--sensor")
        o.sim.sensor = value();
      else if (arg == "--trajectory")
        o.sim.trajectory = value();
      else if (arg == "--length-m")
        o.sim.length_m = std::stod(value());
      else if (arg == "--frames")
        o.sim.max_frames = std::stol(value());
      else if (arg == "--seeds")
        o.seeds = parse_seeds(value());
      else if (arg == "--imu-rate")
        o.sim.imu_rate_hz = std::stod(value());
      else if (arg == "--profile")
        o.profile = value();
      else if (arg == "--truth-prior") {
        const std::string v = value();
        const auto comma = v.find(',');
        if (comma == std::string::npos) throw std::invalid_argument("--truth-prior T_M,R_RAD");
        o.truth_translation_sigma = std::stod(v.substr(0, comma));
        o.truth_rotation_sigma = std::stod(v.substr(comma + 1));
      } else if (arg == "--imu-set")
        apply_imu_set(o, value());
      else if (arg == "--window") {
        const std::string w = value();
        const auto colon = w.find(':');
        if (colon == std::string::npos) throw std::invalid_argument("--window FIRST:LAST");
        o.window_first = std::stol(w.substr(0, colon));
        o.window_last = std::stol(w.substr(colon + 1));
      } else {
        throw std::invalid_argument("unknown option " + arg);
      }
    }
    if (!odometry::config_for_profile(o.profile)) throw std::invalid_argument("unknown --profile");
  } catch (const std::exception& e) {
    std::cerr << "bench_lio: " << e.what() << "\n";
    return 2;
  }
  Json j;
  j["bench"] = "lio";
  j["invocation"] = bench::invocation<Json>(argc, argv);
  j["settings"] = {{"scene", o.sim.scene},
                   {"sensor", o.sim.sensor},
                   {"trajectory", o.sim.trajectory},
                   {"length_m", o.sim.length_m},
                   {"frames", o.sim.max_frames},
                   {"imu_rate_hz", o.sim.imu_rate_hz},
                   {"imu_part", "BMI055 (sim/imu.hpp)"},
                   {"profile", o.profile},
                   {"window", {o.window_first, o.window_last}},
                   {"imu_set", o.sets},
                   {"truth_prior_sigmas", {o.truth_translation_sigma, o.truth_rotation_sigma}}};
  j["load_average_start"] = bench::load_average();
  Json runs = Json::array();
  for (const std::uint64_t seed : o.seeds) runs.push_back(run_seed(o, seed));
  j["runs"] = runs;
  j["load_average_end"] = bench::load_average();
  std::cout << j.dump(2) << "\n";
  return 0;
}
