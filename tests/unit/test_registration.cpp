// Registration: Kabsch/RANSAC, the alignment check, and register_clouds on
// the real KITTI pair (no initial guess), rotated and moved copies, and inputs
// that must fail cleanly (identical, no overlap, flat floor).
//
// Error bounds are the measured values with margin: on kitti00 95 -> 94 the
// link3d result is 0.7 cm / 0.03 deg from the GT (1.3 cm / 0.06 deg before
// refinement); a rotated copy is recovered to ~1 cm / 0.03 deg.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>

#include "cloud/io.hpp"
#include "common/error.hpp"
#include "features/scan_lines.hpp"
#include "kitti_truth.hpp"
#include "registration/register.hpp"
#include "registration/rigid.hpp"
#include "sim/simulator.hpp"
#include "test_support.hpp"

namespace waymark::registration {
namespace {

constexpr double kDeg = M_PI / 180.0;

// T_94_95 (maps scan 95 into scan 94) from the official poses and Tr.
Eigen::Matrix4d kitti_truth(const std::filesystem::path& dir) {
  return test::kitti_lidar_relative_pose(dir, 94, 95).matrix();
}

struct PoseError {
  double translation_m;
  double rotation_deg;
};

PoseError error(const Eigen::Matrix4d& estimate, const Eigen::Matrix4d& truth) {
  const Eigen::Matrix4d d = truth.inverse() * estimate;
  const double c = std::clamp((d.topLeftCorner<3, 3>().trace() - 1.0) / 2.0, -1.0, 1.0);
  return {d.topRightCorner<3, 1>().norm(), std::acos(c) / kDeg};
}

Eigen::Matrix4d motion(double yaw_deg, double roll_deg, double pitch_deg, Eigen::Vector3d t) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = (Eigen::AngleAxisd(yaw_deg * kDeg, Eigen::Vector3d::UnitZ()) *
                             Eigen::AngleAxisd(pitch_deg * kDeg, Eigen::Vector3d::UnitY()) *
                             Eigen::AngleAxisd(roll_deg * kDeg, Eigen::Vector3d::UnitX()))
                                .toRotationMatrix();
  m.topRightCorner<3, 1>() = t;
  return m;
}

PointCloud transformed(const PointCloud& cloud, const Eigen::Matrix4d& t) {
  PointCloud out = cloud;
  const Eigen::Matrix3f r = t.topLeftCorner<3, 3>().cast<float>();
  const Eigen::Vector3f p = t.topRightCorner<3, 1>().cast<float>();
  for (auto& x : out.xyz) x = r * x + p;
  return out;
}

// Keeps the rings the point order gave, as a driver's ring field would, so a
// rotated copy still has them.
PointCloud with_rings(PointCloud cloud) {
  const features::ScanLines lines = features::derive_scan_lines(cloud.xyz, nullptr);
  cloud.enable(kRing);
  std::vector<bool> keep(cloud.size(), false);
  for (int r = 0; r < lines.rings; ++r) {
    for (std::uint32_t k = lines.ring_begin[r]; k < lines.ring_begin[r + 1]; ++k) {
      cloud.ring[lines.order[k]] = static_cast<std::uint16_t>(r);
      keep[lines.order[k]] = true;
    }
  }
  cloud.keep_if(keep);
  return cloud;
}

struct KittiPair {
  PointCloud source;  // frame 95
  PointCloud target;  // frame 94
  Eigen::Matrix4d truth;
};

KittiPair load_kitti(const std::filesystem::path& dir) {
  return {io::read_cloud((dir / "velodyne/000095.bin").string()).cloud,
          io::read_cloud((dir / "velodyne/000094.bin").string()).cloud, kitti_truth(dir)};
}

// A spinning-sensor scan of an empty flat floor (no edges, no structure).
PointCloud flat_floor(float height) {
  PointCloud cloud;
  for (int r = 0; r < 32; ++r) {
    const double elevation = (-25.0 + 0.7 * r) * kDeg;
    const double range = static_cast<double>(height) / std::tan(-elevation);
    for (int k = 0; k < 1500; ++k) {
      const double az = 2.0 * M_PI * k / 1500.0;
      cloud.xyz.emplace_back(static_cast<float>(range * std::cos(az)),
                             static_cast<float>(range * std::sin(az)), -height);
    }
  }
  return cloud;
}

TEST(RegistrationRigid, KabschRecoversAKnownMotion) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> u(-10.0f, 10.0f);
  const Eigen::Matrix4d truth = motion(33.0, 2.0, -3.0, {1.0, -2.0, 0.5});
  std::vector<Eigen::Vector3f> src, tgt;
  for (int i = 0; i < 40; ++i) {
    src.emplace_back(u(rng), u(rng), u(rng));
    tgt.push_back(
        (truth.topLeftCorner<3, 3>() * src.back().cast<double>() + truth.topRightCorner<3, 1>())
            .cast<float>());
  }
  Eigen::Matrix4d estimate;
  ASSERT_TRUE(kabsch(src, tgt, nullptr, estimate));
  EXPECT_LT(error(estimate, truth).translation_m, 1e-4);
  EXPECT_LT(error(estimate, truth).rotation_deg, 1e-3);
  // Collinear points leave a rotation free: refused.
  const std::vector<Eigen::Vector3f> line = {{0, 0, 0}, {1, 0, 0}, {2, 0, 0}, {3, 0, 0}};
  EXPECT_FALSE(kabsch(line, line, nullptr, estimate));

