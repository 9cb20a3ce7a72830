// PCD (PCL's Point Cloud Data format) reader and writer.
//
// Reads VERSION 0.7 files, and 0.5/0.6 files as far as they agree with 0.7
// (COLUMNS for FIELDS; WIDTH/HEIGHT may be absent). Bodies: ascii, binary
// (point-major records) and binary_compressed (two uint32 sizes, then LZF
// data holding each field's values for all points in turn).
//
// Field mapping: x y z (required); intensity | i | reflectance; ring;
// time | t | timestamp (floating: seconds; integer: nanoseconds, as Ouster's
// uint32 "t"); rgb | rgba (packed 0xAARRGGBB in a float or uint32, 8-bit
// colour scaled to 16-bit by 257); label | classification; instance | object.
// Other fields are skipped, as are fields with COUNT > 1.
//
// Writer: PCD has no origin, so positions are written absolute, normally as
// float32 (F 4), which every PCL point type loads. When the cloud's origin lies
// farther than 1e5 from zero (georeferenced data) float32 would round absolute
// coordinates to a centimetre or worse, so x y z are written as float64 (F 8)
// instead: still valid PCD (PCLPointCloud2, CloudCompare, this reader), though
// PCL's templated loaders leave x y z unset for doubles. Colour goes out as
// PCL's "rgba" (uint32, alpha 255), which PointXYZRGB and PointXYZRGBA both
// accept and which has no float-printing ambiguity in ascii.
#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <initializer_list>
#include <limits>
#include <ostream>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

#include "cloud/formats.hpp"
#include "cloud/lzf.hpp"
#include "common/bytes.hpp"
#include "common/error.hpp"
#include "common/input_file.hpp"

namespace waymark::io {

namespace {

// Beyond this origin magnitude, float32 absolute coordinates lose millimetres.
constexpr double kFloatSafeOrigin = 1e5;
// COUNT larger than this is certainly not a point field (and keeps sizes small).
constexpr std::uint64_t kMaxCount = 1u << 20;
constexpr std::size_t kMaxPointBytes = std::size_t{1} << 26;
constexpr std::size_t kQuoteLimit = 32;

enum class Encoding { kAscii, kBinary, kCompressed };

struct FieldSpec {
  std::string name;        // as written
  std::string lower_name;  // for matching
  unsigned size = 0;       // bytes per element: 1, 2, 4 or 8
  char type = 0;           // 'I', 'U' or 'F'
  std::size_t count = 1;   // elements per point
  std::size_t offset = 0;  // bytes before this field in a point record
  std::size_t bytes() const { return size * count; }
};

struct Header {
  std::vector<FieldSpec> fields;
  std::uint64_t width = 0;
  std::uint64_t height = 0;
  std::uint64_t points = 0;
  Encoding encoding = Encoding::kBinary;
  std::size_t point_size = 0;   // bytes per point record
  std::size_t body_offset = 0;  // first byte after the DATA line
  std::size_t line_count = 0;   // header lines, for ascii body line numbers
};

// Printable, length-limited rendering of outside text for messages.
std::string quote(std::string_view text) {
  std::string out = "'";
  for (char c : text.substr(0, kQuoteLimit)) {
    out.push_back(c >= 0x20 && c < 0x7f ? c : '?');
  }
  if (text.size() > kQuoteLimit) out += "...";
  return out + "'";
}

bool is_blank(char c) {
  return c == ' ' || c == '\t' || c == '\r' || c == '\f' || c == '\v';
}

std::string lowercase(std::string_view s) {
  std::string out(s);
  for (char& c : out) {
    if (c >= 'A' && c <= 'Z') c = static_cast<char>(c - 'A' + 'a');
  }
  return out;
}

// Casting a finite double beyond float range is undefined; saturate instead.
float to_float(double v) {
  constexpr float kInf = std::numeric_limits<float>::infinity();
  if (std::isfinite(v) && std::fabs(v) > double{std::numeric_limits<float>::max()}) {
    return v < 0 ? -kInf : kInf;
  }
  return static_cast<float>(v);
}

// Splits on blanks; returns the next token and advances `rest` past it.
std::string_view next_token(std::string_view& rest) {
  std::size_t begin = 0;
  while (begin < rest.size() && is_blank(rest[begin])) ++begin;
  std::size_t end = begin;
  while (end < rest.size() && !is_blank(rest[end])) ++end;
  const std::string_view token = rest.substr(begin, end - begin);
  rest.remove_prefix(end);
  return token;
}

std::vector<std::string_view> split(std::string_view line) {
  std::vector<std::string_view> tokens;
  for (std::string_view t = next_token(line); !t.empty(); t = next_token(line)) {
    tokens.push_back(t);
  }
  return tokens;
}

// ---------------------------------------------------------------- header

class HeaderParser {
 public:
  HeaderParser(std::string_view bytes, const std::string& source)
      : bytes_(bytes), source_(source) {}

