// The PostgreSQL backend: the whole MapStore contract on a real server, and
// what only a shared database has (several connections writing one map, a
// schema guarded against other versions, connection errors).
#include <gtest/gtest.h>
#include <libpq-fe.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <functional>
#include <future>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "common/error.hpp"
#include "concurrent_mapping.hpp"
#include "map_fixtures.hpp"
#include "map_store_contract.hpp"
#include "mapping/aerial_map.hpp"
#include "mapping/events.hpp"
#include "mapping/map_builder.hpp"
#include "postgres_server.hpp"
#include "store/postgres_store.hpp"

namespace waymark::test {
namespace {

using namespace std::chrono_literals;

// One database per test directory: opening the same directory again reaches
// the same data, as the contract needs.
std::string database_for(const std::filesystem::path& dir) {
  return "wm_" + std::to_string(std::hash<std::string>{}(dir.string()));
}

StoreBackend postgres_backend() {
  return {"Postgres", [](const std::filesystem::path& dir) -> std::unique_ptr<map::MapStore> {
            return map::open_map_store(postgres_database(database_for(dir)));
          }};
}

INSTANTIATE_TEST_SUITE_P(Postgres, MapStoreContract, ::testing::Values(postgres_backend()),
                         backend_name);
INSTANTIATE_TEST_SUITE_P(Postgres, ConcurrentMapping, ::testing::Values(postgres_backend()),
                         backend_name);

class PostgresStore : public ::testing::Test {
 protected:
  std::string uri() { return postgres_database(database_for(dir_.path())); }

