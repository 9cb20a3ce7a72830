#pragma once
// Encoding a whole cloud file as map tiles, offline: cut into grid cells,
// split into levels of detail, encode every tile, decode them all again and
// measure sizes, single-core throughput and the largest per-point error.
// Behind `waymark tile-encode` and bench/bench_tiles.
#include <cstdint>
#include <vector>

#include "cloud/point_cloud.hpp"
#include "tiles/lod.hpp"
#include "tiles/tile_codec.hpp"

namespace waymark::tiles {

// Splits a tile into its levels of detail (index = level) by the levels
// assign_levels gave its points; kDroppedLevel points are left out.
std::vector<TilePoints> split_levels(const TilePoints& points,
                                     const std::vector<std::uint8_t>& levels, int level_count);

struct CloudTilingOptions {
  double tile_edge = 32.0;  // in the cloud's units
  bool levels_of_detail = true;
  LodConfig lod;
  TileCodecOptions codec;
  std::uint32_t session = 1;  // session id given to every point (the map keeps one)
  bool with_session = true;
  bool measure_attributes = false;  // fill CloudTilingReport::breakdown (encodes each tile 6 times)
  int timing_passes = 3;            // encode and decode passes; the fastest counts
};

struct CloudTilingReport {
  std::uint64_t points = 0;
  std::uint64_t tiles = 0;
  std::uint64_t bytes = 0;
  double max_error = 0.0;       // largest distance of a decoded point to its original
  double error_bound = 0.0;     // what the codec guarantees
  std::uint64_t unmatched = 0;  // decoded points with no original in reach (0 unless broken)
  TileByteBreakdown breakdown;  // summed over tiles, when measure_attributes
  // CPU seconds of the calling thread (one core): tiling, levels and Draco
  // encoding; Draco decoding into point clouds (the fastest of the passes).
  double encode_seconds = 0.0;
  double decode_seconds = 0.0;
  double encode_mpts_s() const { return encode_seconds > 0 ? points / encode_seconds / 1e6 : 0.0; }
  double decode_mpts_s() const { return decode_seconds > 0 ? points / decode_seconds / 1e6 : 0.0; }
};

// Throws InputError for invalid options or a cloud beyond the grid.
CloudTilingReport encode_cloud_as_tiles(const PointCloud& cloud, const CloudTilingOptions& options);

}  // namespace waymark::tiles
