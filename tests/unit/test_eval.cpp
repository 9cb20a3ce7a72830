// Trajectory metrics on synthetic trajectories with known answers, pose
// file parsing, and the `waymark eval` command.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <numbers>

#include "common/error.hpp"
#include "eval/metrics.hpp"
#include "eval/trajectory.hpp"
#include "test_support.hpp"

namespace waymark::eval {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

Pose make_pose(double x, double y, double z, double yaw_rad) {
  Pose p = Pose::Identity();
  p.linear() = Eigen::AngleAxisd(yaw_rad, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  p.translation() = Eigen::Vector3d(x, y, z);
  return p;
}

// A straight drive along x, one metre per frame.
std::vector<Pose> straight(std::size_t frames) {
  std::vector<Pose> poses;
  for (std::size_t i = 0; i < frames; ++i)
    poses.push_back(make_pose(static_cast<double>(i), 0, 0, 0));
  return poses;
}

TEST(EvalMetrics, PerfectEstimateHasNoError) {
  std::vector<Pose> gt;
  for (int i = 0; i < 400; ++i)
    gt.push_back(make_pose(10 * std::cos(0.01 * i), 10 * std::sin(0.01 * i), 0.1 * i, 0.01 * i));
  const KittiError k = kitti_relative_error(gt, gt, {10, 20});
  ASSERT_TRUE(k.t_rel_pct);
  EXPECT_NEAR(*k.t_rel_pct, 0.0, 1e-9);
  EXPECT_NEAR(*k.r_rel_deg_per_100m, 0.0, 1e-6);
  EXPECT_NEAR(absolute_trajectory_error(gt, gt).rmse_m, 0.0, 1e-9);
  const RelativePoseError rpe = relative_pose_error(gt, gt);
  EXPECT_NEAR(rpe.trans_rmse_m, 0.0, 1e-9);
  EXPECT_EQ(rpe.pairs, 399u);
}

TEST(EvalMetrics, ScaleDriftOfOnePercentIsOnePercent) {
  const std::vector<Pose> gt = straight(1000);
  std::vector<Pose> est;
  for (const Pose& p : gt) est.push_back(make_pose(1.01 * p.translation().x(), 0, 0, 0));
  const KittiError k = kitti_relative_error(gt, est);  // the standard 100..800 m
  ASSERT_TRUE(k.t_rel_pct);
  EXPECT_NEAR(*k.t_rel_pct, 1.0, 1e-9);
  EXPECT_NEAR(*k.r_rel_deg_per_100m, 0.0, 1e-9);
  // Starts every 10 frames; a segment of L needs L more metres of path.
  std::size_t expected_segments = 0;
  for (double length : kitti_segment_lengths()) {
    for (std::size_t first = 0; first < 1000; first += 10) {
      if (static_cast<double>(first) + length <= 999.0) ++expected_segments;
    }
  }
  EXPECT_EQ(k.segments, expected_segments);
  const RelativePoseError rpe = relative_pose_error(gt, est);
  EXPECT_NEAR(rpe.trans_rmse_m, 0.01, 1e-9);
}

TEST(EvalMetrics, HeadingDriftGivesRotationError) {
  // The estimate turns 0.01 degrees more than the truth every metre:
  // 1 degree per 100 m.
  const std::vector<Pose> gt = straight(600);
  std::vector<Pose> est;
  for (std::size_t i = 0; i < gt.size(); ++i) {
    Pose p = gt[i];
    p.linear() = Eigen::AngleAxisd(0.01 * kDeg * static_cast<double>(i), Eigen::Vector3d::UnitZ())
                     .toRotationMatrix();
    est.push_back(p);
  }
  const KittiError k = kitti_relative_error(gt, est);
  ASSERT_TRUE(k.r_rel_deg_per_100m);
  EXPECT_NEAR(*k.r_rel_deg_per_100m, 1.0, 1e-6);
  EXPECT_NEAR(relative_pose_error(gt, est).rot_rmse_deg, 0.01, 1e-9);
}

TEST(EvalMetrics, ShortRunNeedsShortSegments) {
  const std::vector<Pose> gt = straight(50);
  const KittiError standard = kitti_relative_error(gt, gt);
  EXPECT_FALSE(standard.t_rel_pct);
  EXPECT_EQ(standard.segments, 0u);
  const KittiError short_segments = kitti_relative_error(gt, gt, {10, 20}, 1);
  EXPECT_TRUE(short_segments.t_rel_pct);
  EXPECT_GT(short_segments.segments, 0u);
}

TEST(EvalMetrics, AteAlignsAwayARigidOffsetButNotNoise) {
  std::vector<Pose> gt;
  for (int i = 0; i < 200; ++i)
    gt.push_back(make_pose(0.5 * i, 3 * std::sin(0.05 * i), 0.02 * i, 0.0));
  const Pose offset = make_pose(100, -40, 7, 30 * kDeg);
  std::vector<Pose> est;
  for (const Pose& p : gt) est.push_back(offset * p);
  const AbsoluteError rigid = absolute_trajectory_error(gt, est);
  EXPECT_NEAR(rigid.rmse_m, 0.0, 1e-9);
  EXPECT_TRUE((rigid.alignment * offset).matrix().isIdentity(1e-9));
  // Alternating +-5 cm vertical jitter cannot be aligned away: ATE is 5 cm.
  for (std::size_t i = 0; i < est.size(); ++i) {
    est[i].translation() += offset.linear() * Eigen::Vector3d(0, 0, i % 2 ? 0.05 : -0.05);
  }
  const AbsoluteError jitter = absolute_trajectory_error(gt, est);
  EXPECT_NEAR(jitter.rmse_m, 0.05, 1e-3);
  EXPECT_NEAR(jitter.max_m, 0.05, 2e-3);
}

TEST(EvalTrajectory, KittiAndTumRoundTrip) {
  Trajectory t;
  for (int i = 0; i < 5; ++i) {
    t.poses.push_back(make_pose(1.5 * i, -0.25 * i, 0.125, 0.3 * i));
    t.stamps.push_back(100.0 + 0.1 * i);
  }
  for (const PoseFormat format : {PoseFormat::kKitti, PoseFormat::kTum}) {
    const Trajectory back = parse_trajectory(format_trajectory(t, format), format, "memory");
    ASSERT_EQ(back.size(), t.size());
    for (std::size_t i = 0; i < t.size(); ++i) {
      EXPECT_TRUE(back.poses[i].matrix().isApprox(t.poses[i].matrix(), 1e-8));
    }
    if (format == PoseFormat::kTum) {
      EXPECT_NEAR(back.stamps[3], 100.3, 1e-6);
    }
  }
}

TEST(EvalTrajectory, HugeTumValuesSurviveTheRoundTrip) {
  // A fixed-decimal TUM line of a 1e300 coordinate would be hundreds of
  // characters; it must still be written whole and read back exactly.
  Trajectory t;
  t.poses.push_back(make_pose(1e300, -2.5e15, 0.125, 0.3));
  t.stamps.push_back(4.0e13);
  t.poses.push_back(make_pose(1.0, 2.0, 3.0, 0.0));
  t.stamps.push_back(4.0e13 + 1);
  const Trajectory back =
      parse_trajectory(format_trajectory(t, PoseFormat::kTum), PoseFormat::kTum, "memory");
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back.poses[0].translation().x(), 1e300);
  EXPECT_EQ(back.poses[0].translation().y(), -2.5e15);
  EXPECT_EQ(back.stamps[1], 4.0e13 + 1);
  EXPECT_TRUE(back.poses[1].matrix().isApprox(t.poses[1].matrix(), 1e-8));
}

TEST(EvalTrajectory, BadLinesNameTheLine) {
  const std::string good = "1 0 0 0 0 1 0 0 0 0 1 0\n";
  try {
    parse_trajectory(good + "# comment\n\n1 0 0 0 0 1 0 x 0 0 1 0\n", PoseFormat::kKitti,
                     "est.txt");
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_STREQ(e.what(), "est.txt:4: 'x' is not a finite number");
  }
  EXPECT_THROW(parse_trajectory("1 0 0 0 0 1 0 0 0 0 1\n", PoseFormat::kKitti, "a"), InputError);
  EXPECT_THROW(parse_trajectory("2 0 0 0 0 1 0 0 0 0 1 0\n", PoseFormat::kKitti, "a"), InputError);
  EXPECT_THROW(parse_trajectory("0 1 2 3 0 0 0 0\n", PoseFormat::kTum, "a"), InputError);
  EXPECT_THROW(parse_trajectory("0 1 2 3 nan 0 0 1\n", PoseFormat::kTum, "a"), InputError);
  EXPECT_EQ(parse_trajectory("", PoseFormat::kKitti, "a").size(), 0u);
}

TEST(EvalTrajectory, KittiCalibConvertsCameraPosesToLidar) {
  const std::string calib =
      "P0: 1 0 0 0 0 1 0 0 0 0 1 0\n"
      "Tr: 0 -1 0 0.1 0 0 -1 -0.2 1 0 0 -0.3\n";
  const Pose tr = parse_kitti_calib_tr(calib, "calib.txt");
  EXPECT_NEAR(tr.translation().z(), -0.3, 1e-12);
  // A camera moving 1 m along its z (forward) is a LiDAR moving along x.
  Trajectory camera;
  camera.poses = {Pose::Identity(), make_pose(0, 0, 1, 0)};
  const Trajectory lidar = camera_to_lidar(camera, tr);
  EXPECT_TRUE(lidar.poses[1].translation().isApprox(Eigen::Vector3d(1, 0, 0), 1e-12));
  EXPECT_THROW(parse_kitti_calib_tr("P0: 1 2 3\n", "calib.txt"), InputError);
}

TEST(EvalTrajectory, AssociatesByNearestStamp) {
  Trajectory gt;
  Trajectory est;
  for (int i = 0; i < 10; ++i) {
    gt.stamps.push_back(0.1 * i);
    gt.poses.push_back(Pose::Identity());
  }
  est.stamps = {0.001, 0.301, 0.5, 2.0};
  est.poses.assign(4, Pose::Identity());
  const auto pairs = associate_by_time(gt, est, 0.02);
  ASSERT_EQ(pairs.size(), 3u);
  EXPECT_EQ(pairs[0].first, 0u);
  EXPECT_EQ(pairs[1].first, 3u);
  EXPECT_EQ(pairs[2].first, 5u);
}

TEST(EvalCli, ReportsTheContractKeys) {
  test::TempDir dir;
  Trajectory gt;
  Trajectory est;
  for (int i = 0; i < 300; ++i) {
    gt.poses.push_back(make_pose(i, 0, 0, 0));
    est.poses.push_back(make_pose(1.02 * i, 0, 0, 0));
  }
  write_trajectory(dir.file("gt.txt"), gt, PoseFormat::kKitti);
  write_trajectory(dir.file("est.txt"), est, PoseFormat::kKitti);
  const auto result = test::run_cli("eval --gt " + dir.file("gt.txt") + " --est " +
                                    dir.file("est.txt") + " --segments 50,100 --json");
  ASSERT_EQ(result.exit_code, 0) << result.err;
  const auto j = nlohmann::json::parse(result.out);
  for (const char* key : {"t_rel_pct", "r_rel_deg_per_100m", "ate_rmse_m", "rpe_trans_m",
                          "rpe_rot_deg", "segments_m"}) {
    EXPECT_TRUE(j.contains(key)) << key;
  }
  EXPECT_NEAR(j["t_rel_pct"].get<double>(), 2.0, 1e-6);
  EXPECT_EQ(j["segments_m"].size(), 2u);

  const auto missing =
      test::run_cli("eval --gt " + dir.file("none.txt") + " --est " + dir.file("est.txt"));
  EXPECT_EQ(missing.exit_code, 1);
  EXPECT_NE(missing.err.find("none.txt"), std::string::npos);
  EXPECT_EQ(test::run_cli("eval --gt " + dir.file("gt.txt")).exit_code, 2);
}

}  // namespace
}  // namespace waymark::eval
