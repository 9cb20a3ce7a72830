// bench_odometry: per-frame time and accuracy of waymark's odometry on the
// real data under ../shared/data, against a scan-to-scan PCL GICP peer run
// in the same process on the same scans. Prints one JSON object.
//
//   bench_odometry [--reps N] [--only NAME] [--no-peer] [--no-variants] [--verbose]
//                  [--turns N] [--stride N] [--set KEY=VALUE]...
//
// --turns N also registers each sequence N more times with both scans turned
// about z by k * 90 / N degrees (waymark_sampling_spread): what changes with
// the turn is sampling luck, what stays is bias.
//
// Pairs and ground truth (see ../shared/data/README.md):
//   kitti00_94_95    frames 94 -> 95, GT = Tr^-1 P94^-1 P95 Tr (poses_00, calib_00)
//   hdl32_pair       251370668 then 251371071, reference relative.txt
//   ouster_20_29     frames 20..29, pose of 29 in 20's frame vs alidarPose.csv
//   ouster_40_79     frames 40..79 (2 Hz, steps up to 0.8 m / 43 deg): also the
//                    whole track against alidarPose.csv (ATE after SE(3)
//                    alignment, final-frame error, every step's error and
//                    whether the odometry flagged it)
// Errors are of the last frame's pose relative to the first. Each sequence
// runs `reps` times as a fresh session; times are per registered frame (the
// first scan of a session only starts the map and is reported apart).
#include <pcl/features/normal_3d.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/registration/gicp.h>
#include <pcl/search/kdtree.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <numbers>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "bench_support.hpp"
#include "cloud/io.hpp"
#include "eval/metrics.hpp"
#include "eval/trajectory.hpp"
#include "odometry/local_map.hpp"
#include "odometry/normals.hpp"
#include "odometry/odometry.hpp"
#include "odometry/range_image.hpp"
#include "odometry/voxel_hash.hpp"
#include "odometry_settings.hpp"

namespace {

using waymark::bench::percentile;
using waymark::bench::shared_data;
using waymark::bench::thread_cpu_ms;

namespace fs = std::filesystem;
using Json = nlohmann::ordered_json;
using waymark::PointCloud;
using waymark::odometry::Odometry;
using waymark::odometry::OdometryConfig;
using waymark::odometry::Pose;
using Clock = std::chrono::steady_clock;

std::string read_text(const fs::path& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot read " + path.string());
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

std::vector<double> numbers_in(const std::string& text) {
  std::vector<double> v;
  std::string token;
  std::istringstream in(text);
  for (std::string field; in >> field;) {
    std::istringstream parts(field);
    while (std::getline(parts, token, ',')) {
      if (!token.empty()) v.push_back(std::stod(token));
    }
  }
  return v;
}

Pose pose_from_rows(const std::vector<double>& v, std::size_t offset) {
  Pose p = Pose::Identity();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c)
      p.linear()(r, c) = v[offset + 4 * static_cast<std::size_t>(r) + static_cast<std::size_t>(c)];
    p.translation()[r] = v[offset + 4 * static_cast<std::size_t>(r) + 3];
  }
  return waymark::odometry::normalized(p);
}

struct Sequence {
  std::string name;
  std::string ground_truth;
  std::vector<PointCloud> scans;
  std::vector<std::string> files;  // relative to the shared data folder
  Pose gt = Pose::Identity();      // last scan's pose in the first scan's frame
  // Every scan's reference pose in the first scan's frame, where the data
  // has one per scan (scored as a track: ATE, final error, step errors).
  std::vector<Pose> gt_track;
  // A second, independent reference where the data has one (the hdl32 pair's
  // two references disagree by 1.9 cm / 0.22 deg).
  std::optional<Pose> alt_gt;
  std::string alt_ground_truth;
  OdometryConfig config;
  double target_t_cm = 0.0;
  double target_r_deg = 0.0;
  float gicp_leaf_m = 0.5f;
};

PointCloud load(const fs::path& path) {
  return waymark::io::read_cloud(path.string()).cloud;
}

Sequence kitti(const fs::path& root) {
  Sequence s;
  s.name = "kitti00_94_95";
  s.ground_truth = "poses_00.txt + calib_00.txt Tr (official GT)";
  s.scans = {load(root / "velodyne/000094.bin"), load(root / "velodyne/000095.bin")};
  s.files = {"kitti00/velodyne/000094.bin", "kitti00/velodyne/000095.bin", "kitti00/poses_00.txt",
             "kitti00/calib_00.txt"};
  const auto poses = waymark::eval::read_trajectory((root / "poses_00.txt").string(),
                                                    waymark::eval::PoseFormat::kKitti);
  const Pose tr =
      waymark::eval::parse_kitti_calib_tr(read_text(root / "calib_00.txt"), "calib_00.txt");
  s.gt = tr.inverse() * poses.poses.at(94).inverse() * poses.poses.at(95) * tr;
  s.config = OdometryConfig::spinning();
  s.config.range_image.rows = 64;
  s.config.range_image.cols = 2048;
  s.target_t_cm = 3.24;
  s.target_r_deg = 0.030;
  s.gicp_leaf_m = 0.5f;
  return s;
}

