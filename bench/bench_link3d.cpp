// bench_link3d: LinK3D keypoints and global registration on real scans,
// beside PCL FPFH + RANSAC on the same trials. Prints one JSON object.
//
//   bench_link3d [--trials N] [--fpfh-trials N] [--prerejective-trials N]
//                [--moved-trials N] [--quick] [--only kitti,kitti16,moved,hdl32,sim]
//                [--sim-pairs N] [--sim-fpfh-pairs N] [--sim-sensors hdl64,vlp16]
//                [--sim-methods auto,link3d,bev,pcl_fpfh_ransac] [--details]
//
// Data (../shared/data): kitti00 frames 95 -> 94 with the official GT, the
// hdl32-pair with its reference transform. Sections:
//   kitti_pair       extraction / matching time, keypoints, matches, inlier
//                    ratio vs GT, pose error before and after refinement
//   kitti_heading    the source rotated about its sensor origin (yaw anywhere,
//                    roll/pitch <= 5 deg), registered with no initial guess
//   kitti16_*        the same with KITTI thinned to 16 rings (every 4th)
//   hdl32_*          the HDL-32E pair
//   kitti_moved      the source moved off its sensor origin (auto must notice)
//   sim_<sensor>     simulated urban scans (hdl64, vlp16) on the `loop` drive:
//                    pairs 5-20 m apart, same and opposite driving directions,
//                    registered with no initial guess (scans generated before
//                    the timing starts)
// Everything runs on one thread; `load` records the machine load around it.
#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iomanip>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <ctime>

#include <sys/resource.h>

#include "bench_record.hpp"
#include "bench_support.hpp"
#include "cloud/io.hpp"
#include "features/link3d.hpp"
#include "registration/pcl_methods.hpp"
#include "registration/register.hpp"
#include "sim/simulator.hpp"

namespace {

using waymark::bench::median;
using waymark::bench::shared_data;
using waymark::bench::thread_cpu_ms;

using Json = nlohmann::ordered_json;
using waymark::PointCloud;
using Clock = std::chrono::steady_clock;
namespace reg = waymark::registration;
namespace feat = waymark::features;

double round_to(double v, double step) {
  return std::round(v / step) * step;
}

// Minor page faults of this thread so far: fresh pages cost kernel time that
// the thread CPU clock counts.
long thread_page_faults() {
  rusage usage{};
  getrusage(RUSAGE_THREAD, &usage);
  return usage.ru_minflt;
}

double wall_ms_since(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

std::string load_average() {
  std::ifstream in("/proc/loadavg");
  std::string a, b, c;
  in >> a >> b >> c;
  return a + " " + b + " " + c;
}

// --- ground truth ---------------------------------------------------------

Eigen::Matrix4d read_row_major_3x4(std::istream& in) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 4; ++c) in >> m(r, c);
  }
  return m;
}

Eigen::Matrix4d kitti_pose(const std::filesystem::path& poses, int frame) {
  std::ifstream in(poses);
  std::string line;
  for (int i = 0; i <= frame && std::getline(in, line); ++i) {
  }
  std::istringstream row(line);
  return read_row_major_3x4(row);
}

Eigen::Matrix4d kitti_velo_to_cam(const std::filesystem::path& calib) {
  std::ifstream in(calib);
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("Tr:", 0) != 0) continue;
    std::istringstream row(line.substr(3));
    return read_row_major_3x4(row);
  }
  return Eigen::Matrix4d::Identity();
}

Eigen::Matrix4d read_4x4(const std::filesystem::path& file) {
  std::ifstream in(file);
  Eigen::Matrix4d m;
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) in >> m(r, c);
  }
  return m;
}

struct PoseError {
  double translation_m = 0.0;
  double rotation_deg = 0.0;
};

PoseError pose_error(const Eigen::Matrix4d& estimate, const Eigen::Matrix4d& truth) {
  const Eigen::Matrix4d delta = truth.inverse() * estimate;
  const double c = std::clamp((delta.topLeftCorner<3, 3>().trace() - 1.0) / 2.0, -1.0, 1.0);
  return {delta.topRightCorner<3, 1>().norm(), std::acos(c) * 180.0 / M_PI};
}

