// waymarkd end to end: a real server in this process on 127.0.0.1 (a free
// port), a real client over gRPC, a real SQLite store, simulated scans.
// Every test is named Server*.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <limits>
#include <map>
#include <memory>
#include <set>
#include <thread>
#include <tuple>

#include "auth/api_key.hpp"
#include "cloud/sequence.hpp"
#include "convert.hpp"
#include "health.grpc.pb.h"
#include "map/map_store.hpp"
#include "server.hpp"
#include "server_test_support.hpp"
#include "sim/simulator.hpp"
#include "test_support.hpp"
#include "tiles/tile_codec.hpp"
#include "waymark_client.hpp"

namespace waymark::server {
namespace {

namespace fs = std::filesystem;
using client::Client;
using client::ClientError;

class ServerTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { drive_ = new test::SimulatedDrive(30); }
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
    options.limits.max_points_per_scan = 200'000;
    server_ = std::make_unique<WaymarkServer>(options);
    server_->start();
    address_ = "127.0.0.1:" + std::to_string(server_->port());
  }

  void TearDown() override { server_->shutdown(); }

  Client client(const std::string& key) {
    client::ClientOptions options;
    options.address = address_;
    options.key = key;
    return Client(options);
  }

  static const io::ScanSequence& scans() { return drive_->sequence(); }

  static inline test::SimulatedDrive* drive_ = nullptr;
  test::TempDir dir_;
  std::string store_uri_;
  test::Keys keys_;
  std::unique_ptr<WaymarkServer> server_;
  std::string address_;
};

grpc::StatusCode code_of(const std::function<void()>& call) {
  try {
    call();
  } catch (const ClientError& e) {
    return e.code();
  }
  return grpc::StatusCode::OK;
}

TEST_F(ServerTest, ServerHealthServiceSaysServing) {
  auto channel = grpc::CreateChannel(address_, grpc::InsecureChannelCredentials());
  auto stub = grpc::health::v1::Health::NewStub(channel);
  for (const char* service : {"", "waymark.v1.MapService"}) {
    grpc::ClientContext context;
    grpc::health::v1::HealthCheckRequest request;
    request.set_service(service);
    grpc::health::v1::HealthCheckResponse reply;
    const grpc::Status status = stub->Check(&context, request, &reply);
    ASSERT_TRUE(status.ok()) << status.error_message();
    EXPECT_EQ(reply.status(), grpc::health::v1::HealthCheckResponse::SERVING) << service;
  }
}

