// Fuzz target: the store's row decoders (store/row_codec.hpp), which read
// back what a SQLite or PostgreSQL column holds: poses (12 doubles),
// information matrices (36), GNSS fixes (7 doubles each) and the
// level-of-detail text. Both backends hand these functions the column's
// bytes unchanged, so one target covers both.
// Contract: a decode either returns finite values or throws InputError; what
// decodes encodes again to the same bytes (text: to the same values).
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <string_view>

#include "common/error.hpp"
#include "store/row_codec.hpp"

namespace {

namespace store = waymark::store;

void pose(std::string_view bytes) {
  Eigen::Isometry3d decoded;
  try {
    decoded = store::blob_pose(bytes, "fuzz");
  } catch (const waymark::InputError&) {
    return;
  }
  if (!decoded.matrix().allFinite()) std::abort();
  if (store::pose_blob(decoded) != bytes) std::abort();
}

void doubles(std::string_view bytes, std::size_t expected) {
  std::vector<double> values;
  try {
    values = store::blob_doubles(bytes, expected, "fuzz", "fuzzed doubles");
  } catch (const waymark::InputError&) {
    return;
  }
  if (expected != 0 && values.size() != expected) std::abort();
  for (const double v : values)
    if (!std::isfinite(v)) std::abort();
  if (store::doubles_blob(values.data(), values.size()) != bytes) std::abort();
}

void gnss(std::string_view bytes) {
  std::vector<waymark::map::GnssFix> fixes;
  try {
    fixes = store::blob_gnss(bytes, "fuzz");
  } catch (const waymark::InputError&) {
    return;
  }
  if (store::gnss_blob(fixes) != bytes) std::abort();
}

void lod(std::string_view bytes) {
  waymark::tiles::LodConfig parsed;
  try {
    parsed = store::parse_lod(std::string(bytes), "fuzz");
  } catch (const waymark::InputError&) {
    return;
  }
  // Printed with 17 digits, every finite value reads back exactly.
  for (const double v : parsed.voxel_m)
    if (!std::isfinite(v)) return;
  if (!std::isfinite(parsed.resolution_m)) return;
  const waymark::tiles::LodConfig again = store::parse_lod(store::lod_text(parsed), "fuzz-again");
  if (again.voxel_m != parsed.voxel_m) std::abort();
  if (parsed.resolution_m > 0.0 && again.resolution_m != parsed.resolution_m) std::abort();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  pose(bytes);
  doubles(bytes, 0);
  doubles(bytes, 36);  // an edge's information matrix
  gnss(bytes);
  lod(bytes);
  return 0;
}
