// Cloud-to-cloud distance (core/eval/cloud_distance) and `waymark compare`.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "cloud/io.hpp"
#include "common/error.hpp"
#include "eval/cloud_distance.hpp"
#include "sim/simulator.hpp"
#include "test_support.hpp"

namespace waymark::eval {
namespace {

PointCloud plane_grid(double z, double spacing, int n) {
  PointCloud c;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j)
      c.xyz.emplace_back(static_cast<float>(i * spacing), static_cast<float>(j * spacing),
                         static_cast<float>(z));
  return c;
}

PointCloud moved(const PointCloud& cloud, const Eigen::Isometry3d& t) {
  PointCloud out = cloud;
  for (std::size_t i = 0; i < out.size(); ++i) out.xyz[i] = (t * cloud.position(i)).cast<float>();
  out.origin.setZero();
  return out;
}

TEST(CompareClouds, DistancesOfAShiftedPlaneAndTheirStatistics) {
  const PointCloud reference = plane_grid(0.0, 0.02, 200);
  PointCloud cloud = plane_grid(0.1, 0.02, 100);
  // Ten points far off the plane: they show in max and p95 but not the median.
  for (int k = 0; k < 10; ++k) cloud.xyz.emplace_back(1.0f, 1.0f, 2.0f + k);
  const CloudDistanceResult r = cloud_distance(reference, cloud);
  EXPECT_EQ(r.points, cloud.size());
  EXPECT_NEAR(r.median_m, 0.1, 1e-4);
  EXPECT_NEAR(r.p95_m, 0.1, 1e-4);
  EXPECT_NEAR(r.max_m, 11.0, 1e-3);
  EXPECT_GT(r.mean_m, 0.1);
  EXPECT_GT(r.std_m, 0.1);
  ASSERT_EQ(r.histogram_counts.size(), 20u);
  ASSERT_EQ(r.histogram_edges.size(), 21u);
  std::size_t total = 0;
  for (auto c : r.histogram_counts) total += c;
  EXPECT_EQ(total, r.points);
  // --max-distance leaves the far points out.
  CloudDistanceOptions o;
  o.max_distance_m = 0.5;
  const CloudDistanceResult cut = cloud_distance(reference, cloud, o);
  EXPECT_EQ(cut.outside, 10u);
  EXPECT_EQ(cut.points, cloud.size() - 10);
  EXPECT_NEAR(cut.max_m, 0.1, 1e-4);
  EXPECT_NEAR(cut.histogram_edges.back(), 0.5, 1e-12);
  EXPECT_THROW(cloud_distance(PointCloud{}, cloud), InputError);
  o.max_distance_m = -1.0;
  EXPECT_THROW(cloud_distance(reference, cloud, o), InputError);
}

TEST(CompareClouds, AlignFindsTheRigidMotionOfAScan) {
  sim::SimConfig config;
  config.sensor = "vlp16";
  config.length_m = 100.0;
  config.seed = 3;
  config.threads = 1;
  sim::Simulation sim(config);
  const PointCloud reference = sim.frame(0).cloud;
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  t.linear() = Eigen::AngleAxisd(0.03, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  t.translation() = Eigen::Vector3d(0.3, -0.2, 0.05);
  const PointCloud cloud = moved(reference, t);
  const CloudDistanceResult raw = cloud_distance(reference, cloud);
  CloudDistanceOptions o;
  o.align = true;
  const CloudDistanceResult aligned = cloud_distance(reference, cloud, o);
  ASSERT_TRUE(aligned.align_converged) << aligned.align_reason;
  EXPECT_GT(raw.median_m, 0.1);
  EXPECT_LT(aligned.median_m, 0.02);
  const Eigen::Matrix4d err = aligned.transform * t.matrix();
  EXPECT_LT((err.topRightCorner<3, 1>().norm()), 0.03);

  test::TempDir dir;
  io::write_cloud(dir.file("ref.pcd"), reference);
  io::write_cloud(dir.file("cloud.pcd"), cloud);
  const auto cli =
      test::run_cli("compare '" + dir.file("ref.pcd") + "' '" + dir.file("cloud.pcd") +
                    "' --align --max-distance 2 --plot '" + dir.file("c.png") + "' --json");
  ASSERT_EQ(cli.exit_code, 0) << cli.err;
  const auto j = nlohmann::json::parse(cli.out);
  for (const char* key :
       {"points", "mean_m", "std_m", "median_m", "p95_m", "max_m", "histogram", "transform"}) {
    EXPECT_TRUE(j.contains(key)) << key;
  }
  EXPECT_EQ(j["transform"].size(), 16u);
  EXPECT_LT(j["median_m"].get<double>(), 0.02);
  EXPECT_EQ(j["histogram"]["counts"].size(), 20u);
  ASSERT_TRUE(std::filesystem::exists(dir.file("c.png")));
  std::ifstream png(dir.file("c.png"), std::ios::binary);
  char magic[4] = {};
  png.read(magic, 4);
  EXPECT_EQ(std::string(magic + 1, 3), "PNG");
  // Bad usage: exit 2; a missing file: exit 1.
  EXPECT_EQ(test::run_cli("compare '" + dir.file("ref.pcd") + "'").exit_code, 2);
  EXPECT_EQ(test::run_cli("compare '" + dir.file("ref.pcd") + "' '" + dir.file("nope.pcd") + "'")
                .exit_code,
            1);
  EXPECT_EQ(test::run_cli("compare '" + dir.file("ref.pcd") + "' '" + dir.file("cloud.pcd") +
                          "' --max-distance -3")
                .exit_code,
            2);
}

}  // namespace
}  // namespace waymark::eval
