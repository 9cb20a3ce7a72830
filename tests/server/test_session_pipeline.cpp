// The session worker (server/session_pipeline.hpp) on the in-process facade:
// scans run in order, the queue never holds more than its capacity (the
// reader blocks instead: backpressure), and a failure stops the worker and
// reaches the caller.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <thread>

#include "mapping/map_builder.hpp"
#include "rpc_error.hpp"
#include "server_test_support.hpp"
#include "session_pipeline.hpp"

namespace waymark::server {
namespace {

class ServerSessionPipeline : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { drive_ = new test::SimulatedDrive(10); }
  static void TearDownTestSuite() {
    delete drive_;
    drive_ = nullptr;
  }
  static inline test::SimulatedDrive* drive_ = nullptr;
  test::TempDir dir_;
};

TEST_F(ServerSessionPipeline, ScansRunInOrderAndTheQueueStaysBounded) {
  mapping::MapBuilder builder(mapping::store_factory("sqlite:" + dir_.file("store.db")));
  const map::MapInfo site = builder.open_map("site");
  auto session = builder.open_session(site.id, "run");
  std::vector<std::int64_t> order;
  constexpr std::size_t kCapacity = 2;
  SessionPipeline pipeline(*session, kCapacity,
                           [&](const mapping::ScanResult& result, const ScanItem&) {
                             order.push_back(result.sequence);
                             // A slow consumer: the reader must wait for it.
                             std::this_thread::sleep_for(std::chrono::milliseconds(30));
                           });
  std::size_t most_pending = 0;
  const std::size_t n = drive_->sequence().size();
  const auto t0 = std::chrono::steady_clock::now();
  for (std::size_t i = 0; i < n; ++i) {
    ASSERT_TRUE(pipeline.push(ScanItem{drive_->sequence().read(i).cloud, {}, std::nullopt}));
    most_pending = std::max(most_pending, pipeline.pending());
  }
  const double pushing_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  pipeline.finish();
  EXPECT_LE(most_pending, kCapacity + 1);  // the queue plus the scan being processed
  // Pushing n scans through a queue of 2 took at least (n - 3) consumer waits.
  EXPECT_GE(pushing_s, 0.03 * static_cast<double>(n - kCapacity - 1));
  ASSERT_EQ(order.size(), n);
  for (std::size_t i = 0; i < n; ++i) EXPECT_EQ(order[i], static_cast<std::int64_t>(i));
}

TEST_F(ServerSessionPipeline, AScanSkippingAheadStopsTheWorkerWithFailedPrecondition) {
  mapping::MapBuilder builder(mapping::store_factory("sqlite:" + dir_.file("store.db")));
  const map::MapInfo site = builder.open_map("site");
  auto session = builder.open_session(site.id, "run");
  std::atomic<int> done{0};
  SessionPipeline pipeline(*session, 4,
                           [&](const mapping::ScanResult&, const ScanItem&) { ++done; });
  ScanItem first{drive_->sequence().read(0).cloud, {}, std::nullopt};
  first.extras.sequence = 0;
  ASSERT_TRUE(pipeline.push(std::move(first)));
  ScanItem gap{drive_->sequence().read(1).cloud, {}, std::nullopt};
  gap.extras.sequence = 5;
  pipeline.push(std::move(gap));
  try {
    pipeline.finish();
    FAIL() << "a sequence gap was accepted";
  } catch (const RpcError& e) {
    EXPECT_EQ(e.code(), grpc::StatusCode::FAILED_PRECONDITION);
    EXPECT_NE(std::string(e.what()).find("expects 1"), std::string::npos) << e.what();
  }
  EXPECT_EQ(done.load(), 1);
  // After a failure the pipeline takes nothing more.
  EXPECT_FALSE(pipeline.push(ScanItem{drive_->sequence().read(2).cloud, {}, std::nullopt}));
}

}  // namespace
}  // namespace waymark::server
