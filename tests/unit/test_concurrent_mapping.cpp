// Three sessions of two maps stream at once into one background MapBuilder
// with the loop-closure stage and re-tiling along the way (waymarkd's
// set-up without gRPC), while a watcher reads the maps' work and tiles on
// its own connection. Nothing is lost or counted twice, every keyframe is
// worked and tiled, and what the watcher sees only ever grows. Under
// ThreadSanitizer (scripts/tsan.sh) this is the run of the map workers, the
// sessions following moved keyframes, the event bus and the store's
// connections from many threads.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <future>
#include <map>
#include <mutex>
#include <thread>
#include <vector>

#include "concurrent_mapping.hpp"
#include "mapping/loop_closure.hpp"
#include "mapping/map_builder.hpp"
#include "sim/simulator.hpp"

namespace waymark::test {
namespace {

using mapping::MapBuilder;

// One short simulated drive (32 beams, urban loop, every third point: the
// threads' interplay is the test, not the odometry), shared by every session.
const std::vector<PointCloud>& drive() {
  static const std::vector<PointCloud> scans = [] {
    sim::SimConfig config;
    config.scene = "urban";
    config.sensor = "hdl32";
    config.trajectory = "loop";
    config.length_m = 10.0;
    config.seed = 29;
    config.threads = 2;
    sim::Simulation simulation(config);
    std::vector<PointCloud> out;
    for (std::size_t i = 0; i < simulation.frame_count(); ++i) {
      const sim::Scan scan = simulation.frame(i);
      PointCloud cloud;
      for (std::size_t p = 0; p < scan.cloud.size(); p += 3)
        cloud.xyz.emplace_back(scan.cloud.position(p).cast<float>());
      cloud.timestamp = scan.time - simulation.frame_time(0);
      out.push_back(std::move(cloud));
    }
    return out;
  }();
  return scans;
}

// waymarkd's builder: background work, loops across a map's sessions,
// re-tiling every two keyframes and whenever the queue runs dry.
mapping::MapBuilderOptions server_like_options() {
  mapping::MapBuilderOptions options;
  options.mode = mapping::WorkMode::kBackground;
  options.tiling.every_keyframes = 2;
  options.tiling.idle_seconds = 0.05;
  options.stages = [](map::MapId map) {
    std::vector<std::unique_ptr<mapping::KeyframeStage>> stages;
    stages.push_back(std::make_unique<mapping::LoopClosureStage>(map));
    return stages;
  };
  return options;
}

// What the event bus delivered, per map (handlers run on sessions' and
// workers' threads).
struct HeardEvents {
  std::mutex mutex;
  std::map<map::MapId, std::size_t> keyframes;
  std::map<map::MapId, std::int64_t> last_tile_version;
  bool tile_versions_rose = true;
};

// What one streaming session saw.
struct Streamed {
  std::size_t durable = 0;
  std::size_t keyframes = 0;
  std::int64_t next_sequence = 0;
  std::string error;
};

Streamed stream(MapBuilder& builder, map::MapId map, const std::string& name) {
  Streamed out;
  try {
    auto session = builder.open_session(map, name);
    for (const PointCloud& scan : drive()) out.durable += session->add_scan(scan).durable ? 1 : 0;
    session->close();
    out.keyframes = session->keyframes();
    out.next_sequence = session->next_sequence();
  } catch (const std::exception& e) {
    out.error = e.what();
  }
  return out;
}

TEST_P(ConcurrentMapping, SessionsOfTwoMapsStreamAtOnceAndNothingIsLostOrWorkedTwice) {
  const auto stores = [this] { return open(); };
  MapBuilder builder(stores, server_like_options());
  HeardEvents heard;
  builder.events().subscribe([&](const mapping::MapEvent& event) {
    const std::lock_guard lock(heard.mutex);
    if (const auto* k = std::get_if<mapping::KeyframeCommitted>(&event)) ++heard.keyframes[k->map];
    if (const auto* t = std::get_if<mapping::TilesChanged>(&event)) {
      std::int64_t& last = heard.last_tile_version[t->map];
      if (t->map_version < last) heard.tile_versions_rose = false;
      last = t->map_version;
    }
  });
  const map::MapInfo a = builder.open_map("a");
  const map::MapInfo b = builder.open_map("b");

  // The watcher: the builder's view of the work and the store's of the tiles.
  std::atomic<bool> streaming{true};
  std::size_t polls = 0;
  bool work_shrank = false;
  std::string watch_error;
  std::thread watcher([&] {
    try {
      const std::unique_ptr<map::MapStore> mine = open();
      std::size_t last_keyframes = 0;
      while (streaming) {
        const std::size_t worked = builder.work_stats(a.id).keyframes;
        if (worked < last_keyframes) work_shrank = true;
        last_keyframes = worked;
        mine->list_tiles(a.id);
        builder.list_sessions(b.id);
        ++polls;
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
      }
    } catch (const std::exception& e) {
      watch_error = e.what();
    }
  });
  std::vector<Streamed> results(3);
  std::vector<std::thread> sessions;
  sessions.emplace_back([&] { results[0] = stream(builder, a.id, "a1"); });
  sessions.emplace_back([&] { results[1] = stream(builder, a.id, "a2"); });
  sessions.emplace_back([&] { results[2] = stream(builder, b.id, "b1"); });
  for (std::thread& t : sessions) t.join();
  streaming = false;
  watcher.join();

  const std::size_t n = drive().size();
  std::map<map::MapId, std::size_t> session_keyframes;
  const map::MapId map_of[] = {a.id, a.id, b.id};
  for (std::size_t i = 0; i < results.size(); ++i) {
    ASSERT_EQ(results[i].error, "") << "session " << i;
    EXPECT_EQ(results[i].durable, n) << "session " << i;
    EXPECT_EQ(results[i].next_sequence, static_cast<std::int64_t>(n)) << "session " << i;
    EXPECT_GT(results[i].keyframes, 1u) << "session " << i;
    session_keyframes[map_of[i]] += results[i].keyframes;
  }
  EXPECT_EQ(watch_error, "");
  EXPECT_GT(polls, 0u);
  EXPECT_FALSE(work_shrank) << "a map's worked keyframes went down";

  const std::unique_ptr<map::MapStore> store = open();
  for (const map::MapInfo& m : {a, b}) {
    const mapping::MapWorkStats work = builder.work_stats(m.id);
    const std::size_t stored = store->list_keyframes(m.id).size();
    EXPECT_EQ(stored, session_keyframes[m.id]) << m.name;
    EXPECT_EQ(work.keyframes, stored) << m.name << ": each keyframe worked once";
    EXPECT_GE(work.retilings, 2u) << m.name;
    EXPECT_TRUE(store->unworked_keyframes(m.id).empty()) << m.name;
    EXPECT_TRUE(store->untiled_keyframes(m.id).empty()) << m.name;
    for (const map::SessionInfo& s : store->list_sessions(m.id)) {
      const auto scans = store->list_scans(s.id);
      ASSERT_EQ(scans.size(), n) << s.name;
      for (std::size_t i = 0; i < n; ++i)
        EXPECT_EQ(scans[i].sequence, static_cast<std::int64_t>(i)) << s.name;
    }
    const std::lock_guard lock(heard.mutex);
    EXPECT_EQ(heard.keyframes[m.id], stored) << m.name << ": one event per keyframe";
  }
  EXPECT_EQ(store->list_sessions(a.id).size(), 2u);
  const std::lock_guard lock(heard.mutex);
  EXPECT_TRUE(heard.tile_versions_rose) << "a TilesChanged event went back in version";
}

// A handler blocked in its delivery on the publisher's thread: the
// unsubscribe waits for it, so the handler's state may be destroyed as soon
// as unsubscribe returns (a subscriber's destructor does exactly that).
TEST(EventBus, AnUnsubscribeWaitsForTheHandlersDeliveryOnAnotherThread) {
  mapping::EventBus bus;
  std::promise<void> entered;
  std::atomic<bool> release{false};
  std::atomic<int> calls{0};
  const auto subscription = bus.subscribe([&](const mapping::MapEvent&) {
    if (calls++ == 0) entered.set_value();
    while (!release) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  });
  std::thread publisher([&] { bus.publish(mapping::TilesChanged{}); });
  ASSERT_EQ(entered.get_future().wait_for(std::chrono::seconds(30)), std::future_status::ready);
  std::atomic<bool> unsubscribed{false};
  std::thread unsubscriber([&] {
    bus.unsubscribe(subscription);
    unsubscribed = true;
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  EXPECT_FALSE(unsubscribed) << "unsubscribe returned while its handler was still running";
  release = true;
  unsubscriber.join();  // returns once the delivery ends
  publisher.join();
  EXPECT_TRUE(unsubscribed);
  bus.publish(mapping::TilesChanged{});
  EXPECT_EQ(calls.load(), 1) << "a handler ran after its unsubscribe";
}

TEST(EventBus, AHandlerMayUnsubscribeItselfWhileItRuns) {
  mapping::EventBus bus;
  int calls = 0;
  mapping::EventBus::Subscription self = 0;
  self = bus.subscribe([&](const mapping::MapEvent&) {
    ++calls;
    bus.unsubscribe(self);  // would wait for itself forever if it counted
  });
  int others = 0;
  bus.subscribe([&](const mapping::MapEvent&) { ++others; });
  bus.publish(mapping::TilesChanged{});
  bus.publish(mapping::TilesChanged{});
  EXPECT_EQ(calls, 1);
  EXPECT_EQ(others, 2);
}

StoreBackend sqlite_backend() {
  return {"Sqlite", [](const std::filesystem::path& dir) -> std::unique_ptr<map::MapStore> {
            return map::open_map_store("sqlite:" + (dir / "map.db").string());
          }};
}

INSTANTIATE_TEST_SUITE_P(Sqlite, ConcurrentMapping, ::testing::Values(sqlite_backend()),
                         backend_name);

}  // namespace
}  // namespace waymark::test