  Header parse() {
    if (bytes_.empty()) fail("empty file (no PCD header)");
    std::size_t pos = 0;
    while (!data_seen_) {
      if (pos >= bytes_.size()) fail("header ends before its DATA line");
      const std::size_t eol = bytes_.find('\n', pos);
      const std::size_t line_end = eol == std::string_view::npos ? bytes_.size() : eol;
      const std::string_view line = bytes_.substr(pos, line_end - pos);
      pos = eol == std::string_view::npos ? bytes_.size() : eol + 1;
      ++header_.line_count;
      parse_line(line);
    }
    header_.body_offset = pos;
    finish();
    return header_;
  }

 private:
  [[noreturn]] void fail(const std::string& problem) const { throw InputError(source_, problem); }

  void parse_line(std::string_view line) {
    const std::vector<std::string_view> tokens = split(line);
    if (tokens.empty() || tokens.front().front() == '#') return;
    const std::string_view keyword = tokens.front();
    const std::vector<std::string_view> values(tokens.begin() + 1, tokens.end());
    if (keyword == "VERSION") {
      parse_version(once(version_seen_, keyword, values));
    } else if (keyword == "FIELDS" || keyword == "COLUMNS") {
      names_ = once(fields_seen_, keyword, values);
    } else if (keyword == "SIZE") {
      sizes_ = once(sizes_seen_, keyword, values);
    } else if (keyword == "TYPE") {
      types_ = once(types_seen_, keyword, values);
    } else if (keyword == "COUNT") {
      counts_ = once(counts_seen_, keyword, values);
    } else if (keyword == "WIDTH") {
      header_.width = single_number(once(width_seen_, keyword, values), keyword);
    } else if (keyword == "HEIGHT") {
      header_.height = single_number(once(height_seen_, keyword, values), keyword);
    } else if (keyword == "POINTS") {
      header_.points = single_number(once(points_seen_, keyword, values), keyword);
    } else if (keyword == "VIEWPOINT") {
      check_viewpoint(once(viewpoint_seen_, keyword, values));
    } else if (keyword == "DATA") {
      parse_data(once(data_seen_, keyword, values));
    } else {
      fail("unknown PCD header line starting " + quote(keyword) + " (line " +
           std::to_string(header_.line_count) + ")");
    }
  }

  // Marks a header entry seen, refusing duplicates and empty entries.
  const std::vector<std::string_view>& once(bool& seen, std::string_view keyword,
                                            const std::vector<std::string_view>& values) {
    if (seen) fail("duplicate " + std::string(keyword) + " line in the PCD header");
    if (values.empty()) fail(std::string(keyword) + " line in the PCD header has no value");
    seen = true;
    return values;
  }

  std::uint64_t number(std::string_view token, std::string_view what) const {
    std::uint64_t value = 0;
    const auto [end, ec] = std::from_chars(token.data(), token.data() + token.size(), value);
    if (ec != std::errc() || end != token.data() + token.size()) {
      fail("bad " + std::string(what) + " value " + quote(token) + " in the PCD header");
    }
    return value;
  }

  std::uint64_t single_number(const std::vector<std::string_view>& values,
                              std::string_view keyword) const {
    if (values.size() != 1) fail(std::string(keyword) + " needs one value in the PCD header");
    return number(values.front(), keyword);
  }

  void parse_version(const std::vector<std::string_view>& values) {
    const std::string_view v = values.front();
    if (v == "0.7" || v == ".7") {
      legacy_version_ = false;
    } else if (v == "0.6" || v == ".6" || v == "0.5" || v == ".5") {
      legacy_version_ = true;
    } else {
      fail("unsupported PCD VERSION " + quote(v) + " (expected 0.7, 0.6 or 0.5)");
    }
  }

  void check_viewpoint(const std::vector<std::string_view>& values) const {
    // tx ty tz qw qx qy qz: the acquisition pose, which PCL keeps apart from
    // the points; we validate it but do not apply it.
    bool ok = values.size() == 7;
    for (std::string_view v : values) {
      double d = 0;
      const auto [end, ec] = std::from_chars(v.data(), v.data() + v.size(), d);
      ok = ok && ec == std::errc() && end == v.data() + v.size() && std::isfinite(d);
    }
    if (!ok) fail("VIEWPOINT in the PCD header needs 7 numbers (tx ty tz qw qx qy qz)");
  }

  void parse_data(const std::vector<std::string_view>& values) {
    const std::string_view kind = values.front();
    if (values.size() == 1 && kind == "ascii") {
      header_.encoding = Encoding::kAscii;
    } else if (values.size() == 1 && kind == "binary") {
      header_.encoding = Encoding::kBinary;
    } else if (values.size() == 1 && kind == "binary_compressed") {
      header_.encoding = Encoding::kCompressed;
    } else {
      fail("unknown PCD DATA encoding " + quote(kind) +
           " (expected ascii, binary or binary_compressed)");
    }
  }