Sequence hdl32(const fs::path& root) {
  Sequence s;
  s.name = "hdl32_pair";
  s.ground_truth = "relative.txt (authors' registration)";
  s.scans = {load(root / "251370668.pcd"), load(root / "251371071.pcd")};
  s.files = {"hdl32-pair/251370668.pcd", "hdl32-pair/251371071.pcd", "hdl32-pair/relative.txt",
             "hdl32-pair/T_target_source.txt"};
  s.gt = pose_from_rows(numbers_in(read_text(root / "relative.txt")), 0);
  s.alt_gt = pose_from_rows(numbers_in(read_text(root / "T_target_source.txt")), 0);
  s.alt_ground_truth = "T_target_source.txt (small_gicp's registration)";
  s.config = OdometryConfig::spinning();
  s.config.range_image.rows = 32;
  s.config.range_image.cols = 2048;
  s.target_t_cm = 0.72;
  s.target_r_deg = 0.24;
  s.gicp_leaf_m = 0.25f;
  return s;
}

// --stride N: every Nth frame only (a slower rate: 2 Hz / N, steps N times
// as long), to check the method rather than this one walk.
int g_stride = 1;

Sequence ouster_frames(const fs::path& root, int first, int last, const std::string& name,
                       int stride = 1) {
  Sequence s;
  s.name = name;
  s.ground_truth = "alidarPose.csv (LIO reference)";
  for (int f = first; f <= last; f += stride) {
    const std::string file = "full" + std::to_string(f) + ".pcd";
    s.scans.push_back(load(root / file));
    s.files.push_back("ouster-handheld/" + file);
  }
  s.files.push_back("ouster-handheld/alidarPose.csv");
  const std::vector<double> v = numbers_in(read_text(root / "alidarPose.csv"));
  const Pose origin = pose_from_rows(v, 16 * static_cast<std::size_t>(first));
  for (int f = first; f <= last; f += stride) {
    s.gt_track.push_back(origin.inverse() * pose_from_rows(v, 16 * static_cast<std::size_t>(f)));
  }
  s.gt = s.gt_track.back();
  s.config = OdometryConfig::spinning();
  s.config.range_image.rows = 128;
  s.config.range_image.cols = 1024;
  s.target_t_cm = 1.6;
  s.target_r_deg = 0.23;
  s.gicp_leaf_m = 0.25f;
  return s;
}

Sequence ouster(const fs::path& root) {
  return ouster_frames(root, 20, 29, "ouster_20_29");
}

// Issue 14: the fast stretch. Goal ATE <= 5 cm, final error <= 10 cm / 1 deg,
// no step error over 5 cm left unflagged (KISS-ICP: 2.4 m ATE on the walk).
Sequence ouster_fast(const fs::path& root) {
  Sequence s = ouster_frames(root, 40, 79, "ouster_40_79", g_stride);
  s.target_t_cm = 10.0;
  s.target_r_deg = 1.0;
  return s;
}

struct RunStats {
  std::vector<double> frame_ms;      // registered frames, wall time
  std::vector<double> frame_cpu_ms;  // the same frames, CPU time of the thread
  std::vector<double> first_ms;      // map-starting frames
  std::vector<double> first_cpu_ms;
  Pose last = Pose::Identity();
  std::size_t failed = 0;
  std::size_t degenerate = 0;
  std::size_t frames = 0;
  double mean_iterations = 0.0;
  double mean_source_points = 0.0;
  double mean_inlier_ratio = 0.0;
  std::size_t map_points = 0;
  double voxel_m = 0.0;  // the session's grid (min_source_points may refine it)
  double source_factor = 0.0;
  // The first rep's poses and flags, frame by frame (scored as a track).
  std::vector<Pose> track;
  std::vector<std::uint32_t> track_flags;
  std::vector<double> track_cpu_ms;
  std::vector<int> track_recovery_starts;
};

Json errors_json(const Pose& gt, const Pose& est) {
  const Pose error = gt.inverse() * est;
  Json j;
  j["t_err_cm"] = 100.0 * error.translation().norm();
  j["r_err_deg"] = waymark::odometry::rotation_angle(error) * 180.0 / std::numbers::pi;
  return j;
}