 private:
  TempDir dir_;
};

TEST_F(PostgresStore, ReplicasWritingOneMapNeverShareAVersion) {
  // Two server replicas are two connections to one database; tile versions
  // come from the map's counter under its row lock, so they stay unique.
  map::MapId map_id = 0;
  {
    store::PostgresStore setup(uri());
    map_id = setup.create_map("shared").id;
  }
  constexpr int kWritesEach = 40;
  std::vector<std::int64_t> versions[2];
  std::atomic<int> failures{0};
  auto writer = [&](int replica) {
    try {
      store::PostgresStore store(uri());
      for (int i = 0; i < kWritesEach; ++i) {
        const tiles::TileKey key{{replica, i, 0}, 0};
        versions[replica].push_back(store.put_tile(map_id, key, "tile", 1));
      }
    } catch (const std::exception&) {
      ++failures;
    }
  };
  std::thread a(writer, 0);
  std::thread b(writer, 1);
  a.join();
  b.join();
  ASSERT_EQ(failures.load(), 0);
  std::set<std::int64_t> all(versions[0].begin(), versions[0].end());
  all.insert(versions[1].begin(), versions[1].end());
  EXPECT_EQ(all.size(), 2u * kWritesEach);
  for (const auto& v : versions) EXPECT_TRUE(std::is_sorted(v.begin(), v.end()));
  store::PostgresStore reader(uri());
  EXPECT_EQ(reader.list_tiles(map_id).size(), 2u * kWritesEach);
  EXPECT_EQ(reader.get_map(map_id).version, *all.rbegin());
}

TEST_F(PostgresStore, ACommitIsSeenByAnotherConnectionAndARollbackIsNot) {
  store::PostgresStore writer(uri());
  store::PostgresStore reader(uri());
  const map::MapId map_id = writer.create_map("m").id;
  const map::SessionId session = writer.create_session(map_id, "s", "spinning").id;
  {
    map::Transaction t(writer);
    writer.add_keyframe(synthetic_keyframe(session, 0, pose_at(0, 0), 100, 1));
    EXPECT_TRUE(reader.list_keyframes(map_id).empty()) << "seen before commit";
    t.commit();
  }
  EXPECT_EQ(reader.list_keyframes(map_id).size(), 1u);
  {
    map::Transaction t(writer);
    writer.add_keyframe(synthetic_keyframe(session, 1, pose_at(1, 0), 100, 2));
  }  // rolled back
  EXPECT_EQ(reader.list_keyframes(map_id).size(), 1u);
}

TEST_F(PostgresStore, AnotherSchemaVersionIsRefusedByName) {
  { store::PostgresStore create(uri()); }
  postgres_exec(uri(), "UPDATE waymark_schema SET version = 99");
  try {
    store::PostgresStore reopened(uri());
    FAIL() << "opened a store of schema version 99";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("schema version 99"), std::string::npos) << e.what();
  }
}

// Replicas open their store at the same moment: each opener reads the
// version, then takes the migration lock and reads it again, so exactly one
// runs the steps and the rest find them done. Without the lock the others
// fail on "relation already exists".
std::vector<map::SchemaInfo> open_together(const std::string& uri, int openers) {
  std::vector<map::SchemaInfo> seen(static_cast<std::size_t>(openers));
  std::vector<std::string> errors(seen.size());
  std::atomic<int> waiting{openers};
  std::vector<std::thread> threads;
  for (int i = 0; i < openers; ++i) {
    threads.emplace_back([&, i] {
      --waiting;
      while (waiting.load() > 0) std::this_thread::yield();
      try {
        seen[static_cast<std::size_t>(i)] = store::PostgresStore(uri).schema();
      } catch (const std::exception& e) {
        errors[static_cast<std::size_t>(i)] = e.what();
      }
    });
  }
  for (std::thread& t : threads) t.join();
  for (const std::string& e : errors) EXPECT_EQ(e, "") << "an opener failed";
  return seen;
}

// A version-1 store as builds before tenants wrote it: a store of this
// build with what version 2 added taken away again.
void downgrade_to_version_one(const std::string& uri) {
  postgres_exec(uri, "DROP INDEX maps_name_per_tenant");
  postgres_exec(uri, "ALTER TABLE maps ADD CONSTRAINT maps_name_key UNIQUE (name)");
  postgres_exec(uri, "DROP TABLE session_ownership");
  postgres_exec(uri, "DROP INDEX edges_by_to");
  postgres_exec(uri, "DROP TABLE map_ownership");
  postgres_exec(uri, "DROP INDEX keyframes_unworked");
  postgres_exec(uri, "ALTER TABLE keyframes DROP COLUMN worked");
  postgres_exec(uri, "DROP TABLE api_keys");
  postgres_exec(uri, "ALTER TABLE maps DROP COLUMN tenant_id");
  postgres_exec(uri, "DROP TABLE tenants");
  postgres_exec(uri, "UPDATE waymark_schema SET version = 1");
}

TEST_F(PostgresStore, ReplicasStartingTogetherOnAnEmptyDatabaseCreateTheSchemaOnce) {
  const std::vector<map::SchemaInfo> seen = open_together(uri(), 6);
  int created = 0;
  for (const map::SchemaInfo& s : seen) {
    EXPECT_EQ(s.version, store::kPostgresSchemaVersion);
    if (s.opened_at == 0)
      ++created;
    else
      EXPECT_EQ(s.opened_at, store::kPostgresSchemaVersion);
  }
  EXPECT_EQ(created, 1);
  store::PostgresStore after(uri());
  EXPECT_EQ(after.schema().opened_at, store::kPostgresSchemaVersion);  // nothing left to do
  EXPECT_TRUE(after.list_maps().empty());
}

TEST_F(PostgresStore, AVersionOneStoreIsMigratedOnceByReplicasStartingTogether) {
  map::MapId map_id = 0;
  {
    store::PostgresStore made(uri());
    map_id = made.create_map("old").id;
    made.create_session(map_id, "drive", "spinning");
  }
  downgrade_to_version_one(uri());
  const std::vector<map::SchemaInfo> seen = open_together(uri(), 4);
  int migrated = 0;
  for (const map::SchemaInfo& s : seen) {
    EXPECT_EQ(s.version, store::kPostgresSchemaVersion);
    if (s.opened_at == 1)
      ++migrated;
    else
      EXPECT_EQ(s.opened_at, store::kPostgresSchemaVersion);
  }
  EXPECT_EQ(migrated, 1);
  // The map and its session are kept; it has no tenant until granted one.
  store::PostgresStore store(uri());
  const map::MapInfo old = store.get_map(map_id);
  EXPECT_EQ(old.name, "old");
  EXPECT_FALSE(old.tenant.has_value());
  EXPECT_EQ(store.list_sessions(map_id).size(), 1u);
  // A session stored before session ownership existed gets its first writer.
  EXPECT_EQ(store.own_session(store.list_sessions(map_id)[0].id, "replica", 0.0), 1);
  const map::TenantInfo acme = store.create_tenant("acme");
  store.set_map_tenant(map_id, acme.id);
  EXPECT_EQ(store.get_map(map_id).tenant, acme.id);
}

// A version-3 store as builds before session ownership (4) and per-tenant
// map names (5) wrote it.
void downgrade_to_version_three(const std::string& uri) {
  postgres_exec(uri, "DROP INDEX maps_name_per_tenant");
  postgres_exec(uri, "ALTER TABLE maps ADD CONSTRAINT maps_name_key UNIQUE (name)");
  postgres_exec(uri, "DROP TABLE session_ownership");
  postgres_exec(uri, "DROP INDEX edges_by_to");
  postgres_exec(uri, "UPDATE waymark_schema SET version = 3");
}

TEST_F(PostgresStore, AVersionThreeStoreIsMigratedToPerTenantNamesKeepingEveryRow) {
  map::MapId site = 0;
  map::SessionId session = 0;
  {
    store::PostgresStore made(uri());
    const map::TenantInfo acme = made.create_tenant("acme");
    made.create_tenant("zeta");
    site = made.create_map("site", map::TilingConfig{}, acme.id).id;
    session = made.create_session(site, "drive", "spinning").id;
    made.put_tile(site, tiles::TileKey{tiles::CellKey{0, 0, 0}, 0}, "tile", 3);
  }
  downgrade_to_version_three(uri());
  // Under version 3 the name is taken for every tenant.
  EXPECT_ANY_THROW(postgres_exec(uri(),
                                 "INSERT INTO maps (name, version, tile_edge, tile_precision, lod,"
                                 " tenant_id) SELECT 'site', 1, 32, 0.01, '', id FROM tenants"
                                 " WHERE name = 'zeta'"));
  store::PostgresStore store(uri());
  EXPECT_EQ(store.schema().opened_at, 3);
  EXPECT_EQ(store.schema().version, store::kPostgresSchemaVersion);
  const map::TenantId acme = store.find_tenant("acme")->id;
  const map::TenantId zeta = store.find_tenant("zeta")->id;
  const map::MapInfo kept = store.get_map(site);
  EXPECT_EQ(kept.name, "site");
  EXPECT_EQ(kept.tenant, acme);
  EXPECT_EQ(store.list_sessions(site).size(), 1u);
  EXPECT_EQ(store.list_tiles(site).size(), 1u);
  const map::MapInfo zeta_site = store.create_map("site", map::TilingConfig{}, zeta);
  EXPECT_NE(zeta_site.id, site);
  EXPECT_THROW(store.create_map("site", map::TilingConfig{}, acme), InputError);
  EXPECT_EQ(store.find_maps_named("site").size(), 2u);
  store.delete_map(site);
  EXPECT_THROW(store.get_session(session), InputError);
  EXPECT_EQ(store.find_map("site", zeta)->id, zeta_site.id);
}

TEST_F(PostgresStore, AnEmptyDatabaseIsNotCreatedWhenCreateIsOff) {
  map::StoreOptions options;
  options.create = false;
  EXPECT_THROW(store::PostgresStore(uri(), options), InputError);
}

TEST(PostgresStoreUri, AnUnreachableServerIsAClearErrorWithoutThePassword) {
  try {
    store::PostgresStore store(
        "postgresql://waymark:s3cret@/nodb?host=/nonexistent-waymark-socket-dir&connect_timeout=2");
    FAIL() << "connected to nothing";
  } catch (const InputError& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find("cannot connect"), std::string::npos) << message;
    EXPECT_EQ(message.find("s3cret"), std::string::npos) << message;
  }
}

