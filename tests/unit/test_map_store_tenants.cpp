// Tenants, map ownership and API key records: part of the MapStore contract,
// so these run on every backend (SQLite here, PostgreSQL through its
// instantiation in test_map_store_postgres.cpp). Also the key format and
// hashing of auth/api_key.hpp.
#include <gtest/gtest.h>

#include <sqlite3.h>

#include <algorithm>
#include <atomic>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "auth/api_key.hpp"
#include "common/error.hpp"
#include "map_fixtures.hpp"
#include "map_store_contract.hpp"
#include "store/sqlite_store.hpp"

namespace waymark::test {
namespace {

using map::KeyRole;

TEST_P(MapStoreContract, TenantsAreCreatedOnceAndFoundByName) {
  auto store = open();
  const map::TenantInfo acme = store->create_tenant("acme");
  const map::TenantInfo zeta = store->create_tenant("zeta");
  EXPECT_NE(acme.id, zeta.id);
  EXPECT_THROW(store->create_tenant("acme"), InputError);
  EXPECT_THROW(store->create_tenant(""), InputError);
  ASSERT_TRUE(store->find_tenant("zeta"));
  EXPECT_EQ(store->find_tenant("zeta")->id, zeta.id);
  EXPECT_FALSE(store->find_tenant("nobody"));
  EXPECT_EQ(store->get_tenant(acme.id).name, "acme");
  EXPECT_THROW(store->get_tenant(acme.id + zeta.id + 100), InputError);
  const auto all = store->list_tenants();
  ASSERT_EQ(all.size(), 2u);
  EXPECT_EQ(all[0].name, "acme");
  EXPECT_EQ(all[1].name, "zeta");
}

TEST_P(MapStoreContract, AMapBelongsToItsTenantAcrossReopening) {
  {
    auto store = open();
    const map::TenantInfo acme = store->create_tenant("acme");
    const map::MapInfo owned = store->create_map("owned");
    const map::MapInfo free = store->create_map("free");
    EXPECT_FALSE(owned.tenant);
    const std::int64_t before = store->get_map(owned.id).version;
    store->set_map_tenant(owned.id, acme.id);
    EXPECT_GT(store->get_map(owned.id).version, before);
    EXPECT_THROW(store->set_map_tenant(owned.id, acme.id + 100), InputError);
    EXPECT_THROW(store->set_map_tenant(free.id + owned.id + 100, acme.id), InputError);
  }
  auto store = open();
  const auto acme = store->find_tenant("acme");
  ASSERT_TRUE(acme);
  ASSERT_TRUE(store->find_map("owned")->tenant);
  EXPECT_EQ(*store->find_map("owned")->tenant, acme->id);
  EXPECT_FALSE(store->find_map("free")->tenant);
  for (const map::MapInfo& m : store->list_maps()) {
    EXPECT_EQ(m.tenant.has_value(), m.name == "owned") << m.name;
  }
}

TEST_P(MapStoreContract, MapNamesAreUniquePerTenantAndTwoTenantsMayShareOne) {
  map::MapId acme_site = 0;
  map::MapId zeta_site = 0;
  map::MapId free_site = 0;
  {
    auto store = open();
    const map::TenantInfo acme = store->create_tenant("acme");
    const map::TenantInfo zeta = store->create_tenant("zeta");
    map::TilingConfig coarse;
    coarse.tile_edge_m = 64.0;
    acme_site = store->create_map("site", map::TilingConfig{}, acme.id).id;
    zeta_site = store->create_map("site", coarse, zeta.id).id;
    free_site = store->create_map("site").id;
    EXPECT_NE(acme_site, zeta_site);
    // Taken within one tenant only, the maps of no tenant being one more.
    EXPECT_THROW(store->create_map("site", map::TilingConfig{}, acme.id), InputError);
    EXPECT_THROW(store->create_map("site", coarse, zeta.id), InputError);
    EXPECT_THROW(store->create_map("site"), InputError);
    EXPECT_THROW(store->create_map("lone", map::TilingConfig{}, acme.id + zeta.id + 100),
                 InputError);
    // A map moved to a tenant that already holds its name is refused.
    const map::MapInfo lone = store->create_map("lone", map::TilingConfig{}, zeta.id);
    const map::MapInfo stray = store->create_map("lone");
    EXPECT_THROW(store->set_map_tenant(stray.id, zeta.id), InputError);
    EXPECT_NO_THROW(store->set_map_tenant(lone.id, zeta.id));  // its own tenant: no change
    EXPECT_FALSE(store->get_map(stray.id).tenant);
  }
  auto store = open();  // reopened: the rows and the unique key are durable
  const map::TenantId acme = store->find_tenant("acme")->id;
  const map::TenantId zeta = store->find_tenant("zeta")->id;
  ASSERT_TRUE(store->find_map("site", acme));
  ASSERT_TRUE(store->find_map("site", zeta));
  ASSERT_TRUE(store->find_map("site", std::nullopt));
  EXPECT_EQ(store->find_map("site", acme)->id, acme_site);
  EXPECT_EQ(store->find_map("site", zeta)->id, zeta_site);
  EXPECT_EQ(store->find_map("site", std::nullopt)->id, free_site);
  EXPECT_EQ(store->find_map("site", zeta)->tiling.tile_edge_m, 64.0);
  EXPECT_EQ(*store->find_map("site", zeta)->tenant, zeta);
  EXPECT_FALSE(store->find_map("nowhere", acme));
  const std::vector<map::MapInfo> named = store->find_maps_named("site");
  ASSERT_EQ(named.size(), 3u);
  EXPECT_EQ(named[0].id, acme_site);
  EXPECT_EQ(named[1].id, zeta_site);
  EXPECT_EQ(named[2].id, free_site);
  // A plain name held by several tenants is ambiguous and says by whom.
  try {
    (void)store->find_map("site");
    ADD_FAILURE() << "an ambiguous name was resolved";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("'acme', 'zeta', (no tenant)"), std::string::npos)
        << e.what();
  }
  // Addresses tell them apart: TENANT:NAME, and :NAME for no tenant.
  EXPECT_EQ(map::find_map_at(*store, "zeta:site")->id, zeta_site);
  EXPECT_EQ(map::find_map_at(*store, "acme:site")->id, acme_site);
  EXPECT_EQ(map::find_map_at(*store, ":site")->id, free_site);
  EXPECT_EQ(map::qualified_map_name(*store, store->get_map(zeta_site)), "zeta:site");
  EXPECT_EQ(map::qualified_map_name(*store, store->get_map(free_site)), ":site");
  EXPECT_FALSE(map::find_map_at(*store, "zeta:nowhere"));
  EXPECT_THROW(map::find_map_at(*store, "nobody:site"), InputError);
  // Deleting one tenant's map leaves the others' of the same name.
  store->delete_map(acme_site);
  EXPECT_FALSE(store->find_map("site", acme));
  EXPECT_EQ(store->find_map("site", zeta)->id, zeta_site);
  EXPECT_EQ(store->find_maps_named("site").size(), 2u);
  EXPECT_NO_THROW(store->create_map("site", map::TilingConfig{}, acme));
}

TEST_P(MapStoreContract, DeletingAMapRemovesEverythingItHolds) {
  auto store = open();
  const map::MapInfo doomed = store->create_map("doomed");
  const map::MapInfo kept = store->create_map("kept");
  const map::SessionInfo s = store->create_session(doomed.id, "run", "hdl64");
  const map::KeyframeId k1 = store->add_keyframe(synthetic_keyframe(s.id, 0, pose_at(0, 0), 50, 1));
  const map::KeyframeId k2 = store->add_keyframe(synthetic_keyframe(s.id, 5, pose_at(2, 0), 50, 2));
  map::Edge edge;
  edge.from = k1;
  edge.to = k2;
  store->add_edge(edge);
  store->put_scans(s.id, {{0, 0.0, k1, Eigen::Isometry3d::Identity()}});
  store->put_tile(doomed.id, tiles::TileKey{tiles::CellKey{0, 0, 0}, 0}, "tile", 3);
  store->set_keyframe_cells(k1, {tiles::CellKey{0, 0, 0}});
  const map::SessionInfo other = store->create_session(kept.id, "run", "hdl64");
  store->add_keyframe(synthetic_keyframe(other.id, 0, pose_at(0, 0), 50, 3));

  store->delete_map(doomed.id);
  EXPECT_FALSE(store->find_map("doomed"));
  EXPECT_THROW(store->get_session(s.id), InputError);
  EXPECT_THROW(store->get_keyframe(k1), InputError);
  EXPECT_TRUE(store->list_keyframes(doomed.id).empty());
  EXPECT_TRUE(store->list_edges(doomed.id).empty());
  EXPECT_TRUE(store->list_tiles(doomed.id).empty());
  EXPECT_TRUE(store->cell_keyframes(doomed.id, tiles::CellKey{0, 0, 0}).empty());
  EXPECT_EQ(store->list_keyframes(kept.id).size(), 1u);
  EXPECT_THROW(store->delete_map(doomed.id), InputError);
  // The name is free again.
  EXPECT_NO_THROW(store->create_map("doomed"));
}

TEST_P(MapStoreContract, ApiKeyRecordsRoundTripAndRevoke) {
  auto store = open();
  const map::TenantInfo acme = store->create_tenant("acme");
  const map::TenantInfo zeta = store->create_tenant("zeta");
  const auth::NewKey a = auth::make_api_key(acme.id, KeyRole::kIngest);
  const auth::NewKey b = auth::make_api_key(zeta.id, KeyRole::kRead);
  const auth::NewKey c = auth::make_api_key(acme.id, KeyRole::kAdmin);
  store->add_api_key(a.record);
  store->add_api_key(b.record);
  store->add_api_key(c.record);
  EXPECT_THROW(store->add_api_key(a.record), InputError);  // id taken
  map::ApiKeyRecord orphan = auth::make_api_key(acme.id + zeta.id + 100, KeyRole::kRead).record;
  EXPECT_THROW(store->add_api_key(orphan), InputError);  // no such tenant
  map::ApiKeyRecord bad = auth::make_api_key(acme.id, KeyRole::kRead).record;
  bad.id = "has space";
  EXPECT_THROW(store->add_api_key(bad), InputError);

  const auto found = store->find_api_key(a.record.id);
  ASSERT_TRUE(found);
  EXPECT_EQ(found->tenant, acme.id);
  EXPECT_EQ(found->role, KeyRole::kIngest);
  EXPECT_EQ(found->salt, a.record.salt);  // binary bytes kept exactly
  EXPECT_EQ(found->hash, a.record.hash);
  EXPECT_DOUBLE_EQ(found->created_unix_s, a.record.created_unix_s);
  EXPECT_FALSE(found->revoked);
  EXPECT_TRUE(auth::verify_secret(*found, auth::parse_api_key(a.key)->secret));
  EXPECT_FALSE(auth::verify_secret(*found, auth::parse_api_key(b.key)->secret));
  EXPECT_FALSE(store->find_api_key("0000000000000000"));

  const auto all = store->list_api_keys(std::nullopt);
  ASSERT_EQ(all.size(), 3u);
  EXPECT_EQ(all[0].id, a.record.id);  // in creation order
  EXPECT_EQ(all[2].id, c.record.id);
  const auto acme_keys = store->list_api_keys(acme.id);
  ASSERT_EQ(acme_keys.size(), 2u);
  for (const auto& k : acme_keys) EXPECT_EQ(k.tenant, acme.id);

  EXPECT_TRUE(store->revoke_api_key(a.record.id));
  EXPECT_FALSE(store->revoke_api_key(a.record.id));  // already revoked
  EXPECT_FALSE(store->revoke_api_key("0000000000000000"));
  const auto revoked = store->find_api_key(a.record.id);
  ASSERT_TRUE(revoked);
  EXPECT_TRUE(revoked->revoked);
  EXPECT_FALSE(auth::verify_secret(*revoked, auth::parse_api_key(a.key)->secret));
}

void run_sql(sqlite3* db, const char* sql) {
  char* error = nullptr;
  ASSERT_EQ(sqlite3_exec(db, sql, nullptr, nullptr, &error), SQLITE_OK) << sql << ": " << error;
}

// A version-4 file as builds before the keyframe_cells rebuild wrote it:
// the table with map_id declared between its key's columns.
void downgrade_to_version_four(const std::string& path) {
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  run_sql(db,
          "CREATE TABLE keyframe_cells_v1 ("
          " keyframe_id INTEGER NOT NULL REFERENCES keyframes(id) ON DELETE CASCADE,"
          " map_id INTEGER NOT NULL, cell INTEGER NOT NULL,"
          " PRIMARY KEY (keyframe_id, cell)) WITHOUT ROWID");
  run_sql(db, "INSERT INTO keyframe_cells_v1 SELECT keyframe_id, map_id, cell FROM keyframe_cells");
  run_sql(db, "DROP TABLE keyframe_cells");
  run_sql(db, "ALTER TABLE keyframe_cells_v1 RENAME TO keyframe_cells");
  run_sql(db, "CREATE INDEX keyframe_cells_by_cell ON keyframe_cells(map_id, cell)");
  run_sql(db, "UPDATE waymark_schema SET version = 4");
  sqlite3_close(db);
}

// A version-3 file as builds before SQLite kept worked keyframes wrote it:
// a store of this build without the column and its index.
void downgrade_to_version_three(const std::string& path) {
  downgrade_to_version_four(path);
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  run_sql(db, "DROP INDEX keyframes_unworked");
  run_sql(db, "ALTER TABLE keyframes DROP COLUMN worked");
  run_sql(db, "UPDATE waymark_schema SET version = 3");
  sqlite3_close(db);
}

// A version-1 file as builds before tenants wrote it: a store of this build
// with what versions 2 to 4 added taken away again (SQLite rebuilds a table
// to drop a referencing column).
void downgrade_to_version_one(const std::string& path) {
  downgrade_to_version_three(path);
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  run_sql(db, "PRAGMA foreign_keys = OFF");
  run_sql(db, "DROP TABLE api_keys");
  run_sql(db,
          "CREATE TABLE maps_v1 (id INTEGER PRIMARY KEY, name TEXT NOT NULL UNIQUE,"
          " version INTEGER NOT NULL, origin_lat REAL, origin_lon REAL, origin_h REAL,"
          " tile_edge REAL NOT NULL, tile_precision REAL NOT NULL, lod TEXT NOT NULL)");
  run_sql(db,
          "INSERT INTO maps_v1 SELECT id, name, version, origin_lat, origin_lon, origin_h,"
          " tile_edge, tile_precision, lod FROM maps");
  run_sql(db, "DROP TABLE maps");
  run_sql(db, "ALTER TABLE maps_v1 RENAME TO maps");
  run_sql(db, "DROP TABLE tenants");
  run_sql(db, "UPDATE waymark_schema SET version = 1");
  sqlite3_close(db);
}

TEST(StoreFiles, AVersionOneStoreIsMigratedKeepingItsMaps) {
  TempDir dir;
  const std::string path = dir.file("v1.db");
  map::MapId map_id = 0;
  {
    store::SqliteStore made(path);
    EXPECT_EQ(made.schema().version, store::kSqliteSchemaVersion);
    EXPECT_EQ(made.schema().opened_at, 0);  // created now
    map_id = made.create_map("old").id;
    made.create_session(map_id, "drive", "spinning");
  }
  downgrade_to_version_one(path);
  {
    store::SqliteStore store(path);
    EXPECT_EQ(store.schema().version, store::kSqliteSchemaVersion);
    EXPECT_EQ(store.schema().opened_at, 1);
    const map::MapInfo old = store.get_map(map_id);
    EXPECT_EQ(old.name, "old");
    EXPECT_FALSE(old.tenant.has_value());
    EXPECT_EQ(store.list_sessions(map_id).size(), 1u);
    const map::TenantInfo acme = store.create_tenant("acme");
    store.set_map_tenant(map_id, acme.id);
  }
  store::SqliteStore again(path);
  EXPECT_EQ(again.schema().opened_at, store::kSqliteSchemaVersion);  // nothing left to do
  EXPECT_TRUE(again.get_map(map_id).tenant.has_value());
}

// A version-2 file as builds before per-tenant map names wrote it: maps.name
// unique across the store again (the table rebuilt as version 2 made it).
void downgrade_to_version_two(const std::string& path) {
  downgrade_to_version_three(path);
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  run_sql(db, "PRAGMA foreign_keys = OFF");
  run_sql(db,
          "CREATE TABLE maps_v2 (id INTEGER PRIMARY KEY, name TEXT NOT NULL UNIQUE,"
          " version INTEGER NOT NULL, origin_lat REAL, origin_lon REAL, origin_h REAL,"
          " tile_edge REAL NOT NULL, tile_precision REAL NOT NULL, lod TEXT NOT NULL,"
          " tenant_id INTEGER REFERENCES tenants(id))");
  run_sql(db, "INSERT INTO maps_v2 SELECT * FROM maps");
  run_sql(db, "DROP TABLE maps");
  run_sql(db, "ALTER TABLE maps_v2 RENAME TO maps");
  run_sql(db, "UPDATE waymark_schema SET version = 2");
  sqlite3_close(db);
}

// One row of each kind a migration must keep: tenant "acme"'s map "site"
// with an origin, a session "drive" with `keyframes` keyframes, an edge
// between the first two, a scan and a tile.
struct StoredRows {
  map::MapId site = 0;
  map::SessionId session = 0;
  std::vector<map::KeyframeId> keyframes;
};

StoredRows store_one_of_each(map::MapStore& store, int keyframes) {
  StoredRows rows;
  const map::TenantInfo acme = store.create_tenant("acme");
  rows.site = store.create_map("site", map::TilingConfig{}, acme.id).id;
  store.set_geodetic_origin(rows.site, geo::Geodetic{47.5, 8.5, 400.0});
  rows.session = store.create_session(rows.site, "drive", "spinning").id;
  for (int i = 0; i < keyframes; ++i) {
    rows.keyframes.push_back(
        store.add_keyframe(synthetic_keyframe(rows.session, i, pose_at(2.0 * i, 0), 50, 1 + i)));
  }
  map::Edge edge;
  edge.from = rows.keyframes.at(0);
  edge.to = rows.keyframes.at(1);
  store.add_edge(edge);
  store.put_scans(rows.session, {{0, 0.0, rows.keyframes[0], Eigen::Isometry3d::Identity()}});
  store.put_tile(rows.site, tiles::TileKey{tiles::CellKey{0, 0, 0}, 0}, "tile", 3);
  return rows;
}

TEST(StoreFiles, AVersionTwoStoreIsMigratedToPerTenantNamesKeepingEveryRow) {
  TempDir dir;
  const std::string path = dir.file("v2.db");
  map::MapId free = 0;
  StoredRows rows;
  {
    store::SqliteStore made(path);
    rows = store_one_of_each(made, 2);
    made.create_tenant("zeta");
    free = made.create_map("free").id;
  }
  const map::MapId site = rows.site;
  const map::SessionId session = rows.session;
  downgrade_to_version_two(path);
  {
    // Under version 2 the name is taken for every tenant.
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
    EXPECT_NE(sqlite3_exec(db,
                           "INSERT INTO maps (name, version, tile_edge, tile_precision, lod,"
                           " tenant_id) VALUES ('site', 1, 32, 0.01, '', 2)",
                           nullptr, nullptr, nullptr),
              SQLITE_OK);
    sqlite3_close(db);
  }
  store::SqliteStore store(path);
  EXPECT_EQ(store.schema().opened_at, 2);
  EXPECT_EQ(store.schema().version, store::kSqliteSchemaVersion);
  EXPECT_EQ(store.integrity_check(), "ok");
  const map::TenantId acme = store.find_tenant("acme")->id;
  const map::TenantId zeta = store.find_tenant("zeta")->id;
  // Every row kept, with its ids, and the references still hold.
  const map::MapInfo kept = store.get_map(site);
  EXPECT_EQ(kept.name, "site");
  EXPECT_EQ(kept.tenant, acme);
  ASSERT_TRUE(kept.origin);
  EXPECT_EQ(kept.origin->lat_deg, 47.5);
  EXPECT_FALSE(store.get_map(free).tenant);
  EXPECT_EQ(store.list_sessions(site).size(), 1u);
  EXPECT_EQ(store.list_keyframes(site).size(), 2u);
  EXPECT_EQ(store.list_edges(site).size(), 1u);
  EXPECT_EQ(store.list_scans(session).size(), 1u);
  EXPECT_EQ(store.list_tiles(site).size(), 1u);
  // Now another tenant may take the name; the owner still may not.
  const map::MapInfo zeta_site = store.create_map("site", map::TilingConfig{}, zeta);
  EXPECT_NE(zeta_site.id, site);
  EXPECT_THROW(store.create_map("site", map::TilingConfig{}, acme), InputError);
  // Foreign keys follow the rebuilt table: deleting the map cascades.
  store.delete_map(site);
  EXPECT_THROW(store.get_session(session), InputError);
  EXPECT_TRUE(store.list_tiles(site).empty());
  EXPECT_EQ(store.find_map("site", zeta)->id, zeta_site.id);
}

// Version 4 keeps which keyframes' map-level work is done. A version-3 file
// keeps every row with its ids; its keyframes count as worked (their work
// ran, or was lost, before the store could say), and the keyframes stored
// from then on are unworked until their worker marks them.
TEST(StoreFiles, AVersionThreeStoreGetsWorkedKeyframesKeepingEveryRow) {
  TempDir dir;
  const std::string path = dir.file("v3.db");
  StoredRows rows;
  {
    store::SqliteStore made(path);
    rows = store_one_of_each(made, 3);
    made.set_keyframe_cells(rows.keyframes[0], {tiles::CellKey{0, 0, 0}});
  }
  const map::MapId site = rows.site;
  const map::SessionId session = rows.session;
  const std::vector<map::KeyframeId>& old_keyframes = rows.keyframes;
  downgrade_to_version_three(path);
  {
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
    EXPECT_NE(sqlite3_exec(db, "SELECT worked FROM keyframes", nullptr, nullptr, nullptr),
              SQLITE_OK)
        << "the downgraded file still has the column";
    sqlite3_close(db);
  }
  store::SqliteStore store(path);
  EXPECT_EQ(store.schema().opened_at, 3);
  EXPECT_EQ(store.schema().version, store::kSqliteSchemaVersion);
  EXPECT_EQ(store.integrity_check(), "ok");
  // Every row kept, with its ids.
  const map::MapInfo kept = store.get_map(site);
  EXPECT_EQ(kept.name, "site");
  EXPECT_EQ(kept.tenant, store.find_tenant("acme")->id);
  ASSERT_TRUE(kept.origin);
  EXPECT_EQ(kept.origin->h_m, 400.0);
  std::vector<map::KeyframeId> listed;
  for (const map::KeyframeMeta& k : store.list_keyframes(site)) listed.push_back(k.id);
  EXPECT_EQ(listed, old_keyframes);
  EXPECT_EQ(store.get_keyframe(old_keyframes[2]).cloud.size(), 50u);
  EXPECT_EQ(store.list_edges(site).size(), 1u);
  EXPECT_EQ(store.list_scans(session).size(), 1u);
  EXPECT_EQ(store.list_tiles(site).size(), 1u);
  EXPECT_EQ(store.keyframe_cells(old_keyframes[0]).size(), 1u);
  EXPECT_EQ(store.untiled_keyframes(site).size(), 2u) << "tiled flags kept";
  // The old keyframes count as worked; a new one is not, until marked.
  EXPECT_TRUE(store.unworked_keyframes(site).empty());
  for (const map::KeyframeId id : old_keyframes) EXPECT_TRUE(store.worked(id));
  const map::KeyframeId fresh =
      store.add_keyframe(synthetic_keyframe(session, 3, pose_at(6.0, 0), 50, 9));
  EXPECT_EQ(store.unworked_keyframes(site), std::vector<map::KeyframeId>{fresh});
  EXPECT_FALSE(store.worked(fresh));
  store.mark_worked(fresh);
  EXPECT_TRUE(store.worked(fresh));
  EXPECT_TRUE(store.unworked_keyframes(site).empty());
  store::SqliteStore again(path);
  EXPECT_EQ(again.schema().opened_at, store::kSqliteSchemaVersion);  // nothing left to do
}

// Version 5 rebuilds keyframe_cells with its key's columns first, the
// layout SQLite's integrity_check reads right (version 4's put map_id
// between them, and SQLite 3.40 reported a NULL in every row). Every cell
// is kept, found by keyframe and by cell, and deletes still cascade.
TEST(StoreFiles, AVersionFourStoreKeepsItsKeyframeCellsAndChecksClean) {
  TempDir dir;
  const std::string path = dir.file("v4.db");
  StoredRows rows;
  const std::vector<tiles::CellKey> cells = {tiles::CellKey{0, 0, 0}, tiles::CellKey{1, -2, 0}};
  {
    store::SqliteStore made(path);
    rows = store_one_of_each(made, 3);
    made.set_keyframe_cells(rows.keyframes[0], cells);
    made.set_keyframe_cells(rows.keyframes[1], {cells[1]});
  }
  downgrade_to_version_four(path);
  store::SqliteStore store(path);
  EXPECT_EQ(store.schema().opened_at, 4);
  EXPECT_EQ(store.schema().version, store::kSqliteSchemaVersion);
  EXPECT_EQ(store.integrity_check(), "ok");
  std::vector<tiles::CellKey> first = store.keyframe_cells(rows.keyframes[0]);
  std::sort(first.begin(), first.end());
  EXPECT_EQ(first, cells);
  EXPECT_EQ(store.keyframe_cells(rows.keyframes[1]), std::vector<tiles::CellKey>{cells[1]});
  EXPECT_EQ(store.cell_keyframes(rows.site, cells[1]),
            (std::vector<map::KeyframeId>{rows.keyframes[0], rows.keyframes[1]}));
  store.delete_map(rows.site);
  EXPECT_TRUE(store.cell_keyframes(rows.site, cells[1]).empty());
  EXPECT_EQ(store.integrity_check(), "ok");
}

TEST(StoreFiles, ProcessesOpeningOneNewFileTogetherCreateTheSchemaOnce) {
  TempDir dir;
  const std::string path = dir.file("new.db");
  constexpr int kOpeners = 4;
  std::vector<map::SchemaInfo> seen(kOpeners);
  std::vector<std::string> errors(kOpeners);
  std::atomic<int> waiting{kOpeners};
  std::vector<std::thread> threads;
  for (int i = 0; i < kOpeners; ++i) {
    threads.emplace_back([&, i] {
      --waiting;
      while (waiting.load() > 0) std::this_thread::yield();
      try {
        seen[static_cast<std::size_t>(i)] = store::SqliteStore(path).schema();
      } catch (const std::exception& e) {
        errors[static_cast<std::size_t>(i)] = e.what();
      }
    });
  }
  for (std::thread& t : threads) t.join();
  int created = 0;
  for (int i = 0; i < kOpeners; ++i) {
    EXPECT_EQ(errors[static_cast<std::size_t>(i)], "");
    EXPECT_EQ(seen[static_cast<std::size_t>(i)].version, store::kSqliteSchemaVersion);
    if (seen[static_cast<std::size_t>(i)].opened_at == 0) ++created;
  }
  EXPECT_EQ(created, 1);
}

TEST(StoreFiles, ANewerStoreIsRefusedWithWhatToDo) {
  TempDir dir;
  const std::string path = dir.file("v9.db");
  { store::SqliteStore store(path); }
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  run_sql(db, "UPDATE waymark_schema SET version = 9");
  sqlite3_close(db);
  try {
    store::SqliteStore store(path);
    FAIL() << "opened a version-9 store";
  } catch (const InputError& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find("store schema version 9, this build reads version " +
                           std::to_string(store::kSqliteSchemaVersion)),
              std::string::npos)
        << message;
    EXPECT_NE(message.find("upgrade waymark"), std::string::npos) << message;
  }
}

