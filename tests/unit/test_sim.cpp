// The LiDAR simulator: ray casting against analytic geometry, sweep timing
// and motion skew, determinism, ground-truth consistency, GNSS, UAV truth,
// trajectories, the PNG writer and the CLI.
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "cloud/io.hpp"
#include "common/png.hpp"
#include "sim/gnss.hpp"
#include "sim/random.hpp"
#include "sim/scanner.hpp"
#include "sim/scenes.hpp"
#include "sim/simulator.hpp"
#include "sim/uav.hpp"
#include "test_support.hpp"

namespace waymark::sim {
namespace {

namespace fs = std::filesystem;

std::unique_ptr<Scene> analytic_scene(std::vector<Primitive> primitives, double ground_z = 0.0) {
  GroundConfig g;
  g.layout = GroundLayout::kOpen;
  g.base_z = ground_z;
  auto scene = std::make_unique<Scene>("analytic", std::make_shared<GroundModel>(g),
                                       std::make_shared<StaticTileSource>(std::move(primitives)));
  scene->prepare(Vec2(-200, -200), Vec2(200, 200));
  return scene;
}

Trajectory standing_at(const Vec3& position) {
  Pose pose = Pose::Identity();
  pose.translation() = position;
  return Trajectory({0.0, 10.0}, {pose, pose});
}

SensorModel ideal(const std::string& name, double noise = 0.0) {
  SensorModel s = sensor_model(name);
  s.noise_sigma_m = noise;
  s.noise_per_m = 0.0;
  s.dropout = 0.0;
  return s;
}

double stddev(const std::vector<double>& v, double* mean_out) {
  double mean = 0.0;
  for (double x : v) mean += x;
  mean /= static_cast<double>(v.size());
  double var = 0.0;
  for (double x : v) var += (x - mean) * (x - mean);
  *mean_out = mean;
  return std::sqrt(var / static_cast<double>(v.size() - 1));
}

double median(std::vector<double> v) {
  std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// ---------------------------------------------------------------- ray casting

TEST(SimRayCast, GroundPlaneRangesAreExactWithoutNoise) {
  const auto scene = analytic_scene({});
  const SensorModel sensor = ideal("hdl64");
  const double height = 2.0;
  const Scan scan = simulate_sweep(*scene, sensor, standing_at({3, -4, height}), 0.0, 7);
  ASSERT_GT(scan.cloud.size(), 50000u);
  for (std::size_t i = 0; i < scan.cloud.size(); ++i) {
    const Vec3 p = scan.cloud.xyz[i].cast<double>();
    const double el = sensor.elevation_rad[scan.cloud.ring[i]];
    ASSERT_LT(el, 0.0) << "an upward beam cannot hit the ground";
    EXPECT_NEAR(p.norm(), height / std::sin(-el), 1e-4) << "point " << i;
    EXPECT_NEAR(p.z(), -height, 2e-5);
    EXPECT_EQ(scan.cloud.label[i], static_cast<std::uint16_t>(SimClass::kGround));
  }
}

TEST(SimRayCast, GroundPlaneRangeNoiseHasTheSetSigma) {
  const auto scene = analytic_scene({});
  const double sigma = 0.02;
  const SensorModel sensor = ideal("hdl64", sigma);
  const Scan scan = simulate_sweep(*scene, sensor, standing_at({0, 0, 2.0}), 0.0, 11);
  std::vector<double> errors;
  for (std::size_t i = 0; i < scan.cloud.size(); ++i) {
    const double el = sensor.elevation_rad[scan.cloud.ring[i]];
    errors.push_back(scan.cloud.xyz[i].cast<double>().norm() - 2.0 / std::sin(-el));
  }
  ASSERT_GT(errors.size(), 50000u);
  double mean = 0.0;
  const double sd = stddev(errors, &mean);
  EXPECT_NEAR(mean, 0.0, 0.002);
  EXPECT_NEAR(sd, sigma, 0.1 * sigma);
}

// Beams of the sensor at the origin that hit the plane x = face within the
// rectangle |y| < half_y, z0 < z < z1: counted analytically.
std::size_t beams_hitting_face(const SensorModel& s, double face, double half_y, double z0,
                               double z1) {
  std::size_t n = 0;
  for (std::size_t r = 0; r < s.elevation_rad.size(); ++r) {
    for (int c = 0; c < s.columns; ++c) {
      const double az = M_PI - 2 * M_PI * c / s.columns, el = s.elevation_rad[r];
      const Vec3 d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
      if (d.x() <= 0) continue;
      const Vec3 p = d * (face / d.x());
      if (std::abs(p.y()) < half_y && p.z() > z0 && p.z() < z1) ++n;
    }
  }
  return n;
}

TEST(SimRayCast, BoxFaceAtKnownDistance) {
  // Box centred 10 m ahead, 2 m deep, 6 m wide, 4 m tall: its face is at x = 9.
  Primitive box = make_box(SimClass::kCar, {10, 0, 0}, {2, 6, 4}, 0.0, 0.5, 42);
  const auto scene = analytic_scene({box}, -50.0);
  const SensorModel sensor = ideal("hdl64");
  const Scan scan = simulate_sweep(*scene, sensor, standing_at({0, 0, 0}), 0.0, 3);
  std::size_t on_box = 0;
  for (std::size_t i = 0; i < scan.cloud.size(); ++i) {
    if (scan.cloud.label[i] != static_cast<std::uint16_t>(SimClass::kCar)) continue;
    ++on_box;
    EXPECT_EQ(scan.cloud.instance[i], 42);
    EXPECT_NEAR(scan.cloud.xyz[i].x(), 9.0, 2e-5);
  }
  const std::size_t expected = beams_hitting_face(sensor, 9.0, 3.0, -2.0, 2.0);
  ASSERT_GT(expected, 1000u);
  // Beams grazing the face's edges may round either way.
  EXPECT_NEAR(static_cast<double>(on_box), static_cast<double>(expected), 0.002 * expected + 2);
}

TEST(SimRayCast, BoxFaceWithNoiseStaysWithinTheNoise) {
  Primitive box = make_box(SimClass::kCar, {10, 0, 0}, {2, 6, 4}, 0.0, 0.5, 42);
  const auto scene = analytic_scene({box}, -50.0);
  const double sigma = 0.03;
  const SensorModel sensor = ideal("hdl64", sigma);
  const Scan scan = simulate_sweep(*scene, sensor, standing_at({0, 0, 0}), 0.0, 5);
  std::vector<double> errors;
  for (std::size_t i = 0; i < scan.cloud.size(); ++i) {
    if (scan.cloud.label[i] != static_cast<std::uint16_t>(SimClass::kCar)) continue;
    const Vec3 p = scan.cloud.xyz[i].cast<double>();
    const double true_range = 9.0 * p.norm() / p.x();
    errors.push_back(p.norm() - true_range);
  }
  ASSERT_GT(errors.size(), 1000u);
  double mean = 0.0;
  EXPECT_NEAR(stddev(errors, &mean), sigma, 0.1 * sigma);
  EXPECT_NEAR(mean, 0.0, 0.005);
  for (double e : errors) EXPECT_LT(std::abs(e), 6 * sigma);
}

TEST(SimRayCast, WindowRecessesSitBehindTheFacade) {
  Primitive facade = make_box(SimClass::kBuilding, {15, 0, 10}, {10, 30, 30}, 0.0, 0.5, 7);
  facade.shape = Shape::kFacade;
  facade.windows.depth = 0.3;
  facade.windows.base_z = -5.0;
  const auto scene = analytic_scene({facade}, -5.0);
  const Scan scan = simulate_sweep(*scene, ideal("hdl64"), standing_at({0, 0, 0}), 0.0, 9);
  std::size_t face = 0, glass = 0, reveal = 0;
  for (std::size_t i = 0; i < scan.cloud.size(); ++i) {
    if (scan.cloud.label[i] != static_cast<std::uint16_t>(SimClass::kBuilding)) continue;
    const double x = scan.cloud.xyz[i].x();
    ASSERT_GT(x, 10.0 - 2e-5);
    ASSERT_LT(x, 10.3 + 2e-5);
    if (std::abs(x - 10.0) < 1e-4) {
      ++face;
    } else if (std::abs(x - 10.3) < 1e-4) {
      ++glass;
    } else {
      ++reveal;
    }
  }
  EXPECT_GT(face, 1000u);
  EXPECT_GT(glass, 100u);
  EXPECT_GT(reveal, 10u);
}

TEST(SimRayCast, PoleSurfaceAtItsRadius) {
  const auto scene =
      analytic_scene({make_cylinder(SimClass::kPole, {6, 2}, -3, 5, 0.25, 0.5, 3)}, -3.0);
  const Scan scan = simulate_sweep(*scene, ideal("vlp16"), standing_at({0, 0, 0}), 0.0, 1);
  std::size_t n = 0;
  for (std::size_t i = 0; i < scan.cloud.size(); ++i) {
    if (scan.cloud.label[i] != static_cast<std::uint16_t>(SimClass::kPole)) continue;
    ++n;
    const Eigen::Vector2d xy = scan.cloud.xyz[i].head<2>().cast<double>();
    EXPECT_NEAR((xy - Eigen::Vector2d(6, 2)).norm(), 0.25, 1e-5);
  }
  EXPECT_GT(n, 50u);
}

// ---------------------------------------------------------------- sweeps

TEST(SimSweep, PerPointTimesSpanOneSweepInFiringOrder) {
  SimConfig c;
  c.sensor = "hdl32";
  c.length_m = 20;
  c.max_frames = 2;
  Simulation sim(c);
  const Scan scan = sim.frame(1);
  const double period = sim.sensor().period_s();
  ASSERT_GT(scan.cloud.size(), 10000u);
  double lo = 1e9, hi = -1e9;
  for (std::size_t i = 0; i < scan.cloud.size(); ++i) {
    lo = std::min(lo, scan.cloud.time[i]);
    hi = std::max(hi, scan.cloud.time[i]);
    if (i > 0 && scan.cloud.ring[i] == scan.cloud.ring[i - 1]) {
      ASSERT_GE(scan.cloud.time[i], scan.cloud.time[i - 1])
          << "within a ring, points come in firing order";
    }
  }
  EXPECT_GE(lo, 0.0);
  EXPECT_LT(lo, 0.01 * period);
  EXPECT_LT(hi, period);
  EXPECT_GT(hi, 0.99 * period);
  EXPECT_NEAR(scan.time, sim.frame_time(1), 1e-12);
}

TEST(SimSweep, MotionSkewsTheScanByTheDistanceTravelledInASweep) {
  SimConfig c;
  c.sensor = "vlp16";
  c.length_m = 30;
  c.max_frames = 1;
  Simulation sim(c);
  prepare_sweep(sim.scene(), sim.sensor(), sim.trajectory(), 0.0);
  ScanOptions raw, deskewed;
  deskewed.deskew = true;
  const Scan a = simulate_sweep(sim.scene(), sim.sensor(), sim.trajectory(), 0.0, 99, raw);
  const Scan b = simulate_sweep(sim.scene(), sim.sensor(), sim.trajectory(), 0.0, 99, deskewed);
  ASSERT_EQ(a.cloud.size(), b.cloud.size());
  const double travelled =
      (sim.trajectory().at(sim.sensor().period_s()).translation() - a.pose.translation()).norm();
  ASSERT_GT(travelled, 0.3);
  double largest = 0.0;
  for (std::size_t i = 0; i < a.cloud.size(); ++i) {
    const double shift = (a.cloud.xyz[i] - b.cloud.xyz[i]).norm();
    // On a straight drive the skew of a point grows with its firing time.
    const double expected = travelled * a.cloud.time[i] / sim.sensor().period_s();
    EXPECT_NEAR(shift, expected, 0.02 + 0.05 * expected);
    largest = std::max(largest, shift);
  }
  EXPECT_GT(largest, 0.9 * travelled);
}

// ---------------------------------------------------------------- determinism

TEST(SimDeterminism, SameSeedGivesByteIdenticalOutput) {
  test::TempDir dir;
  SimConfig c;
  c.scene = "urban";
  c.sensor = "vlp16";
  c.trajectory = "figure8";
  c.length_m = 40;
  c.max_frames = 3;
  c.gnss = "rtk";
  c.seed = 5;
  c.out = dir.file("a");
  c.threads = 2;
  run_simulation(c, nullptr);
  c.out = dir.file("b");
  c.threads = 1;  // thread count must not change a byte
  run_simulation(c, nullptr);
  c.out = dir.file("c");
  c.seed = 6;
  run_simulation(c, nullptr);
  std::size_t files = 0;
  for (const auto& entry : fs::recursive_directory_iterator(dir.file("a"))) {
    if (!entry.is_regular_file()) continue;
    const fs::path rel = fs::relative(entry.path(), dir.file("a"));
    EXPECT_EQ(slurp(entry.path()), slurp(fs::path(dir.file("b")) / rel)) << rel;
    ++files;
  }
  EXPECT_EQ(files, 3u * 3u + 4u);  // 3 frames x (bin, label, times) + poses, times, gnss, sim.json
  EXPECT_NE(slurp(fs::path(dir.file("a")) / "velodyne" / "000000.bin"),
            slurp(fs::path(dir.file("c")) / "velodyne" / "000000.bin"));
}

TEST(SimDeterminism, TilesDoNotDependOnTheOrderTheyAreMade) {
  SceneRequest r;
  r.kind = SceneKind::kUrban;
  r.seed = 3;
  const auto a = make_scene(r);
  const auto b = make_scene(r);
  a->prepare(Vec2(-150, -150), Vec2(150, 150));
  b->prepare(Vec2(500, 500), Vec2(700, 700));  // other tiles first
  b->prepare(Vec2(-150, -150), Vec2(150, 150));
  Rng rng(1);
  for (int k = 0; k < 2000; ++k) {
    const Vec3 o(rng.uniform(-40, 40), rng.uniform(-40, 40), rng.uniform(1, 3));
    const Vec3 d = Vec3(rng.normal(), rng.normal(), rng.normal()).normalized();
    Hit ha, hb;
    const bool found_a = a->cast({o, d}, 100, k, &ha), found_b = b->cast({o, d}, 100, k, &hb);
    ASSERT_EQ(found_a, found_b);
    if (found_a) {
      EXPECT_EQ(ha.t, hb.t);
      EXPECT_EQ(ha.cls, hb.cls);
      EXPECT_EQ(ha.instance, hb.instance);
    }
  }
}

TEST(SimScene, LongDrivesHoldOnlyTheTilesNearTheSensor) {
  SceneRequest r;
  r.kind = SceneKind::kUrban;
  const auto scene = make_scene(r);
  std::size_t most = 0;
  for (double x = 0; x < 5000; x += 50) {
    scene->prepare(Vec2(x - 121, -121), Vec2(x + 121, 121));
    most = std::max(most, scene->prepared_tiles());
  }
  EXPECT_LE(most, 30u);
  Hit hit;
  EXPECT_TRUE(scene->cast({Vec3(4950, 1.6, 1.7), Vec3(0, 1, 0)}, 100, 1, &hit))
      << "a facade across the street";
}

// ---------------------------------------------------------------- ground truth

// Reads a KITTI .bin and its per-point times written by the simulator.
PointCloud read_scan(const fs::path& dir, int frame) {
  char name[16];
  std::snprintf(name, sizeof(name), "%06d", frame);
  PointCloud cloud =
      io::read_cloud((dir / "velodyne" / (std::string(name) + ".bin")).string()).cloud;
  const std::string times = slurp(dir / "times" / (std::string(name) + ".bin"));
  EXPECT_EQ(times.size(), 4 * cloud.size());
  cloud.enable(kTime);
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    float t = 0;
    std::memcpy(&t, times.data() + 4 * i, 4);
    cloud.time[i] = t;
  }
  return cloud;
}

std::vector<Pose> read_poses(const fs::path& file) {
  std::vector<Pose> poses;
  std::ifstream in(file);
  Pose p = Pose::Identity();
  double v[12];
  while (in >> v[0]) {
    for (int k = 1; k < 12; ++k) in >> v[k];
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 4; ++c) p.matrix()(r, c) = v[r * 4 + c];
    }
    poses.push_back(p);
  }
  return poses;
}

