// bench_odometry_cost: where the raw data of a real scan pair fits best, and
// which part of the odometry pipeline moves the pose away from there.
// Prints one JSON object. Diagnostics for issue 4's hdl32 pair (see
// docs/odometry-real-data.md); by default on ../shared/data/hdl32-pair.
//
//   bench_odometry_cost [--skip-grid] [--skip-minimize] [--skip-variants] [--turns N]
//
// 1. Full-resolution costs of the source scan laid on the target scan at a
//    pose: median nearest-neighbour distance, truncated point-to-point,
//    truncated point-to-plane with kd-tree PCA normals (k = 15) of the full
//    target scan. Evaluated at waymark's pose, both references, along the
//    line through waymark's pose and relative.txt, and on a z / roll / pitch
//    grid around each.
// 2. Where each smooth cost has its minimum: full-resolution IRLS from each
//    of the three poses (point-to-point Geman-McClure, point-to-plane
//    Geman-McClure).
// 3. waymark's odometry on parts of the scans (ground only, no ground,
//    range bands), and a KISS-ICP-like point-to-point registration (first
//    point per voxel, 1 m map voxel of 20 points, source at 0.5 / 1.5 voxel,
//    Geman-McClure, 2 m initial threshold) on the same scans.
//
// The PCL GICP peer's figure on this pair is in bench_odometry's output.
#include <pcl/features/normal_3d.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <nlohmann/json.hpp>
#include <numbers>
#include <sstream>
#include <string>
#include <unordered_map>
#include <vector>

#include "bench_support.hpp"
#include "cloud/io.hpp"
#include "odometry/local_map.hpp"
#include "odometry/normals.hpp"
#include "odometry/odometry.hpp"
#include "odometry/range_image.hpp"
#include "odometry/se3.hpp"
#include "odometry/voxel_hash.hpp"

namespace {

using waymark::bench::median;
using waymark::bench::shared_data;
using waymark::bench::thread_cpu_ms;

namespace fs = std::filesystem;
using Json = nlohmann::ordered_json;
using waymark::PointCloud;
using waymark::odometry::Odometry;
using waymark::odometry::OdometryConfig;
using waymark::odometry::Pose;
using waymark::odometry::Vector6d;

constexpr double kDeg = std::numbers::pi / 180.0;

Pose read_pose(const fs::path& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot read " + path.string());
  Eigen::Matrix4d m;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) in >> m(r, c);
  if (!in) throw std::runtime_error("not a 4x4 matrix: " + path.string());
  Pose p = Pose::Identity();
  p.matrix() = m;
  return waymark::odometry::normalized(p);
}

// x y z (m), roll pitch yaw (deg) of a small motion, for reading.
Json pose_json(const Pose& p) {
  const Eigen::Vector3d t = p.translation();
  const Eigen::Matrix3d& R = p.linear();
  const double roll = std::atan2(R(2, 1), R(2, 2));
  const double pitch = std::asin(std::clamp(-R(2, 0), -1.0, 1.0));
  const double yaw = std::atan2(R(1, 0), R(0, 0));
  return Json{{"x_m", t.x()},
              {"y_m", t.y()},
              {"z_m", t.z()},
              {"roll_deg", roll / kDeg},
              {"pitch_deg", pitch / kDeg},
              {"yaw_deg", yaw / kDeg}};
}

Json error_json(const Pose& reference, const Pose& estimate) {
  const Pose e = reference.inverse() * estimate;
  return Json{{"t_cm", 100.0 * e.translation().norm()},
              {"r_deg", waymark::odometry::rotation_angle(e) / kDeg}};
}

Json against_references(const Pose& p, const Pose& relative, const Pose& second) {
  Json j = pose_json(p);
  j["vs_relative"] = error_json(relative, p);
  j["vs_T_target_source"] = error_json(second, p);
  return j;
}

// Finite points within [min, max] m of the sensor.
std::vector<Eigen::Vector3f> cropped(const PointCloud& scan, float min_r, float max_r) {
  std::vector<Eigen::Vector3f> out;
  for (const auto& p : scan.xyz) {
    if (!p.allFinite()) continue;
    const float r = p.norm();
    if (r >= min_r && r <= max_r) out.push_back(p);
  }
  return out;
}

// The target scan at full resolution with a kd-tree and PCA normals.
struct Target {
  pcl::PointCloud<pcl::PointXYZ>::Ptr cloud{new pcl::PointCloud<pcl::PointXYZ>};
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  std::vector<Eigen::Vector3f> normals;  // zero where no plane fits

