#include "store/sqlite_store.hpp"

#include <sqlite3.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstring>
#include <deque>
#include <filesystem>
#include <iterator>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <sstream>
#include <thread>
#include <vector>

#include "common/bytes.hpp"
#include "common/error.hpp"
#include "common/fault.hpp"
#include "map/cloud_blob.hpp"
#include "store/row_codec.hpp"

namespace waymark::store {

using namespace waymark::map;

namespace {

// SQLite's application_id field: 'WMRK'.
constexpr std::int32_t kApplicationId = 0x574D524B;

// The schema's history: each step takes a store from version N-1 to N (see
// the PostgreSQL backend; the two keep the same steps). Steps are never
// edited once released: a change is a new step.
struct Migration {
  std::int64_t version;
  std::vector<const char*> statements;
};

const Migration kMigrations[] = {
    {1,
     {
         "CREATE TABLE waymark_schema (version INTEGER NOT NULL, application TEXT NOT NULL)",
         "CREATE TABLE maps (id INTEGER PRIMARY KEY, name TEXT NOT NULL UNIQUE,"
         " version INTEGER NOT NULL, origin_lat REAL, origin_lon REAL, origin_h REAL,"
         " tile_edge REAL NOT NULL, tile_precision REAL NOT NULL, lod TEXT NOT NULL)",
         "CREATE TABLE sessions (id INTEGER PRIMARY KEY,"
         " map_id INTEGER NOT NULL REFERENCES maps(id) ON DELETE CASCADE,"
         " name TEXT NOT NULL, sensor TEXT NOT NULL)",
         "CREATE INDEX sessions_by_map ON sessions(map_id)",
         "CREATE TABLE keyframes (id INTEGER PRIMARY KEY,"
         " session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,"
         " map_id INTEGER NOT NULL, sequence INTEGER NOT NULL, timestamp REAL NOT NULL,"
         " pose BLOB NOT NULL, points INTEGER NOT NULL, cloud BLOB NOT NULL,"
         " descriptors BLOB NOT NULL, gnss BLOB NOT NULL, tiled INTEGER NOT NULL DEFAULT 0)",
         "CREATE INDEX keyframes_by_map ON keyframes(map_id, timestamp)",
         "CREATE INDEX keyframes_untiled ON keyframes(map_id) WHERE tiled = 0",
         "CREATE TABLE scans (session_id INTEGER NOT NULL REFERENCES sessions(id)"
         " ON DELETE CASCADE, sequence INTEGER NOT NULL, timestamp REAL NOT NULL,"
         " keyframe_id INTEGER NOT NULL REFERENCES keyframes(id) ON DELETE CASCADE,"
         " pose BLOB NOT NULL, PRIMARY KEY (session_id, sequence)) WITHOUT ROWID",
         "CREATE TABLE edges (id INTEGER PRIMARY KEY, map_id INTEGER NOT NULL,"
         " from_kf INTEGER NOT NULL REFERENCES keyframes(id) ON DELETE CASCADE,"
         " to_kf INTEGER NOT NULL REFERENCES keyframes(id) ON DELETE CASCADE,"
         " kind INTEGER NOT NULL, transform BLOB NOT NULL, information BLOB NOT NULL)",
         "CREATE INDEX edges_by_map ON edges(map_id)",
         "CREATE TABLE tiles (map_id INTEGER NOT NULL REFERENCES maps(id) ON DELETE CASCADE,"
         " tile_key INTEGER NOT NULL, version INTEGER NOT NULL, points INTEGER NOT NULL,"
         " data BLOB NOT NULL, PRIMARY KEY (map_id, tile_key))",
         "CREATE TABLE keyframe_cells ("
         " keyframe_id INTEGER NOT NULL REFERENCES keyframes(id) ON DELETE CASCADE,"
         " map_id INTEGER NOT NULL, cell INTEGER NOT NULL,"
         " PRIMARY KEY (keyframe_id, cell)) WITHOUT ROWID",
         "CREATE INDEX keyframe_cells_by_cell ON keyframe_cells(map_id, cell)",
         "INSERT INTO waymark_schema (version, application) VALUES (1, 'waymark')",
     }},
    // Tenants and API keys; maps get an owning tenant (none for old maps).
    {2,
     {
         "CREATE TABLE tenants (id INTEGER PRIMARY KEY, name TEXT NOT NULL UNIQUE)",
         "ALTER TABLE maps ADD COLUMN tenant_id INTEGER REFERENCES tenants(id)",
         "CREATE TABLE api_keys (n INTEGER PRIMARY KEY, key_id TEXT NOT NULL UNIQUE,"
         " tenant_id INTEGER NOT NULL REFERENCES tenants(id) ON DELETE CASCADE,"
         " role INTEGER NOT NULL, salt BLOB NOT NULL, hash BLOB NOT NULL, created REAL NOT NULL,"
         " revoked INTEGER NOT NULL DEFAULT 0)",
     }},
    // Map names unique per tenant, not across the store (another tenant's
    // taken name must not answer ALREADY_EXISTS). SQLite cannot drop a
    // column's UNIQUE, so the table is rebuilt with its rows and ids; the
    // migration runs before foreign keys are switched on, and the other
    // tables' references follow the name "maps" to the new table. The index
    // counts maps of no tenant as tenant 0 (ids start at 1).
    {3,
     {
         "CREATE TABLE maps_per_tenant (id INTEGER PRIMARY KEY, name TEXT NOT NULL,"
         " version INTEGER NOT NULL, origin_lat REAL, origin_lon REAL, origin_h REAL,"
         " tile_edge REAL NOT NULL, tile_precision REAL NOT NULL, lod TEXT NOT NULL,"
         " tenant_id INTEGER REFERENCES tenants(id))",
         "INSERT INTO maps_per_tenant (id, name, version, origin_lat, origin_lon, origin_h,"
         " tile_edge, tile_precision, lod, tenant_id) SELECT id, name, version, origin_lat,"
         " origin_lon, origin_h, tile_edge, tile_precision, lod, tenant_id FROM maps",
         "DROP TABLE maps",
         "ALTER TABLE maps_per_tenant RENAME TO maps",
         "CREATE UNIQUE INDEX maps_name_per_tenant ON maps(coalesce(tenant_id, 0), name)",
     }},
    // Which keyframes' map-level work (loop search, pose graph) is done, as
    // the PostgreSQL backend has kept since its step 3: a drain that runs out
    // of time leaves the rest to the next start. Keyframes stored before
    // this step count as worked. SQLite cannot change a column's default
    // once added, so add_keyframe stores new keyframes unworked itself.
    {4,
     {
         "ALTER TABLE keyframes ADD COLUMN worked INTEGER NOT NULL DEFAULT 1",
         "CREATE INDEX keyframes_unworked ON keyframes(map_id) WHERE worked = 0",
     }},
    // keyframe_cells again with its key's columns declared first. SQLite
    // 3.40's integrity_check misreads a WITHOUT ROWID table whose NOT NULL
    // column sits between key columns, and reported a NULL map_id in every
    // row: a store that checks clean must check clean.
    {5,
     {
         "CREATE TABLE keyframe_cells_v5 ("
         " keyframe_id INTEGER NOT NULL REFERENCES keyframes(id) ON DELETE CASCADE,"
         " cell INTEGER NOT NULL, map_id INTEGER NOT NULL,"
         " PRIMARY KEY (keyframe_id, cell)) WITHOUT ROWID",
         "INSERT INTO keyframe_cells_v5 (keyframe_id, cell, map_id)"
         " SELECT keyframe_id, cell, map_id FROM keyframe_cells",
         "DROP TABLE keyframe_cells",
         "ALTER TABLE keyframe_cells_v5 RENAME TO keyframe_cells",
         "CREATE INDEX keyframe_cells_by_cell ON keyframe_cells(map_id, cell)",
     }},
};
static_assert(std::size(kMigrations) == kSqliteSchemaVersion,
              "one migration step per schema version");

// ---- the write lock of one store file, shared by this process's connections

// How long a writer of this process waits its turn before giving up. Turns
// are served in arrival order, so the wait is the write transactions queued
// ahead of it (milliseconds each), never a lottery lost again and again.
constexpr std::chrono::seconds kWriterTurnTimeout{60};
// How long SQLite waits for the write lock of ANOTHER process (the CLI's
// admin commands beside a running server); it polls with sleeps, unfairly.
constexpr int kOtherProcessBusyMs = 10000;

// SQLite lets one connection write at a time and makes the others poll
// (sleep, retry) until its busy timeout. Under load that polling starves: a
// writer that sleeps 100 ms between tries loses to every writer that comes
// along in between, and after the 10 s timeout fails with "database is
// locked" although the lock was free most of that time. So the connections
// of one process that write to one file take turns here first, in the order
// they asked; SQLite's own lock is then taken uncontended within the
// process, and its busy timeout only covers other processes.
class WriterTurns {
 public:
  // False when the turn did not come within `timeout`.
  bool acquire(std::chrono::steady_clock::duration timeout) {
    std::unique_lock lock(mutex_);
    const std::uint64_t ticket = next_ticket_++;
    waiting_.push_back(ticket);
    const bool mine =
        turn_.wait_for(lock, timeout, [&] { return !held_ && waiting_.front() == ticket; });
    if (!mine) {
      waiting_.erase(std::find(waiting_.begin(), waiting_.end(), ticket));
      turn_.notify_all();  // the next in line may be free to go now
      return false;
    }
    waiting_.pop_front();
    held_ = true;
    return true;
  }

