#include "registration/alignment.hpp"

#include <Eigen/Eigenvalues>
#include <cmath>

#include "common/point_fit.hpp"

namespace waymark::registration {

namespace {

struct Match {
  Eigen::Vector3f position;  // transformed source sample
  Eigen::Vector3f target_normal;
  bool has_target_normal;
};

// Eigenvalue ratio of sum J J^T, J = [(q - c)/L x n, n] over matches with a
// target normal: lever arms are centred and scaled so rotation and translation
// constraints are comparable.
double constraint_ratio(const std::vector<Match>& matches) {
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  std::size_t count = 0;
  for (const Match& m : matches) {
    if (!m.has_target_normal) continue;
    centre += m.position.cast<double>();
    ++count;
  }
  if (count < 6) return 0.0;
  centre /= static_cast<double>(count);
  double spread_sq = 0.0;
  for (const Match& m : matches) {
    if (m.has_target_normal) spread_sq += (m.position.cast<double>() - centre).squaredNorm();
  }
  const double spread = std::sqrt(spread_sq / static_cast<double>(count));
  if (!(spread > 0.0)) return 0.0;
  Eigen::Matrix<double, 6, 6> information = Eigen::Matrix<double, 6, 6>::Zero();
  for (const Match& m : matches) {
    if (!m.has_target_normal) continue;
    const Eigen::Vector3d n = m.target_normal.cast<double>();
    Eigen::Matrix<double, 6, 1> j;
    j.head<3>() = ((m.position.cast<double>() - centre) / spread).cross(n);
    j.tail<3>() = n;
    information.noalias() += j * j.transpose();
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 6, 6>> solver(information,
                                                                          Eigen::EigenvaluesOnly);
  const auto& values = solver.eigenvalues();
  return values(5) > 0.0 ? std::max(0.0, values(0)) / values(5) : 0.0;
}

}  // namespace

AlignmentQuality check_alignment(const PointGrid& source, const std::vector<std::uint32_t>& samples,
                                 const PointGrid& target, const Eigen::Matrix4d& transform,
                                 const AlignmentCheckOptions& options) {
  AlignmentQuality quality;
  quality.samples = samples.size();
  if (samples.empty() || target.empty()) return quality;
  const Eigen::Matrix3f rotation = transform.topLeftCorner<3, 3>().cast<float>();
  const Eigen::Vector3f translation = transform.topRightCorner<3, 1>().cast<float>();

  // Source normals in the target frame, and their dominant direction.
  std::vector<Eigen::Vector3f> normals(samples.size(), Eigen::Vector3f::Zero());
  std::vector<bool> has_normal(samples.size(), false);
  Eigen::Matrix3f scatter = Eigen::Matrix3f::Zero();
  for (std::size_t k = 0; k < samples.size(); ++k) {
    Eigen::Vector3f n;
    if (!source.normal(samples[k], n)) continue;
    normals[k] = rotation * n;
    has_normal[k] = true;
    scatter.noalias() += normals[k] * normals[k].transpose();
  }
  const Eigen::Vector3f dominant = principal_axes(scatter).major();

  // Structure normals, projected off the dominant direction, split between
  // their two principal horizontal axes (a street: walls along it, and poles,
  // trunks and cross walls facing along it).
  Eigen::Matrix3f horizontal = Eigen::Matrix3f::Zero();
  std::vector<Eigen::Vector3f> flat(samples.size(), Eigen::Vector3f::Zero());
  for (std::size_t k = 0; k < samples.size(); ++k) {
    if (!has_normal[k] || std::fabs(normals[k].dot(dominant)) >= options.structure_cos) continue;
    flat[k] = (normals[k] - normals[k].dot(dominant) * dominant).normalized();
    horizontal.noalias() += flat[k] * flat[k].transpose();
  }
  const Eigen::Vector3f axis = principal_axes(horizontal).major();
  std::size_t axis_samples[2] = {0, 0};
  std::size_t axis_inliers[2] = {0, 0};

  std::vector<Match> matches;
  matches.reserve(samples.size());
  double sum_sq = 0.0;
  for (std::size_t k = 0; k < samples.size(); ++k) {
    const bool structure = !flat[k].isZero();
    const int side = std::fabs(flat[k].dot(axis)) >= std::sqrt(0.5f) ? 0 : 1;
    quality.structure_samples += structure;
    if (structure) ++axis_samples[side];
    const Eigen::Vector3f q = rotation * source.point(samples[k]) + translation;
    float d_sq = 0.0f;
    const int j = target.nearest(q, options.inlier_distance_m, &d_sq);
    if (j < 0) continue;
    Eigen::Vector3f target_normal;
    const bool has_target_normal = target.normal(static_cast<std::size_t>(j), target_normal);
    if (has_normal[k] && has_target_normal &&
        std::fabs(normals[k].dot(target_normal)) < options.normal_agreement_cos) {
      continue;
    }
    ++quality.inliers;
    quality.structure_inliers += structure;
    if (structure) ++axis_inliers[side];
    sum_sq += static_cast<double>(d_sq);
    matches.push_back({q, target_normal, has_target_normal});
  }
  quality.overlap = static_cast<double>(quality.inliers) / static_cast<double>(quality.samples);
  const auto ratio = [](std::size_t a, std::size_t b) {
    return b == 0 ? 0.0 : static_cast<double>(a) / static_cast<double>(b);
  };
  quality.axis_samples[0] = axis_samples[0];
  quality.axis_samples[1] = axis_samples[1];
  quality.axis_fitness[0] = ratio(axis_inliers[0], axis_samples[0]);
  quality.axis_fitness[1] = ratio(axis_inliers[1], axis_samples[1]);
  quality.fitness = std::min(quality.axis_fitness[0], quality.axis_fitness[1]);
  quality.rmse_m = quality.inliers ? std::sqrt(sum_sq / static_cast<double>(quality.inliers)) : 0.0;
  quality.constraint = constraint_ratio(matches);
  return quality;
}

}  // namespace waymark::registration