Json stats_json(const RunStats& r, const Sequence& s) {
  Json j;
  j["ms_per_frame_median"] = percentile(r.frame_ms, 0.5);
  j["ms_per_frame_p99"] = percentile(r.frame_ms, 0.99);
  if (!r.frame_cpu_ms.empty()) {
    j["cpu_ms_per_frame_median"] = percentile(r.frame_cpu_ms, 0.5);
    j["cpu_ms_per_frame_p99"] = percentile(r.frame_cpu_ms, 0.99);
  }
  j["ms_first_frame_median"] = percentile(r.first_ms, 0.5);
  if (!r.first_cpu_ms.empty()) {
    j["cpu_ms_first_frame_median"] = percentile(r.first_cpu_ms, 0.5);
    // Every frame, the map-starting ones included.
    std::vector<double> all = r.frame_cpu_ms;
    all.insert(all.end(), r.first_cpu_ms.begin(), r.first_cpu_ms.end());
    j["cpu_ms_all_frames_median"] = percentile(all, 0.5);
    j["cpu_ms_all_frames_p99"] = percentile(all, 0.99);
  }
  j.update(errors_json(s.gt, r.last));
  if (s.alt_gt) {
    const Json alt = errors_json(*s.alt_gt, r.last);
    j["t_err_cm_alt_reference"] = alt["t_err_cm"];
    j["r_err_deg_alt_reference"] = alt["r_err_deg"];
  }
  Json transform = Json::array();
  for (int row = 0; row < 4; ++row) {
    for (int col = 0; col < 4; ++col) transform.push_back(r.last.matrix()(row, col));
  }
  j["transform"] = transform;  // last scan in the first scan's frame, row-major
  j["failed_frames"] = r.failed;
  return j;
}

// The first rep's poses as a track against the per-scan references: ATE
// after SE(3) alignment, the final frame's error, every step's error, and
// which steps off by more than 5 cm the odometry did not flag (slid or
// failed). `flags` is empty for the peer (it flags nothing).
Json track_json(const Sequence& s, const std::vector<Pose>& track,
                const std::vector<std::uint32_t>& flags, const std::vector<double>& cpu_ms,
                const std::vector<int>& recovery_starts) {
  using waymark::odometry::FrameFlag;
  using waymark::odometry::rotation_angle;
  Json j;
  if (s.gt_track.empty() || track.size() != s.gt_track.size()) return j;
  const auto ate = waymark::eval::absolute_trajectory_error(s.gt_track, track);
  j["ate_m"] = ate.rmse_m;
  j["ate_max_m"] = ate.max_m;
  const Pose final_error = s.gt_track.back().inverse() * track.back();
  j["final_t_err_cm"] = 100.0 * final_error.translation().norm();
  j["final_r_err_deg"] = rotation_angle(final_error) * 180.0 / std::numbers::pi;
  const auto flagged = [&](std::size_t k) {
    if (flags.empty()) return false;
    const std::uint32_t bad = waymark::odometry::kSlid | waymark::odometry::kRegistrationFailed |
                              waymark::odometry::kRejected;
    return (flags[k] & bad) != 0;
  };
  std::vector<double> step_cm, step_deg;
  Json over = Json::array();
  std::size_t unflagged = 0;
  for (std::size_t k = 1; k < track.size(); ++k) {
    const Pose truth = s.gt_track[k - 1].inverse() * s.gt_track[k];
    const Pose est = track[k - 1].inverse() * track[k];
    const Pose e = truth.inverse() * est;
    step_cm.push_back(100.0 * e.translation().norm());
    step_deg.push_back(rotation_angle(e) * 180.0 / std::numbers::pi);
    if (step_cm.back() > 5.0) {
      over.push_back({{"frame", k},
                      {"t_err_cm", step_cm.back()},
                      {"r_err_deg", step_deg.back()},
                      {"flagged", flagged(k)}});
      if (!flagged(k)) ++unflagged;
    }
  }
  j["step_t_err_cm_median"] = percentile(step_cm, 0.5);
  j["step_t_err_cm_max"] = percentile(step_cm, 1.0);
  j["step_r_err_deg_max"] = percentile(step_deg, 1.0);
  j["steps_over_5cm"] = over;
  j["steps_over_5cm_unflagged"] = unflagged;
  if (!flags.empty()) {
    std::size_t slid = 0, recovered = 0;
    std::vector<double> recovery_cpu, other_cpu;
    for (std::size_t k = 0; k < flags.size(); ++k) {
      if (flags[k] & waymark::odometry::kSlid) ++slid;
      const bool tried = k < recovery_starts.size() && recovery_starts[k] > 0;
      if (flags[k] & waymark::odometry::kRecovered) ++recovered;
      if (k > 0 && k < cpu_ms.size()) (tried ? recovery_cpu : other_cpu).push_back(cpu_ms[k]);
    }
    j["slid_frames"] = slid;
    j["recovered_frames"] = recovered;
    j["recovery_share"] = static_cast<double>(recovery_cpu.size()) /
                          static_cast<double>(std::max<std::size_t>(1, flags.size() - 1));
    j["recovery_frames_cpu_ms_median"] = percentile(recovery_cpu, 0.5);
    j["recovery_frames_cpu_ms_max"] = percentile(recovery_cpu, 1.0);
    j["other_frames_cpu_ms_median"] = percentile(other_cpu, 0.5);
  }
  return j;
}

