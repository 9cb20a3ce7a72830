// bench_odometry_sim: waymark odometry over distance on simulated drives and
// walks, scored against the simulator's ground truth with the KITTI relative
// error, ATE and RPE. The simulation runs in memory (nothing is written), so
// a 2 km HDL-64E drive needs no 9 GB of scans on disk. Prints one JSON object.
//
//   bench_odometry_sim --scene urban --sensor hdl64 --trajectory loop --length-m 2000
//       [--seed N] [--frames N] [--profile spinning|solid-state] [--segments 100,200,...]
//       [--peer-frames N] [--time-limit-s S] [--sim-threads N] [--set KEY=VALUE]...
//       [--trajectory kitti:POSES] [--first-frame N] [--verbose] [--trace] [--prior-from-truth]
//
// The peer is a scan-to-scan PCL GICP run on the same scans in the same
// process over the first --peer-frames frames (default 100; 0: none): its
// ATE and RPE over those frames stand beside waymark's over the same frames.
// --time-limit-s stops the run after that much wall time and scores the
// frames done so far ("stopped_early": true).
#include <pcl/filters/voxel_grid.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/registration/gicp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "bench_support.hpp"
#include "eval/metrics.hpp"
#include "odometry/odometry.hpp"
#include "odometry_settings.hpp"
#include "sim/simulator.hpp"

namespace {

using waymark::bench::percentile;
using waymark::bench::thread_cpu_ms;

using Json = nlohmann::ordered_json;
using waymark::PointCloud;
using waymark::odometry::FrameResult;
using waymark::odometry::Odometry;
using waymark::odometry::OdometryConfig;
using waymark::odometry::Pose;
using Clock = std::chrono::steady_clock;

double wall_ms_since(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

struct Options {
  waymark::sim::SimConfig sim;
  std::string profile;  // empty: by the sensor
  std::vector<double> segments;
  long peer_frames = 100;
  long first_frame = 0;  // start the run at this frame of the simulation
  double time_limit_s = 0.0;
  std::vector<std::string> sets;  // --set KEY=VALUE, bench/odometry_settings.hpp
  bool verbose = false;
  bool trace = false;  // one line per frame on stderr
  // Diagnostic: every scan gets its true pose as the caller's prior, so ICP
  // starts at the truth and the errors left are where the data's own
  // minimum sits (with --set degeneracy_threshold=0 no direction keeps it).
  bool prior_from_truth = false;
};

std::vector<double> parse_list(const std::string& text) {
  std::vector<double> values;
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, ',')) values.push_back(std::stod(item));
  return values;
}

Options parse(int argc, char** argv) {
  Options o;
  o.sim.threads = 2;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    const auto value = [&]() -> std::string {
      if (i + 1 >= argc) throw std::runtime_error(arg + " needs a value");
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
    else if (arg == "--seed")
      o.sim.seed = std::stoull(value());
    else if (arg == "--frames")
      o.sim.max_frames = std::stol(value());
    else if (arg == "--sim-threads")
      o.sim.threads = std::stoi(value());
    else if (arg == "--profile")
      o.profile = value();
    else if (arg == "--segments")
      o.segments = parse_list(value());
    else if (arg == "--first-frame")
      o.first_frame = std::stol(value());
    else if (arg == "--peer-frames")
      o.peer_frames = std::stol(value());
    else if (arg == "--time-limit-s")
      o.time_limit_s = std::stod(value());
    else if (arg == "--verbose")
      o.verbose = true;
    else if (arg == "--trace")
      o.trace = true;
    else if (arg == "--prior-from-truth")
      o.prior_from_truth = true;
    else if (arg == "--set") {
      o.sets.push_back(value());
    } else {
      throw std::runtime_error("unknown argument " + arg);
    }
  }
  return o;
}

// The odometry configuration a user of this sensor would pass: the profile
// by sensor kind, the range image sized to the sensor's beams and firings.
OdometryConfig config_for(const Options& o, const waymark::sim::SensorModel& sensor) {
  const bool solid = sensor.kind == waymark::sim::SensorKind::kSolidState;
  const std::string profile = o.profile.empty() ? (solid ? "solid-state" : "spinning") : o.profile;
  const auto config = waymark::odometry::config_for_profile(profile);
  if (!config) throw std::runtime_error("unknown profile " + profile);
  OdometryConfig c = *config;
  if (!solid) {
    c.range_image.rows = sensor.rings();
    c.range_image.cols = sensor.columns;
  }
  for (const std::string& assignment : o.sets)
    waymark::bench::apply_odometry_setting(c, assignment);
  return c;
}

