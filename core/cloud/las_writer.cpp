// A streaming LAS 1.2 / 1.4 writer (point formats 0-3, 6-8, a WKT CRS and
// extra bytes) and encode_las on it. Byte layouts are those of the ASPRS LAS
// 1.4 R15 specification (las_layout.hpp).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <ostream>
#include <stdexcept>

#include "cloud/formats.hpp"
#include "cloud/las.hpp"
#include "cloud/las_layout.hpp"

namespace waymark::io {

namespace {

using namespace las_detail;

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
  // Opened by path: written as `partial`, renamed to `path` by finish(), so
  // a failed export never leaves a valid-looking file at `path`.
  std::string path;
  std::string partial;
  bool in_place = false;  // renamed to `path`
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

LasWriter::~LasWriter() {
  if (state_ && state_->file && !state_->in_place) {
    state_->file.reset();
    std::error_code ignored;
    std::filesystem::remove(state_->partial, ignored);
  }
}

void LasWriter::open(const std::string& path, const LasWriterOptions& options) {
  const std::string partial = path + ".partial";
  auto file = std::make_unique<std::ofstream>(partial, std::ios::binary | std::ios::trunc);
  if (!*file) throw InputError(path, "cannot open file for writing");
  try {
    open(*file, options, path);
  } catch (...) {
    file.reset();
    std::error_code ignored;
    std::filesystem::remove(partial, ignored);
    throw;
  }
  state_->file = std::move(file);
  state_->path = path;
  state_->partial = partial;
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
    std::error_code ec;
    if (*s.file) std::filesystem::rename(s.partial, s.path, ec);
    if (!*s.file || ec) s.fail("closing the file failed");
    s.in_place = true;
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
