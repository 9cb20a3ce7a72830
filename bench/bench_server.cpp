// bench_server: N sessions stream simulated scans to a real waymarkd (a
// child process on 127.0.0.1, SQLite store) at a sensor's rate for a bounded
// time. Prints one JSON object: per session how far the acknowledgements fell
// behind the sensor's schedule (behind_max_s) and how many sweeps the sensor
// could not send at all (flow control held it back past the run's end);
// send-to-acknowledgement latency p50/p99 beside the server's own odometry
// time per scan; ingest points per second; the server's peak RSS; the machine's
// load average before and after. The peer: the same scans through the
// in-process facade (core/mapping), one session, no network.
//
//   bench_server [--sessions N] [--seconds S] [--rate HZ] [--frames F]
//                [--sensor hdl64|hdl32|...] [--waymarkd PATH] [--transport-memory-mb N]
//                [--replicas R --store postgresql://...]
//
// With --replicas R (R > 1 needs a PostgreSQL --store, which must be an
// empty database or one this bench used), R waymarkd replicas share the
// store; session s streams to replica s mod R. Each replica's process CPU
// time over the run is reported (user + system), and per acknowledged scan.
//
// Bounded: a session's sensor stops at S seconds (sweeps due later are not
// sent), then the session waits for the acknowledgements of what it sent (at
// most the server's bounded queue); the drive is played forward then backward
// so odometry sees one continuous path.
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <iterator>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "auth/api_key.hpp"
#include "bench_record.hpp"
#include "bench_support.hpp"
#include "cloud/sequence.hpp"
#include "map/map_store.hpp"
#include "mapping/map_builder.hpp"
#include "sim/simulator.hpp"
#include "waymark_client.hpp"

namespace {

using Clock = std::chrono::steady_clock;
using namespace waymark;

std::string arg(int argc, char** argv, const std::string& name, const std::string& fallback) {
  for (int i = 1; i + 1 < argc; ++i) {
    if (argv[i] == "--" + name) return argv[i + 1];
  }
  return fallback;
}
double number(int argc, char** argv, const std::string& name, double fallback) {
  const std::string text = arg(argc, argv, name, "");
  return text.empty() ? fallback : std::atof(text.c_str());
}

// waymarkd beside this binary in the build tree (build/bench -> build/server).
std::string default_waymarkd() {
  std::error_code ec;
  const auto self = std::filesystem::read_symlink("/proc/self/exe", ec);
  return (self.parent_path().parent_path() / "server" / "waymarkd").string();
}

// Frame k of a forward-then-backward play of n frames.
std::size_t play(std::size_t k, std::size_t n) {
  if (n < 2) return 0;
  const std::size_t period = 2 * (n - 1);
  const std::size_t r = k % period;
  return r < n ? r : period - r;
}

// A "VmRSS:" / "VmHWM:" line of /proc/PID/status, in MB.
double status_mb(pid_t pid, const std::string& key) {
  std::ifstream status("/proc/" + std::to_string(pid) + "/status");
  std::string word;
  while (status >> word) {
    if (word == key) {
      double kb = 0.0;
      status >> kb;
      return kb / 1024.0;
    }
  }
  return 0.0;
}

// waymarkd as a child; its port from the "port N" line it prints.
struct ServerChild {
  pid_t pid = -1;
  int port = 0;

