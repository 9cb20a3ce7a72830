#pragma once
// The embedded map store: one SQLite file in WAL mode, zero set-up.
//
// The file carries SQLite's application_id 'WMRK' and a waymark_schema table
// with the schema version. Opening an older store migrates it (one write
// transaction, so processes opening it together migrate once); a newer
// store, an SQLite database of another application or a file that is not a
// database at all throws InputError naming the file. SQLite itself stays out of this header.
#include <memory>
#include <string>

#include "map/map_store.hpp"

namespace waymark::store {

// The schema this build reads and writes.
inline constexpr int kSqliteSchemaVersion = 5;

class SqliteStore final : public map::MapStore {
 public:
  // Opens (or, with options.create, creates) the store file at `path`.
  explicit SqliteStore(const std::string& path, const map::StoreOptions& options = {});
  ~SqliteStore() override;
  SqliteStore(const SqliteStore&) = delete;
  SqliteStore& operator=(const SqliteStore&) = delete;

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

  // SQLite's integrity check: "ok" or the first problem found.
  std::string integrity_check();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace waymark::store
