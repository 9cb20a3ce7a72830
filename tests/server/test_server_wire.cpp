// Bad input over the wire, against a real waymarkd on 127.0.0.1: bytes that
// are not protobuf, a message that declares 2 GiB, a stream that stops in
// the middle of a message, scans for sessions that are not open, and clients
// that never read. Each gets a precise answer, the server goes on serving
// everybody else, and it still drains on SIGTERM within its bound.
#include <grpcpp/generic/generic_stub.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <chrono>
#include <cstdlib>
#include <fstream>
#include <future>
#include <iostream>
#include <memory>
#include <string>
#include <thread>

#include "raw_http2.hpp"
#include "server.hpp"
#include "server_test_support.hpp"
#include "test_support.hpp"
#include "waymark_client.hpp"

namespace waymark::server {
namespace {

// How far the resident set may grow while a 2 GiB message is refused. Under
// AddressSanitizer freed memory waits in a quarantine (256 MiB by default)
// before it is reused, so the same bound is that much looser there.
#if defined(__SANITIZE_ADDRESS__)
constexpr std::size_t kRssMargin = std::size_t{160 + 256} << 20;
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
constexpr std::size_t kRssMargin = std::size_t{160 + 256} << 20;
#else
constexpr std::size_t kRssMargin = std::size_t{160} << 20;
#endif
#else
constexpr std::size_t kRssMargin = std::size_t{160} << 20;
#endif

using client::Client;
using client::ClientError;
using test::RawHttp2;
using namespace std::chrono_literals;
namespace pb = ::waymark::v1;

constexpr const char* kStreamScans = "/waymark.v1.MapService/StreamScans";
constexpr const char* kWatchMap = "/waymark.v1.MapService/WatchMap";
constexpr int kResourceExhausted = 8;

// This process's resident set in bytes (the in-process server's included).
std::size_t resident_bytes() {
  std::ifstream status("/proc/self/status");
  std::string key;
  while (status >> key) {
    if (key == "VmRSS:") {
      std::size_t kb = 0;
      status >> kb;
      return kb * 1024;
    }
    status.ignore(1 << 12, '\n');
  }
  return 0;
}

std::string start_message(const std::string& map, const std::string& session) {
  pb::StreamScansRequest start;
  start.mutable_start()->set_map(map);
  start.mutable_start()->set_session(session);
  return RawHttp2::grpc_message(start.SerializeAsString());
}

client::Client client_at(const std::string& address, const std::string& key) {
  client::ClientOptions options;
  options.address = address;
  options.key = key;
  return Client(options);
}

grpc::StatusCode code_of(const std::function<void()>& call) {
  try {
    call();
  } catch (const ClientError& e) {
    return e.code();
  }
  return grpc::StatusCode::OK;
}

class ServerWireTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { drive_ = new test::SimulatedDrive(8); }
  static void TearDownTestSuite() {
    delete drive_;
    drive_ = nullptr;
  }

  void SetUp() override {
    store_uri_ = "sqlite:" + dir_.file("store.db");
    keys_ = test::make_keys(store_uri_);
    ServerOptions options;
    options.grpc_address = "127.0.0.1:0";
    options.store_uri = store_uri_;
    options.retile_idle_seconds = 0.2;
    options.drain_seconds = 2.0;
    server_ = std::make_unique<WaymarkServer>(options);
    server_->start();
    address_ = "127.0.0.1:" + std::to_string(server_->port());
  }
  void TearDown() override { server_->shutdown(); }

  // The server still does real work for a well-behaved client.
  void expect_serving_others(const std::string& session) {
    Client ingest = client_at(address_, keys_.acme_ingest);
    ingest.open_map("site");
    auto stream = ingest.open_session("site", session);
    const client::RemoteScanResult r = stream->add_scan(drive_->sequence().read(0).cloud);
    EXPECT_TRUE(r.durable) << r.error;
    stream->close();
  }