  ServerChild(const std::string& waymarkd, const std::string& store, int sessions,
              const std::string& transport_mb, const std::string& replica_name) {
    int out[2];
    if (pipe(out) != 0) throw std::runtime_error("pipe failed");
    const std::string max_sessions = std::to_string(std::max(64, sessions));
    pid = fork();
    if (pid == 0) {
      prctl(PR_SET_PDEATHSIG, SIGTERM);  // never outlive the bench, even when it aborts
      dup2(out[1], STDOUT_FILENO);
      close(out[0]);
      close(out[1]);
      std::vector<const char*> argv = {waymarkd.c_str(),
                                       "--grpc",
                                       "127.0.0.1:0",
                                       "--store",
                                       store.c_str(),
                                       "--max-sessions",
                                       max_sessions.c_str(),
                                       "--drain-seconds",
                                       "30"};
      if (!transport_mb.empty()) {
        argv.push_back("--transport-memory-mb");
        argv.push_back(transport_mb.c_str());
      }
      if (!replica_name.empty()) {
        argv.push_back("--replica-name");
        argv.push_back(replica_name.c_str());
      }
      argv.push_back(nullptr);
      execv(waymarkd.c_str(), const_cast<char* const*>(argv.data()));
      _exit(127);
    }
    close(out[1]);
    std::string line;
    char c = 0;
    while (read(out[0], &c, 1) == 1 && c != '\n') line += c;
    close(out[0]);
    if (line.rfind("port ", 0) != 0) throw std::runtime_error(waymarkd + " did not start");
    port = std::stoi(line.substr(5));
  }
  // SIGTERM, then the drain's duration in seconds (-1: still draining after
  // 60 s, killed: the drain flushes every map's queued work).
  double stop() {
    const auto t = Clock::now();
    kill(pid, SIGTERM);
    for (int i = 0; i < 1200; ++i) {
      if (waitpid(pid, nullptr, WNOHANG) == pid) {
        pid = -1;
        return std::chrono::duration<double>(Clock::now() - t).count();
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    kill(pid, SIGKILL);
    waitpid(pid, nullptr, 0);
    pid = -1;
    return -1.0;
  }
  ~ServerChild() {
    if (pid > 0) stop();
  }
};

// The process's CPU time so far (user + system), in seconds.
double cpu_seconds(pid_t pid) {
  std::ifstream stat("/proc/" + std::to_string(pid) + "/stat");
  std::string text((std::istreambuf_iterator<char>(stat)), std::istreambuf_iterator<char>());
  const std::size_t close = text.rfind(')');  // the command name may hold spaces
  if (close == std::string::npos) return 0.0;
  std::istringstream fields(text.substr(close + 2));
  std::string field;
  double utime = 0, stime = 0;
  for (int i = 3; i <= 15 && fields >> field; ++i) {
    if (i == 14) utime = std::atof(field.c_str());
    if (i == 15) stime = std::atof(field.c_str());
  }
  return (utime + stime) / static_cast<double>(sysconf(_SC_CLK_TCK));
}

struct SessionStats {
  std::size_t due = 0, sent = 0, acked = 0, failed = 0, points = 0;
  double behind_max_s = 0.0;
  Clock::time_point last_ack{};
  std::string error;
};

}  // namespace

int main(int argc, char** argv) {
  const int sessions = std::max(1, static_cast<int>(number(argc, argv, "sessions", 8)));
  const double seconds = std::clamp(number(argc, argv, "seconds", 60.0), 1.0, 600.0);
  const double rate = std::clamp(number(argc, argv, "rate", 10.0), 0.1, 100.0);
  const long frames = std::clamp(static_cast<long>(number(argc, argv, "frames", 30)), 2L, 1000L);
  const std::string sensor = arg(argc, argv, "sensor", "hdl64");
  const std::string waymarkd = arg(argc, argv, "waymarkd", default_waymarkd());
  const int replicas = std::clamp(static_cast<int>(number(argc, argv, "replicas", 1)), 1, 8);
  const std::string store_arg = arg(argc, argv, "store", "");
  const bool shared_store = store_arg.rfind("postgresql://", 0) == 0;
  if (replicas > 1 && !shared_store) {
    std::cerr << "bench_server: --replicas " << replicas
              << " needs a PostgreSQL --store (postgresql://...)\n";
    return 2;
  }
  const double load_before = bench::load_average();

  char tmpl[] = "/tmp/bench-server-XXXXXX";
  if (!mkdtemp(tmpl)) return 1;
  const std::string dir = tmpl;
  sim::SimConfig config;
  config.scene = "urban";
  config.sensor = sensor;
  config.trajectory = "loop";
  config.length_m = 200.0;
  config.max_frames = frames;
  config.seed = 5;
  config.out = dir + "/drive";
  sim::run_simulation(config, nullptr);
  const io::ScanSequence sequence(config.out);
  // The scans as messages once: the sending threads only copy bytes, so
  // the client takes as little of the two cores as it can.
  std::vector<::waymark::v1::Scan> messages;
  std::vector<std::size_t> scan_points;
  for (std::size_t i = 0; i < sequence.size(); ++i) {
    const PointCloud cloud = sequence.read(i).cloud;
    messages.push_back(client::scan_message(cloud, {}));
    scan_points.push_back(cloud.size());
  }
  const double first_stamp = messages.front().timestamp_s();
  std::size_t points_per_scan = 0;
  for (const std::size_t n : scan_points) points_per_scan += n;
  points_per_scan /= std::max<std::size_t>(1, scan_points.size());

  // The peer: one session through the in-process facade, the same scans.
  std::vector<double> peer_ms;
  {
    mapping::MapBuilder builder(mapping::store_factory("sqlite:" + dir + "/peer.db"));
    const map::MapInfo site = builder.open_map("peer");
    auto session = builder.open_session(site.id, "peer");
    for (std::size_t i = 0; i < sequence.size(); ++i) {
      const PointCloud cloud = sequence.read(i).cloud;
      const auto t = Clock::now();
      session->add_scan(cloud);
      peer_ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t).count());
    }
    session->close();
  }

