// Odometry building blocks and the pipeline on synthetic and real scans.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <numbers>
#include <random>
#include <set>
#include <sstream>
#include <tuple>

#include "cloud/io.hpp"
#include "eval/trajectory.hpp"
#include "kitti_truth.hpp"
#include "odometry/deskew.hpp"
#include "odometry/global_init.hpp"
#include "odometry/local_map.hpp"
#include "odometry/normals.hpp"
#include "odometry/odometry.hpp"
#include "odometry/range_image.hpp"
#include "odometry/se3.hpp"
#include "odometry/voxel_hash.hpp"
#include "test_odometry_scenes.hpp"
#include "test_support.hpp"

namespace waymark::odometry {
namespace {

using test::pose_xyz_yaw;
using test::rotation_error_deg;
using test::translation_error;

TEST(OdometrySe3, ExpAndLogAreInverse) {
  Vector6d xi;
  xi << 0.3, -1.2, 0.5, 0.2, -0.4, 1.1;
  const Pose t = se3_exp(xi);
  EXPECT_TRUE(se3_log(t).isApprox(xi, 1e-9));
  EXPECT_NEAR(t.linear().determinant(), 1.0, 1e-12);
  // Half of a motion applied twice is the whole motion.
  const Pose half = scale_motion(t, 0.5);
  EXPECT_TRUE((half * half).matrix().isApprox(t.matrix(), 1e-9));
}

TEST(OdometryVoxel, DownsampleKeepsOnePointPerVoxel) {
  std::vector<Eigen::Vector3f> points;
  std::vector<std::uint32_t> all;
  std::mt19937 random(3);
  std::uniform_real_distribution<float> u(-5.0f, 5.0f);
  for (std::uint32_t i = 0; i < 20000; ++i) {
    points.emplace_back(u(random), u(random), u(random));
    all.push_back(i);
  }
  points.emplace_back(std::nanf(""), 0.0f, 0.0f);  // skipped, not a crash
  all.push_back(20000);
  VoxelIndexTable table;
  const auto kept = voxel_downsample(points, all, 1.0f, table);
  std::set<std::tuple<int, int, int>> cells;
  for (const auto i : kept) {
    const auto c = voxel_coords(points[i], 1.0f);
    ASSERT_TRUE(c);
    EXPECT_TRUE(cells.insert({c->x(), c->y(), c->z()}).second) << "two points in one voxel";
  }
  EXPECT_EQ(cells.size(), 1000u);  // 10 x 10 x 10 cells, all hit by 20000 points
}

TEST(OdometryLocalMap, NearestMatchesBruteForceWithinReach) {
  LocalMapConfig config;
  config.voxel_size = 0.5;
  config.max_points_per_voxel = 30;
  LocalMap map(config);
  std::mt19937 random(5);
  std::uniform_real_distribution<float> u(-4.0f, 4.0f);
  std::vector<Eigen::Vector3f> stored;
  for (int i = 0; i < 4000; ++i) {
    const Eigen::Vector3f p(u(random), u(random), u(random));
    if (map.add(p, Eigen::Vector3f::UnitZ(), 1)) stored.push_back(p);
  }
  ASSERT_EQ(map.point_count(), stored.size());
  for (int q = 0; q < 300; ++q) {
    const Eigen::Vector3f query(u(random), u(random), u(random));
    float best = std::numeric_limits<float>::max();
    for (const auto& p : stored) best = std::min(best, (p - query).squaredNorm());
    const auto found = map.nearest(query, 0.25f);  // within one voxel: always searched
    if (best < 0.25f) {
      ASSERT_GE(found.index, 0);
      EXPECT_FLOAT_EQ(found.distance_sq, best);
    } else {
      EXPECT_LT(found.index, 0);
    }
  }
}

TEST(OdometryLocalMap, MemoryIsBounded) {
  LocalMapConfig config;
  config.voxel_size = 1.0;
  config.max_points_per_voxel = 4;
  config.max_distance = 10.0;
  config.max_voxels = 50;
  LocalMap map(config);
  std::mt19937 random(9);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  for (int i = 0; i < 1000; ++i)
    map.add({u(random), u(random), u(random)}, Eigen::Vector3f::UnitZ(), 1);
  EXPECT_EQ(map.voxel_count(), 1u);
  EXPECT_LE(map.point_count(), 4u);  // one voxel holds at most its cap

  map.clear();
  for (int x = -30; x <= 30; ++x) map.add({x + 0.5f, 0.5f, 0.5f}, Eigen::Vector3f::UnitZ(), 1);
  map.prune(Eigen::Vector3d::Zero(), 1);
  EXPECT_LE(map.voxel_count(), 21u);  // beyond 10 m dropped
  map.prune(Eigen::Vector3d::Zero(), 2);
  for (int x = -5; x <= 5; ++x) {
    for (int y = -5; y <= 5; ++y) map.add({x + 0.5f, y + 0.5f, 0.5f}, Eigen::Vector3f::UnitZ(), 2);
  }
  map.prune(Eigen::Vector3d::Zero(), 3);
  EXPECT_LE(map.voxel_count(), 50u);  // the voxel cap, nearest kept
  EXPECT_GE(map.nearest({0.5f, 0.5f, 0.5f}, 0.01f).index, 0);
}

TEST(OdometryLocalMap, SubMapKeepsOnlyRecentFrames) {
  LocalMapConfig config;
  config.voxel_size = 0.1;
  config.max_age_frames = 3;
  LocalMap map(config);
  for (std::uint32_t frame = 1; frame <= 6; ++frame) {
    map.add({static_cast<float>(frame), 0.0f, 0.0f}, Eigen::Vector3f::UnitZ(), frame);
    map.prune(Eigen::Vector3d::Zero(), frame);
  }
  EXPECT_EQ(map.point_count(), 4u);  // frames 3..6
  EXPECT_LT(map.nearest({1.0f, 0.0f, 0.0f}, 0.01f).index, 0);
  EXPECT_GE(map.nearest({6.0f, 0.0f, 0.0f}, 0.01f).index, 0);
}

TEST(OdometryRangeImage, FastAtan2IsAccurate) {
  for (double a = -3.1; a < 3.1; a += 0.01) {
    const float y = static_cast<float>(std::sin(a) * 7.0);
    const float x = static_cast<float>(std::cos(a) * 7.0);
    EXPECT_NEAR(fast_atan2(y, x), std::atan2(y, x), 2e-5);
  }
}

// A wall 8 m ahead in front of a hall wall at 30 m: at the wall's top edge
// the range jumps by 22 m. Edge-aware links keep the normals of the wall's
// edge rows clean; plain PCA of the same neighbourhood loses most of them.
TEST(OdometryNormals, RangeImageNormalsDoNotBlurAcrossDepthEdges) {
  test::Scene scene;
  scene.boxes.push_back({{-30, -30, -1.5}, {30, 30, 10}, true});
  scene.boxes.push_back({{8, -6, -1.5}, {8.5, 6, 1.0}, false});
  test::ScannerModel model;
  model.rows = 64;
  model.cols = 2048;
  model.noise_m = 0.003;
  const PointCloud cloud = test::scan_at(scene, Pose::Identity(), model, 1);
  std::vector<std::uint32_t> all(cloud.size());
  for (std::uint32_t i = 0; i < all.size(); ++i) all[i] = i;
  RangeImageConfig image_config;
  image_config.rows = 64;
  image_config.cols = 2048;
  RangeImage image;
  image.build(cloud.xyz, all, image_config);

  // Share of points with a valid normal within 11 degrees of the truth.
  auto share_good = [&](const RangeNormalConfig& config, auto&& selected,
                        const Eigen::Vector3f& truth) {
    std::vector<Eigen::Vector3f> normals;
    range_image_normals(image, cloud.xyz, all, config, normals);
    std::size_t count = 0;
    std::size_t good = 0;
    for (std::size_t i = 0; i < cloud.size(); ++i) {
      if (!selected(cloud.xyz[i])) continue;
      ++count;
      if (!normals[i].isZero()) {
        EXPECT_NEAR(normals[i].norm(), 1.0f, 1e-4f);
        EXPECT_LE(normals[i].dot(cloud.xyz[i]), 0.0f) << "normals face the sensor";
      }
      if (std::abs(normals[i].dot(truth)) > 0.98f) ++good;
    }
    EXPECT_GT(count, 40u);
    return static_cast<double>(good) / static_cast<double>(std::max<std::size_t>(count, 1));
  };
  const auto wall_top = [](const Eigen::Vector3f& p) {
    return std::abs(p.x() - 8.0f) < 0.02f && std::abs(p.y()) < 5.0f && p.z() > 0.5f;
  };
  const auto far_wall_above = [](const Eigen::Vector3f& p) {
    return std::abs(p.x() - 30.0f) < 0.05f && std::abs(p.y()) < 5.0f && p.z() > 3.6f &&
           p.z() < 5.0f;
  };
  RangeNormalConfig edge_aware;
  RangeNormalConfig plain;
  plain.link_centre = 1e9f;  // every link at full strength
  const double edge_wall = share_good(edge_aware, wall_top, Eigen::Vector3f::UnitX());
  const double plain_wall = share_good(plain, wall_top, Eigen::Vector3f::UnitX());
  const double edge_far = share_good(edge_aware, far_wall_above, Eigen::Vector3f::UnitX());
  const double plain_far = share_good(plain, far_wall_above, Eigen::Vector3f::UnitX());
  EXPECT_GT(edge_wall, 0.9);
  EXPECT_GT(edge_far, 0.8);
  EXPECT_GT(edge_wall, plain_wall + 0.15);
  EXPECT_GT(edge_far, plain_far + 0.15);
}

TEST(OdometryDeskew, TimeDeskewUndoesMotionDuringTheSweep) {
  const test::Scene scene = test::hall_scene();
  test::ScannerModel model;
  model.noise_m = 0.0;
  Vector6d twist;
  twist << 1.5, 0.2, 0.0, 0.0, 0.0, 0.3;  // per sweep: 1.5 m forward, 17 degrees of yaw
  const PointCloud moving = test::scan(scene, Pose::Identity(), twist, model, 1, 0.0);
  std::vector<std::uint32_t> all(moving.size());
  for (std::uint32_t i = 0; i < all.size(); ++i) all[i] = i;
  DeskewConfig config;
  config.reference = 0.5;
  const SweepTiming timing = sweep_timing(moving, all, config);
  ASSERT_EQ(timing.fractions.size(), moving.size());
  EXPECT_NEAR(timing.duration_s, 0.1, 0.001);
  std::vector<Eigen::Vector3f> points = moving.xyz;
  deskew_points(points, timing.fractions, se3_exp(twist), config.reference);
  // Where each point really is, from its firing time, seen from mid-sweep.
  const Pose mid_inverse = se3_exp(0.5 * twist).inverse();
  double raw_error = 0.0;
  double fixed_error = 0.0;
  for (std::size_t i = 0; i < points.size(); ++i) {
    const Pose at_firing = se3_exp(moving.time[i] / model.sweep_s * twist);
    const Eigen::Vector3d truth = mid_inverse * (at_firing * moving.xyz[i].cast<double>());
    fixed_error = std::max(fixed_error, (points[i].cast<double>() - truth).norm());
    raw_error = std::max(raw_error, (moving.xyz[i].cast<double>() - truth).norm());
  }
  EXPECT_LT(fixed_error, 0.02);  // sweep fractions are quantised to 1/1024
  EXPECT_GT(raw_error, 1.0);
}

OdometryConfig synthetic_config() {
  OdometryConfig c = OdometryConfig::spinning();
  c.voxel_size_m = 0.5;
  c.range_image.rows = 32;
  c.range_image.cols = 1024;
  return c;
}

// A drive through the hall at constant velocity: every frame tracked, the
// pose within a centimetre-level of the truth, keyframes by distance.
TEST(OdometryPipeline, TracksSyntheticDriveWithConstantVelocity) {
  const test::Scene scene = test::hall_scene();
  const test::ScannerModel model;
  OdometryConfig config = synthetic_config();
  config.keyframe_distance_m = 0.5;
  Odometry odometry(config);
  const Pose step = pose_xyz_yaw(0.2, 0.03, 0.0, 2.0);
  Pose truth = pose_xyz_yaw(-4, 1, 0, 10);
  const Pose first = truth;
  int keyframes = 0;
  FrameResult r;
  for (int frame = 0; frame < 12; ++frame) {
    r = odometry.register_scan(test::scan_at(scene, truth, model, 100 + frame, 0.1 * (frame + 1)));
    EXPECT_FALSE(r.failed()) << "frame " << frame << ": " << r.error;
    EXPECT_FALSE(r.has(kDegenerate)) << "frame " << frame;
    const Pose expected = first.inverse() * truth;
    EXPECT_LT(translation_error(expected, r.pose), 0.03) << "frame " << frame;
    EXPECT_LT(rotation_error_deg(expected, r.pose), 0.2) << "frame " << frame;
    if (frame >= 3) {
      EXPECT_LE(r.iterations, 12) << "the prediction should start ICP close";
    }
    keyframes += r.keyframe ? 1 : 0;
    truth = truth * step;
  }
  // 11 steps of 0.2 m with a keyframe every 0.5 m: the first, then about every third.
  EXPECT_GE(keyframes, 4);
  EXPECT_LE(keyframes, 6);
  EXPECT_GT(odometry.local_map().point_count(), 1000u);
}

// A sparse scan (16 beams) leaves too few points at the configured grid:
// the session's grid is made finer until it keeps min_source_points, once,
// at the first usable scan; a dense one (64 beams) keeps the grid it was
// given, and a near-empty first scan does not drive the grid to its finest.
TEST(OdometryPipeline, GridIsRefinedForSparseScansOnly) {
  const test::Scene scene = test::hall_scene();
  const Pose pose = pose_xyz_yaw(-4, 1, 0, 10);
  OdometryConfig config = synthetic_config();
  config.voxel_size_m = 1.0;
  config.min_source_points = 3500;

  // 32k points: ~2300 left on the 1 m grid.
  test::ScannerModel sparse;
  sparse.rows = 16;
  sparse.cols = 2048;
  Odometry refined(config);
  const FrameResult first = refined.register_scan(test::scan_at(scene, pose, sparse, 1, 0.1));
  ASSERT_FALSE(first.failed()) << first.error;
  EXPECT_GE(first.source_points, 3500u);
  EXPECT_LT(refined.config().source_sample_factor, config.source_sample_factor);
  const double session_factor = refined.config().source_sample_factor;
  const FrameResult second = refined.register_scan(
      test::scan_at(scene, pose * pose_xyz_yaw(0.2, 0, 0, 1), sparse, 2, 0.2));
  EXPECT_FALSE(second.failed()) << second.error;
  EXPECT_DOUBLE_EQ(refined.config().source_sample_factor, session_factor)
      << "fixed for the session";
  refined.reset();
  EXPECT_DOUBLE_EQ(refined.config().source_sample_factor, config.source_sample_factor)
      << "reset returns to the grid asked for";

  test::ScannerModel dense;
  dense.rows = 64;
  dense.cols = 2048;
  // 131k points: ~3800 left on the 1 m grid.
  config.min_source_points = 3500;
  Odometry kept(config);
  const FrameResult r = kept.register_scan(test::scan_at(scene, pose, dense, 3, 0.1));
  ASSERT_FALSE(r.failed()) << r.error;
  EXPECT_GE(r.source_points, 3500u);
  EXPECT_DOUBLE_EQ(kept.config().voxel_size_m, 1.0);
  EXPECT_DOUBLE_EQ(kept.config().source_sample_factor, config.source_sample_factor);

  PointCloud tiny = test::scan_at(scene, pose, sparse, 4, 0.1);
  tiny.xyz.resize(400);
  tiny.ring.resize(400);
  config.min_source_points = 100000;
  Odometry guarded(config);
  guarded.register_scan(tiny);
  EXPECT_GT(guarded.config().voxel_size_m, 0.25 * config.voxel_size_m + 1e-9)
      << "400 points must not put the session on the finest grid";
}

// 10 m/s and 20 deg/s: 1 m and 2 degrees of motion within every sweep.
// With per-point time the drift is millimetres; without deskew it is
// centimetres and grows.
TEST(OdometryPipeline, DeskewsScansWithPerPointTime) {
  const test::Scene scene = test::hall_scene();
  test::ScannerModel model;
  model.noise_m = 0.005;
  Vector6d twist;
  twist << 1.0, 0.0, 0.0, 0.0, 0.0, 0.035;
  auto drive = [&](DeskewMode mode) {
    OdometryConfig config = synthetic_config();
    config.deskew.mode = mode;
    Odometry odometry(config);
    Pose start = pose_xyz_yaw(-6, 0, 0, 0);
    const Pose first = start;  // poses refer to the sweep start
    double worst = 0.0;
    for (int frame = 0; frame < 8; ++frame) {
      const FrameResult r = odometry.register_scan(
          test::scan(scene, start, twist, model, 7 + frame, 0.1 * (frame + 1)));
      EXPECT_FALSE(r.failed()) << r.error;
      if (frame >= 1) {
        EXPECT_EQ(r.has(kDeskewed), mode != DeskewMode::kOff);
      }
      const Pose expected = first.inverse() * start;
      worst = std::max(
          worst, translation_error(expected, r.pose) + 0.1 * rotation_error_deg(expected, r.pose));
      start = start * se3_exp(twist);
    }
    return worst;  // metres plus 10 cm per degree
  };
  const double deskewed = drive(DeskewMode::kAuto);
  const double raw = drive(DeskewMode::kOff);
  EXPECT_LT(deskewed, 0.012);
  EXPECT_GT(raw, 3.0 * deskewed);
}

TEST(OdometryPipeline, ProjectiveAssociationTracksToo) {
  const test::Scene scene = test::hall_scene();
  OdometryConfig config = synthetic_config();
  config.association = Association::kProjective;
  Odometry odometry(config);
  const Pose first = pose_xyz_yaw(0, -2, 0, -20);
  Pose truth = first;
  FrameResult r;
  for (int frame = 0; frame < 6; ++frame) {
    if (frame > 0) truth = truth * pose_xyz_yaw(0.25, 0.0, 0.0, 1.5);
    r = odometry.register_scan(test::scan_at(scene, truth, {}, 40 + frame));
    ASSERT_FALSE(r.failed()) << r.error;
  }
  const Pose expected = first.inverse() * truth;
  EXPECT_LT(translation_error(expected, r.pose), 0.04);
  EXPECT_LT(rotation_error_deg(expected, r.pose), 0.25);
}

TEST(OdometryPipeline, PoseSourcePriorIsTheInitialValue) {
  const test::Scene scene = test::hall_scene();
  Odometry odometry(synthetic_config());
  odometry.register_scan(test::scan_at(scene, Pose::Identity(), {}, 1));
  // A jump the constant-velocity model cannot know about, given as a prior
  // a little off the truth: ICP starts there and corrects it.
  const Pose truth = pose_xyz_yaw(3.0, 1.0, 0.0, 25.0);
  const Pose prior = truth * pose_xyz_yaw(0.15, -0.1, 0.0, 1.0);
  const FrameResult r = odometry.register_scan(test::scan_at(scene, truth, {}, 2), prior);
  ASSERT_FALSE(r.failed()) << r.error;
  EXPECT_TRUE(r.has(kUsedPrior));
  EXPECT_LT(translation_error(truth, r.pose), 0.03);
  EXPECT_LT(rotation_error_deg(truth, r.pose), 0.2);
}

// A prior with its uncertainty is fused into ICP: in the corridor (nothing
// fixes the axis) a loose one still keeps its along-axis value, while the
// scans decide the lateral offset; in the hall a loose prior 15 cm off gives
// way to the scans and a tight one holds.
TEST(OdometryPipeline, FusedPriorWeighsAgainstTheScan) {
  const auto run = [](const test::Scene& scene, const Pose& truth, const PosePrior& prior) {
    Odometry odometry(synthetic_config());
    odometry.register_scan(test::scan_at(scene, Pose::Identity(), {}, 1));
    return odometry.register_scan(test::scan_at(scene, truth, {}, 2), prior);
  };
  const Pose truth = pose_xyz_yaw(0.8, 0.1, 0.0, 2.0);
  const Pose off = pose_xyz_yaw(0.5, 0.25, 0.05, 4.0);
  const FrameResult corridor = run(test::corridor_scene(), truth, PosePrior{off, 0.5, 0.1});
  ASSERT_FALSE(corridor.failed()) << corridor.error;
  EXPECT_TRUE(corridor.has(kUsedPrior));
  EXPECT_NEAR(corridor.pose.translation().x(), 0.5, 0.02) << "slid along the corridor";
  EXPECT_NEAR(corridor.pose.translation().y(), 0.1, 0.02) << "the walls fix the lateral offset";

  const test::Scene hall = test::hall_scene();
  const Pose hall_truth = pose_xyz_yaw(0.6, 0.2, 0.0, 3.0);
  const Pose hall_prior = hall_truth * pose_xyz_yaw(0.15, -0.1, 0.0, 1.0);
  const FrameResult loose = run(hall, hall_truth, PosePrior{hall_prior, 1.0, 0.2});
  ASSERT_FALSE(loose.failed()) << loose.error;
  EXPECT_LT(translation_error(hall_truth, loose.pose), 0.03);
  EXPECT_LT(rotation_error_deg(hall_truth, loose.pose), 0.2);
  const FrameResult tight = run(hall, hall_truth, PosePrior{hall_prior, 1e-4, 1e-5});
  EXPECT_LT(translation_error(hall_prior, tight.pose), 0.01) << "a 0.1 mm prior must hold";
}

TEST(OdometryGlobalInit, FpfhRansacFindsALargeRotation) {
  const test::Scene room = test::room_scene();
  const Pose a = pose_xyz_yaw(-0.4, 0.25, 0.1, -5);
  const Pose b = a * pose_xyz_yaw(0.05, 0.02, 0, 35);
  auto oriented = [](const PointCloud& cloud) {
    OrientedPoints o;
    std::vector<std::uint32_t> all;
    for (std::uint32_t i = 0; i < cloud.size(); ++i) {
      if (cloud.xyz[i].norm() < 3.5f) all.push_back(i);
    }
    VoxelIndexTable table;
    for (const auto i : voxel_downsample(cloud.xyz, all, 0.08f, table))
      o.points.push_back(cloud.xyz[i]);
    std::vector<std::uint32_t> own(o.points.size());
    for (std::uint32_t i = 0; i < own.size(); ++i) own[i] = i;
    KnnNormalConfig normal_config;
    normal_config.radius = 0.2f;
    normal_config.neighbours = 20;
    normal_config.max_curvature = 0.15f;
    knn_normals(o.points, own, own, normal_config, o.normals);
    return o;
  };
  const OrientedPoints target = oriented(test::scan_at(room, a, test::depth_camera(), 1));
  const OrientedPoints source = oriented(test::scan_at(room, b, test::depth_camera(), 2));
  GlobalInitConfig config;
  config.voxel_m = 0.08;
  const auto match = match_fpfh(source, target, config);
  ASSERT_TRUE(match);
  const Pose truth = a.inverse() * b;
  // Coarse, for ICP to refine: a few voxels and degrees off a 35 degree turn.
  EXPECT_LT(translation_error(truth, match->target_from_source), 0.3);
  EXPECT_LT(rotation_error_deg(truth, match->target_from_source), 10.0);
  EXPECT_GE(match->inliers, config.min_inliers);
}

TEST(OdometryGlobalInit, FitRigidRecoversAKnownTransform) {
  const Pose truth =
      pose_xyz_yaw(1.0, -2.0, 0.5, 70) * Pose(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitX()));
  std::vector<Eigen::Vector3d> src = {{0, 0, 0}, {1, 0, 0}, {0, 2, 0}, {0, 0, 3}, {1, 1, 1}};
  std::vector<Eigen::Vector3d> dst;
  for (const auto& p : src) dst.push_back(truth * p);
  EXPECT_TRUE(fit_rigid(src, dst).matrix().isApprox(truth.matrix(), 1e-9));
}

// The hand-held profile in a furnished room: 3 cm grid, 3.5 m crop, a
// sudden 35 degree turn the constant-velocity prior cannot predict. FPFH +
// RANSAC initialises that frame and ICP refines it.
TEST(OdometryPipeline, SolidStateProfileRecoversFromAFailedPrior) {
  const test::Scene room = test::room_scene();
  OdometryConfig config = OdometryConfig::solid_state();
  config.map_max_age_frames = 0;  // a session map, to check its bound below
  Odometry odometry(config);
  const Pose first = pose_xyz_yaw(-0.5, 0.2, 0.1, -20);
  Pose truth = first;
  bool used_global = false;
  for (int frame = 0; frame < 8; ++frame) {
    if (frame > 0) truth = truth * pose_xyz_yaw(0.02, 0.01, 0, frame == 6 ? 35.0 : 3.0);
    const FrameResult r =
        odometry.register_scan(test::scan_at(room, truth, test::depth_camera(), 10 + frame));
    ASSERT_FALSE(r.failed()) << "frame " << frame << ": " << r.error;
    if (frame == 6) {
      EXPECT_TRUE(r.has(kGlobalInit));
    }
    used_global |= r.has(kGlobalInit);
    const Pose expected = first.inverse() * truth;
    EXPECT_LT(translation_error(expected, r.pose), 0.01) << "frame " << frame;
    EXPECT_LT(rotation_error_deg(expected, r.pose), 0.2) << "frame " << frame;
  }
  EXPECT_TRUE(used_global);
  // The session map is bounded by its voxels: the same room seen eight
  // times does not hold eight frames' points.
  EXPECT_LT(odometry.local_map().point_count(), 4u * 7000u);
}

// The real KITTI pair against the official ground truth, asserted with a
// loose margin (bench_odometry measures about 1 cm / 0.02 degrees;
// test_odometry_real.cpp holds the tighter goals).
TEST(OdometryReal, KittiPair94To95MatchesGroundTruth) {
  WAYMARK_SHARED_FILE(scan94, "kitti00/velodyne/000094.bin");
  WAYMARK_SHARED_FILE(scan95, "kitti00/velodyne/000095.bin");
  WAYMARK_SHARED_FILE(poses_file, "kitti00/poses_00.txt");
  WAYMARK_SHARED_FILE(calib_file, "kitti00/calib_00.txt");
  const Pose gt = test::kitti_lidar_relative_pose(poses_file.parent_path(), 94, 95);

  OdometryConfig config = OdometryConfig::spinning();
  config.range_image.rows = 64;
  config.range_image.cols = 2048;
  Odometry odometry(config);
  const FrameResult first = odometry.register_scan(io::read_cloud(scan94.string()).cloud);
  EXPECT_TRUE(first.has(kFirstFrame));
  EXPECT_TRUE(first.keyframe);
  const FrameResult second = odometry.register_scan(io::read_cloud(scan95.string()).cloud);
  ASSERT_FALSE(second.failed()) << second.error;
  EXPECT_FALSE(second.has(kDegenerate));
  EXPECT_LT(translation_error(gt, second.pose), 0.025);
  EXPECT_LT(rotation_error_deg(gt, second.pose), 0.05);
  EXPECT_GT(second.inlier_ratio, 0.6);
}

}  // namespace
}  // namespace waymark::odometry
