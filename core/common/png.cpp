#include "common/png.hpp"

#include <algorithm>
#include <array>
#include <fstream>
#include <stdexcept>

#include "common/error.hpp"

namespace waymark {

namespace {

// Largest payload of one stored deflate block.
constexpr std::size_t kMaxStoredBlock = 65535;

const std::array<std::uint32_t, 256>& crc_table() {
  static const std::array<std::uint32_t, 256> table = [] {
    std::array<std::uint32_t, 256> t{};
    for (std::uint32_t n = 0; n < 256; ++n) {
      std::uint32_t c = n;
      for (int k = 0; k < 8; ++k) c = (c & 1u) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      t[n] = c;
    }
    return t;
  }();
  return table;
}

void put_be32(std::string& out, std::uint32_t v) {
  out.push_back(static_cast<char>((v >> 24) & 0xFF));
  out.push_back(static_cast<char>((v >> 16) & 0xFF));
  out.push_back(static_cast<char>((v >> 8) & 0xFF));
  out.push_back(static_cast<char>(v & 0xFF));
}

void put_chunk(std::string& out, const char type[4], const std::string& data) {
  put_be32(out, static_cast<std::uint32_t>(data.size()));
  std::string typed(type, 4);
  typed += data;
  out += typed;
  put_be32(out, crc32(typed));
}

// Deflate bits go out least significant first; Huffman codes most
// significant first (RFC 1951 3.1.1).
class BitWriter {
 public:
  explicit BitWriter(std::string* out) : out_(out) {}
  void bits(std::uint32_t value, int count) {
    acc_ |= static_cast<std::uint64_t>(value) << fill_;
    fill_ += count;
    while (fill_ >= 8) {
      out_->push_back(static_cast<char>(acc_ & 0xFF));
      acc_ >>= 8;
      fill_ -= 8;
    }
  }
  void code(std::uint32_t code, int length) {
    std::uint32_t reversed = 0;
    for (int i = 0; i < length; ++i) reversed |= ((code >> i) & 1u) << (length - 1 - i);
    bits(reversed, length);
  }
  void flush() {
    if (fill_ > 0) out_->push_back(static_cast<char>(acc_ & 0xFF));
    acc_ = 0;
    fill_ = 0;
  }

