#include "registration/rigid.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <random>

#include "common/point_fit.hpp"

namespace waymark::registration {

namespace {

// Kabsch over indices[0..count) (or over 0..count when indices is null).
bool solve_rigid(const std::vector<Eigen::Vector3f>& source,
                 const std::vector<Eigen::Vector3f>& target, const std::uint32_t* indices,
                 std::size_t count, Eigen::Matrix4d& transform) {
  const std::size_t n = std::min(source.size(), target.size());
  PointFit fit;
  for (std::size_t k = 0; k < count; ++k) {
    const std::size_t i = indices ? indices[k] : k;
    if (i < n) fit.add(source[i].cast<double>(), target[i].cast<double>());
  }
  Eigen::Matrix3d rotation;
  Eigen::Vector3d translation;
  if (!fit.rigid(rotation, translation)) return false;
  transform.setIdentity();
  transform.topLeftCorner<3, 3>() = rotation;
  transform.topRightCorner<3, 1>() = translation;
  return true;
}

double squared_residual(const Eigen::Matrix4d& t, const Eigen::Vector3f& s,
                        const Eigen::Vector3f& q) {
  const Eigen::Vector3d p = t.topLeftCorner<3, 3>() * s.cast<double>() + t.topRightCorner<3, 1>();
  return (p - q.cast<double>()).squaredNorm();
}

}  // namespace

bool kabsch(const std::vector<Eigen::Vector3f>& source, const std::vector<Eigen::Vector3f>& target,
            const std::vector<std::uint32_t>* subset, Eigen::Matrix4d& transform) {
  if (subset) return solve_rigid(source, target, subset->data(), subset->size(), transform);
  return solve_rigid(source, target, nullptr, std::min(source.size(), target.size()), transform);
}

std::vector<std::uint32_t> inliers_of(const std::vector<Eigen::Vector3f>& source,
                                      const std::vector<Eigen::Vector3f>& target,
                                      const Eigen::Matrix4d& transform, double threshold) {
  std::vector<std::uint32_t> inliers;
  const double limit = threshold * threshold;
  const std::size_t n = std::min(source.size(), target.size());
  for (std::size_t i = 0; i < n; ++i) {
    if (squared_residual(transform, source[i], target[i]) < limit) {
      inliers.push_back(static_cast<std::uint32_t>(i));
    }
  }
  return inliers;
}

RansacResult ransac_rigid(const std::vector<Eigen::Vector3f>& source,
                          const std::vector<Eigen::Vector3f>& target,
                          const RansacOptions& options) {
  RansacResult result;
  const std::size_t n = std::min(source.size(), target.size());
  if (n < 3) return result;
  std::mt19937 rng(options.seed);
  std::uniform_int_distribution<std::uint32_t> pick(0, static_cast<std::uint32_t>(n - 1));
  const double threshold_sq = options.inlier_threshold_m * options.inlier_threshold_m;
  const double min_spread = 2.0 * options.inlier_threshold_m;

  std::size_t best_count = 0;
  double best_cost = 0.0;
  Eigen::Matrix4d hypothesis;
  int needed = options.max_iterations;
  int iteration = 0;
  for (; iteration < needed && iteration < options.max_iterations; ++iteration) {
    std::uint32_t sample[3] = {pick(rng), pick(rng), pick(rng)};
    if (sample[0] == sample[1] || sample[1] == sample[2] || sample[0] == sample[2]) continue;
    bool consistent = true;
    for (int a = 0; a < 3 && consistent; ++a) {
      const int b = (a + 1) % 3;
      const double ls = (source[sample[a]] - source[sample[b]]).norm();
      const double lt = (target[sample[a]] - target[sample[b]]).norm();
      consistent = ls >= min_spread && std::fabs(ls - lt) <= options.length_tolerance_m;
    }
    if (!consistent || !solve_rigid(source, target, sample, 3, hypothesis)) continue;
    std::size_t count = 0;
    double cost = 0.0;
    for (std::size_t i = 0; i < n; ++i) {
      const double r = squared_residual(hypothesis, source[i], target[i]);
      count += r < threshold_sq;
      cost += std::min(r, threshold_sq);
    }
    if (count > best_count || (count == best_count && count > 0 && cost < best_cost)) {
      best_count = count;
      best_cost = cost;
      result.transform = hypothesis;
      const double inlier_ratio = static_cast<double>(count) / static_cast<double>(n);
      const double all_inlier = std::pow(inlier_ratio, 3.0);
      if (all_inlier > 1.0 - 1e-12) {
        needed = iteration + 1;
      } else if (all_inlier > 0.0) {
        const double k = std::log(1.0 - options.confidence) / std::log(1.0 - all_inlier);
        needed = static_cast<int>(std::min<double>(options.max_iterations, std::ceil(k)));
      }
    }
  }
  result.iterations = iteration;
  if (best_count < 3) return result;

  // Re-fit on the inliers while that gains inliers (at most a few rounds).
  result.inliers = inliers_of(source, target, result.transform, options.inlier_threshold_m);
  for (int round = 0; round < 5; ++round) {
    Eigen::Matrix4d refit = result.transform;
    if (!kabsch(source, target, &result.inliers, refit)) break;
    std::vector<std::uint32_t> next = inliers_of(source, target, refit, options.inlier_threshold_m);
    if (next.size() < result.inliers.size()) break;
    const bool stable = next == result.inliers;
    result.transform = refit;
    result.inliers = std::move(next);
    if (stable) break;
  }
  result.found = result.inliers.size() >= 3;
  return result;
}

}  // namespace waymark::registration