Pose interpolate(const Pose& a, const Pose& b, double u) {
  Pose p = Pose::Identity();
  p.translation() = (1 - u) * a.translation() + u * b.translation();
  p.linear() =
      Eigen::Quaterniond(a.linear()).slerp(u, Eigen::Quaterniond(b.linear())).toRotationMatrix();
  return p;
}

// Points of frame i in the frame-0 coordinates of poses.txt, each moved by
// the pose of its own firing time (interpolated between sweep starts).
std::vector<Vec3> to_frame0(const PointCloud& scan, const std::vector<Pose>& poses, int i,
                            double period, bool deskew) {
  std::vector<Vec3> out;
  for (std::size_t k = 0; k < scan.size(); ++k) {
    const double u = deskew ? scan.time[k] / period : 0.0;
    out.push_back(
        interpolate(poses[static_cast<std::size_t>(i)], poses[static_cast<std::size_t>(i) + 1], u) *
        scan.xyz[k].cast<double>());
  }
  return out;
}

// Median point-to-plane distance of `query` to planes fitted in `target`.
double plane_residual(const std::vector<Vec3>& target, const std::vector<Vec3>& query) {
  pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
  for (const Vec3& p : target)
    cloud->push_back(pcl::PointXYZ(static_cast<float>(p.x()), static_cast<float>(p.y()),
                                   static_cast<float>(p.z())));
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  tree.setInputCloud(cloud);
  std::vector<double> residuals;
  constexpr int kNeighbours = 12;
  std::vector<int> idx(kNeighbours);
  std::vector<float> d2(kNeighbours);
  for (std::size_t k = 0; k < query.size(); k += 7) {
    const Vec3& q = query[k];
    if (q.head<2>().norm() > 30.0) continue;
    const pcl::PointXYZ qp(static_cast<float>(q.x()), static_cast<float>(q.y()),
                           static_cast<float>(q.z()));
    if (tree.nearestKSearch(qp, kNeighbours, idx, d2) < kNeighbours || d2.back() > 1.0f) continue;
    Vec3 mean = Vec3::Zero();
    for (int j : idx) mean += target[static_cast<std::size_t>(j)];
    mean /= kNeighbours;
    Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
    for (int j : idx) {
      const Vec3 d = target[static_cast<std::size_t>(j)] - mean;
      cov += d * d.transpose();
    }
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov / kNeighbours);
    if (eig.eigenvalues()(1) < 1e-3) continue;  // neighbours on one line: no plane
    residuals.push_back(std::abs(eig.eigenvectors().col(0).dot(q - mean)));
  }
  EXPECT_GT(residuals.size(), 1000u);
  return median(residuals);
}