  const std::string store = shared_store ? store_arg : "sqlite:" + dir + "/server.db";
  // A run's own names, so that a shared database used before holds no
  // session of this one.
  const std::string run_tag = std::to_string(getpid());
  std::string key;
  {
    auto s = map::open_map_store(store);
    const auto tenant = s->create_tenant("bench-" + run_tag);
    const auth::NewKey made = auth::make_api_key(tenant.id, map::KeyRole::kIngest);
    s->add_api_key(made.record);
    key = made.key;
  }
  const std::string transport_mb = arg(argc, argv, "transport-memory-mb", "");
  std::vector<std::unique_ptr<ServerChild>> servers;
  std::vector<client::ClientOptions> replica_options;
  for (int r = 0; r < replicas; ++r) {
    servers.push_back(std::make_unique<ServerChild>(waymarkd, store, sessions, transport_mb,
                                                    shared_store ? "r" + std::to_string(r) : ""));
    client::ClientOptions options;
    options.address = "127.0.0.1:" + std::to_string(servers.back()->port);
    options.key = key;
    replica_options.push_back(options);
  }
  const std::string map_name = "bench-" + run_tag;
  client::Client(replica_options[0]).open_map(map_name);
  std::vector<double> cpu_before;
  for (const auto& server : servers) cpu_before.push_back(cpu_seconds(server->pid));

