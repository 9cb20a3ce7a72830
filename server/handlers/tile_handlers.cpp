#include "handlers/tile_handlers.hpp"

#include <chrono>
#include <condition_variable>
#include <deque>
#include <mutex>

#include "common/error.hpp"
#include "map/export.hpp"
#include "mapping/aerial_map.hpp"
#include "rpc_error.hpp"

namespace waymark::server {

namespace {

// The map whose tiles a request means: the map itself, or its aerial layer.
map::MapInfo tile_source(map::MapStore& store, const map::MapInfo& found,
                         const std::string& layer) {
  if (layer.empty()) return found;
  if (layer != "aerial") {
    throw InvalidRequest("layer '" + layer + "' is unknown: use \"\" (the map) or \"aerial\"");
  }
  const auto aerial = mapping::find_aerial_layer(store, found);
  if (!aerial) {
    throw RpcError(grpc::StatusCode::NOT_FOUND,
                   "map '" + found.name +
                       "' has no aerial layer (AlignAerialToMap with keep_layer keeps one)");
  }
  return *aerial;
}

}  // namespace

void ListTilesHandler::handle(const Principal& who, const pb::ListTilesRequest& request,
                              pb::ListTilesResponse* reply) {
  if (request.since_version() < 0) throw InvalidRequest("since_version must be >= 0");
  auto store = context_.stores().lease();
  const map::MapInfo found =
      tile_source(*store, resolve_map(*store, who, request.map()), request.layer());
  reply->set_map_version(found.version);
  if (!request.layer().empty()) reply->set_layer_id(found.id);
  for (const map::TileMeta& t : store->list_tiles(found.id)) {
    if (t.version > request.since_version()) to_proto(t, reply->add_tiles());
  }
}

void GetTileHandler::handle(const Principal& who, const pb::GetTileRequest& request,
                            pb::Tile* reply) {
  if (!request.has_key()) throw InvalidRequest("key is missing: name the tile (x, y, z, level)");
  const tiles::TileKey key = from_proto(request.key(), "key");
  auto store = context_.stores().lease();
  const map::MapInfo found =
      tile_source(*store, resolve_map(*store, who, request.map()), request.layer());
  std::optional<map::TileRecord> tile = store->get_tile(found.id, key);
  if (!tile) {
    throw RpcError(grpc::StatusCode::NOT_FOUND,
                   "map '" + found.name + "' has no tile at x " + std::to_string(key.cell.x) +
                       " y " + std::to_string(key.cell.y) + " z " + std::to_string(key.cell.z) +
                       " level " + std::to_string(key.level) + " (ListTiles names them)");
  }
  to_proto(tile->meta, reply->mutable_info());
  if (request.if_version_not() != 0 && request.if_version_not() == tile->meta.version) {
    reply->set_unchanged(true);
    return;
  }
  reply->set_draco(std::move(tile->data));
}

namespace {

// Writes an export into the RPC stream, one message per chunk.
class StreamSink final : public map::ExportSink {
 public:
  explicit StreamSink(ExportMapHandler::Stream& stream) : stream_(stream) {}

  void begin_file(const std::string& relative_path, std::uint64_t bytes) override {
    next_.Clear();
    next_.set_path(relative_path);
    next_.set_file_bytes(bytes);
    started_ = true;
  }
  void write(std::string_view chunk) override {
    if (!started_) next_.Clear();
    next_.set_data(std::string(chunk));
    send();
    started_ = false;
  }
  void end_file() override {
    if (!started_) next_.Clear();
    next_.set_end_of_file(true);
    send();
    started_ = false;
  }

 private:
  void send() {
    if (!stream_.Write(next_)) {
      throw RpcError(grpc::StatusCode::CANCELLED, "the client stopped reading the export");
    }
    next_.Clear();
  }