struct Registered {
  double aligned, skewed, wrong;
};

// Simulates a short run, reads frames 0 and 3 back from disk and registers
// frame 3 onto frame 0 with the GT poses (deskewed by the per-point times),
// without deskewing, and with a wrong pose.
Registered register_with_gt(SimConfig c) {
  test::TempDir dir;
  c.max_frames = 5;
  c.out = dir.file("run");
  run_simulation(c, nullptr);
  const std::vector<Pose> poses = read_poses(fs::path(c.out) / "poses.txt");
  EXPECT_EQ(poses.size(), 5u);
  EXPECT_TRUE(poses[0].isApprox(Pose::Identity(), 1e-9));
  const double period = 0.1;
  const PointCloud a = read_scan(c.out, 0), b = read_scan(c.out, 3);
  const auto target = to_frame0(a, poses, 0, period, true);
  Registered r;
  r.aligned = plane_residual(target, to_frame0(b, poses, 3, period, true));
  r.skewed =
      plane_residual(to_frame0(a, poses, 0, period, false), to_frame0(b, poses, 3, period, false));
  std::vector<Vec3> perturbed = to_frame0(b, poses, 3, period, true);
  const Eigen::AngleAxisd turn(0.01, Vec3::UnitZ());
  for (Vec3& p : perturbed) p = turn * p + Vec3(0.1, 0.05, 0.0);
  r.wrong = plane_residual(target, perturbed);
  return r;
}