TEST(ApiKey, KeysAreRandomWellFormedAndOnlyTheirOwnSecretVerifies) {
  std::set<std::string> keys, ids;
  for (int i = 0; i < 50; ++i) {
    const auth::NewKey k = auth::make_api_key(1, KeyRole::kRead);
    EXPECT_EQ(k.key.size(), 4u + 16u + 1u + 64u) << k.key;
    EXPECT_EQ(k.key.rfind("wmk_", 0), 0u);
    keys.insert(k.key);
    ids.insert(k.record.id);
    const auto parts = auth::parse_api_key(k.key);
    ASSERT_TRUE(parts);
    EXPECT_EQ(parts->id, k.record.id);
    EXPECT_EQ(parts->secret.size(), auth::kSecretBytes);
    EXPECT_EQ(k.record.salt.size(), auth::kSaltBytes);
    EXPECT_EQ(k.record.hash.size(), 32u);
    // The hash is not the secret, nor the secret with the salt.
    EXPECT_EQ(k.key.find(k.record.hash), std::string::npos);
    EXPECT_TRUE(auth::verify_secret(k.record, parts->secret));
    std::string flipped = parts->secret;
    flipped[i % flipped.size()] ^= 1;
    EXPECT_FALSE(auth::verify_secret(k.record, flipped));
  }
  EXPECT_EQ(keys.size(), 50u);
  EXPECT_EQ(ids.size(), 50u);
}