  // Cross-checks the entries once DATA ends the header.
  void finish() {
    if (!fields_seen_) fail("PCD header has no FIELDS line");
    if (!sizes_seen_) fail("PCD header has no SIZE line");
    if (!types_seen_) fail("PCD header has no TYPE line");
    if (!points_seen_) fail("PCD header has no POINTS line");
    const std::size_t n = names_.size();
    const auto agree = [&](const std::vector<std::string_view>& v, const char* keyword) {
      if (v.size() != n) {
        fail("PCD header lists " + std::to_string(n) + " FIELDS but " + std::to_string(v.size()) +
             " " + keyword + " values");
      }
    };
    agree(sizes_, "SIZE");
    agree(types_, "TYPE");
    if (counts_seen_) agree(counts_, "COUNT");  // absent COUNT means 1 each
    build_fields();
    check_dimensions();
  }

  void build_fields() {
    std::size_t offset = 0;
    for (std::size_t i = 0; i < names_.size(); ++i) {
      FieldSpec f;
      f.name = std::string(names_[i]);
      f.lower_name = lowercase(names_[i]);
      const std::uint64_t size = number(sizes_[i], "SIZE");
      if (size != 1 && size != 2 && size != 4 && size != 8) {
        fail("field " + quote(f.name) + " has SIZE " + std::to_string(size) +
             " (PCD sizes are 1, 2, 4 or 8)");
      }
      f.size = static_cast<unsigned>(size);
      const std::string_view type = types_[i];
      if (type != "I" && type != "U" && type != "F") {
        fail("field " + quote(f.name) + " has TYPE " + quote(type) + " (expected I, U or F)");
      }
      f.type = type.front();
      if (f.type == 'F' && f.size != 4 && f.size != 8) {
        fail("field " + quote(f.name) + " is TYPE F with SIZE " + std::to_string(size) +
             " (floats are 4 or 8 bytes)");
      }
      const std::uint64_t count = counts_seen_ ? number(counts_[i], "COUNT") : 1;
      if (count == 0 || count > kMaxCount) {
        fail("field " + quote(f.name) + " has COUNT " + std::to_string(count) + " (expected 1 to " +
             std::to_string(kMaxCount) + ")");
      }
      f.count = static_cast<std::size_t>(count);
      f.offset = offset;
      offset += f.bytes();
      header_.fields.push_back(std::move(f));
    }
    header_.point_size = offset;
    if (offset > kMaxPointBytes) {
      fail("PCD point record of " + std::to_string(offset) + " bytes is implausibly large");
    }
  }

  void check_dimensions() {
    if (!width_seen_ && !height_seen_ && legacy_version_) {
      // Files before 0.7 may describe an unorganised cloud by POINTS alone.
      header_.width = header_.points;
      header_.height = 1;
      return;
    }
    if (!width_seen_) fail("PCD header has no WIDTH line");
    if (!height_seen_) fail("PCD header has no HEIGHT line");
    const std::uint64_t w = header_.width;
    const std::uint64_t h = header_.height;
    const bool overflow = w != 0 && h > std::numeric_limits<std::uint64_t>::max() / w;
    if (overflow || w * h != header_.points) {
      fail("PCD header is inconsistent: POINTS " + std::to_string(header_.points) +
           " is not WIDTH " + std::to_string(w) + " x HEIGHT " + std::to_string(h));
    }
  }

