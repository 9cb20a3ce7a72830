// The MapStore contract (every backend must pass it) and its SQLite
// instantiation.
#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <set>

#include "common/error.hpp"
#include "map/cloud_blob.hpp"
#include "map_fixtures.hpp"
#include "map_store_contract.hpp"
#include "mapping/aerial_map.hpp"
#include "store/sqlite_store.hpp"

namespace waymark::test {
namespace {

using map::Keyframe;
using map::MapInfo;
using tiles::CellKey;
using tiles::TileKey;

void expect_same_cloud(const PointCloud& a, const PointCloud& b) {
  EXPECT_EQ(a.fields, b.fields);
  EXPECT_EQ(a.origin, b.origin);
  EXPECT_EQ(a.timestamp, b.timestamp);
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) ASSERT_EQ(a.xyz[i], b.xyz[i]) << "point " << i;
  EXPECT_EQ(a.intensity, b.intensity);
  EXPECT_EQ(a.ring, b.ring);
  EXPECT_EQ(a.time, b.time);
  EXPECT_EQ(a.rgb, b.rgb);
  EXPECT_EQ(a.label, b.label);
  EXPECT_EQ(a.instance, b.instance);
}

Keyframe full_keyframe(map::SessionId session) {
  Keyframe k = synthetic_keyframe(session, 7, pose_at(3.5, -2.25, 0.4), 500, 99, true);
  k.cloud.origin = {0.5, -0.25, 1.0};
  k.cloud.enable(kRing | kTime | kInstance);
  for (std::size_t i = 0; i < k.cloud.size(); ++i) {
    k.cloud.ring[i] = static_cast<std::uint16_t>(i % 64);
    k.cloud.time[i] = 1e9 + i * 1e-5;
    k.cloud.instance[i] = static_cast<std::uint16_t>(i / 10);
  }
  k.descriptors = std::string("\0\1binary\0descriptor", 19);
  k.gnss = {{12.5, {44.05, -123.07, 130.25}, {0.02, 0.03, 0.05}},
            {12.6, {44.06, -123.08, 131.0}, {1, 1, 2}}};
  return k;
}

TEST_P(MapStoreContract, MapsAreCreatedFoundAndListed) {
  auto store = open();
  map::TilingConfig tiling;
  tiling.tile_edge_m = 50.0;
  tiling.precision_m = 0.005;
  tiling.lod.voxel_m = {2.0, 0.5, 0.1};
  tiling.lod.resolution_m = 0.03;
  const MapInfo a = store->create_map("campus", tiling);
  const MapInfo b = store->create_map("harbour");
  EXPECT_NE(a.id, b.id);
  EXPECT_EQ(a.name, "campus");
  EXPECT_FALSE(a.origin);
  const MapInfo found = *store->find_map("campus");
  EXPECT_EQ(found.id, a.id);
  EXPECT_EQ(found.tiling.tile_edge_m, 50.0);
  EXPECT_EQ(found.tiling.precision_m, 0.005);
  EXPECT_EQ(found.tiling.lod.voxel_m, tiling.lod.voxel_m);
  EXPECT_EQ(found.tiling.lod.resolution_m, 0.03);
  EXPECT_EQ(store->find_map("harbour")->tiling.lod.resolution_m, 0.0);
  EXPECT_FALSE(store->find_map("nowhere"));
  EXPECT_EQ(store->list_maps().size(), 2u);
  EXPECT_THROW(store->create_map("campus"), InputError);
  EXPECT_THROW(store->create_map(""), InputError);
  tiling.tile_edge_m = -1;
  EXPECT_THROW(store->create_map("bad", tiling), InputError);
  EXPECT_THROW(store->get_map(a.id + b.id + 100), InputError);
}

TEST_P(MapStoreContract, GeodeticOriginIsKeptAndBumpsTheVersion) {
  auto store = open();
  const MapInfo m = store->create_map("m");
  store->set_geodetic_origin(m.id, {44.0519, -123.0867, 130.5});
  const MapInfo after = store->get_map(m.id);
  ASSERT_TRUE(after.origin);
  EXPECT_EQ(after.origin->lat_deg, 44.0519);
  EXPECT_EQ(after.origin->lon_deg, -123.0867);
  EXPECT_EQ(after.origin->h_m, 130.5);
  EXPECT_GT(after.version, m.version);
  EXPECT_THROW(store->set_geodetic_origin(m.id, {95.0, 0.0, 0.0}), InputError);
}

TEST_P(MapStoreContract, SessionsBelongToTheirMap) {
  auto store = open();
  const MapInfo a = store->create_map("a");
  const MapInfo b = store->create_map("b");
  const auto s1 = store->create_session(a.id, "monday", "spinning");
  const auto s2 = store->create_session(a.id, "tuesday", "solid-state");
  store->create_session(b.id, "other", "spinning");
  const auto sessions = store->list_sessions(a.id);
  ASSERT_EQ(sessions.size(), 2u);
  EXPECT_EQ(sessions[0].id, s1.id);
  EXPECT_EQ(sessions[1].name, "tuesday");
  EXPECT_EQ(store->get_session(s2.id).sensor, "solid-state");
  EXPECT_EQ(store->get_session(s2.id).map, a.id);
  EXPECT_THROW(store->get_session(s2.id + 1000), InputError);
  EXPECT_THROW(store->create_session(a.id + b.id + 1000, "x", "y"), InputError);
}

TEST_P(MapStoreContract, KeyframesRoundTripExactly) {
  auto store = open();
  const MapInfo m = store->create_map("m");
  const auto s = store->create_session(m.id, "run", "spinning");
  const Keyframe k = full_keyframe(s.id);
  const map::KeyframeId id = store->add_keyframe(k);
  const Keyframe back = store->get_keyframe(id);
  EXPECT_EQ(back.id, id);
  EXPECT_EQ(back.session, s.id);
  EXPECT_EQ(back.sequence, 7);
  EXPECT_EQ(back.timestamp, k.timestamp);
  EXPECT_EQ(back.pose.matrix(), k.pose.matrix());
  EXPECT_EQ(back.descriptors, k.descriptors);
  ASSERT_EQ(back.gnss.size(), 2u);
  EXPECT_EQ(back.gnss[1].position.lon_deg, -123.08);
  EXPECT_EQ(back.gnss[0].sigma_enu_m, k.gnss[0].sigma_enu_m);
  expect_same_cloud(back.cloud, k.cloud);
  const auto listed = store->list_keyframes(m.id);
  ASSERT_EQ(listed.size(), 1u);
  EXPECT_EQ(listed[0].points, k.cloud.size());
  EXPECT_FALSE(listed[0].tiled);
  EXPECT_EQ(store->untiled_keyframes(m.id), std::vector<map::KeyframeId>{id});
  EXPECT_GT(store->get_map(m.id).version, m.version);

  EXPECT_THROW(store->get_keyframe(id + 1000), InputError);
  Keyframe orphan = k;
  orphan.session = s.id + 1000;
  EXPECT_THROW(store->add_keyframe(orphan), InputError);
  Keyframe bad = k;
  bad.pose.translation().x() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(store->add_keyframe(bad), InputError);
}

TEST_P(MapStoreContract, KeyframeListingsFilterBySessionAndTime) {
  auto store = open();
  const MapInfo m = store->create_map("m");
  const auto s1 = store->create_session(m.id, "one", "spinning");
  const auto s2 = store->create_session(m.id, "two", "spinning");
  for (int i = 0; i < 6; ++i) {
    store->add_keyframe(synthetic_keyframe(i % 2 ? s2.id : s1.id, i, pose_at(i, 0), 10, i));
  }
  map::KeyframeFilter only_two;
  only_two.session = s2.id;
  const auto two = store->list_keyframes(m.id, only_two);
  ASSERT_EQ(two.size(), 3u);
  for (const auto& k : two) EXPECT_EQ(k.session, s2.id);
  map::KeyframeFilter window;
  window.time_min = 101.0;  // synthetic keyframes are stamped 100 + sequence
  window.time_max = 103.0;
  const auto in_window = store->list_keyframes(m.id, window);
  ASSERT_EQ(in_window.size(), 3u);
  EXPECT_EQ(in_window.front().sequence, 1);
  EXPECT_EQ(in_window.back().sequence, 3);
}

TEST_P(MapStoreContract, MovingKeyframesMarksThemUntiled) {
  auto store = open();
  const MapInfo m = store->create_map("m");
  const auto s = store->create_session(m.id, "run", "spinning");
  const auto a = store->add_keyframe(synthetic_keyframe(s.id, 0, pose_at(0, 0), 10, 1));
  const auto b = store->add_keyframe(synthetic_keyframe(s.id, 1, pose_at(5, 0), 10, 2));
  store->set_keyframe_cells(a, {{0, 0, 0}, {1, 0, 0}});
  store->set_keyframe_cells(b, {{0, 0, 0}});
  EXPECT_TRUE(store->untiled_keyframes(m.id).empty());
  const std::int64_t before = store->get_map(m.id).version;
  const Eigen::Isometry3d moved = pose_at(0.5, 0.25, 0.1);
  store->update_poses({{a, moved}});
  EXPECT_EQ(store->untiled_keyframes(m.id), std::vector<map::KeyframeId>{a});
  EXPECT_TRUE(store->get_keyframe(a).pose.matrix().isApprox(moved.matrix(), 0.0));
  EXPECT_GT(store->get_map(m.id).version, before);
  // The recorded cells stay until the builder records new ones.
  EXPECT_EQ(store->keyframe_cells(a).size(), 2u);
  EXPECT_THROW(store->update_poses({{a + b + 100, moved}}), InputError);
}

TEST_P(MapStoreContract, CellIndexAnswersBothWays) {
  auto store = open();
  const MapInfo m = store->create_map("m");
  const auto s = store->create_session(m.id, "run", "spinning");
  const auto a = store->add_keyframe(synthetic_keyframe(s.id, 0, pose_at(0, 0), 10, 1));
  const auto b = store->add_keyframe(synthetic_keyframe(s.id, 1, pose_at(5, 0), 10, 2));
  store->set_keyframe_cells(a, {{-1, 0, 0}, {0, 0, 0}});
  store->set_keyframe_cells(b, {{0, 0, 0}, {0, 5, -2}});
  EXPECT_EQ(store->cell_keyframes(m.id, {0, 0, 0}), (std::vector<map::KeyframeId>{a, b}));
  EXPECT_EQ(store->cell_keyframes(m.id, {0, 5, -2}), (std::vector<map::KeyframeId>{b}));
  EXPECT_TRUE(store->cell_keyframes(m.id, {9, 9, 9}).empty());
  store->set_keyframe_cells(a, {{3, 3, 3}});  // replaces, not adds
  EXPECT_EQ(store->keyframe_cells(a), (std::vector<CellKey>{{3, 3, 3}}));
  EXPECT_EQ(store->cell_keyframes(m.id, {0, 0, 0}), (std::vector<map::KeyframeId>{b}));
}

TEST_P(MapStoreContract, ScansAreKeptInSequenceOrder) {
  auto store = open();
  const MapInfo m = store->create_map("m");
  const auto s = store->create_session(m.id, "run", "spinning");
  const auto k = store->add_keyframe(synthetic_keyframe(s.id, 0, pose_at(0, 0), 10, 1));
  store->put_scans(
      s.id, {{2, 0.2, k, pose_at(2, 0)}, {0, 0.0, k, pose_at(0, 0)}, {1, 0.1, k, pose_at(1, 0)}});
  store->put_scans(s.id, {{1, 0.1, k, pose_at(1.5, 0)}});  // replaces scan 1
  const auto scans = store->list_scans(s.id);
  ASSERT_EQ(scans.size(), 3u);
  EXPECT_EQ(scans[0].sequence, 0);
  EXPECT_EQ(scans[2].timestamp, 0.2);
  EXPECT_EQ(scans[1].keyframe_T_scan.translation().x(), 1.5);
  EXPECT_THROW(store->put_scans(s.id, {{5, 0.5, k + 100, pose_at(0, 0)}}), InputError);
}

TEST_P(MapStoreContract, DeletingASessionTakesItsKeyframesScansEdgesAndCellsOnly) {
  auto store = open();
  const MapInfo m = store->create_map("m");
  const auto gone = store->create_session(m.id, "gone", "spinning");
  const auto kept = store->create_session(m.id, "kept", "spinning");
  const auto a = store->add_keyframe(synthetic_keyframe(gone.id, 0, pose_at(0, 0), 10, 1));
  const auto b = store->add_keyframe(synthetic_keyframe(gone.id, 1, pose_at(1, 0), 10, 2));
  const auto c = store->add_keyframe(synthetic_keyframe(kept.id, 0, pose_at(0, 0), 10, 3));
  const auto d = store->add_keyframe(synthetic_keyframe(kept.id, 1, pose_at(1, 0), 10, 4));
  store->put_scans(gone.id, {{0, 0.0, a, pose_at(0, 0)}});
  store->put_scans(kept.id, {{0, 0.0, c, pose_at(0, 0)}});
  map::Edge within;
  within.from = a;
  within.to = b;
  store->add_edge(within);
  map::Edge between = within;
  between.to = c;  // a loop from the deleted session into the kept one
  store->add_edge(between);
  map::Edge kept_edge = within;
  kept_edge.from = c;
  kept_edge.to = d;
  store->add_edge(kept_edge);
  store->set_keyframe_cells(a, {{0, 0, 0}});
  store->set_keyframe_cells(c, {{0, 0, 0}});
  store->put_tile(m.id, {{0, 0, 0}, 0}, "tile", 1);
  const std::int64_t before = store->get_map(m.id).version;

  store->delete_session(gone.id);
  EXPECT_GT(store->get_map(m.id).version, before);
  ASSERT_EQ(store->list_sessions(m.id).size(), 1u);
  EXPECT_EQ(store->list_sessions(m.id)[0].id, kept.id);
  const auto keyframes = store->list_keyframes(m.id);
  ASSERT_EQ(keyframes.size(), 2u);
  EXPECT_EQ(keyframes[0].id, c);
  EXPECT_TRUE(store->list_scans(gone.id).empty());
  EXPECT_EQ(store->list_scans(kept.id).size(), 1u);
  const auto edges = store->list_edges(m.id);
  ASSERT_EQ(edges.size(), 1u);
  EXPECT_EQ(edges[0].from, c);
  EXPECT_EQ(store->cell_keyframes(m.id, {0, 0, 0}), (std::vector<map::KeyframeId>{c}));
  EXPECT_TRUE(store->get_tile(m.id, {{0, 0, 0}, 0})) << "tiles are the caller's to rebuild";
  EXPECT_THROW(store->get_session(gone.id), InputError);
  EXPECT_THROW(store->delete_session(gone.id), InputError);
}

// A flat cloud over whole tile columns [first, last] along x (one row in y).
PointCloud columns_cloud(int first, int last, double edge_m) {
  PointCloud cloud;
  for (int column = first; column <= last; ++column) {
    for (int i = 0; i < 40; ++i) {
      for (int j = 0; j < 40; ++j) {
        cloud.xyz.emplace_back(static_cast<float>((column + (i + 0.5) / 40.0) * edge_m),
                               static_cast<float>((j + 0.5) / 40.0 * edge_m), 0.1f * (i % 3));
      }
    }
  }
  return cloud;
}

// A replaced aerial layer keeps its map: every tile it had that the new
// cloud also covers comes back at a higher version, and one it no longer
// covers is gone (as ListTiles shows a removed tile: absent).
TEST_P(MapStoreContract, AReplacedAerialLayerKeepsItsMapAndItsTileVersionsRise) {
  auto store = open();
  const MapInfo m = store->create_map("site");
  const double edge = m.tiling.tile_edge_m;
  const Eigen::Matrix4d identity = Eigen::Matrix4d::Identity();
  const PointCloud first = columns_cloud(0, 2, edge);
  const mapping::AerialLayerInfo one = mapping::keep_aerial_layer(*store, m, first, identity);
  const auto tiles_one = store->list_tiles(one.layer.id);
  std::map<TileKey, std::int64_t> version_one;
  std::int64_t newest_one = 0;
  for (const map::TileMeta& t : tiles_one) {
    version_one[t.key] = t.version;
    newest_one = std::max(newest_one, t.version);
  }
  ASSERT_FALSE(version_one.empty());

  const PointCloud second = columns_cloud(1, 3, edge);  // column 0 left, column 3 new
  const mapping::AerialLayerInfo two = mapping::keep_aerial_layer(*store, m, second, identity);
  EXPECT_EQ(two.layer.id, one.layer.id) << "the layer keeps its map";
  EXPECT_GT(two.layer.version, one.layer.version);
  ASSERT_EQ(store->list_sessions(two.layer.id).size(), 1u) << "the old cloud's session is gone";
  std::size_t rewritten = 0, removed = 0;
  std::uint64_t points = 0;
  std::set<TileKey> listed;
  for (const map::TileMeta& t : store->list_tiles(two.layer.id)) {
    listed.insert(t.key);
    points += t.points;
    EXPECT_GT(t.version, newest_one) << "a tile of the new layer at or below an old version";
    if (version_one.count(t.key)) ++rewritten;
  }
  for (const auto& [key, version] : version_one) {
    if (key.cell.x != 0) continue;
    EXPECT_FALSE(listed.count(key)) << "a tile of the dropped column is still listed";
    EXPECT_FALSE(store->get_tile(two.layer.id, key)) << "and still readable";
    ++removed;
  }
  EXPECT_GT(rewritten, 0u);
  EXPECT_GT(removed, 0u);
  EXPECT_EQ(two.tiling.tiles_removed, removed);
  EXPECT_EQ(points, second.size()) << "each point of the new cloud in the layer once";
  // The map's own tiles and sessions are untouched.
  EXPECT_TRUE(store->list_tiles(m.id).empty());
  EXPECT_TRUE(store->list_sessions(m.id).empty());
}

// Which keyframes' map-level work is done: a keyframe is stored unworked,
// marking it is per keyframe and per map, and a deleted one has nothing
// left to do.
TEST_P(MapStoreContract, KeyframesAreStoredUnworkedUntilTheirWorkIsMarked) {
  auto store = open();
  const MapInfo m = store->create_map("m");
  const MapInfo other = store->create_map("other");
  const auto s = store->create_session(m.id, "run", "spinning");
  const auto so = store->create_session(other.id, "run", "spinning");
  const map::KeyframeId a = store->add_keyframe(synthetic_keyframe(s.id, 0, pose_at(0, 0), 10, 1));
  const map::KeyframeId b = store->add_keyframe(synthetic_keyframe(s.id, 1, pose_at(1, 0), 10, 1));
  const map::KeyframeId c = store->add_keyframe(synthetic_keyframe(so.id, 0, pose_at(0, 0), 10, 1));
  EXPECT_EQ(store->unworked_keyframes(m.id), (std::vector<map::KeyframeId>{a, b}));
  EXPECT_FALSE(store->worked(a));
  store->mark_worked(b);
  EXPECT_TRUE(store->worked(b));
  EXPECT_EQ(store->unworked_keyframes(m.id), std::vector<map::KeyframeId>{a});
  EXPECT_EQ(store->unworked_keyframes(other.id), std::vector<map::KeyframeId>{c});
  {
    map::Transaction rolled_back(*store);
    store->mark_worked(a);
  }
  EXPECT_FALSE(store->worked(a)) << "a mark in a rolled back transaction stayed";
  store->delete_session(s.id);
  EXPECT_TRUE(store->unworked_keyframes(m.id).empty());
  EXPECT_TRUE(store->worked(a)) << "a deleted keyframe has nothing left to do";
}

TEST_P(MapStoreContract, EdgesRoundTripAndCanBeRemoved) {
  auto store = open();
  const MapInfo m = store->create_map("m");
  const MapInfo other = store->create_map("other");
  const auto s = store->create_session(m.id, "run", "spinning");
  const auto so = store->create_session(other.id, "run", "spinning");
  const auto a = store->add_keyframe(synthetic_keyframe(s.id, 0, pose_at(0, 0), 10, 1));
  const auto b = store->add_keyframe(synthetic_keyframe(s.id, 1, pose_at(1, 0), 10, 2));
  const auto c = store->add_keyframe(synthetic_keyframe(so.id, 0, pose_at(0, 0), 10, 3));
  map::Edge loop;
  loop.from = a;
  loop.to = b;
  loop.kind = map::EdgeKind::kLoop;
  loop.from_T_to = pose_at(1.0, 0.01, 0.002);
  for (int i = 0; i < 36; ++i) loop.information.data()[i] = i * 0.5;
  const auto id = store->add_edge(loop);
  map::Edge odometry = loop;
  odometry.kind = map::EdgeKind::kOdometry;
  store->add_edge(odometry);
  const auto edges = store->list_edges(m.id);
  ASSERT_EQ(edges.size(), 2u);
  EXPECT_EQ(edges[0].id, id);
  EXPECT_EQ(edges[0].kind, map::EdgeKind::kLoop);
  EXPECT_EQ(edges[0].information, loop.information);
  EXPECT_EQ(edges[0].from_T_to.matrix(), loop.from_T_to.matrix());
  map::Edge across = loop;
  across.to = c;
  EXPECT_THROW(store->add_edge(across), InputError);
  store->remove_edge(id);
  EXPECT_EQ(store->list_edges(m.id).size(), 1u);
  EXPECT_THROW(store->remove_edge(id), InputError);
}

TEST_P(MapStoreContract, EveryTileWriteGetsANewVersion) {
  auto store = open();
  const MapInfo m = store->create_map("m");
  const TileKey a{{0, 0, 0}, 1};
  const TileKey b{{-3, 2, 0}, 0};
  const std::int64_t v1 = store->put_tile(m.id, a, "first", 5);
  const std::int64_t v2 = store->put_tile(m.id, a, std::string("sec\0nd", 6), 6);
  EXPECT_GT(v2, v1);
  store->put_tile(m.id, b, "b", 1);
  const auto tiles = store->list_tiles(m.id);
  ASSERT_EQ(tiles.size(), 2u);
  EXPECT_EQ(tiles[0].key, b) << "level 0 sorts first";
  EXPECT_EQ(tiles[1].version, v2);
  EXPECT_EQ(tiles[1].bytes, 6u);
  const auto record = store->get_tile(m.id, a);
  ASSERT_TRUE(record);
  EXPECT_EQ(record->data, std::string("sec\0nd", 6));
  EXPECT_EQ(record->meta.points, 6u);
  store->remove_tile(m.id, a);
  EXPECT_FALSE(store->get_tile(m.id, a));
  EXPECT_GT(store->put_tile(m.id, a, "again", 1), v2) << "versions keep growing after removal";
  EXPECT_THROW(store->put_tile(m.id, {{1 << 22, 0, 0}, 0}, "x", 1), InputError);
}

TEST_P(MapStoreContract, TransactionsCommitTogetherOrNotAtAll) {
  auto store = open();
  const MapInfo m = store->create_map("m");
  const auto s = store->create_session(m.id, "run", "spinning");
  {
    map::Transaction tx(*store);
    store->add_keyframe(synthetic_keyframe(s.id, 0, pose_at(0, 0), 10, 1));
    store->put_tile(m.id, {{0, 0, 0}, 0}, "t", 1);
  }  // not committed: rolled back
  EXPECT_TRUE(store->list_keyframes(m.id).empty());
  EXPECT_TRUE(store->list_tiles(m.id).empty());
  {
    map::Transaction outer(*store);
    store->add_keyframe(synthetic_keyframe(s.id, 1, pose_at(0, 0), 10, 2));
    {
      map::Transaction inner(*store);
      store->add_keyframe(synthetic_keyframe(s.id, 2, pose_at(0, 0), 10, 3));
    }  // the inner part alone is undone
    outer.commit();
  }
  const auto kept = store->list_keyframes(m.id);
  ASSERT_EQ(kept.size(), 1u);
  EXPECT_EQ(kept[0].sequence, 1);
}

TEST_P(MapStoreContract, CommittedDataSurvivesReopening) {
  map::KeyframeId id = 0;
  std::int64_t version = 0;
  {
    auto store = open();
    const MapInfo m = store->create_map("kept");
    const auto s = store->create_session(m.id, "run", "spinning");
    id = store->add_keyframe(full_keyframe(s.id));
    store->put_tile(m.id, {{1, 2, 3}, 0}, "tile", 1);
    version = store->get_map(m.id).version;
  }
  auto store = open();
  const auto m = store->find_map("kept");
  ASSERT_TRUE(m);
  EXPECT_EQ(m->version, version);
  expect_same_cloud(store->get_keyframe(id).cloud, full_keyframe(0).cloud);
  EXPECT_EQ(store->get_tile(m->id, {{1, 2, 3}, 0})->data, "tile");
}

StoreBackend sqlite_backend() {
  return {"Sqlite", [](const std::filesystem::path& dir) -> std::unique_ptr<map::MapStore> {
            return map::open_map_store("sqlite:" + (dir / "map.db").string());
          }};
}

INSTANTIATE_TEST_SUITE_P(Backends, MapStoreContract, ::testing::Values(sqlite_backend()),
                         backend_name);

// ---- SQLite specifics and the keyframe cloud blob ----------------------------

TEST(SqliteStore, FileIsAWalDatabaseThatPassesIntegrityCheck) {
  TempDir dir;
  const std::string path = dir.file("map.db");
  store::SqliteStore store(path);
  const MapInfo m = store.create_map("m");
  const map::KeyframeId k = store.add_keyframe(
      synthetic_keyframe(store.create_session(m.id, "r", "s").id, 0, pose_at(0, 0), 100, 1));
  store.set_keyframe_cells(k, {tiles::CellKey{0, 0, 0}, tiles::CellKey{1, 0, 0}});
  EXPECT_EQ(store.integrity_check(), "ok");
  EXPECT_TRUE(std::filesystem::exists(path + "-wal"));
  EXPECT_EQ(store.location(), path);
}

TEST(CloudBlob, RefusesBytesThatAreNotOne) {
  const PointCloud c = synthetic_cloud(50, 3, true);
  const std::string blob = map::encode_cloud_blob(c);
  expect_same_cloud(map::decode_cloud_blob(blob, "kf"), c);
  EXPECT_THROW(map::decode_cloud_blob(blob.substr(0, blob.size() - 1), "kf"), InputError);
  EXPECT_THROW(map::decode_cloud_blob(blob + "x", "kf"), InputError);
  EXPECT_THROW(map::decode_cloud_blob("WMKC", "kf"), InputError);
  std::string lying = blob;
  lying[12] = '\xff';  // the point count
  EXPECT_THROW(map::decode_cloud_blob(lying, "kf"), InputError);
}

}  // namespace
}  // namespace waymark::test