TEST(ApiKey, TheSameSecretHashesDifferentlyUnderAnotherSalt) {
  const std::string secret(32, 'x');
  EXPECT_NE(auth::hash_secret("salt-one-1234567", secret),
            auth::hash_secret("salt-two-1234567", secret));
  EXPECT_EQ(auth::hash_secret("salt-one-1234567", secret),
            auth::hash_secret("salt-one-1234567", secret));
}

TEST(ApiKey, MalformedKeysAreRefused) {
  const std::string good = auth::make_api_key(1, KeyRole::kRead).key;
  EXPECT_TRUE(auth::parse_api_key(good));
  EXPECT_FALSE(auth::parse_api_key(""));
  EXPECT_FALSE(auth::parse_api_key("Bearer " + good));
  EXPECT_FALSE(auth::parse_api_key(good.substr(0, good.size() - 1)));
  EXPECT_FALSE(auth::parse_api_key(good + "0"));
  std::string upper = good;
  upper.back() = 'G';
  EXPECT_FALSE(auth::parse_api_key(upper));
  std::string no_sep = good;
  no_sep[20] = 'a';
  EXPECT_FALSE(auth::parse_api_key(no_sep));
  std::string other_prefix = good;
  other_prefix[0] = 'x';
  EXPECT_FALSE(auth::parse_api_key(other_prefix));
}

TEST(ApiKey, RolesParseAndIncludeTheLowerOnes) {
  for (const KeyRole r : {KeyRole::kRead, KeyRole::kIngest, KeyRole::kAdmin}) {
    EXPECT_EQ(auth::parse_role(auth::role_name(r)), r);
  }
  EXPECT_FALSE(auth::parse_role("root"));
  EXPECT_TRUE(auth::role_allows(KeyRole::kAdmin, KeyRole::kIngest));
  EXPECT_TRUE(auth::role_allows(KeyRole::kIngest, KeyRole::kRead));
  EXPECT_FALSE(auth::role_allows(KeyRole::kRead, KeyRole::kIngest));
  EXPECT_FALSE(auth::role_allows(KeyRole::kIngest, KeyRole::kAdmin));
}

}  // namespace
}  // namespace waymark::test
