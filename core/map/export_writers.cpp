// Writers for the flat point formats (LAS, PLY, PCD) and for raw Draco tiles.
// Flat formats carry a point count in their header, which a stream does not
// know in advance: the header is written with a fixed-width placeholder and
// rewritten once all tiles are in.
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "cloud/las.hpp"
#include "common/error.hpp"
#include "map/export_writers.hpp"

namespace waymark::map {

namespace {

using tiles::TileKey;
using tiles::TilePoints;

constexpr int kCountDigits = 20;  // room for any 64-bit count

std::string padded_count(std::uint64_t n) {
  std::string digits = std::to_string(n);
  return std::string(static_cast<std::size_t>(kCountDigits) - digits.size(), '0') + digits;
}

std::string wkt_text(std::string text) {
  for (char& c : text) {
    if (c == '"') c = '\'';
  }
  return text;
}

std::ofstream open_output(const std::string& path) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) throw InputError(path, "cannot create the output file");
  return out;
}

void check_written(std::ostream& out, const std::string& path) {
  if (!out) throw InputError(path, "write failed (disk full?)");
}

std::uint64_t file_bytes(const std::string& path) {
  std::error_code ec;
  const auto n = std::filesystem::file_size(path, ec);
  return ec ? 0 : static_cast<std::uint64_t>(n);
}

template <typename T>
void append(std::string& out, T value) {
  out.append(reinterpret_cast<const char*>(&value), sizeof(T));
}

bool colours_fit_8bit(const PointCloud& cloud) {
  for (const auto& c : cloud.rgb) {
    if (c[0] > 255 || c[1] > 255 || c[2] > 255) return false;
  }
  return true;
}

// Which attributes a flat file carries: those of the first tile written.
struct FlatLayout {
  bool intensity = false;
  bool label = false;
  bool session = false;
  bool rgb = false;
  int rgb_shift = 0;  // 8 when colours are 16-bit and the format wants 8-bit

  static FlatLayout of(const TilePoints& points) {
    FlatLayout l;
    l.intensity = points.cloud.has_intensity();
    l.label = points.cloud.has_label();
    l.session = points.has_session;
    l.rgb = points.cloud.has_rgb();
    l.rgb_shift = l.rgb && !colours_fit_8bit(points.cloud) ? 8 : 0;
    return l;
  }

  std::uint8_t colour(const TilePoints& p, std::size_t i, int c) const {
    return p.cloud.has_rgb()
               ? static_cast<std::uint8_t>(std::min(p.cloud.rgb[i][c] >> rgb_shift, 255))
               : 0;
  }
  float intensity_of(const TilePoints& p, std::size_t i) const {
    return p.cloud.has_intensity() ? p.cloud.intensity[i] : 0.0f;
  }
  std::uint16_t label_of(const TilePoints& p, std::size_t i) const {
    return p.cloud.has_label() ? p.cloud.label[i] : 0;
  }
  std::uint32_t session_of(const TilePoints& p, std::size_t i) const {
    return p.has_session ? p.session[i] : 0;
  }
};

// ---- PLY ------------------------------------------------------------------

class PlyWriter final : public detail::ExportWriter {
 public:
  explicit PlyWriter(const detail::ExportContext& context)
      : context_(context), path_(context.options.out), out_(open_output(path_)) {}

  void add(const TileKey&, const TilePoints& points) override {
    if (!header_written_) write_header(FlatLayout::of(points));
    std::string buffer;
    buffer.reserve(points.size() * 40);
    for (std::size_t i = 0; i < points.size(); ++i) {
      const Vec3d p = context_.output_position(points.cloud.position(i));
      for (int a = 0; a < 3; ++a) append(buffer, p[a]);
      if (layout_.intensity) append(buffer, layout_.intensity_of(points, i));
      if (layout_.label) append(buffer, layout_.label_of(points, i));
      if (layout_.session) append(buffer, layout_.session_of(points, i));
      if (layout_.rgb) {
        for (int c = 0; c < 3; ++c) append(buffer, layout_.colour(points, i, c));
      }
    }
    out_.write(buffer.data(), static_cast<std::streamsize>(buffer.size()));
    check_written(out_, path_);
    points_ += points.size();
    ++tiles_;
  }

  ExportStats finish() override {
    if (!header_written_) write_header({});
    out_.seekp(count_at_);
    out_ << padded_count(points_);
    out_.close();
    check_written(out_, path_);
    return {points_, file_bytes(path_), tiles_};
  }

