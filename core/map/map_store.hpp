#pragma once
// The durable store of maps. One interface, several backends (embedded
// SQLite by default; PostgreSQL for replicas sharing one database), all held
// to the same test suite (tests/unit/map_store_contract.hpp).
//
// Every method is atomic on its own; begin()/commit() group several into one
// transaction (they nest: only the outermost commit makes the group durable).
// Once a commit returns, its changes survive a crash of the process. Unknown
// ids and bad stored bytes throw InputError naming the store. A store object
// is used by one thread at a time; open one per thread.
#include <cstdint>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "map/map_types.hpp"

namespace waymark::map {

class MapOwnership;

struct SchemaInfo {
  std::int64_t version = 0;
  std::int64_t opened_at = 0;
};

class MapStore {
 public:
  virtual ~MapStore() = default;

  // The store's location as used in messages (a file path, a URI).
  virtual std::string location() const = 0;
  // The schema version the store holds, and the one it held when this
  // object opened it (0: created now; lower: migrated on opening).
  virtual SchemaInfo schema() const = 0;

  // ---- transactions ----
  virtual void begin() = 0;
  virtual void commit() = 0;
  virtual void rollback() = 0;

  // ---- maps ----
  // Throws InputError when a map of that name exists or the tiling is invalid.
  virtual MapInfo create_map(const std::string& name, const TilingConfig& tiling) = 0;
  MapInfo create_map(const std::string& name) { return create_map(name, TilingConfig{}); }
  virtual std::optional<MapInfo> find_map(const std::string& name) = 0;
  virtual MapInfo get_map(MapId map) = 0;
  virtual std::vector<MapInfo> list_maps() = 0;
  virtual void set_geodetic_origin(MapId map, const geo::Geodetic& origin) = 0;

  // Deletes a map with everything it holds (sessions, keyframes, tiles).
  // Throws InputError for an unknown id.
  virtual void delete_map(MapId map) = 0;

  // ---- tenants and API keys (the server's access control) ----
  // Throws InputError when a tenant of that name exists or the name is empty.
  virtual TenantInfo create_tenant(const std::string& name) = 0;
  virtual std::optional<TenantInfo> find_tenant(const std::string& name) = 0;
  virtual TenantInfo get_tenant(TenantId tenant) = 0;
  virtual std::vector<TenantInfo> list_tenants() = 0;
  // Gives a map to a tenant (bumps the map's version).
  virtual void set_map_tenant(MapId map, TenantId tenant) = 0;
  // Stores a key record; throws InputError when its id is taken or its tenant unknown.
  virtual void add_api_key(const ApiKeyRecord& key) = 0;
  // Revoked keys too (the caller checks the flag).
  virtual std::optional<ApiKeyRecord> find_api_key(const std::string& id) = 0;
  // Ordered by creation; all tenants' keys when `tenant` is empty.
  virtual std::vector<ApiKeyRecord> list_api_keys(std::optional<TenantId> tenant) = 0;
  // Marks a key revoked; false when there is no live key with that id.
  virtual bool revoke_api_key(const std::string& id) = 0;

  // ---- sessions ----
  virtual SessionInfo create_session(MapId map, const std::string& name,
                                     const std::string& sensor) = 0;
  virtual SessionInfo get_session(SessionId session) = 0;
  virtual std::vector<SessionInfo> list_sessions(MapId map) = 0;
  // Deletes a session with its keyframes, scans, their edges and cells, and
  // bumps its map's version; the map's tiles stay as they are (a caller
  // re-tiles or removes them). Throws InputError for an unknown id.
  virtual void delete_session(SessionId session) = 0;

  // ---- keyframes ----
  // Stores a keyframe of an existing session (its id field is ignored) and
  // returns the new id. The keyframe starts untiled.
  virtual KeyframeId add_keyframe(const Keyframe& keyframe) = 0;
  virtual Keyframe get_keyframe(KeyframeId keyframe) = 0;
  // Ordered by id.
  virtual std::vector<KeyframeMeta> list_keyframes(MapId map, const KeyframeFilter& filter) = 0;
  std::vector<KeyframeMeta> list_keyframes(MapId map) {
    return list_keyframes(map, KeyframeFilter{});
  }
  // Moves keyframes (the optimiser's output) and marks them untiled.
  virtual void update_poses(const std::vector<std::pair<KeyframeId, Eigen::Isometry3d>>& poses) = 0;

  // ---- scans ----
  // Adds or replaces scan poses of a session (by sequence number).
  virtual void put_scans(SessionId session, const std::vector<ScanPose>& scans) = 0;
  // Ordered by sequence.
  virtual std::vector<ScanPose> list_scans(SessionId session) = 0;

  // ---- pose graph edges ----
  // Both ends must be keyframes of one map (sessions may differ).
  virtual EdgeId add_edge(const Edge& edge) = 0;
  // Ordered by id.
  virtual std::vector<Edge> list_edges(MapId map) = 0;
  virtual void remove_edge(EdgeId edge) = 0;

