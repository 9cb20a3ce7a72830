#include "mapping/map_work.hpp"

#include <algorithm>
#include <chrono>
#include <map>

#include "common/fault.hpp"

namespace waymark::mapping {

namespace {

std::string message_of(const std::exception_ptr& error) {
  try {
    std::rethrow_exception(error);
  } catch (const std::exception& e) {
    return e.what();
  } catch (...) {
    return "unknown error";
  }
}

}  // namespace

MapWorker::MapWorker(std::unique_ptr<map::MapStore> store, map::MapId map,
                     std::vector<std::unique_ptr<KeyframeStage>> stages, WorkMode mode,
                     const TilingPolicy& tiling, const map::TileBuilderOptions& tile_options,
                     const EventBus& events, std::optional<SharedOwnership> shared)
    : store_(std::move(store)),
      map_(map),
      stages_(std::move(stages)),
      mode_(mode),
      tiling_(tiling),
      tile_options_(tile_options),
      events_(events) {
  tile_options_.stop = &abandoned_;
  for (const auto& stage : stages_) stats_.counts_loops |= stage->counts_loops();
  // Only a background worker on a shared store competes for the map; the
  // stages it was given are replaced by fresh ones when it takes the map.
  if (shared && mode_ == WorkMode::kBackground && store_->ownership() != nullptr) {
    shared_ = std::move(shared);
    owner_ = false;
    stats_.owner = false;
    thread_ = std::thread([this] { run(); });
    return;
  }
  // Keyframes an earlier run committed but never tiled (it was killed before
  // its re-tiling) are due like new ones: the next flush or idle tiles them.
  untiled_ = store_->untiled_keyframes(map_).size();
  if (mode_ == WorkMode::kBackground) thread_ = std::thread([this] { run(); });
}

MapWorker::~MapWorker() {
  if (!thread_.joinable()) return;
  {
    const std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  wake_.notify_all();
  thread_.join();
}

void MapWorker::keyframe_committed(const KeyframeCommitted& keyframe) {
  if (mode_ == WorkMode::kInline) {
    // Sessions of one map on several threads still take turns here.
    const std::lock_guard turn(inline_turn_);
    catch_up_inline();
    process(keyframe);
    if (retile_due_by_count()) retile();
    return;
  }
  enqueue(keyframe);
}

void MapWorker::enqueue(const KeyframeCommitted& keyframe) {
  {
    const std::lock_guard lock(mutex_);
    if (abandoned_) {
      ++stats_.abandoned;  // durable; the next start tiles it
      return;
    }
    if (shared_ && !owner_) return;  // the owner hears of it (notification, or its polling)
    // Handed over twice (by its session or a notification, and the catch-up).
    if (!queued_.insert(keyframe.keyframe).second) return;
    queue_.push_back(keyframe);
  }
  wake_.notify_one();
}

void MapWorker::flush() {
  if (mode_ == WorkMode::kInline) {
    const std::lock_guard turn(inline_turn_);
    catch_up_inline();
    bool dirty = false;
    {
      const std::lock_guard lock(mutex_);
      dirty = untiled_ > 0;
    }
    if (dirty) retile();
    return;
  }
  std::unique_lock lock(mutex_);
  const std::uint64_t ticket = ++flush_wanted_;
  wake_.notify_all();
  idle_.wait(lock, [&] { return flush_done_ >= ticket; });
  if (error_) {
    const std::exception_ptr error = std::exchange(error_, nullptr);
    std::rethrow_exception(error);
  }
}

bool MapWorker::flush_until(std::chrono::steady_clock::time_point deadline) {
  if (mode_ == WorkMode::kInline) {
    flush();
    return true;
  }
  {
    std::unique_lock lock(mutex_);
    const std::uint64_t ticket = ++flush_wanted_;
    wake_.notify_all();
    if (idle_.wait_until(lock, deadline, [&] { return flush_done_ >= ticket; })) {
      if (error_) std::rethrow_exception(std::exchange(error_, nullptr));
      return true;
    }
  }
  abandon();
  return false;
}

bool MapWorker::flush_unless(const std::function<bool()>& give_up) {
  if (mode_ == WorkMode::kInline) {
    flush();
    return true;
  }
  std::unique_lock lock(mutex_);
  const std::uint64_t ticket = ++flush_wanted_;
  wake_.notify_all();
  while (flush_done_ < ticket) {
    if (give_up()) return false;
    idle_.wait_for(lock, std::chrono::milliseconds(200));
  }
  if (error_) std::rethrow_exception(std::exchange(error_, nullptr));
  return true;
}

void MapWorker::abandon() {
  {
    const std::lock_guard lock(mutex_);
    abandoned_ = true;
    stats_.abandoned += queue_.size();
    queue_.clear();
    queued_.clear();
  }
  wake_.notify_all();
}

MapWorkStats MapWorker::stats() const {
  const std::lock_guard lock(mutex_);
  return stats_;
}

std::optional<Eigen::Isometry3d> MapWorker::moved_pose(map::KeyframeId keyframe) const {
  const std::lock_guard lock(mutex_);
  const auto it = moved_.find(keyframe);
  if (it == moved_.end()) return std::nullopt;
  return it->second;
}

void MapWorker::note_moved(
    const std::vector<std::pair<map::KeyframeId, Eigen::Isometry3d>>& poses) {
  const std::lock_guard lock(mutex_);
  for (const auto& [id, pose] : poses) moved_[id] = pose;
}

bool MapWorker::retile_due_by_count() const {
  const std::lock_guard lock(mutex_);
  return tiling_.every_keyframes > 0 && untiled_ >= tiling_.every_keyframes;
}

void MapWorker::process(const KeyframeCommitted& queued) {
  if (shared_ && !owner_) return;
  // Worked already: by an earlier run or owner, or handed over twice (by its
  // session or a notification, and by the catch-up).
  if (store_->worked(queued.keyframe)) return;
  map::MapOwnership* ownership = store_->ownership();
  KeyframeCommitted keyframe = queued;
  complete_edge(keyframe);
  StageResult total;
  {
    // On a shared store the stages' writes, the moved poses and the mark
    // that the keyframe is worked commit together, fenced by ownership.
    std::optional<map::Transaction> transaction;
    if (ownership != nullptr) transaction.emplace(*store_);
    for (const auto& stage : stages_) {
      StageResult r = stage->on_keyframe(*store_, keyframe);
      total.moved.insert(total.moved.end(), r.moved.begin(), r.moved.end());
      total.loops_accepted += r.loops_accepted;
      total.loops_rejected += r.loops_rejected;
      total.loops_withdrawn += r.loops_withdrawn;
    }
    if (!total.moved.empty()) {
      WAYMARK_FAULT_POINT("graph.before_update");
      store_->update_poses(total.moved);
      WAYMARK_FAULT_POINT("graph.after_update");
    }
    // After the stages' writes: on SQLite, which has no transaction here
    // (it would hold the store's one write lock through the loop search), a
    // process killed before this mark searches the keyframe again at its
    // next start.
    store_->mark_worked(keyframe.keyframe);
    if (ownership != nullptr) {
      if (!total.moved.empty()) {
        for (const std::string& payload : encode_remote_event(PosesOptimised{map_, total.moved}))
          ownership->notify(payload);
      }
      transaction->commit();
    }
  }
  if (!total.moved.empty()) events_.publish(PosesOptimised{map_, total.moved});
  const std::lock_guard lock(mutex_);
  for (const auto& [id, pose] : total.moved) moved_[id] = pose;
  ++stats_.keyframes;
  ++untiled_;
  stats_.loops_accepted += total.loops_accepted;
  stats_.loops_accepted -= std::min(stats_.loops_accepted, total.loops_withdrawn);
  stats_.loops_rejected += total.loops_rejected;
  stats_.poses_moved += total.moved.size();
}

// A keyframe another replica committed arrives without its odometry edge.
void MapWorker::complete_edge(KeyframeCommitted& keyframe) {
  if (keyframe.odometry_edge) return;
  if (map::MapOwnership* ownership = store_->ownership())
    keyframe.odometry_edge = ownership->odometry_edge_to(keyframe.keyframe);
}

// A deleted map keeps no ownership row to take: trying would fail its
// foreign key, and reconnect, at every poll.
bool MapWorker::map_deleted() {
  // Listed rather than fetched: an error reaching the store is not "gone".
  const std::vector<map::MapInfo> maps = store_->list_maps();
  return std::none_of(maps.begin(), maps.end(),
                      [&](const map::MapInfo& m) { return m.id == map_; });
}

void MapWorker::poll_ownership() {
  map::MapOwnership* ownership = store_->ownership();
  if (ownership == nullptr) return;  // a store of one process: no one else can own the map
  if (!owner_) {
    if (abandoned_ || !taking_maps_ || map_gone_) return;  // a draining replica takes no map
    if (map_deleted()) {
      map_gone_ = true;
      return;
    }
    if (ownership->try_own(map_, shared_->replica, shared_->timeout_seconds)) take_over();
    return;
  }
  if (!ownership->owns(map_)) {
    lose_ownership("its store connection no longer holds the map's lock");
    return;
  }
  catch_up();  // the polling fallback for notifications missed
}

void MapWorker::take_over() {
  std::vector<std::unique_ptr<KeyframeStage>> fresh = shared_->stages();
  const std::size_t untiled = store_->untiled_keyframes(map_).size();
  const std::int64_t token = store_->ownership()->token(map_);
  {
    const std::lock_guard lock(mutex_);
    stages_ = std::move(fresh);
    untiled_ = untiled;
    owner_ = true;
    stats_.owner = true;
    ++stats_.takeovers;
  }
  if (shared_->log) {
    shared_->log("map " + std::to_string(map_) + ": owned by " + shared_->replica + " (token " +
                 std::to_string(token) + ")");
  }
  catch_up();
}

void MapWorker::lose_ownership(const std::string& why) {
  {
    const std::lock_guard lock(mutex_);
    owner_ = false;
    stats_.owner = false;
    queue_.clear();
    queued_.clear();
    stages_.clear();  // their state may hold work that was rolled back
    moved_.clear();
    untiled_ = 0;
  }
  if (shared_->log) shared_->log("map " + std::to_string(map_) + ": ownership lost: " + why);
  // The old connection may be dead; the next try to take the map uses a
  // new one (a failure to connect is met again at the next poll).
  store_ = shared_->reconnect();
}

// The keyframes whose map-level work no run has committed (a drain that ran
// out of time, a kill, another replica that lost the map), by id, each as
// its session would have handed it over.
std::vector<KeyframeCommitted> MapWorker::unworked() {
  const std::vector<map::KeyframeId> ids = store_->unworked_keyframes(map_);
  if (ids.empty()) return {};
  // The stages need what the committing session would have sent: its
  // session, scan, time and pose, read back from the keyframes' rows.
  std::map<map::KeyframeId, map::KeyframeMeta> stored;
  for (const map::KeyframeMeta& meta : store_->list_keyframes(map_, {})) stored[meta.id] = meta;
  // And the odometry edge into each: a shared store finds it by index
  // (complete_edge); a store of one process gives the map's edges at once.
  std::map<map::KeyframeId, map::Edge> odometry_into;
  if (store_->ownership() == nullptr) {
    for (const map::Edge& e : store_->list_edges(map_)) {
      if (e.kind == map::EdgeKind::kOdometry) odometry_into[e.to] = e;
    }
  }
  std::vector<KeyframeCommitted> due;
  for (const map::KeyframeId id : ids) {
    const auto it = stored.find(id);
    if (it == stored.end()) continue;  // deleted since it was listed
    KeyframeCommitted keyframe;
    keyframe.map = map_;
    keyframe.keyframe = id;
    keyframe.session = it->second.session;
    keyframe.sequence = it->second.sequence;
    keyframe.timestamp = it->second.timestamp;
    keyframe.pose = it->second.pose;
    if (const auto edge = odometry_into.find(id); edge != odometry_into.end())
      keyframe.odometry_edge = edge->second;
    due.push_back(keyframe);
  }
  return due;
}

// Inline mode: what an earlier run left unworked goes first, once.
void MapWorker::catch_up_inline() {
  if (caught_up_) return;
  caught_up_ = true;  // an error here is the caller's; it is not retried at every call
  for (const KeyframeCommitted& keyframe : unworked()) process(keyframe);
}

void MapWorker::catch_up() {
  const std::vector<KeyframeCommitted> due = unworked();
  if (due.empty()) return;
  for (const KeyframeCommitted& keyframe : due) enqueue(keyframe);
  // Notifications heard while the store was read were queued first; a
  // session's keyframes must reach the stages oldest first (a keyframe's
  // odometry edge needs its predecessor in the graph), and ids rise with
  // commits.
  const std::lock_guard lock(mutex_);
  std::stable_sort(queue_.begin(), queue_.end(),
                   [](const KeyframeCommitted& a, const KeyframeCommitted& b) {
                     return a.keyframe < b.keyframe;
                   });
}

void MapWorker::retile() {
  if (!owner_) return;
  map::MapOwnership* ownership = store_->ownership();
  std::optional<map::Transaction> transaction;
  if (shared_) transaction.emplace(*store_);  // fenced, like the stages' writes
  map::TileBuilder builder(*store_, map_, tile_options_);
  map::TileBuildStats built = builder.update();
  if (built.stopped) return;  // abandoned: the keyframes stay untiled in the store
  TilesChanged changed{map_, store_->get_map(map_).version, built.changes};
  if (transaction) {
    if (!changed.tiles.empty()) {
      for (const std::string& payload : encode_remote_event(changed)) ownership->notify(payload);
    }
    transaction->commit();
  }
  {
    const std::lock_guard lock(mutex_);
    untiled_ = 0;
    ++stats_.retilings;
    stats_.tiles_written += built.tiles_written;
    stats_.last_tiling = std::move(built);
  }
  if (!changed.tiles.empty()) events_.publish(changed);
}

bool MapWorker::owns_quietly() {
  try {
    return store_->ownership()->owns(map_);
  } catch (...) {
    return false;
  }
}

void MapWorker::lose_ownership_quietly(const std::string& why) {
  try {
    lose_ownership(why);
  } catch (...) {
    // no new connection now: the next poll tries again
  }
}

void MapWorker::run() {
  using Clock = std::chrono::steady_clock;
  auto last_tiling = Clock::now();
  const auto idle = std::chrono::duration<double>(tiling_.idle_seconds);
  std::unique_lock lock(mutex_);
  // An error stops nothing: it is kept for the next flush() to report, and
  // the work goes on with the next keyframe.
  const auto guarded = [&](auto&& work) {
    lock.unlock();
    try {
      work();
    } catch (const map::OwnershipLost& lost) {
      // Not the sessions' error: the map's new owner does the work.
      lose_ownership_quietly(lost.what());
      lock.lock();
      return;
    } catch (...) {
      // On a shared store a failure may be the connection's end, and with
      // it the map's: the work then belongs to the next owner.
      if (shared_ && !owns_quietly()) {
        lose_ownership_quietly(message_of(std::current_exception()));
        lock.lock();
        return;
      }
      lock.lock();
      if (!error_) error_ = std::current_exception();
      return;
    }
    lock.lock();
  };
  // A worker of one process's store catches up once, first; a shared one
  // when it takes the map.
  if (!shared_) guarded([&] { catch_up(); });
  const auto poll = std::chrono::duration<double>(shared_ ? shared_->poll_seconds : 0.0);
  auto next_poll = Clock::now();
  const auto wait = shared_ ? std::min(idle, poll) : idle;
  while (true) {
    if (shared_ && !stopping_ && Clock::now() >= next_poll) {
      guarded([&] { poll_ownership(); });
      next_poll = Clock::now() + std::chrono::duration_cast<Clock::duration>(poll);
    }
    wake_.wait_for(lock, wait,
                   [&] { return stopping_ || !queue_.empty() || flush_wanted_ > flush_done_; });
    if (!queue_.empty()) {
      const KeyframeCommitted keyframe = queue_.front();
      queue_.pop_front();
      // Out of the queue, it may be queued again: a keyframe whose work
      // failed stays unworked in the store, and the next catch-up retries it.
      queued_.erase(keyframe.keyframe);
      const bool by_count = tiling_.every_keyframes > 0 && untiled_ + 1 >= tiling_.every_keyframes;
      guarded([&] {
        process(keyframe);
        if (by_count) retile();
      });
      if (by_count) last_tiling = Clock::now();
      continue;
    }
    const bool flushing = flush_wanted_ > flush_done_;
    const bool tiling_wanted = flushing || (!stopping_ && Clock::now() - last_tiling >= idle);
    if (untiled_ > 0 && !abandoned_ && tiling_wanted) {
      guarded([&] { retile(); });
      last_tiling = Clock::now();
    }
    if (flushing) {
      flush_done_ = flush_wanted_;
      idle_.notify_all();
    }
    if (stopping_) break;
  }
}

}  // namespace waymark::mapping