 private:
  void write_header(const FlatLayout& layout) {
    layout_ = layout;
    std::string h = "ply\nformat binary_little_endian 1.0\ncomment written by waymark map export\n";
    h += "comment crs " + export_crs_wkt(context_.map, context_.options.coordinates) + "\n";
    h += "element vertex ";
    count_at_ = static_cast<std::streamoff>(h.size());
    h += padded_count(0) + "\nproperty double x\nproperty double y\nproperty double z\n";
    if (layout.intensity) h += "property float intensity\n";
    if (layout.label) h += "property ushort label\n";
    if (layout.session) h += "property uint session\n";
    if (layout.rgb) h += "property uchar red\nproperty uchar green\nproperty uchar blue\n";
    h += "end_header\n";
    out_.write(h.data(), static_cast<std::streamsize>(h.size()));
    check_written(out_, path_);
    header_written_ = true;
  }

  detail::ExportContext context_;
  std::string path_;
  std::ofstream out_;
  FlatLayout layout_;
  bool header_written_ = false;
  std::streamoff count_at_ = 0;
  std::uint64_t points_ = 0;
  std::uint64_t tiles_ = 0;
};

// ---- PCD ------------------------------------------------------------------

class PcdWriter final : public detail::ExportWriter {
 public:
  explicit PcdWriter(const detail::ExportContext& context)
      : context_(context),
        path_(context.options.out),
        out_(open_output(path_)),
        // Float keeps PCL's point types loadable; UTM coordinates need double.
        doubles_(context.options.coordinates == ExportCoordinates::kUtm) {}

  void add(const TileKey&, const TilePoints& points) override {
    if (!header_written_) write_header(FlatLayout::of(points));
    std::string buffer;
    buffer.reserve(points.size() * 40);
    for (std::size_t i = 0; i < points.size(); ++i) {
      const Vec3d p = context_.output_position(points.cloud.position(i));
      for (int a = 0; a < 3; ++a) {
        if (doubles_)
          append(buffer, p[a]);
        else
          append(buffer, static_cast<float>(p[a]));
      }
      if (layout_.intensity) append(buffer, layout_.intensity_of(points, i));
      if (layout_.label) append(buffer, static_cast<std::uint32_t>(layout_.label_of(points, i)));
      if (layout_.session) append(buffer, layout_.session_of(points, i));
      if (layout_.rgb) {
        // PCL's packed colour: 0x00RRGGBB stored in the bytes of a float.
        const std::uint32_t packed = (std::uint32_t{layout_.colour(points, i, 0)} << 16) |
                                     (std::uint32_t{layout_.colour(points, i, 1)} << 8) |
                                     layout_.colour(points, i, 2);
        append(buffer, packed);
      }
    }
    out_.write(buffer.data(), static_cast<std::streamsize>(buffer.size()));
    check_written(out_, path_);
    points_ += points.size();
    ++tiles_;
  }

  ExportStats finish() override {
    if (!header_written_) write_header({});
    for (std::streamoff at : {width_at_, points_at_}) {
      out_.seekp(at);
      out_ << padded_count(points_);
    }
    out_.close();
    check_written(out_, path_);
    return {points_, file_bytes(path_), tiles_};
  }

 private:
  void write_header(const FlatLayout& layout) {
    layout_ = layout;
    const std::string xyz = doubles_ ? " 8" : " 4";
    std::string fields = "FIELDS x y z", sizes = "SIZE" + xyz + xyz + xyz, types = "TYPE F F F",
                counts = "COUNT 1 1 1";
    const auto field = [&](const char* name, int size, char type) {
      fields += std::string(" ") + name;
      sizes += " " + std::to_string(size);
      types += std::string(" ") + type;
      counts += " 1";
    };
    if (layout.intensity) field("intensity", 4, 'F');
    if (layout.label) field("label", 4, 'U');
    if (layout.session) field("session", 4, 'U');
    if (layout.rgb) field("rgb", 4, 'F');
    std::string h = "# .PCD v0.7 - Point Cloud Data file format, written by waymark map export\n";
    h += "VERSION 0.7\n" + fields + "\n" + sizes + "\n" + types + "\n" + counts + "\nWIDTH ";
    width_at_ = static_cast<std::streamoff>(h.size());
    h += padded_count(0) + "\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS ";
    points_at_ = static_cast<std::streamoff>(h.size());
    h += padded_count(0) + "\nDATA binary\n";
    out_.write(h.data(), static_cast<std::streamsize>(h.size()));
    check_written(out_, path_);
    header_written_ = true;
  }

  detail::ExportContext context_;
  std::string path_;
  std::ofstream out_;
  bool doubles_;
  FlatLayout layout_;
  bool header_written_ = false;
  std::streamoff width_at_ = 0;
  std::streamoff points_at_ = 0;
  std::uint64_t points_ = 0;
  std::uint64_t tiles_ = 0;
};

// ---- LAS ------------------------------------------------------------------

constexpr std::uint16_t kLas12MaxClass = 31;
constexpr std::uint16_t kLasUnclassified = 1;

class LasExportWriter final : public detail::ExportWriter {
 public:
  explicit LasExportWriter(const detail::ExportContext& context) : context_(context) {}