RunStats run_waymark(const Sequence& s, const OdometryConfig& config, int reps, bool verbose) {
  RunStats stats;
  double iterations = 0.0;
  double source = 0.0;
  double inliers = 0.0;
  std::size_t registered = 0;
  for (int rep = 0; rep < reps; ++rep) {
    Odometry odometry(config);
    for (const PointCloud& scan : s.scans) {
      const auto r = odometry.register_scan(scan);
      ++stats.frames;
      if (r.failed()) ++stats.failed;
      if (r.has(waymark::odometry::kDegenerate)) ++stats.degenerate;
      if (r.has(waymark::odometry::kFirstFrame)) {
        stats.first_ms.push_back(r.ms.total_ms);
        stats.first_cpu_ms.push_back(r.ms.cpu_ms);
      } else {
        stats.frame_ms.push_back(r.ms.total_ms);
        stats.frame_cpu_ms.push_back(r.ms.cpu_ms);
        iterations += r.iterations;
        source += static_cast<double>(r.source_points);
        inliers += r.inlier_ratio;
        ++registered;
      }
      if (verbose && rep == 0) {
        std::cerr << s.name << " frame " << r.index << ": " << r.ms.total_ms << " ms (pre "
                  << r.ms.preprocess_ms << ", icp " << r.ms.registration_ms << ", map "
                  << r.ms.map_update_ms << ") it " << r.iterations << " src " << r.source_points
                  << " inl " << r.inlier_ratio << " fit " << r.fit_share << " (session "
                  << r.session_fit_share << ") sigma " << r.fit_sigma_m << " (session "
                  << r.session_fit_sigma_m << ") starts " << r.recovery_starts << " rmse "
                  << r.rmse_m << " thr " << r.threshold_m << " map " << r.map_points << " info "
                  << r.information.transpose() << " t " << r.pose.translation().transpose();
        for (const auto& f : waymark::odometry::flag_names(r.flags)) std::cerr << " " << f;
        if (!r.error.empty()) std::cerr << " error: " << r.error;
        std::cerr << "\n";
      }
      stats.last = r.pose;
      if (rep == 0) {
        stats.track.push_back(r.pose);
        stats.track_flags.push_back(r.flags);
        stats.track_cpu_ms.push_back(r.ms.cpu_ms);
        stats.track_recovery_starts.push_back(r.recovery_starts);
      }
    }
    stats.map_points = odometry.local_map().point_count();
    stats.voxel_m = odometry.config().voxel_size_m;
    stats.source_factor = odometry.config().source_sample_factor;
  }
  if (registered) {
    stats.mean_iterations = iterations / static_cast<double>(registered);
    stats.mean_source_points = source / static_cast<double>(registered);
    stats.mean_inlier_ratio = inliers / static_cast<double>(registered);
  }
  return stats;
}

using PclCloud = pcl::PointCloud<pcl::PointXYZ>;

PclCloud::Ptr downsampled(const PointCloud& scan, float leaf) {
  PclCloud::Ptr raw(new PclCloud);
  raw->reserve(scan.size());
  for (const auto& p : scan.xyz) {
    if (p.allFinite() && p.squaredNorm() >= 1.0f)
      raw->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
  }
  PclCloud::Ptr out(new PclCloud);
  pcl::VoxelGrid<pcl::PointXYZ> grid;
  grid.setLeafSize(leaf, leaf, leaf);
  grid.setInputCloud(raw);
  grid.filter(*out);
  return out;
}

// Scan-to-scan GICP with a constant-velocity initial guess; time per frame
// covers downsampling the new scan and the alignment.
RunStats run_gicp(const Sequence& s, int reps) {
  RunStats stats;
  for (int rep = 0; rep < reps; ++rep) {
    PclCloud::Ptr previous;
    Pose pose = Pose::Identity();
    Eigen::Matrix4f motion = Eigen::Matrix4f::Identity();
    for (const PointCloud& scan : s.scans) {
      const auto start = Clock::now();
      const double cpu_start = thread_cpu_ms();
      PclCloud::Ptr current = downsampled(scan, s.gicp_leaf_m);
      ++stats.frames;
      if (!previous) {
        previous = current;
        stats.first_ms.push_back(
            std::chrono::duration<double, std::milli>(Clock::now() - start).count());
        stats.first_cpu_ms.push_back(thread_cpu_ms() - cpu_start);
        if (rep == 0) stats.track.push_back(pose);
        continue;
      }
      pcl::GeneralizedIterativeClosestPoint<pcl::PointXYZ, pcl::PointXYZ> gicp;
      gicp.setMaxCorrespondenceDistance(1.0);
      gicp.setMaximumIterations(64);
      gicp.setTransformationEpsilon(1e-6);
      gicp.setInputSource(current);
      gicp.setInputTarget(previous);
      PclCloud aligned;
      gicp.align(aligned, motion);
      stats.frame_ms.push_back(
          std::chrono::duration<double, std::milli>(Clock::now() - start).count());
      stats.frame_cpu_ms.push_back(thread_cpu_ms() - cpu_start);
      if (!gicp.hasConverged()) ++stats.failed;
      motion = gicp.getFinalTransformation();
      Pose step = Pose::Identity();
      step.matrix() = motion.cast<double>();
      pose = waymark::odometry::normalized(pose * step);
      if (rep == 0) stats.track.push_back(pose);
      previous = current;
    }
    stats.last = pose;
  }
  return stats;
}

