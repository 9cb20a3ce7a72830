// The per-session scans-per-second limit against a real server in this
// process on 127.0.0.1 (SQLite store, simulated HDL-32 scans): a stream over
// the rate gets its extra scans refused with RESOURCE_EXHAUSTED and goes on;
// one at the rate with jitter is never refused; what is refused is not
// stored and what is acknowledged is; an upload is held to the rate instead;
// waymarkd's flags set the limit that sessions are told.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <sys/wait.h>

#include <chrono>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <mutex>
#include <random>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "cloud/sequence.hpp"
#include "map/map_store.hpp"
#include "server.hpp"
#include "server_test_support.hpp"
#include "test_support.hpp"
#include "waymark_client.hpp"

namespace waymark::server {
namespace {

using Clock = std::chrono::steady_clock;
namespace pb = ::waymark::v1;

class ServerRateTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { drive_ = new test::SimulatedDrive(24); }
  static void TearDownTestSuite() {
    delete drive_;
    drive_ = nullptr;
  }

  void start(double per_second, double burst) {
    store_uri_ = "sqlite:" + dir_.file("store.db");
    keys_ = test::make_keys(store_uri_);
    ServerOptions options;
    options.grpc_address = "127.0.0.1:0";
    options.store_uri = store_uri_;
    options.drain_seconds = 2.0;
    options.limits.max_scans_per_second = per_second;
    options.limits.scan_burst = burst;
    server_ = std::make_unique<WaymarkServer>(options);
    server_->start();
  }
  void TearDown() override {
    if (server_) server_->shutdown();
  }

  client::Client client() {
    client::ClientOptions options;
    options.address = "127.0.0.1:" + std::to_string(server_->port());
    options.key = keys_.acme_ingest;
    return client::Client(options);
  }

  // Scan i of the drive with a timestamp that names it in the store.
  static PointCloud scan(std::size_t i) {
    PointCloud cloud = drive_->sequence().read(i % drive_->sequence().size()).cloud;
    cloud.timestamp = 1000.0 + static_cast<double>(i);
    return cloud;
  }

  // The timestamps of the session's stored scans, by sequence.
  std::vector<double> stored_stamps(const std::string& map, const std::string& session) {
    auto store = map::open_map_store(store_uri_);
    const map::MapInfo m = *store->find_map(map);
    std::vector<double> stamps;
    for (const map::SessionInfo& s : store->list_sessions(m.id)) {
      if (s.name != session) continue;
      for (const map::ScanPose& p : store->list_scans(s.id)) {
        EXPECT_EQ(p.sequence, static_cast<std::int64_t>(stamps.size())) << "a gap in sequences";
        stamps.push_back(p.timestamp);
      }
    }
    return stamps;
  }

  static inline test::SimulatedDrive* drive_ = nullptr;
  test::TempDir dir_;
  std::string store_uri_;
  test::Keys keys_;
  std::unique_ptr<WaymarkServer> server_;
};

TEST_F(ServerRateTest, AStreamOverTheRateHasItsExtraScansRefusedAndGoesOn) {
  start(2.0, 2.0);
  client::Client c = client();
  c.open_map("site");
  auto session = c.open_session("site", "fast");
  EXPECT_EQ(session->info().max_scans_per_second(), 2.0);
  EXPECT_EQ(session->info().scan_burst(), 2.0);
  // 12 scans at once: the burst's 2 go through, most of the rest come within
  // the same instant and are over the rate.
  constexpr std::size_t kBurst = 12;
  for (std::size_t i = 0; i < kBurst; ++i) session->send(scan(i));
  std::vector<double> accepted;
  std::size_t refused = 0;
  for (std::size_t i = 0; i < kBurst; ++i) {
    const std::optional<client::RemoteScanResult> ack = session->next_ack();
    ASSERT_TRUE(ack) << "the stream ended at ack " << i;
    if (ack->refused) {
      ++refused;
      EXPECT_EQ(ack->sequence, -1);
      EXPECT_FALSE(ack->durable);
      EXPECT_EQ(ack->error.rfind("RESOURCE_EXHAUSTED: scan ", 0), 0u) << ack->error;
      EXPECT_NE(ack->error.find("over the session's limit of 2 scans a second"), std::string::npos)
          << ack->error;
      EXPECT_NE(ack->error.find("send at most 2 scans a second"), std::string::npos) << ack->error;
      continue;
    }
    EXPECT_TRUE(ack->durable) << ack->error;
    EXPECT_EQ(ack->sequence, static_cast<std::int64_t>(accepted.size()));
    accepted.push_back(1000.0 + static_cast<double>(i));
  }
  EXPECT_GE(accepted.size(), 2u);
  EXPECT_GE(refused, 5u) << "12 scans in an instant against 2 a second";
  // The stream stays usable: a scan a period after the last ack is taken
  // (the bucket has refilled by then however late the server reads it).
  for (std::size_t i = kBurst; i < kBurst + 2; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1000));  // two periods of 2 Hz
    const client::RemoteScanResult r = session->add_scan(scan(i));
    EXPECT_FALSE(r.refused) << r.error;
    EXPECT_TRUE(r.durable) << r.error;
    accepted.push_back(1000.0 + static_cast<double>(i));
  }
  session->close();
  // Nothing refused was stored, nothing acknowledged is missing.
  EXPECT_EQ(stored_stamps("site", "fast"), accepted);
}