  // RANSAC with 60 % of the pairs wrong finds the motion and the inliers.
  for (int i = 0; i < 60; ++i) {
    src.emplace_back(u(rng), u(rng), u(rng));
    tgt.emplace_back(u(rng), u(rng), u(rng));
  }
  const RansacResult r = ransac_rigid(src, tgt);
  ASSERT_TRUE(r.found);
  EXPECT_GE(r.inliers.size(), 40u);
  EXPECT_LE(r.inliers.size(), 45u);  // a few random pairs may fall within 0.5 m
  EXPECT_LT(error(r.transform, truth).translation_m, 1e-3);
}

TEST(RegistrationKitti, Link3dWithoutInitialGuess) {
  WAYMARK_SHARED_FILE(dir, "kitti00");
  const KittiPair pair = load_kitti(dir);
  RegisterOptions options;
  options.method = Method::kLink3d;
  const RegisterResult r = register_clouds(pair.source, pair.target, options);
  ASSERT_TRUE(r.converged) << r.reason;
  EXPECT_EQ(r.method, "link3d");
  const PoseError coarse = error(r.coarse_transform, pair.truth);
  const PoseError fine = error(r.transform, pair.truth);
  EXPECT_LT(coarse.translation_m, 0.05);
  EXPECT_LT(coarse.rotation_deg, 0.2);
  EXPECT_LT(fine.translation_m, 0.03);
  EXPECT_LT(fine.rotation_deg, 0.08);
  EXPECT_GT(r.fitness, 0.7);
  EXPECT_GT(r.keypoint_matches, 50u);
  EXPECT_GT(r.inliers, 1000u);
  EXPECT_LT(r.rmse_m, 0.2);
}

TEST(RegistrationKitti, AutoRecoversARotatedCopy) {
  WAYMARK_SHARED_FILE(dir, "kitti00");
  KittiPair pair = load_kitti(dir);
  const PointCloud source = with_rings(pair.source);
  // Re-localisation: unknown heading, some roll and pitch.
  for (const Eigen::Matrix4d& m : {motion(-151.0, 4.0, -2.5, Eigen::Vector3d::Zero()),
                                   motion(77.0, -3.0, 4.5, Eigen::Vector3d::Zero())}) {
    const RegisterResult r = register_clouds(transformed(source, m), pair.target);
    ASSERT_TRUE(r.converged) << r.reason;
    EXPECT_EQ(r.method, "link3d");
    const PoseError e = error(r.transform, pair.truth * m.inverse());
    EXPECT_LT(e.translation_m, 0.05);
    EXPECT_LT(e.rotation_deg, 0.1);
  }
}

