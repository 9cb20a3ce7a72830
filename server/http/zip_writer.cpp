#include "http/zip_writer.hpp"

#include <zlib.h>

#include <cstdint>
#include <fstream>
#include <limits>
#include <stdexcept>

namespace waymark::server::http {

namespace {

constexpr std::uint32_t kLocalHeader = 0x04034b50;
constexpr std::uint32_t kCentralHeader = 0x02014b50;
constexpr std::uint32_t kEndOfCentral = 0x06054b50;
constexpr std::uint16_t kVersion = 20;  // 2.0: what a stored entry needs
constexpr std::uint16_t kUtf8Names = 1 << 11;
constexpr std::uint16_t kDate1980 = 0x21;  // 1980-01-01: exports carry no file times
constexpr std::uint64_t kMaxZip32 = std::numeric_limits<std::uint32_t>::max();

template <typename T>
void put(std::string& out, T value) {
  for (std::size_t i = 0; i < sizeof(T); ++i) {
    out.push_back(static_cast<char>((static_cast<std::uint64_t>(value) >> (8 * i)) & 0xFF));
  }
}

struct Entry {
  std::string name;
  std::uint32_t crc = 0;
  std::uint32_t size = 0;
  std::uint32_t offset = 0;
};

// The fields local and central headers share, from "version needed" on.
void common_fields(std::string& out, const Entry& e) {
  put<std::uint16_t>(out, kVersion);
  put<std::uint16_t>(out, kUtf8Names);
  put<std::uint16_t>(out, 0);  // stored
  put<std::uint16_t>(out, 0);  // time
  put<std::uint16_t>(out, kDate1980);
  put<std::uint32_t>(out, e.crc);
  put<std::uint32_t>(out, e.size);  // compressed = uncompressed when stored
  put<std::uint32_t>(out, e.size);
  put<std::uint16_t>(out, static_cast<std::uint16_t>(e.name.size()));
  put<std::uint16_t>(out, 0);  // extra field length
}

std::string read_all(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path.string() + ": cannot read it for the zip");
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

}  // namespace

void write_zip(const std::filesystem::path& root, const std::vector<std::string>& files,
               const std::filesystem::path& out) {
  if (files.size() > std::numeric_limits<std::uint16_t>::max()) {
    throw std::runtime_error("an export of " + std::to_string(files.size()) +
                             " files does not fit a zip without ZIP64");
  }
  std::ofstream zip(out, std::ios::binary | std::ios::trunc);
  if (!zip) throw std::runtime_error(out.string() + ": cannot create the zip");
  std::vector<Entry> entries;
  std::uint64_t written = 0;
  for (const std::string& name : files) {
    // One file at a time in memory: export tiles are small.
    const std::string data = read_all(root / name);
    if (written + data.size() + name.size() + 30 > kMaxZip32) {
      throw std::runtime_error("the export exceeds 4 GiB, more than a zip without ZIP64 holds");
    }
    Entry e{name,
            static_cast<std::uint32_t>(crc32(0L, reinterpret_cast<const Bytef*>(data.data()),
                                             static_cast<uInt>(data.size()))),
            static_cast<std::uint32_t>(data.size()), static_cast<std::uint32_t>(written)};
    std::string header;
    put<std::uint32_t>(header, kLocalHeader);
    common_fields(header, e);
    header += name;
    zip.write(header.data(), static_cast<std::streamsize>(header.size()));
    zip.write(data.data(), static_cast<std::streamsize>(data.size()));
    written += header.size() + data.size();
    entries.push_back(std::move(e));
  }
  std::string central;
  for (const Entry& e : entries) {
    put<std::uint32_t>(central, kCentralHeader);
    put<std::uint16_t>(central, kVersion);  // made by
    common_fields(central, e);
    put<std::uint16_t>(central, 0);  // comment length
    put<std::uint16_t>(central, 0);  // disk
    put<std::uint16_t>(central, 0);  // internal attributes
    put<std::uint32_t>(central, 0);  // external attributes
    put<std::uint32_t>(central, e.offset);
    central += e.name;
  }
  if (written + central.size() > kMaxZip32) {
    throw std::runtime_error("the export exceeds 4 GiB, more than a zip without ZIP64 holds");
  }
  const auto directory_bytes = static_cast<std::uint32_t>(central.size());
  put<std::uint32_t>(central, kEndOfCentral);
  put<std::uint16_t>(central, 0);
  put<std::uint16_t>(central, 0);
  put<std::uint16_t>(central, static_cast<std::uint16_t>(entries.size()));
  put<std::uint16_t>(central, static_cast<std::uint16_t>(entries.size()));
  put<std::uint32_t>(central, directory_bytes);
  put<std::uint32_t>(central, static_cast<std::uint32_t>(written));
  put<std::uint16_t>(central, 0);
  zip.write(central.data(), static_cast<std::streamsize>(central.size()));
  zip.close();
  if (!zip) throw std::runtime_error(out.string() + ": write failed (disk full?)");
}

}  // namespace waymark::server::http
