#pragma once
// Map-level work: what happens to a map after its sessions commit keyframes.
//
//   keyframe committed -> stages (place recognition -> loop verification ->
//   pose graph, in the order given) -> moved keyframes written to the store
//   -> re-tiling of the cells they touch -> events
//
// One MapWorker per map serialises this work (never two stages of one map at
// a time), either inline on the caller's thread (CLI, tests, benches: the
// result is deterministic) or on a thread of its own (the server: sessions
// do not wait for it). A worker has its own store connection.
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <exception>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <unordered_map>
#include <utility>
#include <vector>

#include "map/map_store.hpp"
#include "map/tile_builder.hpp"
#include "mapping/events.hpp"

namespace waymark::mapping {

// What one stage did with a keyframe.
struct StageResult {
  // Keyframes the stage moved (T_map_keyframe); written to the store, which
  // marks them for re-tiling.
  std::vector<std::pair<map::KeyframeId, Eigen::Isometry3d>> moved;
  std::size_t loops_accepted = 0;
  std::size_t loops_rejected = 0;
  // Loops accepted before (by this or an earlier keyframe) that the stage
  // now refuses: they leave the accepted count and are among the rejected.
  std::size_t loops_withdrawn = 0;
};

// One step of map-level work, run on every committed keyframe of its map in
// commit order. Place recognition and the pose graph plug in here. A stage
// is owned by one map's worker and is only ever called from it.
class KeyframeStage {
 public:
  virtual ~KeyframeStage() = default;
  // Whether this stage closes loops (the CLI then reports loop counts).
  virtual bool counts_loops() const { return false; }
  virtual StageResult on_keyframe(map::MapStore& store, const KeyframeCommitted& keyframe) = 0;
};

enum class WorkMode {
  kInline,      // on the committing thread, before add_scan returns
  kBackground,  // on the map's own worker thread
};

struct TilingPolicy {
  // Re-tile once this many keyframes are waiting (0: only when flushed, the
  // end of a batch build: every cell is then encoded once).
  std::size_t every_keyframes = 0;
  // Background mode: re-tile when the queue runs dry and this long has
  // passed since the last re-tiling (bounds how stale the served tiles are).
  double idle_seconds = 2.0;
};

// Replicas sharing one store (a backend with MapOwnership): a map's worker
// does its map-level work only while it owns the map. A worker that does not
// own it tries to take it every poll_seconds (a dead owner's map moves
// within that plus the database's notice of the dead connection; a paused
// owner's within timeout_seconds more); the owner checks as often that it
// still does, catches up on keyframes no owner has worked (those committed
// by other replicas, or while the map had no owner) and commits each
// keyframe's results in one fenced transaction. A worker that loses the map
// drops its queue and stages and starts over as a non-owner.
struct SharedOwnership {
  std::string replica;  // this process's name in the store's ownership rows
  double poll_seconds = 2.0;
  double timeout_seconds = 10.0;  // must exceed poll_seconds and any one statement's gap
  // A new connection (after a lost one) and fresh stages (after a takeover:
  // they load the map as stored).
  std::function<std::unique_ptr<map::MapStore>()> reconnect;
  std::function<std::vector<std::unique_ptr<KeyframeStage>>()> stages;
  // Ownership taken and lost, one line each (the server logs them).
  std::function<void(const std::string&)> log;
};

struct MapWorkStats {
  std::size_t keyframes = 0;
  std::size_t loops_accepted = 0;
  std::size_t loops_rejected = 0;
  std::size_t poses_moved = 0;
  std::size_t retilings = 0;
  map::TileBuildStats last_tiling;  // of the latest re-tiling
  std::size_t tiles_written = 0;    // over all re-tilings
  bool counts_loops = false;        // a stage closes loops
  bool owner = true;                // shared store: this worker owns the map now
  std::size_t takeovers = 0;        // shared store: times this worker took the map
  std::size_t abandoned = 0;        // queued keyframes dropped by abandon()
};

class MapWorker {
 public:
  MapWorker(std::unique_ptr<map::MapStore> store, map::MapId map,
            std::vector<std::unique_ptr<KeyframeStage>> stages, WorkMode mode,
            const TilingPolicy& tiling, const map::TileBuilderOptions& tile_options,
            const EventBus& events, std::optional<SharedOwnership> shared = std::nullopt);
  ~MapWorker();  // finishes the queued work (not a last re-tiling)
  MapWorker(const MapWorker&) = delete;
  MapWorker& operator=(const MapWorker&) = delete;

