// LAS 1.0-1.4 reader (point formats 0-10, waveform packets ignored): the
// public header, the VLRs and EVLRs, and the point records. Byte layouts are
// those of the ASPRS LAS 1.4 R15 specification; earlier versions use a
// shorter prefix of the same header. The GeoKey table is las_geokeys.cpp,
// the writer las_writer.cpp.
#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>

#include "cloud/formats.hpp"
#include "cloud/las.hpp"
#include "cloud/las_layout.hpp"
#include "common/bytes.hpp"
#include "common/input_file.hpp"

namespace waymark::io {

namespace {

using namespace las_detail;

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
}  // namespace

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
  check_input_file(path, UINT64_MAX);  // only the header is read: no size cap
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
  check_point_count(h.point_count, source);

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

}  // namespace waymark::io