bool success(const PoseError& e) {
  return e.translation_m < 0.2 && e.rotation_deg < 1.0;
}

Json error_json(const PoseError& e) {
  return {{"translation_m", round_to(e.translation_m, 1e-4)},
          {"rotation_deg", round_to(e.rotation_deg, 1e-4)}};
}

// --- cloud helpers ----------------------------------------------------------

// Gives a cloud without ring ids the rings LinK3D recovers, so copies that
// move its points (rotations) keep them, as a real sensor's driver would.
PointCloud with_rings(PointCloud cloud) {
  const feat::ScanLines lines = feat::derive_scan_lines(cloud.xyz, nullptr);
  cloud.enable(waymark::kRing);
  std::fill(cloud.ring.begin(), cloud.ring.end(), 0);
  std::vector<bool> keep(cloud.size(), false);
  for (int r = 0; r < lines.rings; ++r) {
    for (std::uint32_t k = lines.ring_begin[r]; k < lines.ring_begin[r + 1]; ++k) {
      cloud.ring[lines.order[k]] = static_cast<std::uint16_t>(r);
      keep[lines.order[k]] = true;
    }
  }
  cloud.keep_if(keep);
  return cloud;
}

PointCloud keep_every_fourth_ring(const PointCloud& cloud) {
  PointCloud out = cloud;
  std::vector<bool> keep(cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) keep[i] = cloud.ring[i] % 4 == 0;
  out.keep_if(keep);
  for (auto& r : out.ring) r = static_cast<std::uint16_t>(r / 4);
  return out;
}

PointCloud transformed(const PointCloud& cloud, const Eigen::Matrix4d& t) {
  PointCloud out = cloud;
  const Eigen::Matrix3f r = t.topLeftCorner<3, 3>().cast<float>();
  const Eigen::Vector3f p = t.topRightCorner<3, 1>().cast<float>();
  for (auto& x : out.xyz) x = r * x + p;
  return out;
}

Eigen::Matrix4d random_heading(std::mt19937& rng) {
  std::uniform_real_distribution<double> yaw(-M_PI, M_PI);
  std::uniform_real_distribution<double> tilt(-5.0 * M_PI / 180.0, 5.0 * M_PI / 180.0);
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = (Eigen::AngleAxisd(yaw(rng), Eigen::Vector3d::UnitZ()) *
                             Eigen::AngleAxisd(tilt(rng), Eigen::Vector3d::UnitY()) *
                             Eigen::AngleAxisd(tilt(rng), Eigen::Vector3d::UnitX()))
                                .toRotationMatrix();
  return m;
}

// --- sections -----------------------------------------------------------------

