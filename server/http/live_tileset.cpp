#include "http/live_tileset.hpp"

#include <algorithm>
#include <map>

namespace waymark::server::http {

namespace {

using nlohmann::json;

json box(const Vec3d& min, const Vec3d& max) {
  const Vec3d c = 0.5 * (min + max);
  const Vec3d h = 0.5 * (max - min);
  return {c.x(), c.y(), c.z(), h.x(), 0.0, 0.0, 0.0, h.y(), 0.0, 0.0, 0.0, h.z()};
}

// Column-major 4x4 translation.
json translation(const Vec3d& t) {
  return {1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, t.x(), t.y(), t.z(), 1.0};
}

// The levels of one cell, finest innermost. Boxes are in the cell's frame
// (the transform on the chain's first node moves them with it).
json cell_chain(const map::MapInfo& map, const tiles::TileGrid& grid, const tiles::CellKey& cell,
                const std::map<int, const map::TileMeta*>& levels) {
  const double edge = grid.edge();
  const json cell_box = box(Vec3d::Zero(), Vec3d::Constant(edge));
  const auto& voxels = map.tiling.lod.voxel_m;
  const int last = levels.rbegin()->first;
  json child;
  for (int level = last; level >= 0; --level) {
    json node = {{"boundingVolume", {{"box", cell_box}}}};
    const auto it = levels.find(level);
    if (it != levels.end()) {
      const map::TileMeta& t = *it->second;
      node["content"] = {
          {"uri", "tiles/" + tiles::tile_key_name(t.key) + ".drc?v=" + std::to_string(t.version)}};
      node["extras"] = {{"points", t.points}, {"version", t.version}};
    }
    // Shown without its children, a thinned level is as coarse as its voxels.
    const bool thinned = level < static_cast<int>(voxels.size());
    node["geometricError"] =
        thinned && level < last ? voxels[static_cast<std::size_t>(level)] : 0.0;
    if (!child.is_null()) node["children"] = json::array({child});
    child = std::move(node);
  }
  child["transform"] = translation(grid.cell_origin(cell));
  return child;
}

}  // namespace

json live_tileset(const map::MapInfo& map, const std::vector<map::TileMeta>& tiles) {
  const tiles::TileGrid grid(map.tiling.tile_edge_m);
  std::map<tiles::CellKey, std::map<int, const map::TileMeta*>> cells;
  for (const map::TileMeta& t : tiles) cells[t.key.cell][t.key.level] = &t;

  Vec3d min = Vec3d::Zero();
  Vec3d max = Vec3d::Constant(grid.edge());
  bool first = true;
  json children = json::array();
  for (const auto& [cell, levels] : cells) {
    const Vec3d lo = grid.cell_origin(cell);
    const Vec3d hi = lo + Vec3d::Constant(grid.edge());
    min = first ? lo : min.cwiseMin(lo);
    max = first ? hi : max.cwiseMax(hi);
    first = false;
    children.push_back(cell_chain(map, grid, cell, levels));
  }
  const double diagonal = (max - min).norm();
  json root = {{"boundingVolume", {{"box", box(min, max)}}},
               {"geometricError", diagonal},
               {"refine", "ADD"},
               {"children", children}};
  return {
      {"asset", {{"version", "1.0"}, {"generator", "waymarkd"}}},
      {"geometricError", diagonal},
      {"extras", {{"map", map.name}, {"map_version", map.version}, {"tile_edge_m", grid.edge()}}},
      {"root", root}};
}

}  // namespace waymark::server::http
