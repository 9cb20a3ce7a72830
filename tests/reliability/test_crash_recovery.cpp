// The crash-recovery matrix: waymarkd on a SQLite store in a temporary
// folder, killed with SIGKILL at more than 20 different points of its work
// (while streaming, uploading, optimising and tiling after a stream, exporting,
// starting), restarted on the same store after every kill. After each restart:
// the store opens, every scan the client was told is durable is there exactly
// once, the map exports, and the session resumes right after its last durable
// scan. Then the same promises with the disk full (a small tmpfs) and with the
// store read-only: a precise error, nothing acknowledged that is not kept.
//
// The counts (kills survived, scans lost) go to stdout and to the file named
// by WAYMARK_RELIABILITY_SUMMARY, which scripts/test.sh prints.
#include <gtest/gtest.h>
#include <pwd.h>
#include <signal.h>
#include <sys/mount.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cctype>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <thread>

#include "graph/pose_graph.hpp"
#include "map/map_store.hpp"
#include "postgres_server.hpp"
#include "server_test_support.hpp"
#include "test_support.hpp"
#include "waymark_client.hpp"

namespace waymark::test {
namespace {

namespace pb = ::waymark::v1;
using Clock = std::chrono::steady_clock;

void sleep_ms(int ms) {
  std::this_thread::sleep_for(std::chrono::milliseconds(ms));
}

void append_summary(const std::string& line) {
  std::cout << line << std::endl;
  if (const char* path = std::getenv("WAYMARK_RELIABILITY_SUMMARY")) {
    std::ofstream(path, std::ios::app) << line << "\n";
  }
}

// A waymarkd child on 127.0.0.1 (a free port, read from its "port N" line);
// its stderr goes to a file, for the errors the tests check.
class Waymarkd {
 public:
  // `fault`: a WAYMARK_FAULT value (common/fault.hpp) the child dies by.
  Waymarkd(const std::string& store_uri, const std::string& stderr_path,
           const std::string& fault = "") {
    int out[2];
    if (pipe(out) != 0) throw std::runtime_error("pipe failed");
    pid_ = fork();
    if (pid_ == 0) {
      // Dies with the test, also when CTest kills a test that hangs.
      prctl(PR_SET_PDEATHSIG, SIGKILL);
      dup2(out[1], STDOUT_FILENO);
      const FILE* err = std::freopen(stderr_path.c_str(), "a", stderr);
      if (err == nullptr) _exit(126);
      close(out[0]);
      close(out[1]);
      if (fault.empty()) {
        unsetenv("WAYMARK_FAULT");
      } else {
        setenv("WAYMARK_FAULT", fault.c_str(), 1);
      }
      execl(WAYMARKD_PATH, WAYMARKD_PATH, "--grpc", "127.0.0.1:0", "--store", store_uri.c_str(),
            "--drain-seconds", "3", static_cast<char*>(nullptr));
      _exit(127);
    }
    close(out[1]);
    std::string line;
    char c = 0;
    const auto give_up = Clock::now() + std::chrono::seconds(60);
    while (Clock::now() < give_up && read(out[0], &c, 1) == 1 && c != '\n') line += c;
    close(out[0]);
    if (line.rfind("port ", 0) == 0) port_ = std::stoi(line.substr(5));
  }
  ~Waymarkd() { kill_now(); }
  Waymarkd(const Waymarkd&) = delete;
  Waymarkd& operator=(const Waymarkd&) = delete;

  bool serving() const { return port_ > 0; }
  std::string address() const { return "127.0.0.1:" + std::to_string(port_); }

  // SIGKILL, and reaps the child.
  void kill_now() {
    if (pid_ <= 0) return;
    kill(pid_, SIGKILL);
    waitpid(pid_, nullptr, 0);
    pid_ = -1;
  }
  // Exit code after the process ended by itself (waits up to timeout_s);
  // -1 when it crashed or is still running (it is then killed).
  int wait_exit(double timeout_s) {
    const auto give_up = Clock::now() + std::chrono::milliseconds(long(timeout_s * 1000));
    int status = 0;
    while (pid_ > 0 && Clock::now() < give_up) {
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
      }
      sleep_ms(20);
    }
    kill_now();
    return -1;
  }
  int stop(double timeout_s) {
    if (pid_ > 0) kill(pid_, SIGTERM);
    return wait_exit(timeout_s);
  }