  std::string_view bytes_;
  const std::string& source_;
  Header header_;
  std::vector<std::string_view> names_, sizes_, types_, counts_;
  bool legacy_version_ = false;
  bool version_seen_ = false, fields_seen_ = false, sizes_seen_ = false, types_seen_ = false,
       counts_seen_ = false, width_seen_ = false, height_seen_ = false, points_seen_ = false,
       viewpoint_seen_ = false, data_seen_ = false;
};

// ---------------------------------------------------------------- body

// Point records after decoding the body: point-major (ascii, binary) or
// field-major (binary_compressed).
struct Records {
  std::string_view borrowed;  // the file's own body (binary)
  std::string owned;          // decoded body (ascii, binary_compressed)
  bool is_owned = false;
  bool field_major = false;
  // Not a stored view of `owned`: that would dangle when a short string moves.
  std::string_view bytes() const { return is_owned ? std::string_view(owned) : borrowed; }
};

// Where one field's values lie: value i starts at base + i * stride.
struct Column {
  const char* base = nullptr;
  std::size_t stride = 0;
  char type = 0;
  unsigned size = 0;
};

Column column_of(const Header& header, const Records& records, const FieldSpec& f) {
  Column c;
  c.type = f.type;
  c.size = f.size;
  if (records.field_major) {
    c.base = records.bytes().data() + f.offset * header.points;
    c.stride = f.bytes();
  } else {
    c.base = records.bytes().data() + f.offset;
    c.stride = header.point_size;
  }
  return c;
}

template <typename T, typename Fn>
void visit_typed(const Column& c, std::size_t n, Fn& fn) {
  const char* p = c.base;
  for (std::size_t i = 0; i < n; ++i, p += c.stride) {
    T value;
    std::memcpy(&value, p, sizeof(T));
    fn(i, value);
  }
}

// Calls fn(index, value) for every point with the column's native type; the
// type switch happens once per column, not per value.
template <typename Fn>
void for_each_value(const Column& c, std::size_t n, Fn&& fn) {
  switch (c.type == 'F' ? 100 + c.size : (c.type == 'I' ? 10 : 20) + c.size) {
    case 104:
      visit_typed<float>(c, n, fn);
      break;
    case 108:
      visit_typed<double>(c, n, fn);
      break;
    case 11:
      visit_typed<std::int8_t>(c, n, fn);
      break;
    case 12:
      visit_typed<std::int16_t>(c, n, fn);
      break;
    case 14:
      visit_typed<std::int32_t>(c, n, fn);
      break;
    case 18:
      visit_typed<std::int64_t>(c, n, fn);
      break;
    case 21:
      visit_typed<std::uint8_t>(c, n, fn);
      break;
    case 22:
      visit_typed<std::uint16_t>(c, n, fn);
      break;
    case 24:
      visit_typed<std::uint32_t>(c, n, fn);
      break;
    case 28:
      visit_typed<std::uint64_t>(c, n, fn);
      break;
    default:
      break;  // the header parser admits no other combination
  }
}

std::string promised(const Header& header) {
  return "header promises " + std::to_string(header.points) + " points";
}

void require_body(std::string_view body, const Header& header, const std::string& source) {
  if (body.empty()) {
    throw InputError(source, "no data after the PCD header (" + promised(header) + ")");
  }
}

Records binary_records(std::string_view body, const Header& header, const std::string& source) {
  require_body(body, header, source);
  const std::uint64_t held = body.size() / header.point_size;
  if (held < header.points) {
    throw InputError(source, "truncated: " + promised(header) + ", body holds " +
                                 std::to_string(held) + " (" + std::to_string(body.size()) +
                                 " bytes of " + std::to_string(header.point_size) +
                                 "-byte points)");
  }
  Records r;
  r.borrowed = body.substr(0, header.points * header.point_size);
  return r;
}

Records compressed_records(std::string_view body, const Header& header, const std::string& source) {
  require_body(body, header, source);
  ByteReader reader(body, source);
  const auto compressed_size = reader.read_le<std::uint32_t>("binary_compressed size prefix");
  const auto unpacked_size = reader.read_le<std::uint32_t>("binary_compressed size prefix");
  // Both sizes are checked against what the header and body allow before
  // anything is allocated.
  const bool fits = header.points <= std::numeric_limits<std::uint32_t>::max() / header.point_size;
  if (!fits || unpacked_size != header.points * header.point_size) {
    throw InputError(source, "binary_compressed body unpacks to " + std::to_string(unpacked_size) +
                                 " bytes but the " + promised(header) + " of " +
                                 std::to_string(header.point_size) + " bytes");
  }
  // A few MB of LZF can promise gigabytes: the cap holds before inflating.
  check_point_count(header.points, source);
  if (compressed_size > reader.remaining()) {
    throw InputError(source, "truncated: binary_compressed data is " +
                                 std::to_string(compressed_size) + " bytes, body holds " +
                                 std::to_string(reader.remaining()));
  }
  Records r;
  r.owned = lzf::decompress(reader.read_bytes(compressed_size, "LZF data"), unpacked_size, source);
  r.is_owned = true;
  r.field_major = true;
  return r;
}

// Parses ascii values into point-major binary records so one decoder serves
// every encoding.
class AsciiParser {
 public:
  AsciiParser(const Header& header, const std::string& source) : header_(header), source_(source) {
    for (const FieldSpec& f : header.fields) values_per_point_ += f.count;
  }

  Records parse(std::string_view body) {
    require_body(body, header_, source_);
    // Every value takes at least two characters (digit and separator), which
    // bounds the records a lying header can make us allocate.
    if (values_per_point_ > body.size() / 2 + 1) {
      throw InputError(source_, "truncated: " + promised(header_) + ", body holds 0");
    }
    Records r;
    const std::uint64_t plausible = body.size() / (2 * values_per_point_) + 1;
    r.owned.reserve(std::min<std::uint64_t>(header_.points, plausible) * header_.point_size);
    std::uint64_t parsed = 0;
    std::size_t line_number = header_.line_count;
    std::size_t pos = 0;
    while (pos < body.size()) {
      const std::size_t eol = std::min(body.find('\n', pos), body.size());
      std::string_view line = body.substr(pos, eol - pos);
      pos = eol + 1;
      ++line_number;
      if (is_blank_line(line)) continue;
      if (parsed == header_.points) {
        fail(line_number, "more points than the " + promised(header_));
      }
      parse_point(line, line_number, r.owned);
      ++parsed;
    }
    if (parsed < header_.points) {
      throw InputError(
          source_, "truncated: " + promised(header_) + ", body holds " + std::to_string(parsed));
    }
    r.is_owned = true;
    return r;
  }

