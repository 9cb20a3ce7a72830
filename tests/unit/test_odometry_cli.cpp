// `waymark odometry` on a synthetic KITTI-layout sequence, with `waymark
// eval` scoring its output.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "cloud/io.hpp"
#include "eval/trajectory.hpp"
#include "test_odometry_scenes.hpp"
#include "test_support.hpp"

namespace waymark {
namespace {

using odometry::Pose;

// Writes `frames` scans of the hall along a gentle curve as
// DIR/velodyne/NNNNNN.bin with DIR/times.txt, and the true poses (in the
// first scan's frame) as DIR/gt.txt.
void write_sequence(const std::filesystem::path& dir, int frames) {
  std::filesystem::create_directories(dir / "velodyne");
  const test::Scene scene = test::hall_scene();
  const Pose first = test::pose_xyz_yaw(-5, 0, 0, 5);
  Pose truth = first;
  eval::Trajectory gt;
  std::ofstream times(dir / "times.txt");
  for (int i = 0; i < frames; ++i) {
    char name[32];
    std::snprintf(name, sizeof name, "%06d.bin", i);
    io::write_cloud((dir / "velodyne" / name).string(), test::scan_at(scene, truth, {}, 50 + i));
    gt.poses.push_back(first.inverse() * truth);
    times << 0.1 * i << "\n";
    truth = truth * test::pose_xyz_yaw(0.3, 0.0, 0.0, 1.5);
  }
  eval::write_trajectory((dir / "gt.txt").string(), gt, eval::PoseFormat::kKitti);
}

nlohmann::json parse_json(const test::CommandResult& r) {
  EXPECT_EQ(r.exit_code, 0) << r.err;
  return nlohmann::json::parse(r.out);
}

TEST(OdometryCli, WritesOnePosePerScanAndEvalScoresThem) {
  test::TempDir dir;
  write_sequence(dir.path(), 6);
  const std::string poses = dir.file("poses.txt");
  const auto j = parse_json(test::run_cli(
      "odometry " + dir.path().string() +
      " --profile spinning --rows 32 --cols 1024 --voxel 0.5 --out " + poses + " --json"));
  for (const char* key : {"frames", "ms_per_frame_median", "ms_per_frame_p99", "failed_frames"}) {
    EXPECT_TRUE(j.contains(key)) << key;
  }
  EXPECT_EQ(j["frames"], 6);
  EXPECT_EQ(j["failed_frames"], 0);
  EXPECT_GT(j["ms_per_frame_median"].get<double>(), 0.0);
  EXPECT_GE(j["keyframes"].get<int>(), 2);
  const auto written = eval::read_trajectory(poses, eval::PoseFormat::kKitti);
  ASSERT_EQ(written.size(), 6u);

  const auto e = parse_json(test::run_cli("eval --gt " + dir.file("gt.txt") + " --est " + poses +
                                          " --segments 1 --step 1 --json"));
  EXPECT_LT(e["ate_rmse_m"].get<double>(), 0.03);
  EXPECT_LT(e["rpe_trans_m"].get<double>(), 0.03);
  EXPECT_LT(e["rpe_rot_deg"].get<double>(), 0.2);
}

TEST(OdometryCli, AnUnreadableScanIsReportedAndTheSessionGoesOn) {
  test::TempDir dir;
  write_sequence(dir.path(), 5);
  // Frame 2 becomes 7 bytes: not a whole KITTI point.
  std::ofstream(dir.path() / "velodyne" / "000002.bin", std::ios::binary | std::ios::trunc)
      << "garbage";
  const std::string poses = dir.file("poses.txt");
  const auto r = test::run_cli("odometry " + dir.path().string() +
                               " --rows 32 --cols 1024 --voxel 0.5 --out " + poses + " --json");
  const auto j = parse_json(r);
  EXPECT_EQ(j["frames"], 5);
  EXPECT_EQ(j["failed_frames"], 1);
  ASSERT_EQ(j["failed"].size(), 1u);
  EXPECT_EQ(j["failed"][0]["frame"], 2);
  EXPECT_NE(r.err.find("000002.bin"), std::string::npos) << r.err;
  EXPECT_EQ(eval::read_trajectory(poses, eval::PoseFormat::kKitti).size(), 5u);
}

// The new counts are in the JSON; with no frame registered (every scan
// unreadable) the poses are still written but the command exits 1.
TEST(OdometryCli, SlidAndRecoveredCountsAndExitOneWhenNothingRegistered) {
  test::TempDir dir;
  write_sequence(dir.path(), 4);
  const std::string poses = dir.file("poses.txt");
  const auto j =
      parse_json(test::run_cli("odometry " + dir.path().string() +
                               " --rows 32 --cols 1024 --voxel 0.5 --out " + poses + " --json"));
  EXPECT_EQ(j["slid_frames"], 0);
  EXPECT_TRUE(j.contains("recovered_frames"));
  EXPECT_EQ(j["registered_frames"], 4);
  for (int i = 0; i < 4; ++i) {
    char name[32];
    std::snprintf(name, sizeof name, "%06d.bin", i);
    std::ofstream(dir.path() / "velodyne" / name, std::ios::binary | std::ios::trunc) << "garbage";
  }
  const auto r = test::run_cli("odometry " + dir.path().string() + " --out " + poses + " --json");
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("no frame registered"), std::string::npos) << r.err;
  const auto none = nlohmann::json::parse(r.out);
  EXPECT_EQ(none["registered_frames"], 0);
  EXPECT_EQ(none["failed_frames"], 4);
  EXPECT_EQ(eval::read_trajectory(poses, eval::PoseFormat::kKitti).size(), 4u);
}

// The true poses as a fused prior (--prior with its sigmas) are followed;
// sigmas without a prior file, or only one of them, are a usage error.
TEST(OdometryCli, FusedPriorFileIsFollowed) {
  test::TempDir dir;
  write_sequence(dir.path(), 4);
  const std::string poses = dir.file("poses.txt");
  const std::string common = "odometry " + dir.path().string() +
                             " --profile spinning --rows 32 --cols 1024 --voxel 0.5 --out " + poses;
  const auto j = parse_json(test::run_cli(common + " --prior " + dir.file("gt.txt") +
                                          " --prior-sigma-m 0.05 --prior-sigma-deg 0.5 --json"));
  EXPECT_EQ(j["failed_frames"], 0);
  const auto e = parse_json(test::run_cli("eval --gt " + dir.file("gt.txt") + " --est " + poses +
                                          " --segments 1 --step 1 --json"));
  EXPECT_LT(e["ate_rmse_m"].get<double>(), 0.03);

  const auto no_file = test::run_cli(common + " --prior-sigma-m 0.05 --prior-sigma-deg 0.5");
  EXPECT_EQ(no_file.exit_code, 2);
  EXPECT_NE(no_file.err.find("--prior-sigma-m"), std::string::npos) << no_file.err;
  EXPECT_EQ(
      test::run_cli(common + " --prior " + dir.file("gt.txt") + " --prior-sigma-m 0.05").exit_code,
      2);

  // A prior file that does not have one pose per scan names itself and both counts.
  std::ofstream(dir.file("short.txt")) << "1 0 0 0 0 1 0 0 0 0 1 0\n";
  const auto short_file = test::run_cli(common + " --prior " + dir.file("short.txt"));
  EXPECT_EQ(short_file.exit_code, 1);
  EXPECT_NE(short_file.err.find("short.txt"), std::string::npos) << short_file.err;
  EXPECT_NE(short_file.err.find("1 poses for 4 scans"), std::string::npos) << short_file.err;
}

TEST(OdometryCli, BadUsageAndMissingInput) {
  test::TempDir dir;
  EXPECT_EQ(
      test::run_cli("odometry " + dir.path().string() + " --profile fast --out x.txt").exit_code,
      2);
  EXPECT_EQ(test::run_cli("odometry " + dir.path().string()).exit_code, 2);  // no --out
  const auto missing =
      test::run_cli("odometry " + dir.file("nope") + " --out " + dir.file("p.txt"));
  EXPECT_EQ(missing.exit_code, 1);
  EXPECT_NE(missing.err.find("nope"), std::string::npos);
  const auto empty =
      test::run_cli("odometry " + dir.path().string() + " --out " + dir.file("p.txt"));
  EXPECT_EQ(empty.exit_code, 1);
  EXPECT_NE(empty.err.find("no point cloud files"), std::string::npos) << empty.err;
}

}  // namespace
}  // namespace waymark