// Map ownership (MapOwnership): one connection owns a map's work at a time;
// its writes commit only while it does; the database ends a connection that
// idles past its timeout (a paused owner), and the map passes on.
TEST_F(PostgresStore, MapOwnershipIsExclusiveAndFencesTheOwnersWrites) {
  store::PostgresStore first(uri());
  store::PostgresStore second(uri());
  const map::MapId map_id = first.create_map("owned").id;
  const map::SessionId session = first.create_session(map_id, "drive", "spinning").id;
  const map::KeyframeId k1 =
      first.add_keyframe(synthetic_keyframe(session, 0, pose_at(0, 0), 50, 1));
  // New keyframes start unworked; marking one is a write like any other.
  EXPECT_EQ(first.unworked_keyframes(map_id), std::vector<map::KeyframeId>{k1});

  ASSERT_TRUE(first.try_own(map_id, "first", 30.0));
  EXPECT_EQ(first.token(map_id), 1);
  EXPECT_FALSE(second.try_own(map_id, "second", 30.0));  // held: never waits
  EXPECT_TRUE(first.owns(map_id));
  EXPECT_FALSE(second.owns(map_id));
  first.mark_worked(k1);
  EXPECT_TRUE(second.worked(k1));
  EXPECT_TRUE(second.unworked_keyframes(map_id).empty());

  // A newer ownership generation (as a takeover writes it) fences the old
  // owner even while its connection and lock live on: its transaction is
  // rolled back whole.
  postgres_exec(uri(), "INSERT INTO map_ownership (map_id, token, owner, taken_at) VALUES (" +
                           std::to_string(map_id) + ", 2, 'elsewhere', 0)");
  const map::KeyframeId k2 =
      second.add_keyframe(synthetic_keyframe(session, 5, pose_at(1, 0), 50, 2));
  {
    map::Transaction transaction(first);
    first.mark_worked(k2);
    first.put_tile(map_id, tiles::TileKey{{0, 0, 0}, 0}, "tile", 1);
    EXPECT_THROW(transaction.commit(), map::OwnershipLost);
  }
  EXPECT_FALSE(second.worked(k2));
  EXPECT_FALSE(second.get_tile(map_id, tiles::TileKey{{0, 0, 0}, 0}).has_value());
  EXPECT_THROW(first.put_tile(map_id, tiles::TileKey{{0, 0, 0}, 0}, "tile", 1), map::OwnershipLost);
  EXPECT_FALSE(first.owns(map_id));  // and it knows
}

