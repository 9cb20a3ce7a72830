#pragma once
// A minimal PNG writer: 8-bit RGB, deflated either as stored blocks or with
// the fixed Huffman code and runs of repeated pixels (plenty for previews on
// a plain background), without linking zlib.
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace waymark {

// An 8-bit RGB image, row-major, 3 bytes a pixel.
struct RgbImage {
  int width = 0;
  int height = 0;
  std::vector<std::uint8_t> pixels;

  RgbImage() = default;
  RgbImage(int w, int h, std::uint8_t r = 0, std::uint8_t g = 0, std::uint8_t b = 0);

  bool contains(int x, int y) const { return x >= 0 && y >= 0 && x < width && y < height; }
  void set(int x, int y, std::uint8_t r, std::uint8_t g, std::uint8_t b);
};

// CRC-32 (ISO 3309, as PNG chunks use) and Adler-32 (zlib trailer).
std::uint32_t crc32(std::string_view bytes, std::uint32_t crc = 0);
std::uint32_t adler32(std::string_view bytes);

enum class PngDeflate {
  kStored,  // uncompressed blocks
  kRuns,    // fixed Huffman code, matches of the previous pixel (distance 3)
};

// The zlib stream (RFC 1950/1951) of `raw`, as PNG's IDAT carries it.
std::string zlib_deflate(std::string_view raw, PngDeflate mode);

// The PNG file's bytes. Throws std::invalid_argument for an empty or
// inconsistent image.
std::string encode_png(const RgbImage& image, PngDeflate mode = PngDeflate::kRuns);

// Writes the PNG to a file; throws InputError naming the path on failure.
void write_png(const std::string& path, const RgbImage& image, PngDeflate mode = PngDeflate::kRuns);

}  // namespace waymark
