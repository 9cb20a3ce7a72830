// PLY point clouds: ascii, binary_little_endian and binary_big_endian.
//
// Only the "vertex" element becomes points. Every other element (faces,
// camera blocks, ...) is parsed row by row and thrown away, so meshes and
// files from photogrammetry tools read too. Counts taken from the header are
// checked against the bytes that are left before anything is allocated, and
// every list length is checked before its items are skipped.
#include <algorithm>
#include <array>
#include <bit>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <optional>
#include <ostream>
#include <string>
#include <utility>
#include <vector>

#include "cloud/formats.hpp"
#include "common/error.hpp"
#include "common/input_file.hpp"

namespace waymark::io {

namespace {

enum class Encoding { kAscii, kBinaryLittleEndian, kBinaryBigEndian };

enum class ScalarType { kInt8, kUint8, kInt16, kUint16, kInt32, kUint32, kFloat32, kFloat64 };

struct ScalarTypeInfo {
  const char* name;   // PLY 1.0 spelling
  const char* alias;  // sized spelling used by newer writers
  std::size_t size;
  double lowest;  // value range, to validate ascii integers
  double highest;
};

// Indexed by ScalarType.
constexpr std::array<ScalarTypeInfo, 8> kScalarTypes{{
    {"char", "int8", 1, -128.0, 127.0},
    {"uchar", "uint8", 1, 0.0, 255.0},
    {"short", "int16", 2, -32768.0, 32767.0},
    {"ushort", "uint16", 2, 0.0, 65535.0},
    {"int", "int32", 4, -2147483648.0, 2147483647.0},
    {"uint", "uint32", 4, 0.0, 4294967295.0},
    {"float", "float32", 4, -std::numeric_limits<double>::infinity(),
     std::numeric_limits<double>::infinity()},
    {"double", "float64", 8, -std::numeric_limits<double>::infinity(),
     std::numeric_limits<double>::infinity()},
}};

const ScalarTypeInfo& type_info(ScalarType t) {
  return kScalarTypes[static_cast<std::size_t>(t)];
}

bool is_integer(ScalarType t) {
  return t != ScalarType::kFloat32 && t != ScalarType::kFloat64;
}

std::optional<ScalarType> scalar_type_named(std::string_view name) {
  for (std::size_t i = 0; i < kScalarTypes.size(); ++i) {
    if (name == kScalarTypes[i].name || name == kScalarTypes[i].alias) {
      return static_cast<ScalarType>(i);
    }
  }
  return std::nullopt;
}

struct PlyProperty {
  std::string name;
  ScalarType type = ScalarType::kFloat32;  // of the value, or of each item for lists
  bool is_list = false;
  ScalarType count_type = ScalarType::kUint8;  // lists only
};

struct PlyElement {
  std::string name;
  std::uint64_t count = 0;
  std::vector<PlyProperty> properties;

  bool has_lists() const {
    return std::any_of(properties.begin(), properties.end(),
                       [](const PlyProperty& p) { return p.is_list; });
  }

  // Fewest bytes one binary row can take (every list empty).
  std::size_t min_binary_row_bytes() const {
    std::size_t bytes = 0;
    for (const PlyProperty& p : properties) {
      bytes += type_info(p.is_list ? p.count_type : p.type).size;
    }
    return bytes;
  }
};

struct PlyHeader {
  Encoding encoding = Encoding::kAscii;
  std::vector<PlyElement> elements;
  std::size_t body_offset = 0;
};

// "69792 vertices" or "12 'face' elements", for messages.
std::string count_of(const PlyElement& element, std::uint64_t n) {
  if (element.name == "vertex") return std::to_string(n) + (n == 1 ? " vertex" : " vertices");
  return std::to_string(n) + " '" + element.name + "' element" + (n == 1 ? "" : "s");
}

// Outside text quoted in a message: short, printable, one line.
std::string quoted(std::string_view text) {
  constexpr std::size_t kMaxShown = 24;
  std::string out = "'";
  for (char c : text.substr(0, kMaxShown)) {
    out += (c >= 0x20 && c < 0x7f) ? c : '?';
  }
  if (text.size() > kMaxShown) out += "...";
  return out + "'";
}

bool is_space(char c) {
  return c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '\v' || c == '\f';
}

std::vector<std::string_view> split_words(std::string_view line) {
  std::vector<std::string_view> words;
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && is_space(line[i])) ++i;
    const std::size_t start = i;
    while (i < line.size() && !is_space(line[i])) ++i;
    if (i > start) words.push_back(line.substr(start, i - start));
  }
  return words;
}

