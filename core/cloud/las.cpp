// LAS 1.0-1.4 reader (point formats 0-10, waveform packets ignored) and a
// streaming LAS 1.2 / 1.4 writer. Byte layouts are those of the ASPRS LAS 1.4
// R15 specification; earlier versions use a shorter prefix of the same header.
#include "cloud/las.hpp"

#include <algorithm>
#include <array>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <ostream>
#include <stdexcept>

#include "cloud/formats.hpp"
#include "common/bytes.hpp"

namespace waymark::io {

namespace {

// Byte offsets in the public header block (LAS 1.4 R15, table 3).
namespace at {
constexpr std::size_t kFileSourceId = 4;
constexpr std::size_t kGlobalEncoding = 6;
constexpr std::size_t kVersionMajor = 24;
constexpr std::size_t kVersionMinor = 25;
constexpr std::size_t kSystemId = 26;
constexpr std::size_t kSoftware = 58;
constexpr std::size_t kCreationDay = 90;
constexpr std::size_t kCreationYear = 92;
constexpr std::size_t kHeaderSize = 94;
constexpr std::size_t kPointDataOffset = 96;
constexpr std::size_t kVlrCount = 100;
constexpr std::size_t kPointFormat = 104;
constexpr std::size_t kRecordLength = 105;
constexpr std::size_t kLegacyCount = 107;
constexpr std::size_t kLegacyByReturn = 111;  // 5 x uint32
constexpr std::size_t kScale = 131;
constexpr std::size_t kOffset = 155;
constexpr std::size_t kBounds = 179;  // max x, min x, max y, min y, max z, min z
constexpr std::size_t kEvlrOffset = 235;
constexpr std::size_t kEvlrCount = 243;
constexpr std::size_t kPointCount = 247;
constexpr std::size_t kByReturn = 255;  // 15 x uint64
}  // namespace at

constexpr std::size_t kIdLength = 32;  // system id and generating software
constexpr std::size_t kVlrHeaderSize = 54;
constexpr std::size_t kEvlrHeaderSize = 60;
constexpr std::uint16_t kWktRecordId = 2112;
constexpr std::uint16_t kGeoKeyDirectoryId = 34735;
constexpr std::uint16_t kGeoDoubleParamsId = 34736;
constexpr std::uint16_t kGeoAsciiParamsId = 34737;
constexpr const char* kProjectionUserId = "LASF_Projection";
constexpr const char* kSpecUserId = "LASF_Spec";
// The format byte's top bits are not part of the format: LAZ sets bit 7
// (early LAZ versions bit 6) to stop plain readers from misreading the data.
constexpr std::uint8_t kCompressionBits = 0xC0;

// Where the fields of a point format lie in its record. Offsets of 0 mean
// the format has no such field (every real offset is past the coordinates).
struct PointLayout {
  std::size_t base_size = 0;
  bool extended = false;  // formats 6-10: 8-bit class at byte 16
  std::size_t time_at = 0;
  std::size_t rgb_at = 0;
  bool has_time() const { return time_at != 0; }
  bool has_rgb() const { return rgb_at != 0; }
};

PointLayout layout_of(int format) {
  switch (format) {
    case 0:
      return {20, false, 0, 0};
    case 1:
      return {28, false, 20, 0};
    case 2:
      return {26, false, 0, 20};
    case 3:
      return {34, false, 20, 28};
    case 4:
      return {57, false, 20, 0};  // format 1 + wave packet descriptor
    case 5:
      return {63, false, 20, 28};  // format 3 + wave packet descriptor
    case 6:
      return {30, true, 22, 0};
    case 7:
      return {36, true, 22, 30};
    case 8:
      return {38, true, 22, 30};  // format 7 + near infrared
    case 9:
      return {59, true, 22, 0};  // format 6 + wave packet descriptor
    case 10:
      return {67, true, 22, 30};  // format 8 + wave packet descriptor
    default:
      return {};
  }
}

// Offsets inside a point record shared by all formats, and those that differ
// between the legacy (0-5) and extended (6-10) layouts.
constexpr std::size_t kIntensityAt = 12;
constexpr std::size_t kReturnsAt = 14;
constexpr std::size_t kLegacyClassAt = 15;
constexpr std::size_t kExtendedClassAt = 16;
constexpr std::uint8_t kLegacyClassMask = 0x1F;  // bits 5-7 are synthetic/key-point/withheld

template <typename T>
T load(const char* p) {
  T v;
  std::memcpy(&v, p, sizeof(T));
  return v;  // little-endian hosts only, as in common/bytes.hpp
}

template <typename T>
void store(std::string& buffer, std::size_t offset, T value) {
  std::memcpy(buffer.data() + offset, &value, sizeof(T));
}

template <typename T>
T field(ByteReader& reader, std::size_t offset, const char* what) {
  reader.seek(offset, what);
  return reader.read_le<T>(what);
}

// A fixed-size text field: up to the first NUL, trailing blanks removed.
std::string fixed_text(std::string_view raw) {
  const std::size_t nul = raw.find('\0');
  std::string text(raw.substr(0, nul));
  while (!text.empty() && text.back() == ' ') text.pop_back();
  return text;
}

std::string format_double(double v) {
  char buf[32];
  const auto result = std::to_chars(buf, buf + sizeof(buf), v);
  return std::string(buf, result.ptr);
}

std::string format_vec(const Vec3d& v) {
  std::string text = "(";
  text += format_double(v.x());
  text += ", ";
  text += format_double(v.y());
  text += ", ";
  text += format_double(v.z());
  text += ")";
  return text;
}

bool positive_finite(const Vec3d& v) {
  return v.allFinite() && (v.array() > 0.0).all();
}

// ---------------------------------------------------------------- VLRs

struct VlrFields {
  std::string user_id;
  std::uint16_t record_id = 0;
  std::uint64_t length = 0;
  std::string description;
};

// Reads the header of a VLR (54 bytes, 16-bit length) or EVLR (60 bytes,
// 64-bit length); both start with 2 reserved bytes and the 16-byte user id.
VlrFields read_vlr_header(ByteReader& reader, bool extended) {
  VlrFields f;
  reader.skip(2, "VLR reserved field");
  f.user_id = fixed_text(reader.read_bytes(16, "VLR user id"));
  f.record_id = reader.read_le<std::uint16_t>("VLR record id");
  f.length = extended ? reader.read_le<std::uint64_t>("EVLR length")
                      : reader.read_le<std::uint16_t>("VLR length");
  f.description = fixed_text(reader.read_bytes(32, "VLR description"));
  return f;
}

std::string describe_vlr(const char* kind, std::uint64_t index, std::uint64_t total,
                         const VlrFields& f) {
  return std::string(kind) + " " + std::to_string(index + 1) + " of " + std::to_string(total) +
         " ('" + f.user_id + "' " + std::to_string(f.record_id) + ")";
}

// End of the point records, saturating instead of overflowing.
std::uint64_t point_data_end(const LasHeader& h) {
  const std::uint64_t limit = std::numeric_limits<std::uint64_t>::max();
  if (h.point_record_length == 0) return h.point_data_offset;
  if (h.point_count > (limit - h.point_data_offset) / h.point_record_length) return limit;
  return h.point_data_offset + h.point_count * h.point_record_length;
}

void parse_header_vlrs(std::string_view bytes, const LasHeader& header, const std::string& source,
                       std::vector<LasVlr>& out) {
  // VLRs live between the public header and the point data.
  const std::size_t area_end = std::min<std::size_t>(header.point_data_offset, bytes.size());
  ByteReader reader(bytes.substr(0, area_end), source);
  reader.seek(std::min<std::size_t>(header.header_size, area_end), "VLRs");
  for (std::uint32_t i = 0; i < header.vlr_count; ++i) {
    if (reader.remaining() < kVlrHeaderSize) {
      reader.fail("VLR " + std::to_string(i + 1) + " of " + std::to_string(header.vlr_count) +
                  " runs past the point data offset " + std::to_string(header.point_data_offset));
    }
    const VlrFields f = read_vlr_header(reader, false);
    if (f.length > reader.remaining()) {
      reader.fail(describe_vlr("VLR", i, header.vlr_count, f) + " claims " +
                  std::to_string(f.length) + " bytes, running past the point data offset " +
                  std::to_string(header.point_data_offset));
    }
    out.push_back({f.user_id, f.record_id, f.description,
                   reader.read_bytes(static_cast<std::size_t>(f.length), "VLR payload"), false});
  }
}

void parse_extended_vlrs(std::string_view bytes, const LasHeader& header, const std::string& source,
                         std::vector<LasVlr>& out) {
  if (header.evlr_count == 0) return;
  const std::uint64_t points_end = point_data_end(header);
  if (header.evlr_offset < points_end) {
    throw InputError(source, "extended VLRs start at byte " + std::to_string(header.evlr_offset) +
                                 ", before the end of the point data (" +
                                 std::to_string(points_end) + ")");
  }
  if (header.evlr_offset > bytes.size()) {
    throw InputError(source, "truncated: extended VLRs start at byte " +
                                 std::to_string(header.evlr_offset) + " but the file has " +
                                 std::to_string(bytes.size()));
  }
  ByteReader reader(bytes, source);
  reader.seek(static_cast<std::size_t>(header.evlr_offset), "EVLRs");
  for (std::uint32_t i = 0; i < header.evlr_count; ++i) {
    if (reader.remaining() < kEvlrHeaderSize) {
      reader.fail("truncated: EVLR " + std::to_string(i + 1) + " of " +
                  std::to_string(header.evlr_count) + " runs past the end of the file");
    }
    const VlrFields f = read_vlr_header(reader, true);
    if (f.length > reader.remaining()) {
      reader.fail("truncated: " + describe_vlr("EVLR", i, header.evlr_count, f) + " claims " +
                  std::to_string(f.length) + " bytes, " + std::to_string(reader.remaining()) +
                  " left");
    }
    out.push_back({f.user_id, f.record_id, f.description,
                   reader.read_bytes(static_cast<std::size_t>(f.length), "EVLR payload"), true});
  }
}

const LasVlr* find_projection_vlr(const std::vector<LasVlr>& vlrs, std::uint16_t record_id) {
  for (const LasVlr& v : vlrs) {
    if (v.user_id == kProjectionUserId && v.record_id == record_id) return &v;
  }
  return nullptr;
}

// ------------------------------------------------------------ GeoTIFF keys

// Names of the GeoTIFF 1.0 keys (GeoTIFF spec section 6.2), so the rendered
// CRS text is readable without a key table at hand.
const char* geokey_name(std::uint16_t id) {
  switch (id) {
    case 1024:
      return "GTModelTypeGeoKey";
    case 1025:
      return "GTRasterTypeGeoKey";
    case 1026:
      return "GTCitationGeoKey";
    case 2048:
      return "GeographicTypeGeoKey";
    case 2049:
      return "GeogCitationGeoKey";
    case 2050:
      return "GeogGeodeticDatumGeoKey";
    case 2051:
      return "GeogPrimeMeridianGeoKey";
    case 2052:
      return "GeogLinearUnitsGeoKey";
    case 2053:
      return "GeogLinearUnitSizeGeoKey";
    case 2054:
      return "GeogAngularUnitsGeoKey";
    case 2055:
      return "GeogAngularUnitSizeGeoKey";
    case 2056:
      return "GeogEllipsoidGeoKey";
    case 2057:
      return "GeogSemiMajorAxisGeoKey";
    case 2058:
      return "GeogSemiMinorAxisGeoKey";
    case 2059:
      return "GeogInvFlatteningGeoKey";
    case 2060:
      return "GeogAzimuthUnitsGeoKey";
    case 2061:
      return "GeogPrimeMeridianLongGeoKey";
    case 3072:
      return "ProjectedCSTypeGeoKey";
    case 3073:
      return "PCSCitationGeoKey";
    case 3074:
      return "ProjectionGeoKey";
    case 3075:
      return "ProjCoordTransGeoKey";
    case 3076:
      return "ProjLinearUnitsGeoKey";
    case 3077:
      return "ProjLinearUnitSizeGeoKey";
    case 3078:
      return "ProjStdParallel1GeoKey";
    case 3079:
      return "ProjStdParallel2GeoKey";
    case 3080:
      return "ProjNatOriginLongGeoKey";
    case 3081:
      return "ProjNatOriginLatGeoKey";
    case 3082:
      return "ProjFalseEastingGeoKey";
    case 3083:
      return "ProjFalseNorthingGeoKey";
    case 3084:
      return "ProjFalseOriginLongGeoKey";
    case 3085:
      return "ProjFalseOriginLatGeoKey";
    case 3086:
      return "ProjFalseOriginEastingGeoKey";
    case 3087:
      return "ProjFalseOriginNorthingGeoKey";
    case 3088:
      return "ProjCenterLongGeoKey";
    case 3089:
      return "ProjCenterLatGeoKey";
    case 3090:
      return "ProjCenterEastingGeoKey";
    case 3091:
      return "ProjCenterNorthingGeoKey";
    case 3092:
      return "ProjScaleAtNatOriginGeoKey";
    case 3093:
      return "ProjScaleAtCenterGeoKey";
    case 3094:
      return "ProjAzimuthAngleGeoKey";
    case 3095:
      return "ProjStraightVertPoleLongGeoKey";
    case 4096:
      return "VerticalCSTypeGeoKey";
    case 4097:
      return "VerticalCitationGeoKey";
    case 4098:
      return "VerticalDatumGeoKey";
    case 4099:
      return "VerticalUnitsGeoKey";
    default:
      return nullptr;
  }
}

// The value of one key: inline short, doubles from 34736, or text from 34737
// (GeoTIFF ends each ascii value with '|'). Bad indices render as "?" rather
// than refusing the whole file over a metadata slip.
std::string geokey_value(std::uint16_t location, std::uint16_t count, std::uint16_t value,
                         const LasVlr* doubles, const LasVlr* ascii) {
  if (location == 0) return std::to_string(value);
  if (location == kGeoDoubleParamsId) {
    const std::size_t available = doubles ? doubles->payload.size() / sizeof(double) : 0;
    if (count == 0 || std::size_t{value} + count > available) return "?";
    std::string text;
    for (std::size_t k = 0; k < count; ++k) {
      if (k) text += ",";
      text += format_double(load<double>(doubles->payload.data() + (value + k) * sizeof(double)));
    }
    return text;
  }
  if (location == kGeoAsciiParamsId) {
    if (!ascii || std::size_t{value} + count > ascii->payload.size()) return "?";
    std::string text(ascii->payload.substr(value, count));
    while (!text.empty() && (text.back() == '|' || text.back() == '\0')) text.pop_back();
    return "\"" + text + "\"";
  }
  return "?";
}

// -------------------------------------------------------------- decoding

struct IntRange {
  std::int64_t min = std::numeric_limits<std::int64_t>::max();
  std::int64_t max = std::numeric_limits<std::int64_t>::min();
  void add(std::int64_t v) {
    min = std::min(min, v);
    max = std::max(max, v);
  }
  std::int64_t middle() const { return min + (max - min) / 2; }
};

void check_point_area(const LasHeader& h, const PointLayout& layout, std::size_t file_size,
                      const std::string& source) {
  if (h.header_size > file_size) {
    throw InputError(source, "truncated: header size " + std::to_string(h.header_size) +
                                 " exceeds the file size " + std::to_string(file_size));
  }
  if (h.point_data_offset < h.header_size) {
    throw InputError(source, "point data offset " + std::to_string(h.point_data_offset) +
                                 " lies inside the " + std::to_string(h.header_size) +
                                 "-byte header");
  }
  if (h.point_data_offset > file_size) {
    throw InputError(source, "point data offset " + std::to_string(h.point_data_offset) +
                                 " lies past the end of the file (" + std::to_string(file_size) +
                                 " bytes)");
  }
  if (h.point_record_length < layout.base_size) {
    throw InputError(source, "point record length " + std::to_string(h.point_record_length) +
                                 " is shorter than the " + std::to_string(layout.base_size) +
                                 " bytes of point format " + std::to_string(h.point_format));
  }
  const std::size_t available = file_size - h.point_data_offset;
  if (h.point_count > available / h.point_record_length) {
    throw InputError(source, "truncated: header promises " + std::to_string(h.point_count) +
                                 " points of " + std::to_string(h.point_record_length) +
                                 " bytes but only " + std::to_string(available) +
                                 " bytes follow the point data offset");
  }
  if (!positive_finite(h.scale) || !h.offset.allFinite()) {
    throw InputError(source, "scale " + format_vec(h.scale) + " / offset " + format_vec(h.offset) +
                                 " must be finite, with a positive scale");
  }
}

// The quantum nearest the middle of the data, per axis: positions relative
// to it are at most half the extent, so float keeps the file's resolution.
Eigen::Matrix<std::int64_t, 3, 1> middle_quantum(std::string_view records, std::size_t count,
                                                 std::size_t stride) {
  IntRange range[3];
  for (std::size_t i = 0; i < count; ++i) {
    const char* rec = records.data() + i * stride;
    for (int a = 0; a < 3; ++a) range[a].add(load<std::int32_t>(rec + 4 * a));
  }
  if (count == 0) return {0, 0, 0};
  return {range[0].middle(), range[1].middle(), range[2].middle()};
}

std::uint32_t fields_of(const PointLayout& layout) {
  std::uint32_t fields = kIntensity | kLabel;
  if (layout.has_time()) fields |= kTime;
  if (layout.has_rgb()) fields |= kRgb;
  return fields;
}

// Copies the non-positional fields of one record into point k.
void copy_point_fields(const char* rec, const PointLayout& layout, PointCloud& cloud,
                       std::size_t k) {
  cloud.intensity[k] = load<std::uint16_t>(rec + kIntensityAt);
  const auto class_byte =
      static_cast<std::uint8_t>(rec[layout.extended ? kExtendedClassAt : kLegacyClassAt]);
  cloud.label[k] = layout.extended ? class_byte : class_byte & kLegacyClassMask;
  if (layout.has_time()) cloud.time[k] = load<double>(rec + layout.time_at);
  if (layout.has_rgb()) {
    for (int c = 0; c < 3; ++c) cloud.rgb[k][c] = load<std::uint16_t>(rec + layout.rgb_at + 2 * c);
  }
}

void fill_meta(PointCloud& cloud, const LasHeader& h, std::string_view bytes,
               const std::string& source) {
  cloud.meta.source_format = "las";
  cloud.meta.las_point_format = h.point_format;
  cloud.meta.las_scale = h.scale;
  cloud.meta.las_offset = h.offset;
  const std::vector<LasVlr> vlrs = parse_las_vlrs(bytes, h, source);
  if (const LasVlr* wkt = find_projection_vlr(vlrs, kWktRecordId)) {
    cloud.meta.crs_wkt = fixed_text(wkt->payload);
  }
  cloud.meta.crs_geokeys = describe_las_geokeys(vlrs);
}

// ---------------------------------------------------------------- writing

std::uint16_t saturate_u16(double v) {
  if (!(v > 0.0)) return 0;  // also NaN
  if (v >= 65535.0) return 65535;
  return static_cast<std::uint16_t>(std::lround(v));
}

// Today's date as day of year (1-366) and year, as the header wants it.
std::pair<std::uint16_t, std::uint16_t> creation_date() {
  using namespace std::chrono;
  const sys_days today = floor<days>(system_clock::now());
  const year_month_day ymd(today);
  const sys_days new_year = ymd.year() / January / 1;
  return {static_cast<std::uint16_t>((today - new_year).count() + 1),
          static_cast<std::uint16_t>(static_cast<int>(ymd.year()))};
}

void put_text(std::string& buffer, std::size_t offset, const std::string& text) {
  std::memcpy(buffer.data() + offset, text.data(), std::min(text.size(), kIdLength));
}

std::string wkt_vlr(const std::string& wkt) {
  std::string vlr(kVlrHeaderSize, '\0');
  std::memcpy(vlr.data() + 2, kProjectionUserId, std::strlen(kProjectionUserId));
  store<std::uint16_t>(vlr, 18, kWktRecordId);
  store<std::uint16_t>(vlr, 20, static_cast<std::uint16_t>(wkt.size() + 1));
  const std::string description = "OGC WKT coordinate system";
  std::memcpy(vlr.data() + 22, description.data(), description.size());
  vlr += wkt;
  vlr += '\0';  // the spec asks for a null-terminated string
  return vlr;
}

// The Extra Bytes VLR (LAS 1.4 R15, LASF_Spec record 4): one 192-byte
// descriptor a field. Ours are unsigned 32-bit (type 5) with no scale,
// offset, no-data, min or max (options 0).
constexpr std::uint16_t kExtraBytesRecordId = 4;
constexpr std::size_t kExtraDescriptorSize = 192;
constexpr std::uint8_t kExtraTypeUint32 = 5;
constexpr std::size_t kExtraNameAt = 4;
constexpr std::size_t kExtraDescriptionAt = 160;
constexpr std::size_t kExtraTextLength = 32;

std::string extra_bytes_vlr(const std::vector<LasExtraField>& fields) {
  std::string vlr(kVlrHeaderSize, '\0');
  std::memcpy(vlr.data() + 2, kSpecUserId, std::strlen(kSpecUserId));
  store<std::uint16_t>(vlr, 18, kExtraBytesRecordId);
  store<std::uint16_t>(vlr, 20, static_cast<std::uint16_t>(fields.size() * kExtraDescriptorSize));
  const std::string description = "Extra Bytes";
  std::memcpy(vlr.data() + 22, description.data(), description.size());
  for (const LasExtraField& f : fields) {
    std::string d(kExtraDescriptorSize, '\0');
    d[2] = static_cast<char>(kExtraTypeUint32);
    std::memcpy(d.data() + kExtraNameAt, f.name.data(), std::min(f.name.size(), kExtraTextLength));
    std::memcpy(d.data() + kExtraDescriptionAt, f.description.data(),
                std::min(f.description.size(), kExtraTextLength));
    vlr += d;
  }
  return vlr;
}

bool valid_write_format(int version_minor, int format) {
  if (format >= 0 && format <= 3) return true;
  return version_minor == 4 && format >= 6 && format <= 8;
}

}  // namespace

// ------------------------------------------------------------ public API

std::size_t las_point_base_size(int point_format) {
  return layout_of(point_format).base_size;
}

LasHeader parse_las_header(std::string_view bytes, const std::string& source) {
  if (bytes.empty()) throw InputError(source, "empty file (not a LAS file)");
  if (bytes.size() < 4 || bytes.substr(0, 4) != "LASF") {
    throw InputError(source, "not a LAS file: it does not start with the signature 'LASF'");
  }
  if (bytes.size() < kLasHeaderSize12) {
    throw InputError(source, "truncated: " + std::to_string(bytes.size()) +
                                 " bytes cannot hold the 227-byte LAS header");
  }
  ByteReader reader(bytes, source);
  LasHeader h;
  h.file_source_id = field<std::uint16_t>(reader, at::kFileSourceId, "file source id");
  h.global_encoding = field<std::uint16_t>(reader, at::kGlobalEncoding, "global encoding");
  h.version_major = field<std::uint8_t>(reader, at::kVersionMajor, "version");
  h.version_minor = field<std::uint8_t>(reader, at::kVersionMinor, "version");
  if (h.version_major != 1 || h.version_minor > 4) {
    reader.fail("unsupported LAS version " + std::to_string(h.version_major) + "." +
                std::to_string(h.version_minor) + " (waymark reads 1.0 to 1.4)");
  }
  reader.seek(at::kSystemId, "system id");
  h.system_id = fixed_text(reader.read_bytes(kIdLength, "system id"));
  h.generating_software = fixed_text(reader.read_bytes(kIdLength, "generating software"));
  h.creation_day_of_year = field<std::uint16_t>(reader, at::kCreationDay, "creation day");
  h.creation_year = field<std::uint16_t>(reader, at::kCreationYear, "creation year");
  h.header_size = field<std::uint16_t>(reader, at::kHeaderSize, "header size");
  if (h.header_size < kLasHeaderSize12) {
    reader.fail("header size " + std::to_string(h.header_size) +
                " is smaller than the 227 bytes of a LAS header");
  }
  h.point_data_offset = field<std::uint32_t>(reader, at::kPointDataOffset, "point data offset");
  h.vlr_count = field<std::uint32_t>(reader, at::kVlrCount, "VLR count");
  const auto format_byte = field<std::uint8_t>(reader, at::kPointFormat, "point format");
  h.compressed = (format_byte & kCompressionBits) != 0;
  h.point_format = format_byte & ~kCompressionBits;
  h.point_record_length = field<std::uint16_t>(reader, at::kRecordLength, "record length");
  h.legacy_point_count = field<std::uint32_t>(reader, at::kLegacyCount, "point count");
  h.point_count = h.legacy_point_count;
  reader.seek(at::kScale, "scale");
  for (int a = 0; a < 3; ++a) h.scale[a] = reader.read_le<double>("scale");
  for (int a = 0; a < 3; ++a) h.offset[a] = reader.read_le<double>("offset");
  for (int a = 0; a < 3; ++a) {
    h.max[a] = reader.read_le<double>("bounds");
    h.min[a] = reader.read_le<double>("bounds");
  }
  if (h.version_minor >= 4 && h.header_size >= kLasHeaderSize14) {
    h.evlr_offset = field<std::uint64_t>(reader, at::kEvlrOffset, "EVLR offset");
    h.evlr_count = field<std::uint32_t>(reader, at::kEvlrCount, "EVLR count");
    // The 64-bit count supersedes the legacy one, which 1.4 writers of
    // formats 6-10 leave at zero.
    const auto count64 = field<std::uint64_t>(reader, at::kPointCount, "point count");
    if (count64 != 0) h.point_count = count64;
  }
  return h;
}

LasHeader read_las_header(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path, "cannot open file for reading");
  std::string bytes(kLasHeaderSize14, '\0');
  in.read(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  bytes.resize(static_cast<std::size_t>(in.gcount()));
  return parse_las_header(bytes, path);
}

std::vector<LasVlr> parse_las_vlrs(std::string_view bytes, const LasHeader& header,
                                   const std::string& source) {
  std::vector<LasVlr> vlrs;
  parse_header_vlrs(bytes, header, source, vlrs);
  parse_extended_vlrs(bytes, header, source, vlrs);
  return vlrs;
}

std::string describe_las_geokeys(const std::vector<LasVlr>& vlrs) {
  const LasVlr* directory = find_projection_vlr(vlrs, kGeoKeyDirectoryId);
  if (!directory) return "";
  const LasVlr* doubles = find_projection_vlr(vlrs, kGeoDoubleParamsId);
  const LasVlr* ascii = find_projection_vlr(vlrs, kGeoAsciiParamsId);
  // Directory: 4 shorts (version, revision, minor revision, key count), then
  // 4 shorts per key (id, location, count, value or index).
  const std::string_view data = directory->payload;
  const std::size_t shorts = data.size() / 2;
  if (shorts < 4) return "";
  const auto word = [&](std::size_t k) { return load<std::uint16_t>(data.data() + 2 * k); };
  const std::size_t keys = std::min<std::size_t>(word(3), (shorts - 4) / 4);
  std::string text;
  for (std::size_t k = 0; k < keys; ++k) {
    const std::size_t base = 4 + 4 * k;
    const std::uint16_t id = word(base);
    const char* name = geokey_name(id);
    if (!text.empty()) text += "; ";
    text += name ? name : "GeoKey";
    if (!name) text += std::to_string(id);
    text += '=';
    text += geokey_value(word(base + 1), word(base + 2), word(base + 3), doubles, ascii);
  }
  return text;
}

ReadResult decode_las(std::string_view bytes, const std::string& source,
                      const ReadOptions& options) {
  const LasHeader h = parse_las_header(bytes, source);
  if (h.compressed) {
    throw InputError(
        source,
        "point data is compressed (LAZ: the point format byte has a compression bit set); "
        "decompress it to plain LAS first, e.g. with laszip");
  }
  const PointLayout layout = layout_of(h.point_format);
  if (layout.base_size == 0) {
    throw InputError(source, "unsupported LAS point format " + std::to_string(h.point_format) +
                                 " (waymark reads 0 to 10)");
  }
  check_point_area(h, layout, bytes.size(), source);

  ReadResult result;
  PointCloud& cloud = result.cloud;
  fill_meta(cloud, h, bytes, source);

  const std::size_t count = static_cast<std::size_t>(h.point_count);
  const std::size_t stride = h.point_record_length;
  const std::string_view records = bytes.substr(h.point_data_offset, count * stride);
  const auto middle = middle_quantum(records, count, stride);
  for (int a = 0; a < 3; ++a) {
    cloud.origin[a] = h.offset[a] + h.scale[a] * static_cast<double>(middle[a]);
  }
  cloud.enable(fields_of(layout));
  cloud.resize(count);
  constexpr double kFloatLimit = static_cast<double>(std::numeric_limits<float>::max());
  std::size_t kept = 0;
  for (std::size_t i = 0; i < count; ++i) {
    const char* rec = records.data() + i * stride;
    double rel[3];
    for (int a = 0; a < 3; ++a) {
      rel[a] = static_cast<double>(load<std::int32_t>(rec + 4 * a) - middle[a]) * h.scale[a];
    }
    // Only an absurd scale can push a position out of float range.
    if (!(std::abs(rel[0]) <= kFloatLimit && std::abs(rel[1]) <= kFloatLimit &&
          std::abs(rel[2]) <= kFloatLimit)) {
      if (!options.drop_invalid) {
        throw InputError(source, "point " + std::to_string(i) + " lies out of float range (scale " +
                                     format_vec(h.scale) + ")");
      }
      ++result.dropped_invalid;
      continue;
    }
    cloud.xyz[kept] =
        Vec3f(static_cast<float>(rel[0]), static_cast<float>(rel[1]), static_cast<float>(rel[2]));
    copy_point_fields(rec, layout, cloud, kept);
    ++kept;
  }
  cloud.resize(kept);
  return result;
}

// ------------------------------------------------------------- LasWriter

namespace {

std::string serialize_header(const LasHeader& h, std::uint64_t points_by_first_return) {
  const bool v14 = h.version_minor >= 4;
  std::string b(v14 ? kLasHeaderSize14 : kLasHeaderSize12, '\0');
  std::memcpy(b.data(), "LASF", 4);
  store<std::uint16_t>(b, at::kFileSourceId, h.file_source_id);
  store<std::uint16_t>(b, at::kGlobalEncoding, h.global_encoding);
  store<std::uint8_t>(b, at::kVersionMajor, static_cast<std::uint8_t>(h.version_major));
  store<std::uint8_t>(b, at::kVersionMinor, static_cast<std::uint8_t>(h.version_minor));
  put_text(b, at::kSystemId, h.system_id);
  put_text(b, at::kSoftware, h.generating_software);
  store<std::uint16_t>(b, at::kCreationDay, h.creation_day_of_year);
  store<std::uint16_t>(b, at::kCreationYear, h.creation_year);
  store<std::uint16_t>(b, at::kHeaderSize, h.header_size);
  store<std::uint32_t>(b, at::kPointDataOffset, h.point_data_offset);
  store<std::uint32_t>(b, at::kVlrCount, h.vlr_count);
  store<std::uint8_t>(b, at::kPointFormat, static_cast<std::uint8_t>(h.point_format));
  store<std::uint16_t>(b, at::kRecordLength, h.point_record_length);
  store<std::uint32_t>(b, at::kLegacyCount, h.legacy_point_count);
  // Every point is written as the first of one return.
  store<std::uint32_t>(b, at::kLegacyByReturn, h.legacy_point_count);
  for (int a = 0; a < 3; ++a) {
    store<double>(b, at::kScale + 8 * a, h.scale[a]);
    store<double>(b, at::kOffset + 8 * a, h.offset[a]);
    store<double>(b, at::kBounds + 16 * a, h.max[a]);
    store<double>(b, at::kBounds + 16 * a + 8, h.min[a]);
  }
  if (v14) {
    store<std::uint64_t>(b, at::kEvlrOffset, h.evlr_offset);
    store<std::uint32_t>(b, at::kEvlrCount, h.evlr_count);
    store<std::uint64_t>(b, at::kPointCount, h.point_count);
    store<std::uint64_t>(b, at::kByReturn, points_by_first_return);
  }
  return b;
}

// Return byte for "return 1 of 1": 3-bit fields in formats 0-5, 4-bit in 6-10.
constexpr std::uint8_t kSingleReturnLegacy = 1 | (1 << 3);
constexpr std::uint8_t kSingleReturnExtended = 1 | (1 << 4);
constexpr std::size_t kBlockPoints = 65536;  // points encoded per write call

}  // namespace

struct LasWriter::State {
  std::unique_ptr<std::ofstream> file;  // set when opened by path
  std::ostream* out = nullptr;
  std::string name;
  LasWriterOptions options;
  std::streampos start = 0;
  std::string vlrs;
  std::uint32_t vlr_count = 0;
  std::pair<std::uint16_t, std::uint16_t> date{0, 0};
  bool finished = false;

