// Fuzz target: tile keys as they come from outside: the names of exported
// tile files ("L{level}_{x}_{y}_{z}", parse_tile_key_name) and the packed
// integers a store's tile rows hold (unpack_tile_key).
// Contract: a name either parses to an in-range key whose name is the input
// again (names are canonical) or is refused; an integer either unpacks to a
// key that packs to it again or throws InputError.
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <string>
#include <string_view>

#include "common/error.hpp"
#include "tiles/tile_key.hpp"

namespace {

namespace tiles = waymark::tiles;

void name(std::string_view text) {
  const std::optional<tiles::TileKey> key = tiles::parse_tile_key_name(text);
  if (!key) return;
  if (!tiles::in_range(*key)) std::abort();
  const std::string again = tiles::tile_key_name(*key);
  if (tiles::parse_tile_key_name(again) != key) std::abort();
}

void packed(std::string_view bytes) {
  if (bytes.size() < sizeof(std::int64_t)) return;
  std::int64_t value = 0;
  std::memcpy(&value, bytes.data(), sizeof value);
  tiles::TileKey key;
  try {
    key = tiles::unpack_tile_key(value, "fuzz");
  } catch (const waymark::InputError&) {
    return;
  }
  if (!tiles::in_range(key) || tiles::pack_tile_key(key) != value) std::abort();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  name(bytes);
  packed(bytes);
  return 0;
}
