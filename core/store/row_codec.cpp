#include "store/row_codec.hpp"

#include <cmath>
#include <cstring>
#include <sstream>

#include "common/error.hpp"

namespace waymark::store {

using map::GnssFix;

namespace {

double parse_lod_number(const std::string& item, const std::string& text,
                        const std::string& source) {
  char* parsed_end = nullptr;
  const double v = std::strtod(item.c_str(), &parsed_end);
  if (item.empty() || parsed_end != item.c_str() + item.size()) {
    throw InputError(source, "corrupt store: level-of-detail list '" + text + "'");
  }
  return v;
}

}  // namespace

std::string doubles_blob(const double* values, std::size_t n) {
  return std::string(reinterpret_cast<const char*>(values), n * sizeof(double));
}

std::vector<double> blob_doubles(std::string_view blob, std::size_t expected,
                                 const std::string& source, const char* what) {
  if (expected != 0 && blob.size() != expected * sizeof(double)) {
    throw InputError(source, std::string("corrupt store: ") + what + " holds " +
                                 std::to_string(blob.size()) + " bytes");
  }
  if (blob.size() % sizeof(double) != 0) {
    throw InputError(source, std::string("corrupt store: ") + what + " is not a list of numbers");
  }
  std::vector<double> out(blob.size() / sizeof(double));
  if (!out.empty()) std::memcpy(out.data(), blob.data(), blob.size());
  for (double v : out) {
    if (!std::isfinite(v))
      throw InputError(source, std::string("corrupt store: ") + what + " is not finite");
  }
  return out;
}

std::string pose_blob(const Eigen::Isometry3d& pose) {
  double v[12];
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 4; ++c) v[4 * r + c] = pose.matrix()(r, c);
  }
  return doubles_blob(v, 12);
}

Eigen::Isometry3d blob_pose(std::string_view blob, const std::string& source) {
  const std::vector<double> v = blob_doubles(blob, 12, source, "a pose");
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 4; ++c) pose.matrix()(r, c) = v[static_cast<std::size_t>(4 * r + c)];
  }
  return pose;
}

void check_pose(const Eigen::Isometry3d& pose, const std::string& source) {
  if (!pose.matrix().allFinite()) throw InputError(source, "pose is not finite");
}

void check_keyframe(const map::Keyframe& keyframe, const std::string& store) {
  check_pose(keyframe.pose, store + ": keyframe");
  if (!std::isfinite(keyframe.timestamp))
    throw InputError(store, "keyframe timestamp is not finite");
}

void check_edge(const map::Edge& edge, const std::string& store) {
  check_pose(edge.from_T_to, store + ": edge");
  if (!edge.information.allFinite()) throw InputError(store, "edge information is not finite");
}

void check_origin(const geo::Geodetic& origin, const std::string& store) {
  if (!std::isfinite(origin.lat_deg) || !std::isfinite(origin.lon_deg) ||
      !std::isfinite(origin.h_m) || std::abs(origin.lat_deg) > 90.0 ||
      std::abs(origin.lon_deg) > 180.0) {
    throw InputError(store, "geodetic origin out of range");
  }
}

constexpr std::size_t kGnssDoubles = 7;

std::string gnss_blob(const std::vector<GnssFix>& fixes) {
  std::vector<double> v;
  v.reserve(fixes.size() * kGnssDoubles);
  for (const GnssFix& f : fixes) {
    v.insert(v.end(), {f.time, f.position.lat_deg, f.position.lon_deg, f.position.h_m,
                       f.sigma_enu_m.x(), f.sigma_enu_m.y(), f.sigma_enu_m.z()});
  }
  return doubles_blob(v.data(), v.size());
}

std::vector<GnssFix> blob_gnss(std::string_view blob, const std::string& source) {
  const std::vector<double> v = blob_doubles(blob, 0, source, "GNSS fixes");
  if (v.size() % kGnssDoubles != 0)
    throw InputError(source, "corrupt store: GNSS fixes are truncated");
  std::vector<GnssFix> fixes(v.size() / kGnssDoubles);
  for (std::size_t i = 0; i < fixes.size(); ++i) {
    const double* f = v.data() + i * kGnssDoubles;
    fixes[i].time = f[0];
    fixes[i].position = {f[1], f[2], f[3]};
    fixes[i].sigma_enu_m = Eigen::Vector3d(f[4], f[5], f[6]);
  }
  return fixes;
}

// "1,0.25" (level voxels) or "1,0.25;0.05" (and the map's resolution).
std::string lod_text(const tiles::LodConfig& lod) {
  std::ostringstream out;
  out.precision(17);
  for (std::size_t i = 0; i < lod.voxel_m.size(); ++i) out << (i ? "," : "") << lod.voxel_m[i];
  if (lod.resolution_m > 0.0) out << ';' << lod.resolution_m;
  return out.str();
}

tiles::LodConfig parse_lod(const std::string& text, const std::string& source) {
  tiles::LodConfig lod;
  lod.voxel_m.clear();
  const std::size_t semicolon = text.find(';');
  const std::string voxels = text.substr(0, semicolon);
  if (semicolon != std::string::npos) {
    lod.resolution_m = parse_lod_number(text.substr(semicolon + 1), text, source);
  }
  std::size_t start = 0;
  while (start < voxels.size()) {
    std::size_t end = voxels.find(',', start);
    if (end == std::string::npos) end = voxels.size();
    lod.voxel_m.push_back(parse_lod_number(voxels.substr(start, end - start), text, source));
    start = end + 1;
  }
  return lod;
}

void check_api_key(const map::ApiKeyRecord& key, const std::string& store) {
  if (key.id.empty() || key.id.size() > 64) {
    throw InputError(store, "an API key id must have 1 to 64 characters");
  }
  for (const char c : key.id) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '_' || c == '-';
    if (!ok) throw InputError(store, "an API key id may hold only letters, digits, '_' and '-'");
  }
  if (key.salt.empty() || key.hash.empty()) {
    throw InputError(store, "an API key record needs its salt and hash");
  }
  const auto role = static_cast<std::int32_t>(key.role);
  if (role < 0 || role > 2) throw InputError(store, "unknown API key role");
  if (!std::isfinite(key.created_unix_s)) {
    throw InputError(store, "an API key's creation time must be finite");
  }
}

}  // namespace waymark::store