  explicit Target(const std::vector<Eigen::Vector3f>& points) {
    for (const auto& p : points) cloud->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
    tree.setInputCloud(cloud);
    pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal> estimation;
    pcl::search::KdTree<pcl::PointXYZ>::Ptr search(new pcl::search::KdTree<pcl::PointXYZ>);
    estimation.setSearchMethod(search);
    estimation.setInputCloud(cloud);
    estimation.setKSearch(15);
    pcl::PointCloud<pcl::Normal> n;
    estimation.compute(n);
    normals.resize(points.size(), Eigen::Vector3f::Zero());
    for (std::size_t i = 0; i < points.size(); ++i) {
      const Eigen::Vector3f v(n[i].normal_x, n[i].normal_y, n[i].normal_z);
      if (v.allFinite() && n[i].curvature < 0.03f) normals[i] = v.normalized();
    }
  }

  // Index of the nearest target point and its squared distance.
  bool nearest(const Eigen::Vector3f& q, int& index, float& d2) const {
    std::vector<int> k(1);
    std::vector<float> d(1);
    if (tree.nearestKSearch(pcl::PointXYZ(q.x(), q.y(), q.z()), 1, k, d) < 1) return false;
    index = k[0];
    d2 = d[0];
    return true;
  }
  Eigen::Vector3f point(int i) const {
    const auto& p = (*cloud)[static_cast<std::size_t>(i)];
    return {p.x, p.y, p.z};
  }
};

struct Costs {
  double median_nn_cm = 0.0;
  double trunc_p2p_10 = 0.0;  // mean min(d^2, 0.1^2), cm^2
  double trunc_p2p_30 = 0.0;
  double trunc_p2l_05 = 0.0;  // mean min(r^2, 0.05^2) point-to-plane, PCA normals, cm^2
  double trunc_p2l_10 = 0.0;
};

Json costs_json(const Costs& c) {
  return Json{{"median_nn_cm", c.median_nn_cm},
              {"trunc_p2p_10cm", c.trunc_p2p_10},
              {"trunc_p2p_30cm", c.trunc_p2p_30},
              {"trunc_p2plane_5cm", c.trunc_p2l_05},
              {"trunc_p2plane_10cm", c.trunc_p2l_10}};
}

Costs evaluate(const Target& target, const std::vector<Eigen::Vector3f>& source, const Pose& pose) {
  const Eigen::Matrix3f R = pose.linear().cast<float>();
  const Eigen::Vector3f t = pose.translation().cast<float>();
  std::vector<float> distances;
  distances.reserve(source.size());
  double p2p10 = 0.0, p2p30 = 0.0, p2l05 = 0.0, p2l10 = 0.0;
  std::size_t planes = 0;
  for (const auto& p : source) {
    const Eigen::Vector3f q = R * p + t;
    int index = 0;
    float d2 = 0.0f;
    if (!target.nearest(q, index, d2)) continue;
    distances.push_back(std::sqrt(d2));
    p2p10 += static_cast<double>(std::min(d2, 0.01f));
    p2p30 += static_cast<double>(std::min(d2, 0.09f));
    const Eigen::Vector3f& n = target.normals[static_cast<std::size_t>(index)];
    if (n.isZero()) continue;
    const float r = d2 < 0.25f ? n.dot(q - target.point(index)) : 1.0f;
    p2l05 += static_cast<double>(std::min(r * r, 0.0025f));
    p2l10 += static_cast<double>(std::min(r * r, 0.01f));
    ++planes;
  }
  Costs c;
  if (distances.empty()) return c;
  const auto mid = distances.begin() + static_cast<long>(distances.size() / 2);
  std::nth_element(distances.begin(), mid, distances.end());
  c.median_nn_cm = 100.0 * static_cast<double>(*mid);
  const double n = static_cast<double>(distances.size());
  c.trunc_p2p_10 = 1e4 * p2p10 / n;
  c.trunc_p2p_30 = 1e4 * p2p30 / n;
  c.trunc_p2l_05 = planes ? 1e4 * p2l05 / static_cast<double>(planes) : 0.0;
  c.trunc_p2l_10 = planes ? 1e4 * p2l10 / static_cast<double>(planes) : 0.0;
  return c;
}

// pose * exp of a small body motion in z, roll, pitch.
Pose nudged(const Pose& pose, double dz_m, double droll_deg, double dpitch_deg) {
  Pose d = Pose::Identity();
  d.linear() = (Eigen::AngleAxisd(droll_deg * kDeg, Eigen::Vector3d::UnitX()) *
                Eigen::AngleAxisd(dpitch_deg * kDeg, Eigen::Vector3d::UnitY()))
                   .toRotationMatrix();
  Pose out = pose * d;
  out.translation().z() += dz_m;
  return out;
}

