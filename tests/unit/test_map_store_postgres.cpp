// The PostgreSQL backend: the whole MapStore contract on a real server, and
// what only a shared database has (several connections writing one map, a
// schema guarded against other versions, connection errors).
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <functional>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "common/error.hpp"
#include "map_fixtures.hpp"
#include "map_store_contract.hpp"
#include "postgres_server.hpp"
#include "store/postgres_store.hpp"

namespace waymark::test {
namespace {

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
  const map::TenantInfo acme = store.create_tenant("acme");
  store.set_map_tenant(map_id, acme.id);
  EXPECT_EQ(store.get_map(map_id).tenant, acme.id);
}

// A version-3 store as builds before per-tenant map names wrote it.
void downgrade_to_version_three(const std::string& uri) {
  postgres_exec(uri, "DROP INDEX maps_name_per_tenant");
  postgres_exec(uri, "ALTER TABLE maps ADD CONSTRAINT maps_name_key UNIQUE (name)");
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

}  // namespace
}  // namespace waymark::test