// Parses a whole word as a number; nullopt when any character is left over.
std::optional<double> parse_number(std::string_view word) {
  if (!word.empty() && word.front() == '+') word.remove_prefix(1);  // from_chars refuses '+'
  double value = 0.0;
  const auto [end, ec] = std::from_chars(word.data(), word.data() + word.size(), value);
  if (ec != std::errc() || end != word.data() + word.size()) return std::nullopt;
  return value;
}

std::optional<std::uint64_t> parse_count(std::string_view word) {
  std::uint64_t value = 0;
  const auto [end, ec] = std::from_chars(word.data(), word.data() + word.size(), value);
  if (ec != std::errc() || end != word.data() + word.size() || word.empty()) return std::nullopt;
  return value;
}

// ---------------------------------------------------------------------------
// Header

class HeaderParser {
 public:
  HeaderParser(std::string_view bytes, const std::string& source)
      : bytes_(bytes), source_(source) {}

  PlyHeader parse() {
    if (bytes_.empty()) throw InputError(source_, "empty file (no PLY header)");
    const std::optional<std::string_view> magic = next_line();
    if (!magic || *magic != "ply") {
      throw InputError(source_, "not a PLY file (first line is not 'ply')");
    }
    while (const std::optional<std::string_view> line = next_line()) {
      const std::vector<std::string_view> words = split_words(*line);
      if (words.empty()) continue;
      if (words[0] == "end_header") return finish();
      parse_line(words);
    }
    throw InputError(source_, "PLY header has no end_header line");
  }

 private:
  // The next header line without its line ending; nullopt at the end of data.
  std::optional<std::string_view> next_line() {
    if (pos_ >= bytes_.size()) return std::nullopt;
    ++line_number_;
    const std::size_t newline = bytes_.find('\n', pos_);
    const std::size_t end = newline == std::string_view::npos ? bytes_.size() : newline;
    std::string_view line = bytes_.substr(pos_, end - pos_);
    pos_ = newline == std::string_view::npos ? bytes_.size() : newline + 1;
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    return line;
  }

  void parse_line(const std::vector<std::string_view>& words) {
    const std::string_view keyword = words[0];
    if (keyword == "comment" || keyword == "obj_info") return;
    if (keyword == "format") return parse_format(words);
    if (keyword == "element") return parse_element(words);
    if (keyword == "property") return parse_property(words);
    fail("unknown keyword " + quoted(keyword) + " (is the end_header line missing?)");
  }

  void parse_format(const std::vector<std::string_view>& words) {
    if (encoding_) fail("second format line");
    if (words.size() != 3) fail("format line needs an encoding and a version");
    if (words[2] != "1.0") fail("unsupported PLY version " + quoted(words[2]) + " (expected 1.0)");
    if (words[1] == "ascii") {
      encoding_ = Encoding::kAscii;
    } else if (words[1] == "binary_little_endian") {
      encoding_ = Encoding::kBinaryLittleEndian;
    } else if (words[1] == "binary_big_endian") {
      encoding_ = Encoding::kBinaryBigEndian;
    } else {
      fail("unknown encoding " + quoted(words[1]));
    }
  }

  void parse_element(const std::vector<std::string_view>& words) {
    if (words.size() != 3) fail("element line needs a name and a count");
    const std::optional<std::uint64_t> count = parse_count(words[2]);
    if (!count) fail("element count " + quoted(words[2]) + " is not a non-negative integer");
    elements_.push_back(PlyElement{std::string(words[1]), *count, {}});
  }

