#include "tiles/tile_codec.hpp"

#include <draco/attributes/attribute_quantization_transform.h>
#include <draco/compression/decode.h>
#include <draco/compression/encode.h>
#include <draco/metadata/geometry_metadata.h>
#include <draco/point_cloud/point_cloud.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <limits>
#include <new>
#include <numeric>

#include "common/bytes.hpp"
#include "common/error.hpp"
#include "tiles/point_order.hpp"

namespace waymark::tiles {

namespace {

constexpr int kCodecVersion = 1;
constexpr int kMaxQuantizationBits = 30;  // Draco's limit for quantised attributes
constexpr char kNameEntry[] = "name";
constexpr char kIntensityName[] = "intensity";
constexpr char kLabelName[] = "label";
constexpr char kSessionName[] = "session";
// Draco point cloud bitstream versions this build reads (2.2 is the one the
// 3D Tiles Draco extension names; 2.3 is what Draco 1.5 writes).
constexpr int kDracoMajor = 2;
constexpr int kDracoMaxMinor = 3;
constexpr std::uint16_t kDracoMetadataFlag = 0x8000;
// Tile origins are map-frame positions: anything beyond a billion metres is
// a corrupt tile, not a map (and would defeat double-precision quantisation).
constexpr double kMaxOrigin = 1e9;

// ---- quantisation ---------------------------------------------------------

// A bound on float rounding in Draco's quantise / dequantise of coordinates
// up to `magnitude`: the subtraction of the grid origin, the scaled rounding
// and the multiply-add back each cost half an ulp, the float step's own
// error another half: 2 ulp an axis, sqrt(3) * 2 < 4 ulp in 3D, with
// ulp <= magnitude * 2^-23.
double float_slack(double magnitude) {
  return 4.0 * std::max(magnitude, 1.0) *
         static_cast<double>(std::numeric_limits<float>::epsilon());
}

struct Extent {
  Vec3d min{0, 0, 0};
  Vec3d max{0, 0, 0};
};

Extent relative_extent(const PointCloud& cloud) {
  Extent e;
  if (cloud.empty()) return e;
  Eigen::Vector3f lo = cloud.xyz.front();
  Eigen::Vector3f hi = lo;
  for (const Eigen::Vector3f& p : cloud.xyz) {
    if (!std::isfinite(p.x()) || !std::isfinite(p.y()) || !std::isfinite(p.z())) {
      throw InputError("tile", "a point has a non-finite coordinate");
    }
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  e.min = lo.cast<double>();
  e.max = hi.cast<double>();
  return e;
}

// ---- attribute value plans ------------------------------------------------

// Stored intensity = round(intensity * scale), clamped to uint16. Integer
// sensor counts keep scale 1 (lossless); fractional values (KITTI's 0..1) use
// a power-of-two scale so neighbouring tiles usually agree.
double choose_intensity_scale(const std::vector<float>& values) {
  float max_value = 0.0f;
  bool integral = true;
  for (float v : values) {
    if (!std::isfinite(v)) continue;
    max_value = std::max(max_value, v);
    if (v < 0.0f || v > 65535.0f || v != std::floor(v)) integral = false;
  }
  if (integral) return 1.0;
  if (max_value <= 1.0f) return 65535.0;
  return std::exp2(std::floor(std::log2(65535.0 / static_cast<double>(max_value))));
}

std::uint16_t quantise_intensity(float v, double scale) {
  if (!std::isfinite(v)) return 0;
  const double q = std::round(static_cast<double>(v) * scale);
  return static_cast<std::uint16_t>(std::clamp(q, 0.0, 65535.0));
}

// Colours are kept as 8-bit when that is lossless: 8-bit values stored as
// such, or scaled by 256 or 257 as LAS writers do.
int choose_rgb_scale(const std::vector<std::array<std::uint16_t, 3>>& rgb) {
  bool fits8 = true, by256 = true, by257 = true;
  for (const auto& c : rgb) {
    for (std::uint16_t v : c) {
      fits8 = fits8 && v <= 255;
      by256 = by256 && v % 256 == 0;
      by257 = by257 && v % 257 == 0;
    }
  }
  if (fits8) return 1;
  if (by257) return 257;
  if (by256) return 256;
  return 0;  // 16-bit
}

draco::DataType smallest_unsigned(std::uint32_t max_value) {
  if (max_value <= 0xFF) return draco::DT_UINT8;
  if (max_value <= 0xFFFF) return draco::DT_UINT16;
  return draco::DT_UINT32;
}

int data_type_bytes(draco::DataType t) {
  switch (t) {
    case draco::DT_UINT8:
      return 1;
    case draco::DT_UINT16:
      return 2;
    case draco::DT_UINT32:
    case draco::DT_INT32:
      return 4;
    case draco::DT_FLOAT32:
      return 4;
    default:
      return 0;
  }
}

// ---- building the Draco cloud ---------------------------------------------

std::vector<std::uint32_t> identity_order(std::size_t n) {
  std::vector<std::uint32_t> order(n);
  std::iota(order.begin(), order.end(), 0u);
  return order;
}

// Each point's position in quantisation steps from the grid corner.
std::vector<GridPoint> grid_points(const PointCloud& cloud, const TileQuantization& q) {
  std::vector<GridPoint> points(cloud.size());
  const double limit = std::exp2(q.bits) - 1.0;
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    for (int a = 0; a < 3; ++a) {
      const double steps =
          std::round((static_cast<double>(cloud.xyz[i][a]) - q.grid_origin[a]) / q.step);
      points[i][a] = static_cast<std::uint32_t>(std::clamp(steps, 0.0, limit));
    }
  }
  return points;
}

// The integers a tile stores for its attributes, in the tile's point order
// (empty vectors: attribute absent).
struct StoredAttributes {
  std::vector<std::uint32_t> rgb;  // three a point, divided by rgb_scale
  int rgb_scale = 1;               // 0: 16-bit colour kept as is
  std::vector<std::uint32_t> intensity;
  double intensity_scale = 1.0;
  std::vector<std::uint32_t> label;
  std::vector<std::uint32_t> session;
};

StoredAttributes stored_attributes(const TilePoints& tile, const TileCodecOptions& options) {
  const PointCloud& cloud = tile.cloud;
  const std::size_t n = cloud.size();
  StoredAttributes s;
  if (cloud.has_rgb()) {
    s.rgb_scale = choose_rgb_scale(cloud.rgb);
    if (s.rgb_scale == 0 && options.rgb8) s.rgb_scale = 256;
    const std::uint32_t divisor = s.rgb_scale == 0 ? 1u : static_cast<std::uint32_t>(s.rgb_scale);
    s.rgb.resize(3 * n);
    for (std::size_t i = 0; i < n; ++i) {
      for (int c = 0; c < 3; ++c) s.rgb[3 * i + c] = cloud.rgb[i][c] / divisor;
    }
  }
  if (cloud.has_intensity()) {
    s.intensity_scale = choose_intensity_scale(cloud.intensity);
    s.intensity.resize(n);
    for (std::size_t i = 0; i < n; ++i)
      s.intensity[i] = quantise_intensity(cloud.intensity[i], s.intensity_scale);
  }
  if (cloud.has_label()) s.label.assign(cloud.label.begin(), cloud.label.end());
  if (tile.has_session) s.session = tile.session;
  return s;
}

// Weights of attribute differences against position differences in the
// chain order, tuned on airborne LiDAR with colour (autzen_trim): colour
// changes cost about 1.5 times their log2 in the coded stream, intensity
// changes half theirs (intensity is noisy whatever the order), and a label
// or session change a few bits.
std::vector<OrderChannel> order_channels(const StoredAttributes& s) {
  constexpr float kColourWeight = 1.5f;
  constexpr float kIntensityWeight = 0.5f;
  constexpr float kCategoryChangeBits = 4.0f;
  std::vector<OrderChannel> channels;
  if (!s.rgb.empty()) channels.push_back({s.rgb, 3, kColourWeight, false});
  if (!s.intensity.empty()) channels.push_back({s.intensity, 1, kIntensityWeight, false});
  if (!s.label.empty()) channels.push_back({s.label, 1, kCategoryChangeBits, true});
  if (!s.session.empty()) channels.push_back({s.session, 1, kCategoryChangeBits, true});
  return channels;
}

std::vector<std::uint32_t> coding_order(TileMethod method, const TileCodecOptions& options,
                                        const PointCloud& cloud, const TileQuantization& q,
                                        const StoredAttributes& stored) {
  // The kd-tree method orders points itself.
  if (method == TileMethod::kKdTree) return identity_order(cloud.size());
  const std::vector<GridPoint> points = grid_points(cloud, q);
  if (options.order == TileOrder::kHilbert) return hilbert_order(points, q.bits);
  return chain_order(points, q.bits, order_channels(stored));
}

// Adds an attribute and fills it with `bytes_per_point` bytes a point.
int add_attribute(draco::PointCloud& pc, draco::GeometryAttribute::Type type, int components,
                  draco::DataType data_type, const std::vector<std::uint8_t>& data) {
  draco::GeometryAttribute ga;
  const int stride = components * data_type_bytes(data_type);
  ga.Init(type, nullptr, static_cast<std::uint8_t>(components), data_type, false, stride, 0);
  const int id = pc.AddAttribute(ga, true, pc.num_points());
  if (!data.empty()) pc.attribute(id)->buffer()->Write(0, data.data(), data.size());
  return id;
}

template <typename T>
void put(std::vector<std::uint8_t>& out, std::size_t index, T value) {
  std::memcpy(out.data() + index * sizeof(T), &value, sizeof(T));
}

// Packs the values of `values` (components a point) in `order` into the
// smallest type that holds them.
std::vector<std::uint8_t> pack_in_order(const std::vector<std::uint32_t>& values, int components,
                                        draco::DataType type,
                                        const std::vector<std::uint32_t>& order) {
  const int width = data_type_bytes(type);
  std::vector<std::uint8_t> out(values.size() * static_cast<std::size_t>(width));
  std::size_t k = 0;
  for (std::uint32_t i : order) {
    for (int c = 0; c < components; ++c, ++k) {
      const std::uint32_t v = values[static_cast<std::size_t>(i) * components + c];
      if (width == 1) put(out, k, static_cast<std::uint8_t>(v));
      if (width == 2) put(out, k, static_cast<std::uint16_t>(v));
      if (width == 4) put(out, k, v);
    }
  }
  return out;
}

std::uint32_t max_value(const std::vector<std::uint32_t>& values) {
  return values.empty() ? 0u : *std::max_element(values.begin(), values.end());
}

void name_attribute(draco::PointCloud& pc, int id, const char* name) {
  auto metadata = std::make_unique<draco::AttributeMetadata>();
  metadata->AddEntryString(kNameEntry, name);
  pc.AddAttributeMetadata(id, std::move(metadata));
}

// Draco's sequential coder sizes a histogram by the largest symbol it codes
// (about twice the largest delta between neighbouring values) and crashes
// past 2^31. Positions of many quantisation bits or very large session ids
// go to the kd-tree coder instead, which has no such table.
TileMethod safe_method(TileMethod asked, const TileQuantization& q, const TilePoints& tile) {
  constexpr int kSequentialBits = 22;  // a histogram of at most 2^23 entries
  if (asked != TileMethod::kSequential) return asked;
  if (q.bits > kSequentialBits) return TileMethod::kKdTree;
  for (std::uint32_t s : tile.session) {
    if (s >= (1u << kSequentialBits)) return TileMethod::kKdTree;
  }
  return asked;
}

void check_options(const TileCodecOptions& options) {
  if (!options.grid_anchor.allFinite()) throw InputError("tile codec", "grid anchor is not finite");
  if (options.step > 0.0) {
    if (!std::isfinite(options.step))
      throw InputError("tile codec", "quantisation step is not finite");
  } else if (!(options.precision_m > 0.0) || !std::isfinite(options.precision_m)) {
    throw InputError("tile codec", "precision must be a positive length, got " +
                                       std::to_string(options.precision_m));
  }
  if (options.speed < 0 || options.speed > 10) {
    throw InputError("tile codec", "Draco speed must lie in 0..10");
  }
}

// ---- reading the header ---------------------------------------------------

std::uint32_t read_varint(ByteReader& in) {
  std::uint32_t value = 0;
  for (int i = 0; i < 5; ++i) {
    const auto byte = in.read_le<std::uint8_t>("Draco varint");
    value |= static_cast<std::uint32_t>(byte & 0x7Fu) << (7 * i);
    if ((byte & 0x80u) == 0) return value;
  }
  in.fail("Draco varint longer than 5 bytes");
}

// Walks one metadata block (entries and nested sub-blocks) without building
// it, refusing sizes the remaining bytes cannot hold. Draco's own decoder
// allocates an entry before checking its size, so this check comes first.
void skip_metadata_block(ByteReader& in, bool named) {
  std::uint64_t pending = 1;
  while (pending > 0) {
    --pending;
    if (named) in.skip(in.read_le<std::uint8_t>("metadata name length"), "metadata name");
    named = true;  // only the block itself is unnamed; its sub-blocks carry names
    const std::uint32_t entries = read_varint(in);
    if (entries > in.remaining()) in.fail("Draco metadata claims more entries than bytes");
    for (std::uint32_t e = 0; e < entries; ++e) {
      in.skip(in.read_le<std::uint8_t>("metadata entry name length"), "metadata entry name");
      const std::uint32_t size = read_varint(in);
      if (size == 0) in.fail("Draco metadata entry of zero bytes");
      in.skip(size, "metadata entry value");
    }
    const std::uint32_t subs = read_varint(in);
    if (subs > in.remaining()) in.fail("Draco metadata claims more sub-blocks than bytes");
    pending += subs;
  }
}

void skip_metadata(ByteReader& in) {
  const std::uint32_t attributes = read_varint(in);
  if (attributes > in.remaining()) in.fail("Draco metadata claims more attributes than bytes");
  for (std::uint32_t a = 0; a < attributes; ++a) {
    read_varint(in);  // attribute unique id
    skip_metadata_block(in, false);
  }
  skip_metadata_block(in, false);
}

// Bytes of one component of a Draco data type (draco::DataType order), or 0
// for a type a stream may not declare.
std::uint32_t draco_type_size(std::uint8_t type) {
  constexpr std::array<std::uint8_t, 12> kSizes{0, 1, 1, 2, 2, 4, 4, 8, 8, 4, 8, 1};
  return type < kSizes.size() ? kSizes[type] : 0;
}

// Reads the attribute descriptors that follow the point count (bitstream
// 2.x: per decoder a varint count, then per attribute its type, data type,
// component count, normalised flag and a varint id; the sequential method
// then gives one decoder type per attribute) and sums what decoding them
// allocates, refusing a stream that asks for more than kMaxDecodedTileBytes.
void read_attribute_descriptors(ByteReader& in, DracoStreamInfo& info) {
  constexpr std::uint32_t kMaxAttributes = 64;
  constexpr std::uint8_t kMaxComponents = 16;
  const auto decoders = in.read_le<std::uint8_t>("Draco attribute decoder count");
  for (std::uint32_t d = 0; d < decoders; ++d) {
    const std::uint32_t count = read_varint(in);
    if (count == 0 || count > kMaxAttributes || info.attributes + count > kMaxAttributes) {
      in.fail("Draco stream declares " + std::to_string(info.attributes + count) +
              " attributes (1.." + std::to_string(kMaxAttributes) + " are accepted)");
    }
    info.attributes += count;
    for (std::uint32_t a = 0; a < count; ++a) {
      in.skip(1, "Draco attribute type");
      const auto type = in.read_le<std::uint8_t>("Draco attribute data type");
      const auto components = in.read_le<std::uint8_t>("Draco attribute component count");
      in.skip(1, "Draco attribute normalised flag");
      read_varint(in);  // unique id
      const std::uint32_t size = draco_type_size(type);
      if (size == 0) in.fail("Draco attribute of unknown data type " + std::to_string(type));
      if (components == 0 || components > kMaxComponents) {
        in.fail("Draco attribute with " + std::to_string(components) + " components (1.." +
                std::to_string(kMaxComponents) + " are accepted)");
      }
      info.decoded_bytes += std::uint64_t{info.points} * components * size;
    }
    if (info.method == 0) in.skip(count, "Draco sequential decoder types");
  }
  if (info.decoded_bytes > std::uint64_t{info.points} * kMaxDecodedBytesPerPoint) {
    in.fail(
        "Draco attributes of " + std::to_string(info.decoded_bytes / std::max(info.points, 1u)) +
        " bytes a point (at most " + std::to_string(kMaxDecodedBytesPerPoint) + " are accepted)");
  }
  if (info.decoded_bytes > kMaxDecodedTileBytes) {
    in.fail("Draco stream would decode to " + std::to_string(info.decoded_bytes >> 20) +
            " MiB of attribute values (at most " + std::to_string(kMaxDecodedTileBytes >> 20) +
            " MiB are accepted)");
  }
}

// ---- reading attributes ---------------------------------------------------

// Checks that every point maps to a stored value of the expected shape, so
// the reads below cannot leave the attribute's buffer.
void check_attribute(const draco::PointAttribute& att, std::size_t points, int components,
                     const std::string& source, const char* what) {
  const int width = data_type_bytes(att.data_type());
  if (att.num_components() != components || width == 0 ||
      att.byte_stride() != static_cast<std::int64_t>(components) * width ||
      att.byte_offset() != 0) {
    throw InputError(source, std::string("Draco ") + what + " attribute has an unexpected layout");
  }
  if (att.buffer() == nullptr ||
      att.buffer()->data_size() < att.size() * static_cast<std::size_t>(att.byte_stride())) {
    throw InputError(source, std::string("Draco ") + what + " attribute is truncated");
  }
  if (att.is_mapping_identity()) {
    if (att.size() < points)
      throw InputError(source, std::string("Draco ") + what + " attribute is short");
    return;
  }
  if (att.indices_map_size() < points) {
    throw InputError(source, std::string("Draco ") + what + " attribute map is short");
  }
  for (std::size_t i = 0; i < points; ++i) {
    const auto index = att.mapped_index(draco::PointIndex(static_cast<std::uint32_t>(i)));
    if (index.value() >= att.size()) {
      throw InputError(source, std::string("Draco ") + what + " attribute maps past its values");
    }
  }
}

const std::uint8_t* value_address(const draco::PointAttribute& att, std::size_t i) {
  return att.GetAddressOfMappedIndex(draco::PointIndex(static_cast<std::uint32_t>(i)));
}

// Calls store(point, component, value) for every value of the first `n`
// points, read as T (the attribute's own type, checked by the caller).
template <typename T, typename Store>
void for_each_value(const draco::PointAttribute& att, std::size_t n, int components,
                    Store&& store) {
  for (std::size_t i = 0; i < n; ++i) {
    const std::uint8_t* p = value_address(att, i);
    for (int c = 0; c < components; ++c) {
      T v;
      std::memcpy(&v, p + sizeof(T) * static_cast<std::size_t>(c), sizeof(T));
      store(i, c, v);
    }
  }
}

// The same for an unsigned attribute of 8, 16 or 32 bits, values as uint32.
template <typename Store>
void for_each_unsigned(const draco::PointAttribute& att, std::size_t n, int components,
                       Store&& store) {
  switch (att.data_type()) {
    case draco::DT_UINT8:
      for_each_value<std::uint8_t>(att, n, components, store);
      break;
    case draco::DT_UINT16:
      for_each_value<std::uint16_t>(att, n, components, store);
      break;
    default:
      for_each_value<std::uint32_t>(att, n, components, store);
      break;
  }
}

void require_unsigned(const draco::PointAttribute& att, const std::string& source, const char* what,
                      bool allow32) {
  const auto t = att.data_type();
  if (t != draco::DT_UINT8 && t != draco::DT_UINT16 && !(allow32 && t == draco::DT_UINT32)) {
    throw InputError(source, std::string("Draco ") + what + " attribute has an unsupported type");
  }
}

struct TileMetadata {
  Vec3d origin{0, 0, 0};
  double intensity_scale = 1.0;
  int rgb_scale = 1;
};

TileMetadata read_tile_metadata(const draco::PointCloud& pc, const std::string& source) {
  TileMetadata m;
  const draco::GeometryMetadata* md = pc.GetMetadata();
  if (md == nullptr) return m;  // a plain Draco cloud: positions are absolute
  std::int32_t version = 0;
  if (md->GetEntryInt("waymark_tile", &version) && version != kCodecVersion) {
    throw InputError(source, "tile codec version " + std::to_string(version) +
                                 ", this build reads version " + std::to_string(kCodecVersion));
  }
  std::vector<double> origin;
  if (md->GetEntryDoubleArray("origin", &origin)) {
    if (origin.size() != 3 || !std::isfinite(origin[0]) || !std::isfinite(origin[1]) ||
        !std::isfinite(origin[2])) {
      throw InputError(source, "tile origin metadata is not 3 finite numbers");
    }
    m.origin = Vec3d(origin[0], origin[1], origin[2]);
    if (m.origin.cwiseAbs().maxCoeff() > kMaxOrigin) {
      throw InputError(source,
                       "tile origin lies beyond any map (" + std::to_string(kMaxOrigin) + " m)");
    }
  }
  if (md->GetEntryDouble("intensity_scale", &m.intensity_scale) &&
      !(m.intensity_scale > 0.0 && std::isfinite(m.intensity_scale))) {
    throw InputError(source, "tile intensity scale is not a positive number");
  }
  std::int32_t rgb_scale = 1;
  if (md->GetEntryInt("rgb_scale", &rgb_scale)) {
    if (rgb_scale != 0 && rgb_scale != 1 && rgb_scale != 256 && rgb_scale != 257) {
      throw InputError(source, "tile colour scale must be 0, 1, 256 or 257");
    }
    m.rgb_scale = rgb_scale;
  }
  return m;
}

std::string attribute_name(const draco::PointCloud& pc, const draco::PointAttribute& att) {
  const draco::GeometryMetadata* md = pc.GetMetadata();
  if (md == nullptr) return {};
  const draco::AttributeMetadata* am = md->GetAttributeMetadataByUniqueId(att.unique_id());
  std::string name;
  if (am != nullptr) am->GetEntryString(kNameEntry, &name);
  return name;
}

void store_position(TilePoints& tile, std::size_t i, int c, float v, const std::string& source) {
  if (!std::isfinite(v)) throw InputError(source, "Draco tile holds a non-finite position");
  tile.cloud.xyz[i][c] = v;
}

// Positions decoded with Draco's quantisation transform skipped: the
// quantised integers are turned into floats here, in the same float
// arithmetic as Draco's own dequantisation (q * (range / (2^bits - 1)) + min),
// so every Draco decoder yields the same coordinates; doing it here saves
// Draco a pass over the points.
void dequantise_positions(const draco::PointAttribute& pos, TilePoints& tile,
                          const std::string& source) {
  draco::AttributeQuantizationTransform transform;
  if (!transform.InitFromAttribute(pos) || transform.quantization_bits() < 1 ||
      transform.quantization_bits() > kMaxQuantizationBits) {
    throw InputError(source, "Draco POSITION attribute has no valid quantisation");
  }
  if (pos.data_type() != draco::DT_INT32 && pos.data_type() != draco::DT_UINT32) {
    throw InputError(source, "Draco quantised POSITION attribute is not 32-bit integer");
  }
  const std::size_t n = tile.cloud.size();
  check_attribute(pos, n, 3, source, "POSITION");
  const auto max_quantized = static_cast<float>((1u << transform.quantization_bits()) - 1);
  const float delta = transform.range() / max_quantized;
  const float min[3] = {transform.min_value(0), transform.min_value(1), transform.min_value(2)};
  for_each_value<std::int32_t>(pos, n, 3, [&](std::size_t i, int c, std::int32_t q) {
    const float scaled = static_cast<float>(q) * delta;
    store_position(tile, i, c, scaled + min[c], source);
  });
}

void read_positions(const draco::PointCloud& pc, TilePoints& tile, const std::string& source) {
  const draco::PointAttribute* pos = pc.GetNamedAttribute(draco::GeometryAttribute::POSITION);
  if (pos == nullptr) throw InputError(source, "Draco tile has no POSITION attribute");
  if (pos->GetAttributeTransformData() != nullptr) {
    dequantise_positions(*pos, tile, source);
    return;
  }
  if (pos->data_type() != draco::DT_FLOAT32) {
    throw InputError(source, "Draco POSITION attribute is not float");
  }
  const std::size_t n = tile.cloud.size();
  check_attribute(*pos, n, 3, source, "POSITION");
  for_each_value<float>(
      *pos, n, 3, [&](std::size_t i, int c, float v) { store_position(tile, i, c, v, source); });
}

void read_color(const draco::PointCloud& pc, const TileMetadata& m, TilePoints& tile,
                const std::string& source) {
  const draco::PointAttribute* color = pc.GetNamedAttribute(draco::GeometryAttribute::COLOR);
  if (color == nullptr) return;
  require_unsigned(*color, source, "COLOR", false);
  const std::size_t n = tile.cloud.size();
  check_attribute(*color, n, 3, source, "COLOR");
  tile.cloud.enable(kRgb);
  const std::uint32_t scale = m.rgb_scale == 0 ? 1u : static_cast<std::uint32_t>(m.rgb_scale);
  for_each_unsigned(*color, n, 3, [&](std::size_t i, int c, std::uint32_t v) {
    tile.cloud.rgb[i][c] = static_cast<std::uint16_t>(std::min<std::uint32_t>(v * scale, 65535u));
  });
}

void read_generic(const draco::PointCloud& pc, const TileMetadata& m, TilePoints& tile,
                  const std::string& source) {
  const std::size_t n = tile.cloud.size();
  for (int a = 0; a < pc.num_attributes(); ++a) {
    const draco::PointAttribute* att = pc.attribute(a);
    if (att == nullptr || att->attribute_type() != draco::GeometryAttribute::GENERIC) continue;
    const std::string name = attribute_name(pc, *att);
    if (name == kIntensityName) {
      require_unsigned(*att, source, "intensity", false);
      check_attribute(*att, n, 1, source, "intensity");
      tile.cloud.enable(kIntensity);
      const double scale = m.intensity_scale;
      for_each_unsigned(*att, n, 1, [&](std::size_t i, int, std::uint32_t v) {
        tile.cloud.intensity[i] = static_cast<float>(v / scale);
      });
    } else if (name == kLabelName) {
      require_unsigned(*att, source, "label", false);
      check_attribute(*att, n, 1, source, "label");
      tile.cloud.enable(kLabel);
      for_each_unsigned(*att, n, 1, [&](std::size_t i, int, std::uint32_t v) {
        tile.cloud.label[i] = static_cast<std::uint16_t>(v);
      });
    } else if (name == kSessionName) {
      require_unsigned(*att, source, "session", true);
      check_attribute(*att, n, 1, source, "session");
      tile.has_session = true;
      tile.session.resize(n);
      for_each_unsigned(*att, n, 1,
                        [&](std::size_t i, int, std::uint32_t v) { tile.session[i] = v; });
    }
    // Other generic attributes (from other writers) are ignored.
  }
}

}  // namespace

TileQuantization plan_quantization(const PointCloud& cloud, const TileCodecOptions& options) {
  check_options(options);
  if (!cloud.origin.allFinite() || cloud.origin.cwiseAbs().maxCoeff() > kMaxOrigin) {
    throw InputError("tile codec", "tile origin is not a map position");
  }
  const Extent e = relative_extent(cloud);
  const double magnitude = std::max(e.min.cwiseAbs().maxCoeff(), e.max.cwiseAbs().maxCoeff());
  const double slack = float_slack(magnitude);
  TileQuantization q;
  if (options.step > 0.0) {
    q.step = options.step;
  } else {
    // Per-axis rounding of step/2 gives sqrt(3)/2 * step in 3D.
    q.step = 2.0 / std::sqrt(3.0) * (options.precision_m - slack);
    if (!(q.step > 0.0)) {
      throw InputError("tile codec", "precision " + std::to_string(options.precision_m) +
                                         " m is finer than float coordinates resolve in this tile");
    }
  }
  q.error_bound = std::sqrt(3.0) / 2.0 * q.step + slack;
  for (int a = 0; a < 3; ++a) {
    const double steps = std::floor((cloud.origin[a] + e.min[a] - options.grid_anchor[a]) / q.step);
    q.grid_origin[a] = options.grid_anchor[a] + steps * q.step - cloud.origin[a];
    // Far from the anchor, doubles cannot place the grid to a step: refuse
    // rather than quantise onto a grid that misses the points.
    if (!(q.grid_origin[a] <= e.min[a] + 0.5 * q.step &&
          q.grid_origin[a] >= e.min[a] - 1.5 * q.step)) {
      throw InputError("tile codec", "tile origin too far from the grid anchor for a " +
                                         std::to_string(q.step) + " step");
    }
  }
  const double span = ((e.max - q.grid_origin) / q.step).maxCoeff();
  // One spare step absorbs rounding of the grid origin and the float range.
  const double needed = std::ceil(span) + 1.0;
  q.bits = 1;
  while (q.bits <= kMaxQuantizationBits && std::exp2(q.bits) - 1.0 < needed) ++q.bits;
  if (q.bits > kMaxQuantizationBits) {
    throw InputError("tile codec", "tile extent needs more than " +
                                       std::to_string(kMaxQuantizationBits) +
                                       " quantisation bits at this precision");
  }
  return q;
}

namespace {

void check_encodable(const TilePoints& tile) {
  const PointCloud& cloud = tile.cloud;
  cloud.check_consistent();
  const std::size_t n = cloud.size();
  if (n > kMaxTilePoints) {
    throw InputError("tile codec", "a tile holds at most " + std::to_string(kMaxTilePoints) +
                                       " points, got " + std::to_string(n));
  }
  if (n == 0) {
    // Draco writes streams of zero points that its own decoder refuses.
    throw InputError("tile codec", "an empty tile cannot be encoded; store no tile instead");
  }
  if (tile.has_session && tile.session.size() != n) {
    throw InputError("tile codec", "session ids do not match the point count");
  }
}

// Everything decided before Draco runs: grid, method, stored values, order.
struct EncodingPlan {
  TileQuantization q;
  TileMethod method = TileMethod::kSequential;
  StoredAttributes stored;
  std::vector<std::uint32_t> order;
};

EncodingPlan plan_encoding(const TilePoints& tile, const TileCodecOptions& options) {
  check_encodable(tile);
  EncodingPlan plan;
  plan.q = plan_quantization(tile.cloud, options);
  plan.method = safe_method(options.method, plan.q, tile);
  plan.stored = stored_attributes(tile, options);
  plan.order = coding_order(plan.method, options, tile.cloud, plan.q, plan.stored);
  return plan;
}

// Which stored attributes go into the stream (positions always do).
struct AttributeSelection {
  bool rgb = true;
  bool intensity = true;
  bool label = true;
  bool session = true;
};

std::string encode_planned(const TilePoints& tile, const TileCodecOptions& options,
                           const EncodingPlan& plan, const AttributeSelection& select,
                           TileAttributeIds* ids) {
  TileAttributeIds written;
  const PointCloud& cloud = tile.cloud;
  const std::size_t n = cloud.size();
  const TileQuantization& q = plan.q;
  const StoredAttributes& stored = plan.stored;
  const std::vector<std::uint32_t>& order = plan.order;
  draco::PointCloud pc;
  pc.set_num_points(static_cast<std::uint32_t>(n));
  std::vector<std::uint8_t> bytes(n * 12);
  for (std::size_t i = 0; i < n; ++i)
    std::memcpy(bytes.data() + 12 * i, cloud.xyz[order[i]].data(), 12);
  written.position =
      add_attribute(pc, draco::GeometryAttribute::POSITION, 3, draco::DT_FLOAT32, bytes);

  auto metadata = std::make_unique<draco::GeometryMetadata>();
  metadata->AddEntryInt("waymark_tile", kCodecVersion);
  metadata->AddEntryDoubleArray("origin", {cloud.origin.x(), cloud.origin.y(), cloud.origin.z()});
  if (select.rgb && !stored.rgb.empty()) {
    const draco::DataType type = stored.rgb_scale == 0 ? draco::DT_UINT16 : draco::DT_UINT8;
    written.color = add_attribute(pc, draco::GeometryAttribute::COLOR, 3, type,
                                  pack_in_order(stored.rgb, 3, type, order));
    // Entries at their default (1) are left out: on small tiles metadata
    // is a noticeable part of the stream.
    if (stored.rgb_scale != 1) metadata->AddEntryInt("rgb_scale", stored.rgb_scale);
  }
  if (select.intensity && !stored.intensity.empty() && stored.intensity_scale != 1.0)
    metadata->AddEntryDouble("intensity_scale", stored.intensity_scale);
  pc.AddMetadata(std::move(metadata));
  // Generic attributes, named in their metadata; label and session in the
  // smallest unsigned type that holds them.
  const auto add_generic = [&](const std::vector<std::uint32_t>& values, draco::DataType type,
                               const char* name) {
    const int id = add_attribute(pc, draco::GeometryAttribute::GENERIC, 1, type,
                                 pack_in_order(values, 1, type, order));
    name_attribute(pc, id, name);
    return id;
  };
  if (select.intensity && !stored.intensity.empty()) {
    const draco::DataType type = smallest_unsigned(max_value(stored.intensity));
    written.intensity = add_generic(stored.intensity, type, kIntensityName);
    written.intensity_bytes = data_type_bytes(type);
  }
  if (select.label && !stored.label.empty()) {
    const draco::DataType type = smallest_unsigned(max_value(stored.label));
    written.label = add_generic(stored.label, type, kLabelName);
    written.label_bytes = data_type_bytes(type);
  }
  if (select.session && !stored.session.empty()) {
    const draco::DataType type = smallest_unsigned(max_value(stored.session));
    written.session = add_generic(stored.session, type, kSessionName);
    written.session_bytes = data_type_bytes(type);
  }

  draco::Encoder encoder;
  encoder.SetSpeedOptions(options.speed, options.speed);
  encoder.SetEncodingMethod(plan.method == TileMethod::kKdTree
                                ? draco::POINT_CLOUD_KD_TREE_ENCODING
                                : draco::POINT_CLOUD_SEQUENTIAL_ENCODING);
  const float grid_origin[3] = {static_cast<float>(q.grid_origin.x()),
                                static_cast<float>(q.grid_origin.y()),
                                static_cast<float>(q.grid_origin.z())};
  const double range = q.step * (std::exp2(q.bits) - 1.0);
  encoder.SetAttributeExplicitQuantization(draco::GeometryAttribute::POSITION, q.bits, 3,
                                           grid_origin, static_cast<float>(range));
  draco::EncoderBuffer buffer;
  const draco::Status status = encoder.EncodePointCloudToBuffer(pc, &buffer);
  if (!status.ok()) {
    throw InputError("tile codec", std::string("Draco encoding failed: ") + status.error_msg());
  }
  if (ids != nullptr) {
    // Report Draco's unique ids, which containers use, not our attribute slots.
    const auto unique = [&](int id) {
      return id < 0 ? -1 : static_cast<int>(pc.attribute(id)->unique_id());
    };
    *ids = written;
    ids->position = unique(written.position);
    ids->color = unique(written.color);
    ids->intensity = unique(written.intensity);
    ids->label = unique(written.label);
    ids->session = unique(written.session);
  }
  return std::string(buffer.data(), buffer.size());
}

}  // namespace

std::string encode_tile(const TilePoints& tile, const TileCodecOptions& options,
                        TileAttributeIds* ids) {
  return encode_planned(tile, options, plan_encoding(tile, options), {}, ids);
}

TileByteBreakdown measure_tile_bytes(const TilePoints& tile, const TileCodecOptions& options) {
  const EncodingPlan plan = plan_encoding(tile, options);
  TileByteBreakdown b;
  b.total = encode_planned(tile, options, plan, {}, nullptr).size();
  b.position = encode_planned(tile, options, plan, {false, false, false, false}, nullptr).size();
  const auto without = [&](AttributeSelection s) {
    return b.total - encode_planned(tile, options, plan, s, nullptr).size();
  };
  if (!plan.stored.rgb.empty()) b.rgb = without({false, true, true, true});
  if (!plan.stored.intensity.empty()) b.intensity = without({true, false, true, true});
  if (!plan.stored.label.empty()) b.label = without({true, true, false, true});
  if (!plan.stored.session.empty()) b.session = without({true, true, true, false});
  return b;
}

DracoStreamInfo inspect_draco(std::string_view bytes, const std::string& source) {
  ByteReader in(bytes, source);
  if (bytes.size() < 5 || bytes.substr(0, 5) != "DRACO")
    in.fail("not a Draco stream (no DRACO magic)");
  in.skip(5, "magic");
  DracoStreamInfo info;
  info.version_major = in.read_le<std::uint8_t>("Draco major version");
  info.version_minor = in.read_le<std::uint8_t>("Draco minor version");
  const auto geometry = in.read_le<std::uint8_t>("Draco geometry type");
  info.method = in.read_le<std::uint8_t>("Draco encoding method");
  const auto flags = in.read_le<std::uint16_t>("Draco flags");
  if (info.version_major != kDracoMajor || info.version_minor > kDracoMaxMinor) {
    in.fail("Draco bitstream version " + std::to_string(info.version_major) + "." +
            std::to_string(info.version_minor) + " is not supported (2.0-2.3 are)");
  }
  if (geometry != 0) in.fail("Draco stream holds a mesh, not a point cloud");
  if (info.method > 1)
    in.fail("unknown Draco point cloud encoding method " + std::to_string(info.method));
  // Before 2.3 the kd-tree method stored its values with sizes of its own
  // that Draco allocates for unchecked (a 32-point stream asked for 2 GiB);
  // every Draco release since 1.4 writes 2.3.
  if (info.method == 1 && info.version_minor < 3)
    in.fail(
        "Draco kd-tree streams older than bitstream 2.3 are not read (re-encode with Draco 1.4 or "
        "later)");
  info.has_metadata = (flags & kDracoMetadataFlag) != 0;
  if (info.has_metadata) skip_metadata(in);
  const auto points = in.read_le<std::int32_t>("Draco point count");
  if (points < 0 || static_cast<std::uint32_t>(points) > kMaxTilePoints) {
    in.fail("Draco point count " + std::to_string(points) + " outside 0.." +
            std::to_string(kMaxTilePoints));
  }
  info.points = static_cast<std::uint32_t>(points);
  read_attribute_descriptors(in, info);
  return info;
}

TilePoints decode_tile(std::string_view bytes, const std::string& source,
                       std::uint32_t max_points) {
  const DracoStreamInfo info = inspect_draco(bytes, source);
  if (info.points > max_points) {
    throw InputError(source, "Draco stream holds " + std::to_string(info.points) +
                                 " points, at most " + std::to_string(max_points) +
                                 " are accepted here");
  }
  draco::DecoderBuffer buffer;
  buffer.Init(bytes.data(), bytes.size());
  draco::Decoder decoder;
  decoder.SetSkipAttributeTransform(
      draco::GeometryAttribute::POSITION);  // see dequantise_positions
  std::unique_ptr<draco::PointCloud> pc;
  try {
    auto result = decoder.DecodePointCloudFromBuffer(&buffer);
    if (!result.ok()) {
      throw InputError(source, std::string("corrupt Draco tile: ") + result.status().error_msg());
    }
    pc = std::move(result).value();
  } catch (const std::bad_alloc&) {
    throw InputError(source, "corrupt Draco tile: decoding ran out of memory");
  } catch (const std::length_error&) {
    throw InputError(source, "corrupt Draco tile: impossible sizes");
  }
  if (pc == nullptr || pc->num_points() != info.points) {
    throw InputError(source, "corrupt Draco tile: point count differs from its header");
  }
  const TileMetadata m = read_tile_metadata(*pc, source);
  TilePoints tile;
  tile.cloud.origin = m.origin;
  tile.cloud.resize(info.points);
  read_positions(*pc, tile, source);
  read_color(*pc, m, tile, source);
  read_generic(*pc, m, tile, source);
  return tile;
}

}  // namespace waymark::tiles