TEST_F(PostgresStore, ABusyOwnerKeepsTheMapAndACutOwnerLosesIt) {
  store::PostgresStore setup(uri());
  const map::MapId map_id = setup.create_map("owned").id;
  store::PostgresStore owner(uri());
  store::PostgresStore next(uri());
  ASSERT_TRUE(owner.try_own(map_id, "owner", 0.5));
  // Computing for longer than the timeout between two statements keeps the
  // map: the owner's keep-alive speaks for it (only a stopped process,
  // tested with real processes in tests/replicas, idles out).
  std::this_thread::sleep_for(std::chrono::milliseconds(1200));
  EXPECT_FALSE(next.try_own(map_id, "next", 30.0));
  EXPECT_TRUE(owner.owns(map_id));
  // Its connection cut (as an operator's pg_terminate_backend or the idle
  // timeout does), the lock goes and the next connection takes the map.
  postgres_exec(uri(),
                "SELECT pg_terminate_backend(pid) FROM pg_locks WHERE locktype ="
                " 'advisory' AND objsubid = 2 AND objid = " +
                    std::to_string(map_id));
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  ASSERT_TRUE(next.try_own(map_id, "next", 30.0));
  EXPECT_EQ(next.token(map_id), 2);
  // The old owner cannot write: its connection is gone (and a new one would
  // meet the fence).
  EXPECT_FALSE(owner.owns(map_id));
  EXPECT_ANY_THROW(owner.put_tile(map_id, tiles::TileKey{{0, 0, 0}, 0}, "tile", 1));
  EXPECT_FALSE(setup.get_tile(map_id, tiles::TileKey{{0, 0, 0}, 0}).has_value());
  next.put_tile(map_id, tiles::TileKey{{0, 0, 0}, 0}, "tile", 1);
  EXPECT_TRUE(setup.get_tile(map_id, tiles::TileKey{{0, 0, 0}, 0}).has_value());
}

