#include "common/input_file.hpp"

#include <cerrno>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <system_error>

#include "common/error.hpp"

namespace waymark {

namespace {

std::uint64_t positive_from_env(const char* name, std::uint64_t fallback, std::uint64_t unit) {
  const char* text = std::getenv(name);
  if (text == nullptr || *text == '\0') return fallback;
  char* end = nullptr;
  errno = 0;
  const unsigned long long v = std::strtoull(text, &end, 10);
  if (errno != 0 || *end != '\0' || v == 0 || v > UINT64_MAX / unit) return fallback;
  return v * unit;
}

std::string describe_kind(std::filesystem::file_type type) {
  switch (type) {
    case std::filesystem::file_type::directory:
      return "is a directory, not a file";
    case std::filesystem::file_type::fifo:
      return "is a FIFO (named pipe), not a regular file; write it to a file first";
    case std::filesystem::file_type::character:
    case std::filesystem::file_type::block:
      return "is a device, not a regular file";
    case std::filesystem::file_type::socket:
      return "is a socket, not a regular file";
    default:
      return "is not a regular file";
  }
}

std::string mib(std::uint64_t bytes) {
  return std::to_string(bytes >> 20) + " MiB";
}

}  // namespace

const InputLimits& input_limits() {
  static const InputLimits limits = [] {
    InputLimits l;
    l.max_file_bytes = positive_from_env("WAYMARK_MAX_FILE_MB", l.max_file_bytes, 1u << 20);
    l.max_points = positive_from_env("WAYMARK_MAX_POINTS", l.max_points, 1);
    return l;
  }();
  return limits;
}

void check_input_file(const std::string& path, std::uint64_t max_bytes) {
  std::error_code ec;
  const auto status = std::filesystem::status(path, ec);
  if (status.type() == std::filesystem::file_type::not_found) {
    throw InputError(path, "no such file");
  }
  if (ec) throw InputError(path, "cannot access: " + ec.message());
  if (status.type() != std::filesystem::file_type::regular) {
    throw InputError(path, describe_kind(status.type()));
  }
  const std::uint64_t size = std::filesystem::file_size(path, ec);
  if (ec) throw InputError(path, "cannot read the file's size: " + ec.message());
  if (size > max_bytes) {
    throw InputError(path, "file is " + mib(size) + ", over the limit of " + mib(max_bytes) +
                               " (raise it with WAYMARK_MAX_FILE_MB)");
  }
}

std::string read_input_file(const std::string& path, std::uint64_t max_bytes) {
  check_input_file(path, max_bytes);
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path, "cannot open file for reading (permissions?)");
  std::ostringstream buffer;
  buffer << in.rdbuf();
  if (in.bad()) throw InputError(path, "read error");
  return std::move(buffer).str();
}

void check_point_count(std::uint64_t count, const std::string& source, std::uint64_t max_points) {
  if (count > max_points) {
    throw InputError(source, "declares " + std::to_string(count) + " points, over the limit of " +
                                 std::to_string(max_points) +
                                 " points per cloud (raise it with WAYMARK_MAX_POINTS)");
  }
}

}  // namespace waymark
