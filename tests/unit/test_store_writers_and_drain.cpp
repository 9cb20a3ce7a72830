// The SQLite store's writers of one process take turns in arrival order
// (no "database is locked" however long a write waits its turn), re-tiling
// holds the write lock only while it writes, and a map worker's flush can
// be bounded: what it does not finish stays untiled in the store for the
// next worker.
#include <gtest/gtest.h>
#include <sqlite3.h>

#include <atomic>
#include <chrono>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <thread>
#include <vector>

#include "map/tile_builder.hpp"
#include "mapping/map_work.hpp"
#include "store/sqlite_store.hpp"
#include "test_support.hpp"

namespace waymark {
namespace {

using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

// A small keyframe cloud: a 20 x 20 grid of points, 0.5 m apart.
map::Keyframe grid_keyframe(map::SessionId session, std::int64_t sequence) {
  map::Keyframe k;
  k.session = session;
  k.sequence = sequence;
  k.timestamp = static_cast<double>(sequence);
  k.pose = Eigen::Translation3d(3.0 * static_cast<double>(sequence), 0.0, 0.0) *
           Eigen::Isometry3d::Identity();
  for (int i = 0; i < 400; ++i)
    k.cloud.xyz.emplace_back(0.5f * static_cast<float>(i % 20), 0.5f * static_cast<float>(i / 20),
                             0.1f * static_cast<float>(i % 7));
  return k;
}

TEST(StoreWriters, SqliteWritersOfOneProcessWaitTheirTurnPastTheBusyTimeoutInOrder) {
  test::TempDir dir;
  const std::string path = dir.file("store.db");
  store::SqliteStore holder(path);
  const map::MapInfo site = holder.create_map("site");
  // One connection holds the write lock past SQLite's 10 s busy timeout,
  // which used to fail every other writer with "database is locked".
  holder.begin();
  holder.create_session(site.id, "held", "spinning");
  std::mutex order_mutex;
  std::vector<std::string> order;
  std::vector<std::string> errors;
  const auto writer = [&](const std::string& name) {
    try {
      store::SqliteStore mine(path);
      mine.create_session(site.id, name, "spinning");
      const std::lock_guard lock(order_mutex);
      order.push_back(name);
    } catch (const std::exception& e) {
      const std::lock_guard lock(order_mutex);
      errors.push_back(name + ": " + e.what());
    }
  };
  const auto start = Clock::now();
  std::thread first(writer, "first");
  std::this_thread::sleep_for(300ms);
  std::thread second(writer, "second");
  std::this_thread::sleep_for(10.5s);
  holder.commit();
  first.join();
  second.join();
  EXPECT_TRUE(errors.empty()) << errors.front();
  ASSERT_EQ(order.size(), 2u);
  EXPECT_EQ(order[0], "first");  // in the order they asked
  EXPECT_EQ(order[1], "second");
  EXPECT_GT(seconds_since(start), 10.5);
  EXPECT_EQ(holder.list_sessions(site.id).size(), 3u);
}

// Another connection that tries to take SQLite's write lock, without
// waiting, as often as it can: each try says whether the lock was held at
// some instant between its start and its end.
class WriteLockProbe {
 public:
  explicit WriteLockProbe(const std::string& path) {
    if (sqlite3_open(path.c_str(), &db_) != SQLITE_OK)
      throw std::runtime_error(sqlite3_errmsg(db_));
    sqlite3_busy_timeout(db_, 0);
  }
  ~WriteLockProbe() { sqlite3_close(db_); }
  WriteLockProbe(const WriteLockProbe&) = delete;
  WriteLockProbe& operator=(const WriteLockProbe&) = delete;

  struct Try {
    Clock::time_point began, ended;
    bool held = false;
  };
  Try once() {
    Try t;
    t.began = Clock::now();
    const int rc = sqlite3_exec(db_, "BEGIN IMMEDIATE", nullptr, nullptr, nullptr);
    if (rc == SQLITE_OK) sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
    t.held = rc == SQLITE_BUSY;
    t.ended = Clock::now();
    return t;
  }

