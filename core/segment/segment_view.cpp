#include "segment/segment_view.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <vector>

namespace waymark::segment {

std::array<std::uint8_t, 3> label_colour(Label label) {
  switch (label) {
    case Label::kGround:
      return {150, 150, 150};
    case Label::kWater:
      return {40, 110, 230};
    case Label::kWall:
      return {240, 150, 40};
    case Label::kOverhead:
      return {235, 40, 40};
    case Label::kVegetation:
      return {60, 200, 70};
    case Label::kNoise:
      return {230, 60, 230};
    case Label::kObject:
      return {120, 210, 240};
    case Label::kUnlabelled:
      break;
  }
  return {70, 70, 70};
}

RgbImage render_labels_top_view(const PointCloud& cloud, const SegmentResult& result,
                                double half_extent_m, int size_px) {
  RgbImage image(size_px, size_px, 12, 12, 20);
  if (cloud.empty() || half_extent_m <= 0 || result.labels.size() != cloud.size()) return image;
  std::vector<std::size_t> order(cloud.size());
  std::iota(order.begin(), order.end(), 0);
  // Higher points are drawn last, as seen from above.
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    return cloud.xyz[a].z() < cloud.xyz[b].z();
  });
  // The 2nd and 98th percentile heights: a stray return does not flatten the shading.
  const auto z_lo = static_cast<double>(cloud.xyz[order[order.size() / 50]].z());
  const auto z_top =
      static_cast<double>(cloud.xyz[order[order.size() - 1 - order.size() / 50]].z());
  const double z_hi = std::max(z_top, z_lo + 1.0);
  const double scale = size_px / (2.0 * half_extent_m);
  for (const std::size_t i : order) {
    const Vec3d p = cloud.position(i) - cloud.origin;
    const int col = static_cast<int>(std::floor((half_extent_m - p.y()) * scale));
    const int row = static_cast<int>(std::floor((half_extent_m - p.x()) * scale));
    if (!image.contains(col, row)) continue;
    const std::array<std::uint8_t, 3> c = label_colour(result.labels[i]);
    const double height = (static_cast<double>(cloud.xyz[i].z()) - z_lo) / (z_hi - z_lo);
    const double shade = 0.55 + 0.45 * std::clamp(height, 0.0, 1.0);
    image.set(col, row, static_cast<std::uint8_t>(c[0] * shade),
              static_cast<std::uint8_t>(c[1] * shade), static_cast<std::uint8_t>(c[2] * shade));
  }
  const int m = size_px / 2;
  for (int d = -4; d <= 4; ++d) {
    image.set(m + d, m, 255, 255, 255);
    image.set(m, m + d, 255, 255, 255);
  }
  return image;
}

}  // namespace waymark::segment