long session_writes(const std::string& uri, map::SessionId session, std::int64_t token) {
  return std::stol(postgres_query(
      uri, "SELECT writes FROM session_ownership WHERE session_id = " + std::to_string(session) +
               " AND token = " + std::to_string(token)));
}

// Session ownership (MapOwnership::own_session): the newest writer of a
// session wins; an older one's commits of it are rolled back whole, and a
// takeover waits for a commit of the session in progress, so the new writer
// reads everything that committed.
TEST_F(PostgresStore, ASessionTakenByAnotherConnectionFencesTheOldWritersCommits) {
  store::PostgresStore setup(uri());
  const map::MapId map_id = setup.create_map("drives").id;
  const map::SessionId session = setup.create_session(map_id, "drive", "spinning").id;
  store::PostgresStore old_writer(uri());
  ASSERT_EQ(old_writer.own_session(session, "a", 0.0), 1);
  const map::KeyframeId k0 =
      old_writer.add_keyframe(synthetic_keyframe(session, 0, pose_at(0, 0), 50, 1));
  old_writer.put_scans(session, {{0, 0.0, k0, Eigen::Isometry3d::Identity()}});
  const long old_writes = session_writes(uri(), session, 1);
  EXPECT_EQ(old_writes, 2);  // each commit went through the fence

  store::PostgresStore new_writer(uri());
  ASSERT_EQ(new_writer.own_session(session, "b", 0.0), 2);
  // The old writer's keyframe and scan of one transaction: neither is kept.
  {
    map::Transaction transaction(old_writer);
    const map::KeyframeId k1 =
        old_writer.add_keyframe(synthetic_keyframe(session, 1, pose_at(1, 0), 50, 2));
    old_writer.put_scans(session, {{1, 0.1, k1, Eigen::Isometry3d::Identity()}});
    EXPECT_THROW(transaction.commit(), map::SessionMoved);
  }
  try {
    old_writer.put_scans(session, {{1, 0.1, k0, Eigen::Isometry3d::Identity()}});
    FAIL() << "a fenced writer stored a scan";
  } catch (const map::SessionMoved& e) {
    EXPECT_NE(std::string(e.what()).find("moved to another replica"), std::string::npos);
  }
  EXPECT_EQ(setup.list_scans(session).size(), 1u);
  EXPECT_EQ(setup.list_keyframes(map_id).size(), 1u);
  EXPECT_EQ(session_writes(uri(), session, 1), old_writes);
  new_writer.put_scans(session, {{1, 0.1, k0, Eigen::Isometry3d::Identity()}});
  EXPECT_EQ(setup.list_scans(session).size(), 2u);
  EXPECT_EQ(session_writes(uri(), session, 2), 1);

  // A takeover while the current writer's transaction is open waits for it;
  // that commit is kept (it came first) and the next writer reads it.
  std::optional<map::Transaction> open_write;
  open_write.emplace(new_writer);
  new_writer.put_scans(session, {{2, 0.2, k0, Eigen::Isometry3d::Identity()}});
  store::PostgresStore third(uri());
  auto takeover = std::async(std::launch::async, [&] {
    const std::int64_t token = third.own_session(session, "c", 0.0);
    return std::make_pair(token, third.list_scans(session).size());
  });
  EXPECT_EQ(takeover.wait_for(std::chrono::milliseconds(400)), std::future_status::timeout);
  open_write->commit();
  open_write.reset();
  ASSERT_EQ(takeover.wait_for(std::chrono::seconds(30)), std::future_status::ready);
  const auto [token, scans_seen] = takeover.get();
  EXPECT_EQ(token, 3);
  EXPECT_EQ(scans_seen, 3u);
  EXPECT_THROW(new_writer.put_scans(session, {{3, 0.3, k0, Eigen::Isometry3d::Identity()}}),
               map::SessionMoved);
  EXPECT_EQ(postgres_query(uri(),
                           "SELECT string_agg(owner || ':' || newest, ',' ORDER BY token)"
                           " FROM session_ownership WHERE session_id = " +
                               std::to_string(session)),
            "a:0,b:0,c:1");
}