TEST(RegistrationKitti, IdenticalCloudsGiveIdentity) {
  WAYMARK_SHARED_FILE(file, "kitti00/velodyne/000094.bin");
  const PointCloud cloud = io::read_cloud(file.string()).cloud;
  const RegisterResult r = register_clouds(cloud, cloud);
  ASSERT_TRUE(r.converged) << r.reason;
  const PoseError e = error(r.transform, Eigen::Matrix4d::Identity());
  EXPECT_LT(e.translation_m, 1e-3);
  EXPECT_LT(e.rotation_deg, 1e-3);
  EXPECT_GT(r.fitness, 0.99);
}

TEST(RegistrationKitti, NoOverlapIsNotConverged) {
  WAYMARK_SHARED_FILE(dir, "kitti00");
  const KittiPair pair = load_kitti(dir);
  // Source: only what lies ahead beyond 12 m; target: only what lies behind.
  PointCloud ahead = pair.source, behind = pair.target;
  std::vector<bool> keep_ahead(ahead.size()), keep_behind(behind.size());
  for (std::size_t i = 0; i < ahead.size(); ++i) keep_ahead[i] = ahead.xyz[i].x() > 12.0f;
  for (std::size_t i = 0; i < behind.size(); ++i) keep_behind[i] = behind.xyz[i].x() < -12.0f;
  ahead.keep_if(keep_ahead);
  behind.keep_if(keep_behind);
  for (Method method : {Method::kLink3d, Method::kAuto}) {
    RegisterOptions options;
    options.method = method;
    const RegisterResult r = register_clouds(ahead, behind, options);
    EXPECT_FALSE(r.converged) << method_name(method) << " fitness " << r.fitness;
    EXPECT_FALSE(r.reason.empty());
  }
}

TEST(RegistrationSynthetic, FlatFloorIsNotConverged) {
  const PointCloud floor = flat_floor(1.8f);
  const PointCloud shifted = transformed(floor, motion(20.0, 0.0, 0.0, {3.0, 1.0, 0.0}));
  for (Method method : {Method::kAuto, Method::kGicp, Method::kLink3d}) {
    RegisterOptions options;
    options.method = method;
    const RegisterResult r = register_clouds(shifted, floor, options);
    EXPECT_FALSE(r.converged) << method_name(method);
    EXPECT_FALSE(r.reason.empty()) << method_name(method);
  }
}

TEST(RegistrationSynthetic, IdenticalFlatFloorsAreNotConverged) {
  // Identity fits two copies of a floor perfectly, but so would any slide or
  // turn on it: the check must refuse to vouch for it.
  const PointCloud floor = flat_floor(1.7f);
  for (Method method : {Method::kAuto, Method::kLink3d, Method::kIcp, Method::kFpfh}) {
    RegisterOptions options;
    options.method = method;
    const RegisterResult r = register_clouds(floor, floor, options);
    EXPECT_FALSE(r.converged) << method_name(method);
    EXPECT_FALSE(r.reason.empty()) << method_name(method);
  }
}

// A refused registration exits 1 and says why on stderr (as align-aerial),
// with or without --json.
TEST(RegistrationCli, RegisterPrintsItsReasonOnStderr) {
  const PointCloud floor = flat_floor(1.7f);
  test::TempDir dir;
  io::write_cloud(dir.file("floor.pcd"), floor);
  for (const std::string json : {"", " --json"}) {
    const auto r = test::run_cli("register '" + dir.file("floor.pcd") + "' '" +
                                 dir.file("floor.pcd") + "' --method icp" + json);
    EXPECT_EQ(r.exit_code, 1) << r.err;
    const std::size_t at = r.err.find("register: not converged: ");
    ASSERT_NE(at, std::string::npos) << r.err;
    EXPECT_GT(r.err.size(), at + 26) << "the reason is missing: " << r.err;
  }
}

// What a simulated pair must give: the right pose (a decline fails), or a
// refusal with its reason (a converged pose fails, right or not: the pair
// shares too little to vouch for one).
enum class Expect { kRight, kRefused };

void expect_outcome(const RegisterResult& r, const PoseError& e, Expect expect,
                    const std::string& label) {
  if (expect == Expect::kRefused) {
    EXPECT_FALSE(r.converged) << label << " via " << r.method;
    EXPECT_FALSE(r.reason.empty()) << label;
    return;
  }
  ASSERT_TRUE(r.converged) << label << ": " << r.reason;
  EXPECT_LT(e.translation_m, 0.2) << label << " via " << r.method;
  EXPECT_LT(e.rotation_deg, 1.0) << label << " via " << r.method;
}

