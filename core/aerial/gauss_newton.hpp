#pragma once
// The Gauss-Newton step shared by the similarity refinements: residuals
// r = g . (q - ...) linear in the moved point q, unknowns rotation (3),
// translation (3) and log-scale (1) applied on the left about a pivot.
// Rotation and log-scale are scaled by the cloud's radius so all seven are
// displacements in target units (the normal equations stay well scaled and
// their eigenvalues compare directly).
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cmath>
#include <vector>

#include "aerial/similarity_ransac.hpp"

namespace waymark::aerial::gauss_newton {

using Vec7 = Eigen::Matrix<double, 7, 1>;
using Mat7 = Eigen::Matrix<double, 7, 7>;

struct Residual {
  Eigen::Vector3d moved = Eigen::Vector3d::Zero();     // source point under the current model
  Eigen::Vector3d gradient = Eigen::Vector3d::Zero();  // d residual / d moved
  double value = 0.0;
};

struct NormalEquations {
  Mat7 H = Mat7::Zero();
  Vec7 g = Vec7::Zero();
  double weight = 0.0;
};

struct Frame {
  Eigen::Vector3d pivot = Eigen::Vector3d::Zero();
  double radius = 1.0;
};

// Centroid and RMS radius of the moved points.
inline Frame frame_of(const std::vector<Residual>& rs) {
  Frame f;
  if (rs.empty()) return f;
  for (const auto& r : rs) f.pivot += r.moved;
  f.pivot /= static_cast<double>(rs.size());
  double sum = 0.0;
  for (const auto& r : rs) sum += (r.moved - f.pivot).squaredNorm();
  f.radius = std::max(std::sqrt(sum / static_cast<double>(rs.size())), 1e-9);
  return f;
}

// Geman-McClure weights of the given width.
inline NormalEquations accumulate(const std::vector<Residual>& rs, const Frame& f, double width) {
  NormalEquations ne;
  for (const auto& r : rs) {
    const Eigen::Vector3d q = r.moved - f.pivot;
    Vec7 J;
    J.head<3>() = q.cross(r.gradient) / f.radius;
    J.segment<3>(3) = r.gradient;
    J(6) = r.gradient.dot(q) / f.radius;
    const double u = r.value / width;
    const double w = 1.0 / ((1.0 + u * u) * (1.0 + u * u));
    ne.H += w * J * J.transpose();
    ne.g += w * r.value * J;
    ne.weight += w;
  }
  return ne;
}

// The damped Gauss-Newton step; non-finite when the system is singular.
inline Vec7 solve(const NormalEquations& ne) {
  const Mat7 damped = ne.H + 1e-9 * ne.H.trace() * Mat7::Identity();
  return damped.ldlt().solve(-ne.g);
}

inline Similarity apply_update(const Similarity& s, const Vec7& step, const Frame& f) {
  const Eigen::Vector3d theta = step.head<3>() / f.radius;
  const double log_scale = step(6) / f.radius;
  Eigen::Matrix3d dR = Eigen::Matrix3d::Identity();
  if (theta.norm() > 0.0)
    dR = Eigen::AngleAxisd(theta.norm(), theta.normalized()).toRotationMatrix();
  const double ds = std::exp(log_scale);
  Similarity out;
  out.scale = ds * s.scale;
  out.rotation = dR * s.rotation;
  out.translation = ds * (dR * (s.translation - f.pivot)) + f.pivot + step.segment<3>(3);
  return out;
}

// A robust width from the median absolute residual.
inline double robust_width(const std::vector<Residual>& rs, double floor_width) {
  if (rs.empty()) return floor_width;
  std::vector<double> a(rs.size());
  for (std::size_t k = 0; k < rs.size(); ++k) a[k] = std::abs(rs[k].value);
  auto mid = a.begin() + static_cast<std::ptrdiff_t>(a.size() / 2);
  std::nth_element(a.begin(), mid, a.end());
  return std::max(2.5 * 1.4826 * *mid, floor_width);
}

}  // namespace waymark::aerial::gauss_newton
