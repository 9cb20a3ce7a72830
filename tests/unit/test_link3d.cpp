// LinK3D: scan-line recovery, keypoints, descriptors and matching, on the real
// KITTI pair (skipped when ../shared/data is absent) and on small synthetic
// inputs that always run.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <fstream>
#include <random>
#include <sstream>

#include "cloud/io.hpp"
#include "features/angles.hpp"
#include "features/link3d.hpp"
#include "features/scan_lines.hpp"
#include "kitti_truth.hpp"
#include "test_support.hpp"

namespace waymark::features {
namespace {

// T_94_95 (maps scan 95 into scan 94) from the official poses and Tr.
Eigen::Matrix4d kitti_truth(const std::filesystem::path& dir) {
  return test::kitti_lidar_relative_pose(dir, 94, 95).matrix();
}

std::vector<Eigen::Vector3f> rotated(const std::vector<Eigen::Vector3f>& points,
                                     const Eigen::Matrix3f& r, const Eigen::Vector3f& t) {
  std::vector<Eigen::Vector3f> out(points.size());
  for (std::size_t i = 0; i < points.size(); ++i) out[i] = r * points[i] + t;
  return out;
}

Eigen::Matrix3f heading(float yaw_deg, float roll_deg, float pitch_deg) {
  constexpr float kDeg = kPi / 180.0f;
  return (Eigen::AngleAxisf(yaw_deg * kDeg, Eigen::Vector3f::UnitZ()) *
          Eigen::AngleAxisf(pitch_deg * kDeg, Eigen::Vector3f::UnitY()) *
          Eigen::AngleAxisf(roll_deg * kDeg, Eigen::Vector3f::UnitX()))
      .toRotationMatrix();
}

// Ring ids as the scan-line recovery found them (what a driver would give).
std::vector<std::uint16_t> ring_ids(const ScanLines& lines, std::size_t n) {
  std::vector<std::uint16_t> ring(n, 0);
  for (int r = 0; r < lines.rings; ++r) {
    for (std::uint32_t k = lines.ring_begin[r]; k < lines.ring_begin[r + 1]; ++k) {
      ring[lines.order[k]] = static_cast<std::uint16_t>(r);
    }
  }
  return ring;
}

TEST(Link3dAngles, FastAtan2MatchesStd) {
  float worst = 0.0f;
  for (int i = -50; i <= 50; ++i) {
    for (int j = -50; j <= 50; ++j) {
      const float y = static_cast<float>(i) * 0.37f, x = static_cast<float>(j) * 0.41f;
      if (x == 0.0f && y == 0.0f) continue;
      worst = std::max(worst, std::fabs(wrap_pi(fast_atan2(y, x) - std::atan2(y, x))));
    }
  }
  EXPECT_LT(worst, 2e-5f);
  EXPECT_EQ(fast_atan2(0.0f, 0.0f), 0.0f);
  EXPECT_NEAR(wrap_two_pi(-0.5f), kTwoPi - 0.5f, 1e-6f);
  EXPECT_NEAR(wrap_pi(3.0f * kPi), kPi, 1e-5f);
}

TEST(Link3dScanLines, KittiRingsFromPointOrder) {
  WAYMARK_SHARED_FILE(file, "kitti00/velodyne/000094.bin");
  const PointCloud cloud = io::read_cloud(file.string()).cloud;
  const ScanLines lines = derive_scan_lines(cloud.xyz, nullptr);
  EXPECT_EQ(lines.source, ScanLineSource::kPointOrder);
  EXPECT_EQ(lines.rings, 64);
  EXPECT_TRUE(lines.sensor_frame) << lines.problem;
  EXPECT_LT(lines.elevation_spread_deg, 0.3f);
  // Every ring holds a full turn's worth of points (1100-2200 on this scan).
  for (int r = 0; r < lines.rings; ++r) {
    const auto n = lines.ring_begin[r + 1] - lines.ring_begin[r];
    EXPECT_GT(n, 1000u) << "ring " << r;
    EXPECT_LT(n, 2300u) << "ring " << r;
  }
}

TEST(Link3dScanLines, TiltIsMeasuredAndMovedCloudsAreRefused) {
  WAYMARK_SHARED_FILE(file, "kitti00/velodyne/000094.bin");
  const PointCloud cloud = io::read_cloud(file.string()).cloud;
  const float mount_tilt = derive_scan_lines(cloud.xyz, nullptr).tilt_deg;
  // A copy rolled/pitched by 4 degrees: same rings, tilt measured.
  const auto tilted = rotated(cloud.xyz, heading(70.0f, 4.0f, 0.0f), Eigen::Vector3f::Zero());
  const ScanLines t = derive_scan_lines(tilted, nullptr);
  EXPECT_TRUE(t.sensor_frame) << t.problem;
  EXPECT_EQ(t.rings, 64);
  EXPECT_NEAR(t.tilt_deg, 4.0f, mount_tilt + 0.3f);
  // The leveling undoes the tilt: the rotated z axis comes back near vertical.
  const Eigen::Vector3f up = t.leveling * heading(70.0f, 4.0f, 0.0f) * Eigen::Vector3f::UnitZ();
  EXPECT_GT(up.z(), std::cos((mount_tilt + 0.3f) * kPi / 180.0f));

  // Moved off its sensor by 5 m: no longer a sensor-frame scan.
  const auto moved = rotated(cloud.xyz, Eigen::Matrix3f::Identity(), Eigen::Vector3f(4, 3, 0));
  const ScanLines m = derive_scan_lines(moved, nullptr);
  EXPECT_FALSE(m.sensor_frame);
  EXPECT_FALSE(m.problem.empty());

  // Shuffled: the order is lost and KITTI's lasers are too close in elevation
  // for the histogram.
  std::vector<Eigen::Vector3f> shuffled = cloud.xyz;
  std::shuffle(shuffled.begin(), shuffled.end(), std::mt19937(3));
  EXPECT_FALSE(derive_scan_lines(shuffled, nullptr).sensor_frame);
}

TEST(Link3dScanLines, Hdl32RingsFromElevation) {
  WAYMARK_SHARED_FILE(file, "hdl32-pair/251370668.pcd");
  const PointCloud cloud = io::read_cloud(file.string()).cloud;
  const ScanLines lines = derive_scan_lines(cloud.xyz, nullptr);
  EXPECT_EQ(lines.source, ScanLineSource::kElevation);
  EXPECT_EQ(lines.rings, 32);
  EXPECT_TRUE(lines.sensor_frame) << lines.problem;
}

TEST(Link3dScanLines, RingFieldIsUsedAndSynthetic) {
  // 16 rings on a cylinder wall 10 m around the sensor, given as a ring field.
  std::vector<Eigen::Vector3f> points;
  std::vector<std::uint16_t> rings;
  for (int r = 0; r < 16; ++r) {
    const float elevation = (-15.0f + 2.0f * static_cast<float>(r)) * kPi / 180.0f;
    for (int k = 0; k < 900; ++k) {
      const float az = kTwoPi * static_cast<float>(k) / 900.0f;
      points.emplace_back(10.0f * std::cos(az), 10.0f * std::sin(az), 10.0f * std::tan(elevation));
      rings.push_back(static_cast<std::uint16_t>(r));
    }
  }
  const ScanLines lines = derive_scan_lines(points, &rings);
  EXPECT_EQ(lines.source, ScanLineSource::kRingField);
  EXPECT_EQ(lines.occupied_rings, 16);
  EXPECT_TRUE(lines.sensor_frame) << lines.problem;
  // Too few points: a clear problem, no crash.
  const std::vector<Eigen::Vector3f> few(points.begin(), points.begin() + 20);
  const ScanLines none = derive_scan_lines(few, nullptr);
  EXPECT_FALSE(none.sensor_frame);
  EXPECT_EQ(none.rings, 0);
}

TEST(Link3dMatching, ScoreCountsAgreeingNonZeroBins) {
  Link3dFeatures a, b;
  Link3dDescriptor d{};
  d[1] = 5.0f;
  d[7] = 9.0f;
  d[50] = 20.0f;
  d[90] = 3.0f;
  a.descriptors = {d};
  a.keypoints = {Eigen::Vector3f::Zero()};
  Link3dDescriptor close = d;  // three bins within 0.2 m, one off by 0.25 m
  close[1] = 5.15f;
  close[7] = 8.9f;
  close[90] = 3.25f;
  Link3dDescriptor far{};  // only two agreeing bins: below the score of 3
  far[1] = 5.0f;
  far[7] = 9.0f;
  far[60] = 20.0f;
  b.descriptors = {far, close};
  b.keypoints = {Eigen::Vector3f::Zero(), Eigen::Vector3f::Zero()};
  const auto matches = match_link3d(a, b);
  ASSERT_EQ(matches.size(), 1u);
  EXPECT_EQ(matches[0].target, 1u);
  EXPECT_EQ(matches[0].score, 3);

  // Two sources wanting the same target: the higher score keeps it.
  Link3dDescriptor weaker = d;
  weaker[50] = 0.0f;  // 3 agreeing bins left against `d` itself
  Link3dFeatures two;
  two.descriptors = {weaker, d};
  two.keypoints = {Eigen::Vector3f::Zero(), Eigen::Vector3f::Zero()};
  Link3dFeatures one;
  one.descriptors = {d};
  one.keypoints = {Eigen::Vector3f::Zero()};
  const auto unique = match_link3d(two, one);
  ASSERT_EQ(unique.size(), 1u);
  EXPECT_EQ(unique[0].source, 1u);
  EXPECT_EQ(unique[0].score, 4);
}

TEST(Link3dMatching, RingEdgesPairOnTheSameScanLine) {
  Link3dFeatures a, b;
  a.ring_edges = {
      {Eigen::Vector3f(1, 0, 0), 2}, {Eigen::Vector3f(1, 0, 1), 5}, {Eigen::Vector3f(1, 0, 2), 9}};
  a.edge_begin = {0, 3};
  b.ring_edges = {
      {Eigen::Vector3f(2, 0, 1), 5}, {Eigen::Vector3f(2, 0, 2), 9}, {Eigen::Vector3f(2, 0, 3), 11}};
  b.edge_begin = {0, 3};
  const auto pairs = match_ring_edges(a, b, {{0, 0, 3}});
  ASSERT_EQ(pairs.size(), 2u);
  EXPECT_FLOAT_EQ(pairs[0].source.z(), 1.0f);
  EXPECT_FLOAT_EQ(pairs[0].target.z(), 1.0f);
  EXPECT_FLOAT_EQ(pairs[1].source.z(), 2.0f);
  // A match naming a keypoint that does not exist is skipped, not read.
  EXPECT_TRUE(match_ring_edges(a, b, {{4, 0, 3}}).empty());
}

TEST(Link3dKitti, KeypointsMatchesAndInliersOnTheRealPair) {
  WAYMARK_SHARED_FILE(dir, "kitti00");
  const PointCloud target = io::read_cloud((dir / "velodyne/000094.bin").string()).cloud;
  const PointCloud source = io::read_cloud((dir / "velodyne/000095.bin").string()).cloud;
  const Link3dFeatures fs = extract_link3d(source);
  const Link3dFeatures ft = extract_link3d(target);
  // Measured: 143 / 148 keypoints from ~18k edge points, TH_NS 10.
  EXPECT_EQ(fs.min_cluster_rings, 10);
  EXPECT_GT(fs.edge_points, 12000u);
  EXPECT_GT(fs.keypoints.size(), 100u);
  EXPECT_LT(fs.keypoints.size(), 220u);
  EXPECT_GT(ft.keypoints.size(), 100u);
  ASSERT_EQ(fs.descriptors.size(), fs.keypoints.size());
  ASSERT_EQ(fs.edge_begin.size(), fs.keypoints.size() + 1);

  // Measured: 100 matches, 84 % within 0.5 m of the GT.
  const auto matches = match_link3d(fs, ft);
  const Eigen::Matrix4d truth = kitti_truth(dir);
  const Eigen::Matrix3f r = truth.topLeftCorner<3, 3>().cast<float>();
  const Eigen::Vector3f t = truth.topRightCorner<3, 1>().cast<float>();
  std::size_t good = 0;
  for (const auto& m : matches) {
    good += (r * fs.keypoints[m.source] + t - ft.keypoints[m.target]).norm() < 0.5f;
  }
  EXPECT_GT(matches.size(), 70u);
  EXPECT_GT(static_cast<double>(good) / static_cast<double>(matches.size()), 0.7);
  const auto edges = match_ring_edges(fs, ft, matches);
  EXPECT_GT(edges.size(), 5 * matches.size());
}

TEST(Link3dKitti, KeypointsFollowARotatedCopy) {
  WAYMARK_SHARED_FILE(file, "kitti00/velodyne/000095.bin");
  PointCloud cloud = io::read_cloud(file.string()).cloud;
  const std::vector<std::uint16_t> rings =
      ring_ids(derive_scan_lines(cloud.xyz, nullptr), cloud.size());
  const Eigen::Matrix3f r = heading(137.0f, 3.0f, -4.0f);
  const auto copy = rotated(cloud.xyz, r, Eigen::Vector3f::Zero());
  const Link3dFeatures original = extract_link3d(cloud.xyz, &rings);
  const Link3dFeatures turned = extract_link3d(copy, &rings);
  EXPECT_NEAR(turned.tilt_deg, 5.0f, 1.0f);
  const auto matches = match_link3d(original, turned);
  std::size_t good = 0;
  for (const auto& m : matches) {
    good += (r * original.keypoints[m.source] - turned.keypoints[m.target]).norm() < 0.3f;
  }
  // Sector borders move with the heading, so a few clusters split differently.
  EXPECT_GT(matches.size(), original.keypoints.size() / 2);
  EXPECT_GT(static_cast<double>(good) / static_cast<double>(matches.size()), 0.8);
}

TEST(Link3dSynthetic, FlatFloorHasNoKeypoints) {
  // A 64-ring scan of an empty flat floor 1.7 m below the sensor.
  std::vector<Eigen::Vector3f> points;
  for (int r = 0; r < 64; ++r) {
    const float elevation = (-24.0f + 0.35f * static_cast<float>(r)) * kPi / 180.0f;
    const float range = 1.7f / std::tan(-elevation);
    for (int k = 0; k < 2000; ++k) {
      const float az = kTwoPi * static_cast<float>(k) / 2000.0f;
      points.emplace_back(range * std::cos(az), range * std::sin(az), -1.7f);
    }
  }
  const Link3dFeatures f = extract_link3d(points, nullptr);
  EXPECT_EQ(f.rings, 64);
  EXPECT_TRUE(f.keypoints.empty());
  EXPECT_FALSE(f.problem.empty());
}

}  // namespace
}  // namespace waymark::features
