// Fuzz target: a scan's points sent as a Draco stream (PointCloud.draco), as
// waymarkd decodes them (server::decode_points). Raw bytes go straight into
// the field: a protobuf parse of random bytes would rarely reach Draco.
// Contract: the stream either becomes a finite cloud within the point limit
// (matching point_count when that is set) or is refused with InvalidRequest.
#include <cstdint>
#include <cstdlib>
#include <string>

#include "convert.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  namespace server = waymark::server;
  if (size < 1) return 0;
  server::pb::PointCloud cloud;
  cloud.set_draco(std::string(reinterpret_cast<const char*>(data) + 1, size - 1));
  // The first byte picks a declared point count: none, or a small one that
  // may or may not match the stream.
  if (data[0] != 0) cloud.set_point_count(data[0]);
  server::Limits limits;
  limits.max_points_per_scan = 100000;
  try {
    const waymark::PointCloud points = server::decode_points(cloud, limits, "fuzz");
    points.check_consistent();
    if (points.size() > limits.max_points_per_scan) std::abort();
    if (cloud.point_count() != 0 && points.size() != cloud.point_count()) std::abort();
    for (const auto& p : points.xyz)
      if (!p.allFinite()) std::abort();
  } catch (const server::InvalidRequest&) {
  }
  return 0;
}
