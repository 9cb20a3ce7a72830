// Bird's-eye-view coarse registration (registration/bev.hpp): the FFT it
// rests on, candidates on a synthetic street scene seen from two places
// metres apart and turned round, and the `bev` method end to end.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <complex>
#include <random>

#include "registration/bev.hpp"
#include "registration/register.hpp"

namespace waymark::registration {
namespace {

constexpr double kDeg = M_PI / 180.0;

TEST(BevFft, RoundTripAndShiftTheorem) {
  const int n = 16;
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  std::vector<std::complex<float>> a(n * n);
  for (auto& v : a) v = {u(rng), 0.0f};
  std::vector<std::complex<float>> b = a;
  fft2(b, n, false);
  // The DC term is the sum of the input.
  std::complex<float> sum(0.0f, 0.0f);
  for (const auto& v : a) sum += v;
  EXPECT_NEAR(b[0].real(), sum.real(), 1e-3);
  fft2(b, n, true);
  for (std::size_t k = 0; k < a.size(); ++k) EXPECT_NEAR(std::abs(a[k] - b[k]), 0.0f, 1e-5);

  // Correlating a copy shifted by (3 rows, 5 columns) peaks at that shift.
  std::vector<std::complex<float>> shifted(n * n);
  for (int r = 0; r < n; ++r) {
    for (int c = 0; c < n; ++c) shifted[((r + 3) % n) * n + (c + 5) % n] = a[r * n + c];
  }
  std::vector<std::complex<float>> fa = a, fs = shifted;
  fft2(fa, n, false);
  fft2(fs, n, false);
  for (std::size_t k = 0; k < fa.size(); ++k) fa[k] = fs[k] * std::conj(fa[k]);
  fft2(fa, n, true);
  std::size_t best = 0;
  for (std::size_t k = 1; k < fa.size(); ++k) {
    if (fa[k].real() > fa[best].real()) best = k;
  }
  EXPECT_EQ(best, std::size_t{3 * n + 5});
}

// A street block: ground, boxes (buildings, parked cars) at assorted angles,
// poles; surfaces sampled every 10 cm.
std::vector<Eigen::Vector3f> street_scene() {
  std::vector<Eigen::Vector3f> pts;
  for (float x = -70.0f; x <= 70.0f; x += 0.3f) {
    for (float y = -70.0f; y <= 70.0f; y += 0.3f) pts.emplace_back(x, y, 0.0f);
  }
  struct Box {
    float cx, cy, w, d, h, yaw_deg;
  };
  const Box boxes[] = {
      {-20, 14, 30, 8, 9, 0},     {18, 15, 22, 9, 12, 0},       {-8, -16, 26, 7, 7, 0},
      {25, -17, 14, 10, 15, 0},   {45, 2, 8, 20, 10, 25},       {-45, -5, 10, 16, 6, -35},
      {4, 7.5, 4.5, 1.8, 1.5, 3}, {-12, -8, 4.5, 1.8, 1.5, -4}, {30, 6, 4.2, 1.8, 1.6, 8}};
  for (const Box& b : boxes) {
    const float c = std::cos(b.yaw_deg * kDeg), s = std::sin(b.yaw_deg * kDeg);
    const auto place = [&](float u, float v, float z) {
      pts.emplace_back(b.cx + c * u - s * v, b.cy + s * u + c * v, z);
    };
    for (float z = 0.0f; z <= b.h; z += 0.1f) {
      for (float u = -b.w / 2; u <= b.w / 2; u += 0.1f) {
        place(u, -b.d / 2, z);
        place(u, b.d / 2, z);
      }
      for (float v = -b.d / 2; v <= b.d / 2; v += 0.1f) {
        place(-b.w / 2, v, z);
        place(b.w / 2, v, z);
      }
    }
  }
  const float poles[][2] = {{-30, 8}, {-15, 8.5}, {0, 9}, {15, 8}, {32, -9}, {10, -9.5}, {-25, -9}};
  for (const auto& p : poles) {
    for (float z = 0.0f; z <= 6.0f; z += 0.1f) {
      for (int k = 0; k < 8; ++k) {
        pts.emplace_back(p[0] + 0.15f * std::cos(k * M_PI / 4),
                         p[1] + 0.15f * std::sin(k * M_PI / 4), z);
      }
    }
  }
  return pts;
}

Eigen::Matrix4d sensor_pose(double x, double y, double heading_deg) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() =
      Eigen::AngleAxisd(heading_deg * kDeg, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  m.topRightCorner<3, 1>() = Eigen::Vector3d(x, y, 1.8);
  return m;
}

// The scene within 40 m of the sensor, in the sensor's frame.
PointCloud scan_at(const std::vector<Eigen::Vector3f>& scene, const Eigen::Matrix4d& pose) {
  PointCloud cloud;
  const Eigen::Matrix4d inv = pose.inverse();
  const Eigen::Matrix3f r = inv.topLeftCorner<3, 3>().cast<float>();
  const Eigen::Vector3f t = inv.topRightCorner<3, 1>().cast<float>();
  const Eigen::Vector2f at = pose.topRightCorner<2, 1>().cast<float>();
  for (const Eigen::Vector3f& p : scene) {
    if ((p.head<2>() - at).norm() < 40.0f) cloud.xyz.push_back(r * p + t);
  }
  return cloud;
}

double rotation_deg(const Eigen::Matrix4d& d) {
  const double c = std::clamp((d.topLeftCorner<3, 3>().trace() - 1.0) / 2.0, -1.0, 1.0);
  return std::acos(c) / kDeg;
}

TEST(BevRegistration, FindsAPairMetresApartAndTurnedRound) {
  const std::vector<Eigen::Vector3f> scene = street_scene();
  struct Case {
    Eigen::Matrix4d source, target;
  };
  for (const Case& c : {Case{sensor_pose(-6, 0, 0), sensor_pose(8, 1, 175)},
                        Case{sensor_pose(-10, -1, 10), sensor_pose(7, 0.5, -20)},
                        Case{sensor_pose(0, 0, 90), sensor_pose(-15, 2, 250)}}) {
    const PointCloud source = scan_at(scene, c.source);
    const PointCloud target = scan_at(scene, c.target);
    const Eigen::Matrix4d truth = c.target.inverse() * c.source;
    RegisterOptions options;
    options.method = Method::kBev;
    const RegisterResult r = register_clouds(source, target, options);
    ASSERT_TRUE(r.converged) << r.reason << " / " << r.notes;
    EXPECT_EQ(r.method, "bev");
    ASSERT_TRUE(r.has_coarse);
    const Eigen::Matrix4d coarse = truth.inverse() * r.coarse_transform;
    EXPECT_LT((coarse.topRightCorner<3, 1>().norm()), 1.5);  // raster cells are 0.5 m
    EXPECT_LT(rotation_deg(coarse), 3.0);
    const Eigen::Matrix4d d = truth.inverse() * r.transform;
    EXPECT_LT((d.topRightCorner<3, 1>().norm()), 0.1);
    EXPECT_LT(rotation_deg(d), 0.3);
  }
}

TEST(BevRegistration, NoVerticalStructureGivesNoCandidates) {
  PointCloud floor;
  for (float x = -20.0f; x <= 20.0f; x += 0.2f) {
    for (float y = -20.0f; y <= 20.0f; y += 0.2f) floor.xyz.emplace_back(x, y, -1.8f);
  }
  RegisterOptions options;
  options.method = Method::kBev;
  const RegisterResult r = register_clouds(floor, floor, options);
  EXPECT_FALSE(r.converged);
  EXPECT_FALSE(r.reason.empty());
}

}  // namespace
}  // namespace waymark::registration
