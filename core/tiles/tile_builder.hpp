#pragma once
// Builds a map's tiles from its keyframes, incrementally: only the cells
// touched by new or moved keyframes (at their old or new pose) are rebuilt,
// and every tile written gets a new version.
#include <cstddef>
#include <list>
#include <unordered_map>
#include <vector>

#include "map/map_store.hpp"
#include "tiles/lod.hpp"
#include "tiles/tile_codec.hpp"
#include "tiles/tile_key.hpp"

namespace waymark::tiles {

// A keyframe with its points sorted into the grid cells they fall in at its
// current pose (points beyond the grid or not finite are left out).
struct PlacedKeyframe {
  map::Keyframe keyframe;
  std::vector<CellKey> cells;                       // sorted
  std::vector<std::vector<std::uint32_t>> members;  // point indices, one list per cell
};

PlacedKeyframe place_keyframe(map::Keyframe keyframe, const TileGrid& grid);

// Keyframes loaded and placed on demand, the most recently used kept.
class KeyframeCache {
 public:
  KeyframeCache(map::MapStore& store, const TileGrid& grid, std::size_t capacity);
  const PlacedKeyframe& get(map::KeyframeId id);
  const TileGrid& grid() const { return grid_; }

 private:
  map::MapStore& store_;
  TileGrid grid_;
  std::size_t capacity_;
  std::list<PlacedKeyframe> entries_;  // most recent first
  std::unordered_map<map::KeyframeId, std::list<PlacedKeyframe>::iterator> index_;
};

// The points of `cell` from the given keyframes, in the map frame relative to
// the cell origin, each with its keyframe's session id. Fields are the union
// of the keyframes' intensity, label and RGB (zero where a keyframe lacks one).
TilePoints gather_cell_points(KeyframeCache& keyframes, const CellKey& cell,
                              const std::vector<map::KeyframeId>& ids);

// Splits a tile into its levels of detail (index = level).
std::vector<TilePoints> split_levels(const TilePoints& points,
                                     const std::vector<std::uint8_t>& levels, int level_count);

struct TileBuilderOptions {
  TileMethod method = TileMethod::kSequential;
  TileOrder order = TileOrder::kChain;  // kHilbert: about 4x faster to encode, a little larger
  int speed = 5;
  std::size_t keyframe_cache = 64;  // keyframe clouds held in memory while building
};

struct TileBuildStats {
  std::size_t dirty_keyframes = 0;  // new or moved keyframes taken into account
  std::size_t cells_rebuilt = 0;    // cells whose tiles were rewritten or removed
  std::size_t tiles_written = 0;    // (cell, level) tiles stored
  std::size_t tiles_removed = 0;
  std::size_t gathered_points = 0;  // keyframe points falling in the rebuilt cells
  std::size_t points = 0;           // of those, points the rebuilt tiles keep
  std::size_t bytes = 0;   // encoded bytes written
  double ms = 0.0;
};

class TileBuilder {
 public:
  TileBuilder(map::MapStore& store, map::MapId map, const TileBuilderOptions& options = {});

  // Rebuilds the cells touched by untiled keyframes, in one transaction.
  TileBuildStats update();
  // Rebuilds every cell of the map from all its keyframes.
  TileBuildStats rebuild_all();

 private:
  TileBuildStats build(bool everything);

  map::MapStore& store_;
  map::MapId map_;
  TileBuilderOptions options_;
};

}  // namespace waymark::tiles
