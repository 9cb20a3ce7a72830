#include "handlers/aerial_handlers.hpp"

#include <bit>
#include <cmath>
#include <cstring>
#include <string>

#include "common/error.hpp"
#include "mapping/aerial_map.hpp"
#include "rpc_error.hpp"

namespace waymark::server {

namespace {

// The UAV cloud as it arrives, chunk by chunk, checked as it comes.
class UavCloud {
 public:
  UavCloud(const pb::AlignAerialToMapRequest& first, std::size_t max_points)
      : max_points_(max_points) {
    const Vec3d offset(first.offset_x(), first.offset_y(), first.offset_z());
    if (!offset.allFinite()) throw InvalidRequest("offset_x/y/z must be finite numbers");
    cloud_.origin = offset;
  }

  void add(const pb::AlignAerialToMapRequest& chunk) {
    static_assert(std::endian::native == std::endian::little, "packed arrays are little-endian");
    const std::string where = "chunk " + std::to_string(chunk.chunk_index());
    if (chunk.chunk_index() != next_chunk_) {
      throw InvalidRequest(where + " arrives where chunk " + std::to_string(next_chunk_) +
                           " is due: send chunks 0, 1, 2, ... in order, one per message");
    }
    ++next_chunk_;
    const std::size_t n = chunk.point_count();
    if (cloud_.size() + n > max_points_) {
      throw InvalidRequest(where + ": the cloud passes " + std::to_string(max_points_) +
                               " points, the most the server aligns; thin it first",
                           /*limit=*/true);
    }
    expect_bytes(chunk.xyz(), n * 12, where + ".xyz");
    const bool rgb = !chunk.rgb().empty();
    const bool intensity = !chunk.intensity().empty();
    if (rgb) expect_bytes(chunk.rgb(), n * 6, where + ".rgb");
    if (intensity) expect_bytes(chunk.intensity(), n * 4, where + ".intensity");
    // Every chunk must carry the same optional fields as the first with points.
    const std::uint32_t fields = (rgb ? kRgb : 0u) | (intensity ? kIntensity : 0u);
    if (n > 0 && cloud_.empty()) {
      cloud_.enable(fields);
    } else if (n > 0 && fields != (cloud_.fields & (kRgb | kIntensity))) {
      throw InvalidRequest(where + ": rgb and intensity must be sent with every chunk or none");
    }
    const std::size_t base = cloud_.size();
    cloud_.resize(base + n);
    for (std::size_t i = 0; i < n; ++i) {
      float v[3];
      std::memcpy(v, chunk.xyz().data() + i * 12, 12);
      const Vec3f p(v[0], v[1], v[2]);
      if (!p.allFinite()) {
        throw InvalidRequest(where + ": point " + std::to_string(i) +
                             " has a NaN or infinite coordinate (drop such points before sending)");
      }
      cloud_.xyz[base + i] = p;
      if (rgb) std::memcpy(cloud_.rgb[base + i].data(), chunk.rgb().data() + i * 6, 6);
      if (intensity) {
        float value = 0;
        std::memcpy(&value, chunk.intensity().data() + i * 4, 4);
        if (!std::isfinite(value))
          throw InvalidRequest(where + ".intensity: point " + std::to_string(i) + " is not finite");
        cloud_.intensity[base + i] = value;
      }
    }
  }

  std::uint32_t chunks() const { return next_chunk_; }
  const PointCloud& cloud() const { return cloud_; }

 private:
  static void expect_bytes(const std::string& bytes, std::size_t expected,
                           const std::string& field) {
    if (bytes.size() != expected) {
      throw InvalidRequest(field + " holds " + std::to_string(bytes.size()) +
                           " bytes, point_count needs " + std::to_string(expected));
    }
  }

  std::size_t max_points_;
  std::uint32_t next_chunk_ = 0;
  PointCloud cloud_;
};

void fill_alignment(const mapping::AerialMapResult& r, std::size_t uav_points,
                    pb::AlignAerialToMapResponse* reply) {
  to_proto(r.alignment.transform, reply->mutable_transform());
  reply->set_scale(r.alignment.scale);
  reply->set_matches(r.alignment.matches);
  reply->set_converged(r.alignment.converged);
  reply->set_reason(r.alignment.reason);
  reply->set_method(r.alignment.method);
  reply->set_ms(r.alignment.ms);
  reply->set_uav_points(uav_points);
  reply->set_map_points(r.map_points);
  reply->set_map_levels(static_cast<std::uint32_t>(r.map_levels));
  reply->set_map_version(r.map_version);
  reply->set_candidate_matches(r.alignment.candidate_matches);
  reply->set_uav_keypoints(r.alignment.source_keypoints);
  reply->set_map_keypoints(r.alignment.target_keypoints);
  reply->set_correlation(r.alignment.correlation);
  reply->set_fitness(r.alignment.fitness);
  reply->set_rms(r.alignment.rms);
  reply->set_observability(r.alignment.observability);
}

}  // namespace

void AlignAerialToMapHandler::handle(const Principal& who, Stream& stream,
                                     pb::AlignAerialToMapResponse* reply) {
  pb::AlignAerialToMapRequest message;
  if (!stream.Read(&message)) {
    throw InvalidRequest("the stream carried no message: the first names the map");
  }
  const bool keep = message.keep_layer();
  if (keep && who.role < map::KeyRole::kIngest) {
    throw RpcError(grpc::StatusCode::PERMISSION_DENIED,
                   "keep_layer writes the map's aerial layer: it needs a key with role ingest"
                   " or higher; key " +
                       who.key_id + " has role read");
  }
  const CallSlots::Held slot = context_.aerial_slots().try_take();
  if (!slot) {
    throw RpcError(grpc::StatusCode::RESOURCE_EXHAUSTED,
                   std::to_string(context_.aerial_slots().max()) +
                       " aerial alignments are running, the most this server runs at once (each"
                       " holds its whole UAV cloud): retry when one has finished");
  }
  auto store = context_.stores().lease();
  const map::MapInfo found = resolve_map(*store, who, message.map());
  // A UAV cloud may be far larger than a scan; memory bounds it.
  UavCloud uav(message, std::size_t{8} * context_.limits().max_points_per_scan);
  bool complete = false;
  do {
    uav.add(message);
    complete = message.last();
  } while (!complete && stream.Read(&message));
  if (!complete) {
    throw InvalidRequest("the stream ended after chunk " + std::to_string(uav.chunks() - 1) +
                         " without a chunk marked last: the cloud may be incomplete");
  }
  if (uav.cloud().empty()) throw InvalidRequest("the UAV cloud has no points");

  mapping::AerialMapResult result;
  try {
    result = mapping::align_aerial_to_map(*store, found, uav.cloud());
  } catch (const InputError& e) {
    throw RpcError(grpc::StatusCode::FAILED_PRECONDITION, e.what());
  }
  fill_alignment(result, uav.cloud().size(), reply);
  if (!keep || !result.alignment.converged) return;
  const mapping::AerialLayerInfo layer =
      mapping::keep_aerial_layer(*store, found, uav.cloud(), result.alignment.transform);
  reply->set_layer_kept(true);
  reply->set_layer_id(layer.layer.id);
  reply->set_layer_version(layer.layer.version);
  reply->set_layer_tiles(layer.tiling.tiles_written);
  reply->set_layer_points(layer.points);
}

}  // namespace waymark::server
