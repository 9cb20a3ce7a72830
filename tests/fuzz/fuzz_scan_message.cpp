// Fuzz target: a Scan message as waymarkd unpacks it from StreamScans and
// UploadScans: the protobuf parse, then the decoders session_handlers'
// scan_item calls (server/convert.hpp): the packed point arrays or the Draco
// stream (decode_points), the prior transform and the GNSS fixes (from_proto).
// Contract: each part either decodes to finite values within the point limit
// or is refused with InvalidRequest naming the field; nothing else escapes.
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "convert.hpp"

namespace {

namespace server = waymark::server;

template <typename Decode>
void refused_cleanly_or(Decode&& decode) {
  try {
    decode();
  } catch (const server::InvalidRequest& e) {
    if (std::string_view(e.what()).empty()) std::abort();  // a refusal must say why
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  server::pb::Scan scan;
  if (!scan.ParseFromArray(data, static_cast<int>(size))) return 0;
  server::Limits limits;
  limits.max_points_per_scan = 100000;  // keeps each run short; the check is the same
  refused_cleanly_or([&] {
    const waymark::PointCloud cloud = server::decode_points(scan.cloud(), limits, "scan.cloud");
    cloud.check_consistent();
    if (cloud.empty() || cloud.size() > limits.max_points_per_scan) std::abort();
    for (const auto& p : cloud.xyz)
      if (!p.allFinite()) std::abort();
    if (cloud.has_time()) {
      for (const double t : cloud.time)
        if (!std::isfinite(t)) std::abort();
    }
  });
  if (scan.has_prior()) {
    refused_cleanly_or([&] {
      const Eigen::Matrix4d m = server::from_proto(scan.prior(), "scan.prior", true);
      if (!m.allFinite()) std::abort();
    });
  }
  for (int i = 0; i < scan.gnss_size(); ++i) {
    refused_cleanly_or([&] {
      const waymark::map::GnssFix fix = server::from_proto(scan.gnss(i), "scan.gnss");
      if (!std::isfinite(fix.time) || !(fix.sigma_enu_m.array() > 0.0).all()) std::abort();
      if (std::abs(fix.position.lat_deg) > 90.0 || std::abs(fix.position.lon_deg) > 180.0)
        std::abort();
    });
  }
  return 0;
}