// Pose at fraction s of the way from a to b (s outside [0, 1] extrapolates).
Pose between(const Pose& a, const Pose& b, double s) {
  const Pose step = a.inverse() * b;
  return waymark::odometry::normalized(a * waymark::odometry::scale_motion(step, s));
}

// Per cost, the best grid point.
Json grid_json(const Target& target, const std::vector<Eigen::Vector3f>& source, const Pose& centre,
               const Pose& relative, const Pose& second) {
  struct Best {
    double value = 1e300;
    Pose pose;
  };
  std::vector<Best> best(5);
  for (int iz = -6; iz <= 6; ++iz) {
    for (int ir = -3; ir <= 3; ++ir) {
      for (int ip = -3; ip <= 3; ++ip) {
        const Pose p = nudged(centre, 0.005 * iz, 0.05 * ir, 0.05 * ip);
        const Costs c = evaluate(target, source, p);
        const double values[5] = {c.median_nn_cm, c.trunc_p2p_10, c.trunc_p2p_30, c.trunc_p2l_05,
                                  c.trunc_p2l_10};
        for (int k = 0; k < 5; ++k) {
          if (values[k] < best[static_cast<std::size_t>(k)].value)
            best[static_cast<std::size_t>(k)] = {values[k], p};
        }
      }
    }
  }
  const char* names[5] = {"median_nn_cm", "trunc_p2p_10cm", "trunc_p2p_30cm", "trunc_p2plane_5cm",
                          "trunc_p2plane_10cm"};
  Json j;
  j["grid"] = "z +-3 cm step 0.5, roll/pitch +-0.15 deg step 0.05, about the centre";
  for (int k = 0; k < 5; ++k) {
    Json b = against_references(best[static_cast<std::size_t>(k)].pose, relative, second);
    b["value"] = best[static_cast<std::size_t>(k)].value;
    j[names[k]] = b;
  }
  return j;
}

enum class Metric { kPointToPoint, kPointToPlane };

// Full-resolution IRLS Gauss-Newton (Geman-McClure, scale k) from `start`,
// partners searched again every iteration.
Pose minimise(const Target& target, const std::vector<Eigen::Vector3f>& source, Pose pose,
              Metric metric, double k, int& iterations) {
  iterations = 0;
  for (int it = 0; it < 60; ++it) {
    Eigen::Matrix<double, 6, 6> H = Eigen::Matrix<double, 6, 6>::Zero();
    Vector6d g = Vector6d::Zero();
    const Eigen::Matrix3f R = pose.linear().cast<float>();
    const Eigen::Vector3f t = pose.translation().cast<float>();
    for (const auto& p : source) {
      const Eigen::Vector3f qf = R * p + t;
      int index = 0;
      float d2 = 0.0f;
      if (!target.nearest(qf, index, d2) || d2 > 1.0f) continue;
      const Eigen::Vector3d q = qf.cast<double>();
      const Eigen::Vector3d m = target.point(index).cast<double>();
      // Left perturbation about the origin: q' = exp(w) q + v.
      if (metric == Metric::kPointToPoint) {
        const Eigen::Vector3d r = q - m;
        const double s = k * k / (k * k + r.squaredNorm());
        const double w = s * s;
        Eigen::Matrix<double, 3, 6> J;
        J.leftCols<3>() = Eigen::Matrix3d::Identity();
        J.rightCols<3>() = -waymark::odometry::skew(q);
        H.noalias() += w * J.transpose() * J;
        g.noalias() += w * J.transpose() * r;
      } else {
        const Eigen::Vector3f& nf = target.normals[static_cast<std::size_t>(index)];
        if (nf.isZero()) continue;
        const Eigen::Vector3d n = nf.cast<double>();
        const double r = n.dot(q - m);
        const double s = k * k / (k * k + r * r);
        const double w = s * s;
        Vector6d J;
        J.head<3>() = n;
        J.tail<3>() = q.cross(n);
        H.noalias() += w * J * J.transpose();
        g.noalias() += (w * r) * J;
      }
    }
    const Vector6d delta = H.ldlt().solve(-g);
    Pose step = Pose::Identity();
    step.linear() = waymark::odometry::so3_exp(delta.tail<3>());
    step.translation() = delta.head<3>();
    pose = waymark::odometry::normalized(step * pose);
    iterations = it + 1;
    if (delta.head<3>().norm() < 1e-5 && delta.tail<3>().norm() < 1e-6) break;
  }
  return pose;
}

