// Fuzz target: the keyframe cloud blob decoder (map/cloud_blob.hpp), which
// reads keyframe clouds back from a store file. Contract: a decode either
// returns a consistent cloud or throws InputError; a decoded cloud encodes
// again to the same bytes.
#include <cstdint>
#include <cstdlib>
#include <string>
#include <string_view>

#include "common/error.hpp"
#include "map/cloud_blob.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  waymark::PointCloud cloud;
  try {
    cloud = waymark::map::decode_cloud_blob(bytes, "fuzz");
  } catch (const waymark::InputError&) {
    return 0;  // a clear refusal is the expected outcome for most inputs
  }
  cloud.check_consistent();
  const std::string again = waymark::map::encode_cloud_blob(cloud);
  if (waymark::map::decode_cloud_blob(again, "fuzz-round-trip").size() != cloud.size()) std::abort();
  return 0;
}
