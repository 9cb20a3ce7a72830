// The mapping pipeline (core/mapping): MapBuilder and Session driven
// directly and through `waymark map build`, on simulated drives.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <thread>

#include "cloud/io.hpp"
#include "cloud/sequence.hpp"
#include "common/error.hpp"
#include "eval/metrics.hpp"
#include "eval/trajectory.hpp"
#include "mapping/map_builder.hpp"
#include "sim/simulator.hpp"
#include "store/sqlite_store.hpp"
#include "test_support.hpp"

namespace waymark::mapping {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// A short simulated 32-beam drive through the urban scene, with per-point
// times: at 10 Hz and town speed a sweep smears the scene by about a metre,
// so deskewing matters.
sim::SimConfig drive_config(std::uint64_t seed, double length_m) {
  sim::SimConfig config;
  config.scene = "urban";
  config.sensor = "hdl32";
  config.trajectory = "loop";
  config.length_m = length_m;
  config.seed = seed;
  config.threads = 2;
  return config;
}

std::string simulate(const test::TempDir& dir, const std::string& name, sim::SimConfig config) {
  config.out = dir.file(name);
  sim::run_simulation(config, nullptr);
  return config.out;
}

// What a scan file of the drive holds, made from the simulator's frame in
// memory: float positions and intensity (KITTI .bin), float32 per-point
// times (times/NNNNNN.bin), the sweep time relative to frame 0 (times.txt).
PointCloud as_read_from_disk(const sim::Scan& scan, double frame0_time) {
  PointCloud cloud;
  cloud.enable(kIntensity | kTime);
  cloud.resize(scan.cloud.size());
  for (std::size_t i = 0; i < scan.cloud.size(); ++i) {
    cloud.xyz[i] = scan.cloud.position(i).cast<float>();
    cloud.intensity[i] = scan.cloud.intensity[i];
    cloud.time[i] = static_cast<float>(scan.cloud.time[i]);
  }
  cloud.timestamp = scan.time - frame0_time;
  return cloud;
}

json run_json(const std::string& args) {
  const test::CommandResult r = test::run_cli(args + " --json");
  EXPECT_EQ(r.exit_code, 0) << args << "\n" << r.err;
  return r.exit_code == 0 ? json::parse(r.out) : json::object();
}

eval::Trajectory read_kitti(const std::string& path) {
  return eval::read_trajectory(path, eval::PoseFormat::kKitti);
}

struct DriveError {
  double t_rel_pct = 0.0;
  double ate_m = 0.0;
};

DriveError score(const std::string& gt_path, const std::string& est_path) {
  const auto gt = read_kitti(gt_path);
  const auto est = read_kitti(est_path);
  EXPECT_EQ(gt.size(), est.size());
  DriveError e;
  const auto kitti = eval::kitti_relative_error(gt.poses, est.poses, {10.0, 20.0, 30.0}, 5);
  e.t_rel_pct = kitti.t_rel_pct.value_or(1e9);
  e.ate_m = eval::absolute_trajectory_error(gt.poses, est.poses).rmse_m;
  return e;
}

// map build, then map poses of its one session.
DriveError build_and_score(const test::TempDir& dir, const std::string& drive,
                           const std::string& tag) {
  const std::string store = dir.file(tag + ".db");
  const json built = run_json("map build '" + drive + "' --store '" + store + "' --map m");
  const std::string poses = dir.file(tag + "-poses.txt");
  run_json("map poses --store '" + store + "' --map m --session " +
           std::to_string(built["session_ids"][0].get<long>()) + " --out '" + poses + "'");
  return score(drive + "/poses.txt", poses);
}

TEST(MapBuild, DeskewsWithPerPointTimes) {
  test::TempDir dir;
  const std::string drive = simulate(dir, "drive", drive_config(21, 45.0));
  // The same scans without their per-point times: nothing to deskew with.
  const std::string bare = dir.file("bare");
  fs::copy(drive, bare, fs::copy_options::recursive);
  fs::remove_all(fs::path(bare) / "times");

  const DriveError with_times = build_and_score(dir, drive, "timed");
  const DriveError without = build_and_score(dir, bare, "bare");
  EXPECT_LT(with_times.t_rel_pct, 0.5 * without.t_rel_pct)
      << "with times " << with_times.t_rel_pct << " %, without " << without.t_rel_pct << " %";
  EXPECT_LT(with_times.t_rel_pct, 0.5);
}

TEST(MapBuild, PosesAreAsGoodAsOdometry) {
  test::TempDir dir;
  const std::string drive = simulate(dir, "drive", drive_config(23, 45.0));
  const std::string odometry_poses = dir.file("odometry.txt");
  run_json("odometry '" + drive + "' --out '" + odometry_poses + "'");
  const DriveError odometry = score(drive + "/poses.txt", odometry_poses);
  const DriveError mapped = build_and_score(dir, drive, "map");
  EXPECT_LE(mapped.t_rel_pct, 1.1 * odometry.t_rel_pct + 1e-3)
      << "map poses " << mapped.t_rel_pct << " %, odometry " << odometry.t_rel_pct << " %";
  EXPECT_LE(mapped.ate_m, 1.1 * odometry.ate_m + 1e-3);
}

TEST(ScanSequence, DeskewedDriveCarriesNoPointTimes) {
  test::TempDir dir;
  sim::SimConfig config = drive_config(5, 10.0);
  config.deskew = true;
  config.max_frames = 2;
  const std::string drive = simulate(dir, "deskewed", config);
  EXPECT_FALSE(fs::exists(fs::path(drive) / "times")) << "times beside deskewed points";
  // An older deskewed drive that still has them: the reader ignores them.
  fs::create_directories(fs::path(drive) / "times");
  const io::ScanSequence sequence(drive);
  EXPECT_FALSE(sequence.uses_point_times());
  const io::SequenceScan scan = sequence.read(1);
  EXPECT_FALSE(scan.cloud.has_time());
  EXPECT_GT(scan.cloud.timestamp, 0.0);

  config.deskew = false;
  const io::ScanSequence timed(simulate(dir, "timed", config));
  EXPECT_TRUE(timed.uses_point_times());
  EXPECT_TRUE(timed.read(1).cloud.has_time());
}

TEST(ScanSequence, RefusesABadTimesFile) {
  test::TempDir dir;
  sim::SimConfig config = drive_config(5, 10.0);
  config.max_frames = 2;
  const std::string drive = simulate(dir, "drive", config);
  {
    std::ofstream times(fs::path(drive) / "times.txt");
    times << "0.0\nnot-a-time\n";
  }
  try {
    io::ScanSequence sequence(drive);
    FAIL() << "a times.txt with a word in it was read";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("times.txt"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("line 2"), std::string::npos) << e.what();
  }
}

// Keyframes, scans and tiles of a store's only map, for comparison.
struct MapContent {
  std::vector<map::KeyframeMeta> keyframes;
  std::vector<map::ScanPose> scans;
  std::vector<std::pair<map::TileMeta, std::string>> tiles;
};

MapContent read_map(const std::string& path) {
  store::SqliteStore store(path);
  const auto maps = store.list_maps();
  EXPECT_EQ(maps.size(), 1u);
  MapContent c;
  c.keyframes = store.list_keyframes(maps.at(0).id);
  for (const auto& s : store.list_sessions(maps[0].id)) {
    const auto scans = store.list_scans(s.id);
    c.scans.insert(c.scans.end(), scans.begin(), scans.end());
  }
  for (const auto& t : store.list_tiles(maps[0].id))
    c.tiles.emplace_back(t, store.get_tile(maps[0].id, t.key)->data);
  return c;
}

TEST(MapBuilder, CliAndSessionBuildTheSameMap) {
  test::TempDir dir;
  sim::SimConfig config = drive_config(9, 25.0);
  const std::string drive = simulate(dir, "drive", config);
  const std::string cli_store = dir.file("cli.db");
  run_json("map build '" + drive + "' --store '" + cli_store + "' --map m");

  // The same drive straight from the simulator into a Session.
  const std::string direct_store = dir.file("direct.db");
  {
    MapBuilder builder(store_factory(direct_store));
    map::TilingConfig tiling;  // map build's defaults
    tiling.lod.resolution_m = 0.05;
    const map::MapInfo m = builder.open_map("m", tiling);
    const auto session = builder.open_session(m.id, "drive");
    sim::Simulation sim(config);
    for (std::size_t i = 0; i < sim.frame_count(); ++i)
      session->add_scan(as_read_from_disk(sim.frame(i), sim.frame_time(0)));
    session->close();
  }
  const MapContent a = read_map(cli_store);
  const MapContent b = read_map(direct_store);
  ASSERT_GT(a.keyframes.size(), 2u);
  ASSERT_EQ(a.keyframes.size(), b.keyframes.size());
  for (std::size_t i = 0; i < a.keyframes.size(); ++i) {
    EXPECT_EQ(a.keyframes[i].sequence, b.keyframes[i].sequence);
    EXPECT_EQ(a.keyframes[i].points, b.keyframes[i].points);
    EXPECT_TRUE(a.keyframes[i].pose.isApprox(b.keyframes[i].pose, 0.0)) << "keyframe " << i;
  }
  ASSERT_EQ(a.scans.size(), b.scans.size());
  for (std::size_t i = 0; i < a.scans.size(); ++i) {
    EXPECT_EQ(a.scans[i].sequence, b.scans[i].sequence);
    EXPECT_TRUE(a.scans[i].keyframe_T_scan.isApprox(b.scans[i].keyframe_T_scan, 0.0));
  }
  ASSERT_EQ(a.tiles.size(), b.tiles.size());
  ASSERT_GT(a.tiles.size(), 0u);
  for (std::size_t i = 0; i < a.tiles.size(); ++i) {
    EXPECT_EQ(a.tiles[i].first.key, b.tiles[i].first.key);
    EXPECT_TRUE(a.tiles[i].second == b.tiles[i].second) << "tile " << i << " differs";
  }
}

TEST(MapBuild, ResumesAfterSigkillWithNoScanLostOrTwice) {
  test::TempDir dir;
  const sim::SimConfig config = drive_config(11, 40.0);
  const std::string drive = simulate(dir, "drive", config);
  const std::size_t frames = io::ScanSequence(drive).size();
  const std::string store_path = dir.file("map.db");

  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    const int null = ::open("/dev/null", O_WRONLY);
    dup2(null, 1);
    dup2(null, 2);
    execl(WAYMARK_CLI_PATH, WAYMARK_CLI_PATH, "map", "build", drive.c_str(), "--store",
          store_path.c_str(), "--map", "m", static_cast<char*>(nullptr));
    _exit(127);
  }
  // Kill it once a good part of the scans is durable (watched through a
  // connection of our own), well before the end.
  std::size_t durable_at_kill = 0;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  while (std::chrono::steady_clock::now() < deadline) {
    try {
      map::StoreOptions read_only;
      read_only.create = false;
      store::SqliteStore watch(store_path, read_only);
      const auto maps = watch.list_maps();
      if (!maps.empty()) {
        const auto sessions = watch.list_sessions(maps[0].id);
        if (!sessions.empty()) durable_at_kill = watch.list_scans(sessions[0].id).size();
      }
    } catch (const InputError&) {
      // not created yet
    }
    if (durable_at_kill >= frames / 3) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  kill(child, SIGKILL);
  int status = 0;
  waitpid(child, &status, 0);
  ASSERT_TRUE(WIFSIGNALED(status)) << "the build ended before it was killed";
  ASSERT_GE(durable_at_kill, frames / 3);
  ASSERT_LT(durable_at_kill, frames);

  const json resumed = run_json("map build '" + drive + "' --store '" + store_path + "' --map m");
  const auto first_resumed = resumed["resumed_from"].get<std::size_t>();
  EXPECT_GE(first_resumed, durable_at_kill) << "a durable scan was processed again";
  EXPECT_EQ(resumed["scans"].get<std::size_t>(), frames - first_resumed);
  EXPECT_EQ(resumed["sessions"].get<int>(), 1);

  store::SqliteStore store(store_path);
  const auto map_id = store.list_maps().at(0).id;
  const auto sessions = store.list_sessions(map_id);
  ASSERT_EQ(sessions.size(), 1u);
  const auto scans = store.list_scans(sessions[0].id);
  ASSERT_EQ(scans.size(), frames) << "scans lost";
  for (std::size_t i = 0; i < scans.size(); ++i)
    EXPECT_EQ(scans[i].sequence, static_cast<std::int64_t>(i));
  std::set<std::int64_t> keyframe_scans;
  for (const auto& k : store.list_keyframes(map_id))
    EXPECT_TRUE(keyframe_scans.insert(k.sequence).second) << "scan " << k.sequence << " twice";

  // The resumed session goes on where the killed one stopped: its poses
  // stay on the drive.
  const std::string poses = dir.file("poses.txt");
  run_json("map poses --store '" + store_path + "' --map m --session " +
           std::to_string(sessions[0].id) + " --out '" + poses + "'");
  EXPECT_LT(score(drive + "/poses.txt", poses).ate_m, 0.5);

  // A third run finds nothing left to do.
  const json again = run_json("map build '" + drive + "' --store '" + store_path + "' --map m");
  EXPECT_EQ(again["resumed_from"].get<std::size_t>(), frames);
  EXPECT_EQ(again["scans"].get<std::size_t>(), 0u);
}

class SessionTest : public ::testing::Test {
 protected:
  void SetUp() override {
    config_ = drive_config(13, 25.0);
    sim::Simulation sim(config_);
    for (std::size_t i = 0; i < sim.frame_count(); ++i)
      scans_.push_back(as_read_from_disk(sim.frame(i), sim.frame_time(0)));
  }
  sim::SimConfig config_;
  std::vector<PointCloud> scans_;
  test::TempDir dir_;
};

TEST_F(SessionTest, ResentScansAreDuplicatesAndGapsAreRefused) {
  MapBuilder builder(store_factory(dir_.file("map.db")));
  const auto m = builder.open_map("m");
  auto session = builder.open_session(m.id, "s");
  for (std::int64_t i = 0; i < 3; ++i) {
    ScanExtras extras;
    extras.sequence = i;
    const ScanResult r = session->add_scan(scans_[static_cast<std::size_t>(i)], extras);
    EXPECT_EQ(r.sequence, i);
    EXPECT_TRUE(r.durable);
    EXPECT_FALSE(r.duplicate);
  }
  ScanExtras resent;
  resent.sequence = 1;
  const ScanResult again = session->add_scan(scans_[1], resent);
  EXPECT_TRUE(again.duplicate);
  EXPECT_FALSE(again.durable);
  EXPECT_EQ(session->next_sequence(), 3);
  ScanExtras gap;
  gap.sequence = 5;
  EXPECT_THROW(session->add_scan(scans_[5], gap), InputError);
  EXPECT_EQ(session->next_sequence(), 3);
}

TEST_F(SessionTest, EventsReportKeyframesAndTileVersions) {
  MapBuilder builder(store_factory(dir_.file("map.db")));
  std::vector<KeyframeCommitted> keyframes;
  std::vector<TilesChanged> tiles;
  builder.events().subscribe([&](const MapEvent& e) {
    if (const auto* k = std::get_if<KeyframeCommitted>(&e)) keyframes.push_back(*k);
    if (const auto* t = std::get_if<TilesChanged>(&e)) tiles.push_back(*t);
  });
  const auto m = builder.open_map("m");
  auto session = builder.open_session(m.id, "s");
  std::size_t reported = 0;
  for (const auto& scan : scans_) reported += session->add_scan(scan).keyframe ? 1 : 0;
  EXPECT_TRUE(tiles.empty()) << "inline work tiles when flushed";
  session->close();
  EXPECT_EQ(keyframes.size(), reported);
  EXPECT_EQ(keyframes.size(), session->keyframes());
  ASSERT_EQ(tiles.size(), 1u);
  store::SqliteStore store(dir_.file("map.db"));
  const auto stored = store.list_tiles(m.id);
  EXPECT_EQ(tiles[0].tiles.size(), stored.size());
  EXPECT_EQ(tiles[0].map_version, store.get_map(m.id).version);
}

TEST_F(SessionTest, BackgroundWorkGivesTheSameTilesAsInline) {
  const auto build = [&](WorkMode mode, const std::string& file) {
    MapBuilderOptions options;
    options.mode = mode;
    options.tiling.every_keyframes = 2;  // re-tile along the way, not just at the end
    MapBuilder builder(store_factory(dir_.file(file)), options);
    const auto m = builder.open_map("m");
    auto session = builder.open_session(m.id, "s");
    for (const auto& scan : scans_) session->add_scan(scan);
    session->close();
    EXPECT_GT(builder.work_stats(m.id).retilings, 1u);
  };
  build(WorkMode::kInline, "inline.db");
  build(WorkMode::kBackground, "background.db");
  const MapContent a = read_map(dir_.file("inline.db"));
  const MapContent b = read_map(dir_.file("background.db"));
  ASSERT_EQ(a.tiles.size(), b.tiles.size());
  for (std::size_t i = 0; i < a.tiles.size(); ++i)
    EXPECT_TRUE(a.tiles[i].second == b.tiles[i].second) << "tile " << i << " differs";
}

TEST_F(SessionTest, ResumeRefusesAnotherProfile) {
  MapBuilder builder(store_factory(dir_.file("map.db")));
  const auto m = builder.open_map("m");
  builder.open_session(m.id, "s")->add_scan(scans_[0]);
  SessionOptions other;
  other.profile = "solid-state";
  EXPECT_THROW(builder.open_session(m.id, "s", other), InputError);
}

// Collects a streamed export in memory.
class MemorySink final : public map::ExportSink {
 public:
  void begin_file(const std::string& name, std::uint64_t bytes) override {
    files[name].reserve(bytes);
    current = name;
  }
  void write(std::string_view chunk) override {
    EXPECT_LE(chunk.size(), kChunkBytes);
    files[current] += chunk;
  }
  void end_file() override { order.push_back(current); }
  std::map<std::string, std::string> files;
  std::vector<std::string> order;
  std::string current;
};

TEST_F(SessionTest, ExportIntoASinkHoldsTheSameBytesAsAFile) {
  MapBuilder builder(store_factory(dir_.file("map.db")));
  const auto m = builder.open_map("m");
  auto session = builder.open_session(m.id, "s");
  for (const auto& scan : scans_) session->add_scan(scan);
  session->close();

  map::ExportOptions las;
  las.format = map::ExportFormat::kLas;
  las.out = dir_.file("map.las");
  const map::ExportStats to_file = builder.export_map(m.id, las);
  MemorySink sink;
  const map::ExportStats to_sink = builder.export_map(m.id, las, sink);
  EXPECT_EQ(to_sink.points, to_file.points);
  ASSERT_EQ(sink.files.size(), 1u);
  EXPECT_EQ(sink.files["map.las"], io::read_file_bytes(las.out));

  map::ExportOptions tiles;
  tiles.format = map::ExportFormat::k3dTiles;
  MemorySink tileset;
  builder.export_map(m.id, tiles, tileset);
  ASSERT_GT(tileset.order.size(), 1u);
  EXPECT_EQ(tileset.order.back(), "tileset.json") << "the index comes after its tiles";
}

}  // namespace
}  // namespace waymark::mapping