  void parse_property(const std::vector<std::string_view>& words) {
    if (elements_.empty()) fail("property before any element");
    PlyProperty property;
    if (words.size() == 5 && words[1] == "list") {
      property.is_list = true;
      property.count_type = type_named(words[2]);
      property.type = type_named(words[3]);
      property.name = std::string(words[4]);
      if (!is_integer(property.count_type)) {
        fail("list length type " + quoted(words[2]) + " is not an integer type");
      }
    } else if (words.size() == 3 && words[1] != "list") {
      property.type = type_named(words[1]);
      property.name = std::string(words[2]);
    } else {
      fail("malformed property line");
    }
    elements_.back().properties.push_back(std::move(property));
  }

  ScalarType type_named(std::string_view name) const {
    const std::optional<ScalarType> type = scalar_type_named(name);
    if (!type) fail("unknown property type " + quoted(name));
    return *type;
  }

  PlyHeader finish() {
    if (!encoding_) fail("no format line");
    return PlyHeader{*encoding_, std::move(elements_), pos_};
  }

  [[noreturn]] void fail(const std::string& problem) const {
    throw InputError(source_, "PLY header line " + std::to_string(line_number_) + ": " + problem);
  }

  std::string_view bytes_;
  const std::string& source_;
  std::size_t pos_ = 0;
  std::size_t line_number_ = 0;
  std::optional<Encoding> encoding_;
  std::vector<PlyElement> elements_;
};

// ---------------------------------------------------------------------------
// Body readers. Both offer the same calls so the row loop is shared; the row
// being read is kept in RowPosition so errors can say where the data ended.

struct RowPosition {
  const PlyElement* element = nullptr;
  std::uint64_t row = 0;
};

[[noreturn]] void fail_truncated(const std::string& source, const RowPosition& at) {
  throw InputError(source, "truncated: header promises " +
                               count_of(*at.element, at.element->count) + ", body holds " +
                               std::to_string(at.row));
}

std::string where(const PlyProperty& property, const RowPosition& at) {
  return "property '" + property.name + "' of " + at.element->name + " " + std::to_string(at.row);
}

template <typename T>
T load_scalar(const char* p, bool swap) {
  std::array<char, sizeof(T)> raw;
  std::memcpy(raw.data(), p, sizeof(T));
  if (swap) std::reverse(raw.begin(), raw.end());
  T value;
  std::memcpy(&value, raw.data(), sizeof(T));
  return value;
}

double decode_scalar(const char* p, ScalarType type, bool swap) {
  switch (type) {
    case ScalarType::kInt8:
      return load_scalar<std::int8_t>(p, swap);
    case ScalarType::kUint8:
      return load_scalar<std::uint8_t>(p, swap);
    case ScalarType::kInt16:
      return load_scalar<std::int16_t>(p, swap);
    case ScalarType::kUint16:
      return load_scalar<std::uint16_t>(p, swap);
    case ScalarType::kInt32:
      return load_scalar<std::int32_t>(p, swap);
    case ScalarType::kUint32:
      return load_scalar<std::uint32_t>(p, swap);
    case ScalarType::kFloat32:
      return load_scalar<float>(p, swap);
    case ScalarType::kFloat64:
      return load_scalar<double>(p, swap);
  }
  return 0.0;
}

class BinaryBody {
 public:
  BinaryBody(std::string_view body, const std::string& source, bool big_endian)
      : body_(body),
        source_(source),
        swap_((std::endian::native == std::endian::big) != big_endian) {}

  // Refuses a row count the remaining bytes cannot hold, before any
  // allocation sized by it.
  void check_room(const PlyElement& element) const {
    const std::size_t row_bytes = element.min_binary_row_bytes();
    if (row_bytes == 0 || element.count <= remaining() / row_bytes) return;
    throw InputError(source_, "truncated: header promises " + count_of(element, element.count) +
                                  " of " + (element.has_lists() ? "at least " : "") +
                                  std::to_string(row_bytes) + " bytes, body holds " +
                                  std::to_string(remaining()) + " bytes (" +
                                  count_of(element, remaining() / row_bytes) + ")");
  }