  // ---- tiles ----
  // Writes a tile (replacing any previous one) and returns its new version.
  virtual std::int64_t put_tile(MapId map, const tiles::TileKey& key, std::string_view data,
                                std::uint64_t points) = 0;
  virtual std::optional<TileRecord> get_tile(MapId map, const tiles::TileKey& key) = 0;
  // Ordered by packed key (level first).
  virtual std::vector<TileMeta> list_tiles(MapId map) = 0;
  virtual void remove_tile(MapId map, const tiles::TileKey& key) = 0;

  // ---- tile index: the cells each keyframe's points fell in when tiled ----
  virtual std::vector<KeyframeId> untiled_keyframes(MapId map) = 0;
  virtual std::vector<tiles::CellKey> keyframe_cells(KeyframeId keyframe) = 0;
  virtual std::vector<KeyframeId> cell_keyframes(MapId map, const tiles::CellKey& cell) = 0;
  // Replaces the keyframe's cells and marks it tiled.
  virtual void set_keyframe_cells(KeyframeId keyframe,
                                  const std::vector<tiles::CellKey>& cells) = 0;

  // ---- replicas sharing the store ----
  // This connection's map ownership, for a backend several processes share
  // (PostgreSQL); nullptr when one process has the store to itself (SQLite),
  // where ownership is trivially local.
  virtual MapOwnership* ownership() { return nullptr; }
};

// A map's map-level work (place recognition, pose graph, tiling) has one
// owner at a time among the processes sharing a store (deploy/README.md).
// Ownership is taken on one connection and fences it: once a connection owns
// a map, every write transaction on it commits only if it still owns the map
// when it commits, checked inside that transaction; otherwise the
// transaction is rolled back and OwnershipLost thrown.
class MapOwnership {
 public:
  virtual ~MapOwnership() = default;
  // Takes the map when no other connection holds it (never waits). `owner`
  // names this process in the store; a connection left idle for longer than
  // `timeout_s` is cut by the database, which gives its maps up (a paused
  // owner). True when this connection owns the map now.
  virtual bool try_own(MapId map, const std::string& owner, double timeout_s) = 0;
  // Whether this connection still owns the map (false, never a throw, when
  // the connection is gone). Also keeps the connection from idling out.
  virtual bool owns(MapId map) = 0;
  // The ownership generation this connection holds (0: none); each takeover
  // of a map gets a higher one.
  virtual std::int64_t token(MapId map) = 0;
  // Keyframes of the map whose map-level work no owner has committed, by id.
  virtual std::vector<KeyframeId> unworked_keyframes(MapId map) = 0;
  virtual bool worked(KeyframeId keyframe) = 0;
  // Marks the keyframe's map-level work done, in the caller's transaction.
  virtual void mark_worked(KeyframeId keyframe) = 0;
  // Sends `payload` to the other processes' listeners when the current
  // transaction commits (at once outside one).
  virtual void notify(const std::string& payload) = 0;
};

// Ownership was lost: a fenced transaction was rolled back.
class OwnershipLost : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The other processes' notifications (MapOwnership::notify), for a backend
// several processes share. The connection is re-made when it breaks; a
// caller told `reconnected` may have missed notifications and reads the
// store instead (the polling fallback).
class StoreListener {
 public:
  virtual ~StoreListener() = default;
  struct Batch {
    std::vector<std::string> payloads;
    bool reconnected = false;
  };
  // Waits up to `seconds` for notifications of other processes.
  virtual Batch wait(double seconds) = 0;
};

// Groups calls into one transaction; rolls back unless committed. Works on
// anything with begin/commit/rollback: a MapStore, or a backend's own
// connection inside its implementation.
template <class Target>
class ScopedTransaction {
 public:
  explicit ScopedTransaction(Target& target) : target_(target) { target_.begin(); }
  ~ScopedTransaction() {
    if (open_) {
      try {
        target_.rollback();
      } catch (...) {
        // A destructor must not throw; the failure that unwound us is the one
        // to report, and the store reports its own state on the next call.
      }
    }
  }
  ScopedTransaction(const ScopedTransaction&) = delete;
  ScopedTransaction& operator=(const ScopedTransaction&) = delete;

  void commit() {
    open_ = false;
    target_.commit();
  }

 private:
  Target& target_;
  bool open_ = true;
};

using Transaction = ScopedTransaction<MapStore>;

struct StoreOptions {
  bool create = true;  // create the store when it does not exist
  // Flush to disk on every commit (survives power loss, not just a crash).
  bool sync_every_commit = true;
};

// Opens a store from a URI: "sqlite:PATH" or a plain path (SQLite), or a
// "postgresql://..." libpq URI (PostgreSQL, when built with it).
// Throws InputError for an unknown scheme or a store that cannot be opened.
std::unique_ptr<MapStore> open_map_store(const std::string& uri, const StoreOptions& options = {});

// A listener for a store several processes share; nullptr for one that is
// not shared (SQLite).
std::unique_ptr<StoreListener> open_store_listener(const std::string& uri);

}  // namespace waymark::map
