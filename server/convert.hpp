#pragma once
// Between the API's messages and core's values. Everything decoded from a
// client is checked here: lengths against point counts, finiteness, limits;
// a problem is an InvalidRequest naming the field, which handlers turn into
// INVALID_ARGUMENT (or RESOURCE_EXHAUSTED for a limit).
#include <Eigen/Geometry>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "cloud/imu_file.hpp"
#include "cloud/point_cloud.hpp"
#include "map/map_types.hpp"
#include "tiles/tile_key.hpp"
#include "waymark/v1/waymark.pb.h"

namespace waymark::server {

namespace pb = ::waymark::v1;

// A request the server refuses as sent.
class InvalidRequest : public std::runtime_error {
 public:
  explicit InvalidRequest(const std::string& what, bool limit = false)
      : std::runtime_error(what), limit_(limit) {}
  // A limit was exceeded (RESOURCE_EXHAUSTED) rather than a malformed field.
  bool limit() const { return limit_; }

 private:
  bool limit_;
};

struct Limits {
  std::uint32_t max_points_per_scan = 2'000'000;
  std::size_t max_message_bytes = 64u << 20;
  std::size_t max_open_sessions = 64;
  std::size_t max_watchers = 256;
  std::size_t session_queue = 8;  // scans read ahead of the session worker
  // Scans a second one session may send (0: no limit), and how many at once
  // (server/scan_rate.hpp): above every sensor profile the server maps.
  double max_scans_per_second = 50.0;
  double scan_burst = 50.0;
  // AlignAerialToMap calls at once: each holds its UAV cloud (up to 8 x
  // max_points_per_scan points, about 350 MB at the default).
  std::size_t max_aerial_alignments = 2;
  // IMU samples one scan may carry: 2 s at 2 kHz, beyond any IMU between
  // two scans of a sensor the server maps.
  std::size_t max_imu_samples_per_scan = 4096;
};

void to_proto(const Eigen::Isometry3d& pose, pb::Transform* out);
void to_proto(const Eigen::Matrix4d& m, pb::Transform* out);
// 16 finite numbers; `field` names it in errors. `rigid` also demands a
// rotation in the 3x3 and 0 0 0 1 below.
Eigen::Matrix4d from_proto(const pb::Transform& t, const std::string& field, bool rigid);

// A scan's points in the sensor frame, checked against the limits: sizes
// that match the point count, finite coordinates and times.
PointCloud decode_points(const pb::PointCloud& cloud, const Limits& limits,
                         const std::string& field);
// The inverse, for clients (packed xyz, intensity, ring, time when present).
void encode_points(const PointCloud& cloud, pb::PointCloud* out);

map::GnssFix from_proto(const pb::GnssFix& fix, const std::string& field);
void to_proto(const map::GnssFix& fix, pb::GnssFix* out);
geo::Geodetic from_proto(const pb::GeodeticPoint& point, const std::string& field);

// The IMU's calibration (SessionStart.imu): a rigid T_lidar_imu within
// 10 m, a clock offset within 1 s, noise figures positive (0: the default),
// ranges >= 0.
io::ImuCalib from_proto(const pb::ImuCalibration& calib, const std::string& field);

// A call's IMU: its calibration and the last sample taken (IMU clock);
// stamps rise over the whole call.
struct ImuStream {
  io::ImuCalib calib;
  std::optional<double> last_time;
};
// Physical bounds of a sample's axes: far beyond any IMU's range (a
// saturated part reads at its range, which the odometry judges as data).
constexpr double kMaxImuAccelMps2 = 2000.0;
constexpr double kMaxImuGyroRadps = 100.0;
// A scan's samples, refused (InvalidRequest naming the sample and field)
// when more than the limit, not finite, beyond the bounds above, missing an
// axis triple, not rising from the stream's last sample, or more than 1 s
// after the scan's own time. The stream is not changed: the caller moves
// last_time once the whole scan is taken.
std::vector<io::ImuSample> decode_imu_samples(
    const google::protobuf::RepeatedPtrField<pb::ImuSample>& samples, const ImuStream& stream,
    double scan_time, const Limits& limits, const std::string& field);

void to_proto(const tiles::TileKey& key, pb::TileKey* out);
tiles::TileKey from_proto(const pb::TileKey& key, const std::string& field);
void to_proto(const map::TileMeta& meta, pb::TileInfo* out);

// Map and session names: 1-128 characters of [A-Za-z0-9._-].
void check_name(const std::string& name, const std::string& field);

}  // namespace waymark::server