Json pair_section(const PointCloud& source, const PointCloud& target, const Eigen::Matrix4d& truth,
                  int repeats) {
  std::vector<double> extract_ms, extract_cpu, match_ms, match_cpu;
  feat::Link3dFeatures fs, ft;
  for (int i = 0; i < repeats; ++i) {
    for (const PointCloud* cloud : {&source, &target}) {
      const double c0 = thread_cpu_ms();
      feat::Link3dFeatures f = feat::extract_link3d(*cloud);
      extract_cpu.push_back(thread_cpu_ms() - c0);
      extract_ms.push_back(f.ms);
      (cloud == &source ? fs : ft) = std::move(f);
    }
  }
  std::vector<feat::KeypointMatch> matches;
  for (int i = 0; i < repeats; ++i) {
    const auto t0 = Clock::now();
    const double c0 = thread_cpu_ms();
    matches = feat::match_link3d(fs, ft);
    match_cpu.push_back(thread_cpu_ms() - c0);
    match_ms.push_back(wall_ms_since(t0));
  }
  const Eigen::Matrix3f r = truth.topLeftCorner<3, 3>().cast<float>();
  const Eigen::Vector3f p = truth.topRightCorner<3, 1>().cast<float>();
  std::size_t good = 0;
  for (const auto& m : matches)
    good += (r * fs.keypoints[m.source] + p - ft.keypoints[m.target]).norm() < 0.5f;
  const auto edges = feat::match_ring_edges(fs, ft, matches);
  std::size_t good_edges = 0;
  for (const auto& e : edges) good_edges += (r * e.source + p - e.target).norm() < 0.5f;

  reg::RegisterOptions options;
  options.method = reg::Method::kLink3d;
  std::vector<double> total_ms, total_cpu;
  reg::RegisterResult result;
  for (int i = 0; i < repeats; ++i) {
    const double c0 = thread_cpu_ms();
    result = reg::register_clouds(source, target, options);
    total_cpu.push_back(thread_cpu_ms() - c0);
    total_ms.push_back(result.ms);
  }
  Json j;
  j["source_points"] = source.size();
  j["target_points"] = target.size();
  j["scan_lines"] = feat::scan_line_source_name(fs.scan_line_source);
  j["rings"] = {fs.rings, ft.rings};
  j["tilt_deg"] = {round_to(fs.tilt_deg, 0.01), round_to(ft.tilt_deg, 0.01)};
  j["extraction_ms_median"] = round_to(median(extract_ms), 0.01);
  j["extraction_cpu_ms_median"] = round_to(median(extract_cpu), 0.01);
  j["matching_ms_median"] = round_to(median(match_ms), 0.001);
  j["matching_cpu_ms_median"] = round_to(median(match_cpu), 0.001);
  j["keypoints"] = {fs.keypoints.size(), ft.keypoints.size()};
  j["edge_points"] = {fs.edge_points, ft.edge_points};
  j["min_cluster_rings"] = fs.min_cluster_rings;
  j["matches"] = matches.size();
  j["matches_within_0_5m"] = good;
  j["inlier_ratio"] = matches.empty() ? 0.0 : round_to(double(good) / matches.size(), 0.001);
  j["edge_pairs"] = edges.size();
  j["edge_inlier_ratio"] = edges.empty() ? 0.0 : round_to(double(good_edges) / edges.size(), 0.001);
  j["register_ms_median"] = round_to(median(total_ms), 0.01);
  j["register_cpu_ms_median"] = round_to(median(total_cpu), 0.01);
  j["converged"] = result.converged;
  j["reason"] = result.reason;
  j["fitness"] = round_to(result.fitness, 1e-3);
  j["axis_fitness"] = {round_to(result.axis_fitness[0], 1e-3),
                       round_to(result.axis_fitness[1], 1e-3)};
  j["overlap"] = round_to(result.overlap, 1e-3);
  j["constraint"] = result.constraint;
  j["rmse_m"] = round_to(result.rmse_m, 1e-4);
  j["ransac_inliers"] = result.ransac_inliers;
  j["ransac_edge_pairs"] = result.edge_pairs;
  j["error_before_refinement"] = error_json(pose_error(result.coarse_transform, truth));
  j["error_after_refinement"] = error_json(pose_error(result.transform, truth));
  j["stage_ms"] = {{"features", round_to(result.features_ms, 0.01)},
                   {"matching", round_to(result.matching_ms, 0.01)},
                   {"ransac", round_to(result.ransac_ms, 0.01)},
                   {"refine", round_to(result.refine_ms, 0.01)}};
  return j;
}

// --details: every attempt's outcome and notes (what auto tried), for
// calibrating the acceptance on right and wrong candidates.
bool g_details = false;
// --sim-methods: the sim contenders to run (comma list of auto, link3d, bev,
// pcl_fpfh_ransac); all when empty.
std::string g_sim_methods;

struct TrialStats {
  std::vector<std::string> details;
  int trials = 0;
  int successes = 0;
  int converged = 0;
  int confident_wrong = 0;  // converged but outside the success bar
  int converged_right = 0;  // converged and within the bar: the figure that counts
  std::vector<double> ms;
  std::vector<double> cpu_ms;
  std::vector<double> page_faults;
  std::vector<double> translation_m;
  std::vector<double> rotation_deg;
  std::vector<std::string> methods;
  std::vector<std::string> failures;
  // Final fitness of each attempt, split by whether the pose is right: the
  // data the fitness threshold is calibrated on.
  std::vector<double> fitness_right;
  std::vector<double> fitness_wrong;
};

std::vector<double> sorted_rounded(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  for (double& x : v) x = std::round(x * 1e3) / 1e3;
  return v;
}

