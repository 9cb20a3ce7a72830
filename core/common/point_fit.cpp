#include "common/point_fit.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>

namespace waymark {

void PointFit::add(const Eigen::Vector3d& source, const Eigen::Vector3d& target, double weight) {
  if (!(weight > 0.0)) return;
  if (count_ == 0) {
    origin_source_ = source;
    origin_target_ = target;
  }
  const Eigen::Vector3d s = source - origin_source_;
  const Eigen::Vector3d t = target - origin_target_;
  ++count_;
  weight_ += weight;
  sum_source_ += weight * s;
  sum_target_ += weight * t;
  sum_cross_ += weight * t * s.transpose();
  sum_source_square_ += weight * s.squaredNorm();
}

std::optional<PointFit::Moments> PointFit::moments() const {
  if (count_ < 3 || !(weight_ > 0.0)) return std::nullopt;
  Moments m;
  m.mean_source = sum_source_ / weight_;
  m.mean_target = sum_target_ / weight_;
  m.cross = sum_cross_ / weight_ - m.mean_target * m.mean_source.transpose();
  m.source_spread = sum_source_square_ / weight_ - m.mean_source.squaredNorm();
  return m;
}

namespace {

struct BestRotation {
  Eigen::Matrix3d rotation;
  double trace;  // trace(rotation^T cross): the scale's numerator
};

// The proper rotation closest to `cross` (target x source^T); none when the
// points are collinear (the rotation about their line is free).
std::optional<BestRotation> best_rotation(const Eigen::Matrix3d& cross) {
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(cross, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Eigen::Matrix3d u = svd.matrixU();
  const Eigen::Matrix3d v = svd.matrixV();
  Eigen::Matrix3d sign = Eigen::Matrix3d::Identity();
  if (u.determinant() * v.determinant() < 0.0) sign(2, 2) = -1.0;
  BestRotation best;
  best.rotation = u * sign * v.transpose();
  // The singular values from U^T cross V, not from the SVD's own vector.
  const Eigen::Matrix3d diagonal = u.transpose() * cross * v;
  if (!(std::abs(diagonal(1, 1)) > 1e-9 * std::max(std::abs(diagonal(0, 0)), 1e-300))) {
    return std::nullopt;
  }
  best.trace = (sign * diagonal).trace();
  return best;
}

}  // namespace

bool PointFit::rigid(Eigen::Matrix3d& rotation, Eigen::Vector3d& translation) const {
  const std::optional<Moments> m = moments();
  if (!m) return false;
  const std::optional<BestRotation> best = best_rotation(m->cross);
  if (!best) return false;
  rotation = best->rotation;
  translation = origin_target_ + m->mean_target - rotation * (origin_source_ + m->mean_source);
  return true;
}

bool PointFit::similarity(Similarity& out) const {
  const std::optional<Moments> m = moments();
  if (!m || !(m->source_spread > 0.0)) return false;
  const std::optional<BestRotation> best = best_rotation(m->cross);
  if (!best) return false;
  const double scale = best->trace / m->source_spread;
  if (!(scale > 0.0) || !std::isfinite(scale)) return false;
  out.scale = scale;
  out.rotation = best->rotation;
  out.translation = origin_target_ + m->mean_target -
                    scale * (best->rotation * (origin_source_ + m->mean_source));
  return true;
}

template <typename Scalar>
PrincipalAxes<Scalar> principal_axes(const Eigen::Matrix<Scalar, 3, 3>& covariance) {
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix<Scalar, 3, 3>> solver;
  solver.computeDirect(covariance);
  PrincipalAxes<Scalar> out;
  out.values = solver.eigenvalues();
  out.axes = solver.eigenvectors();
  return out;
}

template PrincipalAxes<float> principal_axes(const Eigen::Matrix3f&);
template PrincipalAxes<double> principal_axes(const Eigen::Matrix3d&);

Eigen::Matrix3d neighbour_covariance(const std::vector<Eigen::Vector3d>& points, const int* index,
                                     int count, Eigen::Vector3d* mean) {
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  if (count <= 0) {
    if (mean) *mean = centre;
    return cov;
  }
  for (int k = 0; k < count; ++k) centre += points[static_cast<std::size_t>(index[k])];
  centre /= count;
  for (int k = 0; k < count; ++k) {
    const Eigen::Vector3d d = points[static_cast<std::size_t>(index[k])] - centre;
    cov += d * d.transpose();
  }
  if (mean) *mean = centre;
  return cov / count;
}

}  // namespace waymark
