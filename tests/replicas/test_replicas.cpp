// Two waymarkd replicas on one real (throwaway) PostgreSQL, as child
// processes on 127.0.0.1:
//   - failover: the map's owner is killed (SIGKILL) while sessions stream to
//     both; the other replica takes the map within the bound, the clients
//     (`waymark stream --server a,b`) go on there, and the map ends with every
//     scan exactly once, every keyframe's map-level work done, loops between
//     the sessions, tiles, and an export;
//   - a paused owner (SIGSTOP) loses the map after its timeout and, resumed
//     (SIGCONT), writes no map-level result;
//   - WatchMap on one replica shows the keyframes and tiles of a session
//     streamed to the other.
// The takeover times are printed (and recorded as test properties).
#include <fcntl.h>
#include <gtest/gtest.h>
#include <libpq-fe.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <fstream>
#include <functional>
#include <future>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "postgres_server.hpp"
#include "server_test_support.hpp"
#include "test_support.hpp"
#include "tiles/tile_key.hpp"

namespace waymark::test {
namespace {

using nlohmann::json;

constexpr double kPollSeconds = 0.5;
constexpr double kTimeoutSeconds = 3.0;

double wall_clock_s() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// The first column of a query's rows, as text.
std::vector<std::string> query(const std::string& uri, const std::string& sql) {
  PGconn* db = PQconnectdb(uri.c_str());
  if (PQstatus(db) != CONNECTION_OK) {
    const std::string why = PQerrorMessage(db);
    PQfinish(db);
    throw std::runtime_error("cannot connect: " + why);
  }
  PGresult* r = PQexec(db, sql.c_str());
  if (PQresultStatus(r) != PGRES_TUPLES_OK) {
    const std::string why = PQresultErrorMessage(r);
    PQclear(r);
    PQfinish(db);
    throw std::runtime_error(sql + ": " + why);
  }
  std::vector<std::string> rows;
  for (int i = 0; i < PQntuples(r); ++i) rows.emplace_back(PQgetvalue(r, i, 0));
  PQclear(r);
  PQfinish(db);
  return rows;
}

long count(const std::string& uri, const std::string& sql) {
  const std::vector<std::string> rows = query(uri, sql);
  return rows.empty() ? 0 : std::stol(rows[0]);
}

// Polls `done` every 50 ms until it holds or `seconds` pass.
bool wait_for(double seconds, const std::function<bool()>& done) {
  const auto give_up = std::chrono::steady_clock::now() +
                       std::chrono::milliseconds(static_cast<long>(seconds * 1000.0));
  while (std::chrono::steady_clock::now() < give_up) {
    if (done()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return done();
}

std::string slurp(const std::string& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

// One takeover of the map, as its ownership row says.
struct Ownership {
  std::string owner;
  long token = 0;
  double taken_at = 0.0;  // the database's wall clock
  long writes = 0;        // fenced commits under this token
};

std::vector<Ownership> ownership_of(const std::string& uri, const std::string& map) {
  std::vector<Ownership> rows;
  for (const std::string& row :
       query(uri,
             "SELECT owner || ' ' || token || ' ' || taken_at || ' ' || writes FROM"
             " map_ownership WHERE map_id = (SELECT id FROM maps WHERE name = '" +
                 map + "') ORDER BY token")) {
    std::istringstream in(row);
    Ownership o;
    in >> o.owner >> o.token >> o.taken_at >> o.writes;
    rows.push_back(o);
  }
  return rows;
}

// One writer of a session, as its session_ownership row says.
struct SessionWriter {
  std::string owner;
  long token = 0;
  double taken_at = 0.0;
  long writes = 0;  // fenced commits of the session's scans and keyframes
  bool newest = false;
};

std::vector<SessionWriter> writers_of(const std::string& uri, const std::string& session) {
  std::vector<SessionWriter> rows;
  for (const std::string& row :
       query(uri,
             "SELECT owner || ' ' || token || ' ' || taken_at || ' ' || writes || ' ' || newest"
             " FROM session_ownership WHERE session_id = (SELECT id FROM sessions WHERE name = '" +
                 session + "') ORDER BY token")) {
    std::istringstream in(row);
    SessionWriter w;
    int newest = 0;
    in >> w.owner >> w.token >> w.taken_at >> w.writes >> newest;
    w.newest = newest != 0;
    rows.push_back(w);
  }
  return rows;
}

std::string newest_writer(const std::string& uri, const std::string& session) {
  for (const SessionWriter& w : writers_of(uri, session))
    if (w.newest) return w.owner;
  return "";
}

long writes_by(const std::string& uri, const std::string& session, const std::string& owner) {
  long n = 0;
  for (const SessionWriter& w : writers_of(uri, session))
    if (w.owner == owner) n += w.writes;
  return n;
}

// A waymarkd replica: a child process whose log (stderr) goes to a file.
class Replica {
 public:
  Replica(const std::string& store_uri, const std::string& name, const std::string& log)
      : name_(name), log_(log) {
    int out[2];
    if (pipe(out) != 0) throw std::runtime_error("pipe failed");
    const std::string poll = std::to_string(kPollSeconds);
    const std::string timeout = std::to_string(kTimeoutSeconds);
    pid_ = fork();
    if (pid_ == 0) {
      dup2(out[1], STDOUT_FILENO);
      const int err = open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
      if (err >= 0) dup2(err, STDERR_FILENO);
      close(out[0]);
      close(out[1]);
      execl(WAYMARKD_PATH, WAYMARKD_PATH, "--grpc", "127.0.0.1:0", "--store", store_uri.c_str(),
            "--drain-seconds", "3", "--replica-name", name.c_str(), "--ownership-poll-s",
            poll.c_str(), "--ownership-timeout-s", timeout.c_str(), static_cast<char*>(nullptr));
      _exit(127);
    }
    close(out[1]);
    std::string text;
    char c = 0;
    while (read(out[0], &c, 1) == 1 && c != '\n') text += c;
    close(out[0]);
    if (text.rfind("port ", 0) != 0) {
      throw std::runtime_error("waymarkd " + name + " did not start: " + slurp(log));
    }
    port_ = std::stoi(text.substr(5));
  }
  ~Replica() {
    if (pid_ > 0) {
      kill(pid_, SIGCONT);
      kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
  }
  Replica(const Replica&) = delete;
  Replica& operator=(const Replica&) = delete;

  const std::string& name() const { return name_; }
  std::string address() const { return "127.0.0.1:" + std::to_string(port_); }
  std::string log() const { return slurp(log_); }
  void signal(int sig) const { kill(pid_, sig); }
  pid_t pid() const { return pid_; }
  void kill_now() {
    kill(pid_, SIGKILL);
    waitpid(pid_, nullptr, 0);
    pid_ = -1;
  }

 private:
  std::string name_;
  std::string log_;
  pid_t pid_ = -1;
  int port_ = 0;
};

class Replicas : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { drive_ = new SimulatedDrive(40); }
  static void TearDownTestSuite() {
    delete drive_;
    drive_ = nullptr;
  }

  void SetUp() override {
    const std::string test = ::testing::UnitTest::GetInstance()->current_test_info()->name();
    uri_ = postgres_database("wm_replicas_" + std::to_string(getpid()) + "_" +
                             std::to_string(std::hash<std::string>{}(test) % 100000));
    keys_ = make_keys(uri_);
    std::cout << "store: " << uri_ << "\n";
  }

  // `waymark stream` of the drive as session `session`, on its own thread.
  std::future<CommandResult> stream(const std::string& session, const std::string& servers,
                                    const std::string& extra = "") const {
    const std::string args = "stream --server " + servers + " --key " + keys_.acme_ingest +
                             " --map site --session " + session + " --rate 5 " + extra +
                             " --json '" + drive_->folder() + "'";
    return std::async(std::launch::async, [args] { return run_cli(args); });
  }

  long scans_of(const std::string& session) const {
    return count(uri_,
                 "SELECT count(*) FROM scans WHERE session_id = (SELECT id FROM sessions"
                 " WHERE name = '" +
                     session + "')");
  }

  // Waits until every keyframe's map-level work is committed and tiled.
  bool map_work_done(double seconds) const {
    return wait_for(seconds, [&] {
      return count(uri_, "SELECT count(*) FROM keyframes WHERE worked = 0 OR tiled = 0") == 0;
    });
  }

  static inline SimulatedDrive* drive_ = nullptr;
  TempDir dir_;
  std::string uri_;
  Keys keys_;
};

TEST_F(Replicas, OwnerKilledMidStreamMapMovesAndEveryAckedScanIsKeptOnce) {
  Replica a(uri_, "a", dir_.file("a.log"));
  Replica b(uri_, "b", dir_.file("b.log"));
  auto first = stream("one", a.address() + "," + b.address());
  auto second = stream("two", b.address() + "," + a.address());
  const long n = static_cast<long>(drive_->sequence().size());

  ASSERT_TRUE(wait_for(60, [&] { return !ownership_of(uri_, "site").empty(); }));
  ASSERT_TRUE(wait_for(60, [&] { return scans_of("one") + scans_of("two") >= 16; }));
  const Ownership before = ownership_of(uri_, "site").back();
  Replica& owner = before.owner == "a" ? a : b;
  Replica& survivor = before.owner == "a" ? b : a;
  const double killed_at = wall_clock_s();
  owner.kill_now();

  ASSERT_TRUE(wait_for(30, [&] { return ownership_of(uri_, "site").back().token > before.token; }))
      << survivor.log();
  const Ownership after = ownership_of(uri_, "site").back();
  EXPECT_EQ(after.owner, survivor.name());
  const double takeover_s = after.taken_at - killed_at;
  std::cout << "takeover after SIGKILL: " << takeover_s << " s (poll " << kPollSeconds << " s)\n";
  RecordProperty("takeover_after_kill_ms", static_cast<int>(takeover_s * 1000.0));
  EXPECT_LT(takeover_s, kPollSeconds + 1.5);

  // Both clients finish, the killed replica's one on the survivor.
  const CommandResult r1 = first.get();
  const CommandResult r2 = second.get();
  ASSERT_EQ(r1.exit_code, 0) << r1.err << survivor.log();
  ASSERT_EQ(r2.exit_code, 0) << r2.err << survivor.log();
  const json j1 = json::parse(r1.out), j2 = json::parse(r2.out);
  const json& moved = before.owner == "a" ? j1 : j2;
  EXPECT_GE(moved["failovers"].get<int>(), 1) << moved.dump();
  EXPECT_EQ(moved["server"], survivor.address());
  for (const json* j : {&j1, &j2}) {
    EXPECT_EQ((*j)["acked"].get<long>(), n) << j->dump();
    EXPECT_EQ((*j)["durable"].get<long>(), n) << j->dump();
  }

  // Every scan once: n rows per session, n distinct sequences 0..n-1, and n
  // distinct timestamps (a scan stored twice under two numbers would repeat
  // its time).
  for (const std::string session : {"one", "two"}) {
    const std::string of =
        " FROM scans WHERE session_id = (SELECT id FROM sessions WHERE name = '" + session + "')";
    EXPECT_EQ(count(uri_, "SELECT count(*)" + of), n) << session;
    EXPECT_EQ(count(uri_, "SELECT count(DISTINCT sequence)" + of), n) << session;
    EXPECT_EQ(count(uri_, "SELECT max(sequence)" + of), n - 1) << session;
    EXPECT_EQ(count(uri_, "SELECT count(DISTINCT timestamp)" + of), n) << session;
  }
  ASSERT_TRUE(map_work_done(90)) << survivor.log();
  // The two drives cover the same streets: loops join them.
  EXPECT_GE(count(uri_,
                  "SELECT count(*) FROM edges e JOIN keyframes f ON f.id = e.from_kf JOIN"
                  " keyframes t ON t.id = e.to_kf WHERE e.kind = 1 AND"
                  " f.session_id <> t.session_id"),
            1);
  EXPECT_GT(count(uri_, "SELECT count(*) FROM tiles"), 0);
  // The survivor's ownership rows are the only ones after the kill.
  for (const Ownership& o : ownership_of(uri_, "site")) {
    if (o.token > before.token) {
      EXPECT_EQ(o.owner, survivor.name());
    }
  }

  const std::string las = dir_.file("site.las");
  const CommandResult exported =
      run_cli("export --server " + survivor.address() + " --key " + keys_.acme_read +
              " --map site --format las --out '" + las + "' --json");
  ASSERT_EQ(exported.exit_code, 0) << exported.err;
  EXPECT_GT(json::parse(exported.out)["points"].get<long>(), 1000);
}

TEST_F(Replicas, PausedOwnerLosesTheMapAndWritesNothingAfterItResumes) {
  Replica a(uri_, "a", dir_.file("a.log"));
  auto first = stream("one", a.address());
  ASSERT_TRUE(wait_for(60, [&] { return !ownership_of(uri_, "site").empty(); }));
  ASSERT_EQ(ownership_of(uri_, "site").back().owner, "a");
  Replica b(uri_, "b", dir_.file("b.log"));
  ASSERT_TRUE(wait_for(60, [&] { return scans_of("one") >= 12; }));

  a.signal(SIGSTOP);
  const double paused_at = wall_clock_s();
  ASSERT_TRUE(wait_for(30, [&] { return ownership_of(uri_, "site").back().owner == "b"; }))
      << b.log();
  const std::vector<Ownership> at_takeover = ownership_of(uri_, "site");
  const double takeover_s = at_takeover.back().taken_at - paused_at;
  std::cout << "takeover after SIGSTOP: " << takeover_s << " s (timeout " << kTimeoutSeconds
            << " s, poll " << kPollSeconds << " s)\n";
  RecordProperty("takeover_after_pause_ms", static_cast<int>(takeover_s * 1000.0));
  EXPECT_GE(takeover_s, kTimeoutSeconds - 0.2);  // not before the owner idled out
  EXPECT_LT(takeover_s, kTimeoutSeconds + kPollSeconds + 1.5);

  // The new owner works while the old one is stopped: a session of its own.
  auto second = stream("two", b.address(), "--max-scans 20");
  std::this_thread::sleep_for(std::chrono::seconds(2));
  a.signal(SIGCONT);
  const CommandResult r1 = first.get();
  const CommandResult r2 = second.get();
  ASSERT_EQ(r1.exit_code, 0) << r1.err;
  ASSERT_EQ(r2.exit_code, 0) << r2.err;
  ASSERT_TRUE(map_work_done(90)) << b.log();

  // After the takeover, the old owner's token has no further write, no newer
  // token is its, and it says it lost the map.
  const std::vector<Ownership> final_rows = ownership_of(uri_, "site");
  ASSERT_GE(final_rows.size(), 2u);
  EXPECT_EQ(final_rows[0].owner, "a");
  EXPECT_EQ(final_rows[0].writes, at_takeover[0].writes);
  for (std::size_t i = 1; i < final_rows.size(); ++i) {
    EXPECT_EQ(final_rows[i].owner, "b");
  }
  EXPECT_GT(final_rows.back().writes, at_takeover.back().writes);  // b did the work
  EXPECT_NE(a.log().find("ownership lost"), std::string::npos) << a.log();
  // Every scan of the paused replica's session is there once.
  const long n = static_cast<long>(drive_->sequence().size());
  EXPECT_EQ(scans_of("one"), n);
  EXPECT_EQ(count(uri_,
                  "SELECT count(DISTINCT timestamp) FROM scans WHERE session_id = (SELECT id"
                  " FROM sessions WHERE name = 'one')"),
            n);
}

TEST_F(Replicas, WatchMapOnOneReplicaSeesTheOthersSessions) {
  Replica a(uri_, "a", dir_.file("a.log"));
  Replica b(uri_, "b", dir_.file("b.log"));
  // The map exists before the watch starts (a first short session on a,
  // which takes the map).
  ASSERT_EQ(stream("zero", a.address(), "--max-scans 2").get().exit_code, 0);
  // `waymark watch` on b until the map's work is done (then interrupted).
  const std::string events = dir_.file("watch.jsonl");
  const pid_t watcher = fork();
  if (watcher == 0) {
    const int out = open(events.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
    dup2(out, STDOUT_FILENO);
    execl(WAYMARK_CLI_PATH, WAYMARK_CLI_PATH, "watch", "--server", b.address().c_str(), "--key",
          keys_.acme_read.c_str(), "--map", "site", "--keyframes", static_cast<char*>(nullptr));
    _exit(127);
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(800));
  const CommandResult streamed = stream("one", a.address(), "--max-scans 30").get();
  ASSERT_EQ(streamed.exit_code, 0) << streamed.err;
  ASSERT_TRUE(map_work_done(60));
  std::this_thread::sleep_for(std::chrono::milliseconds(800));  // the last notifications
  kill(watcher, SIGINT);
  waitpid(watcher, nullptr, 0);

  const std::vector<std::string> sessions =
      query(uri_, "SELECT id FROM sessions WHERE name = 'one'");
  ASSERT_EQ(sessions.size(), 1u);
  const long keyframes_stored =
      count(uri_, "SELECT count(*) FROM keyframes WHERE session_id = " + sessions[0]);
  int keyframes = 0, tile_events = 0, pose_events = 0;
  std::istringstream lines(slurp(events));
  for (std::string line; std::getline(lines, line);) {
    const json event = json::parse(line);
    if (event.contains("keyframe") &&
        std::to_string(event["keyframe"]["session_id"].get<long>()) == sessions[0]) {
      ++keyframes;
    }
    if (!event["changed_tiles"].empty()) ++tile_events;
    if (!event["poses_updated"].empty()) ++pose_events;
  }
  // All of it happened on a (its session, and its map work: it owns the
  // map); b's watcher saw every keyframe, and the poses and tiles.
  EXPECT_EQ(keyframes, keyframes_stored) << slurp(events);
  EXPECT_GE(pose_events, 1) << slurp(events);
  EXPECT_GE(tile_events, 1) << slurp(events);
  EXPECT_EQ(ownership_of(uri_, "site").back().owner, "a");
}

// A replica paused (SIGSTOP) while it serves two sessions: the client of
// one fails over (`--server a,b`, its stall bound ends the silent call) and
// resumes it on b; the other's session is resumed on b by a second client
// while the first still waits on the paused replica. Resumed (SIGCONT), the
// paused replica writes neither session again: its commits are fenced, the
// waiting client's stream ends ABORTED "session moved to another replica",
// and every acknowledged scan is stored once.
TEST_F(Replicas, PausedSessionServerIsFencedAfterItsClientsMoveAndEveryAckedScanIsKeptOnce) {
  Replica a(uri_, "a", dir_.file("a.log"));
  Replica b(uri_, "b", dir_.file("b.log"));
  const long n = static_cast<long>(drive_->sequence().size());
  auto moving = stream("one", a.address() + "," + b.address(), "--stall-s 5");
  auto staying = stream("two", a.address());
  ASSERT_TRUE(wait_for(90, [&] { return scans_of("one") >= 8 && scans_of("two") >= 8; }))
      << a.log();
  ASSERT_EQ(newest_writer(uri_, "one"), "a");
  ASSERT_EQ(newest_writer(uri_, "two"), "a");

  a.signal(SIGSTOP);
  const double paused_at = wall_clock_s();
  ASSERT_TRUE(wait_for(60, [&] { return newest_writer(uri_, "one") == "b"; })) << b.log();
  const double takeover_s = writers_of(uri_, "one").back().taken_at - paused_at;
  std::cout << "session takeover after SIGSTOP: " << takeover_s << " s (client stall bound 5 s)\n";
  RecordProperty("session_takeover_after_pause_ms", static_cast<int>(takeover_s * 1000.0));
  const long a_writes_one = writes_by(uri_, "one", "a");

  // The second session moves while its client still waits on a.
  const CommandResult resumed = stream("two", b.address(), "--max-scans 6").get();
  ASSERT_EQ(resumed.exit_code, 0) << resumed.err << b.log();
  ASSERT_EQ(newest_writer(uri_, "two"), "b");
  const long a_writes_two = writes_by(uri_, "two", "a");
  const long two_rows_before_resume = scans_of("two");

  a.signal(SIGCONT);
  const CommandResult r1 = moving.get();
  ASSERT_EQ(r1.exit_code, 0) << r1.err << b.log();
  const json j1 = json::parse(r1.out);
  EXPECT_GE(j1["failovers"].get<int>(), 1) << j1.dump();
  EXPECT_EQ(j1["server"], b.address());
  EXPECT_EQ(j1["acked"].get<long>(), n) << j1.dump();
  EXPECT_EQ(j1["durable"].get<long>(), n) << j1.dump();

  // The client left waiting on a hears why its stream ended.
  const CommandResult r2 = staying.get();
  EXPECT_NE(r2.exit_code, 0) << r2.out;
  EXPECT_NE(r2.err.find("session moved to another replica"), std::string::npos) << r2.err;
  EXPECT_TRUE(wait_for(30, [&] {
    return a.log().find("ABORTED: session moved to another replica") != std::string::npos;
  })) << a.log();

  // After each takeover, a committed nothing of the session: its tokens'
  // fenced-write counts stand still, and no row of the session came later.
  EXPECT_EQ(writes_by(uri_, "one", "a"), a_writes_one);
  EXPECT_EQ(writes_by(uri_, "two", "a"), a_writes_two);
  EXPECT_EQ(scans_of("two"), two_rows_before_resume);
  for (const std::string session : {"one", "two"}) {
    const std::string of =
        " FROM scans WHERE session_id = (SELECT id FROM sessions WHERE name = '" + session + "')";
    const long rows = count(uri_, "SELECT count(*)" + of);
    EXPECT_EQ(count(uri_, "SELECT count(DISTINCT sequence)" + of), rows) << session;
    EXPECT_EQ(count(uri_, "SELECT max(sequence)" + of), rows - 1) << session;
    EXPECT_EQ(count(uri_, "SELECT count(DISTINCT timestamp)" + of), rows) << session;
    const std::string keyframes =
        " FROM keyframes WHERE session_id = (SELECT id FROM sessions WHERE name = '" + session +
        "')";
    EXPECT_EQ(count(uri_, "SELECT count(DISTINCT sequence)" + keyframes),
              count(uri_, "SELECT count(*)" + keyframes))
        << session << ": a keyframe stored twice";
  }
  EXPECT_EQ(scans_of("one"), n);
}

// A replica's LISTEN connection is cut (pg_terminate_backend) while the
// replica is stopped, and the other replica streams and works the map
// meanwhile: the notifications are lost. Resumed, the replica reconnects
// and replays from the store, so its WatchMap client still gets every tile
// version and every pose the map now holds, within a bounded wait.
TEST_F(Replicas, WatchMapCatchesUpAfterItsListenerReconnects) {
  Replica a(uri_, "a", dir_.file("a.log"));
  Replica b(uri_, "b", dir_.file("b.log"));
  ASSERT_EQ(stream("zero", a.address(), "--max-scans 2").get().exit_code, 0);
  ASSERT_TRUE(wait_for(60, [&] { return !ownership_of(uri_, "site").empty(); }));
  const bool a_owns = ownership_of(uri_, "site").back().owner == "a";
  Replica& worker = a_owns ? a : b;
  Replica& watched = a_owns ? b : a;

  const std::string events = dir_.file("watch.jsonl");
  const pid_t watcher = fork();
  if (watcher == 0) {
    const int out = open(events.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
    dup2(out, STDOUT_FILENO);
    execl(WAYMARK_CLI_PATH, WAYMARK_CLI_PATH, "watch", "--server", watched.address().c_str(),
          "--key", keys_.acme_read.c_str(), "--map", "site", static_cast<char*>(nullptr));
    _exit(127);
  }
  // The watch is live once it has relayed an event of a short session.
  auto warm = stream("warm", worker.address(), "--max-scans 4");
  const bool live = wait_for(90, [&] { return !slurp(events).empty(); });
  ASSERT_EQ(warm.get().exit_code, 0);
  ASSERT_TRUE(map_work_done(60));
  ASSERT_TRUE(live) << watched.log();

  watched.signal(SIGSTOP);
  const std::string listener = "waymark-listener/" + std::to_string(watched.pid());
  // (In the select list, so that only the rows the filter keeps are cut.)
  EXPECT_EQ(query(uri_,
                  "SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE"
                  " application_name = '" +
                      listener + "'"),
            std::vector<std::string>{"t"});
  const CommandResult streamed = stream("one", worker.address(), "--max-scans 20").get();
  ASSERT_EQ(streamed.exit_code, 0) << streamed.err;
  ASSERT_TRUE(map_work_done(90)) << worker.log();
  const std::size_t heard_before = slurp(events).size();

  // What the map holds now, none of it heard by the stopped replica.
  std::set<std::string> tiles_wanted;
  for (const std::string& row : query(uri_, "SELECT tile_key || ' ' || version FROM tiles")) {
    std::istringstream in(row);
    long long packed = 0, version = 0;
    in >> packed >> version;
    const tiles::TileKey key = tiles::unpack_tile_key(packed, "test");
    tiles_wanted.insert(std::to_string(key.cell.x) + "," + std::to_string(key.cell.y) + "," +
                        std::to_string(key.cell.z) + "," + std::to_string(key.level) + "@" +
                        std::to_string(version));
  }
  std::set<long> poses_wanted;
  for (const std::string& id : query(uri_, "SELECT id FROM keyframes"))
    poses_wanted.insert(std::stol(id));
  ASSERT_FALSE(tiles_wanted.empty());

  const double resumed_at = wall_clock_s();
  watched.signal(SIGCONT);
  std::set<std::string> tiles_heard;
  std::set<long> poses_heard;
  const auto caught_up = [&] {
    tiles_heard.clear();
    poses_heard.clear();
    std::istringstream lines(slurp(events).substr(heard_before));
    for (std::string line; std::getline(lines, line);) {
      if (line.empty() || line.back() != '}') continue;  // a line still being written
      const json event = json::parse(line);
      for (const json& t : event["changed_tiles"]) {
        tiles_heard.insert(
            std::to_string(t["x"].get<long>()) + "," + std::to_string(t["y"].get<long>()) + "," +
            std::to_string(t["z"].get<long>()) + "," + std::to_string(t["level"].get<long>()) +
            "@" + std::to_string(t["version"].get<long>()));
      }
      for (const json& id : event["poses_updated"]) poses_heard.insert(id.get<long>());
    }
    for (const std::string& t : tiles_wanted)
      if (tiles_heard.count(t) == 0) return false;
    for (const long id : poses_wanted)
      if (poses_heard.count(id) == 0) return false;
    return true;
  };
  const bool converged = wait_for(30, caught_up);
  std::cout << "watch caught up " << wall_clock_s() - resumed_at << " s after the resume\n";
  kill(watcher, SIGINT);
  waitpid(watcher, nullptr, 0);
  EXPECT_TRUE(converged) << "heard " << tiles_heard.size() << " of " << tiles_wanted.size()
                         << " tile versions, " << poses_heard.size() << " of "
                         << poses_wanted.size() << " poses\n"
                         << watched.log();
}

}  // namespace
}  // namespace waymark::test