// Simulated urban drive (both directions round a block). Pairs: a near one on
// the same lap and the same street driven the other way, both of which must
// come out right (a decline fails), and two scans from opposite sides of the
// block (over 90 m apart, buildings in between), which share too little to
// vouch for any pose and must be refused.
TEST(RegistrationSim, ConvergedMeansRightOnLargeOffsets) {
  sim::SimConfig config;
  config.sensor = "hdl64";
  config.length_m = 700.0;
  config.deskew = true;
  sim::Simulation sim(config);
  const std::size_t frames = sim.frame_count();
  ASSERT_GT(frames, 800u);
  const auto pose = [&](std::size_t i) { return sim.trajectory().at(sim.frame_time(i)); };
  const auto heading = [&](std::size_t i) {
    const Eigen::Vector3d x = pose(i).linear().col(0);
    return std::atan2(x.y(), x.x());
  };
  // The first frame driving the other way within 5-20 m of frame 0, and the
  // first-lap frame farthest from frame 0.
  std::size_t opposite = 0, far = 0;
  double far_distance = 0.0;
  for (std::size_t i = 1; i < frames; ++i) {
    const double d = (pose(i).translation() - pose(0).translation()).norm();
    const double turn = std::fabs(std::remainder(heading(i) - heading(0), 2.0 * M_PI));
    if (!opposite && i > frames / 2 && turn > 2.5 && d > 5.0 && d < 20.0) opposite = i;
    if (i < frames / 2 && d > far_distance) {
      far_distance = d;
      far = i;
    }
  }
  ASSERT_GT(opposite, 0u);
  ASSERT_GT(far_distance, 90.0);
  const PointCloud first = sim.frame(0).cloud;
  struct Case {
    std::size_t target;
    Expect expect;
  };
  for (const Case c :
       {Case{7, Expect::kRight}, Case{opposite, Expect::kRight}, Case{far, Expect::kRefused}}) {
    const PointCloud target = sim.frame(c.target).cloud;
    const Eigen::Matrix4d truth = (pose(c.target).inverse() * pose(0)).matrix();
    const RegisterResult r = register_clouds(first, target);
    expect_outcome(r, error(r.transform, truth), c.expect, "frame " + std::to_string(c.target));
  }
}

// The 700 m simulated 16-beam drive of the sparse-registration tests.
sim::SimConfig vlp16_urban_drive() {
  sim::SimConfig config;
  config.scene = "urban";
  config.sensor = "vlp16";
  config.trajectory = "loop";
  config.length_m = 700.0;
  config.seed = 1;
  config.deskew = true;
  config.threads = 1;
  return config;
}

// Simulated 16-beam drive (the bench's sim_vlp16 pairs): sparse rings give
// the ground no surface normals and hold roll/pitch weakly, so these pairs
// once came out converged but 1.1-3 degrees off. Each outcome is pinned: the
// near pair and the three opposite-direction pairs must come out right (a
// decline fails); 147 -> 166 and 337 -> 350 are refused by the two-way check
// (the two refinement directions disagree by 0.6-0.8 degree), and a pose
// claimed for them fails until the check can tell it right.
TEST(RegistrationSim, SparseVlp16PairsAreRightOrRefused) {
  sim::Simulation sim(vlp16_urban_drive());
  ASSERT_GT(sim.frame_count(), 1010u);
  const auto pose = [&](std::size_t i) { return sim.trajectory().at(sim.frame_time(i)); };
  struct Case {
    std::size_t source, target;
    Expect expect;
  };
  // Once wrong: 147->166 (15 m, 1.07 deg off), 337->350 (6 m, 1.19 deg),
  // 384->800 (7 m opposite, 0.67 m and 3.0 deg), 468->732 (6 m opposite,
  // 1.17 deg), 194->1001 (5 m opposite, 1.12 deg).
  for (const Case c : {Case{0, 1, Expect::kRight}, Case{147, 166, Expect::kRefused},
                       Case{337, 350, Expect::kRefused}, Case{384, 800, Expect::kRight},
                       Case{468, 732, Expect::kRight}, Case{194, 1001, Expect::kRight}}) {
    const PointCloud source = sim.frame(c.source).cloud;
    const PointCloud target = sim.frame(c.target).cloud;
    const Eigen::Matrix4d truth = (pose(c.target).inverse() * pose(c.source)).matrix();
    const RegisterResult r = register_clouds(source, target);
    expect_outcome(r, error(r.transform, truth), c.expect,
                   std::to_string(c.source) + " -> " + std::to_string(c.target));
  }
}