 private:
  [[noreturn]] void fail(std::size_t line, const std::string& problem) const {
    throw InputError(source_, "line " + std::to_string(line) + ": " + problem);
  }

  static bool is_blank_line(std::string_view line) {
    return std::all_of(line.begin(), line.end(), is_blank);
  }

  void parse_point(std::string_view line, std::size_t line_number, std::string& out) {
    const std::size_t start = out.size();
    out.resize(start + header_.point_size);
    std::size_t values = 0;
    for (const FieldSpec& f : header_.fields) {
      for (std::size_t k = 0; k < f.count; ++k) {
        const std::string_view token = next_token(line);
        if (token.empty()) break;
        ++values;
        if (!store(token, f, out.data() + start + f.offset + k * f.size)) {
          fail(line_number, "bad value " + quote(token) + " for field " + quote(f.name) + " (" +
                                f.type + " " + std::to_string(f.size) + ")");
        }
      }
    }
    while (!next_token(line).empty()) ++values;
    if (values != values_per_point_) {
      fail(line_number, std::to_string(values) + " values, the PCD header declares " +
                            std::to_string(values_per_point_) + " per point");
    }
  }

  template <typename T>
  static bool parse_number(std::string_view token, T& value) {
    if (token.size() > 1 && token.front() == '+') token.remove_prefix(1);
    const auto [end, ec] = std::from_chars(token.data(), token.data() + token.size(), value);
    return ec == std::errc() && end == token.data() + token.size();
  }

  template <typename T>
  static bool store_integer(std::string_view token, char* dst) {
    using Wide = std::conditional_t<std::is_signed_v<T>, std::int64_t, std::uint64_t>;
    Wide wide = 0;
    if (!parse_number(token, wide)) return false;
    if (wide < std::numeric_limits<T>::min() || wide > std::numeric_limits<T>::max()) return false;
    const T value = static_cast<T>(wide);
    std::memcpy(dst, &value, sizeof(T));
    return true;
  }

  static bool store_float(std::string_view token, char* dst) {
    float value = 0;
    if (!parse_number(token, value)) {
      // from_chars refuses values beyond float range; read them as double
      // and round (tiny ones to zero, huge ones to infinity).
      double wide = 0;
      if (!parse_number(token, wide)) return false;
      value = to_float(wide);
    }
    std::memcpy(dst, &value, sizeof(float));
    return true;
  }

  static bool store(std::string_view token, const FieldSpec& f, char* dst) {
    const bool packed_colour = f.lower_name == "rgb" || f.lower_name == "rgba";
    if (f.type == 'F' && f.size == 4 && packed_colour &&
        std::all_of(token.begin(), token.end(), [](char c) { return c >= '0' && c <= '9'; })) {
      // PCL prints a float rgb as its uint32 bit pattern in ascii.
      return store_integer<std::uint32_t>(token, dst);
    }
    if (f.type == 'F') {
      if (f.size == 4) return store_float(token, dst);
      double value = 0;
      if (!parse_number(token, value)) return false;
      std::memcpy(dst, &value, sizeof(double));
      return true;
    }
    if (f.type == 'I') {
      switch (f.size) {
        case 1:
          return store_integer<std::int8_t>(token, dst);
        case 2:
          return store_integer<std::int16_t>(token, dst);
        case 4:
          return store_integer<std::int32_t>(token, dst);
        default:
          return store_integer<std::int64_t>(token, dst);
      }
    }
    switch (f.size) {
      case 1:
        return store_integer<std::uint8_t>(token, dst);
      case 2:
        return store_integer<std::uint16_t>(token, dst);
      case 4:
        return store_integer<std::uint32_t>(token, dst);
      default:
        return store_integer<std::uint64_t>(token, dst);
    }
  }

