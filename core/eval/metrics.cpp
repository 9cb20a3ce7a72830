#include "eval/metrics.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "common/point_fit.hpp"

namespace waymark::eval {

namespace {

// The devkit's acos((trace - 1) / 2), computed with atan2 so small angles
// keep their precision.
double rotation_angle(const Pose& t) {
  const Eigen::Matrix3d& r = t.linear();
  const double s =
      0.5 * Eigen::Vector3d(r(2, 1) - r(1, 2), r(0, 2) - r(2, 0), r(1, 0) - r(0, 1)).norm();
  const double c = 0.5 * (r.trace() - 1.0);
  return std::atan2(s, c);
}

std::vector<double> path_distances(const std::vector<Pose>& poses) {
  std::vector<double> d(poses.size(), 0.0);
  for (std::size_t i = 1; i < poses.size(); ++i) {
    d[i] = d[i - 1] + (poses[i].translation() - poses[i - 1].translation()).norm();
  }
  return d;
}

}  // namespace

std::vector<double> kitti_segment_lengths() {
  return {100, 200, 300, 400, 500, 600, 700, 800};
}

KittiError kitti_relative_error(const std::vector<Pose>& gt, const std::vector<Pose>& est,
                                const std::vector<double>& lengths_m, std::size_t step) {
  KittiError result;
  result.lengths_m = lengths_m;
  const std::size_t n = std::min(gt.size(), est.size());
  if (n < 2) return result;
  const std::vector<double> dist = path_distances(gt);
  step = std::max<std::size_t>(step, 1);
  double t_sum = 0.0;
  double r_sum = 0.0;
  for (std::size_t first = 0; first < n; first += step) {
    for (const double length : lengths_m) {
      if (!(length > 0.0)) continue;
      // The first frame at least `length` further along the path.
      const auto it = std::lower_bound(dist.begin() + static_cast<long>(first),
                                       dist.begin() + static_cast<long>(n), dist[first] + length);
      if (it == dist.begin() + static_cast<long>(n)) continue;
      const auto last = static_cast<std::size_t>(it - dist.begin());
      const Pose gt_delta = gt[first].inverse() * gt[last];
      const Pose est_delta = est[first].inverse() * est[last];
      const Pose error = est_delta.inverse() * gt_delta;
      t_sum += error.translation().norm() / length;
      r_sum += rotation_angle(error) / length;
      ++result.segments;
    }
  }
  if (result.segments == 0) return result;
  const auto count = static_cast<double>(result.segments);
  result.t_rel_pct = 100.0 * t_sum / count;
  result.r_rel_deg_per_100m = (r_sum / count) * 180.0 / std::numbers::pi * 100.0;
  return result;
}

Pose align_rigid(const std::vector<Eigen::Vector3d>& src, const std::vector<Eigen::Vector3d>& dst) {
  Pose t = Pose::Identity();
  const std::size_t n = std::min(src.size(), dst.size());
  if (n == 0) return t;
  PointFit fit;
  Eigen::Vector3d shift = Eigen::Vector3d::Zero();
  for (std::size_t i = 0; i < n; ++i) {
    fit.add(src[i], dst[i]);
    shift += dst[i] - src[i];
  }
  Eigen::Matrix3d rotation;
  Eigen::Vector3d translation;
  if (fit.rigid(rotation, translation)) {
    t.linear() = rotation;
    t.translation() = translation;
  } else {
    // Too few or collinear positions fix no rotation: align the centroids.
    t.translation() = shift / static_cast<double>(n);
  }
  return t;
}

AbsoluteError absolute_trajectory_error(const std::vector<Pose>& gt, const std::vector<Pose>& est) {
  AbsoluteError result;
  const std::size_t n = std::min(gt.size(), est.size());
  if (n == 0) return result;
  std::vector<Eigen::Vector3d> src;
  std::vector<Eigen::Vector3d> dst;
  for (std::size_t i = 0; i < n; ++i) {
    src.emplace_back(est[i].translation());
    dst.emplace_back(gt[i].translation());
  }
  result.alignment = align_rigid(src, dst);
  double sum = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    const double e = (result.alignment * src[i] - dst[i]).norm();
    sum += e * e;
    result.max_m = std::max(result.max_m, e);
  }
  result.rmse_m = std::sqrt(sum / static_cast<double>(n));
  return result;
}

RelativePoseError relative_pose_error(const std::vector<Pose>& gt, const std::vector<Pose>& est,
                                      std::size_t delta) {
  RelativePoseError result;
  const std::size_t n = std::min(gt.size(), est.size());
  delta = std::max<std::size_t>(delta, 1);
  double t_sum = 0.0;
  double r_sum = 0.0;
  for (std::size_t i = 0; i + delta < n; ++i) {
    const Pose gt_delta = gt[i].inverse() * gt[i + delta];
    const Pose est_delta = est[i].inverse() * est[i + delta];
    const Pose error = gt_delta.inverse() * est_delta;
    t_sum += error.translation().squaredNorm();
    const double angle = rotation_angle(error) * 180.0 / std::numbers::pi;
    r_sum += angle * angle;
    ++result.pairs;
  }
  if (result.pairs == 0) return result;
  result.trans_rmse_m = std::sqrt(t_sum / static_cast<double>(result.pairs));
  result.rot_rmse_deg = std::sqrt(r_sum / static_cast<double>(result.pairs));
  return result;
}

std::vector<std::pair<std::size_t, std::size_t>> associate_by_time(const Trajectory& gt,
                                                                   const Trajectory& est,
                                                                   double max_dt_s) {
  std::vector<std::pair<std::size_t, std::size_t>> pairs;
  if (gt.stamps.empty()) return pairs;
  for (std::size_t j = 0; j < est.stamps.size(); ++j) {
    const double t = est.stamps[j];
    const auto it = std::lower_bound(gt.stamps.begin(), gt.stamps.end(), t);
    std::size_t best = gt.stamps.size();
    double best_dt = max_dt_s;
    for (auto candidate : {it, it == gt.stamps.begin() ? it : it - 1}) {
      if (candidate == gt.stamps.end()) continue;
      const double dt = std::abs(*candidate - t);
      if (dt <= best_dt) {
        best_dt = dt;
        best = static_cast<std::size_t>(candidate - gt.stamps.begin());
      }
    }
    if (best < gt.stamps.size()) pairs.emplace_back(best, j);
  }
  return pairs;
}

}  // namespace waymark::eval
