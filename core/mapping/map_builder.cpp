#include "mapping/map_builder.hpp"

#include <algorithm>
#include <chrono>
#include <exception>
#include <memory>
#include <thread>
#include <utility>

#include "common/error.hpp"
#include "mapping/aerial_map.hpp"

namespace waymark::mapping {

StoreFactory store_factory(const std::string& uri, const map::StoreOptions& options) {
  map::open_map_store(uri, options);  // creates it, or names what is wrong with it
  map::StoreOptions existing = options;
  existing.create = false;
  return [uri, existing] { return map::open_map_store(uri, existing); };
}

MapBuilder::MapBuilder(StoreFactory stores, MapBuilderOptions options)
    : stores_(std::move(stores)), options_(std::move(options)), store_(stores_()) {
  if (options_.shared && options_.mode == WorkMode::kBackground && store_->ownership() != nullptr) {
    // What exists now is what watchers start from; what they are told of
    // from here on moves the mark (replay_missed).
    for (const map::MapInfo& m : store_->list_maps()) seen_version_[m.id] = m.version;
    seen_subscription_ = events_.subscribe([this](const MapEvent& event) { note_seen(event); });
    follower_ = std::thread([this] { follow_replicas(); });
  }
}

// Workers finish their queues before the builder's connection goes.
MapBuilder::~MapBuilder() {
  stopping_ = true;
  if (follower_.joinable()) follower_.join();
  if (seen_subscription_) events_.unsubscribe(*seen_subscription_);
  workers_.clear();
}

// The other replicas' events reach this replica's watchers and, for a map
// this replica owns, its worker; a reconnected listener may have missed
// some, so every map with work no one has done gets a worker here (which
// takes the map when no one owns it, and catches up from the store).
void MapBuilder::follow_replicas() {
  using Clock = std::chrono::steady_clock;
  const auto poll = std::chrono::duration_cast<Clock::duration>(
      std::chrono::duration<double>(options_.shared->poll_seconds));
  std::unique_ptr<map::StoreListener> listener;
  auto next_scan = Clock::now();
  while (!stopping_) {
    try {
      if (!listener && options_.listener) listener = options_.listener();
      map::StoreListener::Batch batch;
      if (listener) {
        batch = listener->wait(0.2);
      } else {
        std::this_thread::sleep_for(std::chrono::milliseconds(200));
      }
      if (batch.reconnected) replay_missed();
      for (const std::string& payload : batch.payloads) {
        const std::optional<MapEvent> event = decode_remote_event(payload);
        if (!event) continue;
        events_.publish(*event);
        if (const auto* keyframe = std::get_if<KeyframeCommitted>(&*event)) {
          MapWorker* work =
              is_layer_map(keyframe->map) ? nullptr : worker_unless_draining(keyframe->map);
          if (work != nullptr) work->keyframe_committed(*keyframe);
        } else if (const auto* moved = std::get_if<PosesOptimised>(&*event)) {
          if (MapWorker* work = existing_worker(moved->map)) work->note_moved(moved->poses);
        }
      }
      if (batch.reconnected || Clock::now() >= next_scan) {
        adopt_orphans();
        next_scan = Clock::now() + poll;
      }
    } catch (const std::exception& e) {
      // The store is away (or the listener could not connect): try again.
      if (options_.shared->log) options_.shared->log(std::string("replica events: ") + e.what());
      listener.reset();
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
  }
}

void MapBuilder::note_seen(const MapEvent& event) {
  const auto* tiles = std::get_if<TilesChanged>(&event);
  if (tiles == nullptr) return;
  const std::lock_guard lock(seen_mutex_);
  std::int64_t& seen = seen_version_[tiles->map];
  seen = std::max(seen, tiles->map_version);
}

// A listener that lost its connection missed the notifications sent until
// it listened again: the store says what changed meanwhile. Every tile newer
// than the last version watchers were told of goes out as one TilesChanged,
// and every keyframe's stored pose as one PosesOptimised (poses carry no
// version, so a map that moved at all sends them all), so watchers converge
// on the store. Notifications heard after the reconnect may repeat some of
// it; a watcher takes a tile version or pose twice without harm. (A tile
// removed meanwhile leaves no row to replay.)
void MapBuilder::replay_missed() {
  std::vector<MapEvent> missed;
  {
    const std::lock_guard lock(mutex_);
    for (const map::MapInfo& m : store_->list_maps()) {
      std::int64_t seen = 0;
      {
        const std::lock_guard seen_lock(seen_mutex_);
        const auto it = seen_version_.find(m.id);
        if (it != seen_version_.end()) seen = it->second;
      }
      if (m.version <= seen) continue;
      TilesChanged tiles{m.id, m.version, {}};
      for (const map::TileMeta& t : store_->list_tiles(m.id)) {
        if (t.version > seen) tiles.tiles.push_back({t.key, t.version, false});
      }
      PosesOptimised poses{m.id, {}};
      for (const map::KeyframeMeta& k : store_->list_keyframes(m.id))
        poses.poses.emplace_back(k.id, k.pose);
      if (!poses.poses.empty()) missed.emplace_back(std::move(poses));
      if (!tiles.tiles.empty()) missed.emplace_back(std::move(tiles));
      const std::lock_guard seen_lock(seen_mutex_);
      std::int64_t& mark = seen_version_[m.id];
      mark = std::max(mark, m.version);
    }
  }
  for (const MapEvent& event : missed) {
    events_.publish(event);
    // Sessions here of a map another replica works follow its poses.
    const auto* moved = std::get_if<PosesOptimised>(&event);
    MapWorker* work = moved != nullptr ? existing_worker(moved->map) : nullptr;
    if (work != nullptr && !work->stats().owner) work->note_moved(moved->poses);
  }
}

void MapBuilder::adopt_orphans() {
  std::vector<map::MapId> due;
  {
    const std::lock_guard lock(mutex_);
    if (draining_) return;  // a draining replica takes no new map
    const std::vector<map::MapInfo> maps = store_->list_maps();
    remember_layer_maps(maps);
    for (const map::MapInfo& m : maps) {
      // An aerial layer is tiled by the call that keeps it and has no
      // keyframe work: no replica adopts it.
      if (workers_.count(m.id) != 0 || is_layer_map_name(m.name)) continue;
      if (!store_->unworked_keyframes(m.id).empty() || !store_->untiled_keyframes(m.id).empty())
        due.push_back(m.id);
    }
  }
  for (const map::MapId map : due) worker_unless_draining(map);
}

std::string MapBuilder::location() {
  const std::lock_guard lock(mutex_);
  return store_->location();
}

std::size_t MapBuilder::keyframe_count(map::MapId map, map::SessionId session) {
  const std::lock_guard lock(mutex_);
  map::KeyframeFilter filter;
  filter.session = session;
  return store_->list_keyframes(map, filter).size();
}

map::MapInfo MapBuilder::open_map(const std::string& address, const map::TilingConfig& tiling) {
  const std::lock_guard lock(mutex_);
  if (auto existing = map::find_map_at(*store_, address)) return *existing;
  // A new map: of the tenant the address names (which must exist), else of none.
  const map::MapAddress parts = map::split_map_address(address);
  std::optional<map::TenantId> tenant;
  if (parts.tenant && !parts.tenant->empty()) tenant = store_->find_tenant(*parts.tenant)->id;
  try {
    return store_->create_map(parts.name, tiling, tenant);
  } catch (const InputError&) {
    // Another replica sharing the store created it meanwhile.
    if (auto made = store_->find_map(parts.name, tenant)) return *made;
    throw;
  }
}

std::optional<map::MapInfo> MapBuilder::find_map(const std::string& address) {
  const std::lock_guard lock(mutex_);
  return map::find_map_at(*store_, address);
}

map::MapInfo MapBuilder::get_map(map::MapId map) {
  const std::lock_guard lock(mutex_);
  return store_->get_map(map);
}

std::vector<map::MapInfo> MapBuilder::list_maps() {
  const std::lock_guard lock(mutex_);
  return store_->list_maps();
}

std::vector<map::SessionInfo> MapBuilder::list_sessions(map::MapId map) {
  const std::lock_guard lock(mutex_);
  return store_->list_sessions(map);
}

std::unique_ptr<Session> MapBuilder::open_session(map::MapId map, const std::string& name,
                                                  const SessionOptions& options) {
  map::SessionInfo info;
  {
    const std::lock_guard lock(mutex_);
    store_->get_map(map);  // an unknown map is an error naming the store
    std::optional<map::SessionInfo> existing;
    for (const map::SessionInfo& s : store_->list_sessions(map)) {
      if (s.name == name) existing = s;
    }
    if (existing && existing->sensor != options.profile) {
      throw InputError(store_->location(), "session '" + name + "' of this map was recorded with " +
                                               "the " + existing->sensor + " profile, not " +
                                               options.profile);
    }
    info = existing ? *existing : store_->create_session(map, name, options.profile);
  }
  MapWorker& work = worker(map);
  const SharedOwnership* shared = options_.shared ? &*options_.shared : nullptr;
  return std::unique_ptr<Session>(new Session(stores_(), info, options, work, events_, shared));
}

MapWorker* MapBuilder::existing_worker(map::MapId map) {
  const std::lock_guard lock(mutex_);
  const auto it = workers_.find(map);
  return it == workers_.end() ? nullptr : it->second.get();
}

// Whether a map id is a layer never changes, so the row is read once per
// map: every keyframe notification asks, under the builder's lock.
bool MapBuilder::is_layer_map(map::MapId map) {
  const std::lock_guard lock(mutex_);
  if (const auto known = layer_maps_.find(map); known != layer_maps_.end()) return known->second;
  try {
    const bool layer = is_layer_map_name(store_->get_map(map).name);
    layer_maps_[map] = layer;
    return layer;
  } catch (const InputError&) {
    return false;  // deleted meanwhile (not remembered): its worker finds that out
  }
}

// The whole list of maps, as a poll reads it: it replaces what was known, so
// a deleted map leaves no entry behind (an id the store gave again, as
// SQLite may, would otherwise keep its old map's answer).
void MapBuilder::remember_layer_maps(const std::vector<map::MapInfo>& maps) {
  layer_maps_.clear();
  for (const map::MapInfo& m : maps) layer_maps_[m.id] = is_layer_map_name(m.name);
}

MapWorker& MapBuilder::worker(map::MapId map) {
  const std::lock_guard lock(mutex_);
  return worker_locked(map);
}

// The follower's way to a map's worker: none once the builder drains, so a
// replica's drain ends with the workers it had when it began.
MapWorker* MapBuilder::worker_unless_draining(map::MapId map) {
  const std::lock_guard lock(mutex_);
  if (draining_) return nullptr;
  return &worker_locked(map);
}

std::vector<map::MapId> MapBuilder::maps_with_workers() {
  const std::lock_guard lock(mutex_);
  std::vector<map::MapId> maps;
  for (const auto& [id, work] : workers_) maps.push_back(id);
  return maps;
}

MapWorker& MapBuilder::worker_locked(map::MapId map) {
  auto& slot = workers_[map];
  if (!slot) {
    std::vector<std::unique_ptr<KeyframeStage>> stages;
    if (options_.stages) stages = options_.stages(map);
    std::optional<SharedOwnership> shared = options_.shared;
    if (shared) {
      shared->reconnect = stores_;
      shared->stages = [this, map] {
        return options_.stages ? options_.stages(map)
                               : std::vector<std::unique_ptr<KeyframeStage>>{};
      };
    }
    slot = std::make_unique<MapWorker>(stores_(), map, std::move(stages), options_.mode,
                                       options_.tiling, options_.tiles, events_, std::move(shared));
  }
  return *slot;
}

std::vector<ScanPoseInMap> MapBuilder::scan_poses(map::MapId map, map::SessionId session_id) {
  const std::lock_guard lock(mutex_);
  const map::SessionInfo session = store_->get_session(session_id);
  if (session.map != map) {
    throw InputError(store_->location(), "session " + std::to_string(session_id) +
                                             " is not in map " + std::to_string(map));
  }
  map::KeyframeFilter filter;
  filter.session = session.id;
  const auto keyframes = store_->list_keyframes(map, filter);
  std::map<map::KeyframeId, const map::KeyframeMeta*> by_id;
  for (const auto& k : keyframes) by_id[k.id] = &k;
  std::vector<ScanPoseInMap> poses;
  for (const map::ScanPose& s : store_->list_scans(session.id)) {
    const auto it = by_id.find(s.keyframe);
    if (it == by_id.end()) {
      throw InputError(store_->location(),
                       "scan " + std::to_string(s.sequence) + " refers to a missing keyframe");
    }
    poses.push_back({s.sequence, s.timestamp, it->second->pose * s.keyframe_T_scan});
  }
  if (poses.empty()) {
    for (const auto& k : keyframes) poses.push_back({k.sequence, k.timestamp, k.pose});
  }
  return poses;
}

std::vector<PlaceMatch> MapBuilder::query_place(map::MapId map, const PointCloud& scan, int top_k) {
  const std::lock_guard lock(mutex_);
  store_->get_map(map);  // an unknown map is an error naming the store
  auto& index = places_[map];
  if (!index) index = std::make_unique<PlaceIndex>(map);
  return index->query(*store_, scan, top_k);
}

void MapBuilder::flush(map::MapId map) {
  worker(map).flush();
}

std::vector<map::MapId> MapBuilder::flush_all_until(
    std::chrono::steady_clock::time_point deadline) {
  std::vector<MapWorker*> workers;
  {
    // From here the follower starts no worker (worker_unless_draining), and
    // no worker takes a map it does not own: the drain's work is what the
    // workers of now have.
    const std::lock_guard lock(mutex_);
    draining_ = true;
    for (auto& [id, worker] : workers_) {
      worker->stop_taking_maps();
      workers.push_back(worker.get());
    }
  }
  // Each worker flushes on its own thread; asking them one after another
  // would give the last map only what the others left of the time.
  std::vector<std::thread> waits;
  std::vector<char> finished(workers.size(), 0);
  for (std::size_t i = 0; i < workers.size(); ++i) {
    waits.emplace_back([&, i] {
      try {
        finished[i] = workers[i]->flush_until(deadline) ? 1 : 0;
      } catch (...) {
        // The work ended, with an error of the map's (a full disk, a bad
        // keyframe) that the store keeps no worse: a shutdown goes on.
        finished[i] = 1;
      }
    });
  }
  for (std::thread& t : waits) t.join();
  std::vector<map::MapId> unfinished;
  for (std::size_t i = 0; i < workers.size(); ++i) {
    if (!finished[i]) unfinished.push_back(workers[i]->map());
    // Keyframes other replicas commit from now on are theirs to work: the
    // workers' queues stay empty until the builder goes.
    workers[i]->abandon();
  }
  return unfinished;
}

MapWorkStats MapBuilder::work_stats(map::MapId map) {
  return worker(map).stats();
}

map::ExportStats MapBuilder::export_map(map::MapId map, const map::ExportOptions& options) {
  const std::lock_guard lock(mutex_);
  return map::export_map(*store_, map, options);
}

map::ExportStats MapBuilder::export_map(map::MapId map, const map::ExportOptions& options,
                                        map::ExportSink& sink) {
  const std::lock_guard lock(mutex_);
  return map::export_map(*store_, map, options, sink);
}

}  // namespace waymark::mapping