  // The server's resident set, sampled while the load runs.
  std::atomic<bool> running{true};
  std::atomic<double> rss_peak_sampled{0.0};
  std::thread sampler([&] {
    while (running) {
      for (const auto& server : servers)
        rss_peak_sampled = std::max(rss_peak_sampled.load(), status_mb(server->pid, "VmRSS:"));
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
  });

  std::mutex mutex;
  std::vector<double> latency_ms, odometry_ms;
  std::vector<SessionStats> stats(static_cast<std::size_t>(sessions));
  const Clock::time_point t0 = Clock::now();
  const Clock::time_point sensor_stop =
      t0 + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
  const std::size_t due_per_session = static_cast<std::size_t>(seconds * rate);
  std::vector<std::thread> threads;
  for (int s = 0; s < sessions; ++s) {
    threads.emplace_back([&, s] {
      SessionStats& mine = stats[static_cast<std::size_t>(s)];
      mine.due = due_per_session;
      try {
        client::Client c(replica_options[static_cast<std::size_t>(s % replicas)]);
        auto session = c.open_session(map_name, "session-" + std::to_string(s));
        std::vector<Clock::time_point> due(due_per_session), at(due_per_session);
        std::atomic<std::size_t> sent{0};
        std::atomic<bool> sending{true};
        const auto send_all = [&] {
          for (std::size_t k = 0; k < due_per_session; ++k) {
            const Clock::time_point when =
                t0 + std::chrono::duration_cast<Clock::duration>(
                         std::chrono::duration<double>(static_cast<double>(k) / rate));
            std::this_thread::sleep_until(when);
            if (Clock::now() >= sensor_stop) break;  // the run is over; later sweeps are lost
            {
              const std::lock_guard lock(mutex);
              due[k] = when;
              at[k] = Clock::now();
            }
            // The sensor's clock: sweep k at k / rate after the first, so a
            // replayed frame is a new sweep to odometry, not a stale one.
            ::waymark::v1::Scan scan = messages[play(k, messages.size())];
            scan.set_timestamp_s(first_stamp + static_cast<double>(k) / rate);
            session->send(scan);
            ++sent;
          }
        };
        std::string send_error;
        std::thread sender([&] {
          try {
            send_all();
          } catch (const std::exception& e) {
            send_error = e.what();
          }
          sending = false;
        });
        // An ack is awaited only for a scan already sent, so the reader never
        // waits on one that will not come.
        for (std::size_t k = 0;;) {
          if (k >= sent) {
            if (!sending && k >= sent) break;
            std::this_thread::sleep_for(std::chrono::milliseconds(1));
            continue;
          }
          const auto r = session->next_ack();
          if (!r) break;
          const Clock::time_point now = Clock::now();
          const std::lock_guard lock(mutex);
          latency_ms.push_back(std::chrono::duration<double, std::milli>(now - at[k]).count());
          odometry_ms.push_back(r->odometry_ms);
          mine.failed += r->failed ? 1 : 0;
          mine.behind_max_s =
              std::max(mine.behind_max_s, std::chrono::duration<double>(now - due[k]).count());
          ++mine.acked;
          mine.points += scan_points[play(k, scan_points.size())];
          mine.last_ack = now;
          ++k;
        }
        sender.join();
        mine.sent = sent;
        if (!send_error.empty()) throw std::runtime_error(send_error);
        // No close(): it would wait for the map-level work (loops, graph,
        // re-tiling) the load left, which is not ingest; the stream is
        // cancelled when `session` goes, its acknowledged scans are durable.
      } catch (const std::exception& e) {
        mine.error = e.what();
      }
    });
  }
  for (std::thread& t : threads) t.join();
  Clock::time_point last_ack = t0;
  for (const SessionStats& st : stats) last_ack = std::max(last_ack, st.last_ack);
  // Ingest over the load: from the first sweep to the last acknowledgement.
  const double elapsed = std::chrono::duration<double>(last_ack - t0).count();
  running = false;
  sampler.join();
  double rss_hwm = 0.0, cpu_total = 0.0, drain_s = 0.0;
  nlohmann::ordered_json per_replica = nlohmann::ordered_json::array();
  for (std::size_t r = 0; r < servers.size(); ++r) {
    const double cpu = cpu_seconds(servers[r]->pid) - cpu_before[r];
    const double hwm = status_mb(servers[r]->pid, "VmHWM:");
    rss_hwm = std::max(rss_hwm, hwm);
    cpu_total += cpu;
    std::size_t acked = 0;
    for (std::size_t s = r; s < stats.size(); s += servers.size()) acked += stats[s].acked;
    per_replica.push_back({{"sessions", (sessions + replicas - 1 - static_cast<int>(r)) / replicas},
                           {"scans_acked", acked},
                           {"cpu_s", cpu},
                           {"peak_rss_mb", hwm}});
  }
  // Every replica drains (its map work flushed); the longest drain counts.
  for (auto& server : servers) drain_s = std::max(drain_s, server->stop());

  nlohmann::ordered_json j;
  j["bench"] = "server";
  j["invocation"] = bench::invocation<nlohmann::ordered_json>(argc, argv);
  j["settings"] = {{"sessions", sessions},
                   {"seconds", seconds},
                   {"rate_hz", rate},
                   {"frames", frames},
                   {"sensor", sensor},
                   {"scene", "urban"},
                   {"trajectory", "loop 200 m"},
                   {"seed", 5},
                   {"store", shared_store ? "postgresql (given by --store)" : "sqlite (WAL)"},
                   {"replicas", replicas},
                   {"transport_memory_mb", transport_mb.empty() ? "default (1024)" : transport_mb},
                   {"server", "waymarkd child process, 127.0.0.1"}};
  j["points_per_scan"] = points_per_scan;
  std::size_t due_total = 0, sent_total = 0, acked_total = 0, failed_total = 0, points_total = 0;
  double behind_worst = 0.0;
  std::size_t behind_sessions = 0;
  nlohmann::ordered_json per_session = nlohmann::ordered_json::array();
  for (const SessionStats& st : stats) {
    due_total += st.due;
    sent_total += st.sent;
    acked_total += st.acked;
    failed_total += st.failed;
    points_total += st.points;
    behind_worst = std::max(behind_worst, st.behind_max_s);
    // Falling behind: an ack more than a second after its sweep, or sweeps not sent.
    if (st.behind_max_s > 1.0 || st.sent < st.due) ++behind_sessions;
    nlohmann::ordered_json one = {{"due", st.due},
                                  {"sent", st.sent},
                                  {"acked", st.acked},
                                  {"failed", st.failed},
                                  {"behind_max_s", st.behind_max_s}};
    if (!st.error.empty()) one["error"] = st.error;
    per_session.push_back(one);
  }
  j["scans_due"] = due_total;
  j["scans_sent"] = sent_total;
  j["scans_acked"] = acked_total;
  j["scans_failed"] = failed_total;  // odometry failed (the pose is a prediction)
  j["sessions_behind"] = behind_sessions;
  j["behind_max_s"] = behind_worst;
  j["latency_ms_p50"] = bench::percentile(latency_ms, 0.5);
  j["latency_ms_p99"] = bench::percentile(latency_ms, 0.99);
  j["server_odometry_ms_p50"] = bench::percentile(odometry_ms, 0.5);
  j["server_odometry_ms_p99"] = bench::percentile(odometry_ms, 0.99);
  j["points_per_s"] = static_cast<double>(points_total) / elapsed;
  j["scans_per_s"] = static_cast<double>(acked_total) / elapsed;
  j["elapsed_s"] = elapsed;
  j["server_peak_rss_mb"] = std::max(rss_hwm, rss_peak_sampled.load());
  j["server_drain_s"] = drain_s;  // -1: killed after 60 s of draining
  j["server_cpu_s"] = cpu_total;  // all replicas, user + system, sensor start to last ack
  j["server_cpu_ms_per_scan"] =
      acked_total > 0 ? cpu_total * 1000.0 / static_cast<double>(acked_total) : 0.0;
  j["per_replica"] = per_replica;
  j["per_session"] = per_session;
  j["peer"] = {{"name", "in-process MapBuilder (no network), one session"},
               {"ms_per_scan_p50", bench::percentile(peer_ms, 0.5)},
               {"ms_per_scan_p99", bench::percentile(peer_ms, 0.99)}};
  j["load_average_1min_before"] = load_before;
  j["load_average_1min_after"] = bench::load_average();
  std::cout << j.dump(2) << std::endl;
  std::error_code ec;
  std::filesystem::remove_all(dir, ec);
  return 0;
}
