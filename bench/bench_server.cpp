// bench_server: N sessions stream simulated scans to an in-process waymarkd
// over gRPC on 127.0.0.1 at a sensor's rate for a bounded time; prints the
// send-to-acknowledgement latency (p50, p99), how far acks fell behind the
// schedule, points per second and the process's peak RSS, beside the peer:
// the same scans through the in-process facade (core/mapping), no network.
//
//   bench_server [--sessions N] [--seconds S] [--rate HZ] [--frames F]
//
// Bounded: each session stops after S seconds of sending (at most
// S * rate scans), then waits for its acknowledgements; a drive is played
// forward then backward so odometry sees one continuous path.
#include <sys/resource.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <mutex>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "auth/api_key.hpp"
#include "bench_support.hpp"
#include "cloud/sequence.hpp"
#include "map/map_store.hpp"
#include "mapping/map_builder.hpp"
#include "server.hpp"
#include "sim/simulator.hpp"
#include "waymark_client.hpp"

namespace {

using Clock = std::chrono::steady_clock;
using namespace waymark;

double arg(int argc, char** argv, const std::string& name, double fallback) {
  for (int i = 1; i + 1 < argc; ++i) {
    if (argv[i] == "--" + name) return std::atof(argv[i + 1]);
  }
  return fallback;
}

double peak_rss_mb() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return static_cast<double>(usage.ru_maxrss) / 1024.0;  // kilobytes on Linux
}

// Frame k of a forward-then-backward play of n frames.
std::size_t play(std::size_t k, std::size_t n) {
  if (n < 2) return 0;
  const std::size_t period = 2 * (n - 1);
  const std::size_t r = k % period;
  return r < n ? r : period - r;
}

}  // namespace

int main(int argc, char** argv) {
  const int sessions = std::max(1, static_cast<int>(arg(argc, argv, "sessions", 4)));
  const double seconds = std::clamp(arg(argc, argv, "seconds", 15.0), 1.0, 600.0);
  const double rate = std::clamp(arg(argc, argv, "rate", 10.0), 0.1, 100.0);
  const long frames = std::clamp(static_cast<long>(arg(argc, argv, "frames", 30)), 2L, 1000L);

  char tmpl[] = "/tmp/bench-server-XXXXXX";
  if (!mkdtemp(tmpl)) return 1;
  const std::string dir = tmpl;
  sim::SimConfig config;
  config.scene = "urban";
  config.sensor = "hdl32";
  config.trajectory = "loop";
  config.length_m = 200.0;
  config.max_frames = frames;
  config.seed = 5;
  config.out = dir + "/drive";
  sim::run_simulation(config, nullptr);
  const io::ScanSequence sequence(config.out);
  std::vector<PointCloud> scans;
  std::size_t points_per_scan = 0;
  for (std::size_t i = 0; i < sequence.size(); ++i) {
    scans.push_back(sequence.read(i).cloud);
    points_per_scan += scans.back().size();
  }
  points_per_scan /= std::max<std::size_t>(1, scans.size());

  // The peer: one session through the in-process facade, the same scans.
  std::vector<double> peer_ms;
  {
    mapping::MapBuilder builder(mapping::store_factory("sqlite:" + dir + "/peer.db"));
    const map::MapInfo site = builder.open_map("peer");
    auto session = builder.open_session(site.id, "peer");
    for (const PointCloud& scan : scans) {
      const auto t = Clock::now();
      session->add_scan(scan);
      peer_ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t).count());
    }
    session->close();
  }

  const std::string store = "sqlite:" + dir + "/server.db";
  std::string key;
  {
    auto s = map::open_map_store(store);
    const auto tenant = s->create_tenant("bench");
    const auth::NewKey made = auth::make_api_key(tenant.id, map::KeyRole::kIngest);
    s->add_api_key(made.record);
    key = made.key;
  }
  server::ServerOptions options;
  options.grpc_address = "127.0.0.1:0";
  options.store_uri = store;
  server::WaymarkServer server(options);
  server.start();
  client::ClientOptions client_options;
  client_options.address = "127.0.0.1:" + std::to_string(server.port());
  client_options.key = key;
  client::Client(client_options).open_map("bench");

  std::mutex mutex;
  std::vector<double> latency_ms;
  double behind_max_s = 0.0;
  std::atomic<std::size_t> sent{0}, acked{0}, acked_points{0};
  const Clock::time_point t0 = Clock::now();
  std::vector<std::thread> threads;
  for (int s = 0; s < sessions; ++s) {
    threads.emplace_back([&, s] {
      client::Client c(client_options);
      auto session = c.open_session("bench", "session-" + std::to_string(s));
      const std::size_t count = static_cast<std::size_t>(seconds * rate);
      std::vector<Clock::time_point> due(count), at(count);
      std::thread sender([&] {
        for (std::size_t k = 0; k < count; ++k) {
          due[k] = t0 + std::chrono::duration_cast<Clock::duration>(
                            std::chrono::duration<double>(static_cast<double>(k) / rate));
          std::this_thread::sleep_until(due[k]);
          {
            const std::lock_guard lock(mutex);
            at[k] = Clock::now();
          }
          session->send(scans[play(k, scans.size())]);
          ++sent;
        }
      });
      for (std::size_t k = 0; k < count; ++k) {
        const auto r = session->next_ack();
        if (!r) break;
        const Clock::time_point now = Clock::now();
        const std::lock_guard lock(mutex);
        latency_ms.push_back(std::chrono::duration<double, std::milli>(now - at[k]).count());
        behind_max_s = std::max(behind_max_s, std::chrono::duration<double>(now - due[k]).count());
        ++acked;
        acked_points += scans[play(k, scans.size())].size();
      }
      sender.join();
      session->close();
    });
  }
  for (std::thread& t : threads) t.join();
  const double elapsed = std::chrono::duration<double>(Clock::now() - t0).count();
  server.shutdown();

  nlohmann::ordered_json j;
  j["bench"] = "server";
  j["sessions"] = sessions;
  j["seconds"] = seconds;
  j["rate_hz"] = rate;
  j["points_per_scan"] = points_per_scan;
  j["scans_sent"] = sent.load();
  j["scans_acked"] = acked.load();
  j["latency_ms_p50"] = bench::percentile(latency_ms, 0.5);
  j["latency_ms_p99"] = bench::percentile(latency_ms, 0.99);
  j["behind_max_s"] = behind_max_s;
  j["points_per_s"] = static_cast<double>(acked_points.load()) / elapsed;
  j["elapsed_s"] = elapsed;
  j["peak_rss_mb"] = peak_rss_mb();
  j["peer"] = {{"name", "in-process MapBuilder (no network), one session"},
               {"ms_per_scan_p50", bench::percentile(peer_ms, 0.5)},
               {"ms_per_scan_p99", bench::percentile(peer_ms, 0.99)}};
  j["load_average"] = bench::load_average();
  std::cout << j.dump(2) << std::endl;
  std::error_code ec;
  std::filesystem::remove_all(dir, ec);
  return 0;
}
