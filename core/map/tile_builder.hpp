#pragma once
// Map upkeep: builds a map's tiles from its keyframes, incrementally: only the cells
// touched by new or moved keyframes (at their old or new pose) are rebuilt,
// and every tile written gets a new version.
#include <atomic>
#include <cstddef>
#include <list>
#include <unordered_map>
#include <vector>

#include "map/map_store.hpp"
#include "tiles/lod.hpp"
#include "tiles/tile_codec.hpp"
#include "tiles/tile_key.hpp"

namespace waymark::map {

using tiles::CellKey;
using tiles::TileGrid;
using tiles::TileKey;
using tiles::TilePoints;

// A keyframe with its points sorted into the grid cells they fall in at its
// current pose (points beyond the grid or not finite are left out).
struct PlacedKeyframe {
  Keyframe keyframe;
  std::vector<CellKey> cells;                       // sorted
  std::vector<std::vector<std::uint32_t>> members;  // point indices, one list per cell
};

PlacedKeyframe place_keyframe(Keyframe keyframe, const TileGrid& grid);

// Keyframes loaded and placed on demand, the most recently used kept.
class KeyframeCache {
 public:
  KeyframeCache(MapStore& store, const TileGrid& grid, std::size_t capacity);
  const PlacedKeyframe& get(KeyframeId id);
  const TileGrid& grid() const { return grid_; }

 private:
  MapStore& store_;
  TileGrid grid_;
  std::size_t capacity_;
  std::list<PlacedKeyframe> entries_;  // most recent first
  std::unordered_map<KeyframeId, std::list<PlacedKeyframe>::iterator> index_;
};

// The points of `cell` from the given keyframes, in the map frame relative to
// the cell origin, each with its keyframe's session id. Fields are the union
// of the keyframes' intensity, label and RGB (zero where a keyframe lacks one).
TilePoints gather_cell_points(KeyframeCache& keyframes, const CellKey& cell,
                              const std::vector<KeyframeId>& ids);

struct TileBuilderOptions {
  tiles::TileMethod method = tiles::TileMethod::kSequential;
  tiles::TileOrder order =
      tiles::TileOrder::kChain;  // kHilbert: about 4x faster to encode, a little larger
  int speed = 5;
  std::size_t keyframe_cache = 64;  // keyframe clouds held in memory while building
  // When set and it turns true, a build stops between cells, writing
  // nothing (the dirty keyframes stay untiled): a server's bounded drain.
  const std::atomic<bool>* stop = nullptr;
};

// One tile written or removed by a build, with the version it now has
// (what a client compares to fetch only what changed).
struct TileChange {
  TileKey key;
  std::int64_t version = 0;  // 0 for a removed tile
  bool removed = false;
};

struct TileBuildStats {
  std::size_t dirty_keyframes = 0;  // new or moved keyframes taken into account
  std::size_t cells_rebuilt = 0;    // cells whose tiles were rewritten or removed
  std::size_t tiles_written = 0;    // (cell, level) tiles stored
  std::size_t tiles_removed = 0;
  std::size_t gathered_points = 0;  // keyframe points falling in the rebuilt cells
  std::size_t points = 0;           // of those, points the rebuilt tiles keep
  std::size_t bytes = 0;            // encoded bytes written
  double ms = 0.0;
  double write_ms = 0.0;  // of ms, the write transaction (the store's write lock held)
  bool stopped = false;   // TileBuilderOptions::stop ended it; nothing was written
  std::vector<TileChange> changes;  // every tile written or removed, in key order
};

class TileBuilder {
 public:
  TileBuilder(MapStore& store, MapId map, const TileBuilderOptions& options = {});

  // Rebuilds the cells touched by untiled keyframes: read and encoded
  // outside any transaction, written in one short one. One build of a map
  // at a time (its MapWorker's), as only it moves and tiles keyframes.
  TileBuildStats update();
  // Rebuilds every cell of the map from all its keyframes.
  TileBuildStats rebuild_all();

 private:
  TileBuildStats build(bool everything);
  bool stop_requested() const;
  static TileBuildStats stopped(TileBuildStats& stats);

  MapStore& store_;
  MapId map_;
  TileBuilderOptions options_;
};

}  // namespace waymark::map