Json stats_json(const TrialStats& s) {
  Json j;
  j["trials"] = s.trials;
  j["success_rate"] = s.trials ? round_to(double(s.successes) / s.trials, 1e-3) : 0.0;
  j["successes"] = s.successes;
  j["converged"] = s.converged;
  j["converged_and_right"] = s.converged_right;
  j["converged_but_wrong"] = s.confident_wrong;
  j["refused"] = s.trials - s.converged;
  j["ms_median"] = round_to(median(s.ms), 0.01);
  j["cpu_ms_median"] = round_to(median(s.cpu_ms), 0.01);
  j["page_faults_median"] = median(s.page_faults);
  j["ms_max"] = s.ms.empty() ? 0.0 : round_to(*std::max_element(s.ms.begin(), s.ms.end()), 0.01);
  j["translation_error_m_median"] = round_to(median(s.translation_m), 1e-4);
  j["rotation_error_deg_median"] = round_to(median(s.rotation_deg), 1e-4);
  if (!s.failures.empty()) j["failures"] = s.failures;
  if (!s.details.empty()) j["details"] = s.details;
  j["fitness_right_sorted"] = sorted_rounded(s.fitness_right);
  j["fitness_wrong_sorted"] = sorted_rounded(s.fitness_wrong);
  std::vector<std::string> methods = s.methods;
  std::sort(methods.begin(), methods.end());
  methods.erase(std::unique(methods.begin(), methods.end()), methods.end());
  j["methods_used"] = methods;
  return j;
}

// A registration of a moved source onto the target: returns the transform,
// whether it claims convergence, its method and reason.
struct Attempt {
  Eigen::Matrix4d transform;
  bool converged;
  std::string method;
  std::string reason;
  double fitness = 0.0;
  std::string notes;
};
using Registrar = std::function<Attempt(const PointCloud& moved, const PointCloud& target)>;

Registrar with_method(reg::Method method) {
  return [method](const PointCloud& moved, const PointCloud& target) {
    reg::RegisterOptions options;
    options.method = method;
    const reg::RegisterResult r = reg::register_clouds(moved, target, options);
    return Attempt{r.transform, r.converged, r.method, r.reason, r.fitness, r.notes};
  };
}

// PCL's own FPFH + RANSAC (SampleConsensusPrerejective, 5000 iterations) on
// the fpfh method's downsampling (5 working voxels), then the same
// point-to-plane refinement and check as every method.
Registrar pcl_prerejective(double working_voxel) {
  return [working_voxel](const PointCloud& moved, const PointCloud& target) {
    reg::FpfhOptions fpfh;
    fpfh.voxel_m = 5.0 * working_voxel;
    fpfh.iterations = 5000;
    const reg::PclOutcome coarse = reg::pcl_fpfh_prerejective(moved.xyz, target.xyz, fpfh);
    reg::RegisterOptions options;
    options.initial = coarse.transform;
    options.allow_global_fallback = false;
    const reg::RegisterResult r = reg::register_clouds(moved, target, options);
    return Attempt{r.transform,        coarse.ok && r.converged,
                   "pcl-prerejective", coarse.problem + r.reason,
                   r.fitness,          {}};
  };
}

// Registers `trials` perturbed copies of the source; `perturb` returns the
// motion applied to the source (so the truth becomes truth * motion^-1).
TrialStats run_trials(const PointCloud& source, const PointCloud& target,
                      const Eigen::Matrix4d& truth, int trials, const Registrar& registrar,
                      const std::function<Eigen::Matrix4d(std::mt19937&)>& perturb) {
  TrialStats stats;
  std::mt19937 rng(2024);
  for (int t = 0; t < trials; ++t) {
    const Eigen::Matrix4d motion = perturb(rng);
    const PointCloud moved = transformed(source, motion);
    const Eigen::Matrix4d expected = truth * motion.inverse();
    const auto t0 = Clock::now();
    const long f0 = thread_page_faults();
    const double c0 = thread_cpu_ms();
    const Attempt r = registrar(moved, target);
    stats.cpu_ms.push_back(thread_cpu_ms() - c0);
    stats.page_faults.push_back(static_cast<double>(thread_page_faults() - f0));
    stats.ms.push_back(wall_ms_since(t0));
    const PoseError e = pose_error(r.transform, expected);
    ++stats.trials;
    stats.successes += success(e);
    stats.converged += r.converged;
    stats.confident_wrong += r.converged && !success(e);
    stats.converged_right += r.converged && success(e);
    (success(e) ? stats.fitness_right : stats.fitness_wrong).push_back(r.fitness);
    stats.translation_m.push_back(e.translation_m);
    stats.rotation_deg.push_back(e.rotation_deg);
    stats.methods.push_back(r.method);
    if (!success(e)) {
      std::ostringstream why;
      why << "trial " << t << ": " << r.method << " err " << e.translation_m << " m "
          << e.rotation_deg << " deg, converged " << r.converged << " " << r.reason;
      stats.failures.push_back(why.str());
    }
  }
  return stats;
}