  const Header& header_;
  const std::string& source_;
  std::size_t values_per_point_ = 0;
};

// ---------------------------------------------------------------- mapping

// First single-valued field whose name is one of `names` (in that order).
const FieldSpec* find_field(const Header& header, std::initializer_list<const char*> names) {
  for (const char* name : names) {
    for (const FieldSpec& f : header.fields) {
      if (f.count == 1 && f.lower_name == name) return &f;
    }
  }
  return nullptr;
}

const FieldSpec& coordinate_field(const Header& header, const char* name,
                                  const std::string& source) {
  const FieldSpec* f = find_field(header, {name});
  if (f) return *f;
  for (const FieldSpec& g : header.fields) {
    if (g.lower_name == name) {
      throw InputError(source, std::string("field '") + name + "' has COUNT " +
                                   std::to_string(g.count) + "; x y z must be single values");
    }
  }
  throw InputError(source, std::string("PCD has no '") + name + "' field (x y z are required)");
}

template <typename T>
std::uint16_t to_u16(T v) {
  constexpr std::uint16_t kMax = std::numeric_limits<std::uint16_t>::max();
  if constexpr (std::is_floating_point_v<T>) {
    if (!(v > 0)) return 0;  // also NaN
    if (v >= kMax) return kMax;
    return static_cast<std::uint16_t>(v + T(0.5));
  } else {
    if constexpr (std::is_signed_v<T>) {
      if (v < 0) return 0;
    }
    return v > kMax ? kMax : static_cast<std::uint16_t>(v);
  }
}

// Positions given as doubles (or integers): an origin at the rounded centre
// of the data keeps the float offsets precise for georeferenced clouds.
Vec3d choose_origin(const std::array<std::vector<double>, 3>& axes, std::size_t n) {
  Vec3d lo = Vec3d::Constant(std::numeric_limits<double>::infinity());
  Vec3d hi = -lo;
  for (std::size_t i = 0; i < n; ++i) {
    const Vec3d p(axes[0][i], axes[1][i], axes[2][i]);
    if (!p.allFinite()) continue;
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  if (!lo.allFinite()) return Vec3d::Zero();
  if (lo.cwiseAbs().maxCoeff() <= kFloatSafeOrigin &&
      hi.cwiseAbs().maxCoeff() <= kFloatSafeOrigin) {
    return Vec3d::Zero();
  }
  return (lo * 0.5 + hi * 0.5).array().round().matrix();
}

void read_positions(const std::array<Column, 3>& columns, std::size_t n, PointCloud& cloud) {
  cloud.xyz.resize(n);
  const bool all_float = std::all_of(columns.begin(), columns.end(),
                                     [](const Column& c) { return c.type == 'F' && c.size == 4; });
  if (all_float) {
    for (int axis = 0; axis < 3; ++axis) {
      for_each_value(columns[axis], n,
                     [&](std::size_t i, auto v) { cloud.xyz[i][axis] = static_cast<float>(v); });
    }
    return;
  }
  std::array<std::vector<double>, 3> axes;
  for (int axis = 0; axis < 3; ++axis) {
    axes[axis].resize(n);
    for_each_value(columns[axis], n,
                   [&](std::size_t i, auto v) { axes[axis][i] = static_cast<double>(v); });
  }
  cloud.origin = choose_origin(axes, n);
  for (std::size_t i = 0; i < n; ++i) {
    for (int axis = 0; axis < 3; ++axis) {
      cloud.xyz[i][axis] = to_float(axes[axis][i] - cloud.origin[axis]);
    }
  }
}

// Flags points to drop; throws for a non-finite one unless dropping is allowed.
std::vector<bool> finite_mask(const PointCloud& cloud, bool drop, const std::string& source,
                              std::size_t& dropped) {
  std::vector<bool> keep(cloud.size(), true);
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const Vec3f& p = cloud.xyz[i];
    if (is_finite_point(p.x(), p.y(), p.z())) continue;
    if (!drop) {
      throw InputError(source, "point " + std::to_string(i) +
                                   " has a NaN or infinite coordinate (only organised PCDs, "
                                   "HEIGHT > 1, may mark missing returns that way)");
    }
    keep[i] = false;
    ++dropped;
  }
  return keep;
}

std::array<std::uint16_t, 3> unpack_colour(std::uint32_t packed) {
  const auto channel = [&](int shift) {
    return static_cast<std::uint16_t>(((packed >> shift) & 0xffu) * 257u);
  };
  return {channel(16), channel(8), channel(0)};
}

void read_optional_fields(const Header& header, const Records& records, std::size_t n,
                          PointCloud& cloud) {
  const auto column = [&](const FieldSpec* f) { return column_of(header, records, *f); };
  if (const FieldSpec* f = find_field(header, {"intensity", "i", "reflectance"})) {
    cloud.enable(kIntensity);
    for_each_value(column(f), n, [&](std::size_t i, auto v) {
      const float value = to_float(static_cast<double>(v));
      cloud.intensity[i] = std::isfinite(value) ? value : 0.0f;
    });
  }
  if (const FieldSpec* f = find_field(header, {"ring"})) {
    cloud.enable(kRing);
    for_each_value(column(f), n, [&](std::size_t i, auto v) { cloud.ring[i] = to_u16(v); });
  }
  if (const FieldSpec* f = find_field(header, {"time", "t", "timestamp"})) {
    cloud.enable(kTime);
    for_each_value(column(f), n, [&](std::size_t i, auto v) {
      if constexpr (std::is_integral_v<decltype(v)>) {
        cloud.time[i] = static_cast<double>(v) * 1e-9;  // integer times count nanoseconds
      } else {
        cloud.time[i] = std::isfinite(v) ? static_cast<double>(v) : 0.0;
      }
    });
  }
  const FieldSpec* colour = find_field(header, {"rgb", "rgba"});
  if (colour && colour->size == 4) {
    cloud.enable(kRgb);
    const Column c = column(colour);
    for (std::size_t i = 0; i < n; ++i) {
      std::uint32_t packed;  // the bits matter, whether stored as F or U
      std::memcpy(&packed, c.base + i * c.stride, sizeof(packed));
      cloud.rgb[i] = unpack_colour(packed);
    }
  }
  if (const FieldSpec* f = find_field(header, {"label", "classification"})) {
    cloud.enable(kLabel);
    for_each_value(column(f), n, [&](std::size_t i, auto v) { cloud.label[i] = to_u16(v); });
  }
  if (const FieldSpec* f = find_field(header, {"instance", "object"})) {
    cloud.enable(kInstance);
    for_each_value(column(f), n, [&](std::size_t i, auto v) { cloud.instance[i] = to_u16(v); });
  }
}

// ---------------------------------------------------------------- writer

enum class Source { kX, kY, kZ, kIntensity, kRing, kTime, kRgba, kLabel, kInstance };

struct OutField {
  const char* name;
  unsigned size;
  char type;
  Source source;
};

Encoding parse_encoding(std::string_view encoding) {
  if (encoding.empty() || encoding == "binary") return Encoding::kBinary;
  if (encoding == "ascii") return Encoding::kAscii;
  if (encoding == "binary_compressed") return Encoding::kCompressed;
  throw InputError("", "unknown PCD encoding " + quote(encoding) +
                           " (expected ascii, binary or binary_compressed)");
}

std::vector<OutField> output_fields(const PointCloud& cloud, bool double_positions) {
  const unsigned position_size = double_positions ? 8 : 4;
  std::vector<OutField> out = {{"x", position_size, 'F', Source::kX},
                               {"y", position_size, 'F', Source::kY},
                               {"z", position_size, 'F', Source::kZ}};
  if (cloud.has_intensity()) out.push_back({"intensity", 4, 'F', Source::kIntensity});
  if (cloud.has_ring()) out.push_back({"ring", 2, 'U', Source::kRing});
  if (cloud.has_time()) out.push_back({"time", 8, 'F', Source::kTime});
  if (cloud.has_rgb()) out.push_back({"rgba", 4, 'U', Source::kRgba});
  // uint32, as PCL's PointXYZL label.
  if (cloud.has_label()) out.push_back({"label", 4, 'U', Source::kLabel});
  if (cloud.has_instance()) out.push_back({"instance", 2, 'U', Source::kInstance});
  return out;
}

std::uint32_t pack_colour(const std::array<std::uint16_t, 3>& rgb) {
  const auto to8 = [](std::uint16_t v) { return (std::uint32_t{v} * 255u + 32767u) / 65535u; };
  return 0xff000000u | to8(rgb[0]) << 16 | to8(rgb[1]) << 8 | to8(rgb[2]);
}

// One value of one field, as the double, float or integer it is written as.
struct Value {
  double real = 0;
  std::uint32_t integer = 0;
};

Value value_of(const PointCloud& cloud, const OutField& f, std::size_t i) {
  Value v;
  switch (f.source) {
    case Source::kX:
      v.real = cloud.origin.x() + double{cloud.xyz[i].x()};
      break;
    case Source::kY:
      v.real = cloud.origin.y() + double{cloud.xyz[i].y()};
      break;
    case Source::kZ:
      v.real = cloud.origin.z() + double{cloud.xyz[i].z()};
      break;
    case Source::kIntensity:
      v.real = cloud.intensity[i];
      break;
    case Source::kTime:
      v.real = cloud.time[i];
      break;
    case Source::kRing:
      v.integer = cloud.ring[i];
      break;
    case Source::kRgba:
      v.integer = pack_colour(cloud.rgb[i]);
      break;
    case Source::kLabel:
      v.integer = cloud.label[i];
      break;
    case Source::kInstance:
      v.integer = cloud.instance[i];
      break;
  }
  return v;
}

void put_binary(const PointCloud& cloud, const OutField& f, std::size_t i, char* dst) {
  const Value v = value_of(cloud, f, i);
  if (f.type == 'F' && f.size == 8) {
    std::memcpy(dst, &v.real, 8);
  } else if (f.type == 'F') {
    const float real = to_float(v.real);
    std::memcpy(dst, &real, 4);
  } else if (f.size == 2) {
    const auto narrow = static_cast<std::uint16_t>(v.integer);
    std::memcpy(dst, &narrow, 2);
  } else {
    std::memcpy(dst, &v.integer, 4);
  }
}

void append_ascii(const PointCloud& cloud, const OutField& f, std::size_t i, std::string& line) {
  const Value v = value_of(cloud, f, i);
  char buffer[64];
  std::to_chars_result r{};
  // Shortest text that reads back to the same float/double.
  if (f.type == 'F' && f.size == 8) {
    r = std::to_chars(buffer, buffer + sizeof(buffer), v.real);
  } else if (f.type == 'F') {
    r = std::to_chars(buffer, buffer + sizeof(buffer), to_float(v.real));
  } else {
    r = std::to_chars(buffer, buffer + sizeof(buffer), v.integer);
  }
  line.append(buffer, r.ptr);
}

void write_header(std::ostream& out, const std::vector<OutField>& fields, std::size_t n,
                  Encoding encoding) {
  std::string names, sizes, types, counts;
  for (const OutField& f : fields) {
    names.append(" ").append(f.name);
    sizes.append(" ").append(std::to_string(f.size));
    types.append(" ").push_back(f.type);
    counts.append(" 1");
  }
  const char* data = encoding == Encoding::kAscii    ? "ascii"
                     : encoding == Encoding::kBinary ? "binary"
                                                     : "binary_compressed";
  out << "# .PCD v0.7 - Point Cloud Data file format\n"
      << "VERSION 0.7\n"
      << "FIELDS" << names << "\nSIZE" << sizes << "\nTYPE" << types << "\nCOUNT" << counts
      << "\nWIDTH " << n << "\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS " << n << "\nDATA " << data
      << "\n";
}

void write_ascii_body(std::ostream& out, const PointCloud& cloud,
                      const std::vector<OutField>& fields) {
  std::string text;
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    for (std::size_t k = 0; k < fields.size(); ++k) {
      if (k > 0) text.push_back(' ');
      append_ascii(cloud, fields[k], i, text);
    }
    text.push_back('\n');
    if (text.size() > (1u << 20)) {
      out.write(text.data(), static_cast<std::streamsize>(text.size()));
      text.clear();
    }
  }
  out.write(text.data(), static_cast<std::streamsize>(text.size()));
}

// Point-major records (binary) or field-major blocks (binary_compressed).
std::string pack_records(const PointCloud& cloud, const std::vector<OutField>& fields,
                         bool field_major) {
  std::size_t point_size = 0;
  for (const OutField& f : fields) point_size += f.size;
  const std::size_t n = cloud.size();
  std::string bytes(n * point_size, '\0');
  std::size_t offset = 0;
  for (const OutField& f : fields) {
    const std::size_t stride = field_major ? f.size : point_size;
    char* base = bytes.data() + (field_major ? offset * n : offset);
    for (std::size_t i = 0; i < n; ++i) put_binary(cloud, f, i, base + i * stride);
    offset += f.size;
  }
  return bytes;
}

void write_compressed_body(std::ostream& out, const std::string& records) {
  if (records.size() > std::numeric_limits<std::uint32_t>::max()) {
    throw InputError("",
                     "cloud too large for PCD binary_compressed (over 4 GiB of points); "
                     "use binary");
  }
  const std::string packed = lzf::compress(records);
  const auto sizes = std::array<std::uint32_t, 2>{static_cast<std::uint32_t>(packed.size()),
                                                  static_cast<std::uint32_t>(records.size())};
  out.write(reinterpret_cast<const char*>(sizes.data()), sizeof(sizes));
  out.write(packed.data(), static_cast<std::streamsize>(packed.size()));
}

}  // namespace