double angle_deg(const Eigen::Vector3f& a, const Eigen::Vector3f& b) {
  return std::acos(std::clamp(std::abs(static_cast<double>(a.dot(b))), 0.0, 1.0)) * 180.0 /
         std::numbers::pi;
}

// Normals for the points the map would take (the scan on the map's sample
// grid): range-image normals with edge-aware links, grid k-NN PCA normals,
// and PCL's kd-tree NormalEstimation over the full scan. Time per scan and
// agreement with the kd-tree normals.
Json normals_json(const Sequence& s, int reps) {
  using namespace waymark::odometry;
  const PointCloud& scan = s.scans.front();
  std::vector<std::uint32_t> valid;
  for (std::uint32_t i = 0; i < scan.size(); ++i) {
    const float r2 = scan.xyz[i].squaredNorm();
    if (scan.xyz[i].allFinite() && r2 >= 1.0f && r2 <= 1e4f) valid.push_back(i);
  }
  VoxelIndexTable table;
  const auto queries = voxel_downsample(
      scan.xyz, valid, static_cast<float>(s.config.voxel_size_m * s.config.map_sample_factor),
      table);
  std::vector<Eigen::Vector3f> range_normals;
  std::vector<Eigen::Vector3f> grid_normals;
  std::vector<double> range_ms;
  std::vector<double> grid_ms;
  std::vector<double> pcl_ms;
  pcl::PointCloud<pcl::Normal> pcl_normals;
  PclCloud::Ptr surface(new PclCloud);
  PclCloud::Ptr query_cloud(new PclCloud);
  for (const auto i : valid)
    surface->push_back(pcl::PointXYZ(scan.xyz[i].x(), scan.xyz[i].y(), scan.xyz[i].z()));
  for (const auto i : queries)
    query_cloud->push_back(pcl::PointXYZ(scan.xyz[i].x(), scan.xyz[i].y(), scan.xyz[i].z()));
  for (int rep = 0; rep < reps; ++rep) {
    double t = thread_cpu_ms();
    RangeImage image;
    image.build(scan.xyz, valid, s.config.range_image);
    range_image_normals(image, scan.xyz, queries, s.config.range_normals, range_normals);
    range_ms.push_back(thread_cpu_ms() - t);
    t = thread_cpu_ms();
    knn_normals(scan.xyz, valid, queries, s.config.knn_normals, grid_normals);
    grid_ms.push_back(thread_cpu_ms() - t);
    t = thread_cpu_ms();
    pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal> estimation;
    pcl::search::KdTree<pcl::PointXYZ>::Ptr tree(new pcl::search::KdTree<pcl::PointXYZ>);
    estimation.setSearchMethod(tree);
    estimation.setSearchSurface(surface);
    estimation.setInputCloud(query_cloud);
    estimation.setKSearch(s.config.knn_normals.neighbours);
    estimation.compute(pcl_normals);
    pcl_ms.push_back(thread_cpu_ms() - t);
  }
  std::vector<double> range_vs_pcl;
  std::vector<double> grid_vs_pcl;
  std::size_t range_valid = 0;
  std::size_t grid_valid = 0;
  for (std::size_t k = 0; k < queries.size(); ++k) {
    const auto& n = pcl_normals[k];
    const Eigen::Vector3f reference(n.normal_x, n.normal_y, n.normal_z);
    const bool have_reference = reference.allFinite() && n.curvature < 0.06f;
    if (!range_normals[k].isZero()) {
      ++range_valid;
      if (have_reference) range_vs_pcl.push_back(angle_deg(range_normals[k], reference));
    }
    if (!grid_normals[k].isZero()) {
      ++grid_valid;
      if (have_reference) grid_vs_pcl.push_back(angle_deg(grid_normals[k], reference));
    }
  }
  const double count = static_cast<double>(queries.size());
  Json j;
  j["queries"] = queries.size();
  j["range_image"] = {{"cpu_ms", percentile(range_ms, 0.5)},
                      {"valid_fraction", static_cast<double>(range_valid) / count},
                      {"median_angle_to_kdtree_deg", percentile(range_vs_pcl, 0.5)}};
  j["grid_knn_pca"] = {{"cpu_ms", percentile(grid_ms, 0.5)},
                       {"valid_fraction", static_cast<double>(grid_valid) / count},
                       {"median_angle_to_kdtree_deg", percentile(grid_vs_pcl, 0.5)}};
  j["pcl_kdtree_pca"] = {{"cpu_ms", percentile(pcl_ms, 0.5)},
                         {"k", s.config.knn_normals.neighbours}};
  return j;
}

// Normals of one scan's map-grid sample by one method; only the points that
// got a normal.
struct SampledNormals {
  std::vector<Eigen::Vector3f> points;
  std::vector<Eigen::Vector3f> normals;
};

enum class NormalSource { kRangeImage, kGridKnn, kPclKdTree };