  // Skips an element whose rows all have the same size; check_room passed.
  bool skip_fixed_rows(const PlyElement& element) {
    if (element.has_lists()) return false;
    pos_ += static_cast<std::size_t>(element.count) * element.min_binary_row_bytes();
    return true;
  }

  double scalar(const PlyProperty& property, const RowPosition& at) {
    return read(property.type, at);
  }

  std::uint64_t list_length(const PlyProperty& property, const RowPosition& at) {
    const double length = read(property.count_type, at);
    const std::size_t item_bytes = type_info(property.type).size;
    if (length < 0) {
      throw InputError(source_, "negative list length in " + where(property, at));
    }
    if (length > static_cast<double>(remaining() / item_bytes)) {
      throw InputError(source_, "truncated: list " + where(property, at) + " holds " +
                                    std::to_string(static_cast<std::uint64_t>(length)) +
                                    " items, body has " + std::to_string(remaining()) +
                                    " bytes left");
    }
    return static_cast<std::uint64_t>(length);
  }

  void end_row(const RowPosition&) {}

  void skip_items(const PlyProperty& property, std::uint64_t n, const RowPosition&) {
    pos_ += static_cast<std::size_t>(n) * type_info(property.type).size;  // list_length checked
  }

 private:
  std::size_t remaining() const { return body_.size() - pos_; }

  double read(ScalarType type, const RowPosition& at) {
    const std::size_t size = type_info(type).size;
    if (size > remaining()) fail_truncated(source_, at);
    const double value = decode_scalar(body_.data() + pos_, type, swap_);
    pos_ += size;
    return value;
  }

  std::string_view body_;
  const std::string& source_;
  bool swap_;
  std::size_t pos_ = 0;
};

class AsciiBody {
 public:
  AsciiBody(std::string_view body, const std::string& source) : body_(body), source_(source) {}

  // Each value takes at least one character and one separator.
  void check_room(const PlyElement& element) const {
    const std::size_t values_per_row = element.properties.size();
    if (values_per_row == 0) return;
    const std::uint64_t most_rows = (remaining() + 1) / 2 / values_per_row;
    if (element.count <= most_rows) return;
    throw InputError(source_, "truncated: header promises " + count_of(element, element.count) +
                                  ", body holds at most " + std::to_string(most_rows));
  }

  bool skip_fixed_rows(const PlyElement&) { return false; }  // ascii rows vary in width

  double scalar(const PlyProperty& property, const RowPosition& at) {
    return read(property.type, property, at);
  }

  std::uint64_t list_length(const PlyProperty& property, const RowPosition& at) {
    const double length = read(property.count_type, property, at);
    if (length < 0) throw InputError(source_, "negative list length in " + where(property, at));
    return static_cast<std::uint64_t>(length);
  }

  // An ascii row is one line: values left on it mean the row does not match
  // the header, and reading on would silently shift every later value.
  void end_row(const RowPosition& at) {
    while (pos_ < body_.size() && body_[pos_] != '\n' && is_space(body_[pos_])) ++pos_;
    if (pos_ == body_.size() || body_[pos_] == '\n') return;
    const std::size_t start = pos_;
    std::size_t end = start;
    while (end < body_.size() && !is_space(body_[end])) ++end;
    throw InputError(source_, "bad ascii: extra value " + quoted(body_.substr(start, end - start)) +
                                  " at the end of " + at.element->name + " " +
                                  std::to_string(at.row));
  }

  // Each item consumes at least one byte, so a lying length ends at the end
  // of the data rather than looping on.
  void skip_items(const PlyProperty& property, std::uint64_t n, const RowPosition& at) {
    for (std::uint64_t i = 0; i < n; ++i) read(property.type, property, at);
  }

 private:
  std::size_t remaining() const { return body_.size() - pos_; }

