// UAV-to-LiDAR similarity alignment (core/aerial): the closed-form solves
// and RANSAC, the kd-tree, end-to-end trials on synthetic and real airborne
// clouds, bad input, and the CLI.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <nlohmann/json.hpp>
#include <random>

#include "aerial/align_aerial.hpp"
#include "aerial/kd_tree.hpp"
#include "aerial/similarity_ransac.hpp"
#include "cloud/io.hpp"
#include "test_support.hpp"
#include "trials/aerial_trials.hpp"

namespace waymark::aerial {
namespace {

Similarity some_similarity(double scale, double yaw, double tilt) {
  Similarity s;
  s.scale = scale;
  s.rotation = (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
                Eigen::AngleAxisd(tilt, Eigen::Vector3d(1.0, 0.5, 0.0).normalized()))
                   .toRotationMatrix();
  s.translation = Eigen::Vector3d(120.0, -45.0, 8.0);
  return s;
}

std::vector<Eigen::Vector3d> random_points(std::size_t n, double extent, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-extent, extent);
  std::vector<Eigen::Vector3d> p(n);
  for (auto& x : p) x = Eigen::Vector3d(u(rng), u(rng), 0.2 * u(rng));
  return p;
}

TEST(AerialSimilarity, UmeyamaRecoversAnExactSimilarity) {
  const Similarity truth = some_similarity(1.7, 2.1, 0.04);
  const auto source = random_points(20, 50.0, 1);
  std::vector<Eigen::Vector3d> target;
  for (const auto& p : source) target.push_back(truth.apply(p));
  Similarity s;
  ASSERT_TRUE(umeyama(source, target, {}, s));
  EXPECT_NEAR(s.scale, 1.7, 1e-9);
  EXPECT_LT((s.rotation - truth.rotation).norm(), 1e-9);
  EXPECT_LT((s.translation - truth.translation).norm(), 1e-7);
  EXPECT_NEAR(s.tilt(), 0.04, 1e-9);
}

TEST(AerialSimilarity, UmeyamaRefusesCollinearPoints) {
  std::vector<Eigen::Vector3d> line;
  for (int i = 0; i < 5; ++i) line.emplace_back(i, 2.0 * i, 0.5 * i);
  Similarity s;
  s.scale = 3.0;
  EXPECT_FALSE(umeyama(line, line, {}, s));
  EXPECT_EQ(s.scale, 3.0);  // unchanged
}

TEST(AerialSimilarity, LevelUmeyamaKeepsTheUpAxis) {
  const Similarity truth = some_similarity(0.6, -1.2, 0.0);
  const auto source = random_points(10, 30.0, 2);
  std::vector<Eigen::Vector3d> target;
  for (const auto& p : source) target.push_back(truth.apply(p));
  Similarity s;
  ASSERT_TRUE(umeyama_level(source, target, {0, 1}, s));
  EXPECT_NEAR(s.scale, 0.6, 1e-9);
  EXPECT_NEAR(s.heading(), -1.2, 1e-9);
  EXPECT_LT((s.translation - truth.translation).norm(), 1e-7);
}

TEST(AerialSimilarity, InverseAndCompose) {
  const Similarity a = some_similarity(2.5, 0.3, 0.02);
  const Similarity identity = a.compose(a.inverse());
  EXPECT_NEAR(identity.scale, 1.0, 1e-12);
  EXPECT_LT((identity.matrix() - Eigen::Matrix4d::Identity()).norm(), 1e-9);
}

class AerialRansacSamples : public ::testing::TestWithParam<int> {};

TEST_P(AerialRansacSamples, FindsTheSimilarityAmongSeventyPercentOutliers) {
  const Similarity truth = some_similarity(1.3, 0.8, 0.03);
  const auto source = random_points(200, 100.0, 3);
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> u(-150.0, 150.0);
  std::normal_distribution<double> noise(0.0, 0.2);
  std::vector<PointPair> pairs;
  for (std::size_t i = 0; i < source.size(); ++i) {
    PointPair p;
    p.source = source[i];
    p.target = i % 10 < 3
                   ? truth.apply(source[i]) + Eigen::Vector3d(noise(rng), noise(rng), noise(rng))
                   : Eigen::Vector3d(u(rng), u(rng), u(rng));
    pairs.push_back(p);
  }
  SimilarityRansacOptions o;
  o.sample_size = GetParam();
  o.inlier_threshold = 1.0;
  const SimilarityRansacResult r = ransac_similarity(pairs, o);
  ASSERT_TRUE(r.found);
  EXPECT_GE(r.score, 55);
  EXPECT_LE(r.score, 62);
  EXPECT_NEAR(r.model.scale, 1.3, 0.01);
  EXPECT_LT(Eigen::AngleAxisd(r.model.rotation * truth.rotation.transpose()).angle(), 0.01);
  ASSERT_FALSE(r.alternatives.empty());
  EXPECT_EQ(r.alternatives.front().score, r.score);
}

INSTANTIATE_TEST_SUITE_P(Aerial, AerialRansacSamples, ::testing::Values(2, 3));

TEST(AerialRansac, RejectsModelsTiltedBeyondTheGravityPrior) {
  const Similarity truth = some_similarity(1.0, 0.5, 0.5);  // 29 degrees of tilt
  const auto source = random_points(60, 100.0, 5);
  std::vector<Eigen::Vector3d> target;
  for (const auto& p : source) target.push_back(truth.apply(p));
  SimilarityRansacOptions o;
  o.max_tilt_rad = 10.0 * M_PI / 180.0;
  EXPECT_FALSE(ransac_similarity(source, target, o).found);
  o.max_tilt_rad = M_PI;
  EXPECT_TRUE(ransac_similarity(source, target, o).found);
}

TEST(AerialKdTree, AgreesWithBruteForce) {
  const auto points = random_points(3000, 40.0, 6);
  const KdTree tree(points);
  const auto queries = random_points(200, 45.0, 7);
  for (const auto& q : queries) {
    std::vector<std::pair<double, int>> all;
    for (std::size_t i = 0; i < points.size(); ++i)
      all.emplace_back((points[i] - q).squaredNorm(), static_cast<int>(i));
    std::sort(all.begin(), all.end());
    int index[8];
    double dist[8];
    ASSERT_EQ(tree.knn(q, 8, index, dist), 8);
    for (int k = 0; k < 8; ++k) EXPECT_EQ(index[k], all[static_cast<std::size_t>(k)].second);
    EXPECT_EQ(tree.nearest(q, 1e9), all[0].second);
    EXPECT_EQ(tree.nearest(q, 0.999 * std::sqrt(all[0].first)), -1);
  }
}

// End-to-end on a generated scene: no data files needed.
TEST(AerialAlign, SyntheticSceneTrial) {
  const PointCloud scene = synthetic_airborne(100);
  for (std::uint64_t seed : {1u, 2u}) {
    const Trial trial = make_trial(scene, seed);
    const AerialResult r = align_aerial(trial.source, trial.target);
    ASSERT_TRUE(r.converged) << r.reason;
    const TrialErrors e = trial_errors(trial, r.transform);
    // Measured on seeds 1-5 of scenes 100-104: ds <= 0.0005, rotation <=
    // 0.02 deg, translation <= 0.03 m.
    EXPECT_LT(e.scale, 0.002);
    EXPECT_LT(e.rotation_deg, 0.06);
    EXPECT_LT(e.translation_m, 0.10);
    EXPECT_NEAR(r.scale, trial.truth_scale, 0.002 * trial.truth_scale);
    EXPECT_GT(r.matches, 10u);
    EXPECT_GT(r.correlation, 0.95);
    EXPECT_TRUE(r.reason.empty());
  }
}

TEST(AerialAlign, ResultIsConsistentAcrossItsFields) {
  const Trial trial = make_trial(synthetic_airborne(101), 3);
  const AerialResult r = align_aerial(trial.source, trial.target);
  ASSERT_TRUE(r.converged) << r.reason;
  EXPECT_LT((r.transform.topLeftCorner<3, 3>() - r.scale * r.rotation).norm(), 1e-9);
  EXPECT_LT((r.transform.topRightCorner<3, 1>() - r.translation).norm(), 1e-9);
  EXPECT_NEAR(r.rotation.determinant(), 1.0, 1e-9);
  EXPECT_EQ(r.transform.row(3), Eigen::RowVector4d(0, 0, 0, 1));
}

TEST(AerialAlign, SourceOfTenPointsIsRefused) {
  const Trial trial = make_trial(synthetic_airborne(102), 1);
  PointCloud tiny;
  for (std::size_t i = 0; i < 10; ++i) tiny.push_back_from(trial.source, i * 97);
  const AerialResult r = align_aerial(tiny, trial.target);
  EXPECT_FALSE(r.converged);
  EXPECT_NE(r.reason.find("10 valid points"), std::string::npos) << r.reason;
}

TEST(AerialAlign, EmptyAndNonFiniteInputAreRefused) {
  const Trial trial = make_trial(synthetic_airborne(102), 1);
  PointCloud bad = trial.source;
  for (auto& p : bad.xyz) p.x() = std::numeric_limits<float>::quiet_NaN();
  EXPECT_FALSE(align_aerial(bad, trial.target).converged);
  EXPECT_FALSE(align_aerial(trial.source, PointCloud{}).converged);
}

TEST(AerialAlign, FlatFeaturelessFieldIsDeclined) {
  SyntheticSceneOptions flat;
  flat.buildings = 0;
  flat.trees = 0;
  flat.hills_m = 0.0;
  const Trial trial = make_trial(synthetic_airborne(103, flat), 1);
  const AerialResult r = align_aerial(trial.source, trial.target);
  EXPECT_FALSE(r.converged);
  EXPECT_FALSE(r.reason.empty());
  std::cout << "flat field: " << r.reason << "\n";
}

TEST(AerialAlign, NoOverlapIsDeclined) {
  // Two disjoint halves of one scene (a 40 m gap between them).
  SyntheticSceneOptions wide;
  wide.width = 440.0;
  wide.buildings = 70;
  wide.trees = 100;
  const PointCloud scene = synthetic_airborne(104, wide);
  PointCloud west, east;
  for (std::size_t i = 0; i < scene.size(); ++i) {
    const float x = scene.xyz[i].x();
    if (x < 200.0f) west.push_back_from(scene, i);
    if (x > 240.0f) east.push_back_from(scene, i);
  }
  // The source in its own frame (a similarity), so nothing is aligned by accident.
  const Similarity move = some_similarity(1.4, 2.0, 0.02);
  for (auto& p : west.xyz) p = move.apply(p.cast<double>()).cast<float>();
  const AerialResult r = align_aerial(west, east);
  EXPECT_FALSE(r.converged) << "scale " << r.scale;
  EXPECT_FALSE(r.reason.empty());
  std::cout << "no overlap: " << r.reason << "\n";
}

TEST(AerialAlign, FpfhPathOnASyntheticTrial) {
  const Trial trial = make_trial(synthetic_airborne(100), 1);
  AerialOptions o;
  o.method = AerialMethod::kFpfh;
  const AerialResult r = align_aerial(trial.source, trial.target, o);
  EXPECT_EQ(r.method, "fpfh");
  // The point is success: a decline fails the test.
  ASSERT_TRUE(r.converged) << r.reason;
  const TrialErrors e = trial_errors(trial, r.transform);
  EXPECT_LT(e.translation_m, 0.5);
}

// Real airborne LiDAR (autzen_trim: 110k points, feet), UAV-like trials.
TEST(AerialAlign, AutzenTrimTrials) {
  WAYMARK_SHARED_FILE(path, "airborne/autzen_trim.las");
  const PointCloud cloud = load_airborne_metres(path.string());
  for (std::uint64_t seed : {2u, 7u}) {
    const Trial trial = make_trial(cloud, seed);
    const AerialResult r = align_aerial(trial.source, trial.target);
    ASSERT_TRUE(r.converged) << "seed " << seed << ": " << r.reason;
    EXPECT_EQ(r.tin_residuals, 0u) << seed;  // dense: no TIN stage
    const TrialErrors e = trial_errors(trial, r.transform);
    // Over 30 trials: ds <= 0.0007, rotation <= 0.021 deg, translation <= 0.058 m.
    EXPECT_LT(e.scale, 0.002) << seed;
    EXPECT_LT(e.rotation_deg, 0.06) << seed;
    EXPECT_LT(e.translation_m, 0.12) << seed;
  }
}

TEST(AerialAlign, AutzenTrimDisjointPartsAreDeclined) {
  WAYMARK_SHARED_FILE(path, "airborne/autzen_trim.las");
  const PointCloud cloud = load_airborne_metres(path.string());
  const Bounds b = cloud.bounds();
  const double x0 = b.min.x() + 0.45 * (b.max.x() - b.min.x());
  const double x1 = b.min.x() + 0.55 * (b.max.x() - b.min.x());
  PointCloud west, east;
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const double x = cloud.position(i).x();
    if (x < x0) west.push_back_from(cloud, i);
    if (x > x1) east.push_back_from(cloud, i);
  }
  const AerialResult r = align_aerial(west, east);
  EXPECT_FALSE(r.converged) << "scale " << r.scale;
  EXPECT_FALSE(r.reason.empty());
  std::cout << "disjoint parts: " << r.reason << "\n";
}