Json heading_section(const PointCloud& source, const PointCloud& target,
                     const Eigen::Matrix4d& truth, int trials, int fpfh_trials,
                     int prerejective_trials) {
  Json j;
  j["link3d"] = stats_json(
      run_trials(source, target, truth, trials, with_method(reg::Method::kLink3d), random_heading));
  j["auto"] = stats_json(
      run_trials(source, target, truth, trials, with_method(reg::Method::kAuto), random_heading));
  if (fpfh_trials > 0) {
    j["pcl_fpfh_ransac"] = stats_json(run_trials(source, target, truth, fpfh_trials,
                                                 with_method(reg::Method::kFpfh), random_heading));
  }
  if (prerejective_trials > 0) {
    const double voxel = reg::evaluate_registration(source, target, truth).voxel_m;
    j["pcl_fpfh_prerejective"] = stats_json(run_trials(source, target, truth, prerejective_trials,
                                                       pcl_prerejective(voxel), random_heading));
  }
  return j;
}

Eigen::Matrix4d random_offset(std::mt19937& rng) {
  std::uniform_real_distribution<double> axis(-1.0, 1.0);
  std::uniform_real_distribution<double> length(2.0, 10.0);
  Eigen::Vector3d d(axis(rng), axis(rng), 0.2 * axis(rng));
  Eigen::Matrix4d m = random_heading(rng);
  m.topRightCorner<3, 1>() = d.normalized() * length(rng);
  return m;
}

// --- simulated pairs ------------------------------------------------------------

struct SimPair {
  std::size_t source = 0;
  std::size_t target = 0;
  bool opposite = false;  // driving the other way round the block
  double distance_m = 0.0;
  double heading_change_deg = 0.0;
};

double heading_of(const waymark::sim::Pose& pose) {
  const Eigen::Vector3d forward = pose.linear().col(0);
  return std::atan2(forward.y(), forward.x());
}

double heading_difference_deg(const waymark::sim::Pose& a, const waymark::sim::Pose& b) {
  const double d = std::remainder(heading_of(a) - heading_of(b), 2.0 * M_PI);
  return std::fabs(d) * 180.0 / M_PI;
}

// Pairs 5-20 m apart on the `loop` drive: half along the same lap (the target
// a little further on), half against it (the target on the lap driven the
// other way round, within 5-20 m). Distances spread over the range by a fixed
// sequence, so the same build picks the same pairs.
std::vector<SimPair> pick_sim_pairs(const std::vector<waymark::sim::Pose>& poses, int count) {
  std::vector<SimPair> pairs;
  const std::size_t n = poses.size();
  if (n < 100 || count <= 0) return pairs;
  std::mt19937 rng(77);
  std::uniform_real_distribution<double> want(5.0, 20.0);
  const int same = (count + 1) / 2;
  const int opposite = count - same;
  const auto distance = [&](std::size_t a, std::size_t b) {
    return (poses[a].translation() - poses[b].translation()).norm();
  };
  // Same direction: sources spread over the first lap.
  for (int k = 0; k < same; ++k) {
    const std::size_t s = (n / 2 - 30) * static_cast<std::size_t>(k) / same;
    const double d = want(rng);
    std::size_t best = s;
    for (std::size_t t = s + 1; t < n && distance(s, t) < 25.0; ++t) {
      if (std::fabs(distance(s, t) - d) < std::fabs(distance(s, best) - d)) best = t;
    }
    const double got = distance(s, best);
    if (got < 5.0 || got > 20.0) continue;
    pairs.push_back({s, best, false, got, heading_difference_deg(poses[s], poses[best])});
  }
  // Opposite direction: a source on the first half, the target among the
  // frames heading the other way (> 120 degrees apart) nearest the wanted distance.
  for (int k = 0; k < opposite; ++k) {
    const std::size_t s = 5 + (n / 2 - 30) * static_cast<std::size_t>(k) / opposite;
    const double d = want(rng);
    std::size_t best = n;
    double best_gap = 1e9;
    for (std::size_t t = n / 2; t < n; ++t) {
      if (heading_difference_deg(poses[s], poses[t]) < 120.0) continue;
      const double dist = distance(s, t);
      if (dist < 5.0 || dist > 20.0) continue;
      if (std::fabs(dist - d) < best_gap) {
        best_gap = std::fabs(dist - d);
        best = t;
      }
    }
    if (best == n) continue;
    pairs.push_back(
        {s, best, true, distance(s, best), heading_difference_deg(poses[s], poses[best])});
  }
  return pairs;
}