 private:
  sqlite3* db_ = nullptr;
};

// The build reads and encodes outside any transaction and writes in one
// short one. Seen from another connection: the lock is free while the build
// runs, and the tries that found it held lie within a span no longer than
// the build's write transaction (wall-clock figures of the same interval,
// not a ratio of two: the load cannot make it fail).
TEST(StoreWriters, RetilingHoldsTheWriteLockOnlyToWrite) {
  test::TempDir dir;
  const std::string path = dir.file("store.db");
  store::SqliteStore store(path);
  const map::MapInfo site = store.create_map("site");
  const map::SessionId session = store.create_session(site.id, "s", "spinning").id;
  for (int i = 0; i < 40; ++i) store.add_keyframe(grid_keyframe(session, i));
  std::atomic<bool> building{true};
  std::vector<WriteLockProbe::Try> tries;
  std::thread other([&] {
    WriteLockProbe probe(path);
    while (building) tries.push_back(probe.once());
  });
  map::TileBuilderOptions slow;
  slow.speed = 0;  // Draco's slowest (best) encoding: the build's time is encoding
  const auto began = Clock::now();
  const map::TileBuildStats built = map::TileBuilder(store, site.id, slow).update();
  building = false;
  other.join();
  EXPECT_GT(built.tiles_written, 0u);
  EXPECT_TRUE(store.untiled_keyframes(site.id).empty());

  std::size_t free_while_building = 0;
  std::optional<WriteLockProbe::Try> first_held, last_held;
  for (const WriteLockProbe::Try& t : tries) {
    if (!t.held) {
      free_while_building += t.began >= began ? 1 : 0;
      continue;
    }
    if (!first_held) first_held = t;
    last_held = t;
  }
  EXPECT_GT(free_while_building, 0u) << "another connection never had the lock during the build";
  if (first_held) {
    // Held at an instant in each held try: at least this long in all.
    const double held_at_least_ms =
        std::chrono::duration<double, std::milli>(last_held->began - first_held->ended).count();
    EXPECT_LE(held_at_least_ms, built.write_ms)
        << "the lock was held beyond the write transaction (build " << built.ms << " ms, "
        << tries.size() << " tries)";
  }
}

TEST(StoreWriters, AStoppedTilingWritesNothingAndLeavesTheKeyframesUntiled) {
  test::TempDir dir;
  store::SqliteStore store(dir.file("store.db"));
  const map::MapInfo site = store.create_map("site");
  const map::SessionId session = store.create_session(site.id, "s", "spinning").id;
  for (int i = 0; i < 5; ++i) store.add_keyframe(grid_keyframe(session, i));
  const std::atomic<bool> stop{true};
  map::TileBuilderOptions options;
  options.stop = &stop;
  const map::TileBuildStats built = map::TileBuilder(store, site.id, options).update();
  EXPECT_TRUE(built.stopped);
  EXPECT_EQ(built.tiles_written, 0u);
  EXPECT_TRUE(store.list_tiles(site.id).empty());
  EXPECT_EQ(store.untiled_keyframes(site.id).size(), 5u);
}

// A stage as slow as loop closure on a loaded machine.
class SlowStage final : public mapping::KeyframeStage {
 public:
  mapping::StageResult on_keyframe(map::MapStore&, const mapping::KeyframeCommitted&) override {
    std::this_thread::sleep_for(100ms);
    return {};
  }
};

// 40 keyframes of one session committed to an SQLite store, and a worker
// whose stage is too slow to work them all within a drain's bound.
class MapWorkDrain : public ::testing::Test {
 protected:
  void SetUp() override {
    site = store.create_map("site");
    session = store.create_session(site.id, "s", "spinning").id;
    for (int i = 0; i < 40; ++i) {
      const map::KeyframeId id = store.add_keyframe(grid_keyframe(session, i));
      committed.push_back({site.id, session, id, i, static_cast<double>(i),
                           Eigen::Isometry3d::Identity(), std::nullopt});
    }
    policy.idle_seconds = 1000.0;  // only the flush tiles
  }

  // A worker on its own connection, as a server start makes one.
  std::unique_ptr<mapping::MapWorker> worker_with(
      std::vector<std::unique_ptr<mapping::KeyframeStage>> stages,
      mapping::WorkMode mode = mapping::WorkMode::kBackground) {
    return std::make_unique<mapping::MapWorker>(std::make_unique<store::SqliteStore>(path), site.id,
                                                std::move(stages), mode, policy,
                                                map::TileBuilderOptions{}, events);
  }

  std::unique_ptr<mapping::MapWorker> slow_worker_with_every_keyframe() {
    std::vector<std::unique_ptr<mapping::KeyframeStage>> stages;
    stages.push_back(std::make_unique<SlowStage>());
    auto worker = worker_with(std::move(stages));
    for (const auto& k : committed) worker->keyframe_committed(k);
    return worker;
  }

