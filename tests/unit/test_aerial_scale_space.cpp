// Height-map scale space (core/aerial/keypoints): smoothing an unevenly
// thinned cloud must not move its edges towards the denser side.
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <random>

#include "aerial/height_map.hpp"
#include "aerial/keypoints.hpp"

namespace waymark::aerial {
namespace {

constexpr double kSpacing = 10.0;  // metres between grid points before thinning
// A 10 m step (a long building's edge): grid columns beyond x = 300 are
// high, and with the points jittered by up to half a spacing the edge lies
// at 305.
constexpr double kStepX = 305.0;

// A 600 m square sampled every 10 m, z = 10 beyond the step, with every
// point kept on the low side and only one in three on the high side.
std::vector<Eigen::Vector3d> thinned_step(unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<Eigen::Vector3d> points;
  for (double y = 0.0; y <= 600.0; y += kSpacing)
    for (double x = 0.0; x <= 600.0; x += kSpacing) {
      const bool high = x > 300.0;
      if (high && u(rng) > 0.33) continue;
      const double jx = (u(rng) - 0.5) * kSpacing, jy = (u(rng) - 0.5) * kSpacing;
      points.emplace_back(x + jx, y + jy, high ? 10.0 : 0.0);
    }
  return points;
}

// Where the smoothed heights along the middle rows cross half the step, in
// metres, averaged over those rows.
double smoothed_edge(const std::vector<Eigen::Vector3d>& points, bool filled_as_data) {
  RasterOptions ro;
  ro.cell = 2.5;
  ro.fill_radius = 12;  // the thinned side's spacing, about 17 m, twice over
  const HeightMap map = rasterize(points, ro);
  ScaleSpaceOptions so;
  so.sigma0 = 4.0;
  so.max_sigma = 20.0;  // 50 m: a few point spacings, as the refinement smooths
  so.filled_as_data = filled_as_data;
  const ScaleSpace space = build_scale_space(map, so);
  const int level = space.level_for(16.0);
  double sum = 0.0;
  int rows = 0;
  for (int y = map.height / 3; y < 2 * map.height / 3; ++y) {
    for (int x = 1; x < map.width; ++x) {
      float a, b, wa, wb;
      space.sample(level, x - 1, y, a, wa);
      space.sample(level, x, y, b, wb);
      if (a < 5.0f && b >= 5.0f) {
        const double t = (5.0 - double{a}) / static_cast<double>(b - a);
        sum += map.to_xy(Eigen::Vector2d(x - 1 + t + 0.5, y + 0.5)).x();
        ++rows;
        break;
      }
    }
  }
  return rows ? sum / rows : -1.0;
}

TEST(AerialScaleSpace, UnevenThinningDoesNotMoveSmoothedEdges) {
  for (unsigned seed : {1u, 2u, 3u}) {
    const std::vector<Eigen::Vector3d> points = thinned_step(seed);
    const double filled = smoothed_edge(points, true) - kStepX;
    const double observed_only = smoothed_edge(points, false) - kStepX;
    std::cout << "seed " << seed << ": smoothed edge moved " << filled << " m (observed cells only "
              << observed_only << " m)\n";
    // Smoothing the observed cells alone weights by density and pulls the
    // edge far into the high, sparse side; with the filled cells weighted
    // alike only the hole filling's own lean remains (its inverse-distance
    // weights still favour the denser side near the edge).
    EXPECT_GT(observed_only, 1.5 * kSpacing) << seed;
    EXPECT_LT(std::abs(filled), 0.5 * observed_only) << seed;
  }
}

}  // namespace
}  // namespace waymark::aerial
