#pragma once
// A UAV cloud against a stored map: the similarity that puts the UAV cloud
// into the map frame, found against the map's own tiles (core/aerial does
// the alignment), and the aligned cloud kept with the map as its aerial
// layer.
//
// The aerial layer is a map of its own in the store, named after its map
// with kAerialLayerSuffix (a '~', which no map name the server accepts
// carries), with the map's tiling, origin and tenant. Its points lie in the
// map's frame, so an export of the map takes the map's geodetic origin for
// the layer too (a map may get its origin after its layer was kept; the
// layer's own row takes it when the layer is kept again). It holds one session
// of kind kAerialSessionKind whose keyframes are the aligned cloud cut into
// tile columns, tiled like any map: so the layer has its own tiles and
// versions, and every store backend keeps it without a schema of its own.
// Keeping a new layer replaces the old one's cloud in the same layer map:
// its id stays and its tile versions go on rising (a client that fetched a
// tile at version V sees a higher one for that tile, or the tile gone).
#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>

#include "aerial/align_aerial.hpp"
#include "cloud/point_cloud.hpp"
#include "map/map_store.hpp"
#include "map/tile_builder.hpp"

namespace waymark::mapping {

inline constexpr const char* kAerialLayerSuffix = "~aerial";
inline constexpr const char* kAerialSessionKind = "aerial";

// "<map>~aerial".
std::string aerial_layer_name(const std::string& map_name);
// True for the name of any map's layer (maps a listing of maps leaves out).
bool is_layer_map_name(const std::string& name);
// The map's aerial layer, if it has one.
std::optional<map::MapInfo> find_aerial_layer(map::MapStore& store, const map::MapInfo& map);

// The map's points for alignment: its stored tiles, the coarse levels first,
// as many levels as stay within `max_points` (at least the coarsest), in the
// map frame. `levels_used` gets how many levels were read.
PointCloud map_cloud_from_tiles(map::MapStore& store, const map::MapInfo& map,
                                std::size_t max_points, int* levels_used = nullptr);

struct AerialMapOptions {
  aerial::AerialOptions align;
  std::size_t max_map_points = 2'000'000;  // read from the map's tiles
};

struct AerialMapResult {
  aerial::AerialResult alignment;  // transform: T_map_uav, a similarity
  std::size_t map_points = 0;      // map points aligned against
  int map_levels = 0;              // tile levels they came from
  std::int64_t map_version = 0;    // the map's version when its tiles were read
};

// Aligns `uav` (its own frame and units) to the map's stored tiles. Throws
// InputError when the map has no tiles yet; an alignment that fails its
// checks is a result with converged = false and the reason.
AerialMapResult align_aerial_to_map(map::MapStore& store, const map::MapInfo& map,
                                    const PointCloud& uav, const AerialMapOptions& options = {});

struct AerialLayerInfo {
  map::MapInfo layer;  // the layer's own map (its id, version, tiling)
  map::SessionId session = 0;
  std::size_t keyframes = 0;  // pieces the cloud was cut into
  std::size_t points = 0;
  map::TileBuildStats tiling;
};

// Keeps `uav` moved by the similarity T_map_uav as the map's aerial layer,
// replacing the cloud of any layer the map had (the layer's tiles the new
// cloud does not cover are removed), and tiles it. Every field of the cloud
// the tiles carry (intensity, labels, colour) is kept.
AerialLayerInfo keep_aerial_layer(map::MapStore& store, const map::MapInfo& map,
                                  const PointCloud& uav, const Eigen::Matrix4d& T_map_uav,
                                  const map::TileBuilderOptions& tile_options = {});

// Deletes the map's aerial layer; false when it has none.
bool delete_aerial_layer(map::MapStore& store, const map::MapInfo& map);

}  // namespace waymark::mapping
