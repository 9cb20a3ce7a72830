#pragma once
// Exporting a map, streaming tile by tile (never the whole map in memory):
//   las      LAS 1.4, point format 6 (7 with RGB), with a WKT CRS and the
//            session id of every point as extra bytes (Extra Bytes VLR);
//            or LAS 1.2, point format 0 (2 with RGB), las_version_minor = 2
//   ply      binary little-endian PLY (double x y z)
//   pcd      binary PCD 0.7 (float x y z in map coordinates, double in UTM)
//   drc      one Draco file per tile plus tiles.json (origins, keys, versions)
//   3dtiles  OGC 3D Tiles 1.0: tileset.json and .pnts tiles using
//            3DTILES_draco_point_compression, levels of detail as ADD refinement
//
// Without a time filter the stored tiles are read; with one, each cell is
// rebuilt from the keyframes recorded in the time range.
#include <cstddef>
#include <cstdint>
#include <limits>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "map/map_store.hpp"

namespace waymark::map {

enum class ExportFormat { kLas, kPly, kPcd, kDrc, k3dTiles };

// "las", "ply", "pcd", "drc", "3dtiles"; nullopt for anything else.
std::optional<ExportFormat> export_format_from_name(std::string_view name);
const char* export_format_name(ExportFormat format);

enum class ExportCoordinates {
  kMap,  // the map frame (local east-north-up at the geodetic origin, when known)
  kUtm,  // WGS84 UTM in the zone of the geodetic origin (needs one)
};

struct ExportFilter {
  std::optional<Bounds> bbox;                                  // map frame
  int max_level = -1;                                          // keep levels 0..max_level; -1: all
  std::vector<SessionId> sessions;                             // empty: all sessions
  double time_min = -std::numeric_limits<double>::infinity();  // keyframe timestamps
  double time_max = std::numeric_limits<double>::infinity();

  bool has_time_range() const {
    return time_min > -std::numeric_limits<double>::infinity() ||
           time_max < std::numeric_limits<double>::infinity();
  }
};

struct ExportOptions {
  ExportFormat format = ExportFormat::kLas;
  std::string out;  // a file (las, ply, pcd) or a directory (drc, 3dtiles)
  ExportFilter filter;
  ExportCoordinates coordinates = ExportCoordinates::kMap;
  double las_scale = 0.001;  // LAS quantisation step, metres
  // 4: LAS 1.4 (point format 6/7, session ids as extra bytes). 2: LAS 1.2
  // (point format 0/2) for readers that stop before 1.4; it has no room for
  // session ids and keeps class labels 0-31 only.
  int las_version_minor = 4;
  // Maps whose stored tiles join the export: layers of this map (an aerial
  // layer), with its tiling and frame. A single-file format takes their
  // points beside the map's; a directory format writes each layer as a
  // complete export of its own in a subfolder named by the second member.
  // Time and session filters select recordings, which layers are not: with
  // either set, layers are left out.
  std::vector<std::pair<MapId, std::string>> layers;
};

struct ExportStats {
  std::uint64_t points = 0;
  std::uint64_t bytes = 0;  // bytes written, all files together
  std::uint64_t tiles = 0;  // tiles exported (non-empty after filtering)
};

// Throws InputError for an unknown map, invalid options (UTM without a
// geodetic origin) or an output that cannot be written.
ExportStats export_map(MapStore& store, MapId map, const ExportOptions& options);

// Where a streamed export goes (an RPC stream, a socket, memory): the files
// of the export one after another, each in chunks of at most kChunkBytes. A
// single-file format (las, ply, pcd) is one file named "map.<format>"; a
// directory format (drc, 3dtiles) is its files by relative path, index last.
class ExportSink {
 public:
  static constexpr std::size_t kChunkBytes = 1 << 20;
  virtual ~ExportSink() = default;
  virtual void begin_file(const std::string& relative_path, std::uint64_t bytes) = 0;
  virtual void write(std::string_view chunk) = 0;
  virtual void end_file() = 0;
};

// As above, into a sink (options.out is not used). The export is written to
// a scratch folder first (LAS, PLY and PCD fill in their point counts at the
// end) and streamed from there, so memory stays bounded by one chunk.
ExportStats export_map(MapStore& store, MapId map, const ExportOptions& options, ExportSink& sink);

// The WKT written for a map: a local ENU engineering CRS, or WGS84 / UTM.
std::string export_crs_wkt(const MapInfo& map, ExportCoordinates coordinates);

}  // namespace waymark::map