// autzen-thin: a point every ~15 m. The answer is found at the right place
// (seed 2 was declined while the raster smoothing weighted by density) and
// the TIN stage brings it to decimetres (over 30 trials: translation at
// most 0.91 m, median 0.37 m; it ended 0.6-6 m off before): two samplings
// that sparse pin the surfaces down no closer (bench_aerial_oracle).
TEST(AerialAlign, AutzenThinIsLocated) {
  WAYMARK_SHARED_FILE(path, "airborne/autzen-thin.las");
  const PointCloud cloud = load_airborne_metres(path.string());
  for (std::uint64_t seed : {1u, 2u, 3u}) {
    const Trial trial = make_trial(cloud, seed);
    const AerialResult r = align_aerial(trial.source, trial.target);
    ASSERT_TRUE(r.converged) << "seed " << seed << ": " << r.reason;
    EXPECT_GT(r.tin_residuals, 0u) << seed;  // sparse: the TIN stage ran and was kept
    const TrialErrors e = trial_errors(trial, r.transform);
    EXPECT_LT(e.translation_m, 1.5) << seed;
    EXPECT_LT(e.rotation_deg, 0.3) << seed;
    EXPECT_LT(e.scale, 0.005) << seed;
  }
}

TEST(AerialTrials, FollowTheRecipe) {
  const PointCloud scene = synthetic_airborne(105);
  for (std::uint64_t seed = 1; seed <= 5; ++seed) {
    const Trial t = make_trial(scene, seed);
    EXPECT_GE(t.overlap, 0.6);
    EXPECT_LE(t.overlap, 0.8);
    EXPECT_GE(t.truth_scale, 0.5);
    EXPECT_LE(t.truth_scale, 2.0);
    EXPECT_GE(t.noise_m, 0.02);
    EXPECT_LE(t.noise_m, 0.05);
    EXPECT_GE(t.holes, 2);
    EXPECT_LE(t.holes, 5);
    const Eigen::Matrix3d a = t.truth.topLeftCorner<3, 3>();
    EXPECT_NEAR(std::cbrt(a.determinant()), t.truth_scale, 1e-9);
    // Up axes within 3 degrees of each other in both roll and pitch.
    const Eigen::Vector3d up = (a / t.truth_scale) * Eigen::Vector3d::UnitZ();
    EXPECT_GT(up.z(), std::cos(4.3 * M_PI / 180.0));
    // Source and target come from disjoint halves: no point is shared.
    EXPECT_GT(t.source.size(), 1000u);
    EXPECT_GT(t.target.size(), t.source.size() / 2);
  }
  // Deterministic.
  const Trial a = make_trial(scene, 9), b = make_trial(scene, 9);
  ASSERT_EQ(a.source.size(), b.source.size());
  EXPECT_EQ(a.source.xyz.back(), b.source.xyz.back());
  EXPECT_EQ(a.truth, b.truth);
}

