// OGC 3D Tiles 1.0 export: one .pnts tile per (cell, level of detail), its
// points compressed with 3DTILES_draco_point_compression, and a hierarchical
// tileset.json: a quadtree over the grid cells (each node's box holds its
// children, so a viewer culls whole blocks at once), and under it each cell
// a chain of levels refined by ADD (a finer level adds points to the coarser
// ones, as our voxel pyramid does), each with the geometric error of
// rendering it without its children.
//
// Tile contents are in the map frame relative to their cell origin
// (RTC_CENTER); when the map has a geodetic origin the root transform takes
// the map's east-north-up frame to Earth-centred, Earth-fixed coordinates, so
// CesiumJS places the map on the globe. Without one the tileset stays local
// (three.js 3D Tiles loaders show it as is).
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>

#include "common/error.hpp"
#include "map/export_writers.hpp"

namespace waymark::map {

namespace {

using nlohmann::json;
using tiles::CellKey;
using tiles::TileKey;
using tiles::TilePoints;

constexpr char kDracoExtension[] = "3DTILES_draco_point_compression";

const char* component_type(int bytes) {
  switch (bytes) {
    case 1:
      return "UNSIGNED_BYTE";
    case 2:
      return "UNSIGNED_SHORT";
    default:
      return "UNSIGNED_INT";
  }
}

template <typename T>
void append(std::string& out, T value) {
  out.append(reinterpret_cast<const char*>(&value), sizeof(T));
}

// Pads `text` with `fill` so that `offset + text.size()` is a multiple of 8,
// as the tile format requires of every section.
void pad_to_8(std::string& text, std::size_t offset, char fill) {
  while ((offset + text.size()) % 8 != 0) text.push_back(fill);
}

json feature_table(std::size_t points, const Vec3d& rtc_center, std::size_t draco_bytes,
                   const tiles::TileAttributeIds& ids) {
  json properties = {{"POSITION", ids.position}};
  json table = {{"POINTS_LENGTH", points},
                {"RTC_CENTER", {rtc_center.x(), rtc_center.y(), rtc_center.z()}},
                {"POSITION", {{"byteOffset", 0}}}};
  if (ids.color >= 0) {
    table["RGB"] = {{"byteOffset", 0}};
    properties["RGB"] = ids.color;
  }
  table["extensions"][kDracoExtension] = {
      {"properties", properties}, {"byteOffset", 0}, {"byteLength", draco_bytes}};
  return table;
}

// Per-point properties live in the batch table, also inside the Draco data.
json batch_table(const tiles::TileAttributeIds& ids) {
  json table = json::object();
  json properties = json::object();
  const auto property = [&](const char* name, int id, int bytes) {
    if (id < 0) return;
    table[name] = {{"byteOffset", 0}, {"type", "SCALAR"}, {"componentType", component_type(bytes)}};
    properties[name] = id;
  };
  property("Intensity", ids.intensity, ids.intensity_bytes);
  property("Classification", ids.label, ids.label_bytes);
  property("Session", ids.session, ids.session_bytes);
  if (properties.empty()) return json();
  table["extensions"][kDracoExtension] = {{"properties", properties}};
  return table;
}

std::string pnts_tile(std::size_t points, const Vec3d& rtc_center, const std::string& draco,
                      const tiles::TileAttributeIds& ids) {
  constexpr std::size_t kHeader = 28;
  std::string feature_json = feature_table(points, rtc_center, draco.size(), ids).dump();
  pad_to_8(feature_json, kHeader, ' ');
  std::string feature_binary = draco;
  pad_to_8(feature_binary, 0, '\0');
  const json batch = batch_table(ids);
  std::string batch_json = batch.is_null() ? std::string() : batch.dump();
  if (!batch_json.empty())
    pad_to_8(batch_json, kHeader + feature_json.size() + feature_binary.size(), ' ');
  const std::size_t total =
      kHeader + feature_json.size() + feature_binary.size() + batch_json.size();
  if (total > 0xFFFFFFFFu) throw InputError("3D Tiles export", "a tile exceeds 4 GB");
  std::string out = "pnts";
  append(out, std::uint32_t{1});
  append(out, static_cast<std::uint32_t>(total));
  append(out, static_cast<std::uint32_t>(feature_json.size()));
  append(out, static_cast<std::uint32_t>(feature_binary.size()));
  append(out, static_cast<std::uint32_t>(batch_json.size()));
  append(out, std::uint32_t{0});  // batch table binary: everything is in the Draco data
  out += feature_json;
  out += feature_binary;
  out += batch_json;
  return out;
}

Bounds merge(Bounds a, const Bounds& b) {
  if (b.empty) return a;
  if (a.empty) return b;
  a.min = a.min.cwiseMin(b.min);
  a.max = a.max.cwiseMax(b.max);
  return a;
}

json box(const Bounds& b) {
  const Vec3d c = 0.5 * (b.min + b.max);
  // A degenerate box confuses culling; give every axis some thickness.
  const Vec3d h = (0.5 * (b.max - b.min)).cwiseMax(Vec3d::Constant(0.01));
  return {c.x(), c.y(), c.z(), h.x(), 0.0, 0.0, 0.0, h.y(), 0.0, 0.0, 0.0, h.z()};
}

struct WrittenTile {
  std::string uri;
  Bounds bounds;
};

class TilesetWriter final : public detail::ExportWriter {
 public:
  explicit TilesetWriter(const detail::ExportContext& context)
      : context_(context), dir_(context.options.out) {
    std::error_code ec;
    std::filesystem::create_directories(dir_ / "tiles", ec);
    if (!std::filesystem::is_directory(dir_ / "tiles")) {
      throw InputError(dir_.string(), "cannot create the output directory");
    }
  }

