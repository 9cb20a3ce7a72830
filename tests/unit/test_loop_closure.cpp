// Loop closure in the mapping pipeline: keyframes of a two-lap drive with
// drifting odometry go through a MapWorker running the LoopClosureStage;
// the second lap's revisits (driven the other way) must close loops, the
// graph must undo the drift, and the moved keyframes must be re-tiled.
#include <gtest/gtest.h>

#include <cmath>

#include "eval/metrics.hpp"
#include "mapping/loop_closure.hpp"
#include "mapping/map_work.hpp"
#include "sim/simulator.hpp"
#include "store/sqlite_store.hpp"
#include "test_support.hpp"

namespace waymark::mapping {
namespace {

struct Drive {
  std::vector<PointCloud> clouds;
  std::vector<Eigen::Isometry3d> truth;  // in the first keyframe's frame
  std::vector<double> times;
};

// Keyframes every `spacing_m` of a simulated two-lap urban drive (the
// second lap the other way round, on the other lane).
Drive two_laps(std::uint64_t seed, double spacing_m) {
  sim::SimConfig config;
  config.scene = "urban";
  config.sensor = "hdl32";
  config.trajectory = "loop";
  config.length_m = 800.0;
  config.seed = seed;
  config.deskew = true;
  config.threads = 2;
  sim::Simulation sim(config);
  Drive d;
  Eigen::Vector3d last(1e9, 0.0, 0.0);
  Eigen::Isometry3d first_inverse = Eigen::Isometry3d::Identity();
  for (std::size_t i = 0; i < sim.frame_count(); ++i) {
    const Eigen::Isometry3d pose = sim.trajectory().at(sim.frame_time(i));
    if ((pose.translation() - last).norm() < spacing_m) continue;
    last = pose.translation();
    if (d.clouds.empty()) first_inverse = pose.inverse();
    d.clouds.push_back(sim.frame(i).cloud);
    d.truth.push_back(first_inverse * pose);
    d.times.push_back(sim.frame_time(i));
  }
  return d;
}

TEST(LoopClosure, ASecondLapClosesLoopsAndTheGraphUndoesTheDrift) {
  const Drive drive = two_laps(8, 10.0);
  ASSERT_GT(drive.clouds.size(), 50u);
  test::TempDir dir;
  const std::string path = dir.file("map.db");
  store::SqliteStore store(path);
  const map::MapInfo m = store.create_map("m");
  const map::SessionInfo session = store.create_session(m.id, "laps", "spinning");

  EventBus events;
  std::size_t moved_events = 0;
  events.subscribe([&](const MapEvent& e) {
    if (std::holds_alternative<PosesOptimised>(e)) ++moved_events;
  });
  std::vector<std::unique_ptr<KeyframeStage>> stages;
  stages.push_back(std::make_unique<LoopClosureStage>(m.id));
  MapWorker worker(std::make_unique<store::SqliteStore>(path), m.id, std::move(stages),
                   WorkMode::kInline, TilingPolicy{}, map::TileBuilderOptions{}, events);

  // Odometry that drifts: each step's true motion, turned by 0.4 deg and
  // stretched by 1 %.
  const Eigen::Isometry3d bias(Eigen::AngleAxisd(0.4 * M_PI / 180.0, Eigen::Vector3d::UnitZ()));
  std::vector<Eigen::Isometry3d> odometry{drive.truth[0]};
  std::vector<map::KeyframeId> ids;
  for (std::size_t k = 0; k < drive.clouds.size(); ++k) {
    if (k > 0) {
      Eigen::Isometry3d step = drive.truth[k - 1].inverse() * drive.truth[k];
      step.translation() *= 1.01;
      odometry.push_back(odometry.back() * step * bias);
    }
    map::Keyframe keyframe;
    keyframe.session = session.id;
    keyframe.sequence = static_cast<std::int64_t>(k);
    keyframe.timestamp = drive.times[k];
    keyframe.pose = odometry.back();
    keyframe.cloud = drive.clouds[k];
    const map::KeyframeId id = store.add_keyframe(keyframe);
    KeyframeCommitted event{m.id,          session.id,  id, keyframe.sequence, keyframe.timestamp,
                            keyframe.pose, std::nullopt};
    if (k > 0) {
      map::Edge edge;
      edge.from = ids.back();
      edge.to = id;
      edge.from_T_to = odometry[k - 1].inverse() * odometry[k];
      edge.information = Eigen::Matrix<double, 6, 6>::Identity() * 100.0;
      edge.id = store.add_edge(edge);
      event.odometry_edge = edge;
    }
    ids.push_back(id);
    worker.keyframe_committed(event);
  }
  worker.flush();

  const MapWorkStats stats = worker.stats();
  EXPECT_TRUE(stats.counts_loops);
  EXPECT_GE(stats.loops_accepted, 5u) << "revisits driven the other way close loops";
  EXPECT_GT(stats.poses_moved, drive.clouds.size() / 2);
  EXPECT_GT(moved_events, 0u);
  std::size_t loop_edges = 0;
  for (const map::Edge& e : store.list_edges(m.id)) {
    if (e.kind != map::EdgeKind::kLoop) continue;
    ++loop_edges;
    const Eigen::Isometry3d truth =
        drive.truth[static_cast<std::size_t>(e.from - ids[0])].inverse() *
        drive.truth[static_cast<std::size_t>(e.to - ids[0])];
    EXPECT_LT((truth.inverse() * e.from_T_to).translation().norm(), 0.2)
        << "a wrong loop " << e.from << " -> " << e.to << " was kept";
  }
  EXPECT_EQ(loop_edges, stats.loops_accepted);
  EXPECT_TRUE(store.untiled_keyframes(m.id).empty()) << "moved keyframes were re-tiled";

  std::vector<Eigen::Isometry3d> optimised;
  for (const map::KeyframeMeta& k : store.list_keyframes(m.id)) optimised.push_back(k.pose);
  ASSERT_EQ(optimised.size(), drive.truth.size());
  const double before = eval::absolute_trajectory_error(drive.truth, odometry).rmse_m;
  const double after = eval::absolute_trajectory_error(drive.truth, optimised).rmse_m;
  std::printf("keyframes %zu, loops %zu accepted %zu rejected, ATE %.2f m -> %.2f m\n",
              drive.clouds.size(), stats.loops_accepted, stats.loops_rejected, before, after);
  EXPECT_GT(before, 5.0) << "the drift is large enough to need the loops";
  EXPECT_LT(after, before / 5.0);
}

}  // namespace
}  // namespace waymark::mapping
