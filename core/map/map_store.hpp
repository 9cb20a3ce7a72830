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
  // A map's name is unique within its tenant: two tenants may each hold a
  // map "site". Maps of no tenant (made in-process, e.g. `waymark map build`)
  // share one namespace of their own.
  // Throws InputError when the tenant already has a map of that name, the
  // tenant is unknown or the tiling is invalid.
  virtual MapInfo create_map(const std::string& name, const TilingConfig& tiling,
                             std::optional<TenantId> tenant) = 0;
  MapInfo create_map(const std::string& name, const TilingConfig& tiling) {
    return create_map(name, tiling, std::nullopt);
  }
  MapInfo create_map(const std::string& name) { return create_map(name, TilingConfig{}); }
  // The map of that name of `tenant` (nullopt: the maps of no tenant).
  virtual std::optional<MapInfo> find_map(const std::string& name,
                                          std::optional<TenantId> tenant) = 0;
  // Every tenant's map of that name, ordered by id.
  virtual std::vector<MapInfo> find_maps_named(const std::string& name) = 0;
  // The one map of that name whatever its tenant (the CLI's view of a store
  // file, which reaches every tenant). Throws InputError naming the tenants
  // when several hold one; find_map_at() then tells them apart.
  std::optional<MapInfo> find_map(const std::string& name);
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
  // Gives a map to a tenant (bumps the map's version). Throws InputError
  // when that tenant already has a map of the same name.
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

  // ---- map-level work: the stages a map's worker runs on each keyframe ----
  // A keyframe is stored unworked; its worker marks it worked when the
  // stages' writes for it are in the store, so work a stopped process left
  // (a drain that ran out of time, a kill) is found at the next start.
  // Keyframes stored before a store kept this count as worked.
  // The map's unworked keyframes, by id.
  virtual std::vector<KeyframeId> unworked_keyframes(MapId map) = 0;
  virtual bool worked(KeyframeId keyframe) = 0;
  // Marks the keyframe's map-level work done (in the caller's transaction,
  // when there is one).
  virtual void mark_worked(KeyframeId keyframe) = 0;

  // ---- replicas sharing the store ----
  // This connection's map ownership, for a backend several processes share
  // (PostgreSQL); nullptr when one process has the store to itself (SQLite),
  // where ownership is trivially local.
  virtual MapOwnership* ownership() { return nullptr; }
};

// A map as a person names it across tenants: "NAME", or "TENANT:NAME" for
// the map of that tenant (":NAME": the map of no tenant). A map name never
// holds ':', so the last one splits. Plain names go through find_map(name).
// Throws InputError for an unknown tenant or an ambiguous plain name.
std::optional<MapInfo> find_map_at(MapStore& store, const std::string& address);

// A map address split into its tenant part and name (tenant: nullopt when
// the address is a plain name; an empty string for ":NAME").
struct MapAddress {
  std::optional<std::string> tenant;
  std::string name;
};
MapAddress split_map_address(const std::string& address);

// A map's name as an address that finds it among every tenant's maps
// ("TENANT:NAME"; ":NAME" for a map of no tenant).
std::string qualified_map_name(MapStore& store, const MapInfo& map);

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
  // Sends `payload` to the other processes' listeners when the current
  // transaction commits (at once outside one).
  virtual void notify(const std::string& payload) = 0;

  // Makes this connection the session's one writer among the processes
  // (a client that moved to this replica resumes it here): it gets a new
  // token, the newest wins, and from then on every commit of the session's
  // scans and keyframes by an older writer is rolled back whole
  // (SessionMoved). Waits for a commit of the session in progress
  // elsewhere; a writer stopped inside a transaction is cut after
  // `timeout_s` (0: never). Returns the token. One session per connection.
  virtual std::int64_t own_session(SessionId session, const std::string& owner,
                                   double timeout_s) = 0;
  // The odometry edge into a keyframe (from its session's previous one), by
  // index: a keyframe another replica committed arrives without it.
  virtual std::optional<Edge> odometry_edge_to(KeyframeId keyframe) = 0;
};

// Ownership was lost: a fenced transaction was rolled back.
class OwnershipLost : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// A session's writer was fenced: another process took the session
// (MapOwnership::own_session) and this one's commit was rolled back.
class SessionMoved : public OwnershipLost {
 public:
  using OwnershipLost::OwnershipLost;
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
