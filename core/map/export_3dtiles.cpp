// OGC 3D Tiles 1.0 export: one .pnts tile per (cell, level of detail), its
// points compressed with 3DTILES_draco_point_compression, and a tileset.json
// in which each cell is a chain of levels refined by ADD (a finer level adds
// points to the coarser ones, as our voxel pyramid does).
//
// Tile contents are in the map frame relative to their cell origin
// (RTC_CENTER); when the map has a geodetic origin the root transform takes
// the map's east-north-up frame to Earth-centred, Earth-fixed coordinates, so
// CesiumJS places the map on the globe. Without one the tileset stays local
// (three.js 3D Tiles loaders show it as is).
#include <filesystem>
#include <fstream>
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
    cells_[key.cell][key.level] = {uri, points.cloud.bounds()};
    points_ += points.size();
    bytes_ += tile.size();
    ++tiles_;
  }

  ExportStats finish() override {
    json children = json::array();
    Bounds all;
    for (const auto& [cell, levels] : cells_) {
      children.push_back(cell_chain(levels));
      for (const auto& [level, tile] : levels) all = merge(all, tile.bounds);
    }
    if (all.empty) {
      all.min = all.max = Vec3d::Zero();
      all.empty = false;
    }
    const double diagonal = (all.max - all.min).norm();
    json root = {{"boundingVolume", {{"box", box(all)}}},
                 {"geometricError", std::max(2.0 * context_.map.tiling.tile_edge_m, diagonal / 4)},
                 {"refine", "ADD"},
                 {"children", children}};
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
  // Levels of one cell as a chain: level l's tile has level l + 1 as its
  // child. A node's box covers its own points and all finer levels'.
  json cell_chain(const std::map<int, WrittenTile>& levels) const {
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
    return child;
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