  map::MapId map() const { return map_; }

  // Hands over a committed keyframe. Inline: processed before this returns.
  // Shared store: a keyframe another replica committed comes here too (its
  // odometry edge is read from the store); a non-owner drops it.
  void keyframe_committed(const KeyframeCommitted& keyframe);
  // Processes everything queued and re-tiles what is dirty; returns when done.
  // Rethrows the first error the background thread met since the last flush.
  void flush();
  // As flush(), but gives up at `deadline`: then the worker abandons what is
  // left (see abandon()) and this returns false. Inline mode flushes fully.
  bool flush_until(std::chrono::steady_clock::time_point deadline);
  // As flush(), but stops waiting once `give_up` returns true (checked every
  // 200 ms; the work goes on): false then.
  bool flush_unless(const std::function<bool()>& give_up);
  // Stops the work for good: queued keyframes are dropped (they are durable
  // and stay unworked: the next start's worker searches them for loops) and
  // a re-tiling in progress stops between cells writing nothing, so untiled
  // keyframes stay untiled for the next start (a worker tiles what it finds
  // untiled). For a bounded shutdown.
  void abandon();
  // Shared store: a map this worker does not own now it never takes (its
  // replica drains); the work of a map it owns goes on.
  void stop_taking_maps() { taking_maps_ = false; }
  MapWorkStats stats() const;
  // The latest pose map-level work gave a keyframe, if it moved it.
  std::optional<Eigen::Isometry3d> moved_pose(map::KeyframeId keyframe) const;
  // Poses the map's owner on another replica moved: this replica's sessions
  // of the map follow them as they follow their own worker's.
  void note_moved(const std::vector<std::pair<map::KeyframeId, Eigen::Isometry3d>>& poses);

 private:
  void process(const KeyframeCommitted& keyframe);
  void retile();
  bool shared() const { return shared_.has_value(); }
  void poll_ownership();
  void take_over();
  void lose_ownership(const std::string& why);
  void lose_ownership_quietly(const std::string& why);
  bool owns_quietly();
  bool map_deleted();
  std::vector<KeyframeCommitted> unworked();
  void catch_up();
  void catch_up_inline();
  void complete_edge(KeyframeCommitted& keyframe);
  void enqueue(const KeyframeCommitted& keyframe);
  bool retile_due_by_count() const;
  void run();

  std::unique_ptr<map::MapStore> store_;
  map::MapId map_;
  std::vector<std::unique_ptr<KeyframeStage>> stages_;
  WorkMode mode_;
  TilingPolicy tiling_;
  map::TileBuilderOptions tile_options_;
  const EventBus& events_;
  std::optional<SharedOwnership> shared_;
  std::atomic<bool> owner_{true};  // always, unless shared_

  std::mutex inline_turn_;    // inline mode: one caller's work at a time
  bool caught_up_ = false;    // inline mode, under inline_turn_: unworked keyframes done
  mutable std::mutex mutex_;  // guards what follows
  std::condition_variable wake_;
  std::condition_variable idle_;
  std::deque<KeyframeCommitted> queue_;
  std::set<map::KeyframeId> queued_;  // what queue_ holds, by id
  std::size_t untiled_ = 0;           // keyframes processed since the last re-tiling
  std::uint64_t flush_wanted_ = 0;
  std::uint64_t flush_done_ = 0;
  bool stopping_ = false;
  bool map_gone_ = false;               // shared store: deleted, so there is nothing to own
  std::atomic<bool> abandoned_{false};  // also stops a re-tiling (TileBuilderOptions::stop)
  std::atomic<bool> taking_maps_{true};  // shared store: may take a map it does not own
  std::exception_ptr error_;
  MapWorkStats stats_;
  std::unordered_map<map::KeyframeId, Eigen::Isometry3d> moved_;
  std::thread thread_;
};

}  // namespace waymark::mapping
