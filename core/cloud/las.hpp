#pragma once
// LAS (ASPRS LiDAR data exchange format) beyond decode_las/encode_las: the
// public header block, the variable length records, and a streaming writer so
// a map far larger than memory can be written a chunk at a time.
//
// Layouts follow the ASPRS LAS 1.4 R15 specification; 1.0-1.3 files are the
// same header cut shorter.
#include <cstdint>
#include <iosfwd>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "cloud/point_cloud.hpp"

namespace waymark::io {

// Global encoding bit 4: the CRS is given as OGC WKT (required for point
// formats 6-10).
inline constexpr std::uint16_t kLasGlobalEncodingWkt = 1u << 4;

// Sizes of the public header block by version.
inline constexpr std::size_t kLasHeaderSize12 = 227;
inline constexpr std::size_t kLasHeaderSize13 = 235;
inline constexpr std::size_t kLasHeaderSize14 = 375;

// The public header block as stored (no validation against the file size).
struct LasHeader {
  int version_major = 1;
  int version_minor = 4;
  std::uint16_t file_source_id = 0;
  std::uint16_t global_encoding = 0;
  std::string system_id;
  std::string generating_software;
  std::uint16_t creation_day_of_year = 0;
  std::uint16_t creation_year = 0;
  std::uint16_t header_size = 0;
  std::uint32_t point_data_offset = 0;
  std::uint32_t vlr_count = 0;
  int point_format = 0;     // with the compression bits cleared
  bool compressed = false;  // LAZ marks the format byte with bit 7 (older writers bit 6)
  std::uint16_t point_record_length = 0;
  std::uint32_t legacy_point_count = 0;
  std::uint64_t point_count = 0;  // the 1.4 64-bit count when set, else the legacy one
  Vec3d scale{0, 0, 0};
  Vec3d offset{0, 0, 0};
  Vec3d min{0, 0, 0};  // bounding box as the header states it
  Vec3d max{0, 0, 0};
  std::uint64_t evlr_offset = 0;  // 1.4: start of the first extended VLR
  std::uint32_t evlr_count = 0;

  bool wkt_crs() const { return (global_encoding & kLasGlobalEncodingWkt) != 0; }
};

// Bytes of the standard fields of a point format, or 0 when waymark cannot
// read that format. Records may be longer (extra bytes), never shorter.
std::size_t las_point_base_size(int point_format);

// Parses the public header at the start of `bytes`, which may hold just the
// header (375 bytes suffice). Throws InputError naming `source` when the bytes
// are not a LAS header.
LasHeader parse_las_header(std::string_view bytes, const std::string& source);

// Reads only the header of a file on disk.
LasHeader read_las_header(const std::string& path);

// One variable length record (VLR, in the header area) or extended VLR
// (EVLR, after the points; LAS 1.4).
struct LasVlr {
  std::string user_id;
  std::uint16_t record_id = 0;
  std::string description;
  std::string_view payload;  // points into the buffer that was parsed
  bool extended = false;
};

// All VLRs and EVLRs of a whole file held in `bytes`. Throws InputError when a
// record overruns its area.
std::vector<LasVlr> parse_las_vlrs(std::string_view bytes, const LasHeader& header,
                                   const std::string& source);

// GeoTIFF keys (VLRs 34735/34736/34737) rendered as "Name=value; ..." text,
// or "" when `vlrs` holds no GeoKeyDirectory.
std::string describe_las_geokeys(const std::vector<LasVlr>& vlrs);

// A per-point value a LAS 1.4 file carries after the standard fields, as
// "extra bytes" described by the Extra Bytes VLR (LASF_Spec record 4): here
// always an unsigned 32-bit integer (data type 5).
struct LasExtraField {
  std::string name;         // at most 32 characters
  std::string description;  // at most 32 characters
};

struct LasWriterOptions {
  // 4: LAS 1.4, point format 6 (7 with RGB). 2: LAS 1.2, formats 0-3.
  int version_minor = 4;
  // -1: chosen from the fields of the first chunk written. Otherwise 1.4
  // takes 0-3 or 6-8 and 1.2 takes 0-3; fields the format lacks are dropped.
  int point_format = -1;
  Vec3d scale{0.001, 0.001, 0.001};
  // Unset: the centre of the first chunk, rounded to whole units. Every point
  // must lie within 2^31 scale steps of it.
  std::optional<Vec3d> offset;
  std::string crs_wkt;  // written as an OGC WKT VLR (LASF_Projection 2112) when set
  std::string system_id = "OTHER";
  std::string generating_software = "waymark";
  // Stored intensity = clamp(round(intensity * intensity_scale), 0, 65535).
  double intensity_scale = 1.0;
  // LAS 1.4 only: values written after each record, described in the VLR.
  std::vector<LasExtraField> extra_fields;
};

// Writes a LAS file point chunk by point chunk. The header is written first
// with zero points and rewritten by finish() with the real counts and bbox,
// so the output must be seekable. Errors throw InputError naming the output.
// A writer destroyed before finish() leaves a valid file claiming 0 points.
class LasWriter {
 public:
  LasWriter();
  ~LasWriter();
  LasWriter(const LasWriter&) = delete;
  LasWriter& operator=(const LasWriter&) = delete;

  // Creates (truncates) the file at `path`.
  void open(const std::string& path, const LasWriterOptions& options = {});
  // Writes into `out` from its current position; `name` is used in errors.
  void open(std::ostream& out, const LasWriterOptions& options = {},
            const std::string& name = "LAS output");

  // Appends every point of `chunk` (absolute positions; origins may differ
  // between chunks).
  void write(const PointCloud& chunk);
  // Appends points [first, first + count) of `chunk`.
  void write(const PointCloud& chunk, std::size_t first, std::size_t count);
  // Appends every point of `chunk` with its extra field values: point-major,
  // chunk.size() * extra_fields.size() of them. The overloads above write
  // zeros into the extra fields.
  void write(const PointCloud& chunk, const std::vector<std::uint32_t>& extra);

  // Rewrites the header with the final counts and bounding box and flushes.
  // Closes a file opened by path. Further writes are refused.
  void finish();

  std::uint64_t points_written() const;
  // The header as it will be (or was) written by finish().
  LasHeader header() const;

 private:
  void write_points(const PointCloud& chunk, std::size_t first, std::size_t count,
                    const std::uint32_t* extra);

  struct State;
  std::unique_ptr<State> state_;
};

}  // namespace waymark::io