// --- KISS-ICP-like point-to-point registration of two scans -------------

using KeyMap = std::unordered_map<waymark::odometry::VoxelKey, std::vector<Eigen::Vector3d>>;

// Voxel coordinates by floor, or by truncation towards zero (cells on
// either side of an axis merge into one twice as wide), as some voxel
// hashes do.
Eigen::Vector3i cell_of(const Eigen::Vector3d& p, double voxel, bool truncate) {
  const Eigen::Vector3d s = p / voxel;
  if (truncate) return s.cast<int>();
  return Eigen::Vector3i(static_cast<int>(std::floor(s.x())), static_cast<int>(std::floor(s.y())),
                         static_cast<int>(std::floor(s.z())));
}

waymark::odometry::VoxelKey key_of(const Eigen::Vector3d& p, double voxel, bool truncate) {
  return waymark::odometry::pack_voxel(cell_of(p, voxel, truncate));
}

// First point per voxel, voxels keyed as cell_of; or, with `centroid`, the
// mean of the voxel's points (on ring-patterned ground the mean lies between
// rings, where no surface point was measured).
std::vector<Eigen::Vector3f> first_per_cell(const std::vector<Eigen::Vector3f>& points,
                                            double voxel, bool truncate, bool centroid = false) {
  std::unordered_map<waymark::odometry::VoxelKey, std::size_t> slot;
  std::vector<Eigen::Vector3f> out;
  std::vector<Eigen::Vector3d> sums;
  std::vector<int> counts;
  for (const auto& p : points) {
    const auto [it, fresh] = slot.emplace(key_of(p.cast<double>(), voxel, truncate), out.size());
    if (fresh) {
      out.push_back(p);
      sums.push_back(p.cast<double>());
      counts.push_back(1);
    } else {
      sums[it->second] += p.cast<double>();
      ++counts[it->second];
    }
  }
  if (centroid) {
    for (std::size_t i = 0; i < out.size(); ++i) out[i] = (sums[i] / counts[i]).cast<float>();
  }
  return out;
}

struct KissResult {
  Pose pose;
  int iterations = 0;
  std::size_t source_points = 0;
};

// Registers `source_scan` onto a map of `target_scan`, from the identity.
KissResult kiss_like(const std::vector<Eigen::Vector3f>& target_scan,
                     const std::vector<Eigen::Vector3f>& source_scan, double voxel,
                     double source_factor, double sigma, bool truncate, bool centroid) {
  KeyMap map;
  for (const auto& p : first_per_cell(target_scan, 0.5 * voxel, truncate, centroid)) {
    auto& cell = map[key_of(p.cast<double>(), voxel, truncate)];
    if (cell.size() < 20) cell.push_back(p.cast<double>());
  }
  const auto frame = first_per_cell(source_scan, 0.5 * voxel, truncate, centroid);
  const auto source = first_per_cell(frame, source_factor * voxel, truncate, centroid);
  const double max_distance = 3.0 * sigma;
  const double k = sigma / 3.0;
  Pose pose = Pose::Identity();
  KissResult result;
  result.source_points = source.size();
  for (int it = 0; it < 500; ++it) {
    Eigen::Matrix<double, 6, 6> H = Eigen::Matrix<double, 6, 6>::Zero();
    Vector6d g = Vector6d::Zero();
    for (const auto& pf : source) {
      const Eigen::Vector3d q = pose * pf.cast<double>();
      const Eigen::Vector3i c = cell_of(q, voxel, truncate);
      double best = max_distance * max_distance;
      const Eigen::Vector3d* partner = nullptr;
      for (int dx = -1; dx <= 1; ++dx)
        for (int dy = -1; dy <= 1; ++dy)
          for (int dz = -1; dz <= 1; ++dz) {
            const auto found =
                map.find(waymark::odometry::pack_voxel(c.x() + dx, c.y() + dy, c.z() + dz));
            if (found == map.end()) continue;
            for (const auto& m : found->second) {
              const double d = (m - q).squaredNorm();
              if (d < best) {
                best = d;
                partner = &m;
              }
            }
          }
      if (!partner) continue;
      const Eigen::Vector3d r = q - *partner;
      const double w = k * k / ((k + r.squaredNorm()) * (k + r.squaredNorm()));
      Eigen::Matrix<double, 3, 6> J;
      J.leftCols<3>() = Eigen::Matrix3d::Identity();
      J.rightCols<3>() = -waymark::odometry::skew(q);
      H.noalias() += w * J.transpose() * J;
      g.noalias() += w * J.transpose() * r;
    }
    const Vector6d delta = H.ldlt().solve(-g);
    Pose step = Pose::Identity();
    step.linear() = waymark::odometry::so3_exp(delta.tail<3>());
    step.translation() = delta.head<3>();
    pose = waymark::odometry::normalized(step * pose);
    result.iterations = it + 1;
    if (delta.norm() < 1e-4) break;
  }
  result.pose = pose;
  return result;
}

