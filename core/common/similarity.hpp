#pragma once
// A 7-parameter similarity transform: p' = scale * rotation * p + translation.
// Shared by the simulator (the UAV cloud's frame) and aerial alignment.
#include <Eigen/Core>
#include <algorithm>
#include <cmath>

namespace waymark {

struct Similarity {
  double scale = 1.0;
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();

  Eigen::Vector3d apply(const Eigen::Vector3d& p) const {
    return scale * (rotation * p) + translation;
  }

  // 4x4 with the scale in the upper-left 3x3.
  Eigen::Matrix4d matrix() const {
    Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
    m.topLeftCorner<3, 3>() = scale * rotation;
    m.topRightCorner<3, 1>() = translation;
    return m;
  }

  Similarity inverse() const {
    Similarity inv;
    inv.scale = 1.0 / scale;
    inv.rotation = rotation.transpose();
    inv.translation = -inv.scale * (inv.rotation * translation);
    return inv;
  }

  // this * other: apply `other` first.
  Similarity compose(const Similarity& other) const {
    Similarity out;
    out.scale = scale * other.scale;
    out.rotation = rotation * other.rotation;
    out.translation = scale * (rotation * other.translation) + translation;
    return out;
  }

  // Angle between the rotated and the original up axis, radians.
  double tilt() const { return std::acos(std::clamp(rotation(2, 2), -1.0, 1.0)); }

  // Heading of the rotation about the up axis, radians.
  double heading() const { return std::atan2(rotation(1, 0), rotation(0, 0)); }
};

}  // namespace waymark