  void add(const TileKey&, const TilePoints& points) override {
    if (!open_) open(points);
    PointCloud chunk;
    chunk.origin = context_.output_position(points.cloud.origin);
    chunk.xyz.reserve(points.size());
    for (std::size_t i = 0; i < points.size(); ++i) {
      chunk.xyz.push_back(
          (context_.output_position(points.cloud.position(i)) - chunk.origin).cast<float>());
    }
    chunk.enable(points.cloud.fields & (kIntensity | kLabel | kRgb));
    if (chunk.has_intensity()) chunk.intensity = points.cloud.intensity;
    if (chunk.has_label()) chunk.label = points.cloud.label;
    if (chunk.has_label() && context_.options.las_version_minor == 2) {
      // LAS 1.2 classes are 5 bits; a label beyond them is written as
      // "unclassified" rather than refusing the export.
      for (auto& label : chunk.label) label = label > kLas12MaxClass ? kLasUnclassified : label;
    }
    if (chunk.has_rgb()) chunk.rgb = points.cloud.rgb;
    if (with_session_) {
      // Tiles of one export agree on fields; a tile without session ids gets 0.
      std::vector<std::uint32_t> sessions = points.session;
      sessions.resize(points.size(), 0);
      writer_.write(chunk, sessions);
    } else {
      writer_.write(chunk);
    }
    ++tiles_;
  }

  ExportStats finish() override {
    if (!open_) open({});
    writer_.finish();
    return {writer_.points_written(), file_bytes(context_.options.out), tiles_};
  }

 private:
  void open(const TilePoints& first) {
    io::LasWriterOptions options;
    const bool las14 = context_.options.las_version_minor == 4;
    options.version_minor = las14 ? 4 : 2;
    if (las14) {
      options.point_format = first.cloud.has_rgb() ? 7 : 6;
    } else {
      options.point_format = first.cloud.has_rgb() ? 2 : 0;
    }
    options.scale = Vec3d::Constant(context_.options.las_scale);
    options.crs_wkt = export_crs_wkt(context_.map, context_.options.coordinates);
    options.generating_software = "waymark map export";
    // Reflectance in 0..1 (KITTI) is spread over LAS's 16 bits.
    float max_intensity = 0.0f;
    for (float v : first.cloud.intensity) max_intensity = std::max(max_intensity, v);
    options.intensity_scale = first.cloud.has_intensity() && max_intensity <= 1.0f ? 65535.0 : 1.0;
    // The map keeps a session id a point: LAS has no field for it, so it
    // travels as extra bytes, described in the Extra Bytes VLR.
    // LAS 1.2 has no Extra Bytes VLR to describe them: they are left out.
    with_session_ = las14 && first.has_session;
    if (with_session_) options.extra_fields.push_back({"session", "waymark map session id"});
    writer_.open(context_.options.out, options);
    open_ = true;
  }

  detail::ExportContext context_;
  io::LasWriter writer_;
  bool open_ = false;
  bool with_session_ = false;
  std::uint64_t tiles_ = 0;
};

// ---- raw Draco tiles --------------------------------------------------------

class DrcWriter final : public detail::ExportWriter {
 public:
  explicit DrcWriter(const detail::ExportContext& context)
      : context_(context), dir_(context.options.out), grid_(context.map.tiling.tile_edge_m) {
    std::error_code ec;
    std::filesystem::create_directories(dir_, ec);
    if (!std::filesystem::is_directory(dir_))
      throw InputError(dir_.string(), "cannot create the output directory");
    index_["tiles"] = nlohmann::json::array();
  }

  bool takes_stored_tiles() const override { return true; }

  void add_stored(const TileMeta& meta, std::string_view data) override {
    write_tile(meta.key, data, meta.points, meta.version);
  }

  void add(const TileKey& key, const TilePoints& points) override {
    tiles::TileCodecOptions options;
    options.precision_m = context_.map.tiling.precision_m;
    write_tile(key, tiles::encode_tile(points, options), points.size(), -1);
  }

  ExportStats finish() override {
    const MapInfo& m = context_.map;
    index_["map"] = m.name;
    index_["map_version"] = m.version;
    index_["tile_edge_m"] = m.tiling.tile_edge_m;
    index_["precision_m"] = m.tiling.precision_m;
    index_["levels"] = m.tiling.lod.levels();
    index_["level_voxel_m"] = m.tiling.lod.voxel_m;
    index_["crs_wkt"] = export_crs_wkt(m, ExportCoordinates::kMap);
    if (m.origin) {
      index_["geodetic_origin"] = {
          {"lat_deg", m.origin->lat_deg}, {"lon_deg", m.origin->lon_deg}, {"h_m", m.origin->h_m}};
    } else {
      index_["geodetic_origin"] = nullptr;
    }
    const std::string path = (dir_ / "tiles.json").string();
    std::ofstream out = open_output(path);
    out << index_.dump(1) << "\n";
    out.close();
    check_written(out, path);
    return {points_, bytes_ + file_bytes(path), tiles_};
  }