  bool format_chosen = false;
  int point_format = 0;
  PointLayout layout;

  bool offset_chosen = false;
  Vec3d offset{0, 0, 0};

  std::uint64_t count = 0;
  std::array<std::int32_t, 3> qmin{};
  std::array<std::int32_t, 3> qmax{};

  std::string records;  // reused block buffer

  [[noreturn]] void fail(const std::string& problem) const { throw InputError(name, problem); }

  void check_stream() const {
    if (!*out) fail("write failed (disk full or I/O error)");
  }

  void set_format(int format) {
    point_format = format;
    layout = layout_of(format);
  }

  void choose_format(const PointCloud& chunk) {
    if (options.version_minor == 4) {
      set_format(chunk.has_rgb() ? 7 : 6);
    } else {
      set_format((chunk.has_time() ? 1 : 0) + (chunk.has_rgb() ? 2 : 0));
    }
    format_chosen = true;
  }

  // Whole units near the centre of the first chunk, so later chunks of the
  // same map stay within int32 range of it.
  void choose_offset(const PointCloud& chunk, std::size_t first, std::size_t n) {
    Vec3d lo = Vec3d::Constant(std::numeric_limits<double>::infinity());
    Vec3d hi = -lo;
    for (std::size_t i = first; i < first + n; ++i) {
      const Vec3d p = chunk.position(i);
      if (!p.allFinite()) continue;
      lo = lo.cwiseMin(p);
      hi = hi.cwiseMax(p);
    }
    offset = lo.allFinite() ? Vec3d(((lo + hi) / 2).array().round()) : Vec3d::Zero();
    offset_chosen = true;
  }

