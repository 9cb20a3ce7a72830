// Fuzz target: the whole cloud files a client sends in Register and
// AlignAerial requests, as waymarkd unpacks them (the protobuf parse, then
// server::decode_cloud_file: the format name, the file's decoder, the limit).
// Contract: each file either becomes a non-empty consistent cloud within the
// point limit or is refused with InvalidRequest; nothing else escapes.
#include <cstdint>
#include <cstdlib>

#include "convert.hpp"
#include "handlers/cloud_handlers.hpp"

namespace {

void decode(const waymark::server::pb::CloudFile& file, const char* field) {
  namespace server = waymark::server;
  server::Limits limits;
  limits.max_points_per_scan = 100000;
  try {
    const waymark::PointCloud cloud = server::decode_cloud_file(file, limits, field);
    cloud.check_consistent();
    if (cloud.empty() || cloud.size() > limits.max_points_per_scan) std::abort();
  } catch (const server::InvalidRequest&) {
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  waymark::server::pb::AlignAerialRequest request;
  if (!request.ParseFromArray(data, static_cast<int>(size))) return 0;
  decode(request.uav(), "uav");
  decode(request.lidar(), "lidar");
  return 0;
}
