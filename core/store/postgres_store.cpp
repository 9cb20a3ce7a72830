#include "store/postgres_store.hpp"

#include <libpq-fe.h>

#include <poll.h>
#include <unistd.h>

#include <bit>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstring>
#include <iterator>
#include <limits>
#include <mutex>
#include <optional>
#include <random>
#include <set>
#include <stdexcept>
#include <thread>
#include <vector>

#include "common/error.hpp"
#include "map/cloud_blob.hpp"
#include "store/row_codec.hpp"

namespace waymark::store {

using namespace waymark::map;

namespace {

// The schema's history: each step takes a store from version N-1 to N. An
// empty database runs every step; an older store runs the steps it lacks,
// all in one transaction under the migration lock. Steps are never edited
// once released: a change is a new step.
// Every integer column is BIGINT and every real DOUBLE PRECISION, so that
// binary results always carry 8 bytes of a known type.
struct Migration {
  std::int64_t version;
  std::vector<const char*> statements;
};

const Migration kMigrations[] = {
    {1,
     {
         "CREATE TABLE waymark_schema (version BIGINT NOT NULL, application TEXT NOT NULL)",
         "CREATE TABLE maps (id BIGSERIAL PRIMARY KEY, name TEXT NOT NULL UNIQUE,"
         " version BIGINT NOT NULL, origin_lat DOUBLE PRECISION, origin_lon DOUBLE PRECISION,"
         " origin_h DOUBLE PRECISION, tile_edge DOUBLE PRECISION NOT NULL,"
         " tile_precision DOUBLE PRECISION NOT NULL, lod TEXT NOT NULL)",
         "CREATE TABLE sessions (id BIGSERIAL PRIMARY KEY,"
         " map_id BIGINT NOT NULL REFERENCES maps(id) ON DELETE CASCADE,"
         " name TEXT NOT NULL, sensor TEXT NOT NULL)",
         "CREATE INDEX sessions_by_map ON sessions(map_id)",
         "CREATE TABLE keyframes (id BIGSERIAL PRIMARY KEY,"
         " session_id BIGINT NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,"
         " map_id BIGINT NOT NULL, sequence BIGINT NOT NULL, timestamp DOUBLE PRECISION NOT NULL,"
         " pose BYTEA NOT NULL, points BIGINT NOT NULL, cloud BYTEA NOT NULL,"
         " descriptors BYTEA NOT NULL, gnss BYTEA NOT NULL, tiled BIGINT NOT NULL DEFAULT 0)",
         "CREATE INDEX keyframes_by_map ON keyframes(map_id, timestamp)",
         "CREATE INDEX keyframes_untiled ON keyframes(map_id) WHERE tiled = 0",
         "CREATE TABLE scans (session_id BIGINT NOT NULL REFERENCES sessions(id)"
         " ON DELETE CASCADE, sequence BIGINT NOT NULL, timestamp DOUBLE PRECISION NOT NULL,"
         " keyframe_id BIGINT NOT NULL REFERENCES keyframes(id) ON DELETE CASCADE,"
         " pose BYTEA NOT NULL, PRIMARY KEY (session_id, sequence))",
         "CREATE TABLE edges (id BIGSERIAL PRIMARY KEY, map_id BIGINT NOT NULL,"
         " from_kf BIGINT NOT NULL REFERENCES keyframes(id) ON DELETE CASCADE,"
         " to_kf BIGINT NOT NULL REFERENCES keyframes(id) ON DELETE CASCADE,"
         " kind BIGINT NOT NULL, transform BYTEA NOT NULL, information BYTEA NOT NULL)",
         "CREATE INDEX edges_by_map ON edges(map_id)",
         "CREATE TABLE tiles (map_id BIGINT NOT NULL REFERENCES maps(id) ON DELETE CASCADE,"
         " tile_key BIGINT NOT NULL, version BIGINT NOT NULL, points BIGINT NOT NULL,"
         " data BYTEA NOT NULL, PRIMARY KEY (map_id, tile_key))",
         "CREATE TABLE keyframe_cells ("
         " keyframe_id BIGINT NOT NULL REFERENCES keyframes(id) ON DELETE CASCADE,"
         " map_id BIGINT NOT NULL, cell BIGINT NOT NULL, PRIMARY KEY (keyframe_id, cell))",
         "CREATE INDEX keyframe_cells_by_cell ON keyframe_cells(map_id, cell)",
         "INSERT INTO waymark_schema (version, application) VALUES (1, 'waymark')",
     }},
    // Tenants and API keys; maps get an owning tenant (none for old maps).
    {2,
     {
         "CREATE TABLE tenants (id BIGSERIAL PRIMARY KEY, name TEXT NOT NULL UNIQUE)",
         "ALTER TABLE maps ADD COLUMN tenant_id BIGINT REFERENCES tenants(id)",
         "CREATE TABLE api_keys (n BIGSERIAL PRIMARY KEY, key_id TEXT NOT NULL UNIQUE,"
         " tenant_id BIGINT NOT NULL REFERENCES tenants(id) ON DELETE CASCADE,"
         " role BIGINT NOT NULL, salt BYTEA NOT NULL, hash BYTEA NOT NULL,"
         " created DOUBLE PRECISION NOT NULL, revoked BIGINT NOT NULL DEFAULT 0)",
     }},
    // Map ownership between replicas: one row per takeover of a map (its
    // token, the fencing generation), and which keyframes' map-level work is
    // committed. Keyframes stored before this step count as worked.
    {3,
     {
         "CREATE TABLE map_ownership (map_id BIGINT NOT NULL REFERENCES maps(id)"
         " ON DELETE CASCADE, token BIGINT NOT NULL, owner TEXT NOT NULL,"
         " taken_at DOUBLE PRECISION NOT NULL, writes BIGINT NOT NULL DEFAULT 0,"
         " PRIMARY KEY (map_id, token))",
         "ALTER TABLE keyframes ADD COLUMN worked BIGINT NOT NULL DEFAULT 1",
         "ALTER TABLE keyframes ALTER COLUMN worked SET DEFAULT 0",
         "CREATE INDEX keyframes_unworked ON keyframes(map_id) WHERE worked = 0",
     }},
    // Session ownership between replicas: one row per takeover of a session
    // (its token; `newest` marks the newest, which alone may commit the
    // session's scans and keyframes), and the odometry edge into a keyframe
    // found by index instead of by reading the map's edges.
    {4,
     {
         "CREATE TABLE session_ownership (session_id BIGINT NOT NULL REFERENCES sessions(id)"
         " ON DELETE CASCADE, token BIGINT NOT NULL, owner TEXT NOT NULL,"
         " taken_at DOUBLE PRECISION NOT NULL, writes BIGINT NOT NULL DEFAULT 0,"
         " newest BIGINT NOT NULL DEFAULT 1, PRIMARY KEY (session_id, token))",
         "CREATE INDEX edges_by_to ON edges(to_kf)",
     }},
    // Map names unique per tenant, not across the store (another tenant's
    // taken name must not answer ALREADY_EXISTS). Maps of no tenant count as
    // tenant 0 in the index (ids start at 1).
    {5,
     {
         "ALTER TABLE maps DROP CONSTRAINT maps_name_key",
         "CREATE UNIQUE INDEX maps_name_per_tenant ON maps ((coalesce(tenant_id, 0)), name)",
     }},
};
static_assert(std::size(kMigrations) == kPostgresSchemaVersion,
              "one migration step per schema version");

// Serialises schema creation and migration between processes opening one
// database (a session-level advisory lock, held around the migration
// transaction; PostgreSQL drops it when the connection dies).
constexpr std::int64_t kSchemaLockKey = 0x574D524B;  // 'WMRK'

// Map ownership locks are the two-key advisory locks (this space, map id),
// apart from the one-key schema lock. pg_locks shows them with classid =
// the space, objid = the map, objsubid = 2.
constexpr std::int64_t kOwnershipLockSpace = 0x574D4F57;  // 'WMOW'

// The channel every replica listens on, and this process's name in the
// payloads (so that a listener skips its own process's notifications).
constexpr const char* kEventChannel = "waymark_map_events";

const std::string& process_origin() {
  static const std::string origin = [] {
    char host[256] = {};
    gethostname(host, sizeof host - 1);
    std::random_device random;
    return std::string(host) + "/" + std::to_string(getpid()) + "/" + std::to_string(random());
  }();
  return origin;
}

// PostgreSQL type OIDs of the binary parameters we send.
constexpr Oid kInt8 = 20;
constexpr Oid kText = 25;
constexpr Oid kFloat8 = 701;
constexpr Oid kBytea = 17;

// Network byte order, as the binary protocol wants it.
std::uint64_t to_big_endian(std::uint64_t v) {
  if constexpr (std::endian::native == std::endian::little) return __builtin_bswap64(v);
  return v;
}

// The URI without a password, for messages.
std::string redacted(const std::string& uri) {
  const std::size_t scheme = uri.find("://");
  const std::size_t at = uri.find('@');
  if (scheme == std::string::npos || at == std::string::npos || at < scheme) return uri;
  const std::size_t colon = uri.find(':', scheme + 3);
  if (colon == std::string::npos || colon > at) return uri;
  return uri.substr(0, colon) + ":***" + uri.substr(at);
}

// Binary parameters of one statement; values are owned here.
class Params {
 public:
  Params& add(std::int64_t v) { return add_word(std::bit_cast<std::uint64_t>(v), kInt8); }
  Params& add(double v) { return add_word(std::bit_cast<std::uint64_t>(v), kFloat8); }
  Params& add_text(std::string_view v) { return add_bytes_of(v, kText); }
  Params& add_bytes(std::string_view v) { return add_bytes_of(v, kBytea); }
  Params& add_null_int() {
    values_.emplace_back();
    types_.push_back(kInt8);
    null_.push_back(true);
    return *this;
  }

