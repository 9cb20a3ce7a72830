#include "cloud/imu_file.hpp"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <map>

#include "common/error.hpp"
#include "common/input_file.hpp"

namespace waymark::io {

namespace {

// A token quoted back in an error: short, and only printable bytes.
std::string quoted(std::string_view token) {
  std::string out = "'";
  for (const char c : token.substr(0, 40)) {
    const auto u = static_cast<unsigned char>(c);
    if (u >= 0x20 && u < 0x7f) {
      out += c;
    } else {
      char hex[8];
      std::snprintf(hex, sizeof hex, "\\x%02X", u);
      out += hex;
    }
  }
  return out + (token.size() > 40 ? "...'" : "'");
}

// The whitespace-separated tokens of one line, without its comment.
std::vector<std::string_view> tokens_of(std::string_view line) {
  if (const auto hash = line.find('#'); hash != std::string_view::npos) line = line.substr(0, hash);
  std::vector<std::string_view> tokens;
  std::size_t i = 0;
  const auto space = [](char c) {
    return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f';
  };
  while (i < line.size()) {
    while (i < line.size() && space(line[i])) ++i;
    std::size_t end = i;
    while (end < line.size() && !space(line[end])) ++end;
    if (end > i) tokens.push_back(line.substr(i, end - i));
    i = end;
  }
  return tokens;
}

// Calls `visit(line number, tokens)` for every line holding tokens.
void for_each_line(
    std::string_view text,
    const std::function<void(std::size_t, const std::vector<std::string_view>&)>& visit) {
  std::size_t line_number = 0, start = 0;
  while (start <= text.size()) {
    ++line_number;
    const std::size_t end = std::min(text.find('\n', start), text.size());
    const auto tokens = tokens_of(text.substr(start, end - start));
    if (!tokens.empty()) visit(line_number, tokens);
    if (end == text.size()) break;
    start = end + 1;
  }
}

// A number as written; NaN and infinities parse (they are data to judge).
double number(std::string_view token, const std::string& source, std::size_t line,
              const char* what) {
  const std::string s(token);
  char* stop = nullptr;
  const double value = std::strtod(s.c_str(), &stop);
  if (s.empty() || stop != s.c_str() + s.size()) {
    throw InputError(source,
                     "line " + std::to_string(line) + ": " + quoted(token) + " is not " + what);
  }
  return value;
}

std::string line_problem(std::size_t line, const std::string& problem) {
  return "line " + std::to_string(line) + ": " + problem;
}

}  // namespace

std::vector<ImuSample> parse_imu_samples(std::string_view text, const std::string& source) {
  std::vector<ImuSample> samples;
  for_each_line(text, [&](std::size_t line, const std::vector<std::string_view>& t) {
    if (t.size() != 7) {
      throw InputError(source, line_problem(line, std::to_string(t.size()) +
                                                      " values, expected 7: t ax ay az gx gy gz"));
    }
    ImuSample s;
    s.t = number(t[0], source, line, "a time in seconds");
    for (int k = 0; k < 3; ++k) {
      s.accel[k] = number(t[1 + k], source, line, "an acceleration in m/s^2");
      s.gyro[k] = number(t[4 + k], source, line, "an angular rate in rad/s");
    }
    samples.push_back(s);
  });
  return samples;
}

ImuCalib parse_imu_calib(std::string_view text, const std::string& source) {
  ImuCalib calib;
  bool have_pose = false;
  // Scalar keys: where each goes and what it must be.
  struct Scalar {
    double* value;
    bool positive;  // else: any finite value
  };
  const std::map<std::string, Scalar, std::less<>> scalars = {
      {"time_offset_s", {&calib.time_offset_s, false}},
      {"rate_hz", {&calib.rate_hz, true}},
      {"accel_noise_density", {&calib.accel_noise_density, true}},
      {"gyro_noise_density", {&calib.gyro_noise_density, true}},
      {"accel_random_walk", {&calib.accel_random_walk, true}},
      {"gyro_random_walk", {&calib.gyro_random_walk, true}},
      {"accel_range_mps2", {&calib.accel_range_mps2, false}},
      {"gyro_range_radps", {&calib.gyro_range_radps, false}},
  };
  for_each_line(text, [&](std::size_t line, const std::vector<std::string_view>& t) {
    const std::string_view key = t[0];
    if (key == "T_lidar_imu") {
      if (t.size() != 13) {
        throw InputError(source,
                         line_problem(line, "T_lidar_imu needs 12 numbers (row-major 3x4), got " +
                                                std::to_string(t.size() - 1)));
      }
      Eigen::Matrix<double, 3, 4> m;
      for (int k = 0; k < 12; ++k) {
        m(k / 4, k % 4) = number(t[1 + k], source, line, "a number");
      }
      if (!m.allFinite()) throw InputError(source, line_problem(line, "T_lidar_imu is not finite"));
      const Eigen::Matrix3d r = m.leftCols<3>();
      if (!((r.transpose() * r - Eigen::Matrix3d::Identity()).norm() < 1e-4) ||
          !(r.determinant() > 0.0)) {
        throw InputError(source, line_problem(line, "T_lidar_imu's rotation is not a rotation"));
      }
      Eigen::Quaterniond q(r);
      q.normalize();
      calib.lidar_from_imu.linear() = q.toRotationMatrix();
      calib.lidar_from_imu.translation() = m.col(3);
      if (m.col(3).norm() > 10.0) {
        throw InputError(source,
                         line_problem(line, "T_lidar_imu puts the IMU more than 10 m away"));
      }
      have_pose = true;
      return;
    }
    const auto it = scalars.find(key);
    if (it == scalars.end()) {
      throw InputError(source, line_problem(line, "unknown key " + quoted(key)));
    }
    if (t.size() != 2) {
      throw InputError(source, line_problem(line, std::string(key) + " takes one number"));
    }
    const double v = number(t[1], source, line, "a number");
    if (!std::isfinite(v) || (it->second.positive && !(v > 0.0)) ||
        (!it->second.positive && key != "time_offset_s" && v < 0.0)) {
      const char* wanted = it->second.positive      ? "positive"
                           : key == "time_offset_s" ? "finite"
                                                    : "finite, >= 0";
      throw InputError(source, line_problem(line, std::string(key) + " must be " + wanted));
    }
    if (key == "time_offset_s" && std::abs(v) > 1.0) {
      throw InputError(source, line_problem(line, "time_offset_s beyond one second"));
    }
    if (key == "rate_hz" && v > 100000.0) {
      throw InputError(source, line_problem(line, "rate_hz beyond 100 kHz"));
    }
    *it->second.value = v;
  });
  if (!have_pose)
    throw InputError(source, "no T_lidar_imu line (the IMU's pose in the LiDAR frame)");
  return calib;
}

std::string format_imu_samples(const std::vector<ImuSample>& samples) {
  std::string out = "# t ax ay az gx gy gz (s, m/s^2, rad/s; IMU frame, IMU clock)\n";
  char buffer[256];
  for (const ImuSample& s : samples) {
    std::snprintf(buffer, sizeof buffer, "%.17g %.9g %.9g %.9g %.9g %.9g %.9g\n", s.t, s.accel.x(),
                  s.accel.y(), s.accel.z(), s.gyro.x(), s.gyro.y(), s.gyro.z());
    out += buffer;
  }
  return out;
}

std::string format_imu_calib(const ImuCalib& c) {
  std::string out =
      "# waymark IMU calibration (docs/imu.md)\n"
      "# T_lidar_imu: the IMU's pose in the LiDAR frame, row-major 3x4\n"
      "T_lidar_imu";
  char buffer[64];
  for (int r = 0; r < 3; ++r) {
    for (int k = 0; k < 4; ++k) {
      const double v = k < 3 ? c.lidar_from_imu.linear()(r, k) : c.lidar_from_imu.translation()[r];
      std::snprintf(buffer, sizeof buffer, " %.17g", v);
      out += buffer;
    }
  }
  out += "\n# IMU stamp = LiDAR clock + time_offset_s\n";
  const auto line = [&](const char* key, double v) {
    std::snprintf(buffer, sizeof buffer, "%s %.17g\n", key, v);
    out += buffer;
  };
  line("time_offset_s", c.time_offset_s);
  line("rate_hz", c.rate_hz);
  out += "# white noise densities (m/s^2/sqrt(Hz), rad/s/sqrt(Hz)) and bias random walks\n";
  line("accel_noise_density", c.accel_noise_density);
  line("gyro_noise_density", c.gyro_noise_density);
  line("accel_random_walk", c.accel_random_walk);
  line("gyro_random_walk", c.gyro_random_walk);
  out += "# measurement ranges per axis (0: unknown)\n";
  line("accel_range_mps2", c.accel_range_mps2);
  line("gyro_range_radps", c.gyro_range_radps);
  return out;
}

std::vector<ImuSample> read_imu_file(const std::string& path) {
  return parse_imu_samples(read_input_file(path), path);
}

ImuCalib read_imu_calib(const std::string& path) {
  return parse_imu_calib(read_input_file(path), path);
}

}  // namespace waymark::io