// The odometry edge into a keyframe, by index (a keyframe of another
// replica's session arrives without it).
TEST_F(PostgresStore, TheOdometryEdgeIntoAKeyframeIsFoundByItsKeyframe) {
  store::PostgresStore store(uri());
  const map::MapId map_id = store.create_map("edges").id;
  const map::SessionId session = store.create_session(map_id, "drive", "spinning").id;
  std::vector<map::KeyframeId> ids;
  for (int i = 0; i < 4; ++i) {
    ids.push_back(store.add_keyframe(synthetic_keyframe(session, i, pose_at(i, 0), 20, i)));
  }
  map::Edge loop;
  loop.from = ids[0];
  loop.to = ids[3];
  loop.kind = map::EdgeKind::kLoop;
  store.add_edge(loop);
  map::Edge odometry;
  odometry.from = ids[2];
  odometry.to = ids[3];
  odometry.from_T_to = pose_at(1, 0.5);
  odometry.information(2, 2) = 7.0;
  odometry.id = store.add_edge(odometry);
  const std::optional<map::Edge> found = store.odometry_edge_to(ids[3]);
  ASSERT_TRUE(found.has_value());
  EXPECT_EQ(found->id, odometry.id);
  EXPECT_EQ(found->from, ids[2]);
  EXPECT_EQ(found->kind, map::EdgeKind::kOdometry);
  EXPECT_TRUE(found->from_T_to.isApprox(odometry.from_T_to));
  EXPECT_EQ(found->information(2, 2), 7.0);
  EXPECT_FALSE(store.odometry_edge_to(ids[0]).has_value());
  EXPECT_FALSE(store.odometry_edge_to(ids[1]).has_value());
}

TEST_F(PostgresStore, ListenersHearOtherProcessesNotificationsAfterCommit) {
  store::PostgresStore writer(uri());
  store::PostgresListener listener(uri());
  // Notifications of this process are skipped (its own events are already
  // on its bus): a listener in another process is what hears them. Here the
  // other process is a plain libpq session.
  postgres_exec(uri(), "SELECT pg_notify('waymark_map_events', 'elsewhere/1/2 wm1 t 1 7')");
  const map::StoreListener::Batch heard = listener.wait(2.0);
  ASSERT_EQ(heard.payloads.size(), 1u);
  EXPECT_EQ(heard.payloads[0], "wm1 t 1 7");
  {
    map::Transaction transaction(writer);
    writer.notify("wm1 t 1 8");
    transaction.commit();
  }
  EXPECT_TRUE(listener.wait(0.3).payloads.empty());  // this process's own
}

