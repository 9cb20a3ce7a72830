// Fuzz target: a sequence's per-point time files (times/NAME.bin beside the
// scans, io::decode_point_times). times.txt is fuzz_trajectory's.
// Input layout: a little-endian u16 point count, then the file's bytes.
// Contract: the file either gives exactly one finite time per point or is
// refused with InputError.
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "cloud/sequence.hpp"
#include "common/error.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size < 2) return 0;
  const std::size_t points = data[0] | std::size_t{data[1]} << 8;
  const std::string_view bytes(reinterpret_cast<const char*>(data) + 2, size - 2);
  try {
    const std::vector<double> times = waymark::io::decode_point_times(bytes, points, "fuzz");
    if (times.size() != points) std::abort();
    for (const double t : times)
      if (!std::isfinite(t)) std::abort();
  } catch (const waymark::InputError&) {
  }
  return 0;
}