 private:
  void write_tile(const TileKey& key, std::string_view data, std::uint64_t points,
                  std::int64_t version) {
    const std::string name = tiles::tile_key_name(key) + ".drc";
    const std::string path = (dir_ / name).string();
    std::ofstream out = open_output(path);
    out.write(data.data(), static_cast<std::streamsize>(data.size()));
    out.close();
    check_written(out, path);
    const Vec3d origin = grid_.cell_origin(key.cell);
    nlohmann::json entry = {{"file", name},
                            {"level", key.level},
                            {"cell", {key.cell.x, key.cell.y, key.cell.z}},
                            {"origin", {origin.x(), origin.y(), origin.z()}},
                            {"points", points},
                            {"bytes", data.size()}};
    // Filtered tiles are re-encoded here and have no stored version.
    entry["version"] = version >= 0 ? nlohmann::json(version) : nlohmann::json(nullptr);
    index_["tiles"].push_back(entry);
    points_ += points;
    bytes_ += data.size();
    ++tiles_;
  }

  detail::ExportContext context_;
  std::filesystem::path dir_;
  tiles::TileGrid grid_;
  nlohmann::json index_;
  std::uint64_t points_ = 0;
  std::uint64_t bytes_ = 0;
  std::uint64_t tiles_ = 0;
};

}  // namespace

std::string export_crs_wkt(const MapInfo& map, ExportCoordinates coordinates) {
  if (coordinates == ExportCoordinates::kUtm && map.origin) {
    const geo::Utm u = geo::geodetic_to_utm(*map.origin);
    const std::string zone = std::to_string(u.zone) + (u.north ? "N" : "S");
    const int epsg = (u.north ? 32600 : 32700) + u.zone;
    const int central_meridian = 6 * u.zone - 183;
    return "PROJCS[\"WGS 84 / UTM zone " + zone +
           "\",GEOGCS[\"WGS 84\",DATUM[\"WGS_1984\",SPHEROID[\"WGS 84\",6378137,298.257223563,"
           "AUTHORITY[\"EPSG\",\"7030\"]],AUTHORITY[\"EPSG\",\"6326\"]],PRIMEM[\"Greenwich\",0,"
           "AUTHORITY[\"EPSG\",\"8901\"]],UNIT[\"degree\",0.0174532925199433,AUTHORITY[\"EPSG\","
           "\"9122\"]],"
           "AUTHORITY[\"EPSG\",\"4326\"]],PROJECTION[\"Transverse_Mercator\"],"
           "PARAMETER[\"latitude_of_origin\",0],PARAMETER[\"central_meridian\"," +
           std::to_string(central_meridian) +
           "],PARAMETER[\"scale_factor\",0.9996],PARAMETER[\"false_easting\",500000],"
           "PARAMETER[\"false_northing\"," +
           std::string(u.north ? "0" : "10000000") +
           "],UNIT[\"metre\",1,AUTHORITY[\"EPSG\",\"9001\"]],AXIS[\"Easting\",EAST],"
           "AXIS[\"Northing\",NORTH],AUTHORITY[\"EPSG\",\"" +
           std::to_string(epsg) + "\"]]";
  }
  std::string name = "waymark map '" + map.name + "': local east-north-up frame";
  if (map.origin) {
    char origin[128];
    std::snprintf(origin, sizeof origin, " at WGS84 %.9f, %.9f, %.3f m", map.origin->lat_deg,
                  map.origin->lon_deg, map.origin->h_m);
    name += origin;
  } else {
    name += ", not georeferenced";
  }
  return "LOCAL_CS[\"" + wkt_text(name) +
         "\",LOCAL_DATUM[\"waymark map origin\",0],UNIT[\"metre\",1,AUTHORITY[\"EPSG\",\"9001\"]],"
         "AXIS[\"Easting\",EAST],AXIS[\"Northing\",NORTH],AXIS[\"Up\",UP]]";
}

namespace detail {

std::unique_ptr<ExportWriter> make_las_writer(const ExportContext& c) {
  return std::make_unique<LasExportWriter>(c);
}
std::unique_ptr<ExportWriter> make_ply_writer(const ExportContext& c) {
  return std::make_unique<PlyWriter>(c);
}
std::unique_ptr<ExportWriter> make_pcd_writer(const ExportContext& c) {
  return std::make_unique<PcdWriter>(c);
}
std::unique_ptr<ExportWriter> make_drc_writer(const ExportContext& c) {
  return std::make_unique<DrcWriter>(c);
}

}  // namespace detail

}  // namespace waymark::map