  test::TempDir dir;
  const std::string path = dir.file("store.db");
  store::SqliteStore store{path};
  map::MapInfo site;
  map::SessionId session = 0;
  std::vector<mapping::KeyframeCommitted> committed;
  mapping::EventBus events;
  mapping::TilingPolicy policy;
};

TEST_F(MapWorkDrain, ABoundedFlushAbandonsTheRestAndTheNextWorkerTilesIt) {
  auto worker = slow_worker_with_every_keyframe();
  const auto start = Clock::now();
  EXPECT_FALSE(worker->flush_until(start + 500ms));  // 40 x 100 ms of work queued
  EXPECT_LT(seconds_since(start), 0.5 + 0.5) << "the flush overran its bound";
  EXPECT_GT(worker->stats().abandoned, 20u);
  // The worker then goes at once: at most one stage call was still running.
  const auto stopping = Clock::now();
  worker.reset();
  EXPECT_LT(seconds_since(stopping), 0.5);
  EXPECT_EQ(store.untiled_keyframes(site.id).size(), 40u) << "nothing was tiled by the drain";
  // The next start: a worker counts the untiled keyframes and tiles them.
  const auto next = worker_with({});
  EXPECT_TRUE(next->flush_until(Clock::now() + 60s));
  EXPECT_TRUE(store.untiled_keyframes(site.id).empty());
  EXPECT_FALSE(store.list_tiles(site.id).empty());
}

// A stage that records the keyframes it is given, in order.
class RecordingStage final : public mapping::KeyframeStage {
 public:
  explicit RecordingStage(std::vector<map::KeyframeId>& seen) : seen_(seen) {}
  mapping::StageResult on_keyframe(map::MapStore&, const mapping::KeyframeCommitted& k) override {
    seen_.push_back(k.keyframe);  // one worker thread calls it
    return {};
  }

 private:
  std::vector<map::KeyframeId>& seen_;
};

std::vector<std::unique_ptr<mapping::KeyframeStage>> recording(std::vector<map::KeyframeId>& seen) {
  std::vector<std::unique_ptr<mapping::KeyframeStage>> stages;
  stages.push_back(std::make_unique<RecordingStage>(seen));
  return stages;
}

// On SQLite as on PostgreSQL, the store keeps which keyframes' map-level
// work is done: the keyframes a drain abandoned get their stages (the loop
// search) at the next start, each once, oldest first, and nothing else does.
TEST_F(MapWorkDrain, KeyframesADrainAbandonedAreWorkedAtTheNextStartOnSqlite) {
  EXPECT_EQ(store.unworked_keyframes(site.id).size(), 40u) << "a new keyframe is unworked";
  auto worker = slow_worker_with_every_keyframe();
  EXPECT_FALSE(worker->flush_until(Clock::now() + 500ms));
  worker.reset();
  // Worked oldest first: what is left is the newest keyframes.
  const std::vector<map::KeyframeId> left = store.unworked_keyframes(site.id);
  ASSERT_GT(left.size(), 20u);
  ASSERT_LT(left.size(), 40u);
  for (std::size_t i = 0; i < left.size(); ++i)
    EXPECT_EQ(left[i], committed[40 - left.size() + i].keyframe);

  // The next start: its worker runs the stages on exactly what was left.
  std::vector<map::KeyframeId> seen;
  {
    const auto next = worker_with(recording(seen));
    // A session of the new run hands over a keyframe the catch-up also finds.
    next->keyframe_committed(committed.back());
    ASSERT_TRUE(next->flush_until(Clock::now() + 60s));
    EXPECT_EQ(next->stats().keyframes, left.size());
  }
  EXPECT_EQ(seen, left);
  EXPECT_TRUE(store.unworked_keyframes(site.id).empty());
  EXPECT_TRUE(store.untiled_keyframes(site.id).empty());

  // Inline (the CLI's batch build): a keyframe committed by a run killed
  // before handing it over is worked by the next run's first flush.
  const map::KeyframeId orphan = store.add_keyframe(grid_keyframe(session, 40));
  std::vector<map::KeyframeId> seen_inline;
  worker_with(recording(seen_inline), mapping::WorkMode::kInline)->flush();
  EXPECT_EQ(seen_inline, std::vector<map::KeyframeId>{orphan});
  EXPECT_TRUE(store.unworked_keyframes(site.id).empty());
}
}  // namespace
}  // namespace waymark