Json distribution(const std::vector<double>& values) {
  double sum = 0.0;
  for (const double v : values) sum += v;
  return Json{{"median", percentile(values, 0.5)},
              {"p99", percentile(values, 0.99)},
              {"max", percentile(values, 1.0)},
              {"mean", values.empty() ? 0.0 : sum / static_cast<double>(values.size())}};
}

double path_length(const std::vector<Pose>& poses) {
  double length = 0.0;
  for (std::size_t i = 1; i < poses.size(); ++i) {
    length += (poses[i].translation() - poses[i - 1].translation()).norm();
  }
  return length;
}

Json accuracy(const std::vector<Pose>& gt, const std::vector<Pose>& est,
              const std::vector<double>& segments) {
  Json j;
  const auto kitti = segments.empty() ? waymark::eval::kitti_relative_error(gt, est)
                                      : waymark::eval::kitti_relative_error(gt, est, segments);
  j["t_rel_pct"] = kitti.t_rel_pct ? Json(*kitti.t_rel_pct) : Json(nullptr);
  j["r_rel_deg_per_100m"] =
      kitti.r_rel_deg_per_100m ? Json(*kitti.r_rel_deg_per_100m) : Json(nullptr);
  j["segments"] = kitti.segments;
  j["segment_lengths_m"] = kitti.lengths_m;
  const auto ate = waymark::eval::absolute_trajectory_error(gt, est);
  j["ate_rmse_m"] = ate.rmse_m;
  j["ate_max_m"] = ate.max_m;
  const auto rpe = waymark::eval::relative_pose_error(gt, est, 1);
  j["rpe_trans_rmse_m"] = rpe.trans_rmse_m;
  j["rpe_rot_rmse_deg"] = rpe.rot_rmse_deg;
  const Pose end_error =
      (gt.front().inverse() * gt.back()).inverse() * (est.front().inverse() * est.back());
  j["end_drift_m"] = end_error.translation().norm();
  return j;
}

// Scan-to-scan PCL GICP: the classical peer (no map, no deskew).
class GicpPeer {
 public:
  explicit GicpPeer(double voxel, double max_distance) : voxel_(voxel) {
    gicp_.setMaxCorrespondenceDistance(max_distance);
    gicp_.setMaximumIterations(50);
    gicp_.setTransformationEpsilon(1e-6);
  }

  // Returns the pose of this scan (first scan: identity) and the time taken.
  Pose add(const PointCloud& scan, double* wall_ms, double* cpu_ms) {
    const auto start = Clock::now();
    const double cpu_start = thread_cpu_ms();
    auto cloud = downsample(scan);
    if (previous_) {
      gicp_.setInputSource(cloud);
      gicp_.setInputTarget(previous_);
      pcl::PointCloud<pcl::PointXYZ> aligned;
      gicp_.align(aligned, motion_.matrix().cast<float>());
      Pose step = Pose::Identity();
      step.matrix() = gicp_.getFinalTransformation().cast<double>();
      motion_ = step;
      pose_ = pose_ * step;
    }
    previous_ = cloud;
    *wall_ms = wall_ms_since(start);
    *cpu_ms = thread_cpu_ms() - cpu_start;
    return pose_;
  }

 private:
  pcl::PointCloud<pcl::PointXYZ>::Ptr downsample(const PointCloud& scan) const {
    pcl::PointCloud<pcl::PointXYZ>::Ptr raw(new pcl::PointCloud<pcl::PointXYZ>);
    raw->reserve(scan.size());
    for (const Eigen::Vector3f& p : scan.xyz) {
      if (p.allFinite()) raw->emplace_back(p.x(), p.y(), p.z());
    }
    pcl::PointCloud<pcl::PointXYZ>::Ptr out(new pcl::PointCloud<pcl::PointXYZ>);
    pcl::VoxelGrid<pcl::PointXYZ> grid;
    grid.setLeafSize(static_cast<float>(voxel_), static_cast<float>(voxel_),
                     static_cast<float>(voxel_));
    grid.setInputCloud(raw);
    grid.filter(*out);
    return out;
  }