  int size() const { return static_cast<int>(values_.size()); }
  const Oid* types() const { return types_.data(); }
  // Pointers into values_; valid until the next add.
  std::vector<const char*> pointers() const {
    std::vector<const char*> p;
    for (std::size_t i = 0; i < values_.size(); ++i)
      p.push_back(null_[i] ? nullptr : values_[i].data());
    return p;
  }
  std::vector<int> lengths() const {
    std::vector<int> n;
    for (const std::string& v : values_) n.push_back(static_cast<int>(v.size()));
    return n;
  }

 private:
  Params& add_word(std::uint64_t bits, Oid type) {
    const std::uint64_t big = to_big_endian(bits);
    values_.emplace_back(reinterpret_cast<const char*>(&big), sizeof big);
    types_.push_back(type);
    null_.push_back(false);
    return *this;
  }
  Params& add_bytes_of(std::string_view v, Oid type) {
    if (v.size() > static_cast<std::size_t>(std::numeric_limits<int>::max())) {
      throw InputError("postgres",
                       "a value of " + std::to_string(v.size()) + " bytes is too large");
    }
    values_.emplace_back(v);
    types_.push_back(type);
    null_.push_back(false);
    return *this;
  }

  std::vector<std::string> values_;
  std::vector<Oid> types_;
  std::vector<bool> null_;
};

// A binary result; columns are read by the types the schema gives them.
class Result {
 public:
  Result(PGresult* result, std::string source) : result_(result), source_(std::move(source)) {}
  ~Result() { PQclear(result_); }
  Result(Result&& other) noexcept : result_(other.result_), source_(std::move(other.source_)) {
    other.result_ = nullptr;
  }
  Result(const Result&) = delete;
  Result& operator=(const Result&) = delete;
  Result& operator=(Result&&) = delete;

  int rows() const { return PQntuples(result_); }
  // Rows changed by an UPDATE or DELETE.
  long changed() const { return std::strtol(PQcmdTuples(result_), nullptr, 10); }
  bool is_null(int r, int c) const { return PQgetisnull(result_, r, c) != 0; }
  std::int64_t integer(int r, int c) const { return std::bit_cast<std::int64_t>(word(r, c)); }
  double real(int r, int c) const { return std::bit_cast<double>(word(r, c)); }
  std::string_view bytes(int r, int c) const {
    return {PQgetvalue(result_, r, c), static_cast<std::size_t>(PQgetlength(result_, r, c))};
  }
  std::string text(int r, int c) const { return std::string(bytes(r, c)); }

 private:
  std::uint64_t word(int r, int c) const {
    if (PQgetlength(result_, r, c) != 8) {
      throw InputError(source_, "corrupt store: column " + std::to_string(c) + " is not 8 bytes");
    }
    std::uint64_t big = 0;
    std::memcpy(&big, PQgetvalue(result_, r, c), sizeof big);
    return to_big_endian(big);
  }

  PGresult* result_;
  std::string source_;
};

struct Connection {
  PGconn* db = nullptr;
  std::string location;  // the URI without its password
  int depth = 0;         // transaction nesting
  // The map this connection owns (MapOwnership) and its token: every
  // outermost commit then checks, in its transaction, that it still does.
  std::optional<MapId> owned_map;
  std::int64_t owned_token = 0;
  // The session this connection writes (MapOwnership::own_session) and its
  // token: every outermost commit then checks that no newer writer took it.
  std::optional<SessionId> owned_session;
  std::int64_t session_token = 0;
  std::string reconnect_uri;  // for session_taken_elsewhere(); empty: never asked
  // The SET statements this connection ran, for a new connection to repeat.
  std::vector<std::string> settings;
  // Statements may come from two threads once the connection owns a map:
  // its user's and the keep-alive (PostgresStore::Impl).
  std::mutex use;
  std::chrono::steady_clock::time_point last_use;

  ~Connection() {
    if (db != nullptr) PQfinish(db);
  }

  [[noreturn]] void fail(const std::string& what) const {
    std::string message = db ? PQerrorMessage(db) : "no connection";
    while (!message.empty() && (message.back() == '\n' || message.back() == ' '))
      message.pop_back();
    throw InputError(location, what + ": " + message);
  }

  Result run(const char* sql, const Params& params = {}) {
    const std::lock_guard lock(use);
    last_use = std::chrono::steady_clock::now();
    const std::vector<const char*> values = params.pointers();
    const std::vector<int> lengths = params.lengths();
    const std::vector<int> formats(static_cast<std::size_t>(params.size()), 1);
    PGresult* r = PQexecParams(db, sql, params.size(), params.types(), values.data(),
                               lengths.data(), formats.data(), /*resultFormat=*/1);
    const ExecStatusType status = r ? PQresultStatus(r) : PGRES_FATAL_ERROR;
    if (status != PGRES_COMMAND_OK && status != PGRES_TUPLES_OK) {
      std::string message = r ? PQresultErrorMessage(r) : PQerrorMessage(db);
      PQclear(r);
      while (!message.empty() && message.back() == '\n') message.pop_back();
      // A session writer stopped inside a transaction is cut by the
      // database (so that its takeover goes on): when it resumes, what it
      // meets is a dead connection, and the reason is the session's move.
      if (owned_session && PQstatus(db) == CONNECTION_BAD && session_taken_elsewhere()) {
        throw SessionMoved(location + ": session " + std::to_string(*owned_session) +
                           " moved to another replica while this connection was cut (" + message +
                           "): its write was not stored");
      }
      throw InputError(location,
                       "PostgreSQL: " + message + " (in: " + std::string(sql).substr(0, 60) + ")");
    }
    return Result(r, location);
  }