  LasHeader header() const {
    LasHeader h;
    h.version_minor = options.version_minor;
    const bool wkt = options.version_minor == 4 && (point_format >= 6 || !vlrs.empty());
    h.global_encoding = wkt ? kLasGlobalEncodingWkt : 0;
    h.system_id = options.system_id;
    h.generating_software = options.generating_software;
    h.creation_day_of_year = date.first;
    h.creation_year = date.second;
    h.header_size = static_cast<std::uint16_t>(options.version_minor == 4 ? kLasHeaderSize14
                                                                          : kLasHeaderSize12);
    h.point_data_offset = static_cast<std::uint32_t>(h.header_size + vlrs.size());
    h.vlr_count = vlr_count;
    h.point_format = point_format;
    h.point_record_length = static_cast<std::uint16_t>(record_size());
    h.point_count = count;
    const bool legacy_fits = count <= std::numeric_limits<std::uint32_t>::max();
    h.legacy_point_count = point_format < 6 && legacy_fits ? static_cast<std::uint32_t>(count) : 0;
    h.scale = options.scale;
    h.offset = offset;
    if (count > 0) {
      for (int a = 0; a < 3; ++a) {
        h.min[a] = offset[a] + qmin[a] * options.scale[a];
        h.max[a] = offset[a] + qmax[a] * options.scale[a];
      }
    }
    return h;
  }

