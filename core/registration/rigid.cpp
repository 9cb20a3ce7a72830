#include "registration/rigid.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <random>

#include "common/point_fit.hpp"
#include "common/ransac.hpp"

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

// 3-point samples solved by Kabsch; the most inliers, then the lowest
// truncated squared error (MSAC), wins.
class RigidProblem {
 public:
  struct Score {
    std::size_t inliers = 0;
    double cost = 0.0;
    bool better_than(const Score& other) const {
      return inliers > other.inliers ||
             (inliers == other.inliers && inliers > 0 && cost < other.cost);
    }
  };

  RigidProblem(const std::vector<Eigen::Vector3f>& source,
               const std::vector<Eigen::Vector3f>& target, const RansacOptions& options)
      : source_(source),
        target_(target),
        n_(std::min(source.size(), target.size())),
        threshold_sq_(options.inlier_threshold_m * options.inlier_threshold_m),
        min_spread_(2.0 * options.inlier_threshold_m),
        length_tolerance_(options.length_tolerance_m) {}

  // A rigid motion keeps the lengths between the sample's points, which must
  // be spread enough to fix a rotation.
  bool consistent(const std::uint32_t* sample, int k) const {
    for (int a = 0; a < k; ++a) {
      const int b = (a + 1) % k;
      const double ls = (source_[sample[a]] - source_[sample[b]]).norm();
      const double lt = (target_[sample[a]] - target_[sample[b]]).norm();
      if (!(ls >= min_spread_ && std::fabs(ls - lt) <= length_tolerance_)) return false;
    }
    return true;
  }

  bool solve(const std::uint32_t* sample, int k, Eigen::Matrix4d& model) const {
    return solve_rigid(source_, target_, sample, static_cast<std::size_t>(k), model);
  }

  Score score(const Eigen::Matrix4d& model) const {
    Score s;
    for (std::size_t i = 0; i < n_; ++i) {
      const double r = squared_residual(model, source_[i], target_[i]);
      s.inliers += r < threshold_sq_;
      s.cost += std::min(r, threshold_sq_);
    }
    return s;
  }

  bool improve(Eigen::Matrix4d&, Score&, const Score&) const { return true; }

 private:
  const std::vector<Eigen::Vector3f>& source_;
  const std::vector<Eigen::Vector3f>& target_;
  std::size_t n_;
  double threshold_sq_, min_spread_, length_tolerance_;
};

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
  RigidProblem problem(source, target, options);
  ransac::UniformSampler<std::mt19937, std::uint32_t> sampler(n, options.seed);
  ransac::Termination termination;
  termination.max_iterations = options.max_iterations;
  termination.confidence = options.confidence;
  termination.sample_size = 3;
  const auto consensus = ransac::run<Eigen::Matrix4d, RigidProblem::Score, decltype(sampler),
                                     RigidProblem, std::uint32_t>(sampler, problem, termination, n);
  result.iterations = consensus.iterations;
  if (consensus.found) result.transform = consensus.model;
  if (consensus.score.inliers < 3) return result;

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