TEST(SimGroundTruth, GtPosesRegisterNoiselessDriveScansExactly) {
  SimConfig c;
  c.sensor = "hdl64";
  c.length_m = 60;
  c.noise_m = 0.0;
  const Registered r = register_with_gt(c);
  EXPECT_LT(r.aligned, 0.001) << "point-to-plane residual with no range noise";
  EXPECT_GT(r.wrong, 0.02);
}

TEST(SimGroundTruth, GtPosesRegisterNoisyDriveScansToTheNoiseLevel) {
  SimConfig c;
  c.sensor = "hdl64";
  c.length_m = 60;
  c.noise_m = 0.01;
  const Registered r = register_with_gt(c);
  // |N(0, sigma)| has median 0.67 sigma; the fitted plane adds a little.
  EXPECT_LT(r.aligned, 0.01) << "point-to-plane residual at the 1 cm noise level";
  EXPECT_GT(r.aligned, 0.004);
  EXPECT_GT(r.wrong, 3 * r.aligned);
}

TEST(SimGroundTruth, HandHeldScansShowMotionDistortionUntilDeskewed) {
  // A walker turns the sensor: unlike a straight drive (whose skew slides
  // points along the street's planes), rotation skews every surface.
  SimConfig c;
  c.scene = "urban";
  c.sensor = "os0";
  c.trajectory = "random";
  c.length_m = 10;
  c.noise_m = 0.0;
  const Registered r = register_with_gt(c);
  EXPECT_LT(r.aligned, 0.002);
  EXPECT_GT(r.skewed, 4 * r.aligned + 0.002);
}