  double voxel_;
  pcl::GeneralizedIterativeClosestPoint<pcl::PointXYZ, pcl::PointXYZ> gicp_;
  pcl::PointCloud<pcl::PointXYZ>::Ptr previous_;
  Pose motion_ = Pose::Identity();
  Pose pose_ = Pose::Identity();
};

Json run(const Options& o) {
  const auto run_start = Clock::now();
  waymark::sim::SimConfig sim_config = o.sim;
  sim_config.out.clear();  // in memory
  if (sim_config.max_frames >= 0) sim_config.max_frames += std::max(0L, o.first_frame);
  waymark::sim::Simulation sim(sim_config);
  const std::size_t first = static_cast<std::size_t>(std::max(0L, o.first_frame));
  const std::size_t frames = sim.frame_count() > first ? sim.frame_count() - first : 0;
  const OdometryConfig config = config_for(o, sim.sensor());
  Odometry odometry(config);
  const bool solid = config.profile == waymark::odometry::Profile::kSolidState;
  GicpPeer peer(solid ? 0.03 : 0.5 * config.voxel_size_m, solid ? 0.1 : 2.0);

  std::vector<Pose> gt, est, peer_est;
  std::vector<double> wall, cpu, sim_ms, points, peer_wall, peer_cpu, recovery_cpu;
  std::map<std::string, std::size_t> flag_counts;
  std::size_t failed = 0, flagged = 0;
  Json failures = Json::array();
  bool stopped_early = false;
  Pose frame0_inverse = Pose::Identity();

  for (std::size_t i = 0; i < frames; ++i) {
    if (o.time_limit_s > 0.0 && wall_ms_since(run_start) > 1e3 * o.time_limit_s) {
      stopped_early = true;
      break;
    }
    const auto sim_start = Clock::now();
    waymark::sim::Scan scan = sim.frame(first + i);
    sim_ms.push_back(wall_ms_since(sim_start));
    if (i == 0) frame0_inverse = scan.pose.inverse();
    scan.cloud.timestamp = scan.time;
    gt.push_back(frame0_inverse * scan.pose);

    const FrameResult r = o.prior_from_truth ? odometry.register_scan(scan.cloud, gt.back())
                                             : odometry.register_scan(scan.cloud);
    est.push_back(r.pose);
    points.push_back(static_cast<double>(r.input_points));
    if (i > 0) {
      wall.push_back(r.ms.total_ms);
      cpu.push_back(r.ms.cpu_ms);
      if (r.recovery_starts > 0) recovery_cpu.push_back(r.ms.cpu_ms);
    }
    const std::uint32_t noteworthy =
        r.flags & ~(waymark::odometry::kFirstFrame | waymark::odometry::kDeskewed);
    if (noteworthy) ++flagged;
    for (const std::string& name : waymark::odometry::flag_names(r.flags)) ++flag_counts[name];
    if (r.failed()) {
      ++failed;
      if (failures.size() < 20) failures.push_back({{"frame", i}, {"error", r.error}});
    }
    if (static_cast<long>(i) < o.peer_frames) {
      double pw = 0.0, pc = 0.0;
      peer_est.push_back(peer.add(scan.cloud, &pw, &pc));
      if (i > 0) {
        peer_wall.push_back(pw);
        peer_cpu.push_back(pc);
      }
    }
    if (o.trace && i > 0) {
      // Error of this frame's step against the true step.
      const Pose gt_step = gt[i - 1].inverse() * gt[i];
      const Pose est_step = est[i - 1].inverse() * est[i];
      const Pose step_error = gt_step.inverse() * est_step;
      const double angle = Eigen::AngleAxisd(step_error.linear()).angle() * 180.0 / 3.14159265;
      // The constant-velocity prediction's step (the previous estimated one)
      // and the true step, in the previous frame: how far off the motion
      // model was against how far off the registration ended.
      const Pose predicted_step = i >= 2 ? Pose(est[i - 2].inverse() * est[i - 1]) : est_step;
      std::cerr << "trace " << i << " step " << gt_step.translation().norm() << " m err "
                << step_error.translation().transpose() << " rot " << angle << " deg valid "
                << r.valid_points << " src " << r.source_points << " inl " << r.inlier_ratio
                << " info " << r.information.transpose() << " fit " << r.fit_share << "/"
                << r.session_fit_share << " sigma " << r.fit_sigma_m << "/" << r.session_fit_sigma_m
                << " starts " << r.recovery_starts << " flags " << r.flags << " true "
                << gt_step.translation().transpose() << " est "
                << est_step.translation().transpose() << " pred "
                << predicted_step.translation().transpose() << "\n";
    }
    if (o.verbose && i % 100 == 0) {
      const Pose e = gt.back().inverse() * est.back();
      std::cerr << "frame " << i << "/" << frames << " err " << e.translation().norm() << " m, "
                << r.ms.cpu_ms << " ms cpu, sim " << sim_ms.back() << " ms, flags " << r.flags
                << "\n";
    }
  }

  Json j;
  j["bench"] = "odometry_sim";
  j["scene"] = o.sim.scene;
  j["sensor"] = o.sim.sensor;
  j["trajectory"] = o.sim.trajectory;
  j["seed"] = o.sim.seed;
  j["overrides"] = o.sets;  // every --set, as given
  j["prior_from_truth"] =
      o.prior_from_truth;  // truth-seeded: every scan gets its true pose as prior
  j["first_frame"] = o.first_frame;
  j["profile"] = solid ? "solid-state" : "spinning";
  j["voxel_m"] = config.voxel_size_m;
  j["frames"] = est.size();
  j["frames_planned"] = frames;
  j["stopped_early"] = stopped_early;
  j["travelled_m"] = path_length(gt);
  j["duration_s"] = est.size() * sim.sensor().period_s();
  j["points_per_frame"] = distribution(points)["mean"];
  if (est.size() >= 2) j["waymark"] = accuracy(gt, est, o.segments);
  j["waymark"]["ms_per_frame_wall"] = distribution(wall);
  j["waymark"]["ms_per_frame_cpu"] = distribution(cpu);
  j["waymark"]["failed_frames"] = failed;
  j["waymark"]["flagged_frames"] = flagged;
  j["waymark"]["flags"] = flag_counts;
  j["waymark"]["failures"] = failures;
  // Self-assessment and recovery: the share of frames a recovery ran on and
  // their whole-frame CPU.
  j["waymark"]["recovery_share"] =
      cpu.empty() ? 0.0
                  : static_cast<double>(recovery_cpu.size()) / static_cast<double>(cpu.size());
  j["waymark"]["recovery_frames_cpu_ms"] = distribution(recovery_cpu);
  if (peer_est.size() >= 2) {
    const std::vector<Pose> gt_head(gt.begin(), gt.begin() + peer_est.size());
    const std::vector<Pose> est_head(est.begin(), est.begin() + peer_est.size());
    Json p = accuracy(gt_head, peer_est, {});
    p["frames"] = peer_est.size();
    p["ms_per_frame_wall"] = distribution(peer_wall);
    p["ms_per_frame_cpu"] = distribution(peer_cpu);
    j["peer_pcl_gicp_scan_to_scan"] = p;
    Json same = accuracy(gt_head, est_head, {});
    same["frames"] = peer_est.size();
    j["waymark_on_peer_frames"] = same;
  }
  j["sim_ms_per_frame_wall"] = distribution(sim_ms);
  j["seconds_total"] = wall_ms_since(run_start) / 1e3;
  return j;
}

}  // namespace

constexpr const char* kUsage =
    "usage: bench_odometry_sim --scene urban|campus|indoor|river --sensor "
    "hdl64|hdl32|vlp16|os0|l515\n"
    "         --trajectory loop|random|kitti:POSES --length-m M [--seed N] [--frames N]\n"
    "         [--first-frame N] [--profile spinning|solid-state] [--segments 100,200,...]\n"
    "         [--peer-frames N] [--time-limit-s S] [--sim-threads N] [--set KEY=VALUE]...\n"
    "         [--verbose] [--trace] [--prior-from-truth]\n"
    "Runs waymark odometry on an in-memory simulation and prints one JSON object\n"
    "(KITTI t_rel/r_rel, ATE, RPE, CPU per frame; a PCL GICP peer on the first frames).\n";

int main(int argc, char** argv) {
  for (int i = 1; i < argc; ++i) {
    if (std::string(argv[i]) == "--help" || std::string(argv[i]) == "-h") {
      std::cout << kUsage;
      return 0;
    }
  }
  try {
    const Options options = parse(argc, argv);
    std::cout << run(options).dump(2) << "\n";
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "bench_odometry_sim: " << e.what() << "\n" << kUsage;
    return 1;
  }
}
