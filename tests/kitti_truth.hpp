#pragma once
// KITTI odometry ground truth between two scans of a sequence folder holding
// poses_00.txt and calib_00.txt (as ../shared/data/kitti00 does).
#include <Eigen/Geometry>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "eval/trajectory.hpp"

namespace waymark::test {

// T_from_to in the LiDAR frame: maps scan `to` into scan `from`.
inline Eigen::Isometry3d kitti_lidar_relative_pose(const std::filesystem::path& dir, int from,
                                                   int to) {
  const auto poses =
      eval::read_trajectory((dir / "poses_00.txt").string(), eval::PoseFormat::kKitti);
  const std::filesystem::path calib_file = dir / "calib_00.txt";
  std::ifstream calib_in(calib_file);
  std::stringstream calib;
  calib << calib_in.rdbuf();
  const eval::Pose tr = eval::parse_kitti_calib_tr(calib.str(), calib_file.string());
  return tr.inverse() * poses.poses.at(static_cast<std::size_t>(from)).inverse() *
         poses.poses.at(static_cast<std::size_t>(to)) * tr;
}

}  // namespace waymark::test
