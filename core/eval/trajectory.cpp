#include "common/input_file.hpp"
#include "eval/trajectory.hpp"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "common/enum_names.hpp"
#include "common/error.hpp"

namespace waymark::eval {

namespace {

// Splits a line into numbers; false (with `bad` set) on anything else.
bool parse_numbers(std::string_view line, std::vector<double>& out, std::string& bad) {
  out.clear();
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() &&
           (line[i] == ' ' || line[i] == '\t' || line[i] == ',' || line[i] == '\r'))
      ++i;
    if (i >= line.size()) break;
    std::size_t j = i;
    while (j < line.size() && line[j] != ' ' && line[j] != '\t' && line[j] != ',' &&
           line[j] != '\r')
      ++j;
    const std::string token(line.substr(i, j - i));
    char* end = nullptr;
    const double value = std::strtod(token.c_str(), &end);
    if (end != token.c_str() + token.size() || !std::isfinite(value)) {
      bad = token;
      return false;
    }
    out.push_back(value);
    i = j;
  }
  return true;
}

// A rotation read from text is only nearly orthonormal; project it onto
// SO(3) and refuse matrices that are far from any rotation.
bool to_rotation(const Eigen::Matrix3d& m, Eigen::Matrix3d& r) {
  if (!((m.transpose() * m - Eigen::Matrix3d::Identity()).norm() < 0.05) ||
      m.determinant() <= 0.0) {
    return false;
  }
  r = Eigen::Quaterniond(m).normalized().toRotationMatrix();
  return true;
}

// TUM files are read by people and by tools that expect fixed decimals; a
// value too large for that (the fixed form would run to hundreds of digits)
// is written exactly in the shortest round-trip form instead.
std::string fixed_or_exact(double value, int decimals) {
  char text[64];
  if (std::abs(value) < 1e12) {
    std::snprintf(text, sizeof text, "%.*f", decimals, value);
  } else {
    std::snprintf(text, sizeof text, "%.17g", value);
  }
  return text;
}

std::string where(const std::string& source, std::size_t line) {
  return source + ":" + std::to_string(line);
}

}  // namespace

namespace {

constexpr EnumNames<PoseFormat, 2> kPoseFormatNames{
    {{{PoseFormat::kKitti, "kitti"}, {PoseFormat::kTum, "tum"}}}};

}  // namespace

PoseFormat pose_format_from_name(std::string_view name) {
  if (const auto format = kPoseFormatNames.from_name(name)) return *format;
  throw std::invalid_argument("unknown pose format '" + std::string(name) + "' (" +
                              kPoseFormatNames.list(", ", " or ") + ")");
}

Trajectory parse_trajectory(std::string_view text, PoseFormat format, const std::string& source) {
  Trajectory trajectory;
  std::vector<double> v;
  std::string bad;
  std::size_t line_number = 0;
  std::size_t start = 0;
  while (start <= text.size()) {
    std::size_t end = text.find('\n', start);
    if (end == std::string_view::npos) end = text.size();
    const std::string_view line = text.substr(start, end - start);
    start = end + 1;
    ++line_number;
    const auto first = line.find_first_not_of(" \t\r");
    if (first == std::string_view::npos || line[first] == '#') continue;
    if (!parse_numbers(line, v, bad)) {
      throw InputError(where(source, line_number), "'" + bad + "' is not a finite number");
    }
    Pose pose = Pose::Identity();
    Eigen::Matrix3d rotation;
    if (format == PoseFormat::kKitti) {
      if (v.size() != 12) {
        throw InputError(where(source, line_number),
                         "a KITTI pose has 12 numbers, this line has " + std::to_string(v.size()));
      }
      Eigen::Matrix3d m;
      m << v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10];
      if (!to_rotation(m, rotation)) {
        throw InputError(where(source, line_number), "the 3x3 part is not a rotation");
      }
      pose.linear() = rotation;
      pose.translation() = Eigen::Vector3d(v[3], v[7], v[11]);
      trajectory.stamps.push_back(static_cast<double>(trajectory.poses.size()));
    } else {
      if (v.size() != 8) {
        throw InputError(where(source, line_number),
                         "a TUM pose has 8 numbers (t tx ty tz qx qy qz qw), this line has " +
                             std::to_string(v.size()));
      }
      const Eigen::Quaterniond q(v[7], v[4], v[5], v[6]);
      if (!(q.norm() > 1e-6)) throw InputError(where(source, line_number), "zero quaternion");
      pose.linear() = q.normalized().toRotationMatrix();
      pose.translation() = Eigen::Vector3d(v[1], v[2], v[3]);
      trajectory.stamps.push_back(v[0]);
    }
    trajectory.poses.push_back(pose);
  }
  return trajectory;
}