 private:
  pid_t pid_ = -1;
  int port_ = 0;
};

client::Client client_for(const Waymarkd& server, const std::string& key) {
  client::ClientOptions options;
  options.address = server.address();
  options.key = key;
  options.timeout_s = 60.0;
  return client::Client(options);
}

std::string read_text(const std::string& path) {
  std::ifstream in(path);
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

// What the client was told: every sequence acknowledged as durable.
struct Ledger {
  std::set<std::int64_t> durable;
  std::int64_t last() const { return durable.empty() ? -1 : *durable.rbegin(); }
};

// The session's scan sequences as the store holds them.
std::vector<std::int64_t> stored_sequences(const std::string& store_uri, const std::string& map,
                                           const std::string& session) {
  auto store = map::open_map_store(store_uri);
  const auto found = store->find_map(map);
  if (!found) return {};
  for (const map::SessionInfo& s : store->list_sessions(found->id)) {
    if (s.name != session) continue;
    std::vector<std::int64_t> out;
    for (const map::ScanPose& scan : store->list_scans(s.id)) out.push_back(scan.sequence);
    return out;
  }
  return {};
}

enum class Phase { kStream, kUpload, kMapWork, kExport, kStartup };

// One kill: what the server is doing, and when in it the kill comes.
struct KillPoint {
  Phase phase;
  int after;     // acks (stream), stored scans (upload), chunks (export)
  int delay_ms;  // then this long before SIGKILL (map work, startup: from the start)
  std::string name() const {
    static const char* const kNames[] = {"stream", "upload", "map-work", "export", "startup"};
    return std::string(kNames[static_cast<int>(phase)]) + " after " + std::to_string(after) + " +" +
           std::to_string(delay_ms) + " ms";
  }
};

const std::vector<KillPoint>& kill_points() {
  static const std::vector<KillPoint> points = {
      {Phase::kStream, 1, 0},    {Phase::kUpload, 1, 0},     {Phase::kMapWork, 0, 0},
      {Phase::kExport, 0, 0},    {Phase::kStream, 2, 0},     {Phase::kUpload, 2, 0},
      {Phase::kMapWork, 0, 20},  {Phase::kExport, 1, 0},     {Phase::kStream, 3, 0},
      {Phase::kUpload, 3, 0},    {Phase::kMapWork, 0, 60},   {Phase::kExport, 2, 0},
      {Phase::kStartup, 0, 0},   {Phase::kStream, 1, 30},    {Phase::kUpload, 1, 40},
      {Phase::kMapWork, 0, 150}, {Phase::kExport, 3, 0},     {Phase::kStream, 2, 80},
      {Phase::kUpload, 2, 120},  {Phase::kMapWork, 0, 400},  {Phase::kStartup, 0, 30},
      {Phase::kStream, 4, 0},    {Phase::kMapWork, 0, 1000}, {Phase::kExport, 5, 0},
  };
  return points;
}

class CrashRecovery : public ::testing::Test {
 protected:
  static constexpr const char* kMap = "site";
  static constexpr const char* kSession = "run";

  static void SetUpTestSuite() { drive_ = new SimulatedDrive(kFrames); }
  static void TearDownTestSuite() {
    delete drive_;
    drive_ = nullptr;
  }

  PointCloud scan(std::int64_t sequence) const {
    return drive_->sequence().read(static_cast<std::size_t>(sequence)).cloud;
  }
  std::string log_file() const { return dir_.file("waymarkd.log"); }

  static constexpr long kFrames = 64;
  static inline SimulatedDrive* drive_ = nullptr;
  TempDir dir_;
};

// Streams up to 4 scans from where the session resumes, pipelined, and kills
// the server once `after` acks came back (plus the delay).
void stream_then_kill(Waymarkd& server, const std::string& key, const KillPoint& point,
                      std::int64_t frames, const std::function<PointCloud(std::int64_t)>& scan,
                      Ledger& ledger) {
  client::Client ingest = client_for(server, key);
  std::unique_ptr<client::RemoteSession> session = ingest.open_session("site", "run");
  const std::int64_t first = session->next_sequence();
  const std::int64_t end = std::min<std::int64_t>(first + 4, frames);
  std::thread sender([&] {
    try {
      for (std::int64_t s = first; s < end; ++s) {
        client::RemoteScanExtras extras;
        extras.sequence = s;
        session->send(scan(s), extras);
      }
    } catch (const client::ClientError&) {
      // the server died under it
    }
  });
  int acks = 0;
  bool killed = false;
  try {
    while (std::optional<client::RemoteScanResult> ack = session->next_ack()) {
      if (ack->durable) ledger.durable.insert(ack->sequence);
      if (++acks >= point.after) {
        sleep_ms(point.delay_ms);
        server.kill_now();
        killed = true;
        break;
      }
    }
  } catch (const client::ClientError&) {
  }
  if (!killed) server.kill_now();
  sender.join();
  // Acks already on their way may still be read; they count as told.
  try {
    while (std::optional<client::RemoteScanResult> ack = session->next_ack()) {
      if (ack->durable) ledger.durable.insert(ack->sequence);
    }
  } catch (const client::ClientError&) {
  }
}

// Uploads up to 4 scans; kills once the store holds `after` more of them.
void upload_then_kill(Waymarkd& server, const std::string& key, const std::string& store_uri,
                      const KillPoint& point, std::int64_t frames,
                      const std::function<PointCloud(std::int64_t)>& scan, Ledger& ledger) {
  const std::size_t stored_before = stored_sequences(store_uri, "site", "run").size();
  client::Client ingest = client_for(server, key);
  std::atomic<bool> finished{false};
  std::int64_t replied_durable = -2;
  std::thread uploader([&] {
    try {
      const std::int64_t next = ingest.session_info("site", "run").next_sequence();
      const auto count = static_cast<std::size_t>(std::min<std::int64_t>(next + 4, frames));
      const client::UploadOutcome outcome =
          ingest.upload("site", "run", {}, count,
                        [&](std::size_t i) { return scan(static_cast<std::int64_t>(i)); });
      replied_durable = outcome.reply.session().last_durable_sequence();
    } catch (const client::ClientError&) {
    }
    finished = true;
  });
  const auto give_up = Clock::now() + std::chrono::seconds(60);
  while (!finished && Clock::now() < give_up &&
         stored_sequences(store_uri, "site", "run").size() <
             stored_before + static_cast<std::size_t>(point.after)) {
    sleep_ms(5);
  }
  sleep_ms(point.delay_ms);
  server.kill_now();
  uploader.join();
  // A completed upload acknowledged everything up to its last durable scan.
  for (std::int64_t s = 0; s <= replied_durable; ++s) ledger.durable.insert(s);
}

// Streams two scans, half-closes, and kills while the map-level work the
// stream caused (loop search, pose graph, re-tiling) runs.
void map_work_then_kill(Waymarkd& server, const std::string& key, const KillPoint& point,
                        std::int64_t frames, const std::function<PointCloud(std::int64_t)>& scan,
                        Ledger& ledger) {
  client::Client ingest = client_for(server, key);
  std::unique_ptr<client::RemoteSession> session = ingest.open_session("site", "run");
  const std::int64_t first = session->next_sequence();
  for (std::int64_t s = first; s < std::min<std::int64_t>(first + 2, frames); ++s) {
    client::RemoteScanExtras extras;
    extras.sequence = s;
    try {
      const client::RemoteScanResult ack = session->add_scan(scan(s), extras);
      if (ack.durable) ledger.durable.insert(ack.sequence);
    } catch (const client::ClientError&) {
      break;
    }
  }
  std::thread closer([&] {
    try {
      session->close([&](const client::RemoteScanResult& ack) {
        if (ack.durable) ledger.durable.insert(ack.sequence);
      });
    } catch (const client::ClientError&) {
    }
  });
  sleep_ms(point.delay_ms);
  server.kill_now();
  closer.join();
}

// Starts an export and kills once `after` chunks arrived.
void export_then_kill(Waymarkd& server, const std::string& key, const KillPoint& point) {
  client::Client reader = client_for(server, key);
  int chunks = 0;
  try {
    if (point.after == 0) {
      std::thread killer([&] {
        sleep_ms(point.delay_ms);
        server.kill_now();
      });
      try {
        reader.export_map("site", "drc", "map", [](const pb::ExportChunk&) {});
      } catch (const client::ClientError&) {
      }
      killer.join();
      return;
    }
    reader.export_map("site", "drc", "map", [&](const pb::ExportChunk&) {
      if (++chunks == point.after) server.kill_now();
    });
  } catch (const client::ClientError&) {
  }
  server.kill_now();
}

struct Recovery {
  std::vector<std::string> problems;
  std::size_t lost = 0;
  std::size_t duplicated = 0;
};

// What a restart must show: every durable scan stored once and nothing twice,
// the session resuming right after its last durable scan, a map that exports.
Recovery check_recovery(const Waymarkd& server, const Keys& keys, const std::string& store_uri,
                        const Ledger& ledger, const std::string& session_name = "run") {
  Recovery out;
  const std::vector<std::int64_t> stored = stored_sequences(store_uri, "site", session_name);
  const std::set<std::int64_t> unique(stored.begin(), stored.end());
  out.duplicated = stored.size() - unique.size();
  if (out.duplicated != 0) out.problems.push_back("a scan is stored twice");
  for (const std::int64_t s : ledger.durable) {
    if (unique.count(s) == 0) {
      ++out.lost;
      out.problems.push_back("durable scan " + std::to_string(s) + " is gone");
    }
  }
  for (std::size_t i = 0; i < stored.size(); ++i) {
    if (stored[i] != static_cast<std::int64_t>(i)) {
      out.problems.push_back("the stored sequences have a hole before " +
                             std::to_string(stored[i]));
      break;
    }
  }
  const std::int64_t last_stored = stored.empty() ? -1 : stored.back();
  try {
    const pb::SessionInfo info =
        client_for(server, keys.acme_ingest).session_info("site", session_name);
    if (info.last_durable_sequence() != last_stored || info.next_sequence() != last_stored + 1 ||
        info.next_sequence() < ledger.last() + 1) {
      out.problems.push_back("the session resumes at " + std::to_string(info.next_sequence()) +
                             " (last durable " + std::to_string(info.last_durable_sequence()) +
                             "), the store's last scan is " + std::to_string(last_stored) +
                             ", the client's last durable ack " + std::to_string(ledger.last()));
    }
    // The restarted server tiles what the killed one left untiled, in the
    // background: the export must hold the durable keyframes' points soon.
    const auto give_up = Clock::now() + std::chrono::seconds(30);
    pb::ExportChunk done;
    for (;;) {
      done = client_for(server, keys.acme_read)
                 .export_map("site", "las", "map", [](const pb::ExportChunk&) {});
      if (ledger.durable.empty() || done.points() > 0 || Clock::now() > give_up) break;
      sleep_ms(250);
    }
    if (!done.done()) out.problems.push_back("the export did not finish");
    if (!ledger.durable.empty() && done.points() == 0)
      out.problems.push_back("the export holds no points 30 s after the restart though " +
                             std::to_string(ledger.durable.size()) + " scans are durable");
  } catch (const client::ClientError& e) {
    out.problems.push_back(std::string("after the restart: ") + e.what());
  }
  return out;
}

TEST_F(CrashRecovery, SigkillAtEveryPointKeepsEveryDurableScanOnce) {
  const std::string store_uri = "sqlite:" + dir_.file("store.db");
  const Keys keys = make_keys(store_uri);
  const auto scan_of = [this](std::int64_t s) { return scan(s); };
  Ledger ledger;
  auto server = std::make_unique<Waymarkd>(store_uri, log_file());
  ASSERT_TRUE(server->serving()) << read_text(log_file());
  client_for(*server, keys.acme_ingest).open_map(kMap);
  int survived = 0;
  std::size_t lost = 0, duplicated = 0;
  std::set<std::string> points_seen;
  for (const KillPoint& point : kill_points()) {
    SCOPED_TRACE(point.name());
    points_seen.insert(point.name());
    switch (point.phase) {
      case Phase::kStream:
        stream_then_kill(*server, keys.acme_ingest, point, kFrames, scan_of, ledger);
        break;
      case Phase::kUpload:
        upload_then_kill(*server, keys.acme_ingest, store_uri, point, kFrames, scan_of, ledger);
        break;
      case Phase::kMapWork:
        map_work_then_kill(*server, keys.acme_ingest, point, kFrames, scan_of, ledger);
        break;
      case Phase::kExport:
        export_then_kill(*server, keys.acme_read, point);
        break;
      case Phase::kStartup:
        server.reset();  // killed below while the next one starts
        break;
    }
    server.reset();
    if (point.phase == Phase::kStartup) {
      // A kill while the server opens the store and starts its workers.
      Waymarkd starting(store_uri, log_file());
      sleep_ms(point.delay_ms);
      starting.kill_now();
    }
    server = std::make_unique<Waymarkd>(store_uri, log_file());
    ASSERT_TRUE(server->serving()) << "the store did not reopen:\n" << read_text(log_file());
    const Recovery after = check_recovery(*server, keys, store_uri, ledger);
    for (const std::string& problem : after.problems) ADD_FAILURE() << problem;
    lost += after.lost;
    duplicated += after.duplicated;
    if (after.problems.empty()) ++survived;
  }
  EXPECT_GE(points_seen.size(), 20u) << "fewer than 20 different kill points";
  EXPECT_GT(ledger.durable.size(), 10u) << "too few scans were acknowledged to tell anything";
  EXPECT_EQ(server->stop(20.0), 0);
  append_summary("crash-recovery: " + std::to_string(survived) + " of " +
                 std::to_string(kill_points().size()) + " SIGKILLs survived at " +
                 std::to_string(points_seen.size()) + " different points, " +
                 std::to_string(ledger.durable.size()) + " durable scans acknowledged, " +
                 std::to_string(lost) + " lost, " + std::to_string(duplicated) + " stored twice");
}

// A small tmpfs of its own, for a disk that fills and a file system that
// turns read-only. Needs the right to mount (root in CI); tests skip without.
class Tmpfs {
 public:
  // `extra`: more mount options, e.g. ",uid=N" for a tmpfs another user fills.
  Tmpfs(const std::filesystem::path& where, std::size_t bytes, const std::string& extra = "")
      : where_(where) {
    std::filesystem::create_directories(where);
    const std::string options = "size=" + std::to_string(bytes) + ",mode=0700" + extra;
    mounted_ = mount("tmpfs", where.c_str(), "tmpfs", 0, options.c_str()) == 0;
    if (!mounted_) error_ = std::strerror(errno);
  }
  ~Tmpfs() {
    if (mounted_) umount2(where_.c_str(), MNT_DETACH);
  }
  Tmpfs(const Tmpfs&) = delete;
  Tmpfs& operator=(const Tmpfs&) = delete;
  bool mounted() const { return mounted_; }
  const std::string& error() const { return error_; }
  bool remount(bool read_only, std::size_t bytes) {
    const std::string options = "size=" + std::to_string(bytes);
    unsigned long flags = MS_REMOUNT;
    if (read_only) flags |= MS_RDONLY;
    return mount("tmpfs", where_.c_str(), "tmpfs", flags, options.c_str()) == 0;
  }

 private:
  std::filesystem::path where_;
  bool mounted_ = false;
  std::string error_;
};

bool mentions(const std::string& text, std::initializer_list<const char*> words) {
  std::string lower = text;
  for (char& c : lower) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  for (const char* w : words)
    if (lower.find(w) != std::string::npos) return true;
  return false;
}

// Streams scans one by one from where the session resumes until the server
// refuses one (an ack with an error, or the stream failing) or `limit` were
// sent. The refusal's text, empty when none came.
std::string stream_until_refused(const Waymarkd& server, const std::string& key, std::int64_t limit,
                                 const std::function<PointCloud(std::int64_t)>& scan,
                                 Ledger& ledger, const std::string& session_name = "run") {
  try {
    client::Client ingest = client_for(server, key);
    std::unique_ptr<client::RemoteSession> session = ingest.open_session("site", session_name);
    for (std::int64_t s = session->next_sequence(); s < limit; ++s) {
      client::RemoteScanExtras extras;
      extras.sequence = s;
      const client::RemoteScanResult ack = session->add_scan(scan(s), extras);
      if (ack.durable) ledger.durable.insert(ack.sequence);
      if (!ack.error.empty()) return ack.error;
    }
    session->close([&](const client::RemoteScanResult& ack) {
      if (ack.durable) ledger.durable.insert(ack.sequence);
    });
  } catch (const client::ClientError& e) {
    return e.what();
  }
  return "";
}

std::vector<std::string> missing_durable(const std::string& store_uri, const Ledger& ledger,
                                         const std::string& session_name = "run") {
  const std::vector<std::int64_t> stored = stored_sequences(store_uri, "site", session_name);
  const std::set<std::int64_t> unique(stored.begin(), stored.end());
  std::vector<std::string> missing;
  if (unique.size() != stored.size()) missing.push_back("a scan stored twice");
  for (const std::int64_t s : ledger.durable)
    if (!unique.count(s)) missing.push_back("durable scan " + std::to_string(s));
  return missing;
}

// A kill at a named line instead of a moment: waymarkd runs with
// WAYMARK_FAULT=point:pass (common/fault.hpp) and kills itself there.
struct FaultPoint {
  std::string fault;  // name:pass
  Phase phase;        // the work that reaches it
};

const std::vector<FaultPoint>& fault_points() {
  static const std::vector<FaultPoint> points = {
      {"scan.before_commit:1", Phase::kStream},  {"scan.after_commit:1", Phase::kStream},
      {"scan.before_commit:3", Phase::kStream},  {"scan.after_commit:3", Phase::kStream},
      {"scan.after_commit:2", Phase::kUpload},   {"scan.before_commit:2", Phase::kUpload},
      {"tile.before_write:1", Phase::kMapWork},  {"tile.after_write:2", Phase::kMapWork},
      {"tiles.after_commit:1", Phase::kStream}, {"export.tile:2", Phase::kExport},
      {"export.chunk:1", Phase::kExport},
  };
  return points;
}

std::size_t count_of(const std::string& text, const std::string& what) {
  std::size_t n = 0;
  for (auto at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++n;
  return n;
}

TEST_F(CrashRecovery, FaultPointsKillAtNamedLinesAndLoseNoDurableScan) {
  const std::string store_uri = "sqlite:" + dir_.file("store.db");
  const Keys keys = make_keys(store_uri);
  const auto scan_of = [this](std::int64_t s) { return scan(s); };
  Ledger ledger;
  {
    Waymarkd first(store_uri, log_file());
    ASSERT_TRUE(first.serving()) << read_text(log_file());
    client_for(first, keys.acme_ingest).open_map(kMap);
    // Scans and tiles for the export points to meet.
    ASSERT_EQ(stream_until_refused(first, keys.acme_ingest, 4, scan_of, ledger), "");
  }
  // The server dies by itself; the phase's own kill comes "never".
  constexpr int kNever = 1000000;
  int reached = 0, survived = 0;
  std::size_t lost = 0, duplicated = 0;
  for (const FaultPoint& point : fault_points()) {
    SCOPED_TRACE(point.fault);
    auto server = std::make_unique<Waymarkd>(store_uri, log_file(), point.fault);
    ASSERT_TRUE(server->serving()) << read_text(log_file());
    const std::string line = "waymark fault: " + point.fault.substr(0, point.fault.find(':')) +
                             " pass " + point.fault.substr(point.fault.find(':') + 1) + ": SIGKILL";
    const std::size_t before = count_of(read_text(log_file()), line);
    switch (point.phase) {
      case Phase::kStream:
        stream_until_refused(*server, keys.acme_ingest,
                             std::min<std::int64_t>(ledger.last() + 5, kFrames), scan_of, ledger);
        break;
      case Phase::kUpload:
        upload_then_kill(*server, keys.acme_ingest, store_uri, {point.phase, kNever, 0}, kFrames,
                         scan_of, ledger);
        break;
      case Phase::kMapWork:
        map_work_then_kill(*server, keys.acme_ingest, {point.phase, 0, 8000}, kFrames, scan_of,
                           ledger);
        break;
      default:
        export_then_kill(*server, keys.acme_read, {point.phase, kNever, 0});
        break;
    }
    server.reset();
    const bool hit = count_of(read_text(log_file()), line) == before + 1;
    EXPECT_TRUE(hit) << "the work did not reach " << point.fault;
    reached += hit ? 1 : 0;
    server = std::make_unique<Waymarkd>(store_uri, log_file());
    ASSERT_TRUE(server->serving()) << "the store did not reopen:\n" << read_text(log_file());
    const Recovery after = check_recovery(*server, keys, store_uri, ledger);
    for (const std::string& problem : after.problems) ADD_FAILURE() << problem;
    lost += after.lost;
    duplicated += after.duplicated;
    if (after.problems.empty() && hit) ++survived;
    EXPECT_EQ(server->stop(20.0), 0);
  }
  EXPECT_GT(ledger.durable.size(), 4u);
  append_summary("fault points: " + std::to_string(survived) + " of " +
                 std::to_string(fault_points().size()) + " named kills survived (" +
                 std::to_string(reached) + " reached), " + std::to_string(ledger.durable.size()) +
                 " durable scans, " + std::to_string(lost) + " lost, " +
                 std::to_string(duplicated) + " stored twice");
}

// ---- the graph fault points: a second session that closes loops ---------

// A second session over the drive, started kSecondSessionOffset frames in:
// its own odometry frame starts there, so once loop closure matches it to
// the first session (re-localisation: two agreeing matches) the optimiser
// moves every keyframe of it by metres, through graph.before_update,
// graph.mid_update (per pose written) and graph.after_update.
constexpr std::int64_t kSecondSessionOffset = 16;
constexpr const char* kSecondSession = "again";

// How far re-optimising the stored graph (stored poses, stored edges, as
// the loop stage loads it) moves the stored poses: zero when the stored
// poses are the optimum of the stored edges.
struct GraphCheck {
  std::size_t keyframes = 0, loops = 0;
  double reoptimised_max_m = 0.0, reoptimised_max_deg = 0.0;
  double second_session_moved_m = 0.0;  // its first keyframe from its own origin
  std::string problem;
};

double angle_deg(const Eigen::Isometry3d& delta) {
  return Eigen::AngleAxisd(delta.linear()).angle() * 180.0 / M_PI;
}

GraphCheck check_graph(const std::string& store_uri) {
  GraphCheck out;
  auto store = map::open_map_store(store_uri);
  const map::MapInfo site = *store->find_map("site");
  const std::vector<map::KeyframeMeta> keyframes = store->list_keyframes(site.id);
  out.keyframes = keyframes.size();
  graph::PoseGraph graph;
  std::map<map::KeyframeId, Eigen::Isometry3d> stored;
  std::set<map::SessionId> sessions;
  for (const map::KeyframeMeta& k : keyframes) {
    stored[k.id] = k.pose;
    if (sessions.insert(k.session).second && sessions.size() == 2)
      out.second_session_moved_m = k.pose.translation().norm();
    if (const graph::Status s = graph.add_node(k.id, k.pose, k.timestamp, k.session); !s) {
      out.problem = "keyframe " + std::to_string(k.id) + ": " + s.reason;
      return out;
    }
  }
  for (const map::Edge& e : store->list_edges(site.id)) {
    const graph::Status s = e.kind == map::EdgeKind::kLoop
                                ? graph.add_loop(e.from, e.to, e.from_T_to, e.information)
                                : graph.add_odometry(e.from, e.to, e.from_T_to, e.information);
    if (!s) out.problem = "edge " + std::to_string(e.id) + ": " + s.reason;
    if (e.kind == map::EdgeKind::kLoop) ++out.loops;
  }
  if (out.loops == 0) return out;
  const graph::OptimizeReport report = graph.optimize();
  if (!report.ok) {
    out.problem = "the stored graph does not optimise: " + report.reason;
    return out;
  }
  for (const auto& [id, pose] : graph.poses()) {
    const Eigen::Isometry3d delta = stored[id].inverse() * pose;
    out.reoptimised_max_m = std::max(out.reoptimised_max_m, delta.translation().norm());
    out.reoptimised_max_deg = std::max(out.reoptimised_max_deg, angle_deg(delta));
  }
  return out;
}

TEST_F(CrashRecovery, GraphFaultPointsKillAsLoopsCloseAndTheStoredGraphStaysOptimal) {
  const std::string store_uri = "sqlite:" + dir_.file("store.db");
  const Keys keys = make_keys(store_uri);
  const auto first_of = [this](std::int64_t s) { return scan(s); };
  const auto again_of = [this](std::int64_t s) { return scan(s + kSecondSessionOffset); };
  const std::int64_t again_frames = kFrames - kSecondSessionOffset;
  Ledger first, again;
  {
    Waymarkd server(store_uri, log_file());
    ASSERT_TRUE(server.serving()) << read_text(log_file());
    client_for(server, keys.acme_ingest).open_map(kMap);
    ASSERT_EQ(stream_until_refused(server, keys.acme_ingest, kFrames, first_of, first), "");
    EXPECT_EQ(server.stop(60.0), 0);
  }
  // Each kill comes at the named pass in a fresh process. The first run
  // streams the second session until re-localisation moves it; a later run
  // dies at its first keyframe, when the loop stage loads the graph the kill
  // before left and optimises it again. The last frames are kept for the
  // run after the kills.
  const std::vector<std::string> faults = {"graph.before_update:1", "graph.mid_update:2",
                                           "graph.after_update:1"};
  constexpr std::int64_t kFramesPerLaterRun = 6;
  constexpr std::int64_t kKeptForTheEnd = 6;
  int reached = 0, survived = 0;
  std::size_t lost = 0, duplicated = 0;
  for (const std::string& fault : faults) {
    SCOPED_TRACE(fault);
    auto server = std::make_unique<Waymarkd>(store_uri, log_file(), fault);
    ASSERT_TRUE(server->serving()) << read_text(log_file());
    const std::string line = "waymark fault: " + fault.substr(0, fault.find(':')) + " pass " +
                             fault.substr(fault.find(':') + 1) + ": SIGKILL";
    const std::size_t before = count_of(read_text(log_file()), line);
    const std::int64_t limit =
        &fault == &faults.front()
            ? again_frames - kKeptForTheEnd - kFramesPerLaterRun * std::int64_t(faults.size() - 1)
            : again.last() + 1 + kFramesPerLaterRun;
    stream_until_refused(*server, keys.acme_ingest, limit, again_of, again, kSecondSession);
    // The loop search runs behind the acks: the point may come in the map
    // work after the last ack.
    server->wait_exit(60.0);
    server.reset();
    const bool hit = count_of(read_text(log_file()), line) == before + 1;
    EXPECT_TRUE(hit) << "the second session reached no " << fault << " (" << again.durable.size()
                     << " durable scans)";
    reached += hit ? 1 : 0;
    server = std::make_unique<Waymarkd>(store_uri, log_file());
    ASSERT_TRUE(server->serving()) << "the store did not reopen:\n" << read_text(log_file());
    Recovery after = check_recovery(*server, keys, store_uri, again, kSecondSession);
    const std::vector<std::string> first_missing = missing_durable(store_uri, first);
    after.problems.insert(after.problems.end(), first_missing.begin(), first_missing.end());
    for (const std::string& problem : after.problems) ADD_FAILURE() << problem;
    lost += after.lost + first_missing.size();
    duplicated += after.duplicated;
    if (after.problems.empty() && hit) ++survived;
    EXPECT_EQ(server->stop(20.0), 0);
  }
  // The rest on a server that dies by nothing: its first keyframe loads the
  // graph the kills left.
  {
    Waymarkd last(store_uri, log_file());
    ASSERT_TRUE(last.serving()) << read_text(log_file());
    EXPECT_EQ(
        stream_until_refused(last, keys.acme_ingest, again_frames, again_of, again, kSecondSession),
        "");
    EXPECT_EQ(last.stop(60.0), 0);
  }
  EXPECT_TRUE(missing_durable(store_uri, first).empty());
  EXPECT_TRUE(missing_durable(store_uri, again, kSecondSession).empty());
  const GraphCheck graph = check_graph(store_uri);
  EXPECT_EQ(graph.problem, "");
  EXPECT_GT(graph.loops, 0u) << "the sessions were never joined";
  // The second session sits in the first one's frame (the optimiser's poses
  // are stored, not its own odometry frame again), and re-optimising the
  // stored graph moves no pose: nothing half-done.
  EXPECT_GT(graph.second_session_moved_m, 1.0);
  EXPECT_LT(graph.reoptimised_max_m, 0.05);
  EXPECT_LT(graph.reoptimised_max_deg, 0.5);
  char figures[160];
  std::snprintf(figures, sizeof figures,
                "re-optimised max %.4f m / %.3f deg, second session moved %.2f m",
                graph.reoptimised_max_m, graph.reoptimised_max_deg, graph.second_session_moved_m);
  append_summary("graph fault points: " + std::to_string(survived) + " of " +
                 std::to_string(faults.size()) + " named kills survived (" +
                 std::to_string(reached) + " reached), " +
                 std::to_string(first.durable.size() + again.durable.size()) + " durable scans, " +
                 std::to_string(lost) + " lost, " + std::to_string(duplicated) + " stored twice; " +
                 std::to_string(graph.keyframes) + " keyframes, " + std::to_string(graph.loops) +
                 " loops; " + figures);
}

TEST_F(CrashRecovery, DiskFullIsAPreciseErrorAndLosesNoDurableScan) {
  Tmpfs disk(dir_.path() / "disk", 3u << 20);
  if (!disk.mounted()) GTEST_SKIP() << "cannot mount a tmpfs to fill (" << disk.error() << ")";
  const std::string store_uri = "sqlite:" + (dir_.path() / "disk" / "store.db").string();
  const Keys keys = make_keys(store_uri);
  const auto scan_of = [this](std::int64_t s) { return scan(s); };
  Ledger ledger;
  std::string refusal;
  {
    Waymarkd server(store_uri, log_file());
    ASSERT_TRUE(server.serving()) << read_text(log_file());
    client_for(server, keys.acme_ingest).open_map(kMap);
    refusal = stream_until_refused(server, keys.acme_ingest, kFrames, scan_of, ledger);
    ASSERT_FALSE(refusal.empty()) << "3 MB held the whole drive: the disk never filled";
    EXPECT_TRUE(mentions(refusal, {"full", "no space"})) << "not a precise error: " << refusal;
    // Still serving the others.
    EXPECT_NO_THROW(client_for(server, keys.acme_read).list_maps());
  }  // SIGKILL on a full disk
  {
    Waymarkd restarted(store_uri, log_file());
    if (restarted.serving()) {
      EXPECT_EQ(missing_durable(store_uri, ledger), std::vector<std::string>{});
    } else {
      EXPECT_TRUE(mentions(read_text(log_file()), {"full", "no space"}))
          << "a full disk must be named: " << read_text(log_file());
    }
  }
  ASSERT_TRUE(disk.remount(false, 256u << 20));
  Waymarkd roomy(store_uri, log_file());
  ASSERT_TRUE(roomy.serving()) << read_text(log_file());
  EXPECT_EQ(missing_durable(store_uri, ledger), std::vector<std::string>{});
  const std::size_t durable_before = ledger.durable.size();
  EXPECT_EQ(
      stream_until_refused(roomy, keys.acme_ingest,
                           std::min<std::int64_t>(ledger.last() + 3, kFrames), scan_of, ledger),
      "");
  EXPECT_GT(ledger.durable.size(), durable_before) << "the session did not go on with room again";
  EXPECT_EQ(roomy.stop(20.0), 0);
  append_summary("crash-recovery: disk full after " + std::to_string(durable_before) +
                 " durable scans (\"" + refusal.substr(0, 120) + "\"), 0 lost");
}

TEST_F(CrashRecovery, ReadOnlyStoreIsAPreciseErrorAndAcknowledgesNothing) {
  Tmpfs disk(dir_.path() / "ro", 64u << 20);
  if (!disk.mounted())
    GTEST_SKIP() << "cannot mount a tmpfs to make read-only (" << disk.error() << ")";
  const std::string path = (dir_.path() / "ro" / "store.db").string();
  const std::string store_uri = "sqlite:" + path;
  const Keys keys = make_keys(store_uri);
  const auto scan_of = [this](std::int64_t s) { return scan(s); };
  Ledger ledger;
  {
    Waymarkd server(store_uri, log_file());
    ASSERT_TRUE(server.serving()) << read_text(log_file());
    client_for(server, keys.acme_ingest).open_map(kMap);
    ASSERT_EQ(stream_until_refused(server, keys.acme_ingest, 3, scan_of, ledger), "");
    ASSERT_EQ(server.stop(20.0), 0);
  }
  const std::vector<std::int64_t> before = stored_sequences(store_uri, kMap, kSession);
  ASSERT_FALSE(before.empty());
  ASSERT_TRUE(disk.remount(true, 64u << 20)) << std::strerror(errno);
  std::string refusal;
  Ledger read_only;
  {
    const std::string log = dir_.file("read-only.log");
    Waymarkd server(store_uri, log);
    if (server.serving()) {
      refusal = stream_until_refused(server, keys.acme_ingest, 6, scan_of, read_only);
      EXPECT_TRUE(read_only.durable.empty()) << "a scan acknowledged durable on a read-only store";
    } else {
      refusal = read_text(log);
      while (!refusal.empty() && refusal.back() == '\n') refusal.pop_back();
      EXPECT_NE(refusal.find(path), std::string::npos)
          << "the error must name the store: " << refusal;
    }
  }
  EXPECT_TRUE(mentions(refusal, {"read-only", "readonly", "read only"}))
      << "not a precise error: " << refusal;
  ASSERT_TRUE(disk.remount(false, 64u << 20));
  EXPECT_EQ(stored_sequences(store_uri, kMap, kSession), before);
  append_summary("crash-recovery: read-only store refused (\"" + refusal.substr(0, 120) +
                 "\"), nothing acknowledged");
}

#ifdef WAYMARK_TEST_WITH_POSTGRES
// The same promises on PostgreSQL (a throwaway server, tests/tools/pg_temp.sh).
// Disk full: the store's database puts its tables in a tablespace on a small
// tmpfs owned by the server's user, so the server's own WAL and catalogue stay
// on a roomy disk, as they would in production with a data volume that fills.
class PostgresFaults : public CrashRecovery {
 protected:
  void SetUp() override {
    try {
      server_uri_ = postgres_server_uri();
    } catch (const std::exception& e) {
      GTEST_SKIP() << "no PostgreSQL server: " << e.what();
    }
  }
  std::string server_uri_;
};

// The uid and gid the PostgreSQL server runs as (it refuses root).
std::string postgres_owner_options() {
  if (getuid() != 0) return "";
  const passwd* user = getpwnam("postgres");
  if (user == nullptr) return "";
  return ",uid=" + std::to_string(user->pw_uid) + ",gid=" + std::to_string(user->pw_gid);
}

TEST_F(PostgresFaults, PostgresDiskFullIsAPreciseErrorAndLosesNoDurableScan) {
  // The server's user must reach the tablespace through the test's folder.
  std::filesystem::permissions(dir_.path(), std::filesystem::perms::owner_all |
                                                std::filesystem::perms::others_exec |
                                                std::filesystem::perms::group_exec);
  const std::filesystem::path where = dir_.path() / "tablespace";
  Tmpfs disk(where, 3u << 20, postgres_owner_options());
  if (!disk.mounted()) GTEST_SKIP() << "cannot mount a tmpfs to fill (" << disk.error() << ")";
  const std::string name = "waymark_full_" + std::to_string(getpid());
  const std::string store_uri = postgres_database(name);
  postgres_exec(server_uri_, "CREATE TABLESPACE " + name + " LOCATION '" + where.string() + "'");
  postgres_exec(server_uri_, "ALTER DATABASE " + name + " SET default_tablespace = " + name);
  // The tablespace must be empty before it goes, and go before the tmpfs.
  struct DropAfter {
    std::string server, name;
    ~DropAfter() {
      try {
        postgres_exec(server, "DROP DATABASE IF EXISTS " + name + " WITH (FORCE)");
        postgres_exec(server, "DROP TABLESPACE IF EXISTS " + name);
      } catch (const std::exception& e) {
        ADD_FAILURE() << "clean-up: " << e.what();
      }
    }
  } drop{server_uri_, name};
  const Keys keys = make_keys(store_uri);
  const auto scan_of = [this](std::int64_t s) { return scan(s); };
  Ledger ledger;
  std::string refusal;
  {
    Waymarkd server(store_uri, log_file());
    ASSERT_TRUE(server.serving()) << read_text(log_file());
    client_for(server, keys.acme_ingest).open_map(kMap);
    refusal = stream_until_refused(server, keys.acme_ingest, kFrames, scan_of, ledger);
    ASSERT_FALSE(refusal.empty()) << "3 MB held the whole drive: the tablespace never filled";
    EXPECT_TRUE(mentions(refusal, {"no space", "disk full", "space left"}))
        << "not a precise error: " << refusal;
    EXPECT_NO_THROW(client_for(server, keys.acme_read).list_maps());
  }  // SIGKILL on a full tablespace
  EXPECT_EQ(missing_durable(store_uri, ledger), std::vector<std::string>{});
  ASSERT_TRUE(disk.remount(false, 256u << 20));
  Waymarkd roomy(store_uri, log_file());
  ASSERT_TRUE(roomy.serving()) << read_text(log_file());
  const std::size_t durable_before = ledger.durable.size();
  EXPECT_EQ(
      stream_until_refused(roomy, keys.acme_ingest,
                           std::min<std::int64_t>(ledger.last() + 3, kFrames), scan_of, ledger),
      "");
  EXPECT_GT(ledger.durable.size(), durable_before) << "the session did not go on with room again";
  EXPECT_EQ(missing_durable(store_uri, ledger), std::vector<std::string>{});
  EXPECT_EQ(roomy.stop(20.0), 0);
  append_summary("crash-recovery: PostgreSQL tablespace full after " +
                 std::to_string(durable_before) + " durable scans (\"" + refusal.substr(0, 120) +
                 "\"), 0 lost");
}

TEST_F(PostgresFaults, PostgresReadOnlyIsAPreciseErrorAndAcknowledgesNothing) {
  const std::string name = "waymark_ro_" + std::to_string(getpid());
  const std::string store_uri = postgres_database(name);
  const Keys keys = make_keys(store_uri);
  const auto scan_of = [this](std::int64_t s) { return scan(s); };
  Ledger ledger;
  {
    Waymarkd server(store_uri, log_file());
    ASSERT_TRUE(server.serving()) << read_text(log_file());
    client_for(server, keys.acme_ingest).open_map(kMap);
    ASSERT_EQ(stream_until_refused(server, keys.acme_ingest, 3, scan_of, ledger), "");
    ASSERT_EQ(server.stop(20.0), 0);
  }
  const std::vector<std::int64_t> before = stored_sequences(store_uri, kMap, kSession);
  ASSERT_FALSE(before.empty());
  postgres_exec(server_uri_, "ALTER DATABASE " + name + " SET default_transaction_read_only = on");
  std::string refusal;
  Ledger read_only;
  {
    const std::string log = dir_.file("read-only.log");
    Waymarkd server(store_uri, log);
    if (server.serving()) {
      refusal = stream_until_refused(server, keys.acme_ingest, 6, scan_of, read_only);
      EXPECT_TRUE(read_only.durable.empty()) << "a scan acknowledged durable on a read-only store";
    } else {
      refusal = read_text(log);
    }
  }
  postgres_exec(server_uri_, "ALTER DATABASE " + name + " RESET default_transaction_read_only");
  EXPECT_TRUE(mentions(refusal, {"read-only", "read only"})) << "not a precise error: " << refusal;
  EXPECT_EQ(stored_sequences(store_uri, kMap, kSession), before);
  postgres_exec(server_uri_, "DROP DATABASE IF EXISTS " + name + " WITH (FORCE)");
  append_summary("crash-recovery: read-only PostgreSQL refused (\"" + refusal.substr(0, 120) +
                 "\"), nothing acknowledged");
}

#endif  // WAYMARK_TEST_WITH_POSTGRES

}  // namespace
}  // namespace waymark::test