SampledNormals sampled_normals(const PointCloud& scan, const OdometryConfig& config,
                               NormalSource method) {
  using namespace waymark::odometry;
  std::vector<std::uint32_t> valid;
  for (std::uint32_t i = 0; i < scan.size(); ++i) {
    const float r2 = scan.xyz[i].squaredNorm();
    if (scan.xyz[i].allFinite() && r2 >= 1.0f && r2 <= 1e4f) valid.push_back(i);
  }
  VoxelIndexTable table;
  const auto queries = voxel_downsample(
      scan.xyz, valid, static_cast<float>(config.voxel_size_m * config.map_sample_factor), table);
  std::vector<Eigen::Vector3f> normals;
  if (method == NormalSource::kRangeImage) {
    RangeImage image;
    image.build(scan.xyz, valid, config.range_image);
    range_image_normals(image, scan.xyz, queries, config.range_normals, normals);
  } else if (method == NormalSource::kGridKnn) {
    knn_normals(scan.xyz, valid, queries, config.knn_normals, normals);
  } else {
    PclCloud::Ptr surface(new PclCloud);
    PclCloud::Ptr query_cloud(new PclCloud);
    for (const auto i : valid)
      surface->push_back(pcl::PointXYZ(scan.xyz[i].x(), scan.xyz[i].y(), scan.xyz[i].z()));
    for (const auto i : queries)
      query_cloud->push_back(pcl::PointXYZ(scan.xyz[i].x(), scan.xyz[i].y(), scan.xyz[i].z()));
    pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal> estimation;
    estimation.setSearchMethod(
        pcl::search::KdTree<pcl::PointXYZ>::Ptr(new pcl::search::KdTree<pcl::PointXYZ>));
    estimation.setSearchSurface(surface);
    estimation.setInputCloud(query_cloud);
    estimation.setKSearch(config.knn_normals.neighbours);
    pcl::PointCloud<pcl::Normal> out;
    estimation.compute(out);
    normals.assign(queries.size(), Eigen::Vector3f::Zero());
    for (std::size_t k = 0; k < queries.size(); ++k) {
      const Eigen::Vector3f n(out[k].normal_x, out[k].normal_y, out[k].normal_z);
      if (n.allFinite() && out[k].curvature < config.knn_normals.max_curvature) normals[k] = n;
    }
  }
  SampledNormals result;
  for (std::size_t k = 0; k < queries.size(); ++k) {
    if (normals[k].isZero()) continue;
    result.points.push_back(scan.xyz[queries[k]]);
    result.normals.push_back(normals[k]);
  }
  return result;
}

// Repeatability of a normal method across viewpoints: the last scan's
// normals, moved into the first scan by the reference transform, against
// the first scan's normals at the same place (nearest sample within 15 cm).
// Neither method is the judge: the same surface seen from two poses (with
// different ring patterns on it) should get the same normal, and errors
// that follow the scan pattern rather than the surface show up here.
Json normal_repeatability_json(const Sequence& s, NormalSource method) {
  const SampledNormals first = sampled_normals(s.scans.front(), s.config, method);
  const SampledNormals last = sampled_normals(s.scans.back(), s.config, method);
  Json j;
  if (first.points.empty() || last.points.empty()) return j;
  PclCloud::Ptr cloud(new PclCloud);
  for (const auto& p : first.points) cloud->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
  pcl::search::KdTree<pcl::PointXYZ> tree;
  tree.setInputCloud(cloud);
  const Eigen::Matrix3f r = s.gt.linear().cast<float>();
  const Eigen::Vector3f t = s.gt.translation().cast<float>();
  std::vector<int> index(1);
  std::vector<float> distance_sq(1);
  std::vector<double> angles;
  for (std::size_t k = 0; k < last.points.size(); ++k) {
    const Eigen::Vector3f q = r * last.points[k] + t;
    if (tree.nearestKSearch(pcl::PointXYZ(q.x(), q.y(), q.z()), 1, index, distance_sq) != 1 ||
        distance_sq[0] > 0.15f * 0.15f)
      continue;
    const Eigen::Vector3f& n = first.normals[static_cast<std::size_t>(index[0])];
    const double c = std::abs(static_cast<double>(n.dot(r * last.normals[k])));
    angles.push_back(std::acos(std::min(c, 1.0)) * 180.0 / std::numbers::pi);
  }
  j["pairs"] = angles.size();
  j["median_angle_deg"] = percentile(angles, 0.5);
  j["p90_angle_deg"] = percentile(angles, 0.9);
  return j;
}