// waymark's odometry (spinning profile, HDL-32 range image) on two scans
// keeping only the points `keep` accepts.
Pose waymark_on(const PointCloud& target, const PointCloud& source,
                const std::function<bool(const Eigen::Vector3f&)>& keep, const OdometryConfig& c,
                std::size_t& source_points, Json* details = nullptr) {
  auto filtered = [&](const PointCloud& scan) {
    PointCloud out;
    out.timestamp = scan.timestamp;
    for (const auto& p : scan.xyz)
      if (p.allFinite() && keep(p)) out.xyz.push_back(p);
    return out;
  };
  Odometry odometry(c);
  odometry.register_scan(filtered(target));
  const PointCloud second = filtered(source);
  const auto r = odometry.register_scan(second);
  source_points = r.source_points;
  if (details) {
    // The refinement stage's kernel scale at the end: 3 robust standard
    // deviations of the point-to-plane residuals of the session's source
    // sample (first point per source voxel) against the map, clamped to
    // [min_kernel_scale, sigma / 3] as registration does.
    const OdometryConfig& used = odometry.config();
    waymark::odometry::VoxelIndexTable table;
    std::vector<std::uint32_t> all;
    for (std::uint32_t i = 0; i < second.size(); ++i) {
      const double range = static_cast<double>(second.xyz[i].norm());
      if (range >= used.min_range_m && range <= used.max_range_m) all.push_back(i);
    }
    const auto map_sample = waymark::odometry::voxel_downsample(
        second.xyz, all, static_cast<float>(used.voxel_size_m * used.map_sample_factor), table);
    const auto sample = waymark::odometry::voxel_downsample(
        second.xyz, map_sample, static_cast<float>(used.voxel_size_m * used.source_sample_factor),
        table);
    const float gate = static_cast<float>(r.threshold_m * r.threshold_m);
    std::vector<double> residuals;
    for (const auto i : sample) {
      const Eigen::Vector3f q = (r.pose * second.xyz[i].cast<double>()).cast<float>();
      const auto found = odometry.local_map().nearest(q, gate);
      if (found.index < 0) continue;
      const Eigen::Vector3f d = q - odometry.local_map().point(found.index);
      residuals.push_back(
          std::abs(static_cast<double>(odometry.local_map().normal(found.index).dot(d))));
    }
    std::nth_element(residuals.begin(), residuals.begin() + static_cast<long>(residuals.size() / 2),
                     residuals.end());
    const double sigma = r.threshold_m / 3.0;
    const double mad = residuals.empty() ? 0.0 : 1.4826 * residuals[residuals.size() / 2];
    (*details)["voxel_m"] = used.voxel_size_m;
    (*details)["source_factor"] = used.source_sample_factor;
    (*details)["max_correspondence_m"] = r.threshold_m;
    (*details)["kernel_scale_first_stage_m"] = sigma / 3.0;
    // No refinement stage without a MAD factor: the first stage's kernel stays.
    (*details)["kernel_scale_refined_m"] =
        used.icp.kernel_mad_factor > 0.0
            ? std::clamp(used.icp.kernel_mad_factor * mad, used.icp.min_kernel_scale_m, sigma / 3.0)
            : sigma / 3.0;
    (*details)["residual_robust_sigma_m"] = mad;
    (*details)["iterations"] = r.iterations;
    (*details)["inlier_ratio"] = r.inlier_ratio;
  }
  return r.pose;
}

Eigen::Matrix3f turn_about_z(double deg) {
  return Eigen::AngleAxisf(static_cast<float>(deg * kDeg), Eigen::Vector3f::UnitZ())
      .toRotationMatrix();
}

PointCloud turned(const PointCloud& scan, double deg) {
  PointCloud out = scan;
  const Eigen::Matrix3f R = turn_about_z(deg);
  for (auto& p : out.xyz) p = R * p;
  return out;
}