  double read(ScalarType type, const PlyProperty& property, const RowPosition& at) {
    const std::string_view word = next_word(at);
    const std::optional<double> value = parse_number(word);
    const ScalarTypeInfo& info = type_info(type);
    const bool fits =
        value && (!is_integer(type) || (*value == std::floor(*value) && *value >= info.lowest &&
                                        *value <= info.highest));
    if (!fits) {
      throw InputError(source_, "bad ascii value " + quoted(word) + " for " + where(property, at) +
                                    " (expected " + info.name + ")");
    }
    return *value;
  }

  std::string_view next_word(const RowPosition& at) {
    while (pos_ < body_.size() && is_space(body_[pos_])) ++pos_;
    if (pos_ == body_.size()) fail_truncated(source_, at);
    const std::size_t start = pos_;
    while (pos_ < body_.size() && !is_space(body_[pos_])) ++pos_;
    return body_.substr(start, pos_ - start);
  }

  std::string_view body_;
  const std::string& source_;
  std::size_t pos_ = 0;
};

// ---------------------------------------------------------------------------
// Vertex properties -> PointCloud fields

enum Role : std::size_t {
  kRoleX,
  kRoleY,
  kRoleZ,
  kRoleIntensity,
  kRoleRing,
  kRoleTime,
  kRoleRed,
  kRoleGreen,
  kRoleBlue,
  kRoleLabel,
  kRoleInstance,
  kRoleCount,
  kRoleIgnored = kRoleCount,
};

