#pragma once
// What a map tells those who watch it: keyframes committed, poses moved by
// the optimiser, tiles rewritten (with their new versions). WatchMap and the
// web page push these; tests and the CLI count them.
#include <Eigen/Geometry>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <utility>
#include <variant>
#include <vector>

#include "map/map_types.hpp"
#include "map/tile_builder.hpp"

namespace waymark::mapping {

// A keyframe is durable in the store.
struct KeyframeCommitted {
  map::MapId map = 0;
  map::SessionId session = 0;
  map::KeyframeId keyframe = 0;
  std::int64_t sequence = 0;  // the scan that became the keyframe
  double timestamp = 0.0;
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();  // T_map_keyframe
  // The odometry edge from the session's previous keyframe, when there is one.
  std::optional<map::Edge> odometry_edge;
};

// Map-level work moved keyframes (loop closure, GNSS); the poses are durable.
struct PosesOptimised {
  map::MapId map = 0;
  std::vector<std::pair<map::KeyframeId, Eigen::Isometry3d>> poses;  // T_map_keyframe
};

// Tiles were rebuilt; each carries the version it now has in the store.
struct TilesChanged {
  map::MapId map = 0;
  std::int64_t map_version = 0;
  std::vector<map::TileChange> tiles;
};

using MapEvent = std::variant<KeyframeCommitted, PosesOptimised, TilesChanged>;

// Subscribers of all maps' events. Thread-safe. A handler runs on the thread
// that published the event (a session's caller, a map's worker), so it must
// be quick and must not call back into the MapBuilder: copy the event into a
// queue of your own (as a WatchMap stream does).
class EventBus {
 public:
  using Handler = std::function<void(const MapEvent&)>;
  using Subscription = std::uint64_t;

  Subscription subscribe(Handler handler);
  // Once this returns the handler runs no more: a delivery to it still
  // running on another thread is waited for, so what the handler uses may
  // be destroyed right after. A handler may unsubscribe itself (its own
  // delivery is not waited for).
  void unsubscribe(Subscription subscription);
  void publish(const MapEvent& event) const;

 private:
  bool begin_delivery(Subscription subscription) const;
  void end_delivery(Subscription subscription) const;
  bool delivering_elsewhere(Subscription subscription) const;  // under mutex_

  mutable std::mutex mutex_;
  mutable std::condition_variable delivered_;
  Subscription next_ = 1;
  std::map<Subscription, Handler> handlers_;
  // Deliveries running now: to which handler, on which thread.
  mutable std::multimap<Subscription, std::thread::id> delivering_;
};

// Events as text, for the replicas that share a store (MapOwnership::notify,
// StoreListener): one event may take several payloads, each under
// kMaxPayloadBytes (PostgreSQL's NOTIFY takes 8000). A keyframe's odometry
// edge is not carried (the owner reads it from the store).
inline constexpr std::size_t kMaxPayloadBytes = 7000;
std::vector<std::string> encode_remote_event(const MapEvent& event);
// nullopt for a payload that is not an event of this build (other versions
// of the server may share the channel during a rolling update).
std::optional<MapEvent> decode_remote_event(const std::string& payload);

}  // namespace waymark::mapping
