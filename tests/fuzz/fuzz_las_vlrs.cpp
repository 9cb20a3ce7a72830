// Fuzz target: the CRS records of LAS files, reached directly rather than
// through a whole decodable file (fuzz_las rarely grows a valid VLR area):
// the GeoKey directory with its double and ascii parameters
// (describe_las_geokeys), and, when the bytes start as a LAS file, its header
// and variable length records (parse_las_header, parse_las_vlrs).
//
// Input layout for the GeoKeys: two little-endian u16 lengths, then the
// directory, the doubles and the ascii payloads one after another (the
// lengths are cut to what is there).
// Contract: rendering never reads outside a payload (ASan checks) and names
// every key the directory declares up to what its payload holds; a header or
// VLR area either parses within the buffer or throws InputError.
#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <string_view>
#include <vector>

#include "cloud/las.hpp"
#include "common/error.hpp"

namespace {

namespace io = waymark::io;

io::LasVlr projection_record(std::uint16_t id, std::string_view payload) {
  io::LasVlr vlr;
  vlr.user_id = "LASF_Projection";
  vlr.record_id = id;
  vlr.payload = payload;
  return vlr;
}

void geokeys(std::string_view bytes) {
  if (bytes.size() < 4) return;
  const auto length = [&](std::size_t at) {
    return static_cast<std::size_t>(static_cast<unsigned char>(bytes[at])) |
           static_cast<std::size_t>(static_cast<unsigned char>(bytes[at + 1])) << 8;
  };
  std::string_view rest = bytes.substr(4);
  const std::size_t directory_size = std::min(length(0), rest.size());
  const std::string_view directory = rest.substr(0, directory_size);
  rest.remove_prefix(directory_size);
  const std::size_t doubles_size = std::min(length(2), rest.size());
  const std::string_view doubles = rest.substr(0, doubles_size);
  const std::string_view ascii = rest.substr(doubles_size);
  const std::vector<io::LasVlr> vlrs = {projection_record(34735, directory),
                                        projection_record(34736, doubles),
                                        projection_record(34737, ascii)};
  const std::string text = io::describe_las_geokeys(vlrs);
  if (directory.size() >= 8 && text.empty()) {
    const std::size_t declared = static_cast<unsigned char>(directory[6]) |
                                 static_cast<std::size_t>(static_cast<unsigned char>(directory[7]))
                                     << 8;
    if (declared > 0 && directory.size() >= 16) std::abort();  // a declared key went unnamed
  }
}

void las_file(std::string_view bytes) {
  if (bytes.substr(0, 4) != "LASF") return;
  try {
    const io::LasHeader header = io::parse_las_header(bytes, "fuzz");
    for (const io::LasVlr& vlr : io::parse_las_vlrs(bytes, header, "fuzz")) {
      const char* begin = vlr.payload.data();
      if (!vlr.payload.empty() &&
          (begin < bytes.data() || begin + vlr.payload.size() > bytes.data() + bytes.size())) {
        std::abort();  // a payload outside the buffer it was parsed from
      }
    }
  } catch (const waymark::InputError&) {
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  geokeys(bytes);
  las_file(bytes);
  return 0;
}