struct SimTrials {
  TrialStats all, same, opposite;
};

void record(TrialStats& stats, const Attempt& r, const PoseError& e, double wall_ms, double cpu_ms,
            const std::string& label) {
  ++stats.trials;
  stats.successes += success(e);
  stats.converged += r.converged;
  stats.confident_wrong += r.converged && !success(e);
  stats.converged_right += r.converged && success(e);
  (success(e) ? stats.fitness_right : stats.fitness_wrong).push_back(r.fitness);
  stats.ms.push_back(wall_ms);
  stats.cpu_ms.push_back(cpu_ms);
  stats.translation_m.push_back(e.translation_m);
  stats.rotation_deg.push_back(e.rotation_deg);
  stats.methods.push_back(r.method);
  if (g_details) {
    std::ostringstream line;
    line << label << ": " << r.method
         << (r.converged ? (success(e) ? " RIGHT" : " WRONG") : " refused") << " err "
         << e.translation_m << " m " << e.rotation_deg << " deg fitness " << r.fitness << " cpu "
         << cpu_ms << " [" << r.notes << "]";
    stats.details.push_back(line.str());
  }
  if (!success(e)) {
    std::ostringstream why;
    why << label << ": " << r.method << " err " << e.translation_m << " m " << e.rotation_deg
        << " deg, converged " << r.converged << " " << r.reason << " [" << r.notes << "]";
    stats.failures.push_back(why.str());
  }
}

