// Fuzz target: geodetic strings ("LAT,LON[,H]", geo::parse_geodetic), as
// `--origin` options and map settings give them, and the local frame built on
// what parses (the map's georeference).
// Contract: a string either parses to a point within check_geodetic's ranges or
// throws InputError; a frame on that point maps its own origin to (0, 0, 0)
// and a point 100 m east back to where it came from.
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <string>

#include "common/error.hpp"
#include "geo/geo_frame.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  namespace geo = waymark::geo;
  const std::string text(reinterpret_cast<const char*>(data), size);
  geo::Geodetic g;
  try {
    g = geo::parse_geodetic(text, "fuzz");
  } catch (const waymark::InputError&) {
    return 0;
  }
  if (!std::isfinite(g.lat_deg) || !std::isfinite(g.lon_deg) || !std::isfinite(g.h_m)) std::abort();
  if (std::abs(g.lat_deg) > 90.0 || std::abs(g.lon_deg) > 540.0) std::abort();
  // Heights far off the Earth make the frame's numbers meaningless, not wrong.
  if (std::abs(g.h_m) > 1e5) return 0;
  const geo::GeoFrame frame(g);
  if (frame.to_enu(g).norm() > 1e-3) std::abort();
  const Eigen::Vector3d east(100.0, 0.0, 0.0);
  if ((frame.to_enu(frame.to_geodetic(east)) - east).norm() > 1e-3) std::abort();
  return 0;
}
