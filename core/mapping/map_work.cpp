#include "mapping/map_work.hpp"

#include <algorithm>
#include <chrono>

namespace waymark::mapping {

MapWorker::MapWorker(std::unique_ptr<map::MapStore> store, map::MapId map,
                     std::vector<std::unique_ptr<KeyframeStage>> stages, WorkMode mode,
                     const TilingPolicy& tiling, const map::TileBuilderOptions& tile_options,
                     const EventBus& events)
    : store_(std::move(store)),
      map_(map),
      stages_(std::move(stages)),
      mode_(mode),
      tiling_(tiling),
      tile_options_(tile_options),
      events_(events) {
  tile_options_.stop = &abandoned_;
  for (const auto& stage : stages_) stats_.counts_loops |= stage->counts_loops();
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
    process(keyframe);
    if (retile_due_by_count()) retile();
    return;
  }
  {
    const std::lock_guard lock(mutex_);
    if (abandoned_) {
      ++stats_.abandoned;  // durable; the next start tiles it
      return;
    }
    queue_.push_back(keyframe);
  }
  wake_.notify_one();
}

void MapWorker::flush() {
  if (mode_ == WorkMode::kInline) {
    const std::lock_guard turn(inline_turn_);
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

bool MapWorker::retile_due_by_count() const {
  const std::lock_guard lock(mutex_);
  return tiling_.every_keyframes > 0 && untiled_ >= tiling_.every_keyframes;
}

void MapWorker::process(const KeyframeCommitted& keyframe) {
  StageResult total;
  for (const auto& stage : stages_) {
    StageResult r = stage->on_keyframe(*store_, keyframe);
    total.moved.insert(total.moved.end(), r.moved.begin(), r.moved.end());
    total.loops_accepted += r.loops_accepted;
    total.loops_rejected += r.loops_rejected;
    total.loops_withdrawn += r.loops_withdrawn;
  }
  if (!total.moved.empty()) {
    store_->update_poses(total.moved);
    events_.publish(PosesOptimised{map_, total.moved});
  }
  const std::lock_guard lock(mutex_);
  for (const auto& [id, pose] : total.moved) moved_[id] = pose;
  ++stats_.keyframes;
  ++untiled_;
  stats_.loops_accepted += total.loops_accepted;
  stats_.loops_accepted -= std::min(stats_.loops_accepted, total.loops_withdrawn);
  stats_.loops_rejected += total.loops_rejected;
  stats_.poses_moved += total.moved.size();
}

void MapWorker::retile() {
  map::TileBuilder builder(*store_, map_, tile_options_);
  map::TileBuildStats built = builder.update();
  if (built.stopped) return;  // abandoned: the keyframes stay untiled in the store
  TilesChanged changed{map_, store_->get_map(map_).version, built.changes};
  {
    const std::lock_guard lock(mutex_);
    untiled_ = 0;
    ++stats_.retilings;
    stats_.tiles_written += built.tiles_written;
    stats_.last_tiling = std::move(built);
  }
  if (!changed.tiles.empty()) events_.publish(changed);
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
    } catch (...) {
      lock.lock();
      if (!error_) error_ = std::current_exception();
      return;
    }
    lock.lock();
  };
  while (true) {
    wake_.wait_for(lock, idle,
                   [&] { return stopping_ || !queue_.empty() || flush_wanted_ > flush_done_; });
    if (!queue_.empty()) {
      const KeyframeCommitted keyframe = queue_.front();
      queue_.pop_front();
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
