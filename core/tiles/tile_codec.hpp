#pragma once
// The Draco codec for one tile: a standard Draco point cloud (any Draco
// decoder, e.g. three.js DRACOLoader, opens it) carrying
//   POSITION  float, quantised by Draco on an explicit grid chosen from the
//             precision asked for, relative to the tile origin;
//   COLOR     uint8 or uint16 x3, when the tile has RGB;
//   GENERIC   "intensity" (uint8/16), "label" (uint8/16), "session" (uint8/16/32),
//             named by Draco attribute metadata entries "name".
// Geometry metadata keeps what a decoder needs to restore our values exactly:
// "waymark_tile" (codec version), "origin" (3 doubles), "intensity_scale" and
// "rgb_scale" (left out when 1).
//
// Draco's kd-tree method reorders points, and the sequential method is fed in
// an order of our choosing (tiles/point_order.hpp), so point order is never
// preserved: every attribute travels as an attribute and a decoded point
// carries its own values.
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "cloud/point_cloud.hpp"

namespace waymark::tiles {

// Largest tile the decoder accepts (checked from the stream header before
// decoding, so a lying header cannot make Draco allocate without bound).
inline constexpr std::uint32_t kMaxTilePoints = 1u << 24;

// The content of a tile. `cloud` holds positions relative to cloud.origin
// plus any of intensity, label and RGB; when has_session, `session` holds the
// session id of every point.
struct TilePoints {
  PointCloud cloud;
  bool has_session = false;
  std::vector<std::uint32_t> session;

  std::size_t size() const { return cloud.size(); }
};

enum class TileMethod {
  kSequential,  // Draco sequential coding in a chosen order: smaller and faster on our data
  kKdTree,      // Draco's kd-tree coding of all attributes together
};

// The point order fed to the sequential method.
enum class TileOrder {
  kChain,    // a greedy chain through near, alike points: smallest, slower to encode
  kHilbert,  // along a 3D Hilbert curve: faster to encode, 5-10% larger
};

struct TileCodecOptions {
  // Guaranteed bound on the distance between a point and its decoded
  // position (Euclidean, all three axes together).
  double precision_m = 0.01;
  // > 0: quantise on this step per axis instead (e.g. a LAS file's scale,
  // for lossless re-encoding); the error bound is then step * sqrt(3) / 2
  // plus float rounding.
  double step = 0.0;
  // The quantisation grid passes through this absolute point (a LAS file's
  // offset), so all tiles share one grid and a LAS grid survives exactly.
  Vec3d grid_anchor{0.0, 0.0, 0.0};
  // Tiles whose quantisation needs more than 22 bits, or whose session ids
  // reach 2^22, are coded with the kd-tree method whatever is asked (Draco's
  // sequential coder cannot take such values).
  TileMethod method = TileMethod::kSequential;
  TileOrder order = TileOrder::kChain;
  // Draco speed 0 (smallest) .. 10 (fastest), for encoding and decoding.
  int speed = 5;
  // Store 16-bit colour as 8-bit (top byte) too: viewers (3D Tiles RGB) want
  // uint8. 8-bit colour is always stored as 8-bit, losslessly.
  bool rgb8 = false;
};

// Draco unique ids of the attributes written (-1: absent), for containers
// that refer to them (the 3D Tiles Draco extension).
struct TileAttributeIds {
  int position = -1;
  int color = -1;
  int intensity = -1;
  int label = -1;
  int session = -1;
  int intensity_bytes = 0;  // width of the stored intensity values (1 or 2)
  int label_bytes = 0;      // width of the stored label values (1 or 2)
  int session_bytes = 0;    // width of the stored session ids (1, 2 or 4)
};

// How positions will be quantised for a given cloud.
struct TileQuantization {
  double step = 0.0;           // grid step per axis
  int bits = 0;                // Draco quantisation bits
  Vec3d grid_origin{0, 0, 0};  // grid corner, relative to cloud.origin
  double error_bound = 0.0;    // guaranteed maximum Euclidean error
};

// Throws InputError when the options are invalid or the cloud's extent needs
// more than Draco's 30 quantisation bits at that precision.
TileQuantization plan_quantization(const PointCloud& cloud, const TileCodecOptions& options);

// Encodes a tile. Throws InputError for invalid options, no or too many points,
// non-finite positions or a session array of the wrong length.
std::string encode_tile(const TilePoints& tile, const TileCodecOptions& options = {},
                        TileAttributeIds* ids = nullptr);

// Where a tile's bytes go: `position` is a stream of positions alone
// (with the stream header and metadata); each attribute's figure is what
// leaving it out of the full stream saves, in the same point order. With
// the sequential method attributes are coded independently, so the parts
// add up to the total; with the kd-tree method they are coded jointly and
// the figures are marginal costs.
struct TileByteBreakdown {
  std::size_t total = 0;
  std::size_t position = 0;
  std::size_t rgb = 0;
  std::size_t intensity = 0;
  std::size_t label = 0;
  std::size_t session = 0;
};
TileByteBreakdown measure_tile_bytes(const TilePoints& tile, const TileCodecOptions& options = {});

// Decodes a tile; `source` names it in errors. Throws InputError for anything
// that is not a Draco point cloud this codec can read, and (before decoding)
// for a stream whose header claims more than `max_points` points.
TilePoints decode_tile(std::string_view bytes, const std::string& source,
                       std::uint32_t max_points = kMaxTilePoints);

// The most memory the attribute descriptors of a stream may ask Draco to
// allocate for decoded values (points x components x value size, summed over
// attributes). Draco allocates before it reads a value, so a stream of a few
// bytes could otherwise ask for gigabytes.
inline constexpr std::uint64_t kMaxDecodedTileBytes = std::uint64_t{512} << 20;
// And at most this much a point: this codec's own tiles need under 40 bytes
// (xyz, rgb, intensity, label, session); the margin takes other writers'
// normals or extra fields. Without it a stream within a caller's point limit
// could still ask for 64 attributes of 16 float64s each.
inline constexpr std::uint64_t kMaxDecodedBytesPerPoint = 128;

// What the Draco header says, read without decoding. Throws InputError when
// the bytes are not a Draco point cloud stream of a supported version.
struct DracoStreamInfo {
  int version_major = 0;
  int version_minor = 0;
  int method = 0;  // 0 sequential, 1 kd-tree
  std::uint32_t points = 0;
  bool has_metadata = false;
  std::uint32_t attributes = 0;     // over all attribute decoders
  std::uint64_t decoded_bytes = 0;  // what decoding the values allocates
};
DracoStreamInfo inspect_draco(std::string_view bytes, const std::string& source);

}  // namespace waymark::tiles