Json sim_section(const std::string& sensor, int pair_count, int fpfh_pairs) {
  waymark::sim::SimConfig config;
  config.scene = "urban";
  config.sensor = sensor;
  config.trajectory = "loop";
  config.length_m = 700.0;  // two laps: one counter-clockwise, then one clockwise
  config.seed = 1;
  config.deskew = true;  // the sweep-start frame, as odometry hands scans to loop closure
  config.threads = 1;
  waymark::sim::Simulation sim(config);
  const std::size_t frames = sim.frame_count();
  std::vector<waymark::sim::Pose> poses(frames);
  for (std::size_t i = 0; i < frames; ++i) poses[i] = sim.trajectory().at(sim.frame_time(i));
  const std::vector<SimPair> pairs = pick_sim_pairs(poses, pair_count);

  // Generation first, outside every timing.
  const auto g0 = Clock::now();
  std::map<std::size_t, PointCloud> scans;
  for (const SimPair& p : pairs) {
    for (std::size_t f : {p.source, p.target}) {
      if (!scans.count(f)) scans.emplace(f, sim.frame(f).cloud);
    }
  }
  const double generation_s = wall_ms_since(g0) / 1e3;

  struct Contender {
    std::string name;
    Registrar registrar;
    int limit;
    SimTrials trials;
  };
  std::vector<Contender> contenders;
  contenders.push_back({"auto", with_method(reg::Method::kAuto), pair_count, {}});
  contenders.push_back({"link3d", with_method(reg::Method::kLink3d), pair_count, {}});
  contenders.push_back({"bev", with_method(reg::Method::kBev), pair_count, {}});
  if (fpfh_pairs > 0) {
    contenders.push_back({"pcl_fpfh_ransac", with_method(reg::Method::kFpfh), fpfh_pairs, {}});
  }
  std::vector<double> distances, heading_changes;
  for (std::size_t k = 0; k < pairs.size(); ++k) {
    const SimPair& p = pairs[k];
    distances.push_back(p.distance_m);
    heading_changes.push_back(p.heading_change_deg);
    const Eigen::Matrix4d truth = (poses[p.target].inverse() * poses[p.source]).matrix();
    const PointCloud& source = scans.at(p.source);
    const PointCloud& target = scans.at(p.target);
    std::ostringstream label;
    label << "frames " << p.source << " -> " << p.target << " (" << std::fixed
          << std::setprecision(1) << p.distance_m << " m, " << p.heading_change_deg << " deg"
          << (p.opposite ? ", opposite" : "") << ")";
    for (Contender& c : contenders) {
      if (!g_sim_methods.empty() &&
          ("," + g_sim_methods + ",").find("," + c.name + ",") == std::string::npos) {
        continue;
      }
      // The peer runs on an even spread of the pairs (both directions).
      if (c.limit < pair_count && k % std::max<std::size_t>(1, pairs.size() / c.limit) != 0) {
        continue;
      }
      const auto t0 = Clock::now();
      const double c0 = thread_cpu_ms();
      const Attempt r = c.registrar(source, target);
      const double cpu = thread_cpu_ms() - c0;
      const double wall = wall_ms_since(t0);
      const PoseError e = pose_error(r.transform, truth);
      record(c.trials.all, r, e, wall, cpu, label.str());
      record(p.opposite ? c.trials.opposite : c.trials.same, r, e, wall, cpu, label.str());
    }
  }
  Json j;
  j["scene"] = "urban";
  j["sensor"] = sensor;
  j["trajectory"] = "loop 700 m, seed 1, deskewed";
  j["frames"] = frames;
  j["pairs"] = pairs.size();
  j["points_per_scan_median"] = [&] {
    std::vector<double> sizes;
    for (const auto& [f, cloud] : scans) sizes.push_back(static_cast<double>(cloud.size()));
    return median(sizes);
  }();
  j["pair_distance_m"] = {
      {"min", distances.empty()
                  ? 0.0
                  : round_to(*std::min_element(distances.begin(), distances.end()), 0.1)},
      {"median", round_to(median(distances), 0.1)},
      {"max", distances.empty()
                  ? 0.0
                  : round_to(*std::max_element(distances.begin(), distances.end()), 0.1)}};
  j["heading_change_deg_median"] = round_to(median(heading_changes), 0.1);
  j["generation_s"] = round_to(generation_s, 0.1);
  for (const Contender& c : contenders) {
    Json cj = stats_json(c.trials.all);
    cj["same_direction"] = stats_json(c.trials.same);
    cj["opposite_direction"] = stats_json(c.trials.opposite);
    for (const char* bulky : {"failures", "details"}) {
      cj["same_direction"].erase(bulky);
      cj["opposite_direction"].erase(bulky);
    }
    j[c.name] = cj;
  }
  return j;
}

}  // namespace