TEST(SimGroundTruth, LabelFilesMatchTheScan) {
  test::TempDir dir;
  SimConfig c;
  c.sensor = "vlp16";
  c.length_m = 10;
  c.max_frames = 1;
  c.out = dir.file("drive");
  run_simulation(c, nullptr);
  const PointCloud scan = read_scan(c.out, 0);
  const std::string labels = slurp(fs::path(c.out) / "labels" / "000000.label");
  ASSERT_EQ(labels.size(), 4 * scan.size());
  std::size_t road = 0, objects = 0;
  for (std::size_t i = 0; i < scan.size(); ++i) {
    std::uint32_t w = 0;
    std::memcpy(&w, labels.data() + 4 * i, 4);
    const auto cls = static_cast<SimClass>(w & 0xFFFF);
    ASSERT_LT(static_cast<int>(cls), kSimClassCount);
    if (cls == SimClass::kRoad) {
      ++road;
      EXPECT_EQ(w >> 16, 0u) << "road is stuff, it has no object id";
      EXPECT_LT(scan.xyz[i].z(), -1.0f);
    }
    if (cls == SimClass::kBuilding || cls == SimClass::kCar) {
      ++objects;
      EXPECT_NE(w >> 16, 0u);
    }
  }
  EXPECT_GT(road, 1000u);
  EXPECT_GT(objects, 1000u);
}

// ---------------------------------------------------------------- GNSS

TEST(SimGnss, RtkIsCentimetreLevelAndStandardMetreLevel) {
  auto scene = analytic_scene({});
  const geo::GeoFrame frame({49.0, 8.4, 100.0});
  for (const GnssMode mode : {GnssMode::kRtk, GnssMode::kStandard}) {
    GnssSimulator gnss(mode, 3, frame);
    std::vector<double> errors;
    for (int k = 0; k < 600; ++k) {
      const double t = 0.2 * k;
      const Vec3 truth(2.0 * t, 0.5 * t, 1.7);
      const auto f = gnss.fix(t, truth, *scene);
      ASSERT_TRUE(f.has_value()) << "open sky: always a fix";
      EXPECT_NEAR(f->truth_enu.x(), truth.x(), 1e-9);
      if (f->truth_outlier || (mode == GnssMode::kRtk && f->quality != 4)) continue;
      errors.push_back((frame.to_enu(f->position) - truth).head<2>().norm());
    }
    ASSERT_GT(errors.size(), 300u);
    const double med = median(errors);
    if (mode == GnssMode::kRtk) {
      EXPECT_LT(med, 0.03);
      EXPECT_GT(med, 0.001);
    } else {
      EXPECT_GT(med, 0.2);
      EXPECT_LT(med, 5.0);
    }
  }
}

TEST(SimGnss, NoFixUnderABridge) {
  auto scene = analytic_scene({make_box(SimClass::kBridge, {0, 0, 5}, {10, 40, 1}, 0.0, 0.3, 9)});
  GnssSimulator gnss(GnssMode::kStandard, 1, geo::GeoFrame({0.0, 0.0, 0.0}));
  EXPECT_FALSE(gnss.fix(0.0, Vec3(0, 0, 1), *scene).has_value());
  EXPECT_TRUE(gnss.fix(1.0, Vec3(30, 0, 1), *scene).has_value());
  EXPECT_EQ(gnss.outages(), 1u);
  EXPECT_EQ(gnss.fixes(), 1u);
}

TEST(SimGnss, RiverRunWritesFixesTiedToTheOrigin) {
  test::TempDir dir;
  SimConfig c;
  c.scene = "river";
  c.sensor = "vlp16";
  c.length_m = 9;
  c.gnss = "standard";
  c.gnss_rate_hz = 10;
  c.origin = {35.68, 139.76, 40.0};
  c.out = dir.file("river");
  const SimSummary s = run_simulation(c, nullptr);
  std::ifstream in(fs::path(c.out) / "gnss.csv");
  std::string line;
  std::getline(in, line);
  EXPECT_EQ(line, GnssSimulator::csv_header());
  std::size_t rows = 0;
  while (std::getline(in, line)) {
    double t, lat, lon;
    ASSERT_EQ(std::sscanf(line.c_str(), "%lf,%lf,%lf", &t, &lat, &lon), 3);
    EXPECT_NEAR(lat, 35.68, 0.01);
    EXPECT_NEAR(lon, 139.76, 0.01);
    ++rows;
  }
  EXPECT_EQ(rows, s.gnss_fixes);
  EXPECT_EQ(s.gnss_fixes + s.gnss_outages,
            static_cast<std::size_t>(s.frames));  // 10 Hz, one per sweep
}

// ---------------------------------------------------------------- UAV

TEST(SimUav, TruthSimilarityMapsTheCloudOntoTheScene) {
  test::TempDir dir;
  SimConfig c;
  c.sensor = "uav";
  c.length_m = 60;
  c.uav_density_per_m2 = 2;
  c.out = dir.file("uav");
  Simulation sim(c);
  run_simulation(c, nullptr);
  const PointCloud cloud = io::read_cloud((fs::path(c.out) / "uav.ply").string()).cloud;
  const auto truth = nlohmann::json::parse(slurp(fs::path(c.out) / "truth.json"));
  Eigen::Matrix4d world_from_uav;
  for (int k = 0; k < 16; ++k) world_from_uav(k / 4, k % 4) = truth["T_world_uav"][k].get<double>();
  const double scale = std::cbrt(world_from_uav.topLeftCorner<3, 3>().determinant());
  EXPECT_GT(std::abs(scale - 1.0), 0.01) << "a real similarity, not just a rigid motion";
  ASSERT_GT(cloud.size(), 10000u);
  ASSERT_TRUE(cloud.has_label());
  std::vector<double> ground_errors;
  std::size_t roofs = 0, walls = 0;
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const Vec3 p = (world_from_uav * cloud.position(i).homogeneous()).head<3>();
    const auto cls = static_cast<SimClass>(cloud.label[i]);
    if (cls == SimClass::kRoad || cls == SimClass::kGround || cls == SimClass::kSidewalk) {
      ground_errors.push_back(std::abs(p.z() - sim.scene().ground().height(p.x(), p.y())));
    }
    if (cls == SimClass::kBuilding) {
      const double above = p.z() - sim.scene().ground().height(p.x(), p.y());
      (above > 6.0 ? roofs : walls) += 1;
    }
  }
  ASSERT_GT(ground_errors.size(), 1000u);
  EXPECT_LT(median(ground_errors), 0.05) << "few-centimetre noise";
  EXPECT_GT(roofs, walls) << "seen from above: roofs dense, walls sparse";
}

