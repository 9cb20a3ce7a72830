#include "mapping/aerial_map.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <utility>
#include <vector>

#include "common/error.hpp"
#include "tiles/tile_codec.hpp"

namespace waymark::mapping {

namespace {

// The fields a layer keeps of the UAV cloud (the ones tiles carry).
constexpr std::uint32_t kLayerFields = kIntensity | kLabel | kRgb;

// One piece of the aligned cloud: the points of one tile column, relative
// to the column's corner (the keyframe's pose).
struct Piece {
  Eigen::Vector3d corner = Eigen::Vector3d::Zero();
  PointCloud cloud;
};

std::map<std::pair<std::int64_t, std::int64_t>, Piece> cut_into_columns(
    const PointCloud& uav, const Eigen::Matrix4d& T_map_uav, double edge_m) {
  std::map<std::pair<std::int64_t, std::int64_t>, Piece> pieces;
  const std::uint32_t fields = uav.fields & kLayerFields;
  for (std::size_t i = 0; i < uav.size(); ++i) {
    const Eigen::Vector3d p = (T_map_uav * uav.position(i).homogeneous()).head<3>();
    if (!p.allFinite()) continue;
    const auto cx = static_cast<std::int64_t>(std::floor(p.x() / edge_m));
    const auto cy = static_cast<std::int64_t>(std::floor(p.y() / edge_m));
    auto [it, added] = pieces.try_emplace({cx, cy});
    Piece& piece = it->second;
    if (added) {
      piece.corner =
          Eigen::Vector3d(static_cast<double>(cx) * edge_m, static_cast<double>(cy) * edge_m, 0.0);
      piece.cloud.enable(fields);
    }
    piece.cloud.xyz.push_back((p - piece.corner).cast<float>());
    if (piece.cloud.has_intensity()) piece.cloud.intensity.push_back(uav.intensity[i]);
    if (piece.cloud.has_label()) piece.cloud.label.push_back(uav.label[i]);
    if (piece.cloud.has_rgb()) piece.cloud.rgb.push_back(uav.rgb[i]);
  }
  return pieces;
}

}  // namespace

std::string aerial_layer_name(const std::string& map_name) {
  return map_name + kAerialLayerSuffix;
}

bool is_layer_map_name(const std::string& name) {
  return name.find('~') != std::string::npos;
}

std::optional<map::MapInfo> find_aerial_layer(map::MapStore& store, const map::MapInfo& map) {
  // The layer is its map's tenant's: names are unique per tenant only.
  return store.find_map(aerial_layer_name(map.name), map.tenant);
}

PointCloud map_cloud_from_tiles(map::MapStore& store, const map::MapInfo& map,
                                std::size_t max_points, int* levels_used) {
  const std::vector<map::TileMeta> tiles = store.list_tiles(map.id);
  // Points per level; levels are read coarsest first while they fit.
  std::vector<std::uint64_t> per_level(tiles::kMaxLevels, 0);
  for (const map::TileMeta& t : tiles) per_level[static_cast<std::size_t>(t.key.level)] += t.points;
  int levels = 0;
  std::uint64_t total = 0;
  for (int level = 0; level < tiles::kMaxLevels; ++level) {
    const std::uint64_t n = per_level[static_cast<std::size_t>(level)];
    if (n == 0) break;
    if (levels > 0 && total + n > max_points) break;
    total += n;
    levels = level + 1;
  }
  if (levels_used) *levels_used = levels;
  PointCloud cloud;
  if (levels == 0) return cloud;
  // Positions relative to the map's centre keep float precision on a large map.
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  const tiles::TileGrid grid(map.tiling.tile_edge_m);
  for (const map::TileMeta& t : tiles) centre += grid.cell_origin(t.key.cell);
  cloud.origin = centre / static_cast<double>(tiles.size());
  cloud.xyz.reserve(total);
  for (const map::TileMeta& t : tiles) {
    if (t.key.level >= levels) continue;
    const auto record = store.get_tile(map.id, t.key);
    if (!record) continue;  // removed since the listing
    const tiles::TilePoints points = tiles::decode_tile(
        record->data, store.location() + ": tile " + tiles::tile_key_name(t.key));
    for (std::size_t i = 0; i < points.size(); ++i)
      cloud.xyz.push_back((points.cloud.position(i) - cloud.origin).cast<float>());
  }
  return cloud;
}

AerialMapResult align_aerial_to_map(map::MapStore& store, const map::MapInfo& map,
                                    const PointCloud& uav, const AerialMapOptions& options) {
  AerialMapResult result;
  result.map_version = store.get_map(map.id).version;
  const PointCloud target =
      map_cloud_from_tiles(store, map, options.max_map_points, &result.map_levels);
  if (target.empty()) {
    throw InputError(store.location(), "map '" + map.name +
                                           "' has no tiles yet to align against: stream a"
                                           " session into it and let it be tiled first");
  }
  result.map_points = target.size();
  result.alignment = aerial::align_aerial(uav, target, options.align);
  return result;
}

bool delete_aerial_layer(map::MapStore& store, const map::MapInfo& map) {
  const std::optional<map::MapInfo> layer = find_aerial_layer(store, map);
  if (!layer) return false;
  store.delete_map(layer->id);
  return true;
}

namespace {

bool same_origin(const std::optional<geo::Geodetic>& a, const std::optional<geo::Geodetic>& b) {
  if (!a || !b) return !a && !b;
  return a->lat_deg == b->lat_deg && a->lon_deg == b->lon_deg && a->h_m == b->h_m;
}

// The map's layer, made empty for a new cloud: an existing layer keeps its
// map (its id and its version counter, so every tile written next gets a
// version above any a client has seen) and loses its sessions; a new one
// takes the map's tiling, tenant and origin. An existing layer kept before
// its map had an origin takes it now (exports read the map's anyway).
map::MapInfo empty_layer(map::MapStore& store, const map::MapInfo& map) {
  if (std::optional<map::MapInfo> layer = find_aerial_layer(store, map)) {
    for (const map::SessionInfo& s : store.list_sessions(layer->id)) store.delete_session(s.id);
    if (map.origin && !same_origin(layer->origin, map.origin))
      store.set_geodetic_origin(layer->id, *map.origin);
    return *layer;
  }
  map::MapInfo layer = store.create_map(aerial_layer_name(map.name), map.tiling, map.tenant);
  if (map.origin) store.set_geodetic_origin(layer.id, *map.origin);
  return layer;
}

}  // namespace

AerialLayerInfo keep_aerial_layer(map::MapStore& store, const map::MapInfo& map,
                                  const PointCloud& uav, const Eigen::Matrix4d& T_map_uav,
                                  const map::TileBuilderOptions& tile_options) {
  if (!T_map_uav.allFinite()) throw InputError("aerial layer", "the similarity is not finite");
  // The pieces are made before the write transaction, which then only stores them.
  const auto pieces = cut_into_columns(uav, T_map_uav, map.tiling.tile_edge_m);
  if (pieces.empty()) throw InputError("aerial layer", "the UAV cloud has no finite points");
  AerialLayerInfo info;
  std::int64_t replaced_at = 0;  // the layer's version before this cloud: older tiles are stale
  {
    map::Transaction transaction(store);
    info.layer = empty_layer(store, map);
    replaced_at = store.get_map(info.layer.id).version;
    info.session = store.create_session(info.layer.id, kAerialSessionKind, kAerialSessionKind).id;
    std::int64_t sequence = 0;
    for (const auto& [column, piece] : pieces) {
      map::Keyframe keyframe;
      keyframe.session = info.session;
      keyframe.sequence = sequence++;
      keyframe.pose = Eigen::Translation3d(piece.corner) * Eigen::Isometry3d::Identity();
      keyframe.cloud = piece.cloud;
      // A layer has no map-level work (no worker takes it): done as stored.
      store.mark_worked(store.add_keyframe(keyframe));
      info.points += piece.cloud.size();
    }
    info.keyframes = pieces.size();
    transaction.commit();
  }
  map::TileBuilder builder(store, info.layer.id, tile_options);
  info.tiling = builder.update();
  // Tiles of the old cloud that the new one does not cover: the build wrote
  // every tile the new cloud has, so whatever is older is gone from the layer.
  for (const map::TileMeta& t : store.list_tiles(info.layer.id)) {
    if (t.version > replaced_at) continue;
    store.remove_tile(info.layer.id, t.key);
    ++info.tiling.tiles_removed;
  }
  info.layer = store.get_map(info.layer.id);
  return info;
}

}  // namespace waymark::mapping