  void exec(const std::string& sql) { run(sql.c_str()); }

  // Asked on a connection of its own (this one is dead): whether a newer
  // writer took this connection's session.
  bool session_taken_elsewhere() const {
    if (reconnect_uri.empty()) return false;
    PGconn* probe = PQconnectdb(reconnect_uri.c_str());
    bool taken = false;
    if (probe != nullptr && PQstatus(probe) == CONNECTION_OK) {
      const std::string session = std::to_string(*owned_session);
      const std::string token = std::to_string(session_token);
      const char* values[] = {session.c_str(), token.c_str()};
      PGresult* r =
          PQexecParams(probe,
                       "SELECT newest FROM session_ownership WHERE session_id = $1::BIGINT"
                       " AND token = $2::BIGINT",
                       2, nullptr, values, nullptr, nullptr, 0);
      taken = PQresultStatus(r) == PGRES_TUPLES_OK && PQntuples(r) == 1 &&
              std::string_view(PQgetvalue(r, 0, 0)) == "0";
      PQclear(r);
    }
    PQfinish(probe);
    return taken;
  }

  void begin() {
    if (depth == 0) reconnect_session_writer();
    exec(depth == 0 ? std::string("BEGIN") : "SAVEPOINT wm" + std::to_string(depth));
    ++depth;
  }

  // A session writer stopped inside a transaction past the timeout had its
  // connection cut by the database (which also rolled the transaction
  // back). Unless another writer took the session meanwhile (then its
  // statement failed with SessionMoved), its next transaction runs on a new
  // connection with the same settings: the fence still checks its token.
  void reconnect_session_writer() {
    if (!owned_session || PQstatus(db) != CONNECTION_BAD) return;
    PQreset(db);
    if (PQstatus(db) != CONNECTION_OK) fail("cannot reconnect to the store");
    PQsetNoticeProcessor(
        db, [](void*, const char*) {}, nullptr);
    for (const std::string& setting : settings) exec(setting);
  }

  void commit() {
    if (depth == 0) throw std::logic_error("MapStore::commit without begin");
    --depth;
    if (depth > 0) {
      exec("RELEASE SAVEPOINT wm" + std::to_string(depth));
      return;
    }
    try {
      if (owned_map) check_fence();
      if (owned_session) check_session_fence();
      exec("COMMIT");
    } catch (...) {
      rollback_quietly();
      throw;
    }
  }

  // The fence: the ownership row of this connection's token is the newest
  // for the map and this backend holds the map's lock, both seen inside the
  // transaction about to commit. The lock cannot pass to another connection
  // before this one ends, so a commit that follows the check in this
  // transaction is the owner's.
  void check_fence() {
    Result r =
        run("UPDATE map_ownership SET writes = writes + 1 WHERE map_id = $1 AND token = $2"
            " AND token = (SELECT max(token) FROM map_ownership WHERE map_id = $1)"
            " AND EXISTS (SELECT 1 FROM pg_locks WHERE locktype = 'advisory' AND granted"
            " AND pid = pg_backend_pid() AND classid = $3::oid AND objid = $1::oid"
            " AND objsubid = 2)",
            Params().add(*owned_map).add(owned_token).add(kOwnershipLockSpace));
    if (r.changed() == 0) {
      throw OwnershipLost(location + ": map " + std::to_string(*owned_map) +
                          " is no longer owned by this connection (token " +
                          std::to_string(owned_token) + "): its write was rolled back");
    }
  }

  // The session fence: this connection's token row is still the session's
  // newest one. A takeover (own_session) first locks the session's row
  // FOR UPDATE, which waits for every transaction that wrote rows of the
  // session (their foreign keys hold the row KEY SHARE): so a takeover
  // either comes after this whole transaction, and the new writer reads what
  // it committed, or before it, and this check (or the UPDATE waiting on the
  // row the takeover changed) sees `newest` cleared and rolls back.
  void check_session_fence() {
    Result r =
        run("UPDATE session_ownership SET writes = writes + 1 WHERE session_id = $1 AND token = $2"
            " AND newest = 1",
            Params().add(*owned_session).add(session_token));
    if (r.changed() == 0) {
      throw SessionMoved(location + ": session " + std::to_string(*owned_session) +
                         " moved to another replica (this connection's token " +
                         std::to_string(session_token) +
                         " is no longer the newest): its write was rolled back");
    }
  }

  void rollback() {
    if (depth == 0) throw std::logic_error("MapStore::rollback without begin");
    --depth;
    if (depth > 0) {
      const std::string name = "wm" + std::to_string(depth);
      exec("ROLLBACK TO SAVEPOINT " + name);
      exec("RELEASE SAVEPOINT " + name);
    } else {
      exec("ROLLBACK");
    }
  }

