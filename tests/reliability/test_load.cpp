// The load test (bounded in time and count, loopback only): waymarkd as a
// child process takes, at the same time, well-behaved streaming clients, a
// client that streams a burst of scans far faster than a session maps them,
// clients that vanish mid-stream (the call cancelled, the connection gone),
// and clients that never read a byte. Every well-behaved scan must be
// acknowledged durable, the burst in order with none lost, the vanished
// sessions free again, the server's peak resident set bounded; then SIGTERM
// drains and the server exits 0 within its drain bound. The counts and the
// peak RSS go to the reliability summary.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "raw_http2.hpp"
#include "server_test_support.hpp"
#include "test_support.hpp"
#include "waymark_client.hpp"

namespace waymark::test {
namespace {

namespace pb = ::waymark::v1;
using namespace std::chrono_literals;

constexpr int kSteadyClients = 6;
constexpr int kScansEach = 6;
constexpr int kBurstScans = 40;  // sent without waiting: the session queue holds 8
constexpr int kVanishing = 3;
constexpr int kDeaf = 2;
// The server's peak resident set with all of the above (64k-point scans of
// an HDL-32 drive): about 300 MB measured; twice that is a leak or an
// unbounded queue.
#if defined(__SANITIZE_ADDRESS__)
#define WAYMARK_UNDER_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define WAYMARK_UNDER_ASAN 1
#endif
#endif
#ifdef WAYMARK_UNDER_ASAN
// ASan's shadow and redzones about double the heap, and its quarantine keeps
// up to 256 MB of freed memory.
constexpr double kPeakRssBoundMb = 2.0 * 900.0 + 256.0;
#else
constexpr double kPeakRssBoundMb = 900.0;
#endif

double status_mb(pid_t pid, const std::string& field) {
  std::ifstream status("/proc/" + std::to_string(pid) + "/status");
  std::string key;
  while (status >> key) {
    if (key == field) {
      double kb = 0;
      status >> kb;
      return kb / 1024.0;
    }
  }
  return 0.0;
}

client::Client client_at(const std::string& address, const std::string& key) {
  client::ClientOptions options;
  options.address = address;
  options.key = key;
  options.timeout_s = 120.0;
  return client::Client(options);
}

void append_summary(const std::string& line) {
  std::cout << line << std::endl;
  if (const char* path = std::getenv("WAYMARK_RELIABILITY_SUMMARY")) {
    std::ofstream(path, std::ios::app) << line << "\n";
  }
}

std::string start_bytes(const std::string& map, const std::string& session) {
  pb::StreamScansRequest start;
  start.mutable_start()->set_map(map);
  start.mutable_start()->set_session(session);
  return RawHttp2::grpc_message(start.SerializeAsString());
}

TEST(Load, ManyClientsBurstsVanishingAndDeafClientsThenSigtermDrains) {
  TempDir dir;
  const std::string store = "sqlite:" + dir.file("store.db");
  const Keys keys = make_keys(store);
  const SimulatedDrive drive(kScansEach);
  std::vector<PointCloud> scans;
  for (std::size_t i = 0; i < drive.sequence().size(); ++i)
    scans.push_back(drive.sequence().read(i).cloud);
  ServerProcess server(store, "3");
  client_at(server.address(), keys.acme_ingest).open_map("site");
  const auto start = std::chrono::steady_clock::now();

  // Deaf clients: a watcher and a streamer that never open their receive
  // window, for the whole test.
  const std::vector<std::pair<std::uint16_t, std::uint32_t>> no_window = {
      {RawHttp2::kSettingsInitialWindowSize, 0}};
  std::vector<std::unique_ptr<RawHttp2>> deaf;
  std::vector<std::uint32_t> deaf_calls;
  for (int i = 0; i < kDeaf; ++i) {
    deaf.push_back(std::make_unique<RawHttp2>(server.port(), no_window));
    const std::uint32_t call =
        deaf.back()->start_call("/waymark.v1.MapService/StreamScans", keys.acme_ingest);
    pb::StreamScansRequest scan;
    *scan.mutable_scan() = client::scan_message(scans[0], {});
    std::string bytes = start_bytes("site", "deaf-" + std::to_string(i));
    for (int k = 0; k < 3; ++k) bytes += RawHttp2::grpc_message(scan.SerializeAsString());
    deaf.back()->send_data(call, bytes, false, 5s);
    deaf_calls.push_back(call);
  }

  std::atomic<double> peak_sampled{0.0};
  std::atomic<bool> running{true};
  std::thread sampler([&] {
    while (running) {
      peak_sampled = std::max(peak_sampled.load(), status_mb(server.pid(), "VmRSS:"));
      std::this_thread::sleep_for(50ms);
    }
  });

  std::atomic<int> steady_durable{0}, steady_errors{0};
  std::vector<std::thread> clients;
  for (int c = 0; c < kSteadyClients; ++c) {
    clients.emplace_back([&, c] {
      try {
        client::Client ingest = client_at(server.address(), keys.acme_ingest);
        auto session = ingest.open_session("site", "steady-" + std::to_string(c));
        for (const PointCloud& scan : scans) {
          const client::RemoteScanResult r = session->add_scan(scan);
          steady_durable += r.durable && r.error.empty() ? 1 : 0;
        }
        session->close();
      } catch (const client::ClientError& e) {
        ++steady_errors;
        ADD_FAILURE() << "steady client " << c << ": " << e.what();
      }
    });
  }

  // The burst: 40 scans pipelined as fast as the transport takes them.
  // The burst cycles through the drive's scans, so odometry may fail on the
  // jump back to the first: every scan must still be answered, in order.
  std::atomic<int> burst_acked{0}, burst_in_order{1};
  std::string burst_error;
  clients.emplace_back([&] {
    try {
      client::Client ingest = client_at(server.address(), keys.acme_ingest);
      auto session = ingest.open_session("site", "burst");
      std::thread sender([&] {
        for (int i = 0; i < kBurstScans; ++i) {
          client::RemoteScanExtras extras;
          extras.sequence = i;
          session->send(scans[static_cast<std::size_t>(i) % scans.size()], extras);
        }
      });
      for (int i = 0; i < kBurstScans; ++i) {
        const auto ack = session->next_ack();
        if (!ack) break;
        if (ack->sequence != i) burst_in_order = 0;
        ++burst_acked;
        if (!ack->error.empty() && burst_error.empty()) burst_error = ack->error;
      }
      sender.join();
      session->close();
    } catch (const client::ClientError& e) {
      ADD_FAILURE() << "burst client: " << e.what();
    }
  });

  // Vanishing clients: two scans on the wire, then the call is cancelled
  // and the channel dropped, as when a robot loses its link.
  for (int v = 0; v < kVanishing; ++v) {
    clients.emplace_back([&, v] {
      auto channel = grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials());
      auto stub = pb::MapService::NewStub(channel);
      grpc::ClientContext context;
      context.AddMetadata("authorization", "Bearer " + keys.acme_ingest);
      auto stream = stub->StreamScans(&context);
      pb::StreamScansRequest request;
      request.mutable_start()->set_map("site");
      request.mutable_start()->set_session("vanish-" + std::to_string(v));
      stream->Write(request);
      for (int i = 0; i < 2; ++i) {
        pb::StreamScansRequest scan;
        *scan.mutable_scan() = client::scan_message(scans[static_cast<std::size_t>(i)], {});
        stream->Write(scan);
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(100 * v));
      context.TryCancel();
      stream->Finish();
    });
  }
  for (std::thread& t : clients) t.join();

