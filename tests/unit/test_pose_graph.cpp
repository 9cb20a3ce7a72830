// The pose graph (Ceres): drift corrected by loops, wrong loops rejected by
// GNC, GNSS anchoring with a lever arm and multipath outliers, the list of
// moved nodes, and refused input that leaves the graph unchanged.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <random>
#include <set>

#include "geo/geo_frame.hpp"
#include "graph/pose_graph.hpp"
#include "sim/gnss.hpp"
#include "sim/simulator.hpp"

namespace waymark::graph {
namespace {

Eigen::Isometry3d pose_xyyaw(double x, double y, double yaw) {
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  t.linear() = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  t.translation() = Eigen::Vector3d(x, y, 0.0);
  return t;
}

// Laps round a 60 m square, a node every 3 m: the truth.
std::vector<Eigen::Isometry3d> square_laps(int laps) {
  std::vector<Eigen::Isometry3d> out;
  for (int lap = 0; lap < laps; ++lap) {
    for (int side = 0; side < 4; ++side) {
      for (int k = 0; k < 20; ++k) {
        const double u = 3.0 * k;
        const double yaw = side * M_PI / 2;
        const Eigen::Vector2d corner[4] = {{0, 0}, {60, 0}, {60, 60}, {0, 60}};
        const Eigen::Vector2d dir(std::cos(yaw), std::sin(yaw));
        const Eigen::Vector2d p = corner[side] + u * dir + Eigen::Vector2d(0, 0.0) * lap;
        out.push_back(pose_xyyaw(p.x(), p.y(), yaw));
      }
    }
  }
  return out;
}

Matrix6d info(double sigma_t, double sigma_r) {
  Matrix6d m = Matrix6d::Zero();
  m.diagonal() << Eigen::Vector3d::Constant(1 / (sigma_t * sigma_t)),
      Eigen::Vector3d::Constant(1 / (sigma_r * sigma_r));
  return m;
}

double ate(const PoseGraph& g, const std::vector<Eigen::Isometry3d>& truth) {
  double sum = 0.0;
  for (std::size_t i = 0; i < truth.size(); ++i) {
    sum += (g.pose(static_cast<NodeId>(i))->translation() - truth[i].translation()).squaredNorm();
  }
  return std::sqrt(sum / truth.size());
}

// Odometry with a yaw bias (drift) from node 0 at the truth.
void add_drifting_odometry(PoseGraph& g, const std::vector<Eigen::Isometry3d>& truth,
                           std::mt19937& rng) {
  std::normal_distribution<double> noise(0.0, 1.0);
  Eigen::Isometry3d estimate = truth[0];
  for (std::size_t i = 0; i < truth.size(); ++i) {
    if (i > 0) {
      Eigen::Isometry3d rel = truth[i - 1].inverse() * truth[i];
      rel = rel * pose_xyyaw(0.02 * noise(rng), 0.02 * noise(rng), 0.004 + 0.002 * noise(rng));
      estimate = estimate * rel;
      ASSERT_TRUE(g.add_node(static_cast<NodeId>(i), estimate, static_cast<double>(i)));
      ASSERT_TRUE(g.add_odometry(static_cast<NodeId>(i - 1), static_cast<NodeId>(i), rel,
                                 info(0.03, 0.003)));
    } else {
      ASSERT_TRUE(g.add_node(0, estimate, 0.0));
    }
  }
}

TEST(PoseGraph, LoopsUndoDriftAndWrongLoopsAreRejected) {
  const auto truth = square_laps(3);
  std::mt19937 rng(11);
  PoseGraph g;
  add_drifting_odometry(g, truth, rng);
  const double before = ate(g, truth);
  EXPECT_GT(before, 3.0);  // the yaw bias bends the laps by metres
  // Right loops: every 4th node of laps 2 and 3 to lap 1 (exact relative pose).
  const std::size_t lap = 80;
  for (std::size_t i = lap; i < truth.size(); i += 4) {
    const std::size_t j = i % lap;
    ASSERT_TRUE(g.add_loop(static_cast<NodeId>(j), static_cast<NodeId>(i),
                           truth[j].inverse() * truth[i], info(0.05, 0.005)));
  }
  // Wrong loops: perceptual aliasing across the square.
  const std::size_t right = g.loop_edges();
  const std::pair<int, int> wrong[] = {{10, 130}, {45, 200}, {70, 170}};
  for (const auto& [a, b] : wrong) {
    ASSERT_TRUE(g.add_loop(a, b, pose_xyyaw(0.5, 0.0, 0.1), info(0.05, 0.005)));
  }
  const OptimizeReport r = g.optimize();
  ASSERT_TRUE(r.ok) << r.reason;
  const double after = ate(g, truth);
  std::printf("ate before %.3f after %.3f, gnc steps %d, rejected %zu\n", before, after,
              r.gnc_steps, r.rejected_loops.size());
  // Lap 1 keeps the bend of its biased yaw between loop ends: not zero.
  EXPECT_LT(after, 0.6);
  EXPECT_LT(after, 0.05 * before);
  ASSERT_EQ(r.rejected_loops.size(), 3u);
  for (std::size_t k = 0; k < 3; ++k) EXPECT_EQ(r.rejected_loops[k].index, right + k);
  EXPECT_EQ(r.loops_used, right);
  EXPECT_GT(r.moved.size(), truth.size() / 2);
  // Nothing new: a second optimisation moves nothing.
  const OptimizeReport again = g.optimize();
  ASSERT_TRUE(again.ok);
  EXPECT_TRUE(again.moved.empty()) << again.moved.size();
  EXPECT_EQ(again.rejected_loops.size(), 3u);
}

TEST(PoseGraph, GnssAnchorsTheMapWithItsLeverArmAndRejectsMultipath) {
  const auto truth_local = square_laps(1);
  const geo::Geodetic origin{48.137, 11.575, 520.0};
  const geo::GeoFrame enu(origin);
  PoseGraphOptions options;
  options.lever_arm_m = Eigen::Vector3d(-0.5, 0.0, 0.8);  // antenna behind and above the sensor
  PoseGraph g(options);
  // The map's truth is ENU with the first fix at the origin; odometry starts
  // at identity, turned by 35 degrees and shifted from ENU.
  const Eigen::Isometry3d enu_T_odom = pose_xyyaw(0.0, 0.0, 0.0);
  std::vector<Eigen::Isometry3d> truth;
  const Eigen::Isometry3d odom_from_truth = pose_xyyaw(12.0, -4.0, 35.0 * M_PI / 180.0);
  for (const auto& t : truth_local) truth.push_back(enu_T_odom * t);
  std::mt19937 rng(4);
  std::normal_distribution<double> noise(0.0, 1.0);
  for (std::size_t i = 0; i < truth.size(); ++i) {
    ASSERT_TRUE(g.add_node(static_cast<NodeId>(i), odom_from_truth * truth[i], double(i)));
    if (i > 0) {
      ASSERT_TRUE(g.add_odometry(i - 1, i, truth[i - 1].inverse() * truth[i], info(0.02, 0.002)));
    }
  }
  // The first fix is the origin exactly (the anchor), the rest noisy; three
  // multipath outliers of 15-25 m.
  const Eigen::Vector3d first_antenna = truth[0] * options.lever_arm_m;
  const std::set<std::size_t> outliers = {20, 46, 66};  // fixes on even nodes
  for (std::size_t i = 0; i < truth.size(); i += 2) {
    Eigen::Vector3d antenna = truth[i] * options.lever_arm_m - first_antenna;
    if (i > 0) antenna += Eigen::Vector3d(0.05 * noise(rng), 0.05 * noise(rng), 0.1 * noise(rng));
    if (outliers.count(i)) antenna += Eigen::Vector3d(15.0 + i % 10, -8.0, 3.0);
    GnssObservation fix{
        static_cast<NodeId>(i), double(i), enu.to_geodetic(antenna), {0.05, 0.05, 0.1}};
    if (i == 0) fix.position = origin;
    ASSERT_TRUE(g.add_gnss(fix));
  }
  ASSERT_TRUE(g.origin().has_value());
  EXPECT_NEAR(g.origin()->lat_deg, origin.lat_deg, 1e-12);
  const OptimizeReport r = g.optimize();
  ASSERT_TRUE(r.ok) << r.reason;
  EXPECT_TRUE(r.gnss_aligned);
  ASSERT_EQ(r.rejected_gnss.size(), outliers.size());
  for (const auto& e : r.rejected_gnss)
    EXPECT_TRUE(outliers.count(static_cast<std::size_t>(e.from)));
  // Node positions in the map frame (ENU at the first fix): the sensor, so
  // truth minus the first antenna position.
  double worst = 0.0, worst_yaw = 0.0;
  for (std::size_t i = 0; i < truth.size(); ++i) {
    const Eigen::Isometry3d p = *g.pose(static_cast<NodeId>(i));
    worst = std::max(worst, (p.translation() - (truth[i].translation() - first_antenna)).norm());
    const Eigen::Matrix3d d = truth[i].linear().transpose() * p.linear();
    worst_yaw = std::max(worst_yaw, std::abs(std::atan2(d(1, 0), d(0, 0))));
  }
  EXPECT_LT(worst, 0.1);
  EXPECT_LT(worst_yaw * 180 / M_PI, 0.3);
}

TEST(PoseGraph, BadInputIsRefusedWithAReasonAndLeavesTheGraphAlone) {
  PoseGraph g;
  ASSERT_TRUE(g.add_node(1, Eigen::Isometry3d::Identity(), 10.0));
  ASSERT_TRUE(g.add_node(2, pose_xyyaw(1, 0, 0), 11.0));
  EXPECT_FALSE(g.add_node(2, pose_xyyaw(1, 0, 0), 12.0));   // duplicate
  EXPECT_FALSE(g.add_node(3, pose_xyyaw(1, 0, 0), 9.0));    // time back in session 0
  EXPECT_TRUE(g.add_node(3, pose_xyyaw(1, 0, 0), 9.0, 7));  // another session may
  Eigen::Isometry3d scaled = Eigen::Isometry3d::Identity();
  scaled.linear() *= 1.1;
  EXPECT_FALSE(g.add_node(4, scaled, 13.0));
  const Status missing = g.add_loop(1, 42, Eigen::Isometry3d::Identity(), info(0.1, 0.01));
  EXPECT_FALSE(missing);
  EXPECT_NE(missing.reason.find("42"), std::string::npos) << missing.reason;
  EXPECT_FALSE(g.add_loop(1, 1, Eigen::Isometry3d::Identity(), info(0.1, 0.01)));
  Matrix6d not_pd = info(0.1, 0.01);
  not_pd(2, 2) = -1.0;
  EXPECT_FALSE(g.add_odometry(1, 2, pose_xyyaw(1, 0, 0), not_pd));
  Matrix6d nan_info = info(0.1, 0.01);
  nan_info(0, 0) = std::nan("");
  EXPECT_FALSE(g.add_loop(1, 2, pose_xyyaw(1, 0, 0), nan_info));
  EXPECT_EQ(g.loop_edges(), 0u);
  // One loop per pair of keyframes, whichever way round it is found again.
  ASSERT_TRUE(g.add_loop(1, 2, pose_xyyaw(1, 0, 0), info(0.1, 0.01)));
  const Status again = g.add_loop(2, 1, pose_xyyaw(-1, 0, 0), info(0.1, 0.01));
  EXPECT_FALSE(again);
  EXPECT_NE(again.reason.find("already have a loop"), std::string::npos) << again.reason;
  EXPECT_FALSE(g.add_loop(1, 2, pose_xyyaw(1, 0, 0), info(0.1, 0.01)));
  EXPECT_EQ(g.loop_edges(), 1u);
  EXPECT_EQ(g.odometry_edges(), 0u);

  GnssObservation fix{1, 10.0, {48.0, 11.0, 500.0}, {0.5, 0.5, 1.0}};
  ASSERT_TRUE(g.add_gnss(fix));
  GnssObservation bad = fix;
  bad.time = 11.0;
  bad.position.lat_deg = std::nan("");
  EXPECT_FALSE(g.add_gnss(bad));
  bad.position.lat_deg = 95.0;
  EXPECT_FALSE(g.add_gnss(bad));
  bad.position.lat_deg = 48.0;
  bad.time = 9.0;  // backwards
  const Status back = g.add_gnss(bad);
  EXPECT_FALSE(back);
  EXPECT_NE(back.reason.find("back"), std::string::npos) << back.reason;
  bad.time = 12.0;
  bad.node = 99;
  EXPECT_FALSE(g.add_gnss(bad));
  bad.node = 2;
  bad.sigma_enu_m.x() = 0.0;
  EXPECT_FALSE(g.add_gnss(bad));
  EXPECT_EQ(g.gnss_fixes(), 1u);
  EXPECT_EQ(g.nodes(), 3u);
  const OptimizeReport r = g.optimize();
  EXPECT_TRUE(r.ok) << r.reason;
  PoseGraph empty;
  EXPECT_FALSE(empty.optimize().ok);
}

TEST(PoseGraph, MovedListsOnlyTheNodesALateLoopBends) {
  // Two sessions' worth: a straight line of nodes, then a loop at the far end
  // pulls only the nodes after the loop's first node.
  PoseGraphOptions options;
  options.moved_m = 0.02;
  PoseGraph g(options);
  for (int i = 0; i < 30; ++i) {
    ASSERT_TRUE(g.add_node(i, pose_xyyaw(2.0 * i, 0.0, 0.0), i));
    if (i > 0) {
      ASSERT_TRUE(g.add_odometry(i - 1, i, pose_xyyaw(2.0, 0, 0), info(0.05, 0.005)));
    }
  }
  ASSERT_TRUE(g.optimize().ok);
  EXPECT_TRUE(g.optimize().moved.empty());
  // A loop says node 29 is 0.3 m further left of node 20 than odometry.
  ASSERT_TRUE(g.add_loop(20, 29, pose_xyyaw(18.0, 0.3, 0.0), info(0.05, 0.005)));
  const OptimizeReport r = g.optimize();
  ASSERT_TRUE(r.ok);
  EXPECT_TRUE(r.rejected_loops.empty());
  ASSERT_FALSE(r.moved.empty());
  for (NodeId id : r.moved) EXPECT_GT(id, 20) << id;
  EXPECT_NEAR(g.pose(29)->translation().y() - g.pose(20)->translation().y(), 0.3, 0.1);
}

// Simulated standard GNSS with multipath bursts in the urban scene: fixes
// off by 5-30 m for seconds at a time. With odometry (the truth, slightly
// noisy) the graph must refuse the burst fixes and stay near the truth.
TEST(PoseGraph, SimulatedMultipathBurstsAreRejected) {
  sim::SimConfig config;
  config.sensor = "vlp16";
  config.length_m = 1500.0;
  config.seed = 8;
  sim::Simulation s(config);
  const geo::Geodetic origin = config.origin;
  const geo::GeoFrame frame(origin);
  sim::GnssSimulator gnss(sim::GnssMode::kStandard, 21, frame);
  gnss.enable_multipath_bursts(3.0, 8.0);
  PoseGraph g;
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 1.0);
  std::vector<Eigen::Isometry3d> truth;
  std::vector<char> outlier;
  int longest = 0, run = 0;
  double fix_square = 0.0;
  int inlier_fixes = 0;
  const double t0 = s.trajectory().start_time();
  for (double t = t0; t < s.trajectory().end_time(); t += 1.0) {
    const Eigen::Isometry3d pose = s.trajectory().at(t);
    const Eigen::Vector2d xy = pose.translation().head<2>();
    s.scene().prepare(xy - Eigen::Vector2d(60, 60), xy + Eigen::Vector2d(60, 60));
    const auto f = gnss.fix(t, pose.translation(), s.scene());
    const auto id = static_cast<NodeId>(truth.size());
    ASSERT_TRUE(g.add_node(
        id, truth.empty() ? pose : *g.pose(id - 1) * (truth.back().inverse() * pose), t));
    if (id > 0) {
      Eigen::Isometry3d rel = truth.back().inverse() * pose;
      rel.translation() += Eigen::Vector3d(0.02 * noise(rng), 0.02 * noise(rng), 0.0);
      ASSERT_TRUE(g.add_odometry(id - 1, id, rel, info(0.05, 0.002)));
    }
    truth.push_back(pose);
    if (!f) {
      outlier.push_back(0);
      continue;
    }
    const Eigen::Vector3d sigma(f->sigma_h_m, f->sigma_h_m, f->sigma_v_m);
    ASSERT_TRUE(g.add_gnss({id, t, f->position, sigma}));
    outlier.push_back(f->truth_outlier ? 1 : 0);
    if (!f->truth_outlier) {
      fix_square += (frame.to_enu(f->position) - pose.translation()).squaredNorm();
      ++inlier_fixes;
    }
    run = f->truth_outlier ? run + 1 : 0;
    longest = std::max(longest, run);
  }
  ASSERT_GE(longest, 3) << "no multipath burst in this run";
  const OptimizeReport r = g.optimize();
  ASSERT_TRUE(r.ok) << r.reason;
  ASSERT_TRUE(r.gnss_aligned);
  std::size_t outliers = 0, rejected_outliers = 0;
  for (char o : outlier) outliers += o ? 1 : 0;
  for (const auto& e : r.rejected_gnss)
    rejected_outliers += outlier[static_cast<std::size_t>(e.from)] ? 1 : 0;
  std::printf("fixes %zu outliers %zu (longest burst %d), rejected %zu of them, %zu in all\n",
              g.gnss_fixes(), outliers, longest, rejected_outliers, r.rejected_gnss.size());
  EXPECT_GE(rejected_outliers * 10, outliers * 8);
  // The map frame is ENU at the first good fix; the truth is ENU at the
  // simulator's origin: compare after removing the anchor's offset.
  const Eigen::Vector3d anchor = frame.to_enu(*g.origin());
  double sum = 0.0;
  for (std::size_t i = 0; i < truth.size(); ++i) {
    sum += (g.pose(static_cast<NodeId>(i))->translation() + anchor - truth[i].translation())
               .squaredNorm();
  }
  const double rmse = std::sqrt(sum / static_cast<double>(truth.size()));
  // Better than the good fixes themselves (standard GNSS in street canyons:
  // a Gauss-Markov bias inflated up to 4x where the sky is blocked).
  const double fixes_rmse = std::sqrt(fix_square / std::max(1, inlier_fixes));
  std::printf("graph rmse %.2f m, good fixes %.2f m\n", rmse, fixes_rmse);
  EXPECT_LT(rmse, fixes_rmse);
}

}  // namespace
}  // namespace waymark::graph