TEST(AerialTrials, LinearUnitFromTheCrs) {
  CloudMeta meta;
  EXPECT_DOUBLE_EQ(linear_unit_m(meta, 0.5), 0.5);
  meta.crs_wkt = R"(PROJCS["x",GEOGCS["y",UNIT["degree",0.0174532925199433]],UNIT["foot",0.3048]])";
  EXPECT_DOUBLE_EQ(linear_unit_m(meta, 1.0), 0.3048);
  meta.crs_wkt.clear();
  meta.crs_geokeys = "GTModelTypeGeoKey=1; ProjLinearUnitsGeoKey=9003";
  EXPECT_DOUBLE_EQ(linear_unit_m(meta, 1.0), kUsSurveyFootM);
}

TEST(AerialCli, AlignAerialPrintsTheSimilarity) {
  const Trial trial = make_trial(synthetic_airborne(100), 1);
  test::TempDir dir;
  io::write_cloud(dir.file("uav.ply"), trial.source);
  io::write_cloud(dir.file("lidar.pcd"), trial.target);
  const test::CommandResult run = test::run_cli("align-aerial " + dir.file("uav.ply") + " " +
                                                dir.file("lidar.pcd") + " --json");
  ASSERT_EQ(run.exit_code, 0) << run.err;
  const auto j = nlohmann::json::parse(run.out);
  for (const char* key :
       {"scale", "transform", "rotation", "translation", "matches", "ms", "converged", "reason"})
    EXPECT_TRUE(j.contains(key)) << key;
  EXPECT_TRUE(j["converged"].get<bool>());
  EXPECT_EQ(j["transform"].size(), 16u);
  EXPECT_EQ(j["rotation"].size(), 9u);
  EXPECT_EQ(j["translation"].size(), 3u);
  EXPECT_NEAR(j["scale"].get<double>(), trial.truth_scale, 0.003 * trial.truth_scale);
  Eigen::Matrix4d t;
  for (int k = 0; k < 16; ++k)
    t(k / 4, k % 4) = j["transform"][static_cast<std::size_t>(k)].get<double>();
  EXPECT_LT(trial_errors(trial, t).translation_m, 0.2);
}

