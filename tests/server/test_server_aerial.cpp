// AlignAerial over gRPC against a real waymarkd on 127.0.0.1: a synthetic
// airborne trial (a UAV-like cloud in its own frame and scale, a LiDAR-like
// cloud in metres, the true similarity known) sent as whole cloud files; the
// similarity that comes back is the truth within the core's own tolerances,
// and bad files get INVALID_ARGUMENT naming the field.
#include <gtest/gtest.h>

#include <chrono>
#include <cstring>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <tuple>

#include "cloud/io.hpp"
#include "map/tile_builder.hpp"
#include "server.hpp"
#include "server_test_support.hpp"
#include "test_support.hpp"
#include "tiles/tile_codec.hpp"
#include "trials/aerial_trials.hpp"
#include "waymark_client.hpp"

namespace waymark::server {
namespace {

namespace pb = ::waymark::v1;

pb::CloudFile cloud_file(const PointCloud& cloud, const std::string& path) {
  io::write_cloud(path, cloud);
  std::ifstream in(path, std::ios::binary);
  std::ostringstream bytes;
  bytes << in.rdbuf();
  pb::CloudFile file;
  file.set_data(bytes.str());
  file.set_format("ply");
  return file;
}

TEST(ServerAerialTest, ServerAlignsAUavCloudOntoALidarCloud) {
  test::TempDir dir;
  const std::string store = "sqlite:" + dir.file("store.db");
  const test::Keys keys = test::make_keys(store);
  ServerOptions options;
  options.grpc_address = "127.0.0.1:0";
  options.store_uri = store;
  WaymarkServer server(options);
  server.start();
  client::ClientOptions c;
  c.address = "127.0.0.1:" + std::to_string(server.port());
  c.key = keys.acme_read;  // aligning needs the read role only
  client::Client reader(c);

  const aerial::Trial trial = aerial::make_trial(aerial::synthetic_airborne(100), 1);
  pb::AlignAerialRequest request;
  *request.mutable_uav() = cloud_file(trial.source, dir.file("uav.ply"));
  *request.mutable_lidar() = cloud_file(trial.target, dir.file("lidar.ply"));
  pb::AlignAerialResponse reply;
  {
    auto context = reader.context();
    const grpc::Status status = reader.stub().AlignAerial(context.get(), request, &reply);
    ASSERT_TRUE(status.ok()) << status.error_message();
  }
  ASSERT_TRUE(reply.converged()) << reply.reason();
  ASSERT_EQ(reply.transform().m_size(), 16);
  Eigen::Matrix4d estimate;
  for (int k = 0; k < 16; ++k) estimate(k / 4, k % 4) = reply.transform().m(k);
  const aerial::TrialErrors e = aerial::trial_errors(trial, estimate);
  // The core's own bounds for this trial (tests/unit/test_aerial.cpp).
  EXPECT_LT(e.scale, 0.002);
  EXPECT_LT(e.rotation_deg, 0.06);
  EXPECT_LT(e.translation_m, 0.10);
  EXPECT_NEAR(reply.scale(), trial.truth_scale, 0.002 * trial.truth_scale);
  EXPECT_GT(reply.matches(), 10u);

  // A file that is not what its format says: INVALID_ARGUMENT naming the field.
  request.mutable_uav()->set_data("ply\nformat nonsense\n");
  auto context = reader.context();
  const grpc::Status bad = reader.stub().AlignAerial(context.get(), request, &reply);
  EXPECT_EQ(bad.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(bad.error_message().find("uav"), std::string::npos) << bad.error_message();
  server.shutdown();
}

// ---- AlignAerialToMap: the UAV cloud in chunks, the map from the store ----

// A real server on 127.0.0.1 over a fresh SQLite store with the acme/zeta keys.
struct AerialServer {
  test::TempDir dir;
  std::string store_uri = "sqlite:" + dir.file("store.db");
  test::Keys keys = test::make_keys(store_uri);
  std::unique_ptr<WaymarkServer> server;

  explicit AerialServer(std::size_t max_alignments = Limits{}.max_aerial_alignments) {
    ServerOptions options;
    options.grpc_address = "127.0.0.1:0";
    options.store_uri = store_uri;
    options.limits.max_aerial_alignments = max_alignments;
    server = std::make_unique<WaymarkServer>(options);
    server->start();
  }
  ~AerialServer() { server->shutdown(); }

  client::Client client(const std::string& key) const {
    client::ClientOptions c;
    c.address = "127.0.0.1:" + std::to_string(server->port());
    c.key = key;
    return client::Client(c);
  }
};

// The simulated drive's street map as a map of the store: its points cut
// into keyframes at the simulator's true poses (the map frame is the
// simulator's world), tiled as the server tiles maps.
void store_street_map(const std::string& store_uri, const std::string& name,
                      const PointCloud& street) {
  auto store = map::open_map_store(store_uri);
  const map::MapInfo info = *store->find_map(name);
  const map::SessionId session = store->create_session(info.id, "drive", "spinning").id;
  constexpr std::size_t kPerKeyframe = 50'000;
  for (std::size_t start = 0, sequence = 0; start < street.size(); start += kPerKeyframe) {
    const std::size_t end = std::min(street.size(), start + kPerKeyframe);
    map::Keyframe k;
    k.session = session;
    k.sequence = static_cast<std::int64_t>(sequence++);
    const Vec3d anchor = street.position(start);
    k.pose = Eigen::Translation3d(anchor) * Eigen::Isometry3d::Identity();
    for (std::size_t i = start; i < end; ++i)
      k.cloud.xyz.push_back((street.position(i) - anchor).cast<float>());
    store->add_keyframe(k);
  }
  map::TileBuilder(*store, info.id).update();
}

// One request per chunk of `chunk_points`; `edit` may spoil a chunk.
using ChunkEdit = std::function<void(std::uint32_t, pb::AlignAerialToMapRequest&)>;

grpc::Status align_to_map(client::Client& c, const std::string& map, const PointCloud& uav,
                          bool keep, std::size_t chunk_points, pb::AlignAerialToMapResponse* reply,
                          const ChunkEdit& edit = {}, bool mark_last = true) {
  Vec3d centre = Vec3d::Zero();
  for (std::size_t i = 0; i < uav.size(); ++i) centre += uav.position(i);
  if (!uav.empty()) centre /= static_cast<double>(uav.size());
  auto context = c.context(false);
  auto writer = c.stub().AlignAerialToMap(context.get(), reply);
  std::uint32_t index = 0;
  std::size_t start = 0;
  do {
    const std::size_t end = std::min(uav.size(), start + chunk_points);
    pb::AlignAerialToMapRequest chunk;
    if (index == 0) {
      chunk.set_map(map);
      chunk.set_keep_layer(keep);
      chunk.set_offset_x(centre.x());
      chunk.set_offset_y(centre.y());
      chunk.set_offset_z(centre.z());
    }
    chunk.set_chunk_index(index);
    chunk.set_point_count(static_cast<std::uint32_t>(end - start));
    std::string xyz((end - start) * 12, '\0');
    for (std::size_t i = start; i < end; ++i) {
      const Eigen::Vector3f p = (uav.position(i) - centre).cast<float>();
      std::memcpy(xyz.data() + (i - start) * 12, p.data(), 12);
    }
    chunk.set_xyz(xyz);
    chunk.set_last(mark_last && end == uav.size());
    if (edit) edit(index, chunk);
    if (!writer->Write(chunk)) break;  // the server already answered
    ++index;
    start = end;
  } while (start < uav.size());
  writer->WritesDone();
  return writer->Finish();
}

Eigen::Matrix4d matrix_of(const pb::Transform& t) {
  Eigen::Matrix4d m;
  for (int k = 0; k < 16; ++k) m(k / 4, k % 4) = t.m(k);
  return m;
}

TEST(ServerAerialTest, ServerAlignsAStreamedUavCloudToTheMapsOwnTilesAndKeepsTheLayer) {
  AerialServer s;
  client::Client ingest = s.client(s.keys.acme_ingest);
  ingest.open_map("street");
  // Seed 3: the simulated trial tests/unit/test_aerial_open_ground.cpp aligns.
  const aerial::Trial trial = aerial::simulated_street_trial(3);
  store_street_map(s.store_uri, "street", trial.target);
  const pb::ListTilesResponse map_tiles = ingest.list_tiles("street");
  ASSERT_GT(map_tiles.tiles_size(), 0);

  pb::AlignAerialToMapResponse reply;
  const grpc::Status status =
      align_to_map(ingest, "street", trial.source, /*keep=*/true, 10'000, &reply);
  ASSERT_TRUE(status.ok()) << status.error_message();
  ASSERT_TRUE(reply.converged()) << reply.reason();
  EXPECT_EQ(reply.uav_points(), trial.source.size());
  EXPECT_GT(reply.map_points(), 100'000u);
  const aerial::TrialErrors e = aerial::trial_errors(trial, matrix_of(reply.transform()));
  std::cout << "AlignAerialToMap seed 3: ds " << e.scale << ", rotation " << e.rotation_deg
            << " deg, translation " << e.translation_m << " m (method " << reply.method() << ", "
            << reply.map_points() << " map points from " << reply.map_levels() << " tile levels, "
            << reply.ms() << " ms)\n";
  // The simulated trials' spread in docs/aerial.md (30 seeds against the
  // unthinned street cloud): ds max 0.0057, rotation max 0.11 deg,
  // translation max 0.14 m.
  EXPECT_LT(e.scale, 0.006);
  EXPECT_LT(e.rotation_deg, 0.15);
  EXPECT_LT(e.translation_m, 0.15);

  // The layer: its own tiles and versions, every UAV point in them once, at
  // the aligned positions.
  ASSERT_TRUE(reply.layer_kept());
  EXPECT_EQ(reply.layer_points(), trial.source.size());
  pb::ListTilesRequest list;
  list.set_map("street");
  list.set_layer("aerial");
  pb::ListTilesResponse layer_tiles;
  {
    auto context = ingest.context();
    ASSERT_TRUE(ingest.stub().ListTiles(context.get(), list, &layer_tiles).ok());
  }
  ASSERT_GT(layer_tiles.tiles_size(), 0);
  EXPECT_EQ(layer_tiles.layer_id(), reply.layer_id());
  EXPECT_EQ(layer_tiles.map_version(), reply.layer_version());
  std::uint64_t layer_points = 0;
  Vec3d layer_sum = Vec3d::Zero();
  for (const pb::TileInfo& t : layer_tiles.tiles()) {
    layer_points += t.points();
    pb::GetTileRequest get;
    get.set_map("street");
    get.set_layer("aerial");
    *get.mutable_key() = t.key();
    pb::Tile tile;
    auto context = ingest.context();
    ASSERT_TRUE(ingest.stub().GetTile(context.get(), get, &tile).ok());
    EXPECT_EQ(tile.info().version(), t.version());
    const tiles::TilePoints points = tiles::decode_tile(tile.draco(), "layer tile");
    for (std::size_t i = 0; i < points.size(); ++i) layer_sum += points.cloud.position(i);
  }
  EXPECT_EQ(layer_points, trial.source.size());
  Vec3d truth_sum = Vec3d::Zero();
  for (std::size_t i = 0; i < trial.source.size(); ++i)
    truth_sum += (trial.truth * trial.source.position(i).homogeneous()).head<3>();
  const double n = static_cast<double>(trial.source.size());
  EXPECT_LT((layer_sum / n - truth_sum / n).norm(), 0.15);
  // The map's own tiles did not change.
  EXPECT_EQ(ingest.list_tiles("street").tiles_size(), map_tiles.tiles_size());

  // Listed with the map, not as a map of its own; its session has its own kind.
  for (const pb::MapInfo& m : ingest.list_maps()) EXPECT_EQ(m.name(), "street");
  pb::ListSessionsRequest sessions_request;
  sessions_request.set_map("street");
  pb::ListSessionsResponse sessions;
  {
    auto context = ingest.context();
    ASSERT_TRUE(ingest.stub().ListSessions(context.get(), sessions_request, &sessions).ok());
  }
  bool aerial_session = false;
  for (const pb::SessionInfo& session : sessions.sessions())
    aerial_session |= session.profile() == "aerial";
  EXPECT_TRUE(aerial_session);

  // Exported with the map unless excluded.
  const auto exported_points = [&](bool exclude) {
    pb::ExportMapRequest request;
    request.set_map("street");
    request.set_format("las");
    request.set_all_levels(true);
    request.set_exclude_aerial(exclude);
    auto context = ingest.context(false);
    auto reader = ingest.stub().ExportMap(context.get(), request);
    pb::ExportChunk chunk;
    std::uint64_t points = 0;
    while (reader->Read(&chunk)) {
      if (chunk.done()) points = chunk.points();
    }
    EXPECT_TRUE(reader->Finish().ok());
    return points;
  };
  std::uint64_t map_points = 0;
  for (const pb::TileInfo& t : map_tiles.tiles()) map_points += t.points();
  EXPECT_EQ(exported_points(true), map_points);
  EXPECT_EQ(exported_points(false), map_points + trial.source.size());
}

TEST(ServerAerialTest, ServerRefusesBadAerialStreams) {
  AerialServer s;
  client::Client ingest = s.client(s.keys.acme_ingest);
  ingest.open_map("empty");
  PointCloud uav;
  for (int i = 0; i < 3000; ++i)
    uav.xyz.emplace_back(static_cast<float>(i % 50), static_cast<float>(i / 50), 1.0f);
  pb::AlignAerialToMapResponse reply;
  const auto expect = [&](const grpc::Status& status, grpc::StatusCode code, const char* words) {
    EXPECT_EQ(status.error_code(), code) << status.error_message();
    EXPECT_NE(status.error_message().find(words), std::string::npos) << status.error_message();
  };
  // Chunks out of order.
  expect(align_to_map(ingest, "empty", uav, false, 1000, &reply,
                      [](std::uint32_t i, pb::AlignAerialToMapRequest& c) {
                        if (i == 1) c.set_chunk_index(2);
                      }),
         grpc::StatusCode::INVALID_ARGUMENT, "chunk 2 arrives where chunk 1 is due");
  // A NaN coordinate.
  expect(align_to_map(ingest, "empty", uav, false, 1000, &reply,
                      [](std::uint32_t i, pb::AlignAerialToMapRequest& c) {
                        if (i != 2) return;
                        std::string xyz = c.xyz();
                        const float nan = std::numeric_limits<float>::quiet_NaN();
                        std::memcpy(xyz.data() + 7 * 12 + 4, &nan, 4);
                        c.set_xyz(xyz);
                      }),
         grpc::StatusCode::INVALID_ARGUMENT, "chunk 2: point 7 has a NaN");
  // A chunk whose bytes do not match its count.
  expect(align_to_map(ingest, "empty", uav, false, 1000, &reply,
                      [](std::uint32_t, pb::AlignAerialToMapRequest& c) { c.set_point_count(5); }),
         grpc::StatusCode::INVALID_ARGUMENT, "point_count needs 60");
  // The stream ends without a chunk marked last.
  expect(align_to_map(ingest, "empty", uav, false, 1000, &reply, {}, /*mark_last=*/false),
         grpc::StatusCode::INVALID_ARGUMENT, "without a chunk marked last");
  // A map with no tiles to align against.
  expect(align_to_map(ingest, "empty", uav, false, 1000, &reply),
         grpc::StatusCode::FAILED_PRECONDITION, "has no tiles yet");
  // Unknown map, another tenant's map, a read key that asks to keep the layer.
  expect(align_to_map(ingest, "nowhere", uav, false, 1000, &reply), grpc::StatusCode::NOT_FOUND,
         "no map named 'nowhere'");
  client::Client other = s.client(s.keys.zeta_ingest);
  expect(align_to_map(other, "empty", uav, false, 1000, &reply), grpc::StatusCode::NOT_FOUND,
         "no map named 'empty'");
  client::Client reader = s.client(s.keys.acme_read);
  expect(align_to_map(reader, "empty", uav, true, 1000, &reply),
         grpc::StatusCode::PERMISSION_DENIED, "role ingest");
  // No layer yet; a layer's own map is not reachable by its name.
  pb::ListTilesRequest list;
  list.set_map("empty");
  list.set_layer("aerial");
  pb::ListTilesResponse tiles;
  auto context = ingest.context();
  expect(ingest.stub().ListTiles(context.get(), list, &tiles), grpc::StatusCode::NOT_FOUND,
         "has no aerial layer");
  auto context2 = ingest.context();
  list.set_map("empty~aerial");
  list.clear_layer();
  expect(ingest.stub().ListTiles(context2.get(), list, &tiles), grpc::StatusCode::NOT_FOUND,
         "no map named");
  // The server still serves.
  EXPECT_EQ(ingest.list_maps().size(), 1u);
}

// The CLI's side of AlignAerialToMap: `waymark align-aerial --server` streams
// a UAV cloud file to this server and aligns it against a small stored map
// (the synthetic airborne trial's LiDAR window); kept twice, the layer keeps
// its id and its tile versions rise; bad input is a clear error and exit 1.
// Each alignment holds its whole UAV cloud, so the server runs a bounded
// number at once and refuses the next (not queues it) until one finishes.
TEST(ServerAerialTest, AlignmentsOverTheServersLimitAreRefusedUntilOneFinishes) {
  AerialServer s(/*max_alignments=*/1);
  client::Client ingest = s.client(s.keys.acme_ingest);
  ingest.open_map("empty");
  PointCloud uav;
  for (int i = 0; i < 300; ++i)
    uav.xyz.emplace_back(static_cast<float>(i % 20), static_cast<float>(i / 20), 1.0f);
  // The first call sends a chunk that is not the last and stays open. Until
  // the server has read that chunk a second call may take the slot itself,
  // and then the held call is the one refused: such a round is started again.
  pb::AlignAerialToMapResponse reply;
  grpc::Status refused;
  grpc::Status ended;
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(30);
  do {
    pb::AlignAerialToMapResponse held_reply;
    auto held_context = ingest.context(false);
    auto held = ingest.stub().AlignAerialToMap(held_context.get(), &held_reply);
    pb::AlignAerialToMapRequest first;
    first.set_map("empty");
    first.set_chunk_index(0);
    first.set_point_count(0);
    ASSERT_TRUE(held->Write(first));
    refused = align_to_map(ingest, "empty", uav, false, 100, &reply);
    // The held call ends; its slot comes back.
    held->WritesDone();
    ended = held->Finish();
  } while (refused.error_code() != grpc::StatusCode::RESOURCE_EXHAUSTED &&
           std::chrono::steady_clock::now() < until);
  ASSERT_EQ(refused.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << refused.error_message();
  EXPECT_NE(refused.error_message().find("1 aerial alignments are running"), std::string::npos)
      << refused.error_message();
  // The call that held the slot was served to its end: its cloud has no last chunk.
  EXPECT_EQ(ended.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << ended.error_message();
  // With the slot given back, the next call is served.
  const grpc::Status served = align_to_map(ingest, "empty", uav, false, 100, &reply);
  EXPECT_EQ(served.error_code(), grpc::StatusCode::FAILED_PRECONDITION) << served.error_message();
  EXPECT_NE(served.error_message().find("has no tiles yet"), std::string::npos)
      << served.error_message();
}

TEST(ServerAerialTest, CliAlignsAUavFileToAStoredMapAndKeepsTheLayerTwice) {
  AerialServer s;
  client::Client ingest = s.client(s.keys.acme_ingest);
  ingest.open_map("site");
  const aerial::Trial trial = aerial::make_trial(aerial::synthetic_airborne(100), 1);
  store_street_map(s.store_uri, "site", trial.target);
  // Colour and intensity go along in the chunks and into the layer's tiles
  // (8-bit colours: 257 times a byte survives the file).
  PointCloud coloured = trial.source;
  coloured.enable(kRgb | kIntensity);
  for (std::size_t i = 0; i < coloured.size(); ++i) {
    const auto byte = static_cast<std::uint16_t>(i % 256);
    coloured.rgb[i] = {static_cast<std::uint16_t>(257 * byte), 0, 257 * 255};
    coloured.intensity[i] = static_cast<float>(i % 100);
  }
  const std::string uav = s.dir.file("uav.ply");
  io::write_cloud(uav, coloured);
  const std::string server = "--server 127.0.0.1:" + std::to_string(s.server->port());
  const std::string ingest_key = " --key " + s.keys.acme_ingest;

  const auto align = [&](const std::string& extra) {
    const test::CommandResult r = test::run_cli("align-aerial " + server + ingest_key +
                                                " --map site '" + uav + "' --json " + extra);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    return nlohmann::json::parse(r.out);
  };
  const nlohmann::json first = align("--keep-layer --chunk-points 20000");
  ASSERT_TRUE(first["converged"].get<bool>()) << first.dump();
  Eigen::Matrix4d estimate;
  for (int k = 0; k < 16; ++k) estimate(k / 4, k % 4) = first["transform"][k].get<double>();
  const aerial::TrialErrors e = aerial::trial_errors(trial, estimate);
  std::cout << "align-aerial --server, synthetic airborne seed 100 trial 1: ds " << e.scale
            << ", rotation " << e.rotation_deg << " deg, translation " << e.translation_m
            << " m against " << first["map_points"] << " map points\n";
  // The bounds of the same trial aligned from whole files (above).
  EXPECT_LT(e.scale, 0.002);
  EXPECT_LT(e.rotation_deg, 0.06);
  EXPECT_LT(e.translation_m, 0.10);
  // The local command's keys, and what the server adds.
  for (const char* key : {"scale", "transform", "rotation", "translation", "matches", "ms",
                          "method", "keypoints", "fitness", "map_points", "map_version"}) {
    EXPECT_TRUE(first.contains(key)) << key;
  }
  EXPECT_EQ(first["rotation"].size(), 9u);
  EXPECT_EQ(first["translation"].size(), 3u);
  EXPECT_NEAR(first["translation"][0].get<double>(), estimate(0, 3), 1e-9);
  EXPECT_EQ(first["uav_points"].get<std::size_t>(), trial.source.size());
  ASSERT_TRUE(first["layer_kept"].get<bool>());
  EXPECT_EQ(first["layer_points"].get<std::size_t>(), trial.source.size());

  // Every tile of the first layer, by key, then the layer kept again.
  const auto layer_tiles = [&] {
    pb::ListTilesRequest list;
    list.set_map("site");
    list.set_layer("aerial");
    pb::ListTilesResponse tiles;
    auto context = ingest.context();
    EXPECT_TRUE(ingest.stub().ListTiles(context.get(), list, &tiles).ok());
    return tiles;
  };
  std::map<std::tuple<int, int, int, unsigned>, std::int64_t> before;
  const pb::ListTilesResponse first_tiles = layer_tiles();
  for (const pb::TileInfo& t : first_tiles.tiles())
    before[{t.key().x(), t.key().y(), t.key().z(), t.key().level()}] = t.version();
  ASSERT_FALSE(before.empty());
  {
    pb::GetTileRequest get;
    get.set_map("site");
    get.set_layer("aerial");
    *get.mutable_key() = first_tiles.tiles(0).key();
    pb::Tile tile;
    auto context = ingest.context();
    ASSERT_TRUE(ingest.stub().GetTile(context.get(), get, &tile).ok());
    const tiles::TilePoints points = tiles::decode_tile(tile.draco(), "layer tile");
    ASSERT_TRUE(points.cloud.has_rgb());
    ASSERT_TRUE(points.cloud.has_intensity());
    for (std::size_t i = 0; i < points.size(); ++i) {
      ASSERT_EQ(points.cloud.rgb[i][0] % 257, 0) << "point " << i;
      ASSERT_EQ(points.cloud.rgb[i][2], 257 * 255) << "point " << i;
    }
  }
  const nlohmann::json second = align("--keep-layer");
  ASSERT_TRUE(second["layer_kept"].get<bool>()) << second.dump();
  EXPECT_EQ(second["layer_id"], first["layer_id"]) << "a replaced layer keeps its map";
  EXPECT_GT(second["layer_version"].get<std::int64_t>(),
            first["layer_version"].get<std::int64_t>());
  const pb::ListTilesResponse after = layer_tiles();
  std::size_t again = 0;
  for (const pb::TileInfo& t : after.tiles()) {
    const auto it = before.find({t.key().x(), t.key().y(), t.key().z(), t.key().level()});
    if (it == before.end()) continue;
    ++again;
    EXPECT_GT(t.version(), it->second) << "a tile's version went down or stayed";
  }
  EXPECT_EQ(again, before.size()) << "the same cloud covers the same tiles";

  // Bad input: the file, the map, the key; each a one-line error and exit 1.
  const auto refused = [&](const std::string& args, const std::string& words) {
    const test::CommandResult r = test::run_cli("align-aerial " + server + " " + args);
    EXPECT_EQ(r.exit_code, 1) << r.err;
    EXPECT_NE(r.err.find(words), std::string::npos) << r.err;
    EXPECT_TRUE(r.out.empty()) << r.out;
  };
  refused(ingest_key + " --map site '" + s.dir.file("missing.ply") + "' --json", "missing.ply");
  refused(ingest_key + " --map nowhere '" + uav + "' --json", "NOT_FOUND: no map named 'nowhere'");
  refused("--key " + s.keys.acme_read + " --map site '" + uav + "' --keep-layer --json",
          "PERMISSION_DENIED: keep_layer writes the map's aerial layer");
  const test::CommandResult no_key =
      test::run_cli("align-aerial " + server + " --map site '" + uav + "'", "WAYMARK_KEY=");
  EXPECT_EQ(no_key.exit_code, 2) << no_key.err;
  // Read keys align (without keeping a layer).
  const test::CommandResult read = test::run_cli("align-aerial " + server + " --key " +
                                                 s.keys.acme_read + " --map site '" + uav + "'");
  EXPECT_EQ(read.exit_code, 0) << read.err;
  EXPECT_EQ(read.out.rfind("converged (", 0), 0u) << read.out;
  EXPECT_NE(read.out.find("T_map_uav"), std::string::npos) << read.out;
}

}  // namespace
}  // namespace waymark::server
