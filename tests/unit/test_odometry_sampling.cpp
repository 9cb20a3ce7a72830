// Voxel downsampling must keep exactly the first point of every voxel, in
// input order, whatever shortcuts it takes for sweep-ordered scans.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <random>
#include <tuple>
#include <vector>

#include "odometry/voxel_hash.hpp"

namespace waymark::odometry {
namespace {

// The plain definition: first point per voxel, by a std::map.
std::vector<std::uint32_t> first_per_voxel(const std::vector<Eigen::Vector3f>& points,
                                           const std::vector<std::uint32_t>& candidates,
                                           float voxel) {
  std::map<std::tuple<int, int, int>, std::uint32_t> seen;
  std::vector<std::uint32_t> kept;
  for (const std::uint32_t i : candidates) {
    const auto cell = voxel_coords(points[i], 1.0f / voxel);
    if (!cell) continue;
    if (seen.emplace(std::make_tuple(cell->x(), cell->y(), cell->z()), i).second) {
      kept.push_back(i);
    }
  }
  return kept;
}

TEST(OdometrySampling, SweepOrderedRunsKeepTheFirstPointOfEachVoxel) {
  // Rings swept in azimuth order (runs of points share voxels), then the
  // same voxels visited again later (a second ring over the same cells),
  // and a few NaN points in between.
  std::vector<Eigen::Vector3f> points;
  for (int ring = 0; ring < 6; ++ring) {
    for (int k = 0; k < 2000; ++k) {
      const float a = 6.2831853f * static_cast<float>(k) / 2000.0f;
      const float r = 10.0f + 0.3f * static_cast<float>(ring % 3);
      points.emplace_back(r * std::cos(a), r * std::sin(a),
                          -1.5f + 0.05f * static_cast<float>(ring));
      if (k % 500 == 7) points.emplace_back(Eigen::Vector3f::Constant(std::nanf("")));
    }
  }
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(-20.0f, 20.0f);
  for (int k = 0; k < 3000; ++k) points.emplace_back(u(rng), u(rng), 0.1f * u(rng));

  std::vector<std::uint32_t> all(points.size());
  for (std::uint32_t i = 0; i < all.size(); ++i) all[i] = i;
  VoxelIndexTable table;
  for (const float voxel : {0.25f, 0.5f, 1.5f}) {
    const auto expected = first_per_voxel(points, all, voxel);
    EXPECT_EQ(voxel_downsample(points, all, voxel, table), expected) << "voxel " << voxel;
    // A subset in a different order, through the same (reused) table.
    std::vector<std::uint32_t> shuffled(all.begin(), all.begin() + 5000);
    std::shuffle(shuffled.begin(), shuffled.end(), rng);
    EXPECT_EQ(voxel_downsample(points, shuffled, voxel, table),
              first_per_voxel(points, shuffled, voxel))
        << "voxel " << voxel;
  }
}

TEST(OdometrySampling, KeepsMorePointsThanTheInitialTableSize) {
  // Every point in its own voxel: the table must grow far past its first size.
  std::vector<Eigen::Vector3f> points;
  for (int x = 0; x < 60; ++x) {
    for (int y = 0; y < 60; ++y)
      points.emplace_back(static_cast<float>(x), static_cast<float>(y), 0.0f);
  }
  std::vector<std::uint32_t> all(points.size());
  for (std::uint32_t i = 0; i < all.size(); ++i) all[i] = i;
  VoxelIndexTable table;
  EXPECT_EQ(voxel_downsample(points, all, 0.5f, table).size(), points.size());
}

}  // namespace
}  // namespace waymark::odometry