TEST(AerialCli, AlignAerialFailsWithExitOneAndAReason) {
  const Trial trial = make_trial(synthetic_airborne(100), 1);
  PointCloud tiny;
  for (std::size_t i = 0; i < 10; ++i) tiny.push_back_from(trial.source, i);
  test::TempDir dir;
  io::write_cloud(dir.file("uav.ply"), tiny);
  io::write_cloud(dir.file("lidar.ply"), trial.target);
  const test::CommandResult run = test::run_cli("align-aerial " + dir.file("uav.ply") + " " +
                                                dir.file("lidar.ply") + " --json");
  EXPECT_EQ(run.exit_code, 1);
  const auto j = nlohmann::json::parse(run.out);
  EXPECT_FALSE(j["converged"].get<bool>());
  EXPECT_FALSE(j["reason"].get<std::string>().empty());
  EXPECT_NE(run.err.find("not converged"), std::string::npos) << run.err;
  // An empty cloud file: exit 1 and a reason, not a crash.
  io::write_cloud(dir.file("empty.ply"), PointCloud{});
  const test::CommandResult empty = test::run_cli("align-aerial " + dir.file("empty.ply") + " " +
                                                  dir.file("lidar.ply") + " --json");
  EXPECT_EQ(empty.exit_code, 1) << empty.err;
  if (empty.out.find('{') != std::string::npos) {
    const auto e = nlohmann::json::parse(empty.out);
    EXPECT_FALSE(e["converged"].get<bool>());
    EXPECT_NE(e["reason"].get<std::string>().find("0 valid points"), std::string::npos);
  } else {
    EXPECT_FALSE(empty.err.empty());  // refused at reading, with the file named
  }
  EXPECT_EQ(test::run_cli("align-aerial " + dir.file("uav.ply")).exit_code, 2);
  EXPECT_EQ(test::run_cli("align-aerial " + dir.file("missing.ply") + " " + dir.file("lidar.ply"))
                .exit_code,
            1);
}

}  // namespace
}  // namespace waymark::aerial