  void rollback_quietly() {
    const std::lock_guard lock(use);
    if (PQtransactionStatus(db) != PQTRANS_IDLE) PQclear(PQexec(db, "ROLLBACK"));
  }
};

// Runs a store method as one transaction (a savepoint when nested).
using WriteScope = ScopedTransaction<Connection>;

// The row lock this takes on the map also orders concurrent writers of one
// map (replicas), so versions never repeat.
std::int64_t bump_version(Connection& c, MapId map) {
  Result r = c.run("UPDATE maps SET version = version + 1 WHERE id = $1 RETURNING version",
                   Params().add(map));
  if (r.rows() == 0) throw InputError(c.location, "no map with id " + std::to_string(map));
  return r.integer(0, 0);
}

constexpr const char* kMapColumns =
    "SELECT id, name, version, origin_lat, origin_lon, origin_h, tile_edge, tile_precision, lod,"
    " tenant_id FROM maps";

MapInfo read_map_row(const Result& r, int row, const std::string& source) {
  MapInfo m;
  m.id = r.integer(row, 0);
  m.name = r.text(row, 1);
  m.version = r.integer(row, 2);
  if (!r.is_null(row, 3)) m.origin = geo::Geodetic{r.real(row, 3), r.real(row, 4), r.real(row, 5)};
  m.tiling.tile_edge_m = r.real(row, 6);
  m.tiling.precision_m = r.real(row, 7);
  m.tiling.lod = parse_lod(r.text(row, 8), source);
  check_tiling_config(m.tiling, source + ": map '" + m.name + "'");
  if (!r.is_null(row, 9)) m.tenant = r.integer(row, 9);
  return m;
}

constexpr const char* kKeyColumns =
    "SELECT key_id, tenant_id, role, salt, hash, created, revoked FROM api_keys";

ApiKeyRecord read_key_row(const Result& r, int row, const std::string& source) {
  ApiKeyRecord k;
  k.id = r.text(row, 0);
  k.tenant = r.integer(row, 1);
  const std::int64_t role = r.integer(row, 2);
  if (role < 0 || role > 2) throw InputError(source, "corrupt store: unknown key role");
  k.role = static_cast<KeyRole>(role);
  k.salt = std::string(r.bytes(row, 3));
  k.hash = std::string(r.bytes(row, 4));
  k.created_unix_s = r.real(row, 5);
  k.revoked = r.integer(row, 6) != 0;
  return k;
}

MapId owner_map(Connection& c, const char* sql, std::int64_t id, const char* what) {
  Result r = c.run(sql, Params().add(id));
  if (r.rows() == 0)
    throw InputError(c.location, std::string("no ") + what + " with id " + std::to_string(id));
  return r.integer(0, 0);
}

MapId session_map(Connection& c, SessionId session) {
  return owner_map(c, "SELECT map_id FROM sessions WHERE id = $1", session, "session");
}

MapId keyframe_map(Connection& c, KeyframeId keyframe) {
  return owner_map(c, "SELECT map_id FROM keyframes WHERE id = $1", keyframe, "keyframe");
}

void require_map(Connection& c, MapId map) {
  owner_map(c, "SELECT id FROM maps WHERE id = $1", map, "map");
}

bool has_schema_table(Connection& c) {
  Result r = c.run("SELECT to_regclass('waymark_schema') IS NOT NULL");
  // A boolean in binary is one byte.
  return r.rows() == 1 && r.bytes(0, 0) == std::string_view("\x01", 1);
}

// The version a database holds: 0 when it has no waymark schema yet.
std::int64_t stored_version(Connection& c) {
  if (!has_schema_table(c)) return 0;
  Result r = c.run("SELECT version, application FROM waymark_schema");
  if (r.rows() != 1 || r.text(0, 1) != "waymark") {
    throw InputError(c.location, "not a waymark store: the schema table is not ours");
  }
  return r.integer(0, 0);
}

[[noreturn]] void refuse_newer(Connection& c, std::int64_t version) {
  throw InputError(c.location, "store schema version " + std::to_string(version) +
                                   ", this build reads version " +
                                   std::to_string(kPostgresSchemaVersion) +
                                   ": the store is newer than this build; upgrade waymark");
}

// Holds the migration lock for a scope, and gives it back on every way out.
// It is taken before the migration transaction begins, not inside it: a
// transaction begun earlier could still see the catalog as it was (a table
// another replica created meanwhile would look missing).
class MigrationLock {
 public:
  explicit MigrationLock(Connection& c) : c_(c) {
    c_.run("SELECT pg_advisory_lock($1)", Params().add(kSchemaLockKey));
  }
  ~MigrationLock() {
    const std::string unlock = "SELECT pg_advisory_unlock(" + std::to_string(kSchemaLockKey) + ")";
    PQclear(PQexec(c_.db, unlock.c_str()));
  }
  MigrationLock(const MigrationLock&) = delete;
  MigrationLock& operator=(const MigrationLock&) = delete;

 private:
  Connection& c_;
};

// Opening: bring the schema to this build's version. The version is read
// again under the lock, so of several replicas starting together one runs
// the steps and the others find them done.
SchemaInfo migrate(Connection& c, const StoreOptions& options) {
  const std::int64_t seen = stored_version(c);
  if (seen == kPostgresSchemaVersion) return {kPostgresSchemaVersion, seen};
  if (seen > kPostgresSchemaVersion) refuse_newer(c, seen);
  if (seen == 0 && !options.create)
    throw InputError(c.location, "no waymark store in this database");
  const MigrationLock lock(c);
  WriteScope scope(c);
  const std::int64_t found = stored_version(c);
  if (found > kPostgresSchemaVersion) refuse_newer(c, found);
  for (const Migration& step : kMigrations) {
    if (step.version <= found) continue;
    for (const char* sql : step.statements) c.exec(sql);
  }
  c.run("UPDATE waymark_schema SET version = $1",
        Params().add(std::int64_t{kPostgresSchemaVersion}));
  scope.commit();
  return {kPostgresSchemaVersion, found};
}

}  // namespace

// ---- PostgresStore --------------------------------------------------------

struct PostgresStore::Impl : Connection {
  SchemaInfo schema;

  // An owner's proof of life. The database cuts an owner's connection after
  // it idles for the ownership timeout (and the map passes on); between two
  // statements the owner may compute for longer than that (a loop's
  // verification on a loaded machine), so a thread of its own sends a
  // trivial statement whenever the connection has been quiet for a third of
  // the timeout. A stopped process stops this thread too: then, and only
  // then, the timeout ends the ownership.
  std::thread keep_alive;
  std::mutex keep_alive_mutex;
  std::condition_variable keep_alive_stop;
  bool stopping = false;

  void start_keep_alive(double timeout_s) {
    if (keep_alive.joinable()) return;
    const auto period = std::chrono::duration_cast<std::chrono::steady_clock::duration>(
        std::chrono::duration<double>(timeout_s / 3.0));
    keep_alive = std::thread([this, period] {
      std::unique_lock lock(keep_alive_mutex);
      while (!keep_alive_stop.wait_for(lock, period / 2, [this] { return stopping; })) {
        const std::lock_guard statement(use);
        if (std::chrono::steady_clock::now() - last_use < period) continue;
        PQclear(PQexec(db, "SELECT 1"));  // a failure shows on the owner's next statement
        last_use = std::chrono::steady_clock::now();
      }
    });
  }

