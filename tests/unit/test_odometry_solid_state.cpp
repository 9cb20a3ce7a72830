// The solid-state (hand-held depth camera) profile with bad input, and
// degenerate geometry beyond the corridor: an open field for the spinning
// profile, a bare wall filling the camera's 3.5 m crop for the solid-state one.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>
#include <random>

#include "odometry/odometry.hpp"
#include "test_odometry_scenes.hpp"

namespace waymark::odometry {
namespace {

using test::pose_xyz_yaw;
using test::rotation_error_deg;
using test::translation_error;

double yaw_deg(const Pose& pose) {
  return std::atan2(pose.linear()(1, 0), pose.linear()(0, 0)) * 180.0 / std::numbers::pi;
}

// A hand-held session in the furnished room: two good frames, `bad`, then a
// good frame that must still track (the bad one dead-reckoned in between).
class SolidStateBadInput : public ::testing::Test {
 protected:
  void SetUp() override {
    const FrameResult a = odometry_.register_scan(frame(0, 1.0 / 30));
    const FrameResult b = odometry_.register_scan(frame(1, 2.0 / 30));
    ASSERT_FALSE(a.failed()) << a.error;
    ASSERT_FALSE(b.failed()) << b.error;
  }

  Pose truth(int k) const {
    Pose pose = pose_xyz_yaw(-0.5, 0.2, 0.1, -20);
    for (int i = 0; i < k; ++i) pose = pose * pose_xyz_yaw(0.02, 0.01, 0.0, 2.0);
    return pose;
  }
  Pose expected(int k) const { return truth(0).inverse() * truth(k); }
  PointCloud frame(int k, double timestamp) const {
    return test::scan_at(room_, truth(k), test::depth_camera(), 20 + k, timestamp);
  }

  // The bad frame is rejected with `error`; the session goes on.
  FrameResult expect_rejected_then_tracks(const PointCloud& bad, const std::string& error) {
    const FrameResult r = odometry_.register_scan(bad);
    EXPECT_TRUE(r.failed());
    EXPECT_TRUE(r.has(kRejected));
    EXPECT_NE(r.error.find(error), std::string::npos) << r.error;
    const FrameResult after = odometry_.register_scan(frame(3, 4.0 / 30));
    EXPECT_FALSE(after.failed()) << after.error;
    EXPECT_LT(translation_error(expected(3), after.pose), 0.01);
    EXPECT_LT(rotation_error_deg(expected(3), after.pose), 0.2);
    return r;
  }