// Property names as written by PCL, CloudCompare, PDAL and simulators,
// compared without case (CloudCompare writes both scalar_intensity and
// scalar_Intensity).
Role role_named(std::string_view name) {
  std::string lower(name);
  std::transform(lower.begin(), lower.end(), lower.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  static const std::array<std::pair<const char*, Role>, 20> kNames{{
      {"x", kRoleX},
      {"y", kRoleY},
      {"z", kRoleZ},
      {"intensity", kRoleIntensity},
      {"scalar_intensity", kRoleIntensity},
      {"reflectance", kRoleIntensity},
      {"ring", kRoleRing},
      {"time", kRoleTime},
      {"t", kRoleTime},
      {"timestamp", kRoleTime},
      {"gps_time", kRoleTime},
      {"scalar_gpstime", kRoleTime},
      {"red", kRoleRed},
      {"green", kRoleGreen},
      {"blue", kRoleBlue},
      {"label", kRoleLabel},
      {"classification", kRoleLabel},
      {"scalar_classification", kRoleLabel},
      {"scalar_label", kRoleLabel},
      {"instance", kRoleInstance},
  }};
  for (const auto& [known, role] : kNames) {
    if (lower == known) return role;
  }
  return kRoleIgnored;
}

std::uint16_t clamp_u16(double v) {
  if (!(v >= 0.0)) return 0;  // negative or NaN
  if (v >= 65535.0) return 65535;
  return static_cast<std::uint16_t>(std::lround(v));
}

// 8-bit colour channels are widened to 16 bits (255 -> 65535).
std::uint16_t colour_channel(double v, ScalarType type) {
  if (type_info(type).size != 1) return clamp_u16(v);
  return static_cast<std::uint16_t>(std::min(clamp_u16(v), std::uint16_t{255}) * 257);
}

class VertexBuilder {
 public:
  VertexBuilder(const PlyElement& vertex, const std::string& source, const ReadOptions& options,
                ReadResult& result)
      : source_(source),
        drop_invalid_(options.drop_invalid),
        result_(result),
        cloud_(result.cloud) {
    column_.fill(kAbsent);
    for (std::size_t k = 0; k < vertex.properties.size(); ++k) assign(vertex.properties[k], k);
    for (Role axis : {kRoleX, kRoleY, kRoleZ}) {
      if (column_[axis] == kAbsent) {
        throw InputError(source_,
                         std::string("vertex element has no '") + "xyz"[axis] + "' property");
      }
      if (vertex.properties[column_[axis]].type == ScalarType::kFloat64) double_coords_ = true;
    }
    cloud_.enable(present_fields());
    if (cloud_.has_rgb()) {
      colour_types_ = {vertex.properties[column_[kRoleRed]].type,
                       vertex.properties[column_[kRoleGreen]].type,
                       vertex.properties[column_[kRoleBlue]].type};
    }
  }

  // After the body was found to hold `n` rows, before allocating them.
  void reserve(std::uint64_t n) {
    check_point_count(n, source_);
    cloud_.reserve(static_cast<std::size_t>(n));
  }

  void add(std::uint64_t row, const std::vector<double>& values) {
    const Vec3d p(values[column_[kRoleX]], values[column_[kRoleY]], values[column_[kRoleZ]]);
    if (!origin_chosen_ && p.allFinite()) choose_origin(p);
    const Vec3f relative = (p - cloud_.origin).cast<float>();
    if (!is_finite_point(relative.x(), relative.y(), relative.z())) {
      if (!drop_invalid_) {
        throw InputError(source_, "vertex " + std::to_string(row) +
                                      " has a NaN or infinite coordinate (not a valid point)");
      }
      ++result_.dropped_invalid;
      return;
    }
    cloud_.xyz.push_back(relative);
    add_fields(values);
  }

 private:
  static constexpr std::size_t kAbsent = std::numeric_limits<std::size_t>::max();

  void assign(const PlyProperty& property, std::size_t column) {
    const Role role = role_named(property.name);
    const bool is_axis = role == kRoleX || role == kRoleY || role == kRoleZ;
    if (is_axis && property.is_list) {
      throw InputError(source_, "vertex property '" + property.name + "' is a list");
    }
    if (is_axis && is_integer(property.type)) {
      throw InputError(source_, "vertex property '" + property.name + "' has type " +
                                    type_info(property.type).name + "; expected float or double");
    }
    // Lists, unknown names and repeats of a name already mapped are ignored.
    if (role == kRoleIgnored || property.is_list || column_[role] != kAbsent) return;
    column_[role] = column;
  }

  std::uint32_t present_fields() {
    const bool has_rgb = column_[kRoleRed] != kAbsent && column_[kRoleGreen] != kAbsent &&
                         column_[kRoleBlue] != kAbsent;
    if (!has_rgb) column_[kRoleRed] = column_[kRoleGreen] = column_[kRoleBlue] = kAbsent;
    std::uint32_t fields = 0;
    if (column_[kRoleIntensity] != kAbsent) fields |= kIntensity;
    if (column_[kRoleRing] != kAbsent) fields |= kRing;
    if (column_[kRoleTime] != kAbsent) fields |= kTime;
    if (has_rgb) fields |= kRgb;
    if (column_[kRoleLabel] != kAbsent) fields |= kLabel;
    if (column_[kRoleInstance] != kAbsent) fields |= kInstance;
    return fields;
  }

  // Double coordinates far from zero (UTM, ECEF) would lose millimetres as
  // floats: keep them relative to a whole-metre origin at the first point.
  void choose_origin(const Vec3d& first) {
    constexpr double kFarFromZero = 1000.0;  // float resolution there is still ~0.1 mm
    origin_chosen_ = true;
    if (double_coords_ && first.cwiseAbs().maxCoeff() > kFarFromZero) {
      cloud_.origin = first.array().round().matrix();
    }
  }

  void add_fields(const std::vector<double>& values) {
    if (cloud_.has_intensity()) {
      const float v = static_cast<float>(values[column_[kRoleIntensity]]);
      cloud_.intensity.push_back(std::isfinite(v) ? v : 0.0f);
    }
    if (cloud_.has_ring()) cloud_.ring.push_back(clamp_u16(values[column_[kRoleRing]]));
    if (cloud_.has_time()) {
      const double t = values[column_[kRoleTime]];
      cloud_.time.push_back(std::isfinite(t) ? t : 0.0);
    }
    if (cloud_.has_rgb()) {
      cloud_.rgb.push_back({colour_channel(values[column_[kRoleRed]], colour_types_[0]),
                            colour_channel(values[column_[kRoleGreen]], colour_types_[1]),
                            colour_channel(values[column_[kRoleBlue]], colour_types_[2])});
    }
    if (cloud_.has_label()) cloud_.label.push_back(clamp_u16(values[column_[kRoleLabel]]));
    if (cloud_.has_instance()) cloud_.instance.push_back(clamp_u16(values[column_[kRoleInstance]]));
  }

  const std::string& source_;
  bool drop_invalid_;
  ReadResult& result_;
  PointCloud& cloud_;
  std::array<std::size_t, kRoleCount> column_{};
  std::array<ScalarType, 3> colour_types_{};
  bool double_coords_ = false;
  bool origin_chosen_ = false;
};

template <typename Body, typename RowFn>
void read_rows(Body& body, const PlyElement& element, RowFn&& on_row) {
  // Rows without properties hold no bytes: nothing to read however many.
  if (element.properties.empty()) return;
  std::vector<double> values(element.properties.size(), 0.0);
  RowPosition at{&element, 0};
  for (; at.row < element.count; ++at.row) {
    for (std::size_t k = 0; k < element.properties.size(); ++k) {
      const PlyProperty& property = element.properties[k];
      if (property.is_list) {
        body.skip_items(property, body.list_length(property, at), at);
      } else {
        values[k] = body.scalar(property, at);
      }
    }
    body.end_row(at);
    on_row(at.row, values);
  }
}

template <typename Body>
void read_body(Body& body, const PlyHeader& header, const PlyElement& vertex,
               VertexBuilder& builder) {
  for (const PlyElement& element : header.elements) {
    body.check_room(element);
    if (&element == &vertex) {
      builder.reserve(element.count);
      read_rows(body, element,
                [&](std::uint64_t row, const std::vector<double>& v) { builder.add(row, v); });
    } else if (!body.skip_fixed_rows(element)) {
      read_rows(body, element, [](std::uint64_t, const std::vector<double>&) {});
    }
  }
}

// ---------------------------------------------------------------------------
// Writer

Encoding encoding_named(std::string_view name) {
  if (name.empty() || name == "binary_little_endian") return Encoding::kBinaryLittleEndian;
  if (name == "binary_big_endian") return Encoding::kBinaryBigEndian;
  if (name == "ascii") return Encoding::kAscii;
  throw InputError("", "unknown PLY encoding '" + std::string(name) +
                           "' (expected ascii, binary_little_endian or binary_big_endian)");
}

const char* encoding_keyword(Encoding encoding) {
  switch (encoding) {
    case Encoding::kAscii:
      return "ascii";
    case Encoding::kBinaryLittleEndian:
      return "binary_little_endian";
    case Encoding::kBinaryBigEndian:
      return "binary_big_endian";
  }
  return "";
}

// Appends values to a buffer in the file's encoding and flushes it in large
// blocks.
class RowWriter {
 public:
  RowWriter(std::ostream& out, Encoding encoding)
      : out_(out),
        ascii_(encoding == Encoding::kAscii),
        swap_((std::endian::native == std::endian::big) !=
              (encoding == Encoding::kBinaryBigEndian)) {}

  template <typename T>
  void put(T value) {
    if (ascii_) {
      put_text(value);
    } else {
      std::array<char, sizeof(T)> raw;
      std::memcpy(raw.data(), &value, sizeof(T));
      if (swap_) std::reverse(raw.begin(), raw.end());
      buffer_.append(raw.data(), raw.size());
    }
  }

  void end_row() {
    if (ascii_ && !buffer_.empty()) buffer_.back() = '\n';
    if (buffer_.size() >= kFlushBytes) flush();
  }

  void flush() {
    out_.write(buffer_.data(), static_cast<std::streamsize>(buffer_.size()));
    buffer_.clear();
  }

 private:
  static constexpr std::size_t kFlushBytes = 1 << 20;

  // Shortest text that reads back to the same value.
  template <typename T>
  void put_text(T value) {
    std::array<char, 64> text;
    const auto [end, ec] = std::to_chars(text.data(), text.data() + text.size(), value);
    buffer_.append(text.data(), ec == std::errc() ? end : text.data());
    buffer_ += ' ';
  }

  std::ostream& out_;
  bool ascii_;
  bool swap_;
  std::string buffer_;
};

bool colours_are_8bit(const PointCloud& cloud) {
  return std::all_of(cloud.rgb.begin(), cloud.rgb.end(), [](const auto& c) {
    return c[0] % 257 == 0 && c[1] % 257 == 0 && c[2] % 257 == 0;
  });
}

std::string ply_header(const PointCloud& cloud, Encoding encoding, bool double_xyz, bool rgb8) {
  std::string h = "ply\nformat " + std::string(encoding_keyword(encoding)) + " 1.0\n";
  h += "comment written by waymark\n";
  h += "element vertex " + std::to_string(cloud.size()) + "\n";
  const std::string xyz_type = double_xyz ? "double" : "float";
  for (const char* axis : {"x", "y", "z"}) h += "property " + xyz_type + " " + axis + "\n";
  if (cloud.has_intensity()) h += "property float intensity\n";
  if (cloud.has_ring()) h += "property ushort ring\n";
  if (cloud.has_time()) h += "property double time\n";
  if (cloud.has_rgb()) {
    const std::string colour_type = rgb8 ? "uchar" : "ushort";
    for (const char* c : {"red", "green", "blue"}) h += "property " + colour_type + " " + c + "\n";
  }
  if (cloud.has_label()) h += "property ushort label\n";
  if (cloud.has_instance()) h += "property ushort instance\n";
  return h + "end_header\n";
}

void put_point(RowWriter& row, const PointCloud& cloud, std::size_t i, bool double_xyz, bool rgb8) {
  const Vec3d p = cloud.position(i);
  for (int axis = 0; axis < 3; ++axis) {
    if (double_xyz) {
      row.put(p[axis]);
    } else {
      row.put(static_cast<float>(p[axis]));
    }
  }
  if (cloud.has_intensity()) row.put(cloud.intensity[i]);
  if (cloud.has_ring()) row.put(cloud.ring[i]);
  if (cloud.has_time()) row.put(cloud.time[i]);
  if (cloud.has_rgb()) {
    for (std::uint16_t channel : cloud.rgb[i]) {
      if (rgb8) {
        row.put(static_cast<std::uint8_t>(channel / 257));
      } else {
        row.put(channel);
      }
    }
  }
  if (cloud.has_label()) row.put(cloud.label[i]);
  if (cloud.has_instance()) row.put(cloud.instance[i]);
  row.end_row();
}

}  // namespace