std::vector<Eigen::Vector3f> turned(const std::vector<Eigen::Vector3f>& points, double deg) {
  const Eigen::Matrix3f R = turn_about_z(deg);
  std::vector<Eigen::Vector3f> out;
  out.reserve(points.size());
  for (const auto& p : points) out.push_back(R * p);
  return out;
}

// A transform found between turned scans, in the scans' own frame.
Pose unturned(const Pose& found, double deg) {
  Pose turn = Pose::Identity();
  turn.linear() = turn_about_z(deg).cast<double>();
  return waymark::odometry::normalized(turn.inverse() * found * turn);
}

// Median and max of the errors over the turns, against both references.
Json turn_summary(const std::vector<Pose>& poses, const Pose& relative, const Pose& second) {
  std::vector<double> t1, r1, t2, r2, z;
  for (const Pose& p : poses) {
    const Json a = error_json(relative, p);
    const Json b = error_json(second, p);
    t1.push_back(a["t_cm"]);
    r1.push_back(a["r_deg"]);
    t2.push_back(b["t_cm"]);
    r2.push_back(b["r_deg"]);
    z.push_back(100.0 * p.translation().z());
  }
  Json j;
  j["vs_relative_t_cm"] = {{"median", median(t1)},
                           {"max", *std::max_element(t1.begin(), t1.end())},
                           {"min", *std::min_element(t1.begin(), t1.end())}};
  j["vs_relative_r_deg"] = {{"median", median(r1)},
                            {"max", *std::max_element(r1.begin(), r1.end())},
                            {"min", *std::min_element(r1.begin(), r1.end())}};
  j["vs_T_target_source_t_cm"] = {{"median", median(t2)},
                                  {"max", *std::max_element(t2.begin(), t2.end())}};
  j["vs_T_target_source_r_deg"] = {{"median", median(r2)},
                                   {"max", *std::max_element(r2.begin(), r2.end())}};
  j["z_cm"] = {{"median", median(z)},
               {"min", *std::min_element(z.begin(), z.end())},
               {"max", *std::max_element(z.begin(), z.end())}};
  Json each = Json::array();
  for (std::size_t k = 0; k < t1.size(); ++k) each.push_back({t1[k], r1[k]});
  j["each_vs_relative_cm_deg"] = each;
  return j;
}

}  // namespace