  std::string header_bytes() const { return serialize_header(header(), count); }

  std::size_t record_size() const { return layout.base_size + 4 * options.extra_fields.size(); }

  std::int32_t quantise(const PointCloud& chunk, std::size_t i, int axis, double value) const {
    const double steps = std::round((value - offset[axis]) / options.scale[axis]);
    if (!(steps >= std::numeric_limits<std::int32_t>::min() &&
          steps <= std::numeric_limits<std::int32_t>::max())) {
      const Vec3d p = chunk.position(i);
      fail("point " + std::to_string(i) + " at " + format_vec(p) +
           " lies beyond 2^31 scale steps of the offset " + format_vec(offset) + " (scale " +
           format_vec(options.scale) + "); use a coarser scale");
    }
    return static_cast<std::int32_t>(steps);
  }

  std::uint8_t classification(const PointCloud& chunk, std::size_t i) const {
    if (!chunk.has_label()) return 0;
    const unsigned limit = layout.extended ? 255 : kLegacyClassMask;
    if (chunk.label[i] > limit) {
      fail("label " + std::to_string(chunk.label[i]) + " of point " + std::to_string(i) +
           " does not fit the classification of LAS point format " + std::to_string(point_format) +
           " (0-" + std::to_string(limit) + ")");
    }
    return static_cast<std::uint8_t>(chunk.label[i]);
  }

