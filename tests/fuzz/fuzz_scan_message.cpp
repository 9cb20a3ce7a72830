// Fuzz target: a Scan message as waymarkd unpacks it from StreamScans and
// UploadScans (the protobuf parse, then server::scan_item: the packed point
// arrays or the Draco stream, the prior transform, the GNSS fixes).
// Contract: a message either becomes a scan item whose cloud is consistent,
// finite and within the point limit, or is refused with InvalidRequest (a
// field named in the message); nothing else escapes.
#include <cmath>
#include <cstdint>
#include <cstdlib>

#include "convert.hpp"
#include "handlers/session_handlers.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  namespace server = waymark::server;
  server::pb::Scan scan;
  if (!scan.ParseFromArray(data, static_cast<int>(size))) return 0;
  server::Limits limits;
  limits.max_points_per_scan = 100000;  // keeps each run short; the check is the same
  std::vector<waymark::map::GnssFix> pending;
  for (const bool upload : {false, true}) {
    try {
      const server::ScanItem item = server::scan_item(scan, limits, upload, 0, pending);
      item.cloud.check_consistent();
      if (item.cloud.empty() || item.cloud.size() > limits.max_points_per_scan) std::abort();
      for (const auto& p : item.cloud.xyz)
        if (!p.allFinite()) std::abort();
      if (!std::isfinite(item.cloud.timestamp)) std::abort();
      if (upload && !item.extras.sequence) std::abort();
    } catch (const server::InvalidRequest& e) {
      if (std::string_view(e.what()).empty()) std::abort();
    }
  }
  return 0;
}