  void release() {
    {
      const std::lock_guard lock(mutex_);
      held_ = false;
    }
    turn_.notify_all();
  }

 private:
  std::mutex mutex_;
  std::condition_variable turn_;
  std::deque<std::uint64_t> waiting_;  // tickets, oldest first
  std::uint64_t next_ticket_ = 0;
  bool held_ = false;
};

// One WriterTurns per store file of this process (by canonical path), alive
// while a connection to that file is.
std::shared_ptr<WriterTurns> writer_turns_for(const std::string& path) {
  static std::mutex registry_mutex;
  static std::map<std::string, std::weak_ptr<WriterTurns>> registry;
  std::error_code ec;
  std::string key = std::filesystem::weakly_canonical(path, ec).string();
  if (ec || key.empty()) key = path;
  const std::lock_guard lock(registry_mutex);
  for (auto it = registry.begin(); it != registry.end();) {
    it = it->second.expired() ? registry.erase(it) : std::next(it);
  }
  std::shared_ptr<WriterTurns> turns = registry[key].lock();
  if (!turns) {
    turns = std::make_shared<WriterTurns>();
    registry[key] = turns;
  }
  return turns;
}

// ---- the connection and its statements ------------------------------------

struct Connection {
  sqlite3* db = nullptr;
  std::string path;
  int depth = 0;                         // transaction nesting
  std::shared_ptr<WriterTurns> writers;  // this file's writers in this process

  ~Connection() {
    if (db != nullptr) sqlite3_close_v2(db);
  }

  [[noreturn]] void fail(const std::string& what) const {
    throw InputError(path, what + ": " + (db ? sqlite3_errmsg(db) : "no database"));
  }

  void exec(const std::string& sql) {
    char* message = nullptr;
    if (sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &message) != SQLITE_OK) {
      const std::string text = message ? message : "unknown error";
      sqlite3_free(message);
      throw InputError(path, "SQLite: " + text + " (in: " + sql.substr(0, 60) + ")");
    }
  }

  void begin() {
    if (depth > 0) {
      exec("SAVEPOINT wm" + std::to_string(depth));
      ++depth;
      return;
    }
    take_writer_turn();
    try {
      exec("BEGIN IMMEDIATE");
    } catch (...) {
      writers->release();
      throw;
    }
    ++depth;
  }

  void commit() {
    if (depth == 0) throw std::logic_error("MapStore::commit without begin");
    --depth;
    if (depth > 0) {
      exec("RELEASE wm" + std::to_string(depth));
      return;
    }
    const TurnRelease release{*writers};
    try {
      exec("COMMIT");
    } catch (...) {
      if (!sqlite3_get_autocommit(db)) sqlite3_exec(db, "ROLLBACK", nullptr, nullptr, nullptr);
      throw;
    }
  }

