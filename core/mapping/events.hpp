#pragma once
// What a map tells those who watch it: keyframes committed, poses moved by
// the optimiser, tiles rewritten (with their new versions). WatchMap and the
// web page push these; tests and the CLI count them.
#include <Eigen/Geometry>
#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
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
  void unsubscribe(Subscription subscription);
  void publish(const MapEvent& event) const;

 private:
  mutable std::mutex mutex_;
  Subscription next_ = 1;
  std::map<Subscription, Handler> handlers_;
};

}  // namespace waymark::mapping
