#pragma once
// The in-process mapping facade that the CLI, the tests, the benches and the
// server all drive (the server only translates RPCs into these calls).
//
//   MapBuilder builder(store_factory("sqlite:site.db"));
//   const map::MapInfo site = builder.open_map("site");
//   auto session = builder.open_session(site.id, "robot-7", {.profile = "spinning"});
//   for (const PointCloud& scan : scans) {
//     const ScanResult r = session->add_scan(scan);
//     if (r.durable) acknowledge(r.sequence);
//   }
//   session->close();                      // waits for re-tiling
//   builder.export_map(site.id, options);  // or into an ExportSink (an RPC stream)
//
// Thread rules. A MapStore connection is used by one thread at a time, so
// the builder opens one per user: its own (for the calls below, serialised
// by a lock), one per session (used by the session's thread) and one per
// map's worker. Any number of sessions, of one map or several, may add scans
// concurrently from different threads; map-level work of one map is
// serialised by its MapWorker (inline: on the committing thread, taking
// turns; background: on the worker's thread). Sessions must not outlive the
// builder.
#include <atomic>
#include <chrono>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "map/export.hpp"
#include "map/map_store.hpp"
#include "map/tile_builder.hpp"
#include "mapping/events.hpp"
#include "mapping/map_work.hpp"
#include "mapping/place_index.hpp"
#include "mapping/session.hpp"

namespace waymark::mapping {

struct ScanPoseInMap {
  std::int64_t sequence = 0;
  double timestamp = 0.0;
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();  // T_map_scan
};

// Opens a new connection to the same store on each call.
using StoreFactory = std::function<std::unique_ptr<map::MapStore>()>;

// A factory over map::open_map_store(uri, options). The first connection
// is opened (and the store created, when options.create) right away, so a
// store that cannot be opened fails here, naming it.
StoreFactory store_factory(const std::string& uri, const map::StoreOptions& options = {});

struct MapBuilderOptions {
  WorkMode mode = WorkMode::kInline;
  TilingPolicy tiling;
  map::TileBuilderOptions tiles;
  // The map-level stages of a map's worker, in order (place recognition,
  // loop verification, pose graph). None: keyframes are tiled, nothing more.
  std::function<std::vector<std::unique_ptr<KeyframeStage>>(map::MapId)> stages;
  // Replicas sharing the store (background mode on a backend with
  // MapOwnership): each map's worker competes for the map (SharedOwnership;
  // its reconnect and stages are filled in here), the builder hears the
  // other replicas' events through `listener` (publishing them on events())
  // and, every poll, starts workers for maps with work no one has done.
  std::optional<SharedOwnership> shared;
  std::function<std::unique_ptr<map::StoreListener>()> listener;
};

class MapBuilder {
 public:
  explicit MapBuilder(StoreFactory stores, MapBuilderOptions options = {});
  ~MapBuilder();
  MapBuilder(const MapBuilder&) = delete;
  MapBuilder& operator=(const MapBuilder&) = delete;

  // The store's location, as messages name it.
  std::string location();

  // The map at that address ("NAME" or "TENANT:NAME", map::find_map_at),
  // created with `tiling` when there is none (an existing map keeps the
  // tiling it was created with; a new one belongs to the named tenant).
  map::MapInfo open_map(const std::string& address, const map::TilingConfig& tiling = {});
  std::optional<map::MapInfo> find_map(const std::string& address);
  map::MapInfo get_map(map::MapId map);
  std::vector<map::MapInfo> list_maps();
  std::vector<map::SessionInfo> list_sessions(map::MapId map);

  // The session of that name in the map: resumed after its last durable
  // scan when it exists (its profile must match), created otherwise.
  std::unique_ptr<Session> open_session(map::MapId map, const std::string& name,
                                        const SessionOptions& options = {});

  // The pose of every scan of a session held in the store (T_map_scan, by
  // sequence number), each following its keyframe's optimised pose; a
  // session without recorded scans gives its keyframes' poses. Throws
  // InputError when the session is not in the map.
  std::vector<ScanPoseInMap> scan_poses(map::MapId map, map::SessionId session);

  std::size_t keyframe_count(map::MapId map, map::SessionId session);

  // Where in the map `scan` was taken (re-localisation): verified matches,
  // best first, each with T_map_scan; empty when nothing verifies.
  std::vector<PlaceMatch> query_place(map::MapId map, const PointCloud& scan, int top_k = 5);

  // Waits for the map's queued work and re-tiles what is dirty.
  void flush(map::MapId map);
  // Flushes every map that has a worker, all at once, until `deadline`; the
  // workers not done by then abandon what is left (MapWorker::abandon).
  // Returns the maps that did not finish. For the end of the builder's work
  // (a server's drain): from the call on, a shared store's replica starts no
  // worker and takes no map, and after it every worker has abandoned its
  // work, so what the replica does until it goes is bounded by `deadline`.
  std::vector<map::MapId> flush_all_until(std::chrono::steady_clock::time_point deadline);
  MapWorkStats work_stats(map::MapId map);
  // The maps this builder has a worker for (on a shared store: owning or
  // competing for them), by id.
  std::vector<map::MapId> maps_with_workers();

  // Exports to options.out (a file or a directory), or into a sink.
  map::ExportStats export_map(map::MapId map, const map::ExportOptions& options);
  map::ExportStats export_map(map::MapId map, const map::ExportOptions& options,
                              map::ExportSink& sink);

  EventBus& events() { return events_; }

 private:
  MapWorker& worker(map::MapId map);
  MapWorker* worker_unless_draining(map::MapId map);  // null once draining
  MapWorker& worker_locked(map::MapId map);           // under mutex_
  MapWorker* existing_worker(map::MapId map);  // null when this replica has none
  bool is_layer_map(map::MapId map);
  void remember_layer_maps(const std::vector<map::MapInfo>& maps);  // under mutex_
  void follow_replicas();
  void adopt_orphans();
  void note_seen(const MapEvent& event);
  void replay_missed();

  StoreFactory stores_;
  MapBuilderOptions options_;
  EventBus events_;
  std::mutex mutex_;  // guards store_, workers_, places_ and layer_maps_
  std::unique_ptr<map::MapStore> store_;
  std::map<map::MapId, std::unique_ptr<MapWorker>> workers_;
  std::map<map::MapId, std::unique_ptr<PlaceIndex>> places_;
  std::map<map::MapId, bool> layer_maps_;  // guarded by mutex_: is the map an aerial layer
  std::atomic<bool> stopping_{false};
  bool draining_ = false;  // guarded by mutex_: flush_all_until was called
  std::thread follower_;  // shared store: the other replicas' events, orphaned maps
  // Shared store: per map, the newest map version whose tiles this
  // replica's watchers have been told of (a reconnected listener replays
  // what is newer from the store).
  std::mutex seen_mutex_;
  std::map<map::MapId, std::int64_t> seen_version_;
  std::optional<EventBus::Subscription> seen_subscription_;
};

}  // namespace waymark::mapping