Trajectory read_trajectory(const std::string& path, PoseFormat format) {
  return parse_trajectory(read_input_file(path), format, path);
}

namespace {

std::string kitti_line(const Pose& p) {
  const Eigen::Matrix3d r = p.linear();
  const Eigen::Vector3d t = p.translation();
  char line[256];  // 12 numbers of at most 16 characters each in %.9e
  std::snprintf(line, sizeof line, "%.9e %.9e %.9e %.9e %.9e %.9e %.9e %.9e %.9e %.9e %.9e %.9e\n",
                r(0, 0), r(0, 1), r(0, 2), t.x(), r(1, 0), r(1, 1), r(1, 2), t.y(), r(2, 0),
                r(2, 1), r(2, 2), t.z());
  return line;
}

std::string tum_line(double stamp, const Pose& p) {
  const Eigen::Quaterniond q(p.linear());
  const Eigen::Vector3d t = p.translation();
  std::string line = fixed_or_exact(stamp, 6);
  for (const double v : {t.x(), t.y(), t.z(), q.x(), q.y(), q.z(), q.w()}) {
    line += ' ';
    line += fixed_or_exact(v, 9);
  }
  return line + '\n';
}

}  // namespace

std::string format_trajectory(const Trajectory& trajectory, PoseFormat format) {
  std::string out;
  for (std::size_t i = 0; i < trajectory.poses.size(); ++i) {
    if (format == PoseFormat::kKitti) {
      out += kitti_line(trajectory.poses[i]);
    } else {
      const double stamp =
          i < trajectory.stamps.size() ? trajectory.stamps[i] : static_cast<double>(i);
      out += tum_line(stamp, trajectory.poses[i]);
    }
  }
  return out;
}

void write_trajectory(const std::string& path, const Trajectory& trajectory, PoseFormat format) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) throw InputError(path, "cannot open pose file for writing");
  out << format_trajectory(trajectory, format);
  out.flush();
  if (!out) throw InputError(path, "write failed");
}

Pose parse_kitti_calib_tr(std::string_view text, const std::string& source) {
  std::size_t start = 0;
  std::size_t line_number = 0;
  while (start < text.size()) {
    std::size_t end = text.find('\n', start);
    if (end == std::string_view::npos) end = text.size();
    std::string_view line = text.substr(start, end - start);
    start = end + 1;
    ++line_number;
    if (line.substr(0, 3) != "Tr:") continue;
    std::vector<double> v;
    std::string bad;
    if (!parse_numbers(line.substr(3), v, bad)) {
      throw InputError(where(source, line_number), "'" + bad + "' is not a finite number");
    }
    if (v.size() != 12) {
      throw InputError(where(source, line_number),
                       "Tr has " + std::to_string(v.size()) + " numbers, expected 12");
    }
    Eigen::Matrix3d m;
    m << v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10];
    Eigen::Matrix3d rotation;
    if (!to_rotation(m, rotation)) throw InputError(where(source, line_number), "Tr is not rigid");
    Pose tr = Pose::Identity();
    tr.linear() = rotation;
    tr.translation() = Eigen::Vector3d(v[3], v[7], v[11]);
    return tr;
  }
  throw InputError(source, "no 'Tr:' line (expected a KITTI odometry calib.txt)");
}

Trajectory camera_to_lidar(const Trajectory& camera, const Pose& tr) {
  Trajectory lidar = camera;
  const Pose tr_inverse = tr.inverse();
  for (Pose& p : lidar.poses) p = tr_inverse * p * tr;
  return lidar;
}

}  // namespace waymark::eval