TEST_F(ServerRateTest, AStreamAtTheRateWithJitterIsNeverRefused) {
  // 5 Hz with a burst of 5: arrivals may be up to 0.4 s early or late.
  start(5.0, 5.0);
  client::Client c = client();
  c.open_map("site");
  auto session = c.open_session("site", "steady");
  constexpr std::size_t kScans = 20;
  std::mt19937 random(11);
  std::uniform_real_distribution<double> jitter(-0.1, 0.1);
  std::vector<double> offsets;
  for (std::size_t i = 0; i < kScans; ++i) offsets.push_back(jitter(random));
  const Clock::time_point t0 = Clock::now() + std::chrono::milliseconds(200);
  std::exception_ptr send_failure;
  std::thread sender([&] {
    try {
      for (std::size_t i = 0; i < kScans; ++i) {
        const PointCloud cloud = scan(i);
        std::this_thread::sleep_until(
            t0 + std::chrono::duration_cast<Clock::duration>(
                     std::chrono::duration<double>(static_cast<double>(i) / 5.0 + offsets[i])));
        session->send(cloud);
      }
    } catch (...) {
      send_failure = std::current_exception();
    }
  });
  std::size_t refused = 0, durable = 0, acks = 0;
  while (acks < kScans) {
    const std::optional<client::RemoteScanResult> ack = session->next_ack();
    if (!ack) break;
    ++acks;
    if (ack->refused) {
      ++refused;
      ADD_FAILURE() << ack->error;
    }
    durable += ack->durable ? 1 : 0;
  }
  sender.join();
  ASSERT_FALSE(send_failure);
  session->close();
  EXPECT_EQ(acks, kScans);
  EXPECT_EQ(refused, 0u);
  EXPECT_EQ(durable, kScans);
  EXPECT_EQ(stored_stamps("site", "steady").size(), kScans);
}

TEST_F(ServerRateTest, AnUploadIsHeldToTheRateAndNothingIsRefused) {
  start(4.0, 2.0);
  client::Client c = client();
  c.open_map("site");
  constexpr std::size_t kScans = 8;
  const Clock::time_point t0 = Clock::now();
  const client::UploadOutcome outcome =
      c.upload("site", "batch", {}, kScans, [](std::size_t i) { return scan(i); });
  const double seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  EXPECT_EQ(outcome.sent, kScans);
  EXPECT_EQ(outcome.reply.session().last_durable_sequence(), static_cast<std::int64_t>(kScans) - 1);
  EXPECT_EQ(stored_stamps("site", "batch").size(), kScans);
  // 2 at once, then 4 a second: the last of 8 is taken 1.5 s after the first.
  EXPECT_GE(seconds, 1.4) << "the upload was not held to 4 scans a second";
}

TEST(ServerRateFlags, WaymarkdTellsSessionsItsLimitAndRefusesABadOne) {
  test::TempDir dir;
  const std::string store = "sqlite:" + dir.file("store.db");
  const test::Keys keys = test::make_keys(store);
  {
    test::ServerProcess server(store, "3", {"--max-scan-rate", "12.5", "--scan-burst", "7"});
    client::ClientOptions options;
    options.address = server.address();
    options.key = keys.acme_ingest;
    client::Client c(options);
    c.open_map("site");
    const pb::SessionInfo info = c.session_info("site", "robot");
    EXPECT_EQ(info.max_scans_per_second(), 12.5);
    EXPECT_EQ(info.scan_burst(), 7.0);
  }
  // A bad value is bad usage: exit 2 with the flag named, before the store is opened.
  const std::string err = dir.file("err");
  const int status =
      std::system(("'" + std::string(WAYMARKD_PATH) + "' --grpc 127.0.0.1:0 --store " + store +
                   " --max-scan-rate -1 >/dev/null 2>'" + err + "'")
                      .c_str());
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 2);
  std::ifstream in(err);
  std::ostringstream read;
  read << in.rdbuf();
  const std::string text = read.str();
  EXPECT_NE(text.find("--max-scan-rate must be a number of scans a second"), std::string::npos)
      << text;
}

}  // namespace
}  // namespace waymark::server