  void encode_point(char* rec, const PointCloud& chunk, std::size_t i) {
    const Vec3d p = chunk.position(i);
    if (!p.allFinite()) fail("point " + std::to_string(i) + " has a NaN or infinite coordinate");
    for (int a = 0; a < 3; ++a) {
      const std::int32_t q = quantise(chunk, i, a, p[a]);
      std::memcpy(rec + 4 * a, &q, 4);
      qmin[a] = count == 0 ? q : std::min(qmin[a], q);
      qmax[a] = count == 0 ? q : std::max(qmax[a], q);
    }
    const double intensity = chunk.has_intensity()
                                 ? static_cast<double>(chunk.intensity[i]) * options.intensity_scale
                                 : 0.0;
    const std::uint16_t stored_intensity = saturate_u16(intensity);
    std::memcpy(rec + kIntensityAt, &stored_intensity, 2);
    const std::uint8_t cls = classification(chunk, i);
    if (layout.extended) {
      rec[kReturnsAt] = static_cast<char>(kSingleReturnExtended);
      rec[kExtendedClassAt] = static_cast<char>(cls);
    } else {
      rec[kReturnsAt] = static_cast<char>(kSingleReturnLegacy);
      rec[kLegacyClassAt] = static_cast<char>(cls);
    }
    if (layout.has_time()) {
      const double t = chunk.has_time() ? chunk.time[i] : 0.0;
      std::memcpy(rec + layout.time_at, &t, 8);
    }
    if (layout.has_rgb() && chunk.has_rgb()) {
      std::memcpy(rec + layout.rgb_at, chunk.rgb[i].data(), 6);
    }
    ++count;
  }
};

LasWriter::LasWriter() = default;
LasWriter::~LasWriter() = default;

void LasWriter::open(const std::string& path, const LasWriterOptions& options) {
  auto file = std::make_unique<std::ofstream>(path, std::ios::binary | std::ios::trunc);
  if (!*file) throw InputError(path, "cannot open file for writing");
  open(*file, options, path);
  state_->file = std::move(file);
}

void LasWriter::open(std::ostream& out, const LasWriterOptions& options, const std::string& name) {
  auto s = std::make_unique<State>();
  s->out = &out;
  s->name = name;
  s->options = options;
  if (options.version_minor != 2 && options.version_minor != 4) {
    s->fail("LAS writer supports versions 1.2 and 1.4, not 1." +
            std::to_string(options.version_minor));
  }
  if (options.point_format >= 0 &&
      !valid_write_format(options.version_minor, options.point_format)) {
    s->fail("LAS 1." + std::to_string(options.version_minor) +
            " writer cannot write point format " + std::to_string(options.point_format));
  }
  if (!positive_finite(options.scale)) {
    s->fail("LAS scale " + format_vec(options.scale) + " must be positive and finite");
  }
  if (options.offset && !options.offset->allFinite()) s->fail("LAS offset must be finite");
  if (options.crs_wkt.size() >= std::numeric_limits<std::uint16_t>::max()) {
    s->fail("CRS WKT of " + std::to_string(options.crs_wkt.size()) +
            " characters does not fit a LAS VLR (65534 at most)");
  }
  // Until the first chunk shows which fields exist the format is provisional.
  s->format_chosen = options.point_format >= 0;
  s->set_format(s->format_chosen ? options.point_format : (options.version_minor == 4 ? 6 : 0));
  s->offset_chosen = options.offset.has_value();
  if (options.offset) s->offset = *options.offset;
  if (!options.crs_wkt.empty()) {
    s->vlrs = wkt_vlr(options.crs_wkt);
    ++s->vlr_count;
  }
  if (!options.extra_fields.empty()) {
    if (options.version_minor != 4) s->fail("extra bytes need LAS 1.4");
    for (const LasExtraField& f : options.extra_fields) {
      if (f.name.empty() || f.name.size() > kExtraTextLength ||
          f.description.size() > kExtraTextLength) {
        s->fail(
            "an extra bytes field needs a name of 1-32 characters and a description of 32 "
            "at most");
      }
    }
    s->vlrs += extra_bytes_vlr(options.extra_fields);
    ++s->vlr_count;
  }
  s->date = creation_date();

  s->start = out.tellp();
  if (s->start == std::streampos(-1)) {
    s->fail("output is not seekable; the LAS header must be rewritten when the points are done");
  }
  // A header claiming zero points, so an unfinished file is still valid.
  const std::string head = s->header_bytes();
  out.write(head.data(), static_cast<std::streamsize>(head.size()));
  out.write(s->vlrs.data(), static_cast<std::streamsize>(s->vlrs.size()));
  s->check_stream();
  state_ = std::move(s);
}

void LasWriter::write(const PointCloud& chunk) {
  write(chunk, 0, chunk.size());
}

void LasWriter::write(const PointCloud& chunk, std::size_t first, std::size_t count) {
  write_points(chunk, first, count, nullptr);
}

void LasWriter::write(const PointCloud& chunk, const std::vector<std::uint32_t>& extra) {
  if (!state_ || state_->finished) throw std::logic_error("LasWriter::write without open()");
  if (extra.size() != chunk.size() * state_->options.extra_fields.size()) {
    throw std::invalid_argument("LasWriter::write: one extra value a field and point expected");
  }
  write_points(chunk, 0, chunk.size(), extra.data());
}

void LasWriter::write_points(const PointCloud& chunk, std::size_t first, std::size_t count,
                             const std::uint32_t* extra) {
  if (!state_ || state_->finished) throw std::logic_error("LasWriter::write without open()");
  if (first > chunk.size() || count > chunk.size() - first) {
    throw std::out_of_range("LasWriter::write: range past the end of the chunk");
  }
  chunk.check_consistent();
  State& s = *state_;
  if (count == 0) return;
  if (!s.format_chosen) s.choose_format(chunk);
  if (!s.offset_chosen) s.choose_offset(chunk, first, count);
  if (s.options.version_minor < 4 && s.count + count > std::numeric_limits<std::uint32_t>::max()) {
    s.fail("LAS 1.2 holds at most 4294967295 points; write LAS 1.4");
  }
  const std::size_t stride = s.record_size();
  const std::size_t fields = s.options.extra_fields.size();
  for (std::size_t block = first; block < first + count; block += kBlockPoints) {
    const std::size_t n = std::min(kBlockPoints, first + count - block);
    s.records.assign(n * stride, '\0');
    for (std::size_t k = 0; k < n; ++k) {
      char* rec = s.records.data() + k * stride;
      s.encode_point(rec, chunk, block + k);
      if (extra != nullptr) {
        std::memcpy(rec + s.layout.base_size, extra + (block + k) * fields, 4 * fields);
      }
    }
    s.out->write(s.records.data(), static_cast<std::streamsize>(s.records.size()));
    s.check_stream();
  }
}

void LasWriter::finish() {
  if (!state_) throw std::logic_error("LasWriter::finish without open()");
  State& s = *state_;
  if (s.finished) return;
  s.finished = true;
  const std::streampos end = s.out->tellp();
  const std::string head = s.header_bytes();
  s.out->seekp(s.start);
  s.out->write(head.data(), static_cast<std::streamsize>(head.size()));
  s.out->seekp(end);
  s.out->flush();
  s.check_stream();
  if (s.file) {
    s.file->close();
    if (!*s.file) s.fail("closing the file failed");
  }
}

std::uint64_t LasWriter::points_written() const {
  return state_ ? state_->count : 0;
}

LasHeader LasWriter::header() const {
  return state_ ? state_->header() : LasHeader{};
}

// ------------------------------------------------------------ encode_las

namespace {

// Keeps the source file's quantisation when the points still fit it, so a
// LAS read and written back stores the same integers.
LasWriterOptions writer_options_for(const PointCloud& cloud, const WriteOptions& options) {
  LasWriterOptions w;
  w.crs_wkt = cloud.meta.crs_wkt;
  if (options.las_scale != 0.0) {
    if (!(options.las_scale > 0.0 && std::isfinite(options.las_scale))) {
      throw InputError("LAS output", "LAS scale " + format_double(options.las_scale) +
                                         " must be positive and finite");
    }
    w.scale = Vec3d::Constant(options.las_scale);
    return w;
  }
  if (!positive_finite(cloud.meta.las_scale)) return w;
  w.scale = cloud.meta.las_scale;
  if (cloud.meta.source_format != "las" || !cloud.meta.las_offset.allFinite()) return w;
  const Bounds b = cloud.bounds();
  const double limit = std::numeric_limits<std::int32_t>::max() - 1.0;
  const auto steps = [&](const Vec3d& p) {
    return ((p - cloud.meta.las_offset).array() / w.scale.array()).abs().maxCoeff();
  };
  if (b.empty || (steps(b.min) < limit && steps(b.max) < limit)) w.offset = cloud.meta.las_offset;
  return w;
}

}  // namespace

void encode_las(std::ostream& out, const PointCloud& cloud, const WriteOptions& options) {
  LasWriter writer;
  writer.open(out, writer_options_for(cloud, options), "LAS output");
  writer.write(cloud);
  writer.finish();
}

}  // namespace waymark::io