// ---------------------------------------------------------------- trajectories

TEST(SimTrajectory, LoopRevisitsInBothDirections) {
  const RoutePlan plan = plan_route({"loop", 1200, 0, 1}, route_layout(SceneKind::kUrban));
  const auto& p = plan.xy;
  ASSERT_GT(p.size(), 4000u);
  const auto heading = [&](std::size_t i) {
    const Eigen::Vector2d d = p[std::min(i + 4, p.size() - 1)] - p[i];
    return d.normalized();
  };
  bool same = false, opposite = false;
  for (std::size_t i = 0; i < p.size(); i += 40) {
    for (std::size_t j = i + 800; j < p.size(); j += 2) {
      if ((p[i] - p[j]).norm() > 4.0) continue;
      const double cosine = heading(i).dot(heading(j));
      same = same || cosine > 0.99;
      opposite = opposite || cosine < -0.99;
    }
  }
  EXPECT_TRUE(same);
  EXPECT_TRUE(opposite);
  double travelled = 0.0;
  for (std::size_t i = 1; i < p.size(); ++i) travelled += (p[i] - p[i - 1]).norm();
  EXPECT_NEAR(travelled, 1200, 1.0);
}

TEST(SimTrajectory, RandomWalkMovesInSixDegreesOfFreedom) {
  SimConfig c;
  c.scene = "indoor";
  c.sensor = "l515";
  c.trajectory = "random";
  c.length_m = 30;
  Simulation sim(c);
  EXPECT_EQ(sim.platform(), Platform::kWalker);
  double min_roll = 0, max_roll = 0, min_pitch = 0, max_pitch = 0, min_z = 1e9, max_z = -1e9;
  for (double t = 0; t < sim.trajectory().end_time(); t += 0.05) {
    const Pose pose = sim.trajectory().at(t);
    const Vec3 x = pose.linear().col(0), y = pose.linear().col(1);
    min_pitch = std::min(min_pitch, std::asin(x.z()));
    max_pitch = std::max(max_pitch, std::asin(x.z()));
    min_roll = std::min(min_roll, std::asin(y.z()));
    max_roll = std::max(max_roll, std::asin(y.z()));
    min_z = std::min(min_z, pose.translation().z());
    max_z = std::max(max_z, pose.translation().z());
  }
  EXPECT_GT(max_pitch - min_pitch, 0.05);
  EXPECT_GT(max_roll - min_roll, 0.03);
  EXPECT_GT(max_z - min_z, 0.02);
  EXPECT_GT(sim.frame_count(), 100u);
  const Scan scan = sim.frame(10);
  EXPECT_GT(scan.cloud.size(), 20000u) << "the walk never faces into a wall at point blank";
  for (const auto& p : scan.cloud.xyz) {
    ASSERT_LT(p.norm(), 9.0f + 0.05f);
    ASSERT_GT(p.norm(), 0.25f - 0.05f);
  }
}

// Largest angular rate, angular and linear acceleration and change of the
// 30 Hz frame-to-frame rotation along a trajectory, from finite differences.
struct MotionExtremes {
  double rate_deg_s = 0, angular_accel_deg_s2 = 0, linear_accel_m_s2 = 0, step_change_deg = 0;
};

MotionExtremes motion_extremes(const Trajectory& trajectory, double frame_s) {
  constexpr double kH = 0.01;  // differences over 10 ms
  const auto rate = [&](double t) {
    const Eigen::AngleAxisd turn(trajectory.at(t).linear().transpose() *
                                 trajectory.at(t + kH).linear());
    return Vec3(trajectory.at(t).linear() * turn.axis() * (turn.angle() / kH));  // world frame
  };
  const auto velocity = [&](double t) {
    return Vec3((trajectory.at(t + kH).translation() - trajectory.at(t).translation()) / kH);
  };
  const auto step = [&](double t) {
    return trajectory.at(t).inverse() * trajectory.at(t + frame_s);
  };
  constexpr double kDeg = 180.0 / M_PI;
  MotionExtremes m;
  for (double t = trajectory.start_time(); t + 2 * frame_s < trajectory.end_time(); t += kH) {
    m.rate_deg_s = std::max(m.rate_deg_s, rate(t).norm() * kDeg);
    m.angular_accel_deg_s2 =
        std::max(m.angular_accel_deg_s2, (rate(t + kH) - rate(t)).norm() / kH * kDeg);
    m.linear_accel_m_s2 =
        std::max(m.linear_accel_m_s2, (velocity(t + kH) - velocity(t)).norm() / kH);
    const Eigen::AngleAxisd change(step(t).linear().transpose() * step(t + frame_s).linear());
    m.step_change_deg = std::max(m.step_change_deg, change.angle() * kDeg);
  }
  return m;
}