  test::Scene room_ = test::room_scene();
  Odometry odometry_{OdometryConfig::solid_state()};
};

TEST_F(SolidStateBadInput, EmptyScan) {
  PointCloud empty;
  empty.timestamp = 3.0 / 30;
  expect_rejected_then_tracks(empty, "empty");
}

TEST_F(SolidStateBadInput, TenPoints) {
  PointCloud tiny;
  tiny.timestamp = 3.0 / 30;
  for (int i = 0; i < 10; ++i) tiny.xyz.emplace_back(1.0f + 0.1f * static_cast<float>(i), 0, 0);
  const FrameResult r = expect_rejected_then_tracks(tiny, "10 valid points");
  EXPECT_EQ(r.input_points, 10u);
}

TEST_F(SolidStateBadInput, AllNaN) {
  PointCloud nan_scan;
  nan_scan.timestamp = 3.0 / 30;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  nan_scan.xyz.assign(19200, Eigen::Vector3f(nan, nan, nan));
  const FrameResult r = expect_rejected_then_tracks(nan_scan, "no finite points");
  EXPECT_TRUE(r.has(kInvalidPoints));
}

TEST_F(SolidStateBadInput, PointsBeyondTheCropOnly) {
  // Everything beyond the 3.5 m crop: nothing to register, said plainly.
  PointCloud far;
  far.timestamp = 3.0 / 30;
  for (int i = 0; i < 5000; ++i) far.xyz.emplace_back(6.0f, 0.001f * static_cast<float>(i), 0);
  expect_rejected_then_tracks(far, "within the range crop");
}

TEST_F(SolidStateBadInput, RepeatedTimestamp) {
  PointCloud repeated = frame(2, 2.0 / 30);  // the previous frame's stamp
  const FrameResult r = odometry_.register_scan(repeated);
  EXPECT_TRUE(r.failed());
  EXPECT_TRUE(r.has(kBadTimestamp));
  EXPECT_NE(r.error.find("does not advance"), std::string::npos) << r.error;
  const FrameResult next = odometry_.register_scan(frame(2, 3.0 / 30));
  EXPECT_FALSE(next.failed()) << next.error;
  EXPECT_LT(translation_error(expected(2), next.pose), 0.01);
}

TEST_F(SolidStateBadInput, DifferentSensorMidSessionIsFlagged) {
  // A spinning 16-beam scan (full circle, +-15 degrees) in the middle of a
  // depth-camera session: flagged, and the session goes on.
  test::ScannerModel spinning;
  spinning.rows = 16;
  spinning.cols = 900;
  spinning.min_elevation_deg = -15.0;
  spinning.max_elevation_deg = 15.0;
  spinning.max_range = 5.0;
  PointCloud other = test::scan_at(room_, truth(2), spinning, 77, 3.0 / 30);
  other.fields = 0;
  other.ring.clear();
  const FrameResult r = odometry_.register_scan(other);
  EXPECT_TRUE(r.has(kSensorChanged)) << "flags " << r.flags;
  const FrameResult after = odometry_.register_scan(frame(3, 4.0 / 30));
  EXPECT_FALSE(after.failed()) << after.error;
  EXPECT_LT(translation_error(expected(3), after.pose), 0.02);
}

// An open field: only the ground is in range. Nothing fixes x, y or yaw;
// those keep the prior while height, roll and pitch are corrected.
TEST(OdometryDegeneracy, OpenFieldKeepsThePriorInThePlane) {
  test::Scene field;
  field.boxes.push_back({{-5000, -5000, -1.7}, {5000, 5000, 3000}, true});  // walls out of range
  OdometryConfig config = OdometryConfig::spinning();
  config.voxel_size_m = 0.5;
  config.range_image.rows = 32;
  config.range_image.cols = 1024;
  Odometry odometry(config);
  test::ScannerModel lidar;
  lidar.min_elevation_deg = -25.0;
  lidar.max_elevation_deg = -2.0;  // looking at the ground only
  ASSERT_TRUE(
      odometry.register_scan(test::scan_at(field, Pose::Identity(), lidar, 1)).has(kFirstFrame));
  const Pose truth = pose_xyz_yaw(1.0, 0.3, 0.0, 2.0);
  Pose prior = pose_xyz_yaw(0.6, 0.5, 0.08, 5.0);  // 8 cm too high as well
  const FrameResult r = odometry.register_scan(test::scan_at(field, truth, lidar, 2), prior);
  ASSERT_FALSE(r.failed()) << r.error;
  EXPECT_TRUE(r.has(kDegenerate));
  EXPECT_NEAR(r.pose.translation().x(), 0.6, 0.01) << "slid in the plane";
  EXPECT_NEAR(r.pose.translation().y(), 0.5, 0.01) << "slid in the plane";
  EXPECT_NEAR(yaw_deg(r.pose), 5.0, 0.1) << "turned in the plane";
  EXPECT_NEAR(r.pose.translation().z(), 0.0, 0.01) << "height is observed";
  // Three weak directions (x, y, yaw), three strong ones.
  EXPECT_LT(r.information[2], config.icp.degeneracy_threshold);
  EXPECT_GT(r.information[3], config.icp.degeneracy_threshold);
}

// A bare wall filling the depth camera's crop (the sub-map sees nothing
// else): motion parallel to the wall is unobservable and must keep the
// prediction; the distance to the wall is still measured.
TEST(OdometryDegeneracy, SolidStateBareWallKeepsThePriorAlongIt) {
  test::Scene wall;
  wall.boxes.push_back({{-50, -50, -50}, {2.0, 50, 50}, true});  // the wall at x = 2 m
  Odometry odometry(OdometryConfig::solid_state());
  ASSERT_TRUE(
      odometry.register_scan(test::scan_at(wall, Pose::Identity(), test::depth_camera(), 1, 0.1))
          .has(kFirstFrame));
  const Pose truth = pose_xyz_yaw(0.05, 0.04, 0.0, 0.0);
  const Pose prior = pose_xyz_yaw(0.02, 0.01, 0.02, 0.0);
  const FrameResult r =
      odometry.register_scan(test::scan_at(wall, truth, test::depth_camera(), 2, 0.2), prior);
  ASSERT_FALSE(r.failed()) << r.error;
  EXPECT_TRUE(r.has(kDegenerate));
  EXPECT_NEAR(r.pose.translation().x(), 0.05, 0.005) << "the distance to the wall is observed";
  EXPECT_NEAR(r.pose.translation().y(), 0.01, 0.005) << "slid along the wall";
  EXPECT_NEAR(r.pose.translation().z(), 0.02, 0.005) << "slid along the wall";
}

// Within the 3.5 m crop only the floor is in view (x, y and yaw free); the
// wall and the pillar behind it are 4-4.5 m away. The profile widens its
// crop once a frame is degenerate, and the later frames are fully measured.
TEST(OdometryDegeneracy, SolidStateWidensTheCropWhenTheFloorIsAllItSees) {
  test::Scene scene;
  // Floor at z = -1, walls at x = 4.5 and y = 2.5 (seen only beyond 4.3 m).
  scene.boxes.push_back({{-50, -50, -1}, {4.5, 2.5, 50}, true});
  const Pose step = pose_xyz_yaw(0.02, 0.015, 0.0, 0.5);
  const auto run = [&](const OdometryConfig& config) {
    Odometry odometry(config);
    Pose truth = Pose::Identity();
    FrameResult previous, r;
    for (int frame = 0; frame < 4; ++frame) {
      if (frame > 0) truth = truth * step;
      previous = r;
      r = odometry.register_scan(test::scan_at(scene, truth, test::depth_camera(), 30 + frame));
      EXPECT_FALSE(r.failed()) << "frame " << frame << ": " << r.error;
    }
    // The last step: earlier degenerate frames kept the prediction.
    return std::pair{r, Pose(previous.pose.inverse() * r.pose)};
  };
  const auto [wide, wide_step] = run(OdometryConfig::solid_state());
  EXPECT_TRUE(wide.has(kWideRange));
  EXPECT_FALSE(wide.has(kDegenerate));
  EXPECT_LT(translation_error(step, wide_step), 0.003);
  EXPECT_LT(rotation_error_deg(step, wide_step), 0.1);

  OdometryConfig cropped = OdometryConfig::solid_state();
  cropped.wide_max_range_m = 0.0;
  const auto [narrow, unused] = run(cropped);
  EXPECT_FALSE(narrow.has(kWideRange));
  EXPECT_TRUE(narrow.has(kDegenerate)) << "the floor alone cannot fix x, y and yaw";
}

// A MEMS depth camera (the L515) scans its frame row by row: row r is seen
// at 0.95 * r / rows of the frame time, from the pose the camera has then,
// with per-point time since the frame start.
PointCloud row_scanned(const test::Scene& scene, const Pose& start, const Vector6d& frame_twist,
                       unsigned seed, double timestamp) {
  const test::ScannerModel cam = test::depth_camera();
  constexpr double kFrameS = 1.0 / 30, kDuty = 0.95;
  PointCloud cloud;
  cloud.enable(kTime);
  cloud.timestamp = timestamp;
  std::mt19937 random(seed);
  std::normal_distribution<double> noise(0.0, cam.noise_m);
  const double fov = cam.horizontal_fov_deg * std::numbers::pi / 180.0;
  for (int r = 0; r < cam.rows; ++r) {
    const double s = kDuty * r / cam.rows;
    const Pose pose = start * se3_exp(s * frame_twist);
    const double elevation =
        (cam.max_elevation_deg -
         (cam.max_elevation_deg - cam.min_elevation_deg) * r / (cam.rows - 1)) *
        std::numbers::pi / 180.0;
    for (int c = 0; c < cam.cols; ++c) {
      const double azimuth = fov / 2.0 - fov * c / (cam.cols - 1);
      const Eigen::Vector3d dir(std::cos(elevation) * std::cos(azimuth),
                                std::cos(elevation) * std::sin(azimuth), std::sin(elevation));
      const double range = test::cast(scene, pose.translation(), pose.linear() * dir);
      if (!(range < cam.max_range)) continue;
      cloud.xyz.push_back((dir * (range + noise(random))).cast<float>());
      cloud.time.push_back(s * kFrameS);
    }
  }
  return cloud;
}

// Turning ever faster (1 to 2.8 deg a frame, 30 to 84 deg/s), the last row
// of a frame is seen up to 2.7 deg from the first. The profile deskews by
// per-point time, solves mid-frame and reports the pose of the first row
// (the instant the times count from, as in the simulator's ground truth).
TEST(SolidStateRowScanned, PosesReferToTheFirstRowOfATurningCamera) {
  const test::Scene room = test::room_scene();
  Vector6d twist;  // per frame at unit speed: 2 deg yaw, 0.4 deg pitch, 3 cm forward, 1 cm left
  twist << 0.03, 0.01, 0.004, 0.0, -0.4 * std::numbers::pi / 180.0, 2.0 * std::numbers::pi / 180.0;
  const Pose start = pose_xyz_yaw(-0.5, 0.2, 0.1, -20);
  constexpr int kFrames = 10;
  const auto speed = [](int k) { return 0.5 + 0.2 * k; };
  const auto truth = [&](int k) {  // frame k's first row, relative to frame 0's
    Pose pose = Pose::Identity();
    for (int j = 0; j < k; ++j) pose = pose * se3_exp(speed(j) * twist);
    return pose;
  };
  const auto run = [&](const OdometryConfig& config) {
    Odometry odometry(config);
    FrameResult r;
    for (int k = 0; k < kFrames; ++k) {
      r = odometry.register_scan(row_scanned(room, start * truth(k), speed(k) * twist,
                                             40 + static_cast<unsigned>(k), (k + 1) / 30.0));
      EXPECT_FALSE(r.failed()) << "frame " << k << ": " << r.error;
    }
    return r;
  };
  const Pose last = truth(kFrames - 1);
  const FrameResult deskewed = run(OdometryConfig::solid_state());
  EXPECT_TRUE(deskewed.has(kDeskewed));
  EXPECT_LT(translation_error(last, deskewed.pose), 0.01);
  // Deskew assumes constant velocity within a frame; this turn speeds up by
  // 0.4 deg a frame every frame (360 deg/s^2), which leaves a few tenths.
  EXPECT_LT(rotation_error_deg(last, deskewed.pose), 0.5);

  OdometryConfig off = OdometryConfig::solid_state();
  off.deskew.mode = DeskewMode::kOff;
  const FrameResult skewed = run(off);
  EXPECT_FALSE(skewed.has(kDeskewed));
  EXPECT_GT(rotation_error_deg(last, skewed.pose),
            2 * rotation_error_deg(last, deskewed.pose) + 0.1)
      << "a skewed frame registers about its middle rows";
}

// The sub-map takes a frame only once the camera has moved
// map_update_distance_m (or turned map_update_angle_deg) since the last
// frame it took; the frames between leave it as it was, and still track.
TEST(SolidStateSubMap, TakesAFrameOnlyAfterEnoughMotion) {
  const test::Scene room = test::room_scene();
  OdometryConfig config = OdometryConfig::solid_state();
  ASSERT_GT(config.map_update_distance_m, 0.0);
  Odometry odometry(config);
  const Pose step = pose_xyz_yaw(0.02, 0.0, 0.0, 0.2);  // 2 cm and 0.2 deg a frame
  Pose truth = pose_xyz_yaw(-0.8, 0.1, 0.1, -15);
  const Pose start = truth;
  std::size_t previous_points = 0;
  int changes = 0;
  const int frames = 26;  // 50 cm: the map takes about every fifth frame
  for (int k = 0; k < frames; ++k) {
    const FrameResult r = odometry.register_scan(
        test::scan_at(room, truth, test::depth_camera(), 40 + k, (k + 1) / 30.0));
    ASSERT_FALSE(r.failed()) << "frame " << k << ": " << r.error;
    EXPECT_LT(translation_error(start.inverse() * truth, r.pose), 0.01) << "frame " << k;
    if (k > 0 && r.map_points != previous_points) ++changes;
    previous_points = r.map_points;
    truth = truth * step;
  }
  const double moved = 0.02 * (frames - 1);
  const int expected_updates = static_cast<int>(moved / config.map_update_distance_m);
  EXPECT_GE(changes, expected_updates - 1);
  EXPECT_LE(changes, expected_updates + 1) << "the map changed on nearly every frame";
}

}  // namespace
}  // namespace waymark::odometry