ReadResult decode_ply(std::string_view bytes, const std::string& source,
                      const ReadOptions& options) {
  const PlyHeader header = HeaderParser(bytes, source).parse();
  const auto vertex = std::find_if(header.elements.begin(), header.elements.end(),
                                   [](const PlyElement& e) { return e.name == "vertex"; });
  if (vertex == header.elements.end()) {
    throw InputError(source, "PLY header declares no 'vertex' element");
  }
  ReadResult result;
  result.cloud.meta.source_format = "ply";
  VertexBuilder builder(*vertex, source, options, result);
  const std::string_view body = bytes.substr(header.body_offset);
  if (header.encoding == Encoding::kAscii) {
    AsciiBody reader(body, source);
    read_body(reader, header, *vertex, builder);
  } else {
    BinaryBody reader(body, source, header.encoding == Encoding::kBinaryBigEndian);
    read_body(reader, header, *vertex, builder);
  }
  return result;
}

void encode_ply(std::ostream& out, const PointCloud& cloud, std::string_view encoding) {
  const Encoding chosen = encoding_named(encoding);
  // A cloud around (0,0,0) is written as float; one with a real origin is
  // written in absolute double coordinates so no precision is lost.
  constexpr double kZeroOrigin = 1e-6;
  const bool double_xyz = cloud.origin.cwiseAbs().maxCoeff() > kZeroOrigin;
  const bool rgb8 = cloud.has_rgb() && colours_are_8bit(cloud);
  out << ply_header(cloud, chosen, double_xyz, rgb8);
  RowWriter row(out, chosen);
  for (std::size_t i = 0; i < cloud.size(); ++i) put_point(row, cloud, i, double_xyz, rgb8);
  row.flush();
}

}  // namespace waymark::io