int main(int argc, char** argv) {
  int trials = 50;
  int fpfh_trials = 10;
  int moved_trials = 5;
  int prerejective_trials = 2;
  int repeats = 20;
  int sim_pairs = 50;
  int sim_fpfh_pairs = 10;
  std::string sim_sensors = "hdl64,vlp16";
  // Sections to run (comma list of kitti, kitti16, moved, hdl32, sim); all by default.
  std::string only;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const auto next = [&]() { return i + 1 < argc ? std::atoi(argv[++i]) : 0; };
    if (a == "--trials") trials = next();
    if (a == "--fpfh-trials") fpfh_trials = next();
    if (a == "--moved-trials") moved_trials = next();
    if (a == "--prerejective-trials") prerejective_trials = next();
    if (a == "--sim-pairs") sim_pairs = next();
    if (a == "--sim-fpfh-pairs") sim_fpfh_pairs = next();
    if (a == "--only" && i + 1 < argc) only = argv[++i];
    if (a == "--details") g_details = true;
    if (a == "--sim-methods" && i + 1 < argc) g_sim_methods = argv[++i];
    if (a == "--sim-sensors" && i + 1 < argc) sim_sensors = argv[++i];
    if (a == "--quick") {
      trials = 10;
      fpfh_trials = 2;
      moved_trials = 1;
      prerejective_trials = 0;
      repeats = 5;
      sim_pairs = 10;
      sim_fpfh_pairs = 2;
    }
  }
  const auto wanted = [&](const std::string& section) {
    return only.empty() || ("," + only + ",").find("," + section + ",") != std::string::npos;
  };
  const std::filesystem::path data = shared_data();
  Json out;
  out["invocation"] = waymark::bench::invocation<Json>(argc, argv);
  out["benchmark"] = "link3d";
  out["threads"] = 1;
  out["hardware_threads"] = std::thread::hardware_concurrency();
  out["load_before"] = load_average();
  const auto bench_start = Clock::now();

  const std::filesystem::path kitti = data / "kitti00";
  const bool any_kitti = wanted("kitti") || wanted("kitti16") || wanted("moved");
  if (any_kitti && std::filesystem::exists(kitti / "velodyne" / "000094.bin")) {
    const PointCloud target =
        with_rings(waymark::io::read_cloud((kitti / "velodyne/000094.bin").string()).cloud);
    const PointCloud source =
        with_rings(waymark::io::read_cloud((kitti / "velodyne/000095.bin").string()).cloud);
    const Eigen::Matrix4d tr = kitti_velo_to_cam(kitti / "calib_00.txt");
    const Eigen::Matrix4d truth = tr.inverse() * kitti_pose(kitti / "poses_00.txt", 94).inverse() *
                                  kitti_pose(kitti / "poses_00.txt", 95) * tr;
    if (wanted("kitti")) {
      // The raw files (no ring field: rings recovered from the point order).
      const PointCloud raw_target =
          waymark::io::read_cloud((kitti / "velodyne/000094.bin").string()).cloud;
      const PointCloud raw_source =
          waymark::io::read_cloud((kitti / "velodyne/000095.bin").string()).cloud;
      out["kitti_pair"] = pair_section(raw_source, raw_target, truth, repeats);
      out["kitti_heading"] =
          heading_section(source, target, truth, trials, fpfh_trials, prerejective_trials);
    }
    if (wanted("kitti16")) {
      const PointCloud sparse_source = keep_every_fourth_ring(source);
      const PointCloud sparse_target = keep_every_fourth_ring(target);
      out["kitti16_pair"] = pair_section(sparse_source, sparse_target, truth, repeats);
      out["kitti16_heading"] = heading_section(sparse_source, sparse_target, truth, trials, 0, 0);
    }
    if (wanted("moved") && moved_trials > 0) {
      Json moved = stats_json(run_trials(source, target, truth, moved_trials,
                                         with_method(reg::Method::kAuto), random_offset));
      out["kitti_moved"] = moved;
    }
  } else if (any_kitti) {
    out["kitti_pair"] = "skipped: kitti00 absent";
  }

  const std::filesystem::path hdl = data / "hdl32-pair";
  if (wanted("hdl32") && std::filesystem::exists(hdl / "251370668.pcd")) {
    try {
      const PointCloud target =
          with_rings(waymark::io::read_cloud((hdl / "251370668.pcd").string()).cloud);
      const PointCloud source =
          with_rings(waymark::io::read_cloud((hdl / "251371071.pcd").string()).cloud);
      const Eigen::Matrix4d truth = read_4x4(hdl / "relative.txt");
      out["hdl32_pair"] = pair_section(source, target, truth, repeats);
      out["hdl32_heading"] = heading_section(source, target, truth, trials, fpfh_trials, 0);
    } catch (const std::exception& e) {
      out["hdl32_pair"] = std::string("skipped: ") + e.what();
    }
  }
  if (wanted("sim") && sim_pairs > 0) {
    for (const char* sensor : {"hdl64", "vlp16"}) {
      if (("," + sim_sensors + ",").find(std::string(",") + sensor + ",") == std::string::npos) {
        continue;
      }
      out[std::string("sim_") + sensor] = sim_section(sensor, sim_pairs, sim_fpfh_pairs);
    }
  }
  out["total_s"] = round_to(std::chrono::duration<double>(Clock::now() - bench_start).count(), 0.1);
  out["load_after"] = load_average();
  std::cout << out.dump(2) << std::endl;
  return 0;
}