  void rollback() {
    if (depth == 0) throw std::logic_error("MapStore::rollback without begin");
    --depth;
    if (depth > 0) {
      const std::string name = "wm" + std::to_string(depth);
      exec("ROLLBACK TO " + name);
      exec("RELEASE " + name);
    } else {
      const TurnRelease release{*writers};
      if (!sqlite3_get_autocommit(db)) {
        exec("ROLLBACK");  // SQLite may already have rolled back after an I/O error
      }
    }
  }

 private:
  // Gives the turn back however the outermost transaction ends.
  struct TurnRelease {
    WriterTurns& turns;
    ~TurnRelease() { turns.release(); }
  };

  void take_writer_turn() {
    if (writers->acquire(kWriterTurnTimeout)) return;
    throw InputError(path, "database is locked: no turn to write within " +
                               std::to_string(kWriterTurnTimeout.count()) +
                               " s (this process's writers of the store are queued behind a"
                               " long write transaction)");
  }
};

// A prepared statement with typed binds and reads. Indices start at 1 for
// binds (as in SQL) and at 0 for columns (as in SQLite's API).
class Statement {
 public:
  Statement(Connection& impl, const char* sql) : impl_(impl) {
    if (sqlite3_prepare_v2(impl.db, sql, -1, &stmt_, nullptr) != SQLITE_OK) {
      impl.fail(std::string("SQLite cannot prepare '") + sql + "'");
    }
  }
  ~Statement() { sqlite3_finalize(stmt_); }
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;

  Statement& bind(int i, std::int64_t v) { return check(sqlite3_bind_int64(stmt_, i, v)); }
  Statement& bind(int i, double v) { return check(sqlite3_bind_double(stmt_, i, v)); }
  Statement& bind_text(int i, std::string_view v) {
    return check(
        sqlite3_bind_text(stmt_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT));
  }
  Statement& bind_blob(int i, std::string_view v) {
    // A zero-length blob still binds as a blob, not NULL.
    return check(
        sqlite3_bind_blob64(stmt_, i, v.empty() ? "" : v.data(), v.size(), SQLITE_TRANSIENT));
  }
  Statement& bind_null(int i) { return check(sqlite3_bind_null(stmt_, i)); }

  // Advances to the next row; false when done.
  bool step() {
    const int rc = sqlite3_step(stmt_);
    if (rc == SQLITE_ROW) return true;
    if (rc == SQLITE_DONE) return false;
    const std::string sql = sqlite3_sql(stmt_);
    impl_.fail("SQLite (in: " + sql.substr(0, 60) + ")");
  }

  void run() {
    while (step()) {
    }
  }

  std::int64_t integer(int c) const { return sqlite3_column_int64(stmt_, c); }
  double real(int c) const { return sqlite3_column_double(stmt_, c); }
  bool is_null(int c) const { return sqlite3_column_type(stmt_, c) == SQLITE_NULL; }
  std::string text(int c) const {
    const auto* p = sqlite3_column_text(stmt_, c);
    return p ? std::string(reinterpret_cast<const char*>(p),
                           static_cast<std::size_t>(sqlite3_column_bytes(stmt_, c)))
             : std::string();
  }
  std::string_view blob(int c) const {
    const void* p = sqlite3_column_blob(stmt_, c);
    const int n = sqlite3_column_bytes(stmt_, c);
    return p ? std::string_view(static_cast<const char*>(p), static_cast<std::size_t>(n))
             : std::string_view();
  }

 private:
  Statement& check(int rc) {
    if (rc != SQLITE_OK) impl_.fail("SQLite bind");
    return *this;
  }