  ~Impl() {
    {
      const std::lock_guard lock(keep_alive_mutex);
      stopping = true;
    }
    keep_alive_stop.notify_all();
    if (keep_alive.joinable()) keep_alive.join();
  }
};

PostgresStore::PostgresStore(const std::string& uri, const StoreOptions& options)
    : impl_(std::make_unique<Impl>()) {
  impl_->location = redacted(uri);
  impl_->reconnect_uri = uri;
  impl_->db = PQconnectdb(uri.c_str());
  if (impl_->db == nullptr || PQstatus(impl_->db) != CONNECTION_OK) {
    impl_->fail("cannot connect to the store");
  }
  // Quiet notices (e.g. "relation exists") instead of printing to stderr.
  PQsetNoticeProcessor(
      impl_->db, [](void*, const char*) {}, nullptr);
  impl_->settings.emplace_back(options.sync_every_commit ? "SET synchronous_commit = on"
                                                         : "SET synchronous_commit = off");
  impl_->exec(impl_->settings.back());
  impl_->schema = migrate(*impl_, options);
}

PostgresStore::~PostgresStore() = default;

std::string PostgresStore::location() const {
  return impl_->location;
}

SchemaInfo PostgresStore::schema() const {
  return impl_->schema;
}

void PostgresStore::begin() {
  impl_->begin();
}
void PostgresStore::commit() {
  impl_->commit();
}
void PostgresStore::rollback() {
  impl_->rollback();
}

MapInfo PostgresStore::create_map(const std::string& name, const TilingConfig& tiling,
                                  std::optional<TenantId> tenant) {
  if (name.empty()) throw InputError(impl_->location, "a map needs a name");
  check_tiling_config(tiling, impl_->location + ": map '" + name + "'");
  WriteScope scope(*impl_);
  if (tenant) get_tenant(*tenant);
  if (find_map(name, tenant)) {
    throw InputError(impl_->location, "a map named '" + name + "' exists");
  }
  Params params;
  params.add_text(name)
      .add(tiling.tile_edge_m)
      .add(tiling.precision_m)
      .add_text(lod_text(tiling.lod));
  if (tenant)
    params.add(*tenant);
  else
    params.add_null_int();
  Result r = impl_->run(
      "INSERT INTO maps (name, version, tile_edge, tile_precision, lod, tenant_id)"
      " VALUES ($1, 1, $2, $3, $4, $5) RETURNING id",
      params);
  const MapId id = r.integer(0, 0);
  scope.commit();
  return get_map(id);
}

std::optional<MapInfo> PostgresStore::find_map(const std::string& name,
                                               std::optional<TenantId> tenant) {
  Result r = impl_->run(
      (std::string(kMapColumns) + " WHERE coalesce(tenant_id, 0) = $1 AND name = $2").c_str(),
      Params().add(tenant.value_or(0)).add_text(name));
  if (r.rows() == 0) return std::nullopt;
  return read_map_row(r, 0, impl_->location);
}

std::vector<MapInfo> PostgresStore::find_maps_named(const std::string& name) {
  Result r = impl_->run((std::string(kMapColumns) + " WHERE name = $1 ORDER BY id").c_str(),
                        Params().add_text(name));
  std::vector<MapInfo> maps;
  for (int i = 0; i < r.rows(); ++i) maps.push_back(read_map_row(r, i, impl_->location));
  return maps;
}

MapInfo PostgresStore::get_map(MapId map) {
  Result r = impl_->run((std::string(kMapColumns) + " WHERE id = $1").c_str(), Params().add(map));
  if (r.rows() == 0) throw InputError(impl_->location, "no map with id " + std::to_string(map));
  return read_map_row(r, 0, impl_->location);
}

std::vector<MapInfo> PostgresStore::list_maps() {
  Result r = impl_->run((std::string(kMapColumns) + " ORDER BY id").c_str());
  std::vector<MapInfo> maps;
  for (int i = 0; i < r.rows(); ++i) maps.push_back(read_map_row(r, i, impl_->location));
  return maps;
}

void PostgresStore::set_geodetic_origin(MapId map, const geo::Geodetic& origin) {
  check_origin(origin, impl_->location);
  WriteScope scope(*impl_);
  impl_->run("UPDATE maps SET origin_lat = $1, origin_lon = $2, origin_h = $3 WHERE id = $4",
             Params().add(origin.lat_deg).add(origin.lon_deg).add(origin.h_m).add(map));
  bump_version(*impl_, map);
  scope.commit();
}

void PostgresStore::delete_map(MapId map) {
  WriteScope scope(*impl_);
  require_map(*impl_, map);
  // Keyframe rows carry their map without a foreign key; sessions cascade
  // to them, and they to scans, edges and cells.
  impl_->run("DELETE FROM sessions WHERE map_id = $1", Params().add(map));
  impl_->run("DELETE FROM maps WHERE id = $1", Params().add(map));
  scope.commit();
}

TenantInfo PostgresStore::create_tenant(const std::string& name) {
  if (name.empty()) throw InputError(impl_->location, "a tenant needs a name");
  WriteScope scope(*impl_);
  if (find_tenant(name)) {
    throw InputError(impl_->location, "a tenant named '" + name + "' exists");
  }
  Result r =
      impl_->run("INSERT INTO tenants (name) VALUES ($1) RETURNING id", Params().add_text(name));
  const TenantInfo tenant{r.integer(0, 0), name};
  scope.commit();
  return tenant;
}

std::optional<TenantInfo> PostgresStore::find_tenant(const std::string& name) {
  Result r = impl_->run("SELECT id, name FROM tenants WHERE name = $1", Params().add_text(name));
  if (r.rows() == 0) return std::nullopt;
  return TenantInfo{r.integer(0, 0), r.text(0, 1)};
}

TenantInfo PostgresStore::get_tenant(TenantId tenant) {
  Result r = impl_->run("SELECT id, name FROM tenants WHERE id = $1", Params().add(tenant));
  if (r.rows() == 0) {
    throw InputError(impl_->location, "no tenant with id " + std::to_string(tenant));
  }
  return TenantInfo{r.integer(0, 0), r.text(0, 1)};
}

std::vector<TenantInfo> PostgresStore::list_tenants() {
  Result r = impl_->run("SELECT id, name FROM tenants ORDER BY id");
  std::vector<TenantInfo> out;
  for (int i = 0; i < r.rows(); ++i) out.push_back({r.integer(i, 0), r.text(i, 1)});
  return out;
}

void PostgresStore::set_map_tenant(MapId map, TenantId tenant) {
  WriteScope scope(*impl_);
  require_map(*impl_, map);
  const TenantInfo owner = get_tenant(tenant);
  const MapInfo moved = get_map(map);
  if (const auto held = find_map(moved.name, tenant); held && held->id != map) {
    throw InputError(impl_->location,
                     "tenant '" + owner.name + "' already has a map named '" + moved.name + "'");
  }
  impl_->run("UPDATE maps SET tenant_id = $1 WHERE id = $2", Params().add(tenant).add(map));
  bump_version(*impl_, map);
  scope.commit();
}

void PostgresStore::add_api_key(const ApiKeyRecord& key) {
  check_api_key(key, impl_->location);
  WriteScope scope(*impl_);
  get_tenant(key.tenant);
  if (find_api_key(key.id)) {
    throw InputError(impl_->location, "an API key with id '" + key.id + "' exists");
  }
  impl_->run(
      "INSERT INTO api_keys (key_id, tenant_id, role, salt, hash, created, revoked)"
      " VALUES ($1, $2, $3, $4, $5, $6, $7)",
      Params()
          .add_text(key.id)
          .add(key.tenant)
          .add(static_cast<std::int64_t>(key.role))
          .add_bytes(key.salt)
          .add_bytes(key.hash)
          .add(key.created_unix_s)
          .add(std::int64_t{key.revoked ? 1 : 0}));
  scope.commit();
}

std::optional<ApiKeyRecord> PostgresStore::find_api_key(const std::string& id) {
  Result r =
      impl_->run((std::string(kKeyColumns) + " WHERE key_id = $1").c_str(), Params().add_text(id));
  if (r.rows() == 0) return std::nullopt;
  return read_key_row(r, 0, impl_->location);
}

std::vector<ApiKeyRecord> PostgresStore::list_api_keys(std::optional<TenantId> tenant) {
  Params params;
  if (tenant)
    params.add(*tenant);
  else
    params.add_null_int();
  Result r = impl_->run(
      (std::string(kKeyColumns) + " WHERE ($1::BIGINT IS NULL OR tenant_id = $1) ORDER BY n")
          .c_str(),
      params);
  std::vector<ApiKeyRecord> out;
  for (int i = 0; i < r.rows(); ++i) out.push_back(read_key_row(r, i, impl_->location));
  return out;
}

bool PostgresStore::revoke_api_key(const std::string& id) {
  Result r = impl_->run("UPDATE api_keys SET revoked = 1 WHERE key_id = $1 AND revoked = 0",
                        Params().add_text(id));
  return r.changed() > 0;
}

SessionInfo PostgresStore::create_session(MapId map, const std::string& name,
                                          const std::string& sensor) {
  WriteScope scope(*impl_);
  require_map(*impl_, map);
  Result r =
      impl_->run("INSERT INTO sessions (map_id, name, sensor) VALUES ($1, $2, $3) RETURNING id",
                 Params().add(map).add_text(name).add_text(sensor));
  const SessionInfo info{r.integer(0, 0), map, name, sensor};
  bump_version(*impl_, map);
  scope.commit();
  return info;
}

SessionInfo PostgresStore::get_session(SessionId session) {
  Result r = impl_->run("SELECT id, map_id, name, sensor FROM sessions WHERE id = $1",
                        Params().add(session));
  if (r.rows() == 0) {
    throw InputError(impl_->location, "no session with id " + std::to_string(session));
  }
  return {r.integer(0, 0), r.integer(0, 1), r.text(0, 2), r.text(0, 3)};
}

std::vector<SessionInfo> PostgresStore::list_sessions(MapId map) {
  Result r =
      impl_->run("SELECT id, map_id, name, sensor FROM sessions WHERE map_id = $1 ORDER BY id",
                 Params().add(map));
  std::vector<SessionInfo> out;
  for (int i = 0; i < r.rows(); ++i) {
    out.push_back({r.integer(i, 0), r.integer(i, 1), r.text(i, 2), r.text(i, 3)});
  }
  return out;
}

void PostgresStore::delete_session(SessionId session) {
  WriteScope scope(*impl_);
  const MapId map = session_map(*impl_, session);
  // Keyframes, scans, edges and cells cascade from the session.
  impl_->run("DELETE FROM sessions WHERE id = $1", Params().add(session));
  bump_version(*impl_, map);
  scope.commit();
}

KeyframeId PostgresStore::add_keyframe(const Keyframe& keyframe) {
  check_keyframe(keyframe, impl_->location);
  const std::string cloud = encode_cloud_blob(keyframe.cloud);
  WriteScope scope(*impl_);
  const MapId map = session_map(*impl_, keyframe.session);
  Result r = impl_->run(
      "INSERT INTO keyframes (session_id, map_id, sequence, timestamp, pose, points, cloud,"
      " descriptors, gnss, tiled) VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, 0) RETURNING id",
      Params()
          .add(keyframe.session)
          .add(map)
          .add(keyframe.sequence)
          .add(keyframe.timestamp)
          .add_bytes(pose_blob(keyframe.pose))
          .add(static_cast<std::int64_t>(keyframe.cloud.size()))
          .add_bytes(cloud)
          .add_bytes(keyframe.descriptors)
          .add_bytes(gnss_blob(keyframe.gnss)));
  const KeyframeId id = r.integer(0, 0);
  bump_version(*impl_, map);
  scope.commit();
  return id;
}

Keyframe PostgresStore::get_keyframe(KeyframeId keyframe) {
  Result r = impl_->run(
      "SELECT session_id, sequence, timestamp, pose, cloud, descriptors, gnss"
      " FROM keyframes WHERE id = $1",
      Params().add(keyframe));
  if (r.rows() == 0) {
    throw InputError(impl_->location, "no keyframe with id " + std::to_string(keyframe));
  }
  const std::string source = impl_->location + ": keyframe " + std::to_string(keyframe);
  Keyframe k;
  k.id = keyframe;
  k.session = r.integer(0, 0);
  k.sequence = r.integer(0, 1);
  k.timestamp = r.real(0, 2);
  k.pose = blob_pose(r.bytes(0, 3), source);
  k.cloud = decode_cloud_blob(r.bytes(0, 4), source);
  k.descriptors = std::string(r.bytes(0, 5));
  k.gnss = blob_gnss(r.bytes(0, 6), source);
  return k;
}

std::vector<KeyframeMeta> PostgresStore::list_keyframes(MapId map, const KeyframeFilter& filter) {
  Params params;
  params.add(map);
  if (filter.session) {
    params.add(*filter.session);
  } else {
    params.add_null_int();
  }
  params.add(filter.time_min).add(filter.time_max);
  Result r = impl_->run(
      "SELECT id, session_id, sequence, timestamp, pose, points, tiled FROM keyframes"
      " WHERE map_id = $1 AND ($2::bigint IS NULL OR session_id = $2)"
      " AND timestamp >= $3 AND timestamp <= $4 ORDER BY id",
      params);
  std::vector<KeyframeMeta> out;
  for (int i = 0; i < r.rows(); ++i) {
    KeyframeMeta m;
    m.id = r.integer(i, 0);
    m.session = r.integer(i, 1);
    m.sequence = r.integer(i, 2);
    m.timestamp = r.real(i, 3);
    m.pose = blob_pose(r.bytes(i, 4), impl_->location + ": keyframe " + std::to_string(m.id));
    m.points = static_cast<std::uint64_t>(r.integer(i, 5));
    m.tiled = r.integer(i, 6) != 0;
    out.push_back(m);
  }
  return out;
}

void PostgresStore::update_poses(
    const std::vector<std::pair<KeyframeId, Eigen::Isometry3d>>& poses) {
  WriteScope scope(*impl_);
  std::set<MapId> maps;
  for (const auto& [id, pose] : poses) {
    check_pose(pose, impl_->location + ": keyframe " + std::to_string(id));
    maps.insert(keyframe_map(*impl_, id));
    impl_->run("UPDATE keyframes SET pose = $1, tiled = 0 WHERE id = $2",
               Params().add_bytes(pose_blob(pose)).add(id));
  }
  for (const MapId map : maps) bump_version(*impl_, map);
  scope.commit();
}

void PostgresStore::put_scans(SessionId session, const std::vector<ScanPose>& scans) {
  WriteScope scope(*impl_);
  const MapId map = session_map(*impl_, session);
  for (const ScanPose& scan : scans) {
    check_pose(scan.keyframe_T_scan, impl_->location + ": scan");
    if (keyframe_map(*impl_, scan.keyframe) != map) {
      throw InputError(impl_->location, "scan anchored to a keyframe of another map");
    }
    impl_->run(
        "INSERT INTO scans (session_id, sequence, timestamp, keyframe_id, pose)"
        " VALUES ($1, $2, $3, $4, $5) ON CONFLICT (session_id, sequence) DO UPDATE SET"
        " timestamp = excluded.timestamp, keyframe_id = excluded.keyframe_id,"
        " pose = excluded.pose",
        Params()
            .add(session)
            .add(scan.sequence)
            .add(scan.timestamp)
            .add(scan.keyframe)
            .add_bytes(pose_blob(scan.keyframe_T_scan)));
  }
  bump_version(*impl_, map);
  scope.commit();
}

std::vector<ScanPose> PostgresStore::list_scans(SessionId session) {
  Result r = impl_->run(
      "SELECT sequence, timestamp, keyframe_id, pose FROM scans WHERE session_id = $1"
      " ORDER BY sequence",
      Params().add(session));
  std::vector<ScanPose> out;
  for (int i = 0; i < r.rows(); ++i) {
    out.push_back({r.integer(i, 0), r.real(i, 1), r.integer(i, 2),
                   blob_pose(r.bytes(i, 3), impl_->location + ": scan")});
  }
  return out;
}

EdgeId PostgresStore::add_edge(const Edge& edge) {
  check_edge(edge, impl_->location);
  WriteScope scope(*impl_);
  const MapId map = keyframe_map(*impl_, edge.from);
  if (keyframe_map(*impl_, edge.to) != map) {
    throw InputError(impl_->location, "an edge must join keyframes of one map");
  }
  Result r = impl_->run(
      "INSERT INTO edges (map_id, from_kf, to_kf, kind, transform, information)"
      " VALUES ($1, $2, $3, $4, $5, $6) RETURNING id",
      Params()
          .add(map)
          .add(edge.from)
          .add(edge.to)
          .add(static_cast<std::int64_t>(edge.kind))
          .add_bytes(pose_blob(edge.from_T_to))
          .add_bytes(doubles_blob(edge.information.data(), 36)));
  const EdgeId id = r.integer(0, 0);
  bump_version(*impl_, map);
  scope.commit();
  return id;
}

std::vector<Edge> PostgresStore::list_edges(MapId map) {
  Result r = impl_->run(
      "SELECT id, from_kf, to_kf, kind, transform, information FROM edges WHERE map_id = $1"
      " ORDER BY id",
      Params().add(map));
  std::vector<Edge> out;
  for (int i = 0; i < r.rows(); ++i) {
    const std::string source = impl_->location + ": edge " + std::to_string(r.integer(i, 0));
    Edge e;
    e.id = r.integer(i, 0);
    e.from = r.integer(i, 1);
    e.to = r.integer(i, 2);
    const std::int64_t kind = r.integer(i, 3);
    if (kind != 0 && kind != 1) throw InputError(source, "corrupt store: unknown edge kind");
    e.kind = static_cast<EdgeKind>(kind);
    e.from_T_to = blob_pose(r.bytes(i, 4), source);
    const std::vector<double> info =
        blob_doubles(r.bytes(i, 5), 36, source, "an information matrix");
    std::memcpy(e.information.data(), info.data(), 36 * sizeof(double));
    out.push_back(e);
  }
  return out;
}

void PostgresStore::remove_edge(EdgeId edge) {
  WriteScope scope(*impl_);
  Result found = impl_->run("DELETE FROM edges WHERE id = $1 RETURNING map_id", Params().add(edge));
  if (found.rows() == 0) {
    throw InputError(impl_->location, "no edge with id " + std::to_string(edge));
  }
  bump_version(*impl_, found.integer(0, 0));
  scope.commit();
}

std::int64_t PostgresStore::put_tile(MapId map, const tiles::TileKey& key, std::string_view data,
                                     std::uint64_t points) {
  const std::int64_t packed = tiles::pack_tile_key(key);
  WriteScope scope(*impl_);
  const std::int64_t version = bump_version(*impl_, map);
  impl_->run(
      "INSERT INTO tiles (map_id, tile_key, version, points, data) VALUES ($1, $2, $3, $4, $5)"
      " ON CONFLICT (map_id, tile_key) DO UPDATE SET version = excluded.version,"
      " points = excluded.points, data = excluded.data",
      Params()
          .add(map)
          .add(packed)
          .add(version)
          .add(static_cast<std::int64_t>(points))
          .add_bytes(data));
  scope.commit();
  return version;
}

std::optional<TileRecord> PostgresStore::get_tile(MapId map, const tiles::TileKey& key) {
  Result r =
      impl_->run("SELECT version, points, data FROM tiles WHERE map_id = $1 AND tile_key = $2",
                 Params().add(map).add(tiles::pack_tile_key(key)));
  if (r.rows() == 0) return std::nullopt;
  TileRecord t;
  t.meta.key = key;
  t.meta.version = r.integer(0, 0);
  t.meta.points = static_cast<std::uint64_t>(r.integer(0, 1));
  t.data = std::string(r.bytes(0, 2));
  t.meta.bytes = t.data.size();
  return t;
}

std::vector<TileMeta> PostgresStore::list_tiles(MapId map) {
  Result r = impl_->run(
      "SELECT tile_key, version, points, octet_length(data)::bigint FROM tiles WHERE map_id = $1"
      " ORDER BY tile_key",
      Params().add(map));
  std::vector<TileMeta> out;
  for (int i = 0; i < r.rows(); ++i) {
    TileMeta m;
    m.key = tiles::unpack_tile_key(r.integer(i, 0), impl_->location);
    m.version = r.integer(i, 1);
    m.points = static_cast<std::uint64_t>(r.integer(i, 2));
    m.bytes = static_cast<std::uint64_t>(r.integer(i, 3));
    out.push_back(m);
  }
  return out;
}

void PostgresStore::remove_tile(MapId map, const tiles::TileKey& key) {
  WriteScope scope(*impl_);
  Result r = impl_->run("DELETE FROM tiles WHERE map_id = $1 AND tile_key = $2",
                        Params().add(map).add(tiles::pack_tile_key(key)));
  if (r.changed() > 0) bump_version(*impl_, map);
  scope.commit();
}

std::vector<KeyframeId> PostgresStore::untiled_keyframes(MapId map) {
  Result r = impl_->run("SELECT id FROM keyframes WHERE map_id = $1 AND tiled = 0 ORDER BY id",
                        Params().add(map));
  std::vector<KeyframeId> out;
  for (int i = 0; i < r.rows(); ++i) out.push_back(r.integer(i, 0));
  return out;
}

std::vector<tiles::CellKey> PostgresStore::keyframe_cells(KeyframeId keyframe) {
  Result r = impl_->run("SELECT cell FROM keyframe_cells WHERE keyframe_id = $1 ORDER BY cell",
                        Params().add(keyframe));
  std::vector<tiles::CellKey> out;
  for (int i = 0; i < r.rows(); ++i) {
    out.push_back(tiles::unpack_cell_key(r.integer(i, 0), impl_->location));
  }
  return out;
}

std::vector<KeyframeId> PostgresStore::cell_keyframes(MapId map, const tiles::CellKey& cell) {
  Result r = impl_->run(
      "SELECT keyframe_id FROM keyframe_cells WHERE map_id = $1 AND cell = $2 ORDER BY keyframe_id",
      Params().add(map).add(tiles::pack_cell_key(cell)));
  std::vector<KeyframeId> out;
  for (int i = 0; i < r.rows(); ++i) out.push_back(r.integer(i, 0));
  return out;
}

void PostgresStore::set_keyframe_cells(KeyframeId keyframe,
                                       const std::vector<tiles::CellKey>& cells) {
  WriteScope scope(*impl_);
  const MapId map = keyframe_map(*impl_, keyframe);
  impl_->run("DELETE FROM keyframe_cells WHERE keyframe_id = $1", Params().add(keyframe));
  for (const tiles::CellKey& cell : cells) {
    impl_->run(
        "INSERT INTO keyframe_cells (keyframe_id, map_id, cell) VALUES ($1, $2, $3)"
        " ON CONFLICT DO NOTHING",
        Params().add(keyframe).add(map).add(tiles::pack_cell_key(cell)));
  }
  impl_->run("UPDATE keyframes SET tiled = 1 WHERE id = $1", Params().add(keyframe));
  scope.commit();
}

}  // namespace waymark::store