TEST(SimTrajectory, HandHeldMotionIsSmoothAndWithinWhatAHandDoes) {
  // A hand turns a camera at up to ~100 deg/s and cannot switch its angular
  // velocity from one instant to the next. The walk used to slerp between
  // route samples 25 cm (~0.2 s) apart: the angular velocity jumped at every
  // sample (3800 deg/s^2 over 10 ms, 50 m/s^2), so a 30 Hz frame's rotation
  // changed by up to 1.4 deg from the frame before, inside a row-scanned frame.
  for (const char* scene : {"indoor", "urban"}) {
    for (const std::uint64_t seed : {1u, 2u}) {
      SimConfig c;
      c.scene = scene;
      c.sensor = std::string(scene) == "indoor" ? "l515" : "os0";
      c.trajectory = "random";
      c.length_m = 40;
      c.seed = seed;
      Simulation sim(c);
      const MotionExtremes m = motion_extremes(sim.trajectory(), 1.0 / 30.0);
      SCOPED_TRACE(std::string(scene) + " seed " + std::to_string(seed));
      EXPECT_LT(m.rate_deg_s, 120.0);
      EXPECT_GT(m.rate_deg_s, 20.0) << "the walk still turns and looks around";
      EXPECT_LT(m.angular_accel_deg_s2, 1000.0);
      EXPECT_LT(m.linear_accel_m_s2, 10.0);
      EXPECT_LT(m.step_change_deg, 0.6) << "frame-to-frame rotation at 30 Hz changes smoothly";
    }
  }
}

TEST(SimTrajectory, KittiPosesBecomeAForwardLookingSensor) {
  WAYMARK_SHARED_FILE(poses, "kitti00/poses_00.txt");
  const RoutePlan plan =
      plan_route({"kitti:" + poses.string(), 150, 0, 1}, route_layout(SceneKind::kUrban));
  ASSERT_GT(plan.kitti_poses.size(), 10u);
  const std::vector<Pose> camera = read_kitti_poses(poses.string());
  for (std::size_t i = 0; i + 1 < plan.kitti_poses.size(); ++i) {
    const Vec3 step = plan.kitti_poses[i + 1].translation() - plan.kitti_poses[i].translation();
    if (step.norm() < 0.3) continue;
    EXPECT_GT(plan.kitti_poses[i].linear().col(0).dot(step.normalized()), 0.95)
        << "x looks where the car goes";
    EXPECT_GT(plan.kitti_poses[i].linear().col(2).z(), 0.98) << "z is up";
    // Camera z (forward) is the sensor's x; distances are kept.
    EXPECT_NEAR((plan.kitti_poses[i].translation() - plan.kitti_poses[0].translation()).norm(),
                (camera[i].translation() - camera[0].translation()).norm(), 1e-6);
  }
  EXPECT_NEAR(plan.kitti_times[1] - plan.kitti_times[0], 0.1, 0.01);
}

// ---------------------------------------------------------------- PNG

TEST(SimPng, ChecksumsMatchTheirReferenceVectors) {
  EXPECT_EQ(crc32("123456789"), 0xCBF43926u);
  EXPECT_EQ(adler32("Wikipedia"), 0x11E60398u);
  EXPECT_EQ(crc32("IEND"), 0xAE426082u);
}

TEST(SimPng, StoredBlocksCarryThePixelsUnchanged) {
  RgbImage image(150, 200, 1, 2, 3);  // 90,200 raw bytes: two stored blocks
  image.set(7, 9, 200, 100, 50);
  const std::string png = encode_png(image, PngDeflate::kStored);
  ASSERT_EQ(png.substr(0, 8), std::string("\x89PNG\r\n\x1a\n", 8));
  const auto be32 = [&](std::size_t at) {
    return (static_cast<std::uint32_t>(static_cast<std::uint8_t>(png[at])) << 24) |
           (static_cast<std::uint32_t>(static_cast<std::uint8_t>(png[at + 1])) << 16) |
           (static_cast<std::uint32_t>(static_cast<std::uint8_t>(png[at + 2])) << 8) |
           static_cast<std::uint32_t>(static_cast<std::uint8_t>(png[at + 3]));
  };
  EXPECT_EQ(be32(16), 150u);
  EXPECT_EQ(be32(20), 200u);
  // Walk the chunks, checking every CRC, and inflate the stored blocks.
  std::size_t at = 8;
  std::string idat;
  while (at + 12 <= png.size()) {
    const std::uint32_t len = be32(at);
    const std::string type = png.substr(at + 4, 4);
    ASSERT_EQ(crc32(std::string_view(png).substr(at + 4, 4 + len)), be32(at + 8 + len)) << type;
    if (type == "IDAT") idat += png.substr(at + 8, len);
    at += 12 + len;
  }
  EXPECT_EQ(at, png.size());
  std::string raw;
  std::size_t p = 2;
  bool last = false;
  while (!last) {
    last = (idat[p] & 1) != 0;
    const std::size_t len =
        static_cast<std::uint8_t>(idat[p + 1]) | (static_cast<std::uint8_t>(idat[p + 2]) << 8);
    raw += idat.substr(p + 5, len);
    p += 5 + len;
  }
  ASSERT_EQ(raw.size(), 200u * (1 + 150 * 3));
  const std::string trailer = idat.substr(idat.size() - 4);
  const std::uint32_t stored_adler =
      (static_cast<std::uint32_t>(static_cast<std::uint8_t>(trailer[0])) << 24) |
      (static_cast<std::uint32_t>(static_cast<std::uint8_t>(trailer[1])) << 16) |
      (static_cast<std::uint32_t>(static_cast<std::uint8_t>(trailer[2])) << 8) |
      static_cast<std::uint32_t>(static_cast<std::uint8_t>(trailer[3]));
  EXPECT_EQ(adler32(raw), stored_adler);
  const std::size_t px = 9 * (1 + 450) + 1 + 7 * 3;
  EXPECT_EQ(static_cast<std::uint8_t>(raw[px]), 200);
  EXPECT_EQ(static_cast<std::uint8_t>(raw[px + 1]), 100);
  EXPECT_EQ(static_cast<std::uint8_t>(raw[px + 3]), 1);
}