// Sparse 16-beam pairs metres apart score a structure fitness below the
// 64-beam threshold even when right (the bench's sim_vlp16: 0.09-0.7). A
// refined pose that both refinement directions agree on is held to the lower
// two-way floor instead; with the floor raised to min_fitness the same pose is
// refused for its fitness, and a gross error stays below the floor.
TEST(RegistrationSim, TwoWayFloorAcceptsRightSparsePairsBelowMinFitness) {
  sim::Simulation sim(vlp16_urban_drive());
  ASSERT_GT(sim.frame_count(), 1010u);
  const auto pose = [&](std::size_t i) { return sim.trajectory().at(sim.frame_time(i)); };
  const RegisterOptions defaults;
  ASSERT_LT(defaults.min_fitness_two_way, defaults.min_fitness);
  // Measured: 63 -> 101 (17 m, 67 deg) fitness 0.28, 358 -> 389 (15 m,
  // 42 deg) 0.36, both right to 2 cm and 0.1 degree.
  for (const auto& [s, t] :
       std::vector<std::pair<std::size_t, std::size_t>>{{63, 101}, {358, 389}}) {
    const std::string label = std::to_string(s) + " -> " + std::to_string(t);
    const PointCloud source = sim.frame(s).cloud;
    const PointCloud target = sim.frame(t).cloud;
    const Eigen::Matrix4d truth = (pose(t).inverse() * pose(s)).matrix();
    const RegisterResult r = register_clouds(source, target);
    ASSERT_TRUE(r.converged) << label << ": " << r.reason;
    const PoseError e = error(r.transform, truth);
    EXPECT_LT(e.translation_m, 0.2) << label;
    EXPECT_LT(e.rotation_deg, 1.0) << label;
    EXPECT_LT(r.fitness, defaults.min_fitness) << label;
    EXPECT_GE(r.fitness, defaults.min_fitness_two_way) << label;

    RegisterOptions one_floor;
    one_floor.min_fitness_two_way = one_floor.min_fitness;
    one_floor.min_fitness_bev_sure = one_floor.min_fitness;  // the BEV path's own floor
    const RegisterResult strict = register_clouds(source, target, one_floor);
    EXPECT_FALSE(strict.converged) << label;
    EXPECT_NE(strict.reason.find("fitness"), std::string::npos) << label << ": " << strict.reason;

    for (const Eigen::Matrix4d& wrong :
         {motion(90.0, 0, 0, {0, 2.0, 0}), motion(0, 0, 0, {3.0, 0, 0})}) {
      const RegisterResult off = evaluate_registration(source, target, wrong * truth);
      EXPECT_LT(off.fitness, defaults.min_fitness_two_way) << label;
    }
  }
}