  ExportMapHandler::Stream& stream_;
  pb::ExportChunk next_;
  bool started_ = false;
};

}  // namespace

void ExportMapHandler::handle(const Principal& who, const pb::ExportMapRequest& request,
                              Stream& stream) {
  map::ExportOptions options;
  const std::string format = request.format().empty() ? "las" : request.format();
  const auto chosen = map::export_format_from_name(format);
  if (!chosen)
    throw InvalidRequest("format '" + format + "' is unknown: use las, ply, pcd, drc or 3dtiles");
  options.format = *chosen;
  const std::string frame = request.frame().empty() ? "map" : request.frame();
  if (frame == "map" || frame == "enu") {
    options.coordinates = map::ExportCoordinates::kMap;
  } else if (frame == "utm") {
    options.coordinates = map::ExportCoordinates::kUtm;
  } else {
    throw InvalidRequest("frame '" + frame + "' is unknown: use map, enu or utm");
  }
  if (options.coordinates == map::ExportCoordinates::kUtm &&
      (options.format == map::ExportFormat::kDrc ||
       options.format == map::ExportFormat::k3dTiles)) {
    // Tiles stay in the map frame: 3D Tiles georeference themselves with the
    // root transform (ENU to Earth-centred), drc with tiles.json's origin.
    throw InvalidRequest("frame 'utm' applies to las, ply and pcd; " + format +
                         " tiles stay in the map frame and carry the geodetic origin"
                         " themselves: export them with frame map");
  }
  if (request.max_level() < -1) throw InvalidRequest("max_level must be >= -1 (-1: all levels)");
  options.filter.max_level = request.all_levels() ? -1 : request.max_level();
  auto store = context_.stores().lease();
  const map::MapInfo found = resolve_map(*store, who, request.map());
  if (options.coordinates == map::ExportCoordinates::kUtm && !found.origin) {
    throw RpcError(grpc::StatusCode::FAILED_PRECONDITION,
                   "map '" + found.name +
                       "' has no geodetic origin yet, so no UTM frame; export"
                       " with frame map, or give it an origin (GNSS, or SessionStart.origin)");
  }
  if (!request.exclude_aerial()) {
    if (const auto layer = mapping::find_aerial_layer(*store, found))
      options.layers.emplace_back(layer->id, "aerial");
  }
  // On a leased connection rather than the builder's own, so that a slow
  // reader holds up nobody else.
  StreamSink sink(stream);
  map::ExportStats stats;
  try {
    stats = map::export_map(*store, found.id, options, sink);
  } catch (const InputError& e) {
    throw RpcError(grpc::StatusCode::FAILED_PRECONDITION, e.what());
  }
  pb::ExportChunk done;
  done.set_done(true);
  done.set_points(stats.points);
  done.set_bytes(stats.bytes);
  done.set_tiles(stats.tiles);
  stream.Write(done);
}

namespace {

// A watcher's queue of events, fed by the EventBus on the publishing thread.
struct WatchQueue {
  std::mutex mutex;
  std::condition_variable changed;
  std::deque<pb::MapEvent> events;
  bool overflowed = false;
};

}  // namespace

void WatchMapHandler::handle(const Principal& who, const pb::WatchMapRequest& request,
                             Stream& stream, const std::function<bool()>& cancelled) {
  map::MapInfo found;
  {
    auto store = context_.stores().lease();
    found = resolve_map(*store, who, request.map());
  }
  constexpr std::size_t kMaxQueued = 1024;
  auto queue = std::make_shared<WatchQueue>();
  const map::MapId map_id = found.id;
  const bool keyframes = request.keyframes();
  // The handler copies the event and returns (it runs on a session's or a
  // map worker's thread).
  const auto subscription = context_.builder().events().subscribe(
      [queue, map_id, keyframes](const mapping::MapEvent& event) {
        pb::MapEvent out;
        if (const auto* tiles = std::get_if<mapping::TilesChanged>(&event)) {
          if (tiles->map != map_id) return;
          out.set_version(tiles->map_version);
          for (const map::TileChange& change : tiles->tiles) {
            pb::TileInfo* info = out.add_changed_tiles();
            to_proto(change.key, info->mutable_key());
            info->set_version(change.version);  // 0: the tile was removed
          }
        } else if (const auto* poses = std::get_if<mapping::PosesOptimised>(&event)) {
          if (poses->map != map_id) return;
          for (const auto& [id, pose] : poses->poses) {
            pb::PoseUpdate* update = out.add_poses_updated();
            update->set_keyframe_id(id);
            to_proto(pose, update->mutable_pose());
          }
        } else if (const auto* kf = std::get_if<mapping::KeyframeCommitted>(&event)) {
          if (kf->map != map_id || !keyframes) return;
          pb::KeyframeEvent* k = out.mutable_keyframe();
          k->set_keyframe_id(kf->keyframe);
          k->set_session_id(kf->session);
          k->set_sequence(kf->sequence);
          k->set_timestamp_s(kf->timestamp);
          to_proto(kf->pose, k->mutable_pose());
        }
        {
          const std::lock_guard lock(queue->mutex);
          if (queue->events.size() >= kMaxQueued) {
            queue->overflowed = true;
          } else {
            queue->events.push_back(std::move(out));
          }
        }
        queue->changed.notify_all();
      });
  struct Unsubscribe {
    mapping::EventBus& bus;
    mapping::EventBus::Subscription id;
    ~Unsubscribe() { bus.unsubscribe(id); }
  } unsubscribe{context_.builder().events(), subscription};

  for (;;) {
    std::deque<pb::MapEvent> ready;
    bool overflowed = false;
    {
      std::unique_lock lock(queue->mutex);
      queue->changed.wait_for(lock, std::chrono::milliseconds(200),
                              [&] { return !queue->events.empty() || queue->overflowed; });
      ready.swap(queue->events);
      overflowed = queue->overflowed;
    }
    for (const pb::MapEvent& event : ready) {
      if (!stream.Write(event)) return;  // the client went away
    }
    if (overflowed) {
      throw RpcError(grpc::StatusCode::RESOURCE_EXHAUSTED,
                     "this watcher fell more than 1024 events behind; ListTiles with the last"
                     " version seen, then watch again");
    }
    if (cancelled()) return;
    if (context_.draining()) {
      throw RpcError(grpc::StatusCode::UNAVAILABLE,
                     "the server is shutting down; watch again after it restarts");
    }
  }
}

}  // namespace waymark::server
