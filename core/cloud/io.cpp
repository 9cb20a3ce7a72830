#include "cloud/io.hpp"

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <fstream>
#include <optional>

#include "cloud/formats.hpp"
#include "common/enum_names.hpp"
#include "common/error.hpp"
#include "common/input_file.hpp"

namespace waymark::io {

namespace {

std::string lower_extension(std::string_view path) {
  const auto slash = path.find_last_of('/');
  const auto dot = path.find_last_of('.');
  if (dot == std::string_view::npos || (slash != std::string_view::npos && dot < slash)) return {};
  std::string ext(path.substr(dot + 1));
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return ext;
}

Format resolve(Format requested, const std::string& path) {
  const Format f = requested != Format::kUnknown ? requested : format_from_path(path);
  if (f == Format::kUnknown) {
    const std::string ext = lower_extension(path);
    throw InputError(
        path, ext.empty() ? "no file extension: cannot tell the cloud format "
                            "(expected .bin, .pcd, .ply, .las)"
                          : "unknown extension '." + ext + "' (supported: .bin, .pcd, .ply, .las)");
  }
  if (f == Format::kLaz) {
    throw InputError(path,
                     "LAZ (compressed LAS) is not supported yet; decompress it to .las first");
  }
  return f;
}

}  // namespace

namespace {

constexpr EnumNames<Format, 6> kFormatNames{{{{Format::kKittiBin, "kitti"},
                                              {Format::kNcltBin, "nclt"},
                                              {Format::kPcd, "pcd"},
                                              {Format::kPly, "ply"},
                                              {Format::kLas, "las"},
                                              {Format::kLaz, "laz"}}}};

}  // namespace

const char* format_name(Format f) {
  return kFormatNames.to_name(f, "unknown").data();
}

Format format_from_path(std::string_view path) {
  const std::string ext = lower_extension(path);
  if (ext == "bin") return Format::kKittiBin;
  if (ext == "pcd") return Format::kPcd;
  if (ext == "ply") return Format::kPly;
  if (ext == "las") return Format::kLas;
  if (ext == "laz") return Format::kLaz;
  return Format::kUnknown;
}

Format format_from_name(std::string_view name) {
  const std::optional<Format> f = kFormatNames.from_name(name);
  // .laz is only recognised to be refused with a clear message, never chosen.
  return f && *f != Format::kLaz ? *f : Format::kUnknown;
}

std::string read_file_bytes(const std::string& path) {
  return read_input_file(path);
}

ReadResult decode_cloud(std::string_view bytes, Format format, const std::string& source,
                        const ReadOptions& options) {
  switch (format) {
    case Format::kKittiBin:
      return decode_kitti_bin(bytes, source, options);
    case Format::kNcltBin:
      return decode_nclt_bin(bytes, source, options);
    case Format::kPcd:
      return decode_pcd(bytes, source, options);
    case Format::kPly:
      return decode_ply(bytes, source, options);
    case Format::kLas:
      return decode_las(bytes, source, options);
    case Format::kLaz:
      throw InputError(source,
                       "LAZ (compressed LAS) is not supported yet; decompress it to .las first");
    case Format::kUnknown:
      break;
  }
  throw InputError(source, "unknown point cloud format");
}

ReadResult read_cloud(const std::string& path, const ReadOptions& options) {
  check_input_file(path);  // a FIFO or device is named as such, whatever its extension
  const Format format = resolve(options.format, path);
  const std::string bytes = read_file_bytes(path);
  ReadResult result = decode_cloud(bytes, format, path, options);
  result.cloud.check_consistent();
  return result;
}

namespace {

void encode_as(std::ostream& out, Format format, const PointCloud& cloud,
               const WriteOptions& options, const std::string& path) {
  switch (format) {
    case Format::kKittiBin:
      encode_kitti_bin(out, cloud);
      return;
    case Format::kPcd:
      encode_pcd(out, cloud, options.encoding);
      return;
    case Format::kPly:
      encode_ply(out, cloud, options.encoding);
      return;
    case Format::kLas:
      encode_las(out, cloud, options);
      return;
    default:
      throw InputError(path, std::string("writing ") + format_name(format) + " is not supported");
  }
}

}  // namespace

void write_cloud(const std::string& path, const PointCloud& cloud, const WriteOptions& options) {
  const Format format = resolve(options.format, path);
  cloud.check_consistent();
  // Written under a temporary name and renamed on success, so a failed write
  // never leaves a valid-looking partial file at `path`.
  const std::string partial = path + ".partial";
  try {
    {
      std::ofstream out(partial, std::ios::binary | std::ios::trunc);
      if (!out) throw InputError(path, "cannot open file for writing");
      encode_as(out, format, cloud, options, path);
      out.flush();
      if (!out) throw InputError(path, "write failed (disk full or I/O error)");
    }
    std::error_code ec;
    std::filesystem::rename(partial, path, ec);
    if (ec) throw InputError(path, "cannot move the written file into place: " + ec.message());
  } catch (...) {
    std::error_code ignored;
    std::filesystem::remove(partial, ignored);
    throw;
  }
}

}  // namespace waymark::io
