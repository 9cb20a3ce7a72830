#pragma once
// The tileset a browser follows while a map grows: a 3D Tiles tileset
// over the map's stored Draco tiles as they are (no re-encoding). Each cell
// is a chain of its levels of detail refined by ADD (a finer level adds
// points to the coarser ones, as the map's voxel pyramid does), placed by a
// translation to the cell origin, with the cell's box as bounding volume.
// Content URIs carry the tile version (`?v=`), so a client that reloads the
// tileset after a change fetches only the tiles that changed.
//
// The content is a bare Draco point cloud rather than a 1.0 tile format:
// the viewer decodes it with the Draco decoder and keeps every attribute
// (intensity, class label, session). The standard 3D Tiles 1.0 tileset
// (.pnts, what CesiumJS and other tools read) is the map export, served
// under /3dtiles/.
#include <nlohmann/json.hpp>
#include <vector>

#include "map/map_types.hpp"

namespace waymark::server::http {

nlohmann::json live_tileset(const map::MapInfo& map, const std::vector<map::TileMeta>& tiles);

}  // namespace waymark::server::http