  static inline test::SimulatedDrive* drive_ = nullptr;
  test::TempDir dir_;
  std::string store_uri_;
  test::Keys keys_;
  std::unique_ptr<WaymarkServer> server_;
  std::string address_;
};

TEST_F(ServerWireTest, ServerWireMalformedProtobufGetsAStatusAndTheServerServesOn) {
  {  // A unary call whose request bytes are no protobuf (a truncated varint).
    auto channel = grpc::CreateChannel(address_, grpc::InsecureChannelCredentials());
    grpc::GenericStub stub(channel);
    grpc::ClientContext context;
    context.AddMetadata("authorization", "Bearer " + keys_.acme_ingest);
    context.set_deadline(std::chrono::system_clock::now() + 30s);
    const std::string garbage = "\x0a\xff\xff\xff\xff\xff\xff\xff\xff\xff\xff";
    grpc::Slice slice(garbage);
    const grpc::ByteBuffer request(&slice, 1);
    grpc::ByteBuffer reply;
    std::promise<grpc::Status> done;
    stub.UnaryCall(&context, "/waymark.v1.MapService/CreateMap", grpc::StubOptions(), &request,
                   &reply, [&](grpc::Status status) { done.set_value(std::move(status)); });
    const grpc::Status status = done.get_future().get();
    // gRPC itself refuses it before our handler runs: INTERNAL, "failed to parse".
    EXPECT_EQ(status.error_code(), grpc::StatusCode::INTERNAL) << status.error_message();
  }
  {  // The same in the middle of a stream: the scans before it stay acknowledged.
    RawHttp2 wire(server_->port());
    const std::uint32_t call = wire.start_call(kStreamScans, keys_.acme_ingest);
    pb::StreamScansRequest scan;
    *scan.mutable_scan() = client::scan_message(drive_->sequence().read(0).cloud, {});
    const std::string bytes = start_message("site", "garbled") +
                              RawHttp2::grpc_message(scan.SerializeAsString()) +
                              RawHttp2::grpc_message("\x12\xff\xff\xff\xff\xff\xff\xff\xff\xff");
    Client ingest = client_at(address_, keys_.acme_ingest);
    ingest.open_map("site");
    ASSERT_EQ(wire.send_data(call, bytes, false), bytes.size());
    ASSERT_TRUE(wire.wait_stream_end(call, 60s)) << "the server never answered the garbled stream";
    EXPECT_EQ(ingest.session_info("site", "garbled").next_sequence(), 1)
        << "the scan before the garbage is lost";
  }
  expect_serving_others("after-garbage");
}

TEST_F(ServerWireTest, ServerWireTwoGigabyteDeclaredMessageIsRefusedWithoutBufferingIt) {
  // This server takes messages of up to 16 MiB; its transport may hold 64 MiB.
  server_->shutdown();
  ServerOptions options;
  options.grpc_address = "127.0.0.1:0";
  options.store_uri = store_uri_;
  options.limits.max_message_bytes = std::size_t{16} << 20;
  options.transport_memory_bytes = std::size_t{64} << 20;
  server_ = std::make_unique<WaymarkServer>(options);
  server_->start();
  address_ = "127.0.0.1:" + std::to_string(server_->port());

  const std::size_t rss_before = resident_bytes();
  RawHttp2 wire(server_->port());
  const std::uint32_t call = wire.start_call(kStreamScans, keys_.acme_ingest);
  // The prefix declares 2^31 bytes; then as much as the server lets us send
  // in ten seconds (at most 256 MiB, 1 MiB at a time), then we stall.
  constexpr std::size_t kMost = std::size_t{256} << 20;
  const std::string chunk(std::size_t{1} << 20, 'x');
  std::size_t sent = wire.send_data(call, RawHttp2::grpc_prefix(0x80000000u), false);
  const auto give_up = std::chrono::steady_clock::now() + 10s;
  while (sent < kMost && std::chrono::steady_clock::now() < give_up && !wire.reset(call)) {
    const std::size_t n = wire.send_data(call, chunk, false, 2s);
    sent += n;
    if (n < chunk.size()) break;  // the server stopped opening its window
  }
  const std::size_t rss_peak = resident_bytes();
  ASSERT_TRUE(wire.wait_stream_end(call, 30s)) << "no answer to a 2 GiB message";
  const int status = wire.grpc_status(call);
  EXPECT_TRUE(status == kResourceExhausted || wire.reset(call))
      << "grpc-status " << status << " " << wire.grpc_message_of(call);
  EXPECT_LT(sent, kMost) << "the server took 256 MiB of a message it must refuse";
  EXPECT_LT(rss_peak, rss_before + kRssMargin)
      << "sent " << sent << " bytes; the resident set grew from " << rss_before << " to "
      << rss_peak;
  RecordProperty("sent_bytes", std::to_string(sent));
  RecordProperty("rss_growth_bytes", std::to_string(rss_peak - rss_before));
  RecordProperty("grpc_status", std::to_string(status));
  RecordProperty("reset", wire.reset(call) ? "yes" : "no");
  expect_serving_others("after-2gib");
}

TEST_F(ServerWireTest, ServerWireAStreamStoppingMidMessageFreesItsSession) {
  Client ingest = client_at(address_, keys_.acme_ingest);
  ingest.open_map("site");
  {
    RawHttp2 wire(server_->port());
    const std::uint32_t call = wire.start_call(kStreamScans, keys_.acme_ingest);
    std::string bytes = start_message("site", "cut") + RawHttp2::grpc_prefix(100000);
    bytes += std::string(500, '\x01');  // 500 of the 100 000 bytes announced
    ASSERT_EQ(wire.send_data(call, bytes, false), bytes.size());
    std::this_thread::sleep_for(300ms);
  }  // the connection drops in the middle of the message
  // The session is not held by the vanished call for long: a new stream on it
  // is taken (FAILED_PRECONDITION until the server saw the reset).
  const auto give_up = std::chrono::steady_clock::now() + 10s;
  grpc::StatusCode code = grpc::StatusCode::UNKNOWN;
  while (std::chrono::steady_clock::now() < give_up) {
    code = code_of([&] { ingest.open_session("site", "cut")->close(); });
    if (code != grpc::StatusCode::FAILED_PRECONDITION) break;
    std::this_thread::sleep_for(100ms);
  }
  EXPECT_EQ(code, grpc::StatusCode::OK);
  EXPECT_EQ(ingest.session_info("site", "cut").next_sequence(), 0);
  expect_serving_others("after-cut");
}

TEST_F(ServerWireTest, ServerWireScansForSessionsThatAreNotOpen) {
  Client ingest = client_at(address_, keys_.acme_ingest);
  ingest.open_map("site");
  const PointCloud scan = drive_->sequence().read(0).cloud;
  {  // A scan before any `start`: which session? INVALID_ARGUMENT naming `start`.
    auto context = ingest.context(false);
    auto stream = ingest.stub().StreamScans(context.get());
    pb::StreamScansRequest request;
    *request.mutable_scan() = client::scan_message(scan, {});
    stream->Write(request);
    stream->WritesDone();
    pb::StreamScansResponse reply;
    EXPECT_FALSE(stream->Read(&reply));
    const grpc::Status status = stream->Finish();
    EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_NE(status.error_message().find("start"), std::string::npos) << status.error_message();
  }
  // A session of a map that does not exist.
  EXPECT_EQ(code_of([&] { ingest.open_session("nowhere", "run"); }), grpc::StatusCode::NOT_FOUND);
  // Closing a session that was never opened.
  pb::CloseSessionRequest close;
  close.set_map("site");
  close.set_session("never");
  pb::SessionInfo info;
  auto context = ingest.context();
  EXPECT_EQ(ingest.stub().CloseSession(context.get(), close, &info).error_code(),
            grpc::StatusCode::NOT_FOUND);
  // Closing a session another call streams: refused, and the stream goes on.
  auto live = ingest.open_session("site", "live");
  EXPECT_TRUE(live->add_scan(scan).durable);
  close.set_session("live");
  auto busy = ingest.context();
  EXPECT_EQ(ingest.stub().CloseSession(busy.get(), close, &info).error_code(),
            grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_EQ(live->add_scan(drive_->sequence().read(1).cloud).sequence, 1);
  live->close();
  // A closed session takes scans again when resumed: closing is not an end.
  auto resumed = ingest.open_session("site", "live");
  EXPECT_EQ(resumed->next_sequence(), 2);
  EXPECT_EQ(resumed->add_scan(drive_->sequence().read(2).cloud).sequence, 2);
  resumed->close();
}

// The store's write lock held elsewhere past SQLite's 10 s busy timeout is
// the store's fault for the moment: UNAVAILABLE (retry), not INVALID_ARGUMENT.
TEST_F(ServerWireTest, ServerWireABusyStoreIsUnavailableNotInvalid) {
  const std::string db = store_uri_.substr(std::string("sqlite:").size());
  const std::string holder = "sqlite3 '" + db + "' 'BEGIN IMMEDIATE;' '.shell sleep 14' &";
  ASSERT_EQ(std::system(holder.c_str()), 0);
  std::this_thread::sleep_for(1s);  // the holder has the lock
  Client ingest = client_at(address_, keys_.acme_ingest);
  try {
    ingest.open_map("busy");
    ADD_FAILURE() << "a map was made while another process held the write lock";
  } catch (const ClientError& e) {
    EXPECT_EQ(e.code(), grpc::StatusCode::UNAVAILABLE) << e.what();
    EXPECT_NE(std::string(e.what()).find("busy"), std::string::npos) << e.what();
  }
  std::this_thread::sleep_for(5s);  // the holder lets go
  EXPECT_NO_THROW(ingest.open_map("busy"));
}

// Clients that never read (an HTTP/2 receive window of 0: the server can
// send them nothing) hold their own calls only: a watcher and a streamer
// that never take a byte, while another client maps; then SIGTERM drains
// and exits within the drain bound.
TEST(ServerWireProcessTest, ServerWireClientsThatNeverReadStallOnlyThemselves) {
  test::TempDir dir;
  const std::string store = "sqlite:" + dir.file("store.db");
  const test::Keys keys = test::make_keys(store);
  test::SimulatedDrive drive(8);
  test::ServerProcess server(store, "3");
  Client ingest = client_at(server.address(), keys.acme_ingest);
  ingest.open_map("site");
  const std::vector<std::pair<std::uint16_t, std::uint32_t>> no_window = {
      {RawHttp2::kSettingsInitialWindowSize, 0}};

  RawHttp2 watcher(server.port(), no_window);
  const std::uint32_t watch = watcher.start_call(kWatchMap, keys.acme_read);
  pb::WatchMapRequest request;
  request.set_map("site");
  request.set_keyframes(true);
  const std::string watch_bytes = RawHttp2::grpc_message(request.SerializeAsString());
  ASSERT_EQ(watcher.send_data(watch, watch_bytes, true), watch_bytes.size());

  RawHttp2 streamer(server.port(), no_window);
  const std::uint32_t stream = streamer.start_call(kStreamScans, keys.acme_ingest);
  pb::StreamScansRequest scan;
  *scan.mutable_scan() = client::scan_message(drive.sequence().read(0).cloud, {});
  std::string stream_bytes = start_message("site", "deaf");
  for (int i = 0; i < 4; ++i) stream_bytes += RawHttp2::grpc_message(scan.SerializeAsString());
  streamer.send_data(stream, stream_bytes, false, 5s);

  // Meanwhile a well-behaved client maps a whole drive: keyframes and tiles
  // the watcher is sent (and cannot take).
  auto live = ingest.open_session("site", "live");
  std::size_t durable = 0;
  for (std::size_t i = 0; i < drive.sequence().size(); ++i) {
    durable += live->add_scan(drive.sequence().read(i).cloud).durable ? 1 : 0;
  }
  live->close();
  EXPECT_EQ(durable, drive.sequence().size());
  EXPECT_EQ(watcher.data_bytes_received(watch), 0u);
  EXPECT_EQ(streamer.data_bytes_received(stream), 0u);
  EXPECT_FALSE(watcher.wait_stream_end(watch, 100ms));

  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(server.stop(SIGTERM, 30.0), 0);
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_LT(took, 3.0 + 7.0) << "the drain took " << took << " s with --drain-seconds 3";
}

}  // namespace
}  // namespace waymark::server