// How well a transform lays the last scan onto the first: the median
// distance from each last-scan point (1..100 m, full resolution) to its
// nearest first-scan point. A referee independent of either reference: it
// shows which candidate transform the data itself prefers.
class AlignmentResidual {
 public:
  explicit AlignmentResidual(const Sequence& s) : tree_(new pcl::search::KdTree<pcl::PointXYZ>) {
    PclCloud::Ptr first(new PclCloud);
    for (const auto& p : s.scans.front().xyz) {
      if (usable(p)) first->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
    }
    tree_->setInputCloud(first);
    for (const auto& p : s.scans.back().xyz) {
      if (usable(p)) last_.push_back(p);
    }
  }
  double median_cm(const Pose& first_T_last) const {
    const Eigen::Matrix3f r = first_T_last.linear().cast<float>();
    const Eigen::Vector3f t = first_T_last.translation().cast<float>();
    std::vector<int> index(1);
    std::vector<float> distance_sq(1);
    std::vector<double> distances;
    distances.reserve(last_.size());
    for (const auto& p : last_) {
      const Eigen::Vector3f q = r * p + t;
      if (tree_->nearestKSearch(pcl::PointXYZ(q.x(), q.y(), q.z()), 1, index, distance_sq) == 1)
        distances.push_back(std::sqrt(static_cast<double>(distance_sq[0])));
    }
    return 100.0 * percentile(distances, 0.5);
  }

 private:
  static bool usable(const Eigen::Vector3f& p) {
    const float r2 = p.squaredNorm();
    return p.allFinite() && r2 >= 1.0f && r2 <= 1e4f;
  }
  pcl::search::KdTree<pcl::PointXYZ>::Ptr tree_;
  std::vector<Eigen::Vector3f> last_;
};

// The same sequence with both scans turned about the sensor's vertical axis
// by `yaw_rad`: the scene and the motion are unchanged, only where the voxel
// grids cut the scene moves. Errors that change with the turn come from
// sampling; an error every turn shares is a bias of the method (or of the
// reference). Poses are turned back before they are compared.
Sequence turned(const Sequence& s, double yaw_rad) {
  Sequence t = s;
  const Eigen::Matrix3f r =
      Eigen::AngleAxisf(static_cast<float>(yaw_rad), Eigen::Vector3f::UnitZ()).toRotationMatrix();
  for (PointCloud& scan : t.scans) {
    for (Eigen::Vector3f& p : scan.xyz) p = r * p;
  }
  return t;
}

Json sampling_spread_json(const Sequence& s, int turns) {
  using waymark::odometry::rotation_angle;
  std::vector<double> t_err;
  std::vector<double> r_err;
  std::vector<double> yaw;
  Json per_turn = Json::array();
  for (int k = 0; k < turns; ++k) {
    // The voxel grids repeat every quarter turn.
    const double a = 0.5 * std::numbers::pi * k / turns;
    const RunStats run = run_waymark(turned(s, a), s.config, 1, false);
    Pose turn = Pose::Identity();
    turn.linear() = Eigen::AngleAxisd(a, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    const Pose back = turn.inverse() * run.last * turn;
    const Pose error = s.gt.inverse() * back;
    t_err.push_back(100.0 * error.translation().norm());
    r_err.push_back(rotation_angle(error) * 180.0 / std::numbers::pi);
    yaw.push_back(std::atan2(back.linear()(1, 0), back.linear()(0, 0)) * 180.0 / std::numbers::pi);
    per_turn.push_back({{"turn_deg", a * 180.0 / std::numbers::pi},
                        {"t_err_cm", t_err.back()},
                        {"r_err_deg", r_err.back()},
                        {"yaw_deg", yaw.back()},
                        {"failed_frames", run.failed}});
  }
  const Pose& gt = s.gt;
  Json j;
  j["what"] = "both scans turned about z by k * 90 / turns deg; errors vs the reference";
  j["turns"] = turns;
  j["t_err_cm_median"] = percentile(t_err, 0.5);
  j["t_err_cm_max"] = percentile(t_err, 1.0);
  j["r_err_deg_median"] = percentile(r_err, 0.5);
  j["r_err_deg_max"] = percentile(r_err, 1.0);
  j["yaw_deg_median"] = percentile(yaw, 0.5);
  j["reference_yaw_deg"] =
      std::atan2(gt.linear()(1, 0), gt.linear()(0, 0)) * 180.0 / std::numbers::pi;
  j["per_turn"] = per_turn;
  return j;
}

}  // namespace

