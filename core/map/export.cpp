// The export driver: picks the tiles (or rebuilds cells from keyframes when
// a time range is asked for), filters their points and feeds one writer.
#include "map/export.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>

#include "common/enum_names.hpp"
#include "common/error.hpp"
#include "common/fault.hpp"
#include "map/export_writers.hpp"
#include "map/tile_builder.hpp"
#include "tiles/cloud_tiling.hpp"
#include "tiles/lod.hpp"

namespace waymark::map {

namespace {

constexpr EnumNames<ExportFormat, 5> kExportFormatNames{{{{ExportFormat::kLas, "las"},
                                                          {ExportFormat::kPly, "ply"},
                                                          {ExportFormat::kPcd, "pcd"},
                                                          {ExportFormat::kDrc, "drc"},
                                                          {ExportFormat::k3dTiles, "3dtiles"}}}};

using tiles::CellKey;
using tiles::TileKey;
using tiles::TilePoints;

bool intersects(const Bounds& a, const Bounds& b) {
  return (a.min.array() <= b.max.array()).all() && (b.min.array() <= a.max.array()).all();
}

bool contains(const Bounds& outer, const Bounds& inner) {
  return (outer.min.array() <= inner.min.array()).all() &&
         (inner.max.array() <= outer.max.array()).all();
}

// Keeps the points inside the box and of the wanted sessions.
void filter_points(TilePoints& points, const ExportFilter& filter) {
  const std::set<SessionId> sessions(filter.sessions.begin(), filter.sessions.end());
  std::vector<bool> keep(points.size(), true);
  for (std::size_t i = 0; i < points.size(); ++i) {
    if (filter.bbox) {
      const Vec3d p = points.cloud.position(i);
      keep[i] = (p.array() >= filter.bbox->min.array()).all() &&
                (p.array() <= filter.bbox->max.array()).all();
    }
    if (keep[i] && !sessions.empty() && points.has_session)
      keep[i] = sessions.contains(points.session[i]);
  }
  if (points.has_session) {
    std::size_t out = 0;
    for (std::size_t i = 0; i < points.size(); ++i) {
      if (keep[i]) points.session[out++] = points.session[i];
    }
    points.session.resize(out);
  }
  points.cloud.keep_if(keep);
}

void check_options(const MapInfo& map, const ExportOptions& options, const std::string& source) {
  if (options.out.empty()) throw InputError(source, "export needs an output path");
  if (!(options.las_scale > 0.0) || !std::isfinite(options.las_scale)) {
    throw InputError(source, "LAS scale must be a positive length");
  }
  if (options.las_version_minor != 2 && options.las_version_minor != 4) {
    throw InputError(source, "LAS version 1." + std::to_string(options.las_version_minor) +
                                 " is not written: use 1.4 or 1.2");
  }
  const ExportFilter& f = options.filter;
  if (f.max_level >= map.tiling.lod.levels()) {
    throw InputError(source, "level " + std::to_string(f.max_level) +
                                 " requested; the map has levels 0.." +
                                 std::to_string(map.tiling.lod.levels() - 1));
  }
  if (f.bbox && (!f.bbox->min.allFinite() || !f.bbox->max.allFinite() ||
                 (f.bbox->min.array() > f.bbox->max.array()).any())) {
    throw InputError(source, "bounding box minimum exceeds its maximum");
  }
  if (f.time_min > f.time_max) throw InputError(source, "time range starts after it ends");
}

std::unique_ptr<detail::ExportWriter> make_writer(const detail::ExportContext& context) {
  switch (context.options.format) {
    case ExportFormat::kLas:
      return detail::make_las_writer(context);
    case ExportFormat::kPly:
      return detail::make_ply_writer(context);
    case ExportFormat::kPcd:
      return detail::make_pcd_writer(context);
    case ExportFormat::kDrc:
      return detail::make_drc_writer(context);
    case ExportFormat::k3dTiles:
      return detail::make_3dtiles_writer(context);
  }
  throw std::logic_error("unknown export format");
}

void export_stored_tiles(MapStore& store, const MapInfo& map, const ExportFilter& filter,
                         detail::ExportWriter& writer) {
  const tiles::TileGrid grid(map.tiling.tile_edge_m);
  for (const TileMeta& meta : store.list_tiles(map.id)) {
    if (filter.max_level >= 0 && meta.key.level > filter.max_level) continue;
    WAYMARK_FAULT_POINT("export.tile");
    const Bounds cell = grid.cell_bounds(meta.key.cell);
    if (filter.bbox && !intersects(cell, *filter.bbox)) continue;
    const bool whole = (!filter.bbox || contains(*filter.bbox, cell)) && filter.sessions.empty();
    const auto record = store.get_tile(map.id, meta.key);
    if (!record) continue;  // removed since the listing
    if (whole && writer.takes_stored_tiles()) {
      writer.add_stored(record->meta, record->data);
      continue;
    }
    TilePoints points = tiles::decode_tile(
        record->data, store.location() + ": tile " + tiles::tile_key_name(meta.key));
    if (!whole) filter_points(points, filter);
    if (points.size() > 0) writer.add(meta.key, points);
  }
}

void export_from_keyframes(MapStore& store, const MapInfo& map, const ExportFilter& filter,
                           detail::ExportWriter& writer) {
  const tiles::TileGrid grid(map.tiling.tile_edge_m);
  KeyframeFilter range;
  range.time_min = filter.time_min;
  range.time_max = filter.time_max;
  const std::set<SessionId> sessions(filter.sessions.begin(), filter.sessions.end());
  KeyframeCache cache(store, grid, 64);
  std::map<CellKey, std::vector<KeyframeId>> contributors;
  for (const KeyframeMeta& k : store.list_keyframes(map.id, range)) {
    if (!sessions.empty() && !sessions.contains(k.session)) continue;
    // A tiled keyframe's recorded cells are current; a moved one is placed anew.
    const std::vector<CellKey> cells = k.tiled ? store.keyframe_cells(k.id) : cache.get(k.id).cells;
    for (const CellKey& c : cells) {
      if (!filter.bbox || intersects(grid.cell_bounds(c), *filter.bbox))
        contributors[c].push_back(k.id);
    }
  }
  const int levels = map.tiling.lod.levels();
  const int last = filter.max_level >= 0 ? filter.max_level : levels - 1;
  for (const auto& [cell, ids] : contributors) {
    TilePoints points = gather_cell_points(cache, cell, ids);
    if (filter.bbox) {
      ExportFilter box_only;  // sessions and times were applied to the keyframes
      box_only.bbox = filter.bbox;
      filter_points(points, box_only);
    }
    const auto assigned =
        tiles::assign_levels(points.cloud, map.tiling.lod, grid.cell_origin(cell));
    const auto parts = tiles::split_levels(points, assigned, levels);
    for (int level = 0; level <= last; ++level) {
      const TilePoints& part = parts[static_cast<std::size_t>(level)];
      if (part.size() > 0) writer.add(TileKey{cell, level}, part);
    }
  }
}

}  // namespace

std::optional<ExportFormat> export_format_from_name(std::string_view name) {
  return kExportFormatNames.from_name(name);
}

const char* export_format_name(ExportFormat format) {
  // The table's names are string literals, so their data is NUL-terminated.
  return kExportFormatNames.to_name(format).data();
}

Vec3d detail::ExportContext::output_position(const Vec3d& map_point) const {
  if (options.coordinates == ExportCoordinates::kMap) return map_point;
  const geo::Utm u = frame->enu_to_utm(map_point, utm_zone);
  return Vec3d(u.easting_m, u.northing_m, u.h_m);
}

void detail::ExportWriter::add_stored(const TileMeta& /*meta*/, std::string_view /*bytes*/) {
  throw std::logic_error("this export writer does not take stored tiles");
}

namespace {

// A layer of `map` (its aerial layer) as its export sees it: in the map's
// frame, so at the map's geodetic origin. The layer's own row may lack it
// (the layer was kept before the map had one).
MapInfo layer_of(MapStore& store, MapId layer, const MapInfo& map) {
  MapInfo info = store.get_map(layer);
  info.origin = map.origin;
  return info;
}

ExportStats export_map_info(MapStore& store, const MapInfo& map, const ExportOptions& options) {
  const std::string source = options.out.empty() ? std::string("export") : options.out;
  check_options(map, options, source);
  detail::ExportContext context{map, options, std::nullopt, 0, true};
  if (map.origin) context.frame.emplace(*map.origin);
  if (options.coordinates == ExportCoordinates::kUtm) {
    if (!map.origin) {
      throw InputError(source,
                       "UTM export needs a geodetic origin; map '" + map.name + "' has none");
    }
    const geo::Utm u = geo::geodetic_to_utm(*map.origin);
    if (u.zone == 0)
      throw InputError(source, "the map origin lies in a polar (UPS) region, not UTM");
    context.utm_zone = u.zone;
    context.utm_north = u.north;
  }
  const auto writer = make_writer(context);
  const bool with_layers = !options.filter.has_time_range() && options.filter.sessions.empty();
  const bool single_file = options.format == ExportFormat::kLas ||
                           options.format == ExportFormat::kPly ||
                           options.format == ExportFormat::kPcd;
  if (options.filter.has_time_range()) {
    export_from_keyframes(store, map, options.filter, *writer);
  } else {
    export_stored_tiles(store, map, options.filter, *writer);
  }
  if (with_layers && single_file) {
    for (const auto& [layer, folder] : options.layers) {
      export_stored_tiles(store, layer_of(store, layer, map), options.filter, *writer);
    }
  }
  ExportStats stats = writer->finish();
  if (with_layers && !single_file) {
    for (const auto& [layer, folder] : options.layers) {
      ExportOptions own = options;
      own.layers.clear();
      own.out = (std::filesystem::path(options.out) / folder).string();
      const ExportStats part = export_map_info(store, layer_of(store, layer, map), own);
      stats.points += part.points;
      stats.bytes += part.bytes;
      stats.tiles += part.tiles;
    }
  }
  return stats;
}

}  // namespace

ExportStats export_map(MapStore& store, MapId map_id, const ExportOptions& options) {
  return export_map_info(store, store.get_map(map_id), options);
}

namespace {

namespace fs = std::filesystem;

// A private folder under the system's temporary directory, removed with it.
class ScratchFolder {
 public:
  ScratchFolder() {
    std::string pattern = (fs::temp_directory_path() / "waymark-export-XXXXXX").string();
    if (!::mkdtemp(pattern.data())) throw InputError(pattern, "cannot create a scratch folder");
    path_ = pattern;
  }
  ~ScratchFolder() {
    std::error_code ignored;
    fs::remove_all(path_, ignored);
  }
  ScratchFolder(const ScratchFolder&) = delete;
  ScratchFolder& operator=(const ScratchFolder&) = delete;
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

void stream_file(const fs::path& file, const std::string& name, ExportSink& sink) {
  std::ifstream in(file, std::ios::binary);
  if (!in) throw InputError(file.string(), "cannot read the exported file back");
  sink.begin_file(name, fs::file_size(file));
  std::string chunk(ExportSink::kChunkBytes, '\0');
  while (in) {
    in.read(chunk.data(), static_cast<std::streamsize>(chunk.size()));
    const auto got = static_cast<std::size_t>(in.gcount());
    WAYMARK_FAULT_POINT("export.chunk");
    if (got > 0) sink.write(std::string_view(chunk.data(), got));
  }
  sink.end_file();
}

bool is_index_file(const std::string& name) {
  return name == "tileset.json" || name == "tiles.json";
}

}  // namespace

ExportStats export_map(MapStore& store, MapId map_id, const ExportOptions& options,
                       ExportSink& sink) {
  const ScratchFolder scratch;
  ExportOptions local = options;
  const bool single_file = options.format == ExportFormat::kLas ||
                           options.format == ExportFormat::kPly ||
                           options.format == ExportFormat::kPcd;
  const fs::path root = scratch.path() / "export";
  local.out =
      single_file
          ? (scratch.path() / (std::string("map.") + export_format_name(options.format))).string()
          : root.string();
  const ExportStats stats = export_map(store, map_id, local);
  if (single_file) {
    stream_file(local.out, fs::path(local.out).filename().string(), sink);
    return stats;
  }
  std::vector<std::string> names;
  for (const auto& entry : fs::recursive_directory_iterator(root)) {
    if (entry.is_regular_file()) names.push_back(fs::relative(entry.path(), root).generic_string());
  }
  // Tiles first, in name order, then the index that refers to them: a
  // reader that stops early never holds an index to missing tiles.
  std::sort(names.begin(), names.end(), [](const std::string& a, const std::string& b) {
    if (is_index_file(a) != is_index_file(b)) return is_index_file(b);
    return a < b;
  });
  for (const std::string& name : names) stream_file(root / name, name, sink);
  return stats;
}

}  // namespace waymark::map
