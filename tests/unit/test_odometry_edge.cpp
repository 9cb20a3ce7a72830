// The odometry edge's information (mapping/odometry_edge.hpp) must describe
// the error the per-scan noise model it is built from really produces once
// the scans are composed into a keyframe step: drawn many times, the
// step's residual whitened by the information has a chi-square of 6 on
// average. A wrong adjoint (rotation errors not levered into the
// translation) or a wrong frame for either block shows as a far larger or
// smaller figure.
#include <gtest/gtest.h>

#include <random>
#include <vector>

#include "mapping/odometry_edge.hpp"

namespace waymark::mapping {
namespace {

using Matrix6d = Eigen::Matrix<double, 6, 6>;

// A turning drive: `scans` steps of 1 m, each turning 4 deg about the
// vertical and 0.5 deg about the forward axis.
std::vector<Eigen::Isometry3d> turning_step(int scans) {
  std::vector<Eigen::Isometry3d> poses{Eigen::Isometry3d::Identity()};
  Eigen::Isometry3d step = Eigen::Isometry3d::Identity();
  step.translation() = Eigen::Vector3d(1.0, 0.05, 0.0);
  step.linear() = (Eigen::AngleAxisd(4.0 * M_PI / 180.0, Eigen::Vector3d::UnitZ()) *
                   Eigen::AngleAxisd(0.5 * M_PI / 180.0, Eigen::Vector3d::UnitX()))
                      .toRotationMatrix();
  for (int i = 0; i < scans; ++i) poses.push_back(poses.back() * step);
  return poses;
}

// The residual of a measured keyframe step against the true one, in the
// pose graph's convention (graph/pose_graph.hpp).
Eigen::Matrix<double, 6, 1> residual(const Eigen::Isometry3d& truth,
                                     const Eigen::Isometry3d& measured) {
  Eigen::Matrix<double, 6, 1> r;
  r.head<3>() = truth.translation() - measured.translation();
  const Eigen::Quaterniond dq =
      Eigen::Quaterniond(measured.linear()).conjugate() * Eigen::Quaterniond(truth.linear());
  r.tail<3>() = (dq.w() < 0.0 ? -2.0 : 2.0) * dq.vec();
  return r;
}

TEST(OdometryEdge, TheInformationWhitensTheComposedScanNoiseToChiSquareSix) {
  const OdometryNoise noise;
  const std::vector<Eigen::Isometry3d> truth = turning_step(12);
  OdometryStepNoise model(noise);
  model.restart(truth.front());
  for (std::size_t i = 1; i < truth.size(); ++i) model.add_scan(truth[i], 1.0);
  const Matrix6d information = model.information();

  std::mt19937 rng(7);
  std::normal_distribution<double> unit(0.0, 1.0);
  double chi2 = 0.0, chi2_translation_only = 0.0;
  const int draws = 4000;
  for (int d = 0; d < draws; ++d) {
    Eigen::Isometry3d measured = Eigen::Isometry3d::Identity();
    for (std::size_t i = 1; i < truth.size(); ++i) {
      const Eigen::Isometry3d step = truth[i - 1].inverse() * truth[i];
      const double moved = step.translation().norm();
      const double turned = Eigen::AngleAxisd(step.linear()).angle();
      const double st = noise.translation_floor_m + noise.translation_per_m * moved;
      const double sr =
          noise.rotation_floor_rad + noise.rotation_per_m * moved + noise.rotation_per_rad * turned;
      const Eigen::Vector3d rot(unit(rng) * sr, unit(rng) * sr, unit(rng) * sr);
      Eigen::Isometry3d error = Eigen::Isometry3d::Identity();
      error.translation() = Eigen::Vector3d(unit(rng), unit(rng), unit(rng)) * st;
      error.linear() = Eigen::AngleAxisd(rot.norm(), rot.normalized()).toRotationMatrix();
      measured = measured * step * error;
    }
    const Eigen::Matrix<double, 6, 1> r =
        residual(truth.front().inverse() * truth.back(), measured);
    chi2 += r.dot(information * r);
    // The same residual against a weight that ignores the lever of the
    // rotation errors: the information must not be that one.
    Matrix6d naive = Matrix6d::Zero();
    naive.diagonal() = information.diagonal();
    chi2_translation_only += r.dot(naive * r);
  }
  chi2 /= draws;
  chi2_translation_only /= draws;
  std::printf("mean chi2 %.2f (6 expected); diagonal only %.2f\n", chi2, chi2_translation_only);
  EXPECT_NEAR(chi2, 6.0, 0.5);
  EXPECT_GT(std::abs(chi2_translation_only - 6.0), 1.0) << "the step couples its blocks";
}

TEST(OdometryEdge, AStepWeighsInTheUnitsOfALoopAndLessWhereThePlanesHeldWeakly) {
  const std::vector<Eigen::Isometry3d> truth = turning_step(10);
  OdometryStepNoise held, corridor;
  held.restart(truth.front());
  corridor.restart(truth.front());
  for (std::size_t i = 1; i < truth.size(); ++i) {
    held.add_scan(truth[i], 0.3);
    corridor.add_scan(truth[i], i == 5 ? 0.0005 : 0.3);
  }
  const Matrix6d cov = held.information().inverse();
  const double sigma_t = std::sqrt(cov.topLeftCorner<3, 3>().trace() / 3.0);
  const double sigma_r = std::sqrt(cov.bottomRightCorner<3, 3>().trace() / 3.0);
  // A 10 m step of the default model: centimetres and a tenth of a degree,
  // the scale of a verified loop (5 cm, 0.3 deg), not the unit weight.
  EXPECT_GT(sigma_t, 0.005);
  EXPECT_LT(sigma_t, 0.10);
  EXPECT_GT(sigma_r, 0.0005);
  EXPECT_LT(sigma_r, 0.01);
  const Matrix6d weak = corridor.information();
  EXPECT_LT(weak.trace(), 0.5 * held.information().trace())
      << "a scan its planes barely held weakens the whole step";
  EXPECT_TRUE((weak - weak.transpose()).cwiseAbs().maxCoeff() < 1e-6 * weak.cwiseAbs().maxCoeff());
}

}  // namespace
}  // namespace waymark::mapping
