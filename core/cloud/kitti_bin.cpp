// KITTI and NCLT raw velodyne binaries.
#include <cmath>
#include <cstring>
#include <ostream>
#include <string>

#include "cloud/formats.hpp"
#include "common/bytes.hpp"
#include "common/input_file.hpp"

namespace waymark::io {

namespace {

constexpr std::size_t kKittiStride = 4 * sizeof(float);
constexpr std::size_t kNcltStride = 8;

[[noreturn]] void reject_point(const std::string& source, std::size_t index) {
  throw InputError(source, "point " + std::to_string(index) +
                               " has a NaN or infinite coordinate (not a valid scan)");
}

}  // namespace

ReadResult decode_kitti_bin(std::string_view bytes, const std::string& source,
                            const ReadOptions& options) {
  if (bytes.empty()) throw InputError(source, "empty file (no points)");
  if (bytes.size() % kKittiStride != 0) {
    throw InputError(source, "truncated KITTI .bin: " + std::to_string(bytes.size()) +
                                 " bytes is not a multiple of 16 (float32 x y z reflectance)");
  }
  const std::size_t n = bytes.size() / kKittiStride;
  check_point_count(n, source);
  ReadResult result;
  PointCloud& cloud = result.cloud;
  cloud.meta.source_format = "kitti";
  cloud.enable(kIntensity);
  cloud.reserve(n);
  for (std::size_t i = 0; i < n; ++i) {
    float v[4];
    std::memcpy(v, bytes.data() + i * kKittiStride, kKittiStride);
    if (!is_finite_point(v[0], v[1], v[2])) {
      if (!options.drop_invalid) reject_point(source, i);
      ++result.dropped_invalid;
      continue;
    }
    cloud.xyz.emplace_back(v[0], v[1], v[2]);
    cloud.intensity.push_back(std::isfinite(v[3]) ? v[3] : 0.0f);
  }
  return result;
}

void encode_kitti_bin(std::ostream& out, const PointCloud& cloud) {
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const Vec3d p = cloud.position(i);
    const float v[4] = {static_cast<float>(p.x()), static_cast<float>(p.y()),
                        static_cast<float>(p.z()),
                        cloud.has_intensity() ? cloud.intensity[i] : 0.0f};
    out.write(reinterpret_cast<const char*>(v), sizeof(v));
  }
}

ReadResult decode_nclt_bin(std::string_view bytes, const std::string& source,
                           const ReadOptions& /*options*/) {
  if (bytes.empty()) throw InputError(source, "empty file (no points)");
  if (bytes.size() % kNcltStride != 0) {
    throw InputError(source, "truncated NCLT .bin: " + std::to_string(bytes.size()) +
                                 " bytes is not a multiple of 8 (uint16 x y z, uint8 i, uint8 l)");
  }
  const std::size_t n = bytes.size() / kNcltStride;
  check_point_count(n, source);
  ReadResult result;
  PointCloud& cloud = result.cloud;
  cloud.meta.source_format = "nclt";
  cloud.enable(kIntensity | kRing);
  cloud.reserve(n);
  ByteReader reader(bytes, source);
  const auto metres = [](std::uint16_t v) { return static_cast<float>(v * 0.005 - 100.0); };
  for (std::size_t i = 0; i < n; ++i) {
    const auto x = reader.read_le<std::uint16_t>("x");
    const auto y = reader.read_le<std::uint16_t>("y");
    const auto z = reader.read_le<std::uint16_t>("z");
    const auto intensity = reader.read_le<std::uint8_t>("intensity");
    const auto laser = reader.read_le<std::uint8_t>("laser id");
    cloud.xyz.emplace_back(metres(x), metres(y), metres(z));
    cloud.intensity.push_back(intensity);
    cloud.ring.push_back(laser);
  }
  return result;
}

}  // namespace waymark::io
