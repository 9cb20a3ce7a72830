// Place recognition and the pose graph on the real scans under shared data,
// through the CLI a user runs (`waymark map build`, `map poses`, `map
// query`). Skipped when the data is absent. The scans stay where they are:
// each session's folder holds links to them.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "eval/metrics.hpp"
#include "eval/trajectory.hpp"
#include "reference_poses.hpp"
#include "test_support.hpp"

namespace waymark {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using Pose = Eigen::Isometry3d;

json run_json(const std::string& args) {
  const test::CommandResult r = test::run_cli(args + " --json");
  EXPECT_EQ(r.exit_code, 0) << args << "\n" << r.err;
  return r.exit_code == 0 ? json::parse(r.out) : json::object();
}

std::string shell_quoted(const std::string& path) {
  return "'" + path + "'";
}

// A session's folder: links to frames first..last of the hand-held walk.
std::string link_frames(const test::TempDir& dir, const std::string& name, int first, int last) {
  const fs::path folder = dir.file(name);
  fs::create_directories(folder);
  for (int frame = first; frame <= last; ++frame) {
    const std::string file = "full" + std::to_string(frame) + ".pcd";
    fs::create_symlink(test::shared_data() / "ouster-handheld" / file, folder / file);
  }
  return folder.string();
}

Pose matrix_pose(const json& m) {
  Pose p = Pose::Identity();
  for (int k = 0; k < 12; ++k) p.matrix()(k / 4, k % 4) = m.at(k).get<double>();
  return p;
}

// The walk's three stretches as three sessions of one map: frames 0-9 and
// 20-29 start at the same spot (the scanner barely moves until frame 22),
// 40-79 starts about 5 m on and turns up to 43 degrees a frame. Place
// recognition must join them: each session alone starts at its own origin,
// so without the joins the 60 poses sit metres apart from the reference
// (measured with --loops off: 2.06 m ATE after alignment). Measured joined:
// 24 loops, ATE 1.48 cm (max 3.1 cm) over all 60 poses after one rigid
// alignment; in the first scan's frame, without alignment, the worst pose
// is 7.7 cm off. The reference is of LIO quality (BALM's input), not
// independent truth, so the bounds leave it room.
TEST(RealPlaces, ThreeStretchesOfTheHandheldWalkJoinInOneMap) {
  WAYMARK_SHARED_FILE(csv, "ouster-handheld/alidarPose.csv");
  WAYMARK_SHARED_FILE(last, "ouster-handheld/full79.pcd");
  const std::vector<Pose> reference = test::handheld_reference_poses(csv);
  ASSERT_GE(reference.size(), 80u);
  test::TempDir dir;
  struct Stretch {
    int first;
    int last;
    std::string folder;
  };
  std::vector<Stretch> stretches = {{0, 9, ""}, {20, 29, ""}, {40, 79, ""}};
  std::string inputs;
  for (Stretch& s : stretches) {
    s.folder = link_frames(dir, "frames" + std::to_string(s.first), s.first, s.last);
    inputs += shell_quoted(s.folder) + " ";
  }
  const std::string store = dir.file("walk.db");
  const json built =
      run_json("map build " + inputs + "--store " + shell_quoted(store) + " --map hall");
  ASSERT_EQ(built.value("sessions", 0), 3) << built.dump();
  EXPECT_EQ(built["failed_frames"], 0);
  EXPECT_GE(built["loops"].get<int>(), 6) << built.dump();

  std::vector<Pose> mapped;
  std::vector<Pose> truth;
  const Pose first_inverse = reference[0].inverse();
  double worst_unaligned_m = 0.0;
  for (std::size_t s = 0; s < stretches.size(); ++s) {
    const std::string poses = dir.file("session" + std::to_string(s) + ".txt");
    run_json("map poses --store " + shell_quoted(store) + " --map hall --session " +
             std::to_string(built["session_ids"][s].get<long>()) + " --frame map --out " +
             shell_quoted(poses));
    const std::vector<Pose> session = eval::read_trajectory(poses, eval::PoseFormat::kKitti).poses;
    ASSERT_EQ(session.size(), static_cast<std::size_t>(stretches[s].last - stretches[s].first + 1));
    for (std::size_t i = 0; i < session.size(); ++i) {
      const Pose& ref = reference[static_cast<std::size_t>(stretches[s].first) + i];
      mapped.push_back(session[i]);
      truth.push_back(ref);
      // The map's frame is the first session's first scan.
      worst_unaligned_m =
          std::max(worst_unaligned_m,
                   (session[i].translation() - (first_inverse * ref).translation()).norm());
    }
  }
  const eval::AbsoluteError ate = eval::absolute_trajectory_error(truth, mapped);
  RecordProperty("ate_m", std::to_string(ate.rmse_m));
  std::printf("three sessions joined: %d loops, ATE %.4f m (max %.4f), worst unaligned %.4f m\n",
              built["loops"].get<int>(), ate.rmse_m, ate.max_m, worst_unaligned_m);
  EXPECT_LT(ate.rmse_m, 0.03);
  EXPECT_LT(ate.max_m, 0.06);
  EXPECT_LT(worst_unaligned_m, 0.15);
}

// KITTI 00: scan 95 queried against a map holding scan 94 is found, its
// pose in the map within 2 cm / 0.1 deg of the ground truth (measured 0.78
// cm, yaw 0.009 deg off); a scan of another place (the hand-held hall) finds
// nothing there, and scan 95 finds nothing in a map of the hall.
TEST(RealPlaces, AKittiScanIsFoundInAMapOfTheScanBeforeItAndNowhereElse) {
  WAYMARK_SHARED_FILE(scan94, "kitti00/velodyne/000094.bin");
  WAYMARK_SHARED_FILE(scan95, "kitti00/velodyne/000095.bin");
  WAYMARK_SHARED_FILE(poses_file, "kitti00/poses_00.txt");
  WAYMARK_SHARED_FILE(calib_file, "kitti00/calib_00.txt");
  WAYMARK_SHARED_FILE(hall_scan, "ouster-handheld/full5.pcd");
  const Pose tr = eval::parse_kitti_calib_tr(test::read_text(calib_file), calib_file.string());
  const std::vector<Pose> camera =
      eval::read_trajectory(poses_file.string(), eval::PoseFormat::kKitti).poses;
  const Pose truth = tr.inverse() * camera.at(94).inverse() * camera.at(95) * tr;

  test::TempDir dir;
  const fs::path drive = dir.file("kitti/velodyne");
  fs::create_directories(drive);
  fs::create_symlink(scan94, drive / "000094.bin");
  const std::string kitti_store = dir.file("kitti.db");
  run_json("map build " + shell_quoted(dir.file("kitti")) + " --store " +
           shell_quoted(kitti_store) + " --map road");
  const json found = run_json("map query --store " + shell_quoted(kitti_store) + " --map road " +
                              shell_quoted(scan95.string()));
  ASSERT_FALSE(found["matches"].empty()) << found.dump();
  const Pose pose = matrix_pose(found["matches"][0]["transform"]);
  const double error_m = (pose.translation() - truth.translation()).norm();
  const double error_deg =
      Eigen::AngleAxisd(truth.linear().transpose() * pose.linear()).angle() * 180.0 / M_PI;
  EXPECT_LT(error_m, 0.02) << found.dump();
  EXPECT_LT(error_deg, 0.1) << found.dump();
  EXPECT_TRUE(run_json("map query --store " + shell_quoted(kitti_store) + " --map road " +
                       shell_quoted(hall_scan.string()))["matches"]
                  .empty());

  const std::string hall_store = dir.file("hall.db");
  run_json("map build " + shell_quoted(link_frames(dir, "hall", 0, 9)) + " --store " +
           shell_quoted(hall_store) + " --map hall");
  EXPECT_TRUE(run_json("map query --store " + shell_quoted(hall_store) + " --map hall " +
                       shell_quoted(scan95.string()))["matches"]
                  .empty());
}

}  // namespace
}  // namespace waymark
