#include "convert.hpp"

#include <Eigen/LU>
#include <cmath>
#include <cstring>

#include "common/error.hpp"
#include "tiles/tile_codec.hpp"

namespace waymark::server {

void to_proto(const Eigen::Matrix4d& m, pb::Transform* out) {
  out->clear_m();
  for (int k = 0; k < 16; ++k) out->add_m(m(k / 4, k % 4));
}

void to_proto(const Eigen::Isometry3d& pose, pb::Transform* out) {
  to_proto(pose.matrix(), out);
}

Eigen::Matrix4d from_proto(const pb::Transform& t, const std::string& field, bool rigid) {
  if (t.m_size() != 16) {
    throw InvalidRequest(field + ": a transform needs 16 numbers (a row-major 4x4), got " +
                         std::to_string(t.m_size()));
  }
  Eigen::Matrix4d m;
  for (int k = 0; k < 16; ++k) {
    const double v = t.m(k);
    if (!std::isfinite(v)) {
      throw InvalidRequest(field + ": number " + std::to_string(k) + " is not finite");
    }
    m(k / 4, k % 4) = v;
  }
  if (rigid) {
    const Eigen::Matrix3d r = m.topLeftCorner<3, 3>();
    const bool ok = (r.transpose() * r - Eigen::Matrix3d::Identity()).norm() < 1e-3 &&
                    r.determinant() > 0.0 && m.row(3).isApprox(Eigen::RowVector4d(0, 0, 0, 1));
    if (!ok) {
      throw InvalidRequest(field +
                           ": not a rigid transform (a rotation in the upper-left 3x3"
                           " and 0 0 0 1 as the last row)");
    }
  }
  return m;
}

namespace {

template <class T>
void unpack(const std::string& bytes, std::size_t count, std::vector<T>& out) {
  out.resize(count);
  if (count > 0) std::memcpy(out.data(), bytes.data(), count * sizeof(T));
}

void check_size(const std::string& bytes, std::size_t expected, const std::string& field,
                const char* what) {
  if (bytes.size() != expected) {
    throw InvalidRequest(field + ": " + what + " holds " + std::to_string(bytes.size()) +
                         " bytes, the point count needs " + std::to_string(expected));
  }
}

}  // namespace

PointCloud decode_points(const pb::PointCloud& cloud, const Limits& limits,
                         const std::string& field) {
  static_assert(std::endian::native == std::endian::little, "packed arrays are little-endian");
  const std::uint32_t n = cloud.point_count();
  if (n > limits.max_points_per_scan) {
    throw InvalidRequest(field + ": " + std::to_string(n) + " points, the server takes at most " +
                             std::to_string(limits.max_points_per_scan) + " per scan",
                         /*limit=*/true);
  }
  PointCloud out;
  if (!cloud.draco().empty()) {
    if (!cloud.xyz().empty()) {
      throw InvalidRequest(field + ": send either xyz or draco, not both");
    }
    const std::string source = field + ".draco";
    try {
      // The header's count is checked before Draco allocates anything for it.
      const std::uint32_t claimed = tiles::inspect_draco(cloud.draco(), source).points;
      if (claimed > limits.max_points_per_scan) {
        throw InvalidRequest(source + ": " + std::to_string(claimed) +
                                 " points, the server takes at most " +
                                 std::to_string(limits.max_points_per_scan) + " per scan",
                             true);
      }
      out = tiles::decode_tile(cloud.draco(), source, limits.max_points_per_scan).cloud;
    } catch (const InputError& e) {
      throw InvalidRequest(e.what());
    }
    // Draco's header may claim more points than its stream yields, or none.
    if (out.empty()) throw InvalidRequest(source + ": a scan needs points (the stream holds none)");
    if (out.size() > limits.max_points_per_scan) {
      throw InvalidRequest(source + ": " + std::to_string(out.size()) +
                               " points decoded, the server takes at most " +
                               std::to_string(limits.max_points_per_scan) + " per scan",
                           true);
    }
    if (n != 0 && n != out.size()) {
      throw InvalidRequest(field + ": point_count " + std::to_string(n) +
                           " but the Draco stream holds " + std::to_string(out.size()) + " points");
    }
  } else {
    if (n == 0) throw InvalidRequest(field + ": a scan needs points (point_count is 0)");
    check_size(cloud.xyz(), std::size_t{n} * 12, field + ".xyz", "xyz");
    out.xyz.resize(n);
    const char* p = cloud.xyz().data();
    for (std::uint32_t i = 0; i < n; ++i) {
      float v[3];
      std::memcpy(v, p + std::size_t{i} * 12, 12);
      out.xyz[i] = Vec3f(v[0], v[1], v[2]);
    }
    if (!cloud.intensity().empty()) {
      check_size(cloud.intensity(), std::size_t{n} * 4, field + ".intensity", "intensity");
      out.enable(kIntensity);
      unpack(cloud.intensity(), n, out.intensity);
      for (const float v : out.intensity) {
        if (!std::isfinite(v))
          throw InvalidRequest(field + ".intensity: a value is NaN or infinite");
      }
    }
    if (!cloud.ring().empty()) {
      check_size(cloud.ring(), std::size_t{n} * 2, field + ".ring", "ring");
      out.enable(kRing);
      unpack(cloud.ring(), n, out.ring);
    }
    if (!cloud.time_s().empty()) {
      check_size(cloud.time_s(), std::size_t{n} * 4, field + ".time_s", "time_s");
      std::vector<float> times;
      unpack(cloud.time_s(), n, times);
      out.enable(kTime);
      out.time.resize(n);
      for (std::uint32_t i = 0; i < n; ++i) {
        if (!std::isfinite(times[i])) {
          throw InvalidRequest(field + ".time_s: point " + std::to_string(i) +
                               " has a NaN or infinite time");
        }
        out.time[i] = times[i];
      }
    }
  }
  for (std::size_t i = 0; i < out.size(); ++i) {
    if (!out.xyz[i].allFinite()) {
      throw InvalidRequest(field + ": point " + std::to_string(i) +
                           " has a NaN or infinite coordinate (drop such points before sending)");
    }
  }
  return out;
}

void encode_points(const PointCloud& cloud, pb::PointCloud* out) {
  const std::size_t n = cloud.size();
  out->set_point_count(static_cast<std::uint32_t>(n));
  std::string xyz(n * 12, '\0');
  for (std::size_t i = 0; i < n; ++i) {
    const Vec3d p = cloud.xyz[i].cast<double>() + cloud.origin;
    const float v[3] = {static_cast<float>(p.x()), static_cast<float>(p.y()),
                        static_cast<float>(p.z())};
    std::memcpy(xyz.data() + i * 12, v, 12);
  }
  out->set_xyz(std::move(xyz));
  if (cloud.has_intensity()) {
    out->set_intensity(std::string(reinterpret_cast<const char*>(cloud.intensity.data()), n * 4));
  }
  if (cloud.has_ring()) {
    out->set_ring(std::string(reinterpret_cast<const char*>(cloud.ring.data()), n * 2));
  }
  if (cloud.has_time()) {
    std::string t(n * 4, '\0');
    for (std::size_t i = 0; i < n; ++i) {
      const float v = static_cast<float>(cloud.time[i]);
      std::memcpy(t.data() + i * 4, &v, 4);
    }
    out->set_time_s(std::move(t));
  }
}

geo::Geodetic from_proto(const pb::GeodeticPoint& point, const std::string& field) {
  const double lat = point.latitude_deg(), lon = point.longitude_deg(), h = point.height_m();
  if (!std::isfinite(lat) || !std::isfinite(lon) || !std::isfinite(h)) {
    throw InvalidRequest(field + ": latitude, longitude and height must be finite");
  }
  if (std::abs(lat) > 90.0 || std::abs(lon) > 180.0) {
    throw InvalidRequest(field +
                         ": latitude must lie in [-90, 90] and longitude in [-180, 180]"
                         " degrees");
  }
  return geo::Geodetic{lat, lon, h};
}

map::GnssFix from_proto(const pb::GnssFix& fix, const std::string& field) {
  map::GnssFix out;
  if (!std::isfinite(fix.timestamp_s())) throw InvalidRequest(field + ".timestamp_s is not finite");
  out.time = fix.timestamp_s();
  out.position = from_proto(fix.position(), field + ".position");
  const double s[3] = {fix.sigma_east_m(), fix.sigma_north_m(), fix.sigma_up_m()};
  for (int i = 0; i < 3; ++i) {
    if (!std::isfinite(s[i]) || s[i] <= 0.0) {
      throw InvalidRequest(field +
                           ": sigma_east_m, sigma_north_m and sigma_up_m must be positive"
                           " metres");
    }
  }
  out.sigma_enu_m = Eigen::Vector3d(s[0], s[1], s[2]);
  return out;
}

void to_proto(const map::GnssFix& fix, pb::GnssFix* out) {
  out->set_timestamp_s(fix.time);
  out->mutable_position()->set_latitude_deg(fix.position.lat_deg);
  out->mutable_position()->set_longitude_deg(fix.position.lon_deg);
  out->mutable_position()->set_height_m(fix.position.h_m);
  out->set_sigma_east_m(fix.sigma_enu_m.x());
  out->set_sigma_north_m(fix.sigma_enu_m.y());
  out->set_sigma_up_m(fix.sigma_enu_m.z());
}

io::ImuCalib from_proto(const pb::ImuCalibration& calib, const std::string& field) {
  io::ImuCalib out;
  if (!calib.has_lidar_from_imu()) {
    throw InvalidRequest(field +
                         ".lidar_from_imu is missing (T_lidar_imu, the IMU's pose in the"
                         " LiDAR frame)");
  }
  const Eigen::Matrix4d m = from_proto(calib.lidar_from_imu(), field + ".lidar_from_imu", true);
  if (m.topRightCorner<3, 1>().norm() > 10.0) {
    throw InvalidRequest(field + ".lidar_from_imu puts the IMU more than 10 m from the LiDAR");
  }
  // Re-orthonormalised: the check above allows 1e-3 of rounding.
  const Eigen::Quaterniond q(Eigen::Matrix3d(m.topLeftCorner<3, 3>()));
  out.lidar_from_imu.linear() = q.normalized().toRotationMatrix();
  out.lidar_from_imu.translation() = m.topRightCorner<3, 1>();
  if (!std::isfinite(calib.time_offset_s()) || std::abs(calib.time_offset_s()) > 1.0) {
    throw InvalidRequest(field + ".time_offset_s must be finite and within 1 s");
  }
  out.time_offset_s = calib.time_offset_s();
  // A figure given replaces the default; 0 keeps it.
  const auto figure = [&](double given, double& into, const char* name, double at_most) {
    if (!std::isfinite(given) || given < 0.0 || given > at_most) {
      throw InvalidRequest(field + "." + name + " must lie in [0, " + std::to_string(at_most) +
                           "] (0: the default)");
    }
    if (given > 0.0) into = given;
  };
  figure(calib.rate_hz(), out.rate_hz, "rate_hz", 100000.0);
  figure(calib.accel_noise_density(), out.accel_noise_density, "accel_noise_density", 10.0);
  figure(calib.gyro_noise_density(), out.gyro_noise_density, "gyro_noise_density", 1.0);
  figure(calib.accel_random_walk(), out.accel_random_walk, "accel_random_walk", 10.0);
  figure(calib.gyro_random_walk(), out.gyro_random_walk, "gyro_random_walk", 1.0);
  figure(calib.accel_range_mps2(), out.accel_range_mps2, "accel_range_mps2", kMaxImuAccelMps2);
  figure(calib.gyro_range_radps(), out.gyro_range_radps, "gyro_range_radps", kMaxImuGyroRadps);
  return out;
}

namespace {

Eigen::Vector3d imu_axes(const pb::ImuVector& v, const std::string& field, double bound,
                         const char* unit) {
  Eigen::Vector3d out(v.x(), v.y(), v.z());
  if (!out.allFinite()) throw InvalidRequest(field + " is NaN or infinite");
  if (out.cwiseAbs().maxCoeff() > bound) {
    throw InvalidRequest(field + " is beyond " + std::to_string(static_cast<int>(bound)) + " " +
                         unit + " on an axis: no IMU measures that");
  }
  return out;
}

}  // namespace

std::vector<io::ImuSample> decode_imu_samples(
    const google::protobuf::RepeatedPtrField<pb::ImuSample>& samples, const ImuStream& stream,
    double scan_time, const Limits& limits, const std::string& field) {
  if (static_cast<std::size_t>(samples.size()) > limits.max_imu_samples_per_scan) {
    throw InvalidRequest(field + ": " + std::to_string(samples.size()) +
                             " IMU samples, a scan may carry at most " +
                             std::to_string(limits.max_imu_samples_per_scan) +
                             " (the samples since the previous scan)",
                         true);
  }
  std::vector<io::ImuSample> out;
  out.reserve(static_cast<std::size_t>(samples.size()));
  std::optional<double> previous = stream.last_time;
  const double latest = scan_time + stream.calib.time_offset_s + 1.0;
  for (int i = 0; i < samples.size(); ++i) {
    const pb::ImuSample& s = samples[i];
    const std::string at = field + " " + std::to_string(i);
    io::ImuSample sample;
    sample.t = s.timestamp_s();
    if (!std::isfinite(sample.t)) throw InvalidRequest(at + ".timestamp_s is not finite");
    if (previous && !(sample.t > *previous)) {
      throw InvalidRequest(at + ".timestamp_s " + std::to_string(sample.t) +
                           " does not rise past the previous sample's " +
                           std::to_string(*previous) + " s");
    }
    if (sample.t > latest) {
      throw InvalidRequest(at + ".timestamp_s " + std::to_string(sample.t) +
                           " is more than 1 s after the scan (send each sample with the scan"
                           " that follows it)");
    }
    if (!s.has_accel_mps2()) throw InvalidRequest(at + ".accel_mps2 is missing");
    if (!s.has_gyro_radps()) throw InvalidRequest(at + ".gyro_radps is missing");
    sample.accel = imu_axes(s.accel_mps2(), at + ".accel_mps2", kMaxImuAccelMps2, "m/s^2");
    sample.gyro = imu_axes(s.gyro_radps(), at + ".gyro_radps", kMaxImuGyroRadps, "rad/s");
    previous = sample.t;
    out.push_back(sample);
  }
  return out;
}

void to_proto(const tiles::TileKey& key, pb::TileKey* out) {
  out->set_x(key.cell.x);
  out->set_y(key.cell.y);
  out->set_z(key.cell.z);
  out->set_level(static_cast<std::uint32_t>(key.level));
}

tiles::TileKey from_proto(const pb::TileKey& key, const std::string& field) {
  tiles::TileKey out{tiles::CellKey{key.x(), key.y(), key.z()}, static_cast<int>(key.level())};
  if (key.level() >= static_cast<std::uint32_t>(tiles::kMaxLevels) || !tiles::in_range(out)) {
    throw InvalidRequest(field + ": cell indices must lie in [" +
                         std::to_string(tiles::kMinCellIndex) + ", " +
                         std::to_string(tiles::kMaxCellIndex) + "] and the level below " +
                         std::to_string(tiles::kMaxLevels));
  }
  return out;
}

void to_proto(const map::TileMeta& meta, pb::TileInfo* out) {
  to_proto(meta.key, out->mutable_key());
  out->set_version(meta.version);
  out->set_points(meta.points);
  out->set_bytes(meta.bytes);
}

void check_name(const std::string& name, const std::string& field) {
  if (name.empty()) throw InvalidRequest(field + " is empty: give a name");
  if (name.size() > 128) throw InvalidRequest(field + " is longer than 128 characters");
  for (const char c : name) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '.' || c == '_' || c == '-';
    if (!ok) {
      throw InvalidRequest(field + " '" + name +
                           "' may hold only letters, digits, '.', '_' and '-'");
    }
  }
}

}  // namespace waymark::server