// Inflates a single fixed-Huffman deflate block (RFC 1951 3.2.6): an
// independent reader for what the run-length encoder writes.
std::string inflate_fixed(std::string_view z) {
  std::size_t bit = 16;  // past the zlib header
  const auto take = [&](int n) {
    std::uint32_t v = 0;
    for (int i = 0; i < n; ++i, ++bit)
      v |= ((static_cast<std::uint8_t>(z[bit / 8]) >> (bit % 8)) & 1u) << i;
    return v;
  };
  const auto code = [&](int n) {  // Huffman codes come most significant bit first
    std::uint32_t v = 0;
    for (int i = 0; i < n; ++i) v = (v << 1) | take(1);
    return v;
  };
  EXPECT_EQ(take(1), 1u) << "final block";
  EXPECT_EQ(take(2), 1u) << "fixed Huffman";
  static const int base[29] = {3,  4,  5,  6,  7,  8,  9,  10, 11,  13,  15,  17,  19,  23, 27,
                               31, 35, 43, 51, 59, 67, 83, 99, 115, 131, 163, 195, 227, 258};
  static const int extra[29] = {0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2,
                                2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5, 0};
  std::string out;
  while (bit / 8 < z.size()) {
    std::uint32_t sym = code(7);
    if (sym <= 0x17) {
      sym += 256;
    } else {
      sym = (sym << 1) | take(1);
      if (sym >= 0x30 && sym <= 0xBF) {
        sym -= 0x30;
      } else if (sym >= 0xC0 && sym <= 0xC7) {
        sym = sym - 0xC0 + 280;
      } else {
        sym = ((sym << 1) | take(1)) - 0x190 + 144;
      }
    }
    if (sym < 256) {
      out.push_back(static_cast<char>(sym));
    } else if (sym == 256) {
      return out;
    } else {
      const int c = static_cast<int>(sym) - 257;
      const std::size_t length = static_cast<std::size_t>(base[c]) + take(extra[c]);
      const std::uint32_t dist_code = code(5);
      EXPECT_LT(dist_code, 4u);
      const std::size_t dist = dist_code + 1;
      for (std::size_t k = 0; k < length; ++k) out.push_back(out[out.size() - dist]);
    }
  }
  ADD_FAILURE() << "no end of block";
  return out;
}

TEST(SimPng, RunLengthDeflateRoundTrips) {
  RgbImage image(300, 120, 12, 12, 20);
  Rng rng(4);
  for (int k = 0; k < 3000; ++k) {
    image.set(rng.integer(0, 299), rng.integer(0, 119),
              static_cast<std::uint8_t>(rng.integer(0, 255)),
              static_cast<std::uint8_t>(rng.integer(0, 255)),
              static_cast<std::uint8_t>(rng.integer(0, 255)));
  }
  std::string raw;
  for (int y = 0; y < image.height; ++y) {
    raw.push_back(0);
    raw.append(reinterpret_cast<const char*>(image.pixels.data()) + y * 900, 900);
  }
  const std::string z = zlib_deflate(raw, PngDeflate::kRuns);
  EXPECT_LT(z.size(), raw.size() / 2) << "a plain background compresses";
  EXPECT_EQ(inflate_fixed(z), raw);
  const std::string png = encode_png(image);
  EXPECT_LT(png.size(), encode_png(image, PngDeflate::kStored).size());
}

// ---------------------------------------------------------------- CLI

TEST(SimCli, SimulateWritesAKittiDirectoryAndReportsJson) {
  test::TempDir dir;
  const std::string out = dir.file("sim");
  const auto r = test::run_cli(
      "simulate --scene indoor --sensor os0 --trajectory loop --length-m 5 --seed 3 --out '" + out +
      "' --frames 3 --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["frames"].get<int>(), 3);
  EXPECT_GT(j["points_per_frame"].get<double>(), 10000.0);
  EXPECT_EQ(j["out"].get<std::string>(), out);
  for (const char* f : {"velodyne/000002.bin", "labels/000002.label", "times/000002.bin",
                        "poses.txt", "times.txt", "sim.json"}) {
    EXPECT_TRUE(fs::exists(fs::path(out) / f)) << f;
  }
  EXPECT_EQ(read_poses(fs::path(out) / "poses.txt").size(), 3u);
}

TEST(SimCli, UnknownNamesAreUsageErrors) {
  EXPECT_EQ(test::run_cli("simulate --scene mars --dry-run").exit_code, 2);
  EXPECT_EQ(test::run_cli("simulate --sensor hdl128 --dry-run").exit_code, 2);
  EXPECT_EQ(test::run_cli("simulate --trajectory spiral --dry-run").exit_code, 2);
  const auto missing =
      test::run_cli("simulate --trajectory kitti:/nonexistent/poses.txt --dry-run");
  EXPECT_EQ(missing.exit_code, 1);
  EXPECT_NE(missing.err.find("/nonexistent/poses.txt"), std::string::npos);
}

}  // namespace
}  // namespace waymark::sim