int main(int argc, char** argv) {
  int reps = 10;
  std::string only;
  bool peer = true;
  bool verbose = false;
  bool variants = true;
  int turns = 0;
  std::vector<std::string> overrides;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--reps" && i + 1 < argc)
      reps = std::max(1, std::atoi(argv[++i]));
    else if (a == "--only" && i + 1 < argc)
      only = argv[++i];
    else if (a == "--no-peer")
      peer = false;
    else if (a == "--verbose")
      verbose = true;
    else if (a == "--no-variants")
      variants = false;
    else if (a == "--stride" && i + 1 < argc)
      g_stride = std::max(1, std::atoi(argv[++i]));
    else if (a == "--turns" && i + 1 < argc)
      turns = std::max(0, std::atoi(argv[++i]));
    else if (a == "--set" && i + 1 < argc)
      overrides.emplace_back(argv[++i]);
    else {
      std::cerr << "usage: bench_odometry [--reps N] [--only NAME] [--no-peer] [--no-variants] "
                   "[--verbose] [--turns N] [--stride N] "
                   "[--set KEY=VALUE]...\n";
      return 2;
    }
  }
  setenv("OMP_NUM_THREADS", "1", 1);  // the peer runs on one core too

  const fs::path data = shared_data();
  Json out;
  out["benchmark"] = "odometry";
  out["threads"] = 1;
  out["reps"] = reps;
  out["data"] = "../shared/data";
  out["overrides"] = overrides;  // every --set, as given
  out["truth_seeded"] = false;   // nothing here starts from or fuses the reference
  out["seeds"] = Json::array();  // real scans: nothing random
  out["only"] = only;
  out["ouster_40_79_stride"] = g_stride;
  Json sequences = Json::object();
  using Loader = Sequence (*)(const fs::path&);
  const std::vector<std::pair<std::string, std::pair<std::string, Loader>>> loaders = {
      {"kitti00_94_95", {"kitti00", &kitti}},
      {"hdl32_pair", {"hdl32-pair", &hdl32}},
      {"ouster_20_29", {"ouster-handheld", &ouster}},
      {"ouster_40_79", {"ouster-handheld", &ouster_fast}},
  };
  for (const auto& [name, where] : loaders) {
    if (!only.empty() && only != name) continue;
    Json j;
    if (!fs::exists(data / where.first)) {
      j["skipped"] = "shared data absent";
      sequences[name] = j;
      continue;
    }
    Sequence s;
    try {
      s = where.second(data / where.first);
    } catch (const std::exception& e) {
      j["skipped"] = e.what();
      sequences[name] = j;
      continue;
    }
    for (const std::string& o : overrides) waymark::bench::apply_odometry_setting(s.config, o);
    j["frames"] = s.scans.size();
    j["data_files"] = s.files;
    j["points_per_scan"] = s.scans.front().size();
    j["ground_truth"] = s.ground_truth;
    j["target"] = {{"t_err_cm", s.target_t_cm},
                   {"r_err_deg", s.target_r_deg},
                   {"source", "KISS-ICP, issue 4"}};
    const AlignmentResidual residual(s);
    Json referee = {{"what", "median NN distance, last scan onto first, full resolution"},
                    {"reference_cm", residual.median_cm(s.gt)},
                    {"identity_cm", residual.median_cm(Pose::Identity())},
                    // The reference read the other way round: if this were
                    // the smaller, the comparison would be inverted.
                    {"inverse_reference_cm", residual.median_cm(s.gt.inverse())}};
    if (s.alt_gt) {
      j["alt_ground_truth"] = s.alt_ground_truth;
      referee["alt_reference_cm"] = residual.median_cm(*s.alt_gt);
    }

    const RunStats base = run_waymark(s, s.config, reps, verbose);
    Json w = stats_json(base, s);
    w["degenerate_frames"] = base.degenerate;
    w["mean_iterations"] = base.mean_iterations;
    w["mean_source_points"] = base.mean_source_points;
    w["mean_inlier_ratio"] = base.mean_inlier_ratio;
    w["map_points"] = base.map_points;
    w["session_voxel_m"] = base.voxel_m;
    w["session_source_factor"] = base.source_factor;
    if (!s.gt_track.empty())
      w["track"] = track_json(s, base.track, base.track_flags, base.track_cpu_ms,
                              base.track_recovery_starts);
    referee["waymark_cm"] = residual.median_cm(base.last);
    j["waymark"] = w;
    if (turns > 0) j["waymark_sampling_spread"] = sampling_spread_json(s, turns);

    if (variants) {
      OdometryConfig projective = s.config;
      projective.association = waymark::odometry::Association::kProjective;
      j["waymark_projective_association"] =
          stats_json(run_waymark(s, projective, reps, verbose), s);

      OdometryConfig knn = s.config;
      knn.normals = waymark::odometry::NormalMethod::kKnn;
      j["waymark_knn_pca_normals"] = stats_json(run_waymark(s, knn, reps, verbose), s);
    }

    j["normals"] = normals_json(s, std::max(1, reps / 2));
    j["normals"]["repeatability_across_scans"] = {
        {"what",
         "angle between the first and last scan's normals at the same place, reference-aligned"},
        {"range_image", normal_repeatability_json(s, NormalSource::kRangeImage)},
        {"grid_knn_pca", normal_repeatability_json(s, NormalSource::kGridKnn)},
        {"pcl_kdtree_pca", normal_repeatability_json(s, NormalSource::kPclKdTree)}};
    if (peer) {
      const RunStats gicp = run_gicp(s, std::max(1, reps / 5));
      Json g = stats_json(gicp, s);
      referee["pcl_gicp_cm"] = residual.median_cm(gicp.last);
      g["voxel_leaf_m"] = s.gicp_leaf_m;
      if (!s.gt_track.empty()) g["track"] = track_json(s, gicp.track, {}, {}, {});
      g["method"] = "pcl::GeneralizedIterativeClosestPoint, scan-to-scan, constant-velocity guess";
      j["pcl_gicp"] = g;
    }
    j["alignment_residual"] = referee;
    sequences[name] = j;
  }
  out["sequences"] = sequences;
  std::cout << out.dump(2) << std::endl;
  return 0;
}