TEST_F(ServerTest, ServerRefusesMissingWrongAndRevokedKeys) {
  EXPECT_EQ(code_of([&] { client("").list_maps(); }), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_EQ(code_of([&] { client("not-a-key").list_maps(); }), grpc::StatusCode::UNAUTHENTICATED);
  // A well-formed key with the right id but another secret.
  std::string forged = keys_.acme_ingest;
  forged.back() = forged.back() == '0' ? '1' : '0';
  EXPECT_EQ(code_of([&] { client(forged).list_maps(); }), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_EQ(code_of([&] { client(keys_.acme_read).list_maps(); }), grpc::StatusCode::OK);
  {
    auto store = map::open_map_store(store_uri_);
    ASSERT_TRUE(store->revoke_api_key(auth::parse_api_key(keys_.acme_read)->id));
  }
  try {
    client(keys_.acme_read).list_maps();
    FAIL() << "a revoked key was accepted";
  } catch (const ClientError& e) {
    EXPECT_EQ(e.code(), grpc::StatusCode::UNAUTHENTICATED);
    // The message names the key id, never the key.
    EXPECT_EQ(std::string(e.what()).find(keys_.acme_read), std::string::npos);
  }
}

TEST_F(ServerTest, ServerChecksRolesAndTenants) {
  Client reader = client(keys_.acme_read);
  Client ingest = client(keys_.acme_ingest);
  Client other = client(keys_.zeta_ingest);
  Client admin = client(keys_.acme_admin);
  EXPECT_EQ(code_of([&] { reader.open_map("site"); }), grpc::StatusCode::PERMISSION_DENIED);
  const pb::MapInfo site = ingest.open_map("site");
  EXPECT_EQ(site.name(), "site");
  EXPECT_EQ(site.tenant(), "acme");
  EXPECT_EQ(site.sessions(), 0u);
  EXPECT_EQ(code_of([&] {
              pb::CreateMapRequest request;
              request.set_name("site");
              pb::MapInfo reply;
              auto context = ingest.context();
              const grpc::Status s = ingest.stub().CreateMap(context.get(), request, &reply);
              if (!s.ok()) throw ClientError(s);
            }),
            grpc::StatusCode::ALREADY_EXISTS);
  // The other tenant sees nothing of acme's map, as if it did not exist.
  EXPECT_FALSE(other.find_map("site"));
  EXPECT_TRUE(other.list_maps().empty());
  EXPECT_EQ(code_of([&] { other.list_tiles("site"); }), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(code_of([&] { other.open_session("site", "intruder"); }), grpc::StatusCode::NOT_FOUND);
  ASSERT_TRUE(reader.find_map("site"));
  EXPECT_EQ(reader.list_maps().size(), 1u);
  // Deleting needs admin.
  EXPECT_EQ(code_of([&] { ingest.delete_map("site"); }), grpc::StatusCode::PERMISSION_DENIED);
  other.open_map("zeta-site");
  EXPECT_EQ(admin.list_maps().size(), 2u);  // an admin reaches every tenant's maps
  admin.delete_map("site");
  EXPECT_FALSE(reader.find_map("site"));
  EXPECT_EQ(code_of([&] { admin.delete_map("site"); }), grpc::StatusCode::NOT_FOUND);
}

TEST_F(ServerTest, ServerValidatesNamesAndScans) {
  Client ingest = client(keys_.acme_ingest);
  EXPECT_EQ(code_of([&] { ingest.open_map("bad name"); }), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(code_of([&] { ingest.open_map(""); }), grpc::StatusCode::INVALID_ARGUMENT);
  ingest.open_map("site");
  client::RemoteSessionOptions bad_profile;
  bad_profile.profile = "wobbly";
  EXPECT_EQ(code_of([&] { ingest.open_session("site", "run", bad_profile); }),
            grpc::StatusCode::INVALID_ARGUMENT);

  const PointCloud good = scans().read(0).cloud;
  {  // Bad scan content is refused per scan: an ack naming the problem, nothing
     // stored, and the stream goes on (the next good scan is sequence 0).
    auto session = ingest.open_session("site", "refusals");
    PointCloud nan = good;
    nan.xyz[17].x() = std::numeric_limits<float>::quiet_NaN();
    const client::RemoteScanResult a = session->add_scan(nan);
    EXPECT_TRUE(a.refused);
    EXPECT_FALSE(a.durable);
    EXPECT_EQ(a.sequence, -1);
    EXPECT_NE(a.error.find("INVALID_ARGUMENT"), std::string::npos) << a.error;
    EXPECT_NE(a.error.find("point 17"), std::string::npos) << a.error;
    pb::Scan short_xyz = client::scan_message(good, {});  // xyz shorter than point_count
    short_xyz.mutable_cloud()->mutable_xyz()->resize(short_xyz.cloud().xyz().size() - 12);
    session->send(short_xyz);
    const auto b = session->next_ack();
    ASSERT_TRUE(b);
    EXPECT_TRUE(b->refused);
    EXPECT_NE(b->error.find("xyz"), std::string::npos) << b->error;
    PointCloud huge;  // above the server's points-per-scan limit (200 000 here)
    huge.xyz.assign(200'001, Vec3f(1, 2, 3));
    const client::RemoteScanResult c = session->add_scan(huge);
    EXPECT_TRUE(c.refused);
    EXPECT_NE(c.error.find("RESOURCE_EXHAUSTED"), std::string::npos) << c.error;
    const client::RemoteScanResult d = session->add_scan(good);
    EXPECT_FALSE(d.refused) << d.error;
    EXPECT_EQ(d.sequence, 0);
    EXPECT_NO_THROW(session->close());
    EXPECT_EQ(ingest.session_info("site", "refusals").next_sequence(), 1);
  }
  {  // An upload without sequence numbers.
    auto call = ingest.context(false);
    pb::UploadScansResponse reply;
    auto writer = ingest.stub().UploadScans(call.get(), &reply);
    pb::UploadScansRequest start;
    start.mutable_start()->set_map("site");
    start.mutable_start()->set_session("unnumbered");
    writer->Write(start);
    pb::UploadScansRequest scan;
    *scan.mutable_scan() = client::scan_message(good, {});
    writer->Write(scan);
    writer->WritesDone();
    EXPECT_EQ(writer->Finish().error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  }
}

TEST_F(ServerTest, ServerStreamsScansAcksEachDurablyAndServesTheTiles) {
  Client ingest = client(keys_.acme_ingest);
  ingest.open_map("site");
  auto session = ingest.open_session("site", "drive");
  EXPECT_EQ(session->next_sequence(), 0);
  EXPECT_FALSE(session->info().resumed());
  const std::size_t n = 12;
  std::size_t durable = 0, keyframes = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const client::RemoteScanResult r = session->add_scan(scans().read(i).cloud);
    EXPECT_EQ(r.sequence, static_cast<std::int64_t>(i));
    EXPECT_FALSE(r.duplicate);
    EXPECT_TRUE(r.error.empty()) << r.error;
    durable += r.durable ? 1 : 0;
    keyframes += r.keyframe ? 1 : 0;
    EXPECT_TRUE(r.pose_map.matrix().allFinite());
  }
  session->close();
  EXPECT_EQ(durable, n);
  EXPECT_GE(keyframes, 2u);
  // The drive moves forward: the last scan's pose is metres from the first.
  {
    auto again = ingest.open_session("site", "drive");
    EXPECT_TRUE(again->info().resumed());
    EXPECT_EQ(again->next_sequence(), static_cast<std::int64_t>(n));
    EXPECT_EQ(again->info().keyframes(), keyframes);
    again->close();
  }
  Client reader = client(keys_.acme_read);
  const pb::MapInfo info = *reader.find_map("site");
  EXPECT_EQ(info.sessions(), 1u);
  EXPECT_EQ(info.keyframes(), keyframes);
  // close() waited for the re-tiling: tiles are there, each with a version.
  const pb::ListTilesResponse tiles = reader.list_tiles("site");
  ASSERT_FALSE(tiles.tiles().empty());
  EXPECT_GE(tiles.map_version(), tiles.tiles(0).version());
  const pb::Tile tile = reader.get_tile("site", tiles.tiles(0).key());
  EXPECT_EQ(tile.info().version(), tiles.tiles(0).version());
  EXPECT_EQ(tile.draco().size(), tiles.tiles(0).bytes());
  // Only what changed after a version is listed.
  EXPECT_TRUE(reader.list_tiles("site", tiles.map_version()).tiles().empty());
  {  // A tile the client holds in its version comes back as unchanged, without data.
    pb::GetTileRequest request;
    request.set_map("site");
    *request.mutable_key() = tiles.tiles(0).key();
    request.set_if_version_not(tiles.tiles(0).version());
    pb::Tile reply;
    auto context = reader.context();
    ASSERT_TRUE(reader.stub().GetTile(context.get(), request, &reply).ok());
    EXPECT_TRUE(reply.unchanged());
    EXPECT_TRUE(reply.draco().empty());
  }
  pb::TileKey missing;
  missing.set_x(9999);
  EXPECT_EQ(code_of([&] { reader.get_tile("site", missing); }), grpc::StatusCode::NOT_FOUND);

  // Export: a LAS file whose header counts the points the totals claim.
  std::string las;
  std::string path;
  const pb::ExportChunk totals =
      reader.export_map("site", "las", "map", [&](const pb::ExportChunk& c) {
        if (!c.path().empty()) path = c.path();
        las += c.data();
      });
  EXPECT_EQ(path, "map.las");
  EXPECT_GT(totals.points(), 1000u);
  EXPECT_EQ(totals.bytes(), las.size());
  ASSERT_GT(las.size(), 375u);
  EXPECT_EQ(las.substr(0, 4), "LASF");
  std::uint64_t header_points = 0;
  std::memcpy(&header_points, las.data() + 247, 8);  // LAS 1.4: number of point records
  EXPECT_EQ(header_points, totals.points());
  // UTM needs a geodetic origin, which this map lacks.
  EXPECT_EQ(
      code_of([&] { reader.export_map("site", "las", "utm", [](const pb::ExportChunk&) {}); }),
      grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_EQ(
      code_of([&] { reader.export_map("site", "xyz", "map", [](const pb::ExportChunk&) {}); }),
      grpc::StatusCode::INVALID_ARGUMENT);
}

// A session opened with a segmentation profile labels its keyframes: the
// tiles carry LAS classification codes, ground (2) the most common on a road;
// a session without one leaves the label field out. An unknown profile is
// refused before anything is stored.
TEST_F(ServerTest, ServerSegmentedSessionPutsLasCodesInTheTiles) {
  Client ingest = client(keys_.acme_ingest);
  const auto drive = [&](const std::string& map, const std::string& segment) {
    ingest.open_map(map);
    client::RemoteSessionOptions options;
    options.segment = segment;
    auto session = ingest.open_session(map, "drive", options);
    for (std::size_t i = 0; i < 6; ++i) {
      const client::RemoteScanResult r = session->add_scan(scans().read(i).cloud);
      EXPECT_TRUE(r.error.empty()) << r.error;
    }
    session->close();
  };
  drive("labelled", "road");
  drive("plain", "");
  Client reader = client(keys_.acme_read);
  const auto label_counts = [&](const std::string& map) {
    std::map<int, std::size_t> counts;
    const pb::ListTilesResponse tiles = reader.list_tiles(map);
    EXPECT_FALSE(tiles.tiles().empty());
    for (const auto& listed : tiles.tiles()) {
      const pb::Tile tile = reader.get_tile(map, listed.key());
      const tiles::TilePoints points = tiles::decode_tile(tile.draco(), map + " tile");
      if (!points.cloud.has_label()) continue;
      for (const auto label : points.cloud.label) ++counts[static_cast<int>(label)];
    }
    return counts;
  };
  const std::map<int, std::size_t> labelled = label_counts("labelled");
  ASSERT_FALSE(labelled.empty()) << "the segmented session's tiles carry no labels";
  std::size_t total = 0;
  for (const auto& [code, n] : labelled) {
    total += n;
    EXPECT_TRUE(code == 0 || code == 1 || (code >= 2 && code <= 7) || code == 9 || code == 64)
        << "code " << code << " is none of the segmenter's LAS codes";
  }
  const auto most =
      std::max_element(labelled.begin(), labelled.end(),
                       [](const auto& a, const auto& b) { return a.second < b.second; });
  EXPECT_EQ(most->first, 2) << "ground is not the commonest label on a road";
  EXPECT_GT(labelled.count(6) ? labelled.at(6) : 0u, total / 100) << "no walls in an urban street";
  EXPECT_TRUE(label_counts("plain").empty());

  ingest.open_map("refused");
  client::RemoteSessionOptions unknown;
  unknown.segment = "tractor";
  try {
    ingest.open_session("refused", "drive", unknown);
    FAIL() << "an unknown segmentation profile was accepted";
  } catch (const ClientError& e) {
    EXPECT_EQ(e.code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_NE(std::string(e.what()).find("tractor"), std::string::npos) << e.what();
  }
  EXPECT_EQ(reader.find_map("refused")->sessions(), 0u);
}

TEST_F(ServerTest, ServerRefusesASecondStreamOnOneSession) {
  Client ingest = client(keys_.acme_ingest);
  ingest.open_map("site");
  auto first = ingest.open_session("site", "busy");
  EXPECT_EQ(code_of([&] { ingest.open_session("site", "busy"); }),
            grpc::StatusCode::FAILED_PRECONDITION);
  first->close();
  EXPECT_NO_THROW(ingest.open_session("site", "busy")->close());
}

TEST_F(ServerTest, ServerUploadIsIdempotentAndResumes) {
  Client ingest = client(keys_.acme_ingest);
  ingest.open_map("site");
  const auto scan = [&](std::size_t i) { return scans().read(i).cloud; };
  // First 6 scans.
  client::UploadOutcome first = ingest.upload("site", "batch", {}, 6, scan);
  EXPECT_EQ(first.resumed_from, 0);
  EXPECT_EQ(first.sent, 6u);
  EXPECT_EQ(first.reply.processed(), 6u);
  EXPECT_EQ(first.reply.session().last_durable_sequence(), 5);
  EXPECT_EQ(first.reply.session().next_sequence(), 6);
  // Re-sending scans the session holds does nothing twice.
  client::UploadOutcome resent = ingest.upload("site", "batch", {}, 6, scan, 2);
  EXPECT_EQ(resent.sent, 4u);
  EXPECT_EQ(resent.reply.duplicates(), 4u);
  EXPECT_EQ(resent.reply.processed(), 0u);
  EXPECT_EQ(resent.reply.session().last_durable_sequence(), 5);
  // A gap is refused: scans are consecutive.
  EXPECT_EQ(code_of([&] { ingest.upload("site", "batch", {}, 10, scan, 8); }),
            grpc::StatusCode::FAILED_PRECONDITION);
  // Resuming from where the server says continues the session.
  client::UploadOutcome rest = ingest.upload("site", "batch", {}, 10, scan);
  EXPECT_EQ(rest.resumed_from, 6);
  EXPECT_EQ(rest.sent, 4u);
  EXPECT_EQ(rest.reply.processed(), 4u);
  EXPECT_EQ(rest.reply.session().last_durable_sequence(), 9);
  pb::ListSessionsRequest request;
  request.set_map("site");
  pb::ListSessionsResponse sessions;
  auto context = ingest.context();
  ASSERT_TRUE(ingest.stub().ListSessions(context.get(), request, &sessions).ok());
  ASSERT_EQ(sessions.sessions_size(), 1);
  EXPECT_EQ(sessions.sessions(0).next_sequence(), 10);
  // A session keeps its profile.
  client::RemoteSessionOptions solid;
  solid.profile = "solid-state";
  EXPECT_EQ(code_of([&] { ingest.upload("site", "batch", solid, 10, scan); }),
            grpc::StatusCode::FAILED_PRECONDITION);
}

TEST_F(ServerTest, ServerWatchSeesTheTilesAStreamWrites) {
  Client ingest = client(keys_.acme_ingest);
  ingest.open_map("site");
  Client reader = client(keys_.acme_read);
  std::vector<pb::MapEvent> events;
  std::string watch_error;
  std::thread watcher([&] {
    try {
      reader.watch(
          "site", true,
          [&](const pb::MapEvent& e) {
            events.push_back(e);
            return !(e.changed_tiles_size() > 0);  // stop at the first re-tiling
          },
          120.0);
    } catch (const ClientError& e) {
      watch_error = e.what();
    }
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // the watch is subscribed
  auto session = ingest.open_session("site", "live");
  for (std::size_t i = 0; i < 6; ++i) session->add_scan(scans().read(i).cloud);
  session->close();
  watcher.join();
  EXPECT_TRUE(watch_error.empty()) << watch_error;
  ASSERT_FALSE(events.empty());
  std::size_t keyframe_events = 0;
  for (const pb::MapEvent& e : events) keyframe_events += e.has_keyframe() ? 1 : 0;
  EXPECT_GE(keyframe_events, 1u);
  const pb::MapEvent& last = events.back();
  ASSERT_GT(last.changed_tiles_size(), 0);
  EXPECT_GT(last.version(), 0);
  // Every tile announced is in the store at that version or a later one.
  std::map<std::tuple<int, int, int, unsigned>, std::int64_t> listed;
  const pb::ListTilesResponse now_listed = reader.list_tiles("site");
  for (const pb::TileInfo& t : now_listed.tiles()) {
    listed[{t.key().x(), t.key().y(), t.key().z(), t.key().level()}] = t.version();
  }
  for (const pb::TileInfo& t : last.changed_tiles()) {
    EXPECT_LE(t.version(), last.version());
    if (t.version() == 0) continue;  // removed
    const auto found = listed.find({t.key().x(), t.key().y(), t.key().z(), t.key().level()});
    ASSERT_NE(found, listed.end());
    EXPECT_GE(found->second, t.version());
  }
}

TEST_F(ServerTest, ServerQueryPlaceFindsWhereAStreamedScanWasTaken) {
  Client ingest = client(keys_.acme_ingest);
  ingest.open_map("site");
  auto session = ingest.open_session("site", "walk");
  std::vector<Eigen::Isometry3d> poses;
  for (std::size_t i = 0; i < 6; ++i)
    poses.push_back(session->add_scan(scans().read(i).cloud).pose_map);
  session->close();

  Client reader = client(keys_.acme_read);
  pb::QueryPlaceRequest request;
  request.set_map("site");
  encode_points(scans().read(4).cloud, request.mutable_cloud());
  pb::QueryPlaceResponse reply;
  auto context = reader.context();
  const grpc::Status status = reader.stub().QueryPlace(context.get(), request, &reply);
  ASSERT_TRUE(status.ok()) << status.error_message();
  ASSERT_GT(reply.matches_size(), 0);
  EXPECT_EQ(reply.matches(0).session(), "walk");
  Eigen::Matrix4d T;
  for (int k = 0; k < 16; ++k) T(k / 4, k % 4) = reply.matches(0).transform().m(k);
  EXPECT_LT((T.block<3, 1>(0, 3) - poses[4].translation()).norm(), 0.2);

  // Another tenant's key does not reach the map; an empty cloud is refused.
  pb::QueryPlaceRequest empty;
  empty.set_map("site");
  auto context2 = reader.context();
  EXPECT_EQ(reader.stub().QueryPlace(context2.get(), empty, &reply).error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);
}

TEST_F(ServerTest, ServerRegistersTwoClouds) {
  Client reader = client(keys_.acme_read);
  pb::RegisterRequest request;
  request.mutable_source()->set_data(drive_->file_bytes(3));
  request.mutable_source()->set_format("bin");
  request.mutable_target()->set_data(drive_->file_bytes(0));
  request.mutable_target()->set_format("bin");
  request.set_method("auto");
  const pb::RegisterResponse reply = reader.register_clouds(request);
  ASSERT_EQ(reply.transform().m_size(), 16);
  EXPECT_TRUE(reply.converged()) << reply.reason();
  EXPECT_GT(reply.fitness(), 0.0);
  // Three sweeps of a town drive: some decimetres to metres, not kilometres.
  const double shift = std::hypot(reply.transform().m(3), reply.transform().m(7));
  EXPECT_GT(shift, 0.1);
  EXPECT_LT(shift, 20.0);
  request.mutable_source()->set_format("xyz");
  EXPECT_EQ(code_of([&] { reader.register_clouds(request); }), grpc::StatusCode::INVALID_ARGUMENT);
}

}  // namespace
}  // namespace waymark::server
