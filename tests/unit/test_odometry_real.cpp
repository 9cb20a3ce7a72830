// The spinning odometry on the real scans under shared data, against the
// accuracy goals of issue 4 (the KISS-ICP figures quoted there). Each test
// is skipped when its data is absent. bench_odometry measures the same runs
// with timings and a PCL GICP peer; here only accuracy and failures.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "cloud/io.hpp"
#include "eval/trajectory.hpp"
#include "odometry/odometry.hpp"
#include "reference_poses.hpp"
#include "test_odometry_scenes.hpp"
#include "test_support.hpp"

namespace waymark::odometry {
namespace {

using test::rotation_error_deg;
using test::translation_error;

using test::numbers_in;
using test::pose_from_rows;
using test::read_text;

OdometryConfig spinning_with_image(int rows, int cols) {
  OdometryConfig config = OdometryConfig::spinning();
  config.range_image.rows = rows;
  config.range_image.cols = cols;
  return config;
}

// KITTI 00, 94 -> 95 against the official GT: KISS-ICP's 3.24 cm / 0.030 deg
// is the bar (measured here 0.99 cm / 0.020 deg).
TEST(OdometryRealGoals, KittiPairBeatsKissIcpFigure) {
  WAYMARK_SHARED_FILE(scan94, "kitti00/velodyne/000094.bin");
  WAYMARK_SHARED_FILE(scan95, "kitti00/velodyne/000095.bin");
  WAYMARK_SHARED_FILE(poses_file, "kitti00/poses_00.txt");
  WAYMARK_SHARED_FILE(calib_file, "kitti00/calib_00.txt");
  const auto poses = eval::read_trajectory(poses_file.string(), eval::PoseFormat::kKitti);
  const Pose tr = eval::parse_kitti_calib_tr(read_text(calib_file), calib_file.string());
  const Pose gt = tr.inverse() * poses.poses.at(94).inverse() * poses.poses.at(95) * tr;

  Odometry odometry(spinning_with_image(64, 2048));
  odometry.register_scan(io::read_cloud(scan94.string()).cloud);
  const FrameResult r = odometry.register_scan(io::read_cloud(scan95.string()).cloud);
  ASSERT_FALSE(r.failed()) << r.error;
  EXPECT_LT(translation_error(gt, r.pose), 0.0324);
  EXPECT_LT(rotation_error_deg(gt, r.pose), 0.030);
}

// Hand-held Ouster frames 20..29 (2 Hz, up to 29 degrees between frames):
// no frame fails and frame 29 relative to frame 20 is within KISS-ICP's
// 1.6 cm / 0.23 deg of the LIO reference (measured 0.82 cm / 0.075 deg).
TEST(OdometryRealGoals, OusterHandheldRunBeatsKissIcpFigure) {
  WAYMARK_SHARED_FILE(pose_file, "ouster-handheld/alidarPose.csv");
  const std::vector<double> v = numbers_in(read_text(pose_file));
  ASSERT_GE(v.size(), 16u * 30u);
  const Pose gt = pose_from_rows(v, 16 * 20).inverse() * pose_from_rows(v, 16 * 29);

  Odometry odometry(spinning_with_image(128, 1024));
  FrameResult last;
  for (int frame = 20; frame <= 29; ++frame) {
    WAYMARK_SHARED_FILE(scan, "ouster-handheld/full" + std::to_string(frame) + ".pcd");
    last = odometry.register_scan(io::read_cloud(scan.string()).cloud);
    ASSERT_FALSE(last.failed()) << "frame " << frame << ": " << last.error;
  }
  EXPECT_LT(translation_error(gt, last.pose), 0.016);
  EXPECT_LT(rotation_error_deg(gt, last.pose), 0.23);
}

// The HDL-32 pair against relative.txt. At the default grid a 32-beam scan
// leaves ~1400 points to register and the pose over-rotates (0.38 deg off,
// yaw -0.96 deg against the references' -0.62 / -0.70); min_source_points
// puts the session on a grid that keeps ~5000 (measured 0.25 deg, yaw
// -0.83). KISS-ICP's 0.72 cm is NOT reached: every grid from 1 m down to
// 0.15 m lands 2-3 cm from relative.txt but within ~1 cm of the pair's
// other reference, T_target_source.txt (the two disagree by 1.9 cm).
TEST(OdometryRealGoals, Hdl32PairRotationWithinReach) {
  WAYMARK_SHARED_FILE(target, "hdl32-pair/251370668.pcd");
  WAYMARK_SHARED_FILE(source, "hdl32-pair/251371071.pcd");
  WAYMARK_SHARED_FILE(relative, "hdl32-pair/relative.txt");
  const Pose gt = pose_from_rows(numbers_in(read_text(relative)), 0);

  Odometry odometry(spinning_with_image(32, 2048));
  odometry.register_scan(io::read_cloud(target.string()).cloud);
  const FrameResult r = odometry.register_scan(io::read_cloud(source.string()).cloud);
  ASSERT_FALSE(r.failed()) << r.error;
  EXPECT_GE(r.source_points, 4500u);
  EXPECT_LT(translation_error(gt, r.pose), 0.035);
  EXPECT_LT(rotation_error_deg(gt, r.pose), 0.30);
}

}  // namespace
}  // namespace waymark::odometry