int main(int argc, char** argv) {
  bool grid = true, minimise_all = true, variants = true;
  int turns = 6;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--skip-grid")
      grid = false;
    else if (a == "--skip-minimize")
      minimise_all = false;
    else if (a == "--skip-variants")
      variants = false;
    else if (a == "--turns" && i + 1 < argc)
      turns = std::max(1, std::atoi(argv[++i]));
    else {
      std::cerr << "usage: bench_odometry_cost [--skip-grid] [--skip-minimize] [--skip-variants] "
                   "[--turns N]\n";
      return a == "--help" ? 0 : 2;
    }
  }
  try {
    const fs::path root = shared_data() / "hdl32-pair";
    if (!fs::exists(root / "relative.txt")) {
      std::cout << Json{{"skipped", "no " + root.string()}}.dump(2) << "\n";
      return 0;
    }
    const PointCloud target_scan = waymark::io::read_cloud((root / "251370668.pcd").string()).cloud;
    const PointCloud source_scan = waymark::io::read_cloud((root / "251371071.pcd").string()).cloud;
    const Pose relative = read_pose(root / "relative.txt");
    const Pose second = read_pose(root / "T_target_source.txt");

    OdometryConfig config = OdometryConfig::spinning();
    config.range_image.rows = 32;
    config.range_image.cols = 2048;
    std::size_t ours_points = 0;
    const auto everything = [](const Eigen::Vector3f&) { return true; };
    const Pose ours = waymark_on(target_scan, source_scan, everything, config, ours_points);

    const auto target_points = cropped(target_scan, 1.0f, 100.0f);
    const auto source_points = cropped(source_scan, 1.0f, 100.0f);
    double t = thread_cpu_ms();
    const Target target(target_points);
    Json out;
    out["data"] = "hdl32-pair: source 251371071 onto target 251370668, full resolution, 1-100 m";
    out["points"] = {{"target", target_points.size()}, {"source", source_points.size()}};
    out["target_index_cpu_ms"] = thread_cpu_ms() - t;

    const std::vector<std::pair<std::string, Pose>> poses = {
        {"waymark", ours}, {"relative", relative}, {"T_target_source", second}};
    Json at;
    for (const auto& [name, p] : poses) {
      Json j = against_references(p, relative, second);
      j["costs"] = costs_json(evaluate(target, source_points, p));
      at[name] = j;
    }
    out["at_poses"] = at;

    Json line = Json::array();
    for (int k = -5; k <= 15; ++k) {
      const double s = 0.1 * k;  // 0 = waymark, 1 = relative.txt
      Json j;
      j["s"] = s;
      j["costs"] = costs_json(evaluate(target, source_points, between(ours, relative, s)));
      line.push_back(j);
    }
    out["line_waymark_to_relative"] = line;

    Json z_line = Json::array();
    for (int k = -8; k <= 8; ++k) {
      Json j;
      j["dz_cm"] = 0.5 * k;
      j["costs"] = costs_json(evaluate(target, source_points, nudged(ours, 0.005 * k, 0, 0)));
      z_line.push_back(j);
    }
    out["z_about_waymark"] = z_line;

    if (grid) {
      out["grid_about_waymark"] = grid_json(target, source_points, ours, relative, second);
      out["grid_about_relative"] = grid_json(target, source_points, relative, relative, second);
    }

    if (minimise_all) {
      Json m;
      const std::vector<std::tuple<std::string, Metric, double>> costs = {
          {"p2p_gm_5cm", Metric::kPointToPoint, 0.05},
          {"p2p_gm_20cm", Metric::kPointToPoint, 0.2},
          {"p2plane_gm_2cm", Metric::kPointToPlane, 0.02},
          {"p2plane_gm_10cm", Metric::kPointToPlane, 0.1}};
      for (const auto& [name, metric, k] : costs) {
        Json per;
        for (const auto& [start_name, start] : poses) {
          int iterations = 0;
          const Pose p = minimise(target, source_points, start, metric, k, iterations);
          Json j = against_references(p, relative, second);
          j["iterations"] = iterations;
          j["median_nn_cm"] = evaluate(target, source_points, p).median_nn_cm;
          per["from_" + start_name] = j;
        }
        m[name] = per;
      }
      out["full_resolution_minima"] = m;

      // The same point-to-plane minimum with the odometry's range-image
      // normals (edge-aware links) of every target point instead of PCA.
      Target image_target(target_points);
      waymark::odometry::RangeImage image;
      std::vector<std::uint32_t> all(target_points.size());
      for (std::uint32_t i = 0; i < all.size(); ++i) all[i] = i;
      image.build(target_points, all, config.range_image);
      waymark::odometry::range_image_normals(image, target_points, all, config.range_normals,
                                             image_target.normals);
      std::size_t with_normal = 0;
      for (const auto& n : image_target.normals) with_normal += n.isZero() ? 0 : 1;
      Json per;
      per["target_points_with_normal"] = with_normal;
      for (const double k : {0.02, 0.1}) {
        int iterations = 0;
        const Pose p =
            minimise(image_target, source_points, ours, Metric::kPointToPlane, k, iterations);
        Json j = against_references(p, relative, second);
        j["iterations"] = iterations;
        per["p2plane_gm_" + std::to_string(static_cast<int>(100 * k)) + "cm_from_waymark"] = j;
      }
      out["full_resolution_minima_range_image_normals"] = per;
    }

    if (variants) {
      // Ground: the lowest dense layer. The sensor height is read from the
      // scan (the 5th percentile of z within 5-30 m), not assumed.
      std::vector<float> zs;
      for (const auto& p : target_points) {
        const float r = p.head<2>().norm();
        if (r > 5.0f && r < 30.0f) zs.push_back(p.z());
      }
      std::nth_element(zs.begin(), zs.begin() + static_cast<long>(zs.size() / 20), zs.end());
      const float ground_z = zs[zs.size() / 20];
      out["ground_z_m"] = ground_z;
      const float cut = ground_z + 0.3f;
      const std::vector<std::pair<std::string, std::function<bool(const Eigen::Vector3f&)>>> parts =
          {{"all", everything},
           {"ground_only", [cut](const Eigen::Vector3f& p) { return p.z() < cut; }},
           {"no_ground", [cut](const Eigen::Vector3f& p) { return p.z() >= cut; }},
           {"range_below_10m", [](const Eigen::Vector3f& p) { return p.norm() < 10.0f; }},
           {"range_10_30m",
            [](const Eigen::Vector3f& p) { return p.norm() >= 10.0f && p.norm() < 30.0f; }},
           {"range_above_30m", [](const Eigen::Vector3f& p) { return p.norm() >= 30.0f; }},
           {"range_below_30m", [](const Eigen::Vector3f& p) { return p.norm() < 30.0f; }}};
      Json v;
      for (const auto& [name, keep] : parts) {
        std::size_t n = 0;
        const Pose p = waymark_on(target_scan, source_scan, keep, config, n);
        Json j = against_references(p, relative, second);
        j["source_points"] = n;
        v[name] = j;
      }
      out["waymark_on_parts"] = v;

      Json kiss;
      const std::vector<std::tuple<std::string, double, double, bool, bool>> kiss_runs = {
          {"kiss_like_voxel1_src1.5", 1.0, 1.5, false, false},
          {"kiss_like_voxel1_src1.5_truncated_keys", 1.0, 1.5, true, false},
          {"kiss_like_voxel1_src1.5_centroids", 1.0, 1.5, false, true},
          {"kiss_like_voxel1_src0.5", 1.0, 0.5, false, false},
          {"kiss_like_voxel0.5_src1.5", 0.5, 1.5, false, false},
          {"kiss_like_voxel0.5_src1.5_centroids", 0.5, 1.5, false, true}};
      const auto target_all = cropped(target_scan, 0.0f, 100.0f);
      const auto source_all = cropped(source_scan, 0.0f, 100.0f);
      for (const auto& [name, voxel, factor, truncate, centroid] : kiss_runs) {
        std::vector<Pose> found;
        std::vector<double> cpu;
        Json first;
        for (int k = 0; k < turns; ++k) {
          const double deg = 90.0 * k / turns;
          t = thread_cpu_ms();
          const KissResult r = kiss_like(turned(target_all, deg), turned(source_all, deg), voxel,
                                         factor, 2.0, truncate, centroid);
          cpu.push_back(thread_cpu_ms() - t);
          found.push_back(unturned(r.pose, deg));
          if (k == 0) {
            first = against_references(found.back(), relative, second);
            first["iterations"] = r.iterations;
            first["source_points"] = r.source_points;
          }
        }
        Json j;
        j["untouched_grid"] = first;
        j["cpu_ms_median"] = median(cpu);
        j["over_turns"] = turn_summary(found, relative, second);
        kiss[name] = j;
      }
      out["kiss_like_point_to_point"] = kiss;

      // waymark over the same turns, and with its settings varied.
      const std::vector<std::pair<std::string, std::function<void(OdometryConfig&)>>> settings = {
          {"default", [](OdometryConfig&) {}},
          {"knn_pca_normals",
           [](OdometryConfig& c) { c.normals = waymark::odometry::NormalMethod::kKnn; }},
          {"kernel_fixed_sigma_over_3", [](OdometryConfig& c) { c.icp.kernel_mad_factor = 0.0; }},
          {"min_kernel_10cm", [](OdometryConfig& c) { c.icp.min_kernel_scale_m = 0.1; }},
          {"kernel_mad_2", [](OdometryConfig& c) { c.icp.kernel_mad_factor = 2.0; }},
          {"kernel_mad_1.5", [](OdometryConfig& c) { c.icp.kernel_mad_factor = 1.5; }},
          {"initial_threshold_0.5m", [](OdometryConfig& c) { c.initial_threshold_m = 0.5; }},
          {"source_at_1.5_voxel_1m",
           [](OdometryConfig& c) {
             c.min_source_points = 0;
             c.source_sample_factor = 1.5;
           }},
          {"voxel_0.3m", [](OdometryConfig& c) {
             c.min_source_points = 0;
             c.voxel_size_m = 0.3;
             c.source_sample_factor = 0.5;
           }}};
      Json w;
      for (const auto& [name, change] : settings) {
        OdometryConfig c = config;
        change(c);
        std::vector<Pose> found;
        Json first;
        for (int k = 0; k < turns; ++k) {
          const double deg = 90.0 * k / turns;
          std::size_t n = 0;
          Json details;
          const Pose p = waymark_on(turned(target_scan, deg), turned(source_scan, deg), everything,
                                    c, n, k == 0 ? &details : nullptr);
          found.push_back(unturned(p, deg));
          if (k == 0) {
            first = against_references(found.back(), relative, second);
            first["source_points"] = n;
            first["session"] = details;
          }
        }
        Json j;
        j["untouched_grid"] = first;
        j["over_turns"] = turn_summary(found, relative, second);
        w[name] = j;
      }
      out["waymark_settings_over_turns"] = w;
    }
    std::cout << out.dump(2) << "\n";
  } catch (const std::exception& e) {
    std::cerr << "bench_odometry_cost: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
