#pragma once
// The shared map store: one PostgreSQL database that several server
// replicas use at once. Same schema and values as the SQLite backend (see
// row_codec.hpp), held to the same contract test suite.
//
// The database is named by a libpq connection URI, e.g.
// postgresql://user@host/dbname or postgresql:///dbname?host=/run/postgresql.
// Opening brings the schema to this build's version: an empty database gets
// every migration step, an older store the steps it lacks, in one
// transaction under an advisory lock, so replicas starting together migrate
// once; a store newer than this build is refused with InputError.
// libpq stays out of this header.
#include <memory>
#include <string>

#include "map/map_store.hpp"

namespace waymark::store {

// The schema this build reads and writes.
inline constexpr int kPostgresSchemaVersion = 5;

// Also the connection's map ownership (map::MapOwnership): an advisory lock
// on this connection, a token row per takeover, and the fence checked in
// every outermost commit once the connection owns a map.
class PostgresStore final : public map::MapStore, public map::MapOwnership {
 public:
  // Connects to `uri`; with options.create, creates the schema when the
  // database has none.
  explicit PostgresStore(const std::string& uri, const map::StoreOptions& options = {});
  ~PostgresStore() override;
  PostgresStore(const PostgresStore&) = delete;
  PostgresStore& operator=(const PostgresStore&) = delete;

  std::string location() const override;
  map::SchemaInfo schema() const override;
  // The convenience overloads of MapStore (default tiling, no filter).
  using map::MapStore::create_map;
  using map::MapStore::find_map;
  using map::MapStore::list_keyframes;

  void begin() override;
  void commit() override;
  void rollback() override;

  map::MapInfo create_map(const std::string& name, const map::TilingConfig& tiling,
                          std::optional<map::TenantId> tenant) override;
  std::optional<map::MapInfo> find_map(const std::string& name,
                                       std::optional<map::TenantId> tenant) override;
  std::vector<map::MapInfo> find_maps_named(const std::string& name) override;
  map::MapInfo get_map(map::MapId map) override;
  std::vector<map::MapInfo> list_maps() override;
  void set_geodetic_origin(map::MapId map, const geo::Geodetic& origin) override;
  void delete_map(map::MapId map) override;

  map::TenantInfo create_tenant(const std::string& name) override;
  std::optional<map::TenantInfo> find_tenant(const std::string& name) override;
  map::TenantInfo get_tenant(map::TenantId tenant) override;
  std::vector<map::TenantInfo> list_tenants() override;
  void set_map_tenant(map::MapId map, map::TenantId tenant) override;
  void add_api_key(const map::ApiKeyRecord& key) override;
  std::optional<map::ApiKeyRecord> find_api_key(const std::string& id) override;
  std::vector<map::ApiKeyRecord> list_api_keys(std::optional<map::TenantId> tenant) override;
  bool revoke_api_key(const std::string& id) override;

  map::SessionInfo create_session(map::MapId map, const std::string& name,
                                  const std::string& sensor) override;
  map::SessionInfo get_session(map::SessionId session) override;
  std::vector<map::SessionInfo> list_sessions(map::MapId map) override;
  void delete_session(map::SessionId session) override;

  map::KeyframeId add_keyframe(const map::Keyframe& keyframe) override;
  map::Keyframe get_keyframe(map::KeyframeId keyframe) override;
  std::vector<map::KeyframeMeta> list_keyframes(map::MapId map,
                                                const map::KeyframeFilter& filter) override;
  void update_poses(
      const std::vector<std::pair<map::KeyframeId, Eigen::Isometry3d>>& poses) override;

  void put_scans(map::SessionId session, const std::vector<map::ScanPose>& scans) override;
  std::vector<map::ScanPose> list_scans(map::SessionId session) override;

  map::EdgeId add_edge(const map::Edge& edge) override;
  std::vector<map::Edge> list_edges(map::MapId map) override;
  void remove_edge(map::EdgeId edge) override;

  std::int64_t put_tile(map::MapId map, const tiles::TileKey& key, std::string_view data,
                        std::uint64_t points) override;
  std::optional<map::TileRecord> get_tile(map::MapId map, const tiles::TileKey& key) override;
  std::vector<map::TileMeta> list_tiles(map::MapId map) override;
  void remove_tile(map::MapId map, const tiles::TileKey& key) override;

  std::vector<map::KeyframeId> untiled_keyframes(map::MapId map) override;
  std::vector<tiles::CellKey> keyframe_cells(map::KeyframeId keyframe) override;
  std::vector<map::KeyframeId> cell_keyframes(map::MapId map, const tiles::CellKey& cell) override;
  void set_keyframe_cells(map::KeyframeId keyframe,
                          const std::vector<tiles::CellKey>& cells) override;

  std::vector<map::KeyframeId> unworked_keyframes(map::MapId map) override;
  bool worked(map::KeyframeId keyframe) override;
  void mark_worked(map::KeyframeId keyframe) override;

  map::MapOwnership* ownership() override { return this; }
  bool try_own(map::MapId map, const std::string& owner, double timeout_s) override;
  bool owns(map::MapId map) override;
  std::int64_t token(map::MapId map) override;
  void notify(const std::string& payload) override;
  std::int64_t own_session(map::SessionId session, const std::string& owner,
                           double timeout_s) override;
  std::optional<map::Edge> odometry_edge_to(map::KeyframeId keyframe) override;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// The notifications of other processes on one PostgreSQL database (a
// LISTEN connection of its own, re-made when it breaks).
class PostgresListener final : public map::StoreListener {
 public:
  explicit PostgresListener(const std::string& uri);
  ~PostgresListener() override;
  PostgresListener(const PostgresListener&) = delete;
  PostgresListener& operator=(const PostgresListener&) = delete;
  Batch wait(double seconds) override;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace waymark::store
