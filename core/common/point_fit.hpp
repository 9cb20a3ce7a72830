#pragma once
// Least-squares transforms between matched point sets: the rigid (Kabsch)
// and the scale-aware (Umeyama) closed-form solves. One accumulator serves
// every caller whatever its point type or index list: add the pairs, then
// solve. Coordinates are taken relative to the first pair added so that
// georeferenced values (1e6 m) keep their precision in one pass.
#include <Eigen/Core>
#include <cstddef>
#include <optional>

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

}  // namespace waymark