  // The vanished sessions are free again (bounded wait): each reopens.
  int reopened = 0;
  for (int v = 0; v < kVanishing; ++v) {
    const auto give_up = std::chrono::steady_clock::now() + 30s;
    for (;;) {
      try {
        auto session = client_at(server.address(), keys.acme_ingest)
                           .open_session("site", "vanish-" + std::to_string(v));
        session->close();
        ++reopened;
        break;
      } catch (const client::ClientError& e) {
        if (std::chrono::steady_clock::now() > give_up) {
          ADD_FAILURE() << "vanish-" << v << " still held after 30 s: " << e.what();
          break;
        }
        std::this_thread::sleep_for(200ms);
      }
    }
  }
  const double busy_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  for (std::size_t i = 0; i < deaf.size(); ++i) {
    EXPECT_EQ(deaf[i]->data_bytes_received(deaf_calls[i]), 0u) << "a deaf client was sent data";
  }

  running = false;
  sampler.join();
  const double peak_mb = std::max(status_mb(server.pid(), "VmHWM:"), peak_sampled.load());
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(server.stop(SIGTERM, 30.0), 0) << "SIGTERM did not drain and exit 0";
  const double drain_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  EXPECT_EQ(steady_durable.load(), kSteadyClients * kScansEach);
  EXPECT_EQ(steady_errors.load(), 0);
  EXPECT_EQ(burst_acked.load(), kBurstScans) << burst_error;
  EXPECT_EQ(burst_in_order.load(), 1) << "burst acks out of order";
  EXPECT_EQ(reopened, kVanishing);
  EXPECT_LT(peak_mb, kPeakRssBoundMb);
  EXPECT_LT(drain_s, 3.0 + 7.0) << "the drain took " << drain_s << " s with --drain-seconds 3";
  char line[400];
  std::snprintf(line, sizeof line,
                "load: %d steady clients x %d scans (%d durable), burst %d/%d acked in order, "
                "%d vanished and reopened, %d deaf; %.0f s; peak RSS %.0f MB; SIGTERM drained "
                "in %.1f s",
                kSteadyClients, kScansEach, steady_durable.load(), burst_acked.load(), kBurstScans,
                reopened, kDeaf, busy_s, peak_mb, drain_s);
  append_summary(line);
}

}  // namespace
}  // namespace waymark::test