  void add(const TileKey& key, const TilePoints& points) override {
    tiles::TileCodecOptions options;
    options.precision_m = context_.map.tiling.precision_m;
    options.rgb8 = true;  // the RGB semantic is uint8
    tiles::TileAttributeIds ids;
    const std::string draco = tiles::encode_tile(points, options, &ids);
    const std::string tile = pnts_tile(points.size(), points.cloud.origin, draco, ids);
    const std::string uri = "tiles/" + tiles::tile_key_name(key) + ".pnts";
    const std::string path = (dir_ / uri).string();
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(tile.data(), static_cast<std::streamsize>(tile.size()));
    out.close();
    if (!out) throw InputError(path, "cannot write the tile");
    // Decoded points lie within the precision of the originals: the box
    // holds them wherever the quantisation puts them.
    Bounds bounds = points.cloud.bounds();
    bounds.min -= Vec3d::Constant(options.precision_m);
    bounds.max += Vec3d::Constant(options.precision_m);
    cells_[key.cell][key.level] = {uri, bounds};
    points_ += points.size();
    bytes_ += tile.size();
    ++tiles_;
  }

  ExportStats finish() override {
    std::vector<CellKey> keys;
    for (const auto& entry : cells_) keys.push_back(entry.first);
    Node top = keys.empty() ? Node{json::object(), Bounds{}} : block(keys, top_shift(keys));
    Bounds all = top.bounds;
    if (all.empty) {
      all.min = all.max = Vec3d::Zero();
      all.empty = false;
    }
    json root = top.tile;
    root["boundingVolume"] = {{"box", box(all)}};
    const double diagonal = (all.max - all.min).norm();
    root["geometricError"] = std::max(
        {2.0 * context_.map.tiling.tile_edge_m, diagonal / 4, root.value("geometricError", 0.0)});
    root["refine"] = "ADD";
    if (context_.frame) root["transform"] = enu_to_ecef_transform();
    const json tileset = {
        {"asset", {{"version", "1.0"}, {"generator", "waymark map export"}}},
        {"extensionsUsed", {kDracoExtension}},
        {"extensionsRequired", {kDracoExtension}},
        {"geometricError", std::max(4.0 * context_.map.tiling.tile_edge_m, diagonal)},
        {"root", root}};
    const std::string path = (dir_ / "tileset.json").string();
    std::ofstream out(path, std::ios::trunc);
    out << tileset.dump(1) << "\n";
    out.close();
    if (!out) throw InputError(path, "cannot write the tileset");
    std::error_code ec;
    return {points_, bytes_ + static_cast<std::uint64_t>(std::filesystem::file_size(path, ec)),
            tiles_};
  }

 private:
  struct Node {
    json tile;  // the tileset node
    Bounds bounds;
  };

  // Quadtree blocks count cells from the lowest cell of the map, so that
  // negative cell indices shift like positive ones.
  std::pair<std::int64_t, std::int64_t> block_of(const CellKey& k, int shift) const {
    return {(std::int64_t{k.x} - corner_x_) >> shift, (std::int64_t{k.y} - corner_y_) >> shift};
  }