// A transaction of the test's own holding a table lock: readers of the
// table wait until it ends (the destructor rolls it back).
class HeldTableLock {
 public:
  HeldTableLock(const std::string& uri, const std::string& table) : db_(PQconnectdb(uri.c_str())) {
    if (PQstatus(db_) != CONNECTION_OK) throw std::runtime_error(PQerrorMessage(db_));
    run("BEGIN");
    run("LOCK TABLE " + table + " IN ACCESS EXCLUSIVE MODE");
  }
  ~HeldTableLock() {
    run("ROLLBACK");
    PQfinish(db_);
  }
  HeldTableLock(const HeldTableLock&) = delete;
  HeldTableLock& operator=(const HeldTableLock&) = delete;

 private:
  void run(const std::string& sql) {
    PGresult* r = PQexec(db_, sql.c_str());
    const bool ok = PQresultStatus(r) == PGRES_COMMAND_OK;
    PQclear(r);
    if (!ok) throw std::runtime_error(sql + ": " + PQerrorMessage(db_));
  }
  PGconn* db_;
};

// The keyframe ids of the KeyframeCommitted events a builder publishes.
class HeardKeyframes {
 public:
  explicit HeardKeyframes(mapping::EventBus& bus) : bus_(bus) {
    subscription_ = bus_.subscribe([this](const mapping::MapEvent& event) {
      if (const auto* k = std::get_if<mapping::KeyframeCommitted>(&event)) {
        const std::lock_guard lock(mutex_);
        heard_.insert(k->keyframe);
        changed_.notify_all();
      }
    });
  }
  ~HeardKeyframes() { bus_.unsubscribe(subscription_); }
  HeardKeyframes(const HeardKeyframes&) = delete;
  HeardKeyframes& operator=(const HeardKeyframes&) = delete;

  bool wait_for(map::KeyframeId keyframe, double seconds) {
    std::unique_lock lock(mutex_);
    return changed_.wait_for(lock, std::chrono::duration<double>(seconds),
                             [&] { return heard_.count(keyframe) != 0; });
  }

 private:
  mapping::EventBus& bus_;
  mapping::EventBus::Subscription subscription_;
  std::mutex mutex_;
  std::condition_variable changed_;
  std::set<map::KeyframeId> heard_;
};

// Another process's KeyframeCommitted notification for `map`.
void notify_keyframe(const std::string& uri, map::MapId map, map::KeyframeId keyframe) {
  mapping::KeyframeCommitted k;
  k.map = map;
  k.session = 1;
  k.keyframe = keyframe;
  const std::string payload = "elsewhere/1/2 " + mapping::encode_remote_event(k).at(0);
  postgres_exec(uri, "SELECT pg_notify('waymark_map_events', '" + payload + "')");
}

// The same notification again until `heard` has it: a replica's listener
// connects on its follower thread, and what is sent before is not heard.
bool notify_until_heard(const std::string& uri, map::MapId map, map::KeyframeId keyframe,
                        HeardKeyframes& heard) {
  for (int attempt = 0; attempt < 60; ++attempt) {
    notify_keyframe(uri, map, keyframe);
    if (heard.wait_for(keyframe, 0.5)) return true;
  }
  return false;
}

mapping::MapBuilderOptions replica_options(const std::string& uri, const std::string& name) {
  mapping::MapBuilderOptions options;
  options.mode = mapping::WorkMode::kBackground;
  mapping::SharedOwnership shared;
  shared.replica = name;
  shared.poll_seconds = 600.0;  // the maps are listed once, at the start
  shared.timeout_seconds = 1200.0;
  options.shared = shared;
  options.listener = [uri] { return map::open_store_listener(uri); };
  return options;
}

