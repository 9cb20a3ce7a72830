// Place recognition: the scan-context descriptor, the place database (ring-key
// pre-filter, exclusions, both candidate sources) and geometric verification,
// on simulated drives (seeds here differ from the bench's tuning seed 1).
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <map>

#include "common/error.hpp"
#include "features/link3d.hpp"
#include "graph/pose_graph.hpp"
#include "mapping/odometry_edge.hpp"
#include "place/link3d_bow.hpp"
#include "place/place_database.hpp"
#include "place/scan_context.hpp"
#include "place/verify.hpp"
#include "sim/simulator.hpp"

namespace waymark::place {
namespace {

sim::SimConfig drive(double length_m, const char* sensor = "hdl32") {
  sim::SimConfig config;
  config.scene = "urban";
  config.sensor = sensor;
  config.trajectory = "loop";
  config.length_m = length_m;
  config.seed = 5;
  config.deskew = true;
  config.threads = 1;
  return config;
}

PointCloud rotated(const PointCloud& cloud, double yaw) {
  PointCloud out = cloud;
  const Eigen::Matrix3f r =
      Eigen::AngleAxisf(static_cast<float>(yaw), Eigen::Vector3f::UnitZ()).toRotationMatrix();
  for (auto& p : out.xyz) p = r * p;
  return out;
}

double wrap(double a) {
  return std::remainder(a, 2.0 * M_PI);
}

TEST(PlaceScanContext, ARotatedScanMatchesAtItsYawAndAnotherPlaceDoesNot) {
  sim::Simulation sim(drive(300.0));
  const PointCloud scan = sim.frame(0).cloud;
  const ScanContext a = make_scan_context(scan);
  ASSERT_EQ(a.cells.size(), 20u * 60u);
  EXPECT_GT(a.occupied_cells(), 300u);
  for (double yaw_deg : {50.0, -120.0, 180.0}) {
    const double yaw = yaw_deg * M_PI / 180.0;
    const ScanContext b = make_scan_context(rotated(scan, yaw));
    // Ring keys do not see a yaw at all.
    double key_square = 0.0;
    for (float v : a.ring_key) key_square += static_cast<double>(v * v);
    EXPECT_LT(ring_key_distance(a, b), 0.05 * key_square);
    // b = R a: an `a` direction turns by +yaw into b's frame.
    const ScanContextMatch m = compare_scan_contexts(a, b);
    EXPECT_LT(m.distance, 0.15) << yaw_deg;  // 50 deg is 8.3 sectors: cells split
    EXPECT_LT(std::abs(wrap(m.yaw_rad - yaw)), 7.0 * M_PI / 180.0)
        << yaw_deg << " got " << m.yaw_rad * 180 / M_PI;
  }
  // 100+ m away: another place.
  std::size_t far = 0;
  for (std::size_t i = 0; i < sim.frame_count(); i += 10) {
    if ((sim.trajectory().at(sim.frame_time(i)).translation() -
         sim.trajectory().at(sim.frame_time(0)).translation())
            .norm() > 80.0) {
      far = i;
      break;
    }
  }
  ASSERT_GT(far, 0u);
  const ScanContextMatch other = compare_scan_contexts(a, make_scan_context(sim.frame(far).cloud));
  EXPECT_GT(other.distance, 0.25);
  EXPECT_THROW(compare_scan_contexts(a, make_scan_context(scan, ScanContextOptions{10, 60})),
               std::invalid_argument);
}

// Two laps round a block: the first counter-clockwise, the second clockwise
// on the other lane. Lap-1 keyframes in the database, lap-2 keyframes query:
// revisits driven the other way, 3.2 m to the side.
struct Laps {
  std::vector<PointCloud> clouds;
  std::vector<Eigen::Isometry3d> poses;
  std::vector<double> times;
  std::size_t first_lap = 0;  // keyframes [0, first_lap) are lap 1
};

Laps two_laps(double spacing_m) {
  sim::Simulation sim(drive(800.0));
  Laps laps;
  Eigen::Vector3d last(1e9, 0, 0);
  const double half = sim.trajectory().length_m() / 2.0;
  double travelled = 0.0;
  Eigen::Vector3d previous = sim.trajectory().at(sim.frame_time(0)).translation();
  for (std::size_t i = 0; i < sim.frame_count(); ++i) {
    const Eigen::Isometry3d pose = sim.trajectory().at(sim.frame_time(i));
    travelled += (pose.translation() - previous).norm();
    previous = pose.translation();
    if ((pose.translation() - last).norm() < spacing_m) continue;
    last = pose.translation();
    if (travelled < half) laps.first_lap = laps.clouds.size() + 1;
    laps.clouds.push_back(sim.frame(i).cloud);
    laps.poses.push_back(pose);
    laps.times.push_back(sim.frame_time(i));
  }
  return laps;
}

TEST(PlaceDatabase, FindsRevisitsDrivenTheOtherWayAndSkipsTheRecentPast) {
  const Laps laps = two_laps(12.0);
  ASSERT_GT(laps.first_lap, 20u);
  ASSERT_GT(laps.clouds.size(), laps.first_lap + 20u);
  PlaceDatabase db;
  for (std::size_t k = 0; k < laps.first_lap; ++k) {
    db.add({static_cast<std::int64_t>(k), 1, laps.times[k], make_scan_context(laps.clouds[k]), {}});
  }
  EXPECT_EQ(db.size(), laps.first_lap);
  int revisits = 0, found = 0, wrong_yaw = 0, confident_wrong = 0;
  for (std::size_t k = laps.first_lap; k < laps.clouds.size(); ++k) {
    // The nearest lap-1 keyframe; a revisit when within 6 m.
    double nearest = 1e9;
    for (std::size_t j = 0; j < laps.first_lap; ++j)
      nearest =
          std::min(nearest, (laps.poses[j].translation() - laps.poses[k].translation()).norm());
    PlaceQuery q;
    q.id = static_cast<std::int64_t>(k);
    q.session = 2;  // another session: nothing is excluded by time
    q.time = laps.times[k];
    q.contexts = db.describe(laps.clouds[k], {-3.2, 3.2});
    const auto candidates = db.query(q);
    if (nearest > 6.0) continue;
    ++revisits;
    if (candidates.empty()) continue;
    const auto& best = candidates.front();
    const auto j = static_cast<std::size_t>(best.id);
    const double d = (laps.poses[j].translation() - laps.poses[k].translation()).norm();
    if (d < 10.0) {
      ++found;
      const Eigen::Matrix3d rel = laps.poses[j].linear().transpose() * laps.poses[k].linear();
      const double yaw = std::atan2(rel(1, 0), rel(0, 0));
      if (std::abs(wrap(best.yaw_rad - yaw)) > 15.0 * M_PI / 180.0) ++wrong_yaw;
    } else if (best.distance < 0.2) {
      ++confident_wrong;
    }
  }
  ASSERT_GT(revisits, 15);
  std::printf("revisits %d found %d wrong yaw %d confident wrong %d\n", revisits, found, wrong_yaw,
              confident_wrong);
  EXPECT_GE(found, revisits * 6 / 10);
  EXPECT_EQ(wrong_yaw, 0);

  // The same session's recent past is skipped; its older past is not.
  const std::size_t k = laps.first_lap - 1;
  PlaceQuery q;
  q.id = 999;
  q.session = 1;
  q.time = laps.times[k] + 1.0;
  q.contexts = db.describe(laps.clouds[k]);
  for (const auto& c : db.query(q)) EXPECT_LE(c.time, q.time - db.options().exclude_recent_s);
  q.time = laps.times[k] + 1000.0;
  const auto later = db.query(q);
  ASSERT_FALSE(later.empty());
  EXPECT_EQ(later.front().id, static_cast<std::int64_t>(k));
  EXPECT_LT(later.front().distance, 0.05);
  // Its own id is never a candidate.
  q.id = static_cast<std::int64_t>(k);
  for (const auto& c : db.query(q)) EXPECT_NE(c.id, q.id);
}

TEST(PlaceDatabase, RefusesBadEntriesAndQueriesAndStaysUnchanged) {
  PlaceDatabase db;
  std::vector<Eigen::Vector3f> points;
  for (int i = 0; i < 2000; ++i)
    points.emplace_back(20.0f * std::cos(i * 0.01f), 20.0f * std::sin(i * 0.01f), (i % 7) * 0.5f);
  const ScanContext sc = make_scan_context(points);
  db.add({1, 1, 0.0, sc, {}});
  EXPECT_THROW(db.add({1, 1, 5.0, sc, {}}), InputError);  // duplicate id
  EXPECT_THROW(db.add({2, 1, std::nan(""), sc, {}}), InputError);
  EXPECT_THROW(db.add({3, 1, 1.0, make_scan_context(points, {10, 30}), {}}), InputError);
  EXPECT_EQ(db.size(), 1u);
  EXPECT_FALSE(db.contains(2));
  PlaceQuery empty;
  EXPECT_THROW(db.query(empty), InputError);
  PlaceQuery other_layout;
  other_layout.contexts.push_back(make_scan_context(points, {10, 30}));
  EXPECT_THROW(db.query(other_layout), InputError);
}

TEST(PlaceVerify, AcceptsARevisitWithItsPoseAndRefusesAnotherPlace) {
  sim::Simulation sim(drive(800.0));
  const auto pose = [&](std::size_t i) { return sim.trajectory().at(sim.frame_time(i)); };
  // The second-lap frame nearest frame 40 (driven the other way, other lane).
  const std::size_t a = 40;
  std::size_t b = 0, far = 0;
  double nearest = 1e9;
  for (std::size_t i = sim.frame_count() / 2; i < sim.frame_count(); ++i) {
    const double d = (pose(i).translation() - pose(a).translation()).norm();
    if (d < nearest) {
      nearest = d;
      b = i;
    }
    if (!far && d > 60.0 && d < 90.0) far = i;
  }
  ASSERT_LT(nearest, 6.0);
  ASSERT_GT(far, 0u);
  const PointCloud query = sim.frame(b).cloud, candidate = sim.frame(a).cloud;
  PlaceCandidate hypothesis;
  const ScanContextMatch m =
      compare_scan_contexts(make_scan_context(query), make_scan_context(candidate));
  hypothesis.has_yaw = true;
  hypothesis.yaw_rad = m.yaw_rad;
  const Verification v = verify_candidate(query, candidate, hypothesis);
  ASSERT_TRUE(v.accepted) << v.reason;
  const Eigen::Matrix4d truth = (pose(a).inverse() * pose(b)).matrix();
  const Eigen::Matrix4d err = truth.inverse() * v.T_candidate_query;
  EXPECT_LT((err.topRightCorner<3, 1>().norm()), 0.2);
  EXPECT_GT(v.information(0, 0), 0.0);
  // Another place, with the same yaw guess: refused with a reason.
  const Verification w = verify_candidate(sim.frame(far).cloud, candidate, hypothesis);
  EXPECT_FALSE(w.accepted);
  EXPECT_FALSE(w.reason.empty());
}

TEST(PlaceBow, Link3dWordsFindTheRevisitedPlace) {
  const Laps laps = two_laps(12.0);
  PlaceDatabase db;
  std::vector<features::Link3dFeatures> features(laps.clouds.size());
  for (std::size_t k = 0; k < laps.clouds.size(); ++k)
    features[k] = features::extract_link3d(laps.clouds[k]);
  for (std::size_t k = 0; k < laps.first_lap; ++k) {
    db.add({static_cast<std::int64_t>(k), 1, laps.times[k], make_scan_context(laps.clouds[k]),
            features[k].descriptors});
  }
  // The same scan again (another session): BoW must put its keyframe first.
  int self_first = 0, revisits = 0, found = 0;
  for (std::size_t k = 0; k < laps.first_lap; k += 4) {
    PlaceQuery q;
    q.session = 9;
    q.time = 0.0;
    q.link3d = features[k].descriptors;
    const auto c = db.query(q);
    if (!c.empty() && c.front().id == static_cast<std::int64_t>(k) && c.front().source == "bow")
      ++self_first;
  }
  EXPECT_GE(self_first, static_cast<int>((laps.first_lap + 3) / 4) - 1);
  for (std::size_t k = laps.first_lap; k < laps.clouds.size(); ++k) {
    double nearest = 1e9;
    for (std::size_t j = 0; j < laps.first_lap; ++j)
      nearest =
          std::min(nearest, (laps.poses[j].translation() - laps.poses[k].translation()).norm());
    if (nearest > 6.0) continue;
    ++revisits;
    PlaceQuery q;
    q.session = 2;
    q.time = laps.times[k];
    q.link3d = features[k].descriptors;
    const auto c = db.query(q);
    if (c.empty()) continue;
    const double d = (laps.poses[static_cast<std::size_t>(c.front().id)].translation() -
                      laps.poses[k].translation())
                         .norm();
    if (d < 10.0) ++found;
  }
  std::printf("bow: self %d, revisits %d found %d\n", self_first, revisits, found);
  EXPECT_GE(found, revisits / 4);
}

// A 2 km straight drive past identical blocks: no place is ever revisited,
// yet every block looks the same. Candidates come and even verify (the
// clouds do align); the drift gate and the pose graph must keep every one of
// them out of the map.
TEST(PlaceRepeatedBlocks, NoFalseLoopOverATwoKilometreDrive) {
  sim::SimConfig config = drive(2000.0, "vlp16");
  config.trajectory = "straight";
  config.repeat_blocks = true;
  sim::Simulation sim(config);
  // Scans one block (96 m) apart look alike: the scene really repeats.
  const auto at = [&](double x) {
    return static_cast<std::size_t>(x / 8.0 * 10.0);  // 8 m/s, 10 Hz
  };
  const ScanContext a = make_scan_context(sim.frame(at(500.0)).cloud);
  const ScanContext b = make_scan_context(sim.frame(at(596.0)).cloud);
  const ScanContext mid = make_scan_context(sim.frame(at(548.0)).cloud);
  EXPECT_LT(compare_scan_contexts(a, b).distance, 0.1);
  EXPECT_GT(compare_scan_contexts(a, mid).distance, compare_scan_contexts(a, b).distance + 0.05);

  PlaceDatabase db;
  graph::PoseGraph g;
  Eigen::Isometry3d previous = Eigen::Isometry3d::Identity();
  // Each step weighs what a session's odometry edge would: its scans' noise
  // composed over the 24 m (mapping/odometry_edge.hpp; about 3 cm, 0.1 deg).
  mapping::OdometryStepNoise step_noise;
  int candidates = 0, verified = 0, gated_in = 0;
  std::int64_t id = 0;
  for (double x = 0.0; x < 1990.0; x += 24.0, ++id) {
    const std::size_t i = at(x);
    if (i >= sim.frame_count()) break;
    const auto scan = sim.frame(i);
    // Odometry: the truth (a straight line), 1 % short.
    const Eigen::Isometry3d pose = sim.trajectory().at(sim.frame_time(i));
    Eigen::Isometry3d estimate = pose;
    estimate.translation().x() *= 0.99;
    ASSERT_TRUE(g.add_node(id, estimate, sim.frame_time(i)));
    if (id > 0) {
      for (std::size_t k = at(x - 24.0) + 1; k <= i; ++k) {
        Eigen::Isometry3d scan_pose = sim.trajectory().at(sim.frame_time(k));
        scan_pose.translation().x() *= 0.99;
        step_noise.add_scan(scan_pose, 1.0);
      }
      ASSERT_TRUE(
          g.add_odometry(id - 1, id, previous.inverse() * estimate, step_noise.information()));
    }
    step_noise.restart(estimate);
    previous = estimate;
    PlaceQuery q;
    q.id = id;
    q.session = 1;
    q.time = sim.frame_time(i);
    q.contexts = db.describe(scan.cloud, {-3.2, 3.2});
    const auto found = db.query(q);
    db.add({id, 1, q.time, q.contexts[0], {}});
    if (found.empty()) continue;
    ++candidates;
    const auto& c = found.front();
    // Verify only the first few (each costs a registration).
    if (verified >= 4) continue;
    const std::size_t j = at(24.0 * static_cast<double>(c.id));
    const Verification v = verify_candidate(scan.cloud, sim.frame(j).cloud, c);
    if (!v.accepted) continue;
    ++verified;
    const double driven = 24.0 * static_cast<double>(id - c.id);
    const double off = loop_discrepancy_m(estimate, *g.pose(c.id), v.T_candidate_query);
    if (off <= 2.0 + 0.05 * driven) ++gated_in;
    // Without the gate: the graph gets it and must reject it.
    ASSERT_TRUE(g.add_loop(c.id, id, Eigen::Isometry3d(v.T_candidate_query), v.information));
  }
  std::printf("candidates %d verified %d past the gate %d\n", candidates, verified, gated_in);
  EXPECT_GT(candidates, 10);  // the aliasing is real
  EXPECT_EQ(gated_in, 0);
  const graph::OptimizeReport r = g.optimize();
  ASSERT_TRUE(r.ok) << r.reason;
  EXPECT_EQ(r.loops_used, 0u);
  EXPECT_EQ(r.rejected_loops.size(), g.loop_edges());
}

}  // namespace
}  // namespace waymark::place