  // The quadtree level at which all cells fall in one block.
  int top_shift(const std::vector<CellKey>& keys) {
    corner_x_ = corner_y_ = std::numeric_limits<std::int64_t>::max();
    for (const CellKey& k : keys) {
      corner_x_ = std::min<std::int64_t>(corner_x_, k.x);
      corner_y_ = std::min<std::int64_t>(corner_y_, k.y);
    }
    int shift = 0;
    const auto one_block = [&](int s) {
      return std::all_of(keys.begin(), keys.end(),
                         [&](const CellKey& k) { return block_of(k, s) == block_of(keys[0], s); });
    };
    while (shift < 33 && !one_block(shift)) ++shift;
    return shift;
  }

  // The node of a quadtree block of 2^shift x 2^shift cells (all of `keys`
  // lie in it): its four sub-blocks as children, or at shift 0 the chains of
  // the cells in that column. A block with one child is that child. Blocks
  // hold no points: their geometric error is their diagonal, what leaving
  // everything below out would cost, so a viewer always refines a visible one.
  Node block(const std::vector<CellKey>& keys, int shift) const {
    std::vector<Node> children;
    if (shift == 0) {
      for (const CellKey& k : keys) children.push_back(cell_chain(cells_.at(k)));
    } else {
      std::map<std::pair<std::int64_t, std::int64_t>, std::vector<CellKey>> quarters;
      for (const CellKey& k : keys) quarters[block_of(k, shift - 1)].push_back(k);
      for (const auto& entry : quarters) children.push_back(block(entry.second, shift - 1));
    }
    if (children.size() == 1) return std::move(children.front());
    Node node{json::object(), Bounds{}};
    double child_error = 0.0;
    node.tile["children"] = json::array();
    for (Node& child : children) {
      node.bounds = merge(node.bounds, child.bounds);
      child_error = std::max(child_error, child.tile["geometricError"].get<double>());
      node.tile["children"].push_back(std::move(child.tile));
    }
    node.tile["boundingVolume"] = {{"box", box(node.bounds)}};
    node.tile["geometricError"] = std::max(child_error, (node.bounds.max - node.bounds.min).norm());
    return node;
  }

  // Levels of one cell as a chain: level l's tile has level l + 1 as its
  // child. A node's box covers its own points and all finer levels'.
  Node cell_chain(const std::map<int, WrittenTile>& levels) const {
    const int last = levels.rbegin()->first;
    const auto& voxels = context_.map.tiling.lod.voxel_m;
    json child;
    Bounds below;
    for (int level = last; level >= 0; --level) {
      json node;
      const auto it = levels.find(level);
      if (it != levels.end()) {
        below = merge(below, it->second.bounds);
        node["content"] = {{"uri", it->second.uri}};
      }
      node["boundingVolume"] = {{"box", box(below)}};
      // Rendered without its children, a level is as coarse as its voxels.
      const bool thinned = level < static_cast<int>(voxels.size());
      node["geometricError"] =
          thinned && level < last ? voxels[static_cast<std::size_t>(level)] : 0.0;
      if (!child.is_null()) node["children"] = json::array({child});
      child = node;
    }
    return {child, below};
  }

  // Column-major 4x4: map ENU -> ECEF at the geodetic origin.
  json enu_to_ecef_transform() const {
    const Eigen::Matrix3d r = context_.frame->rotation_ecef_enu();
    const Vec3d t = context_.frame->enu_to_ecef(Vec3d::Zero());
    json m = json::array();
    for (int c = 0; c < 3; ++c) {
      for (int row = 0; row < 3; ++row) m.push_back(r(row, c));
      m.push_back(0.0);
    }
    m.insert(m.end(), {t.x(), t.y(), t.z(), 1.0});
    return m;
  }

  detail::ExportContext context_;
  std::filesystem::path dir_;
  std::map<CellKey, std::map<int, WrittenTile>> cells_;
  std::int64_t corner_x_ = 0;  // the lowest cell indices (quadtree origin)
  std::int64_t corner_y_ = 0;
  std::uint64_t points_ = 0;
  std::uint64_t bytes_ = 0;
  std::uint64_t tiles_ = 0;
};

}  // namespace

namespace detail {

std::unique_ptr<ExportWriter> make_3dtiles_writer(const ExportContext& context) {
  return std::make_unique<TilesetWriter>(context);
}

}  // namespace detail

}  // namespace waymark::map