// Whether a map is an aerial layer never changes: a replica that knows the
// map hears its keyframe notifications without reading its row again. Here
// the maps table is locked: a replica reading it would wait, and the second
// notification would not be heard.
TEST_F(PostgresStore, AReplicaHearsAKnownLayersKeyframesWithoutReadingItsMapAgain) {
  store::PostgresStore setup(uri());
  setup.create_map("site");
  const map::MapInfo layer = setup.create_map(mapping::aerial_layer_name("site"));
  mapping::MapBuilder replica(mapping::store_factory(uri()), replica_options(uri(), "r1"));
  HeardKeyframes heard(replica.events());
  // Heard one after another on the replica's one follower thread: once the
  // last is heard, the first ones are handled and the start's listing of
  // the maps is done.
  ASSERT_TRUE(notify_until_heard(uri(), layer.id, 101, heard));
  notify_keyframe(uri(), layer.id, 102);
  ASSERT_TRUE(heard.wait_for(102, 30.0));
  notify_keyframe(uri(), layer.id, 103);
  ASSERT_TRUE(heard.wait_for(103, 30.0));

  const HeldTableLock lock(uri(), "maps");
  notify_keyframe(uri(), layer.id, 104);
  notify_keyframe(uri(), layer.id, 105);
  EXPECT_TRUE(heard.wait_for(104, 30.0));
  EXPECT_TRUE(heard.wait_for(105, 10.0))
      << "the replica read the layer's map row again for a keyframe notification";
}

// A replica's drain is bounded by the work its workers had when it began:
// another replica's keyframe of a map it has no worker for starts none,
// and a map it competed for but did not own it does not take when the map
// comes free (the replica that is not draining takes it).
TEST_F(PostgresStore, ADrainingReplicaStartsNoWorkerAndTakesNoMap) {
  store::PostgresStore setup(uri());
  const map::MapInfo held = setup.create_map("held");
  const map::MapInfo site = setup.create_map("site");
  const map::MapInfo layer = setup.create_map(mapping::aerial_layer_name("site"));
  auto holder = std::make_unique<store::PostgresStore>(uri());
  ASSERT_TRUE(holder->try_own(held.id, "holder", 600.0));

  mapping::MapBuilderOptions fast = replica_options(uri(), "draining");
  fast.shared->poll_seconds = 0.05;  // it would win any race for the map
  mapping::MapBuilderOptions slow = replica_options(uri(), "serving");
  slow.shared->poll_seconds = 0.5;
  mapping::MapBuilder draining(mapping::store_factory(uri()), fast);
  mapping::MapBuilder serving(mapping::store_factory(uri()), slow);
  HeardKeyframes heard_draining(draining.events());
  HeardKeyframes heard_serving(serving.events());
  // Both compete for `held`: a keyframe notification starts their workers.
  ASSERT_TRUE(notify_until_heard(uri(), held.id, 201, heard_draining));
  ASSERT_TRUE(notify_until_heard(uri(), held.id, 201, heard_serving));
  notify_keyframe(uri(), layer.id, 202);  // heard after 201 is handled
  ASSERT_TRUE(heard_draining.wait_for(202, 30.0));
  ASSERT_TRUE(heard_serving.wait_for(202, 30.0));
  EXPECT_EQ(draining.maps_with_workers(), std::vector<map::MapId>{held.id});

  EXPECT_TRUE(draining.flush_all_until(std::chrono::steady_clock::now() + 5s).empty());
  notify_keyframe(uri(), site.id, 203);
  notify_keyframe(uri(), layer.id, 204);
  ASSERT_TRUE(heard_draining.wait_for(204, 30.0));
  EXPECT_EQ(draining.maps_with_workers(), std::vector<map::MapId>{held.id})
      << "the draining replica started a worker for another replica's keyframe";

  holder.reset();  // `held` comes free
  const auto newest_owner = [&] {
    return postgres_query(uri(), "SELECT owner FROM map_ownership WHERE map_id = " +
                                     std::to_string(held.id) + " ORDER BY token DESC LIMIT 1");
  };
  const auto deadline = std::chrono::steady_clock::now() + 30s;
  while (newest_owner() == "holder" && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(20ms);
  EXPECT_EQ(newest_owner(), "serving");
}

}  // namespace
}  // namespace waymark::test