ReadResult decode_pcd(std::string_view bytes, const std::string& source,
                      const ReadOptions& options) {
  const Header header = HeaderParser(bytes, source).parse();
  const std::string_view body = bytes.substr(header.body_offset);
  const std::array<const FieldSpec*, 3> xyz = {&coordinate_field(header, "x", source),
                                               &coordinate_field(header, "y", source),
                                               &coordinate_field(header, "z", source)};
  ReadResult result;
  PointCloud& cloud = result.cloud;
  cloud.meta.source_format = "pcd";
  if (header.points == 0) return result;

  Records records;
  switch (header.encoding) {
    case Encoding::kBinary:
      records = binary_records(body, header, source);
      break;
    case Encoding::kCompressed:
      records = compressed_records(body, header, source);
      break;
    case Encoding::kAscii:
      records = AsciiParser(header, source).parse(body);
      break;
  }
  const auto n = static_cast<std::size_t>(header.points);
  check_point_count(n, source);
  read_positions({column_of(header, records, *xyz[0]), column_of(header, records, *xyz[1]),
                  column_of(header, records, *xyz[2])},
                 n, cloud);
  // PCL marks "no return" in organised clouds with NaN; elsewhere it is damage.
  const bool drop = options.drop_invalid || header.height > 1;
  const std::vector<bool> keep = finite_mask(cloud, drop, source, result.dropped_invalid);
  read_optional_fields(header, records, n, cloud);
  if (result.dropped_invalid > 0) cloud.keep_if(keep);
  return result;
}

void encode_pcd(std::ostream& out, const PointCloud& cloud, std::string_view encoding) {
  const Encoding kind = parse_encoding(encoding);
  const bool double_positions = cloud.origin.cwiseAbs().maxCoeff() > kFloatSafeOrigin;
  const std::vector<OutField> fields = output_fields(cloud, double_positions);
  write_header(out, fields, cloud.size(), kind);
  switch (kind) {
    case Encoding::kAscii:
      write_ascii_body(out, cloud, fields);
      break;
    case Encoding::kBinary: {
      const std::string records = pack_records(cloud, fields, false);
      out.write(records.data(), static_cast<std::streamsize>(records.size()));
      break;
    }
    case Encoding::kCompressed:
      write_compressed_body(out, pack_records(cloud, fields, true));
      break;
  }
}

}  // namespace waymark::io
