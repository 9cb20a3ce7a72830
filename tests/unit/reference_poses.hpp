#pragma once
// Reading the reference poses that come with the shared data, for the tests
// on real scans: plain text of numbers separated by blanks, commas or line
// breaks, poses as rows of a 4x4 (or 3x4) matrix.
#include <Eigen/Geometry>
#include <cstddef>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "odometry/se3.hpp"

namespace waymark::test {

inline std::string read_text(const std::filesystem::path& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

// Numbers separated by blanks, commas or line breaks.
inline std::vector<double> numbers_in(const std::string& text) {
  std::string cleaned = text;
  for (char& c : cleaned) {
    if (c == ',') c = ' ';
  }
  std::istringstream in(cleaned);
  std::vector<double> values;
  for (double v = 0.0; in >> v;) values.push_back(v);
  return values;
}

// A pose from 12 numbers (3 rows of 4) starting at `offset`; the rotation
// is made orthonormal (the files keep 6 digits).
inline Eigen::Isometry3d pose_from_rows(const std::vector<double>& v, std::size_t offset) {
  Eigen::Matrix3d r;
  Eigen::Vector3d t;
  for (int row = 0; row < 3; ++row) {
    for (int c = 0; c < 3; ++c) r(row, c) = v.at(offset + 4 * static_cast<std::size_t>(row) + c);
    t[row] = v.at(offset + 4 * static_cast<std::size_t>(row) + 3);
  }
  Eigen::Isometry3d p = Eigen::Isometry3d::Identity();
  p.linear() = r;
  p.translation() = t;
  return odometry::normalized(p);
}

// ouster-handheld/alidarPose.csv: 4x4 poses of 4 lines each, the last row
// holding the timestamp instead of the homogeneous 1.
inline std::vector<Eigen::Isometry3d> handheld_reference_poses(const std::filesystem::path& csv) {
  const std::vector<double> v = numbers_in(read_text(csv));
  std::vector<Eigen::Isometry3d> poses;
  for (std::size_t offset = 0; offset + 16 <= v.size(); offset += 16) {
    poses.push_back(pose_from_rows(v, offset));
  }
  return poses;
}

}  // namespace waymark::test