namespace waymark::store {

// ---- MapOwnership ---------------------------------------------------------

namespace {

std::int64_t lock_id(MapId map, const std::string& location) {
  if (map <= 0 || map > std::numeric_limits<std::int32_t>::max()) {
    throw InputError(location, "map id " + std::to_string(map) + " is outside the lock key range");
  }
  return map;
}

// Records a takeover in an ownership table (map_ownership: map_id,
// session_ownership: session_id): the next token of that map or session and
// who took it, in the caller's transaction. Returns the token.
std::int64_t record_takeover(Connection& db, const std::string& table, const std::string& id_column,
                             std::int64_t id, const std::string& owner) {
  const std::string sql = "INSERT INTO " + table + " (" + id_column +
                          ", token, owner, taken_at) SELECT $1, COALESCE(max(token), 0) + 1, $2,"
                          " EXTRACT(EPOCH FROM clock_timestamp())::DOUBLE PRECISION FROM " +
                          table + " WHERE " + id_column + " = $1 RETURNING token";
  return db.run(sql.c_str(), Params().add(id).add_text(owner)).integer(0, 0);
}

}  // namespace

bool PostgresStore::try_own(MapId map, const std::string& owner, double timeout_s) {
  const std::int64_t key = lock_id(map, impl_->location);
  if (impl_->owned_map == map) return owns(map);
  if (impl_->owned_map) {
    throw std::logic_error("a store connection owns one map at most");
  }
  Result got = impl_->run("SELECT pg_try_advisory_lock($1::INT, $2::INT)::INT::BIGINT",
                          Params().add(kOwnershipLockSpace).add(key));
  if (got.integer(0, 0) == 0) return false;
  // A paused or vanished owner must not keep the map: the database cuts
  // this connection when it idles past the timeout (the owner's worker
  // touches it more often), and the lock goes with it.
  const std::string ms = std::to_string(static_cast<long>(timeout_s * 1000.0));
  impl_->exec("SET idle_session_timeout = " + ms);
  impl_->exec("SET idle_in_transaction_session_timeout = " + ms);
  WriteScope scope(*impl_);
  const std::int64_t token = record_takeover(*impl_, "map_ownership", "map_id", map, owner);
  scope.commit();
  impl_->owned_map = map;
  impl_->owned_token = token;
  impl_->start_keep_alive(timeout_s);
  return true;
}

bool PostgresStore::owns(MapId map) {
  if (impl_->owned_map != map) return false;
  try {
    Result r = impl_->run(
        "SELECT count(*)::BIGINT FROM pg_locks WHERE locktype = 'advisory' AND granted"
        " AND pid = pg_backend_pid() AND classid = $1::oid AND objid = $2::oid AND objsubid = 2"
        " AND $3 = (SELECT max(token) FROM map_ownership WHERE map_id = $2)",
        Params().add(kOwnershipLockSpace).add(map).add(impl_->owned_token));
    if (r.integer(0, 0) > 0) return true;
  } catch (const InputError&) {
    // the connection is gone: so is the lock
  }
  impl_->owned_map.reset();
  impl_->owned_token = 0;
  return false;
}

std::int64_t PostgresStore::token(MapId map) {
  return impl_->owned_map == map ? impl_->owned_token : 0;
}

std::vector<KeyframeId> PostgresStore::unworked_keyframes(MapId map) {
  Result r = impl_->run("SELECT id FROM keyframes WHERE map_id = $1 AND worked = 0 ORDER BY id",
                        Params().add(map));
  std::vector<KeyframeId> ids;
  ids.reserve(static_cast<std::size_t>(r.rows()));
  for (int i = 0; i < r.rows(); ++i) ids.push_back(r.integer(i, 0));
  return ids;
}

bool PostgresStore::worked(KeyframeId keyframe) {
  Result r = impl_->run("SELECT worked FROM keyframes WHERE id = $1", Params().add(keyframe));
  return r.rows() == 0 || r.integer(0, 0) != 0;  // a deleted keyframe has nothing left to do
}

void PostgresStore::mark_worked(KeyframeId keyframe) {
  WriteScope scope(*impl_);
  impl_->run("UPDATE keyframes SET worked = 1 WHERE id = $1", Params().add(keyframe));
  scope.commit();
}

std::int64_t PostgresStore::own_session(SessionId session, const std::string& owner,
                                        double timeout_s) {
  if (impl_->owned_session && impl_->owned_session != session) {
    throw std::logic_error("a store connection writes one session at most");
  }
  // Taking it again: the takeover's own commit is not fenced by the token
  // it replaces.
  impl_->owned_session.reset();
  // A writer stopped inside a transaction holds the session's rows (and the
  // map's version row); the database ends that transaction after the
  // timeout, so a takeover waits that long at most.
  if (timeout_s > 0.0) {
    impl_->settings.push_back("SET idle_in_transaction_session_timeout = " +
                              std::to_string(static_cast<long>(timeout_s * 1000.0)));
    impl_->exec(impl_->settings.back());
  }
  WriteScope scope(*impl_);
  Result row =
      impl_->run("SELECT id FROM sessions WHERE id = $1 FOR UPDATE", Params().add(session));
  if (row.rows() == 0) {
    throw InputError(impl_->location, "no session with id " + std::to_string(session));
  }
  impl_->run("UPDATE session_ownership SET newest = 0 WHERE session_id = $1 AND newest = 1",
             Params().add(session));
  const std::int64_t token =
      record_takeover(*impl_, "session_ownership", "session_id", session, owner);
  scope.commit();
  impl_->owned_session = session;
  impl_->session_token = token;
  return token;
}

std::optional<Edge> PostgresStore::odometry_edge_to(KeyframeId keyframe) {
  Result r = impl_->run(
      "SELECT id, from_kf, to_kf, transform, information FROM edges WHERE to_kf = $1"
      " AND kind = $2 ORDER BY id LIMIT 1",
      Params().add(keyframe).add(static_cast<std::int64_t>(EdgeKind::kOdometry)));
  if (r.rows() == 0) return std::nullopt;
  const std::string source = impl_->location + ": edge " + std::to_string(r.integer(0, 0));
  Edge e;
  e.id = r.integer(0, 0);
  e.from = r.integer(0, 1);
  e.to = r.integer(0, 2);
  e.kind = EdgeKind::kOdometry;
  e.from_T_to = blob_pose(r.bytes(0, 3), source);
  const std::vector<double> info = blob_doubles(r.bytes(0, 4), 36, source, "an information matrix");
  std::memcpy(e.information.data(), info.data(), 36 * sizeof(double));
  return e;
}

void PostgresStore::notify(const std::string& payload) {
  impl_->run("SELECT pg_notify($1, $2)",
             Params().add_text(kEventChannel).add_text(process_origin() + " " + payload));
}

// ---- PostgresListener -----------------------------------------------------

struct PostgresListener::Impl : Connection {
  std::string uri;