 private:
  std::string* out_;
  std::uint64_t acc_ = 0;
  int fill_ = 0;
};

// Fixed literal/length code (RFC 1951 3.2.6).
void fixed_symbol(BitWriter& w, int symbol) {
  if (symbol < 144) {
    w.code(0x30u + static_cast<std::uint32_t>(symbol), 8);
  } else if (symbol < 256) {
    w.code(0x190u + static_cast<std::uint32_t>(symbol - 144), 9);
  } else if (symbol < 280) {
    w.code(static_cast<std::uint32_t>(symbol - 256), 7);
  } else {
    w.code(0xC0u + static_cast<std::uint32_t>(symbol - 280), 8);
  }
}

constexpr int kLengthBase[29] = {3,  4,  5,  6,  7,  8,  9,  10, 11,  13,  15,  17,  19,  23, 27,
                                 31, 35, 43, 51, 59, 67, 83, 99, 115, 131, 163, 195, 227, 258};
constexpr int kLengthExtra[29] = {0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2,
                                  2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5, 0};
constexpr std::size_t kPixelBytes = 3;
constexpr std::size_t kMinMatch = 3, kMaxMatch = 258;

void deflate_runs(std::string_view raw, std::string* z) {
  BitWriter w(z);
  w.bits(1, 1);  // BFINAL
  w.bits(1, 2);  // BTYPE = 01, fixed Huffman
  std::size_t i = 0;
  while (i < raw.size()) {
    std::size_t length = 0;
    if (i >= kPixelBytes) {
      const std::size_t limit = std::min(kMaxMatch, raw.size() - i);
      while (length < limit && raw[i + length] == raw[i + length - kPixelBytes]) ++length;
    }
    if (length < kMinMatch) {
      fixed_symbol(w, static_cast<std::uint8_t>(raw[i]));
      ++i;
      continue;
    }
    int c = 28;
    while (kLengthBase[c] > static_cast<int>(length)) --c;
    fixed_symbol(w, 257 + c);
    w.bits(static_cast<std::uint32_t>(static_cast<int>(length) - kLengthBase[c]), kLengthExtra[c]);
    w.code(2, 5);  // distance code 2 = distance 3, no extra bits
    i += length;
  }
  fixed_symbol(w, 256);  // end of block
  w.flush();
}

void deflate_stored(std::string_view raw, std::string* z) {
  std::size_t pos = 0;
  do {
    const std::size_t len = std::min(kMaxStoredBlock, raw.size() - pos);
    const bool last = pos + len == raw.size();
    z->push_back(static_cast<char>(last ? 1 : 0));  // BFINAL, BTYPE=00
    z->push_back(static_cast<char>(len & 0xFF));
    z->push_back(static_cast<char>((len >> 8) & 0xFF));
    z->push_back(static_cast<char>(~len & 0xFF));
    z->push_back(static_cast<char>((~len >> 8) & 0xFF));
    z->append(raw.substr(pos, len));
    pos += len;
  } while (pos < raw.size());
}

}  // namespace

RgbImage::RgbImage(int w, int h, std::uint8_t r, std::uint8_t g, std::uint8_t b)
    : width(w), height(h) {
  if (w <= 0 || h <= 0) throw std::invalid_argument("image size must be positive");
  pixels.resize(static_cast<std::size_t>(w) * static_cast<std::size_t>(h) * 3);
  for (std::size_t i = 0; i < pixels.size(); i += 3) {
    pixels[i] = r;
    pixels[i + 1] = g;
    pixels[i + 2] = b;
  }
}

void RgbImage::set(int x, int y, std::uint8_t r, std::uint8_t g, std::uint8_t b) {
  if (!contains(x, y)) return;
  const std::size_t i = (static_cast<std::size_t>(y) * static_cast<std::size_t>(width) +
                         static_cast<std::size_t>(x)) *
                        3;
  pixels[i] = r;
  pixels[i + 1] = g;
  pixels[i + 2] = b;
}

std::string zlib_deflate(std::string_view raw, PngDeflate mode) {
  std::string z;
  z.push_back(static_cast<char>(0x78));  // deflate, 32K window
  z.push_back(static_cast<char>(0x01));  // no preset dictionary; (0x7801 % 31 == 0)
  if (mode == PngDeflate::kStored) {
    deflate_stored(raw, &z);
  } else {
    deflate_runs(raw, &z);
  }
  put_be32(z, adler32(raw));
  return z;
}

std::uint32_t crc32(std::string_view bytes, std::uint32_t crc) {
  const auto& table = crc_table();
  std::uint32_t c = crc ^ 0xFFFFFFFFu;
  for (const char ch : bytes) c = table[(c ^ static_cast<std::uint8_t>(ch)) & 0xFF] ^ (c >> 8);
  return c ^ 0xFFFFFFFFu;
}

std::uint32_t adler32(std::string_view bytes) {
  constexpr std::uint32_t kMod = 65521;
  std::uint32_t a = 1, b = 0;
  for (const char ch : bytes) {
    a = (a + static_cast<std::uint8_t>(ch)) % kMod;
    b = (b + a) % kMod;
  }
  return (b << 16) | a;
}

std::string encode_png(const RgbImage& image, PngDeflate mode) {
  if (image.width <= 0 || image.height <= 0 ||
      image.pixels.size() !=
          static_cast<std::size_t>(image.width) * static_cast<std::size_t>(image.height) * 3) {
    throw std::invalid_argument(
        "encode_png: image is empty or its pixel buffer has the wrong size");
  }
  const std::size_t row_bytes = static_cast<std::size_t>(image.width) * 3;
  std::string raw;
  raw.reserve((row_bytes + 1) * static_cast<std::size_t>(image.height));
  for (int y = 0; y < image.height; ++y) {
    raw.push_back(0);  // filter type: none
    raw.append(reinterpret_cast<const char*>(image.pixels.data()) + y * row_bytes, row_bytes);
  }
  std::string header;
  put_be32(header, static_cast<std::uint32_t>(image.width));
  put_be32(header, static_cast<std::uint32_t>(image.height));
  header += std::string("\x08\x02\x00\x00\x00", 5);  // 8-bit, RGB, deflate, no filter, no interlace

  std::string png("\x89PNG\r\n\x1a\n", 8);
  put_chunk(png, "IHDR", header);
  put_chunk(png, "IDAT", zlib_deflate(raw, mode));
  put_chunk(png, "IEND", "");
  return png;
}

void write_png(const std::string& path, const RgbImage& image, PngDeflate mode) {
  const std::string bytes = encode_png(image, mode);
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) throw InputError(path, "cannot open file for writing");
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (!out) throw InputError(path, "write failed (disk full or I/O error)");
}

}  // namespace waymark