// A 16-beam pair 16 m apart along a street: LinK3D finds no consistent
// matches, the BEV rasters find the pose with a sharp, distinct peak, and the
// refined pose is right while its structure fitness (0.057 measured) is below
// even the two-way floor. The BEV floor is what accepts it: with the
// sharpness bar out of reach the same pose is refused. The pair's peak
// (sharpness 38.6) sits well above the bar of 20; a pair whose peak sits near
// the bar is no test, since the simulator's rays grazing edges land slightly
// differently under another compiler (126 -> 146: 26.0 under GCC, 15.5 under
// clang).
TEST(RegistrationSim, SharpBevPeakAcceptsARightSparsePairBelowTheTwoWayFloor) {
  sim::Simulation sim(vlp16_urban_drive());
  ASSERT_GT(sim.frame_count(), 200u);
  const auto pose = [&](std::size_t i) { return sim.trajectory().at(sim.frame_time(i)); };
  const PointCloud source = sim.frame(168).cloud;
  const PointCloud target = sim.frame(184).cloud;
  const Eigen::Matrix4d truth = (pose(184).inverse() * pose(168)).matrix();
  const RegisterResult r = register_clouds(source, target);
  ASSERT_TRUE(r.converged) << r.reason << " / " << r.notes;
  EXPECT_EQ(r.method, "bev");
  const PoseError e = error(r.transform, truth);
  EXPECT_LT(e.translation_m, 0.2);
  EXPECT_LT(e.rotation_deg, 1.0);
  EXPECT_LT(r.fitness, RegisterOptions{}.min_fitness_two_way);

  RegisterOptions no_sure_peak;
  no_sure_peak.bev_sure_sharpness = 1e9;
  const RegisterResult strict = register_clouds(source, target, no_sure_peak);
  EXPECT_FALSE(strict.converged) << "via " << strict.method;
}

TEST(RegistrationKitti, FitnessThresholdSeparatesRightFromWrong) {
  WAYMARK_SHARED_FILE(dir, "kitti00");
  const KittiPair pair = load_kitti(dir);
  const RegisterResult right = evaluate_registration(pair.source, pair.target, pair.truth);
  EXPECT_TRUE(right.converged) << right.reason;
  EXPECT_GT(right.fitness, 0.7);  // measured 0.86
  // Measured: a 3 degree heading error 0.09, a 1 m shift along the street 0.03.
  for (const Eigen::Matrix4d& wrong :
       {motion(3.0, 0, 0, Eigen::Vector3d::Zero()), motion(0, 0, 0, {1.0, 0, 0}),
        motion(90.0, 0, 0, {0, 2.0, 0})}) {
    const RegisterResult r = evaluate_registration(pair.source, pair.target, wrong * pair.truth);
    EXPECT_FALSE(r.converged);
    EXPECT_LT(r.fitness, 0.2);
    EXPECT_NE(r.reason.find("fitness"), std::string::npos) << r.reason;
  }
  // The threshold is the option: demanding more than the truth reaches fails it.
  RegisterOptions strict;
  strict.min_fitness = 0.99;
  const RegisterResult strict_right =
      evaluate_registration(pair.source, pair.target, pair.truth, strict);
  EXPECT_FALSE(strict_right.converged);
  EXPECT_NE(strict_right.reason.find("fitness"), std::string::npos);
}

TEST(RegistrationKitti, AutoNoticesAMovedScanAndUsesTheGeneralPath) {
  WAYMARK_SHARED_FILE(dir, "kitti00");
  const KittiPair pair = load_kitti(dir);
  const Eigen::Matrix4d m = motion(40.0, 0.0, 0.0, {6.0, -5.0, 0.3});
  const RegisterResult r = register_clouds(transformed(pair.source, m), pair.target);
  EXPECT_NE(r.notes.find("not a sensor-frame scan"), std::string::npos) << r.notes;
  ASSERT_TRUE(r.converged) << r.reason;
  // One of the general paths: the bird's-eye view (z is still up) or FPFH.
  EXPECT_TRUE(r.method == "bev" || r.method == "fpfh") << r.method;
  const PoseError e = error(r.transform, pair.truth * m.inverse());
  EXPECT_LT(e.translation_m, 0.1);
  EXPECT_LT(e.rotation_deg, 0.2);
}