  void connect() {
    if (db != nullptr) PQfinish(db);
    db = PQconnectdb(uri.c_str());
    if (db == nullptr || PQstatus(db) != CONNECTION_OK) fail("cannot connect to the store");
    PQsetNoticeProcessor(
        db, [](void*, const char*) {}, nullptr);
    // Named, so that an operator (or a test) can tell each replica's
    // listening connection in pg_stat_activity.
    exec("SET application_name = 'waymark-listener/" + std::to_string(getpid()) + "'");
    exec(std::string("LISTEN ") + kEventChannel);
  }
};

PostgresListener::PostgresListener(const std::string& uri) : impl_(std::make_unique<Impl>()) {
  impl_->uri = uri;
  impl_->location = redacted(uri);
  impl_->connect();
}

PostgresListener::~PostgresListener() = default;

map::StoreListener::Batch PostgresListener::wait(double seconds) {
  Batch batch;
  if (PQstatus(impl_->db) != CONNECTION_OK) {
    try {
      impl_->connect();
      batch.reconnected = true;
    } catch (const InputError&) {
      // the database is away: the caller polls the store when it is back
      std::this_thread::sleep_for(std::chrono::duration<double>(seconds));
      return batch;
    }
  }
  pollfd fd{PQsocket(impl_->db), POLLIN, 0};
  const int ready = ::poll(&fd, 1, static_cast<int>(seconds * 1000.0));
  if (ready > 0 && PQconsumeInput(impl_->db) == 0) return batch;  // reconnects on the next call
  const std::string& self = process_origin();
  while (PGnotify* n = PQnotifies(impl_->db)) {
    const std::string_view text(n->extra);
    if (text.size() > self.size() && text.substr(0, self.size()) == self &&
        text[self.size()] == ' ') {
      PQfreemem(n);
      continue;  // this process's own
    }
    const std::size_t space = text.find(' ');
    if (space != std::string_view::npos) batch.payloads.emplace_back(text.substr(space + 1));
    PQfreemem(n);
  }
  return batch;
}

}  // namespace waymark::store