  Connection& impl_;
  sqlite3_stmt* stmt_ = nullptr;
};

// Runs a store method as one transaction (a savepoint when nested).
using WriteScope = ScopedTransaction<Connection>;

std::int64_t bump_version(Connection& impl, MapId map) {
  Statement s(impl, "UPDATE maps SET version = version + 1 WHERE id = ? RETURNING version");
  s.bind(1, map);
  if (!s.step()) throw InputError(impl.path, "no map with id " + std::to_string(map));
  const std::int64_t version = s.integer(0);
  s.run();
  return version;
}

MapInfo read_map_row(const Statement& s, const std::string& source) {
  MapInfo m;
  m.id = s.integer(0);
  m.name = s.text(1);
  m.version = s.integer(2);
  if (!s.is_null(3)) m.origin = geo::Geodetic{s.real(3), s.real(4), s.real(5)};
  m.tiling.tile_edge_m = s.real(6);
  m.tiling.precision_m = s.real(7);
  m.tiling.lod = parse_lod(s.text(8), source);
  check_tiling_config(m.tiling, source + ": map '" + m.name + "'");
  if (!s.is_null(9)) m.tenant = s.integer(9);
  return m;
}

constexpr const char* kMapColumns =
    "SELECT id, name, version, origin_lat, origin_lon, origin_h, tile_edge, tile_precision, lod,"
    " tenant_id FROM maps";

ApiKeyRecord read_key_row(const Statement& s, const std::string& source) {
  ApiKeyRecord k;
  k.id = s.text(0);
  k.tenant = s.integer(1);
  const std::int64_t role = s.integer(2);
  if (role < 0 || role > 2) throw InputError(source, "corrupt store: unknown key role");
  k.role = static_cast<KeyRole>(role);
  k.salt = std::string(s.blob(3));
  k.hash = std::string(s.blob(4));
  k.created_unix_s = s.real(5);
  k.revoked = s.integer(6) != 0;
  return k;
}

constexpr const char* kKeyColumns =
    "SELECT key_id, tenant_id, role, salt, hash, created, revoked FROM api_keys";

MapId session_map(Connection& impl, SessionId session) {
  Statement s(impl, "SELECT map_id FROM sessions WHERE id = ?");
  s.bind(1, session);
  if (!s.step()) throw InputError(impl.path, "no session with id " + std::to_string(session));
  return s.integer(0);
}

MapId keyframe_map(Connection& impl, KeyframeId keyframe) {
  Statement s(impl, "SELECT map_id FROM keyframes WHERE id = ?");
  s.bind(1, keyframe);
  if (!s.step()) throw InputError(impl.path, "no keyframe with id " + std::to_string(keyframe));
  return s.integer(0);
}

// The keyframe ids a query's first column holds, row by row.
std::vector<KeyframeId> keyframe_ids(Statement& s) {
  std::vector<KeyframeId> ids;
  while (s.step()) ids.push_back(s.integer(0));
  return ids;
}

void require_map(Connection& impl, MapId map) {
  Statement s(impl, "SELECT 1 FROM maps WHERE id = ?");
  s.bind(1, map);
  if (!s.step()) throw InputError(impl.path, "no map with id " + std::to_string(map));
}

// Why SQLite cannot open a store it must write, when the reason is that the
// file, or the folder that holds its -wal and -shm files, is read-only
// (SQLite itself says only "unable to open database file"). "" otherwise.
std::string read_only_reason(const std::string& path) {
  if (access(path.c_str(), F_OK) == 0 && access(path.c_str(), W_OK) != 0) {
    return std::string("the store file is read-only (") + std::strerror(errno) + ")";
  }
  std::filesystem::path folder = std::filesystem::path(path).parent_path();
  if (folder.empty()) folder = ".";
  if (access(folder.c_str(), W_OK) != 0) {
    return std::string("the store's folder is read-only (") + std::strerror(errno) +
           "): SQLite writes its -wal and -shm files beside the store";
  }
  return "";
}

[[noreturn]] void fail_opening(const Connection& impl, const std::string& what) {
  const std::string read_only = read_only_reason(impl.path);
  if (!read_only.empty()) throw InputError(impl.path, what + ": " + read_only);
  impl.fail(what);
}

std::int64_t application_id(Connection& impl) {
  sqlite3_stmt* raw = nullptr;
  int rc = sqlite3_prepare_v2(impl.db, "PRAGMA application_id", -1, &raw, nullptr);
  if (rc == SQLITE_OK) rc = sqlite3_step(raw);
  const std::int64_t id = rc == SQLITE_ROW ? sqlite3_column_int64(raw, 0) : 0;
  sqlite3_finalize(raw);
  if ((rc & 0xFF) == SQLITE_NOTADB) {
    throw InputError(impl.path, "not a waymark store: the file is not an SQLite database");
  }
  if (rc != SQLITE_ROW) fail_opening(impl, "cannot read the store header");
  return id;
}

// The version the file holds: 0 for an empty file (no header, no tables).
// Anything that is not a waymark store is refused before a byte changes.
std::int64_t stored_version(Connection& impl) {
  application_id(impl);  // refuses a file that is not SQLite at all
  // The header's id and the tables are read in ONE statement, so from one
  // snapshot: read apart, another process's schema could commit between the
  // two, and its new file look like tables without our id.
  Statement snapshot(impl,
                     "SELECT (SELECT application_id FROM pragma_application_id),"
                     " (SELECT count(*) FROM sqlite_master)");
  if (!snapshot.step()) fail_opening(impl, "cannot read the store header");
  const std::int64_t id = snapshot.integer(0);
  if (id == 0 && snapshot.integer(1) == 0) return 0;
  if (id != kApplicationId) {
    throw InputError(impl.path, "not a waymark store: an SQLite database of another application");
  }
  try {
    Statement s(impl, "SELECT version FROM waymark_schema");
    if (s.step()) return s.integer(0);
  } catch (const InputError&) {
  }
  throw InputError(impl.path, "not a waymark store: no schema version table");
}

// Opening: bring the file to this build's schema version. The version is
// read again inside the write transaction (BEGIN IMMEDIATE takes SQLite's
// write lock), so of several processes opening one file together one runs
// the steps and the others find them done.
SchemaInfo migrate(Connection& impl) {
  const std::int64_t seen = stored_version(impl);
  if (seen == kSqliteSchemaVersion) return {kSqliteSchemaVersion, seen};
  const auto refuse_newer = [&](std::int64_t version) {
    throw InputError(impl.path, "store schema version " + std::to_string(version) +
                                    ", this build reads version " +
                                    std::to_string(kSqliteSchemaVersion) +
                                    ": the store is newer than this build; upgrade waymark");
  };
  if (seen > kSqliteSchemaVersion) refuse_newer(seen);
  // Foreign keys stay off while steps rebuild tables (a dropped table's
  // implicit delete would cascade); configure() turns them on after. The
  // pragma is a no-op inside a transaction, so it comes first.
  impl.exec("PRAGMA foreign_keys = OFF");
  WriteScope scope(impl);
  const std::int64_t found = stored_version(impl);
  if (found > kSqliteSchemaVersion) refuse_newer(found);
  for (const Migration& step : kMigrations) {
    if (step.version <= found) continue;
    for (const char* sql : step.statements) impl.exec(sql);
  }
  {
    Statement s(impl, "UPDATE waymark_schema SET version = ?");
    s.bind(1, std::int64_t{kSqliteSchemaVersion}).run();
  }  // finished before the commit
  if (found == 0) impl.exec("PRAGMA application_id = " + std::to_string(kApplicationId));
  scope.commit();
  return {kSqliteSchemaVersion, found};
}

// The journal mode the file is in ("wal" once any opener switched it: the
// mode is stored in the file).
std::string journal_mode(Connection& impl) {
  Statement s(impl, "PRAGMA journal_mode");
  return s.step() ? s.text(0) : "";
}

// Switching to WAL upgrades the statement's own read lock to a write lock,
// and SQLite answers that upgrade with SQLITE_BUSY at once, without its busy
// handler (waiting could deadlock two upgraders). Several processes opening a
// new file together meet exactly there, so the switch is retried here for as
// long as the busy handler would have waited.
void switch_to_wal(Connection& impl) {
  if (journal_mode(impl) == "wal") return;
  const auto deadline =
      std::chrono::steady_clock::now() + std::chrono::milliseconds(kOtherProcessBusyMs);
  for (;;) {
    sqlite3_stmt* raw = nullptr;
    int rc = sqlite3_prepare_v2(impl.db, "PRAGMA journal_mode = WAL", -1, &raw, nullptr);
    if (rc == SQLITE_OK) rc = sqlite3_step(raw);
    const auto* mode = rc == SQLITE_ROW ? sqlite3_column_text(raw, 0) : nullptr;
    const std::string got = mode ? reinterpret_cast<const char*>(mode) : "";
    sqlite3_finalize(raw);
    if (rc == SQLITE_ROW && got == "wal") return;
    if (rc == SQLITE_ROW) throw InputError(impl.path, "cannot switch the store to WAL mode");
    if ((rc & 0xFF) != SQLITE_BUSY || std::chrono::steady_clock::now() >= deadline) {
      impl.fail("cannot switch the store to WAL mode");
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
}

void configure(Connection& impl, const StoreOptions& options) {
  switch_to_wal(impl);
  impl.exec(options.sync_every_commit ? "PRAGMA synchronous = FULL"
                                      : "PRAGMA synchronous = NORMAL");
  impl.exec("PRAGMA foreign_keys = ON");
}

}  // namespace

// ---- SqliteStore ----------------------------------------------------------

struct SqliteStore::Impl : Connection {
  SchemaInfo schema;
};

SqliteStore::SqliteStore(const std::string& path, const StoreOptions& options)
    : impl_(std::make_unique<Impl>()) {
  impl_->path = path;
  std::error_code ec;
  if (!options.create && !std::filesystem::exists(path, ec)) {
    throw InputError(path, "no such store");
  }
  const int flags = SQLITE_OPEN_READWRITE | (options.create ? SQLITE_OPEN_CREATE : 0);
  if (sqlite3_open_v2(path.c_str(), &impl_->db, flags, nullptr) != SQLITE_OK) {
    fail_opening(*impl_, "cannot open store");
  }
  sqlite3_extended_result_codes(impl_->db, 1);
  impl_->writers = writer_turns_for(path);
  // Another process may hold the write lock for a moment (WAL allows one
  // writer); wait for it rather than failing at once.
  sqlite3_busy_timeout(impl_->db, kOtherProcessBusyMs);
  impl_->schema = migrate(*impl_);
  configure(*impl_, options);
}

SqliteStore::~SqliteStore() = default;

std::string SqliteStore::location() const {
  return impl_->path;
}

SchemaInfo SqliteStore::schema() const {
  return impl_->schema;
}

void SqliteStore::begin() {
  impl_->begin();
}
void SqliteStore::commit() {
  impl_->commit();
}
void SqliteStore::rollback() {
  impl_->rollback();
}

std::string SqliteStore::integrity_check() {
  Statement s(*impl_, "PRAGMA integrity_check");
  return s.step() ? s.text(0) : "no result";
}

MapInfo SqliteStore::create_map(const std::string& name, const TilingConfig& tiling,
                                std::optional<TenantId> tenant) {
  if (name.empty()) throw InputError(impl_->path, "a map needs a name");
  check_tiling_config(tiling, impl_->path + ": map '" + name + "'");
  WriteScope scope(*impl_);
  if (tenant) get_tenant(*tenant);
  if (find_map(name, tenant)) throw InputError(impl_->path, "a map named '" + name + "' exists");
  Statement s(*impl_,
              "INSERT INTO maps (name, version, tile_edge, tile_precision, lod, tenant_id)"
              " VALUES (?, 1, ?, ?, ?, ?) RETURNING id");
  s.bind_text(1, name)
      .bind(2, tiling.tile_edge_m)
      .bind(3, tiling.precision_m)
      .bind_text(4, lod_text(tiling.lod));
  if (tenant)
    s.bind(5, *tenant);
  else
    s.bind_null(5);
  if (!s.step()) impl_->fail("cannot create map");
  const MapId id = s.integer(0);
  s.run();
  scope.commit();
  return get_map(id);
}

std::optional<MapInfo> SqliteStore::find_map(const std::string& name,
                                             std::optional<TenantId> tenant) {
  Statement s(
      *impl_,
      (std::string(kMapColumns) + " WHERE coalesce(tenant_id, 0) = ? AND name = ?").c_str());
  s.bind(1, tenant.value_or(0)).bind_text(2, name);
  if (!s.step()) return std::nullopt;
  return read_map_row(s, impl_->path);
}

std::vector<MapInfo> SqliteStore::find_maps_named(const std::string& name) {
  Statement s(*impl_, (std::string(kMapColumns) + " WHERE name = ? ORDER BY id").c_str());
  s.bind_text(1, name);
  std::vector<MapInfo> maps;
  while (s.step()) maps.push_back(read_map_row(s, impl_->path));
  return maps;
}

MapInfo SqliteStore::get_map(MapId map) {
  Statement s(*impl_, (std::string(kMapColumns) + " WHERE id = ?").c_str());
  s.bind(1, map);
  if (!s.step()) throw InputError(impl_->path, "no map with id " + std::to_string(map));
  return read_map_row(s, impl_->path);
}

std::vector<MapInfo> SqliteStore::list_maps() {
  Statement s(*impl_, (std::string(kMapColumns) + " ORDER BY id").c_str());
  std::vector<MapInfo> maps;
  while (s.step()) maps.push_back(read_map_row(s, impl_->path));
  return maps;
}

void SqliteStore::set_geodetic_origin(MapId map, const geo::Geodetic& origin) {
  check_origin(origin, impl_->path);
  WriteScope scope(*impl_);
  Statement s(*impl_, "UPDATE maps SET origin_lat = ?, origin_lon = ?, origin_h = ? WHERE id = ?");
  s.bind(1, origin.lat_deg).bind(2, origin.lon_deg).bind(3, origin.h_m).bind(4, map).run();
  bump_version(*impl_, map);
  scope.commit();
}

void SqliteStore::delete_map(MapId map) {
  WriteScope scope(*impl_);
  require_map(*impl_, map);
  // Keyframe rows carry their map without a foreign key; sessions cascade
  // to them, and they to scans, edges and cells.
  Statement sessions(*impl_, "DELETE FROM sessions WHERE map_id = ?");
  sessions.bind(1, map).run();
  Statement s(*impl_, "DELETE FROM maps WHERE id = ?");
  s.bind(1, map).run();
  scope.commit();
}

TenantInfo SqliteStore::create_tenant(const std::string& name) {
  if (name.empty()) throw InputError(impl_->path, "a tenant needs a name");
  WriteScope scope(*impl_);
  if (find_tenant(name)) throw InputError(impl_->path, "a tenant named '" + name + "' exists");
  Statement s(*impl_, "INSERT INTO tenants (name) VALUES (?) RETURNING id");
  s.bind_text(1, name);
  if (!s.step()) impl_->fail("cannot create tenant");
  const TenantInfo tenant{s.integer(0), name};
  s.run();
  scope.commit();
  return tenant;
}

std::optional<TenantInfo> SqliteStore::find_tenant(const std::string& name) {
  Statement s(*impl_, "SELECT id, name FROM tenants WHERE name = ?");
  s.bind_text(1, name);
  if (!s.step()) return std::nullopt;
  return TenantInfo{s.integer(0), s.text(1)};
}

TenantInfo SqliteStore::get_tenant(TenantId tenant) {
  Statement s(*impl_, "SELECT id, name FROM tenants WHERE id = ?");
  s.bind(1, tenant);
  if (!s.step()) throw InputError(impl_->path, "no tenant with id " + std::to_string(tenant));
  return TenantInfo{s.integer(0), s.text(1)};
}

std::vector<TenantInfo> SqliteStore::list_tenants() {
  Statement s(*impl_, "SELECT id, name FROM tenants ORDER BY id");
  std::vector<TenantInfo> out;
  while (s.step()) out.push_back({s.integer(0), s.text(1)});
  return out;
}

void SqliteStore::set_map_tenant(MapId map, TenantId tenant) {
  WriteScope scope(*impl_);
  require_map(*impl_, map);
  const TenantInfo owner = get_tenant(tenant);
  const MapInfo moved = get_map(map);
  if (const auto held = find_map(moved.name, tenant); held && held->id != map) {
    throw InputError(impl_->path,
                     "tenant '" + owner.name + "' already has a map named '" + moved.name + "'");
  }
  Statement s(*impl_, "UPDATE maps SET tenant_id = ? WHERE id = ?");
  s.bind(1, tenant).bind(2, map).run();
  bump_version(*impl_, map);
  scope.commit();
}

void SqliteStore::add_api_key(const ApiKeyRecord& key) {
  check_api_key(key, impl_->path);
  WriteScope scope(*impl_);
  get_tenant(key.tenant);
  if (find_api_key(key.id))
    throw InputError(impl_->path, "an API key with id '" + key.id + "' exists");
  Statement s(*impl_,
              "INSERT INTO api_keys (key_id, tenant_id, role, salt, hash, created, revoked)"
              " VALUES (?, ?, ?, ?, ?, ?, ?)");
  s.bind_text(1, key.id)
      .bind(2, key.tenant)
      .bind(3, static_cast<std::int64_t>(key.role))
      .bind_blob(4, key.salt)
      .bind_blob(5, key.hash)
      .bind(6, key.created_unix_s)
      .bind(7, std::int64_t{key.revoked ? 1 : 0})
      .run();
  scope.commit();
}

std::optional<ApiKeyRecord> SqliteStore::find_api_key(const std::string& id) {
  Statement s(*impl_, (std::string(kKeyColumns) + " WHERE key_id = ?").c_str());
  s.bind_text(1, id);
  if (!s.step()) return std::nullopt;
  return read_key_row(s, impl_->path);
}

std::vector<ApiKeyRecord> SqliteStore::list_api_keys(std::optional<TenantId> tenant) {
  Statement s(
      *impl_,
      (std::string(kKeyColumns) + " WHERE (?1 IS NULL OR tenant_id = ?1) ORDER BY n").c_str());
  if (tenant)
    s.bind(1, *tenant);
  else
    s.bind_null(1);
  std::vector<ApiKeyRecord> out;
  while (s.step()) out.push_back(read_key_row(s, impl_->path));
  return out;
}

bool SqliteStore::revoke_api_key(const std::string& id) {
  WriteScope scope(*impl_);
  Statement s(*impl_, "UPDATE api_keys SET revoked = 1 WHERE key_id = ? AND revoked = 0");
  s.bind_text(1, id).run();
  const bool changed = sqlite3_changes(impl_->db) > 0;
  scope.commit();
  return changed;
}

SessionInfo SqliteStore::create_session(MapId map, const std::string& name,
                                        const std::string& sensor) {
  WriteScope scope(*impl_);
  require_map(*impl_, map);
  Statement s(*impl_, "INSERT INTO sessions (map_id, name, sensor) VALUES (?, ?, ?) RETURNING id");
  s.bind(1, map).bind_text(2, name).bind_text(3, sensor);
  if (!s.step()) impl_->fail("cannot create session");
  SessionInfo info{s.integer(0), map, name, sensor};
  s.run();
  bump_version(*impl_, map);
  scope.commit();
  return info;
}

SessionInfo SqliteStore::get_session(SessionId session) {
  Statement s(*impl_, "SELECT id, map_id, name, sensor FROM sessions WHERE id = ?");
  s.bind(1, session);
  if (!s.step()) throw InputError(impl_->path, "no session with id " + std::to_string(session));
  return {s.integer(0), s.integer(1), s.text(2), s.text(3)};
}

std::vector<SessionInfo> SqliteStore::list_sessions(MapId map) {
  Statement s(*impl_, "SELECT id, map_id, name, sensor FROM sessions WHERE map_id = ? ORDER BY id");
  s.bind(1, map);
  std::vector<SessionInfo> out;
  while (s.step()) out.push_back({s.integer(0), s.integer(1), s.text(2), s.text(3)});
  return out;
}

void SqliteStore::delete_session(SessionId session) {
  WriteScope scope(*impl_);
  const MapId map = session_map(*impl_, session);
  // Keyframes, scans, edges and cells cascade from the session.
  Statement s(*impl_, "DELETE FROM sessions WHERE id = ?");
  s.bind(1, session).run();
  bump_version(*impl_, map);
  scope.commit();
}

KeyframeId SqliteStore::add_keyframe(const Keyframe& keyframe) {
  check_keyframe(keyframe, impl_->path);
  const std::string cloud = encode_cloud_blob(keyframe.cloud);
  WriteScope scope(*impl_);
  const MapId map = session_map(*impl_, keyframe.session);
  Statement s(*impl_,
              "INSERT INTO keyframes (session_id, map_id, sequence, timestamp, pose, points, cloud,"
              " descriptors, gnss, tiled, worked) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, 0, 0)"
              " RETURNING id");
  s.bind(1, keyframe.session)
      .bind(2, map)
      .bind(3, keyframe.sequence)
      .bind(4, keyframe.timestamp)
      .bind_blob(5, pose_blob(keyframe.pose))
      .bind(6, static_cast<std::int64_t>(keyframe.cloud.size()))
      .bind_blob(7, cloud)
      .bind_blob(8, keyframe.descriptors)
      .bind_blob(9, gnss_blob(keyframe.gnss));
  if (!s.step()) impl_->fail("cannot add keyframe");
  const KeyframeId id = s.integer(0);
  s.run();
  bump_version(*impl_, map);
  scope.commit();
  return id;
}

Keyframe SqliteStore::get_keyframe(KeyframeId keyframe) {
  Statement s(*impl_,
              "SELECT session_id, sequence, timestamp, pose, cloud, descriptors, gnss"
              " FROM keyframes WHERE id = ?");
  s.bind(1, keyframe);
  if (!s.step()) throw InputError(impl_->path, "no keyframe with id " + std::to_string(keyframe));
  const std::string source = impl_->path + ": keyframe " + std::to_string(keyframe);
  Keyframe k;
  k.id = keyframe;
  k.session = s.integer(0);
  k.sequence = s.integer(1);
  k.timestamp = s.real(2);
  k.pose = blob_pose(s.blob(3), source);
  k.cloud = decode_cloud_blob(s.blob(4), source);
  k.descriptors = std::string(s.blob(5));
  k.gnss = blob_gnss(s.blob(6), source);
  return k;
}

std::vector<KeyframeMeta> SqliteStore::list_keyframes(MapId map, const KeyframeFilter& filter) {
  Statement s(*impl_,
              "SELECT id, session_id, sequence, timestamp, pose, points, tiled FROM keyframes"
              " WHERE map_id = ?1 AND (?2 IS NULL OR session_id = ?2)"
              " AND timestamp >= ?3 AND timestamp <= ?4 ORDER BY id");
  s.bind(1, map);
  if (filter.session)
    s.bind(2, *filter.session);
  else
    s.bind_null(2);
  s.bind(3, filter.time_min).bind(4, filter.time_max);
  std::vector<KeyframeMeta> out;
  while (s.step()) {
    KeyframeMeta m;
    m.id = s.integer(0);
    m.session = s.integer(1);
    m.sequence = s.integer(2);
    m.timestamp = s.real(3);
    m.pose = blob_pose(s.blob(4), impl_->path + ": keyframe " + std::to_string(m.id));
    m.points = static_cast<std::uint64_t>(s.integer(5));
    m.tiled = s.integer(6) != 0;
    out.push_back(m);
  }
  return out;
}

void SqliteStore::update_poses(const std::vector<std::pair<KeyframeId, Eigen::Isometry3d>>& poses) {
  WriteScope scope(*impl_);
  std::set<MapId> maps;
  for (const auto& [id, pose] : poses) {
    check_pose(pose, impl_->path + ": keyframe " + std::to_string(id));
    maps.insert(keyframe_map(*impl_, id));
    Statement s(*impl_, "UPDATE keyframes SET pose = ?, tiled = 0 WHERE id = ?");
    s.bind_blob(1, pose_blob(pose)).bind(2, id).run();
    WAYMARK_FAULT_POINT("graph.mid_update");  // some poses written, not committed
  }
  for (MapId map : maps) bump_version(*impl_, map);
  scope.commit();
}

void SqliteStore::put_scans(SessionId session, const std::vector<ScanPose>& scans) {
  WriteScope scope(*impl_);
  const MapId map = session_map(*impl_, session);
  for (const ScanPose& scan : scans) {
    check_pose(scan.keyframe_T_scan, impl_->path + ": scan");
    if (keyframe_map(*impl_, scan.keyframe) != map) {
      throw InputError(impl_->path, "scan anchored to a keyframe of another map");
    }
    Statement s(*impl_,
                "INSERT OR REPLACE INTO scans (session_id, sequence, timestamp, keyframe_id, pose)"
                " VALUES (?, ?, ?, ?, ?)");
    s.bind(1, session)
        .bind(2, scan.sequence)
        .bind(3, scan.timestamp)
        .bind(4, scan.keyframe)
        .bind_blob(5, pose_blob(scan.keyframe_T_scan))
        .run();
  }
  bump_version(*impl_, map);
  scope.commit();
}

std::vector<ScanPose> SqliteStore::list_scans(SessionId session) {
  Statement s(*impl_,
              "SELECT sequence, timestamp, keyframe_id, pose FROM scans WHERE session_id = ?"
              " ORDER BY sequence");
  s.bind(1, session);
  std::vector<ScanPose> out;
  while (s.step()) {
    out.push_back(
        {s.integer(0), s.real(1), s.integer(2), blob_pose(s.blob(3), impl_->path + ": scan")});
  }
  return out;
}

EdgeId SqliteStore::add_edge(const Edge& edge) {
  check_edge(edge, impl_->path);
  WriteScope scope(*impl_);
  const MapId map = keyframe_map(*impl_, edge.from);
  if (keyframe_map(*impl_, edge.to) != map) {
    throw InputError(impl_->path, "an edge must join keyframes of one map");
  }
  Statement s(*impl_,
              "INSERT INTO edges (map_id, from_kf, to_kf, kind, transform, information)"
              " VALUES (?, ?, ?, ?, ?, ?) RETURNING id");
  s.bind(1, map)
      .bind(2, edge.from)
      .bind(3, edge.to)
      .bind(4, static_cast<std::int64_t>(edge.kind))
      .bind_blob(5, pose_blob(edge.from_T_to))
      .bind_blob(6, doubles_blob(edge.information.data(), 36));
  if (!s.step()) impl_->fail("cannot add edge");
  const EdgeId id = s.integer(0);
  s.run();
  bump_version(*impl_, map);
  scope.commit();
  return id;
}

std::vector<Edge> SqliteStore::list_edges(MapId map) {
  Statement s(*impl_,
              "SELECT id, from_kf, to_kf, kind, transform, information FROM edges WHERE map_id = ?"
              " ORDER BY id");
  s.bind(1, map);
  std::vector<Edge> out;
  while (s.step()) {
    const std::string source = impl_->path + ": edge " + std::to_string(s.integer(0));
    Edge e;
    e.id = s.integer(0);
    e.from = s.integer(1);
    e.to = s.integer(2);
    const std::int64_t kind = s.integer(3);
    if (kind != 0 && kind != 1) throw InputError(source, "corrupt store: unknown edge kind");
    e.kind = static_cast<EdgeKind>(kind);
    e.from_T_to = blob_pose(s.blob(4), source);
    const std::vector<double> info = blob_doubles(s.blob(5), 36, source, "an information matrix");
    std::memcpy(e.information.data(), info.data(), 36 * sizeof(double));
    out.push_back(e);
  }
  return out;
}

void SqliteStore::remove_edge(EdgeId edge) {
  WriteScope scope(*impl_);
  Statement find(*impl_, "SELECT map_id FROM edges WHERE id = ?");
  find.bind(1, edge);
  if (!find.step()) throw InputError(impl_->path, "no edge with id " + std::to_string(edge));
  const MapId map = find.integer(0);
  Statement s(*impl_, "DELETE FROM edges WHERE id = ?");
  s.bind(1, edge).run();
  bump_version(*impl_, map);
  scope.commit();
}

std::int64_t SqliteStore::put_tile(MapId map, const tiles::TileKey& key, std::string_view data,
                                   std::uint64_t points) {
  const std::int64_t packed = tiles::pack_tile_key(key);
  WriteScope scope(*impl_);
  const std::int64_t version = bump_version(*impl_, map);
  Statement s(*impl_,
              "INSERT INTO tiles (map_id, tile_key, version, points, data) VALUES (?, ?, ?, ?, ?)"
              " ON CONFLICT (map_id, tile_key) DO UPDATE SET version = excluded.version,"
              " points = excluded.points, data = excluded.data");
  s.bind(1, map)
      .bind(2, packed)
      .bind(3, version)
      .bind(4, static_cast<std::int64_t>(points))
      .bind_blob(5, data)
      .run();
  scope.commit();
  return version;
}

std::optional<TileRecord> SqliteStore::get_tile(MapId map, const tiles::TileKey& key) {
  Statement s(*impl_, "SELECT version, points, data FROM tiles WHERE map_id = ? AND tile_key = ?");
  s.bind(1, map).bind(2, tiles::pack_tile_key(key));
  if (!s.step()) return std::nullopt;
  TileRecord r;
  r.meta.key = key;
  r.meta.version = s.integer(0);
  r.meta.points = static_cast<std::uint64_t>(s.integer(1));
  r.data = std::string(s.blob(2));
  r.meta.bytes = r.data.size();
  return r;
}

std::vector<TileMeta> SqliteStore::list_tiles(MapId map) {
  Statement s(*impl_,
              "SELECT tile_key, version, points, length(data) FROM tiles WHERE map_id = ?"
              " ORDER BY tile_key");
  s.bind(1, map);
  std::vector<TileMeta> out;
  while (s.step()) {
    TileMeta m;
    m.key = tiles::unpack_tile_key(s.integer(0), impl_->path);
    m.version = s.integer(1);
    m.points = static_cast<std::uint64_t>(s.integer(2));
    m.bytes = static_cast<std::uint64_t>(s.integer(3));
    out.push_back(m);
  }
  return out;
}

void SqliteStore::remove_tile(MapId map, const tiles::TileKey& key) {
  WriteScope scope(*impl_);
  Statement s(*impl_, "DELETE FROM tiles WHERE map_id = ? AND tile_key = ?");
  s.bind(1, map).bind(2, tiles::pack_tile_key(key)).run();
  if (sqlite3_changes(impl_->db) > 0) bump_version(*impl_, map);
  scope.commit();
}

std::vector<KeyframeId> SqliteStore::untiled_keyframes(MapId map) {
  Statement s(*impl_, "SELECT id FROM keyframes WHERE map_id = ? AND tiled = 0 ORDER BY id");
  s.bind(1, map);
  return keyframe_ids(s);
}

std::vector<tiles::CellKey> SqliteStore::keyframe_cells(KeyframeId keyframe) {
  Statement s(*impl_, "SELECT cell FROM keyframe_cells WHERE keyframe_id = ? ORDER BY cell");
  s.bind(1, keyframe);
  std::vector<tiles::CellKey> out;
  while (s.step()) out.push_back(tiles::unpack_cell_key(s.integer(0), impl_->path));
  return out;
}

std::vector<KeyframeId> SqliteStore::cell_keyframes(MapId map, const tiles::CellKey& cell) {
  Statement s(*impl_,
              "SELECT keyframe_id FROM keyframe_cells WHERE map_id = ? AND cell = ?"
              " ORDER BY keyframe_id");
  s.bind(1, map).bind(2, tiles::pack_cell_key(cell));
  return keyframe_ids(s);
}

void SqliteStore::set_keyframe_cells(KeyframeId keyframe,
                                     const std::vector<tiles::CellKey>& cells) {
  WriteScope scope(*impl_);
  const MapId map = keyframe_map(*impl_, keyframe);
  Statement clear(*impl_, "DELETE FROM keyframe_cells WHERE keyframe_id = ?");
  clear.bind(1, keyframe).run();
  for (const tiles::CellKey& cell : cells) {
    Statement s(
        *impl_,
        "INSERT OR IGNORE INTO keyframe_cells (keyframe_id, map_id, cell) VALUES (?, ?, ?)");
    s.bind(1, keyframe).bind(2, map).bind(3, tiles::pack_cell_key(cell)).run();
  }
  Statement mark(*impl_, "UPDATE keyframes SET tiled = 1 WHERE id = ?");
  mark.bind(1, keyframe).run();
  scope.commit();
}

std::vector<KeyframeId> SqliteStore::unworked_keyframes(MapId map) {
  Statement s(*impl_, "SELECT id FROM keyframes WHERE map_id = ? AND worked = 0 ORDER BY id");
  s.bind(1, map);
  return keyframe_ids(s);
}

bool SqliteStore::worked(KeyframeId keyframe) {
  Statement s(*impl_, "SELECT worked FROM keyframes WHERE id = ?");
  s.bind(1, keyframe);
  return !s.step() || s.integer(0) != 0;  // a deleted keyframe has nothing left to do
}

void SqliteStore::mark_worked(KeyframeId keyframe) {
  WriteScope scope(*impl_);
  Statement s(*impl_, "UPDATE keyframes SET worked = 1 WHERE id = ?");
  s.bind(1, keyframe).run();
  scope.commit();
}

}  // namespace waymark::store
