#pragma once
// Internal to the LAS reader, GeoKey table and writer (las_reader.cpp,
// las_geokeys.cpp, las_writer.cpp): the byte layout of the ASPRS LAS 1.4 R15
// specification shared by all three, and small helpers over it. Not part of
// the cloud library's interface.
#include <charconv>
#include <cstring>
#include <string>
#include <string_view>
#include <vector>

#include "cloud/las.hpp"
#include "common/bytes.hpp"

namespace waymark::io::las_detail {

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
inline constexpr const char* kProjectionUserId = "LASF_Projection";
inline constexpr const char* kSpecUserId = "LASF_Spec";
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

inline PointLayout layout_of(int format) {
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
inline T load(const char* p) {
  T v;
  std::memcpy(&v, p, sizeof(T));
  return v;  // little-endian hosts only, as in common/bytes.hpp
}

template <typename T>
inline void store(std::string& buffer, std::size_t offset, T value) {
  std::memcpy(buffer.data() + offset, &value, sizeof(T));
}

template <typename T>
inline T field(ByteReader& reader, std::size_t offset, const char* what) {
  reader.seek(offset, what);
  return reader.read_le<T>(what);
}

// A fixed-size text field: up to the first NUL, trailing blanks removed.
inline std::string fixed_text(std::string_view raw) {
  const std::size_t nul = raw.find('\0');
  std::string text(raw.substr(0, nul));
  while (!text.empty() && text.back() == ' ') text.pop_back();
  return text;
}

inline std::string format_double(double v) {
  char buf[32];
  const auto result = std::to_chars(buf, buf + sizeof(buf), v);
  return std::string(buf, result.ptr);
}

inline std::string format_vec(const Vec3d& v) {
  std::string text = "(";
  text += format_double(v.x());
  text += ", ";
  text += format_double(v.y());
  text += ", ";
  text += format_double(v.z());
  text += ")";
  return text;
}

inline bool positive_finite(const Vec3d& v) {
  return v.allFinite() && (v.array() > 0.0).all();
}

inline const LasVlr* find_projection_vlr(const std::vector<LasVlr>& vlrs, std::uint16_t record_id) {
  for (const LasVlr& v : vlrs) {
    if (v.user_id == kProjectionUserId && v.record_id == record_id) return &v;
  }
  return nullptr;
}

}  // namespace waymark::io::las_detail
