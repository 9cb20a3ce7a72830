#pragma once
// Least-squares transforms between matched point sets: the rigid (Kabsch)
// and the scale-aware (Umeyama) closed-form solves. One accumulator serves
// every caller whatever its point type or index list: add the pairs, then
// solve. Coordinates are taken relative to the first pair added so that
// georeferenced values (1e6 m) keep their precision in one pass.
#include <Eigen/Core>
#include <cstddef>
#include <optional>
#include <vector>

#include "common/similarity.hpp"

namespace waymark {

class PointFit {
 public:
  void add(const Eigen::Vector3d& source, const Eigen::Vector3d& target, double weight = 1.0);

  std::size_t count() const { return count_; }

  // Rotation and translation with target ~ rotation * source + translation.
  // False for fewer than 3 pairs, no weight, or a collinear set (the
  // rotation about the line would be free); the outputs are then unchanged.
  bool rigid(Eigen::Matrix3d& rotation, Eigen::Vector3d& translation) const;

  // The same with a scale (Umeyama 1991). False as for rigid, and when the
  // source has no spread.
  bool similarity(Similarity& out) const;

 private:
  struct Moments {
    Eigen::Vector3d mean_source;  // relative to the origins below
    Eigen::Vector3d mean_target;
    Eigen::Matrix3d cross;  // covariance of target with source
    double source_spread;   // mean squared distance of source from its mean
  };
  std::optional<Moments> moments() const;

  Eigen::Vector3d origin_source_ = Eigen::Vector3d::Zero();
  Eigen::Vector3d origin_target_ = Eigen::Vector3d::Zero();
  std::size_t count_ = 0;
  double weight_ = 0.0;
  Eigen::Vector3d sum_source_ = Eigen::Vector3d::Zero();
  Eigen::Vector3d sum_target_ = Eigen::Vector3d::Zero();
  Eigen::Matrix3d sum_cross_ = Eigen::Matrix3d::Zero();  // sum w * t * s^T
  double sum_source_square_ = 0.0;                       // sum w * |s|^2
};

// The plane-from-covariance solve, for every normal, planarity test and
// principal direction: the eigen-decomposition of a symmetric 3x3
// covariance (or scatter) matrix by the closed-form solver. `values` ascend;
// `axes` holds the matching unit eigenvectors as columns, so normal() is the
// best plane's normal and major() the direction of largest spread.
template <typename Scalar>
struct PrincipalAxes {
  using Vector = Eigen::Matrix<Scalar, 3, 1>;
  Vector values = Vector::Zero();
  Eigen::Matrix<Scalar, 3, 3> axes = Eigen::Matrix<Scalar, 3, 3>::Identity();

  Vector normal() const { return axes.col(0); }
  Vector major() const { return axes.col(2); }
  // Thin across and spread in two directions: smallest eigenvalue below
  // `max_curvature` of their sum, middle one above `min_spread` of the largest.
  bool planar(Scalar max_curvature, Scalar min_spread) const {
    return values(0) < max_curvature * values.sum() && values(1) > min_spread * values(2);
  }
};

template <typename Scalar>
PrincipalAxes<Scalar> principal_axes(const Eigen::Matrix<Scalar, 3, 3>& covariance);
extern template PrincipalAxes<float> principal_axes(const Eigen::Matrix3f&);
extern template PrincipalAxes<double> principal_axes(const Eigen::Matrix3d&);

// Mean and covariance (over the count) of points[index[0..count)]: the
// neighbourhood of a k-nearest query.
Eigen::Matrix3d neighbour_covariance(const std::vector<Eigen::Vector3d>& points, const int* index,
                                     int count, Eigen::Vector3d* mean = nullptr);

}  // namespace waymark