TEST(RegistrationKitti, LocalMethodsFromAnInitialGuessAndFarOrigins) {
  WAYMARK_SHARED_FILE(dir, "kitti00");
  KittiPair pair = load_kitti(dir);
  // Georeferenced-style clouds: large origins, small relative coordinates.
  const Eigen::Vector3d far_source(512000.0, 4100000.0, 80.0);
  const Eigen::Vector3d far_target(512003.0, 4100001.0, 80.0);
  pair.source.origin = far_source;
  pair.target.origin = far_target;
  Eigen::Matrix4d shift_s = Eigen::Matrix4d::Identity(), shift_t = Eigen::Matrix4d::Identity();
  shift_s.topRightCorner<3, 1>() = far_source;
  shift_t.topRightCorner<3, 1>() = far_target;
  // 1.5 degrees and half a metre off, about the target's own origin.
  const Eigen::Matrix4d guess =
      shift_t * motion(1.5, 0, 0, {0.4, -0.3, 0.1}) * pair.truth * shift_s.inverse();
  for (Method method : {Method::kAuto, Method::kIcp}) {
    RegisterOptions options;
    options.method = method;
    options.initial = guess;
    options.allow_global_fallback = false;
    const RegisterResult r = register_clouds(pair.source, pair.target, options);
    EXPECT_TRUE(r.converged) << method_name(method) << ": " << r.reason;
    // Compared where the points are (a 0.01 degree difference about the far
    // absolute origin is kilometres of translation in the raw matrices).
    const PoseError e = error(shift_t.inverse() * r.transform * shift_s, pair.truth);
    EXPECT_LT(e.translation_m, 0.08) << method_name(method);
    EXPECT_LT(e.rotation_deg, 0.15) << method_name(method);
  }
}

TEST(RegistrationKitti, GicpFromAnInitialGuess) {
  WAYMARK_SHARED_FILE(dir, "kitti00");
  const KittiPair pair = load_kitti(dir);
  RegisterOptions options;
  options.method = Method::kGicp;
  options.initial = motion(1.5, 0, 0, {0.4, -0.3, 0.1}) * pair.truth;
  const RegisterResult r = register_clouds(pair.source, pair.target, options);
  EXPECT_TRUE(r.converged) << r.reason;
  const PoseError e = error(r.transform, pair.truth);
  EXPECT_LT(e.translation_m, 0.08);
  EXPECT_LT(e.rotation_deg, 0.15);
}

TEST(RegistrationInput, BadInputIsRefused) {
  const PointCloud empty;
  const PointCloud floor = flat_floor(1.5f);
  EXPECT_THROW(register_clouds(empty, floor), InputError);
  EXPECT_THROW(register_clouds(floor, empty), InputError);
  RegisterOptions options;
  Eigen::Matrix4d bad = Eigen::Matrix4d::Identity();
  bad(0, 3) = std::nan("");
  options.initial = bad;
  EXPECT_THROW(register_clouds(floor, floor, options), InputError);
  EXPECT_EQ(method_from_name("gicp"), Method::kGicp);
  EXPECT_FALSE(method_from_name("ndt").has_value());
}

TEST(RegistrationCli, RegisterAndFeaturesPrintTheirJson) {
  WAYMARK_SHARED_FILE(dir, "kitti00");
  const std::string source = (dir / "velodyne/000095.bin").string();
  const std::string target = (dir / "velodyne/000094.bin").string();
  const auto r = test::run_cli("register '" + source + "' '" + target + "' --method link3d --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  for (const char* key :
       {"transform", "fitness", "rmse_m", "inliers", "ms", "method", "converged"}) {
    EXPECT_TRUE(j.contains(key)) << key;
  }
  ASSERT_EQ(j["transform"].size(), 16u);
  Eigen::Matrix4d t;
  for (int k = 0; k < 16; ++k) t(k / 4, k % 4) = j["transform"][k].get<double>();
  EXPECT_LT(error(t, kitti_truth(dir)).translation_m, 0.03);
  EXPECT_TRUE(j["converged"].get<bool>());

  const auto f = test::run_cli("features '" + source + "' --json");
  ASSERT_EQ(f.exit_code, 0) << f.err;
  const auto fj = nlohmann::json::parse(f.out);
  EXPECT_GT(fj["keypoints"].get<int>(), 100);
  EXPECT_GT(fj["edge_points"].get<int>(), 10000);
  EXPECT_TRUE(fj.contains("ms"));

  // A malformed --init is a usage error (exit 2), naming the problem.
  const auto bad = test::run_cli("register '" + source + "' '" + target + "' --init '1 0 0'");
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.err.find("16 numbers"), std::string::npos) << bad.err;
  const auto method = test::run_cli("register '" + source + "' '" + target + "' --method ndt");
  EXPECT_EQ(method.exit_code, 2);
}

}  // namespace
}  // namespace waymark::registration
