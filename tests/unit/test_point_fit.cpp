// The shared closed-form fits (common/point_fit.hpp) that registration,
// odometry's re-initialisation, aerial alignment and eval's ATE all use.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <random>
#include <vector>

#include "common/point_fit.hpp"

namespace waymark {
namespace {

Eigen::Matrix3d rotation_of(double yaw, double pitch, double roll) {
  return (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
          Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

// Points spread over a 200 m block far from the frame origin, as UTM
// coordinates are.
std::vector<Eigen::Vector3d> georeferenced_points(int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-100.0, 100.0);
  std::vector<Eigen::Vector3d> points;
  for (int i = 0; i < n; ++i) {
    points.emplace_back(512000.0 + u(rng), 5.4e6 + u(rng), 120.0 + u(rng) / 10.0);
  }
  return points;
}

TEST(PointFit, RecoversARigidMotionOfGeoreferencedPoints) {
  const Eigen::Matrix3d r = rotation_of(2.5, 0.02, -0.03);
  const Eigen::Vector3d t(-350.0, 1200.0, 4.0);
  PointFit fit;
  for (const Eigen::Vector3d& s : georeferenced_points(50, 1)) fit.add(s, r * s + t);
  Eigen::Matrix3d rotation;
  Eigen::Vector3d translation;
  ASSERT_TRUE(fit.rigid(rotation, translation));
  EXPECT_LT((rotation - r).norm(), 1e-9);
  // A 1e-9 rotation error moves points 5e6 m from the origin by 5 mm; the
  // translation must be consistent with the rotation found, not with `r`.
  for (const Eigen::Vector3d& s : georeferenced_points(5, 2)) {
    EXPECT_LT((rotation * s + translation - (r * s + t)).norm(), 1e-6);
  }
}

TEST(PointFit, RecoversScaleRotationAndTranslation) {
  Similarity truth;
  truth.scale = 0.6;
  truth.rotation = rotation_of(-1.2, 0.04, 0.01);
  truth.translation = Eigen::Vector3d(800.0, -20.0, 35.0);
  PointFit fit;
  for (const Eigen::Vector3d& s : georeferenced_points(40, 3)) fit.add(s, truth.apply(s));
  Similarity found;
  ASSERT_TRUE(fit.similarity(found));
  EXPECT_NEAR(found.scale, 0.6, 1e-12);
  EXPECT_LT((found.rotation - truth.rotation).norm(), 1e-9);
  const Eigen::Vector3d probe = georeferenced_points(1, 4)[0];
  EXPECT_LT((found.apply(probe) - truth.apply(probe)).norm(), 1e-6);
}

TEST(PointFit, AMirrorImageGivesAProperRotation) {
  // Points mirrored through a plane have no rotation onto them; the fit
  // must still return a rotation (det +1), never a reflection.
  PointFit fit;
  for (const Eigen::Vector3d& s : georeferenced_points(20, 5)) {
    fit.add(s, Eigen::Vector3d(s.x(), -s.y(), s.z()));
  }
  Eigen::Matrix3d rotation;
  Eigen::Vector3d translation;
  ASSERT_TRUE(fit.rigid(rotation, translation));
  EXPECT_NEAR(rotation.determinant(), 1.0, 1e-12);
}

TEST(PointFit, RefusesTooFewCollinearAndWeightlessSets) {
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d translation(7.0, 7.0, 7.0);
  PointFit two;
  two.add({0, 0, 0}, {1, 0, 0});
  two.add({1, 0, 0}, {2, 0, 0});
  EXPECT_FALSE(two.rigid(rotation, translation));
  PointFit line;
  for (int i = 0; i < 10; ++i) line.add({1.0 * i, 2.0 * i, 0.5 * i}, {2.0 * i, 1.0 * i, 3.0});
  EXPECT_FALSE(line.rigid(rotation, translation));
  Similarity s;
  EXPECT_FALSE(line.similarity(s));
  PointFit weightless;
  for (int i = 0; i < 5; ++i) weightless.add({1.0 * i, 1.0 * (i % 2), 0.0}, {0, 0, 0}, 0.0);
  EXPECT_EQ(weightless.count(), 0u);
  EXPECT_FALSE(weightless.rigid(rotation, translation));
  // Refusals leave the outputs alone.
  EXPECT_EQ(translation, Eigen::Vector3d(7.0, 7.0, 7.0));
}

TEST(PointFit, WeightsDecideBetweenInconsistentPairs) {
  const Eigen::Matrix3d r = rotation_of(0.3, 0.0, 0.0);
  const std::vector<Eigen::Vector3d> points = georeferenced_points(30, 6);
  // One pair 50 m off: with a full weight it tilts the fit, with a tiny one
  // it barely moves it.
  const auto rotation_error = [&](double outlier_weight) {
    PointFit fit;
    for (const Eigen::Vector3d& s : points) fit.add(s, r * s);
    fit.add(points[0], r * points[0] + Eigen::Vector3d(50.0, 0.0, 0.0), outlier_weight);
    Eigen::Matrix3d rotation;
    Eigen::Vector3d translation;
    EXPECT_TRUE(fit.rigid(rotation, translation));
    return (rotation - r).norm();
  };
  EXPECT_LT(rotation_error(1e-9), 1e-9);
  EXPECT_GT(rotation_error(1.0), 1e-3);
}

}  // namespace
}  // namespace waymark
