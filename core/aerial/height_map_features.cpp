#include "aerial/height_map_features.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>

namespace waymark::aerial {

Eigen::Vector3d HeightMapFeatures::position(std::size_t i) const {
  // Keypoints are in pixel coordinates (cell centres at integers).
  const Eigen::Vector2d c(keypoints[i].x + 0.5, keypoints[i].y + 0.5);
  double z = 0.0;
  map.sample(c, z);
  const Eigen::Vector2d xy = map.to_xy(c);
  return {xy.x(), xy.y(), z};
}

namespace {

double shorter_side(const std::vector<Eigen::Vector3d>& points) {
  if (points.empty()) return 0.0;
  Eigen::Vector2d lo = points.front().head<2>(), hi = lo;
  for (const auto& p : points) {
    lo = lo.cwiseMin(p.head<2>());
    hi = hi.cwiseMax(p.head<2>());
  }
  return (hi - lo).minCoeff();
}

}  // namespace

HeightMapFeatures build_surface(const std::vector<Eigen::Vector3d>& points,
                                const FeatureOptions& options) {
  HeightMapFeatures f;
  f.spacing = point_spacing(points);
  f.descriptors.size = descriptor_size(options.descriptor);
  if (!(f.spacing > 0.0)) return f;
  RasterOptions ro;
  ro.cell = options.cell_spacings * f.spacing;
  // A sparse cloud over a small area still needs enough cells for blobs at
  // several scales: the cell then drops below the spacing and the raster
  // interpolates between the points.
  const double side = shorter_side(points);
  if (side > 0.0) ro.cell = std::min(ro.cell, side / options.min_raster_cells);
  const double spacing_cells = f.spacing / ro.cell;
  ro.fill_radius = std::max(options.fill_radius, static_cast<int>(std::ceil(2.0 * spacing_cells)));
  f.map = rasterize(points, ro);

  ScaleSpaceOptions so;
  // Nothing finer than the point spacing is real.
  so.sigma0 = std::max(1.0, 0.7 * spacing_cells);
  so.max_sigma = std::max(so.max_sigma, 8.0 * so.sigma0);
  f.space = build_scale_space(f.map, so);
  f.space.noise = point_noise(points);
  return f;
}

HeightMapFeatures extract_features(const std::vector<Eigen::Vector3d>& points,
                                   const FeatureOptions& options) {
  HeightMapFeatures f = build_surface(points, options);
  if (f.space.levels() == 0) return f;
  const std::vector<Keypoint> detected = detect_keypoints(f.space, options.keypoints);
  f.detected = detected.size();
  for (const Keypoint& kp : detected) {
    if (!describe(f.space, kp, options.descriptor, f.descriptors.values)) continue;
    f.keypoints.push_back(kp);
    f.descriptors.polarity.push_back(kp.polarity);
  }
  return f;
}

double surface_correlation(const HeightMapFeatures& source, const HeightMapFeatures& target,
                           const Similarity& model, std::size_t& overlap) {
  overlap = 0;
  if (source.space.levels() == 0 || target.space.levels() == 0 || !(model.scale > 0.0)) return 0.0;
  // Common smoothing in target units.
  const double smoothing = 2.0 * std::max(target.spacing, model.scale * source.spacing);
  const int ls = source.space.level_for(smoothing / (model.scale * source.map.cell));
  const int lt = target.space.level_for(smoothing / target.map.cell);
  // About 20000 samples whatever the raster size.
  const double cells = static_cast<double>(source.map.width) * source.map.height;
  const int stride = std::max(1, static_cast<int>(std::sqrt(cells / 20000.0)));
  Eigen::Matrix<double, 5, 5> m = Eigen::Matrix<double, 5, 5>::Zero();
  for (int y = 0; y < source.map.height; y += stride) {
    for (int x = 0; x < source.map.width; x += stride) {
      float zs, ws;
      source.space.sample(ls, x, y, zs, ws);
      if (ws < 0.9f) continue;
      const Eigen::Vector2d xy = source.map.to_xy(Eigen::Vector2d(x + 0.5, y + 0.5));
      const Eigen::Vector3d q = model.apply(Eigen::Vector3d(xy.x(), xy.y(), double{zs}));
      const Eigen::Vector2d c = target.map.to_cell(q.head<2>()) - Eigen::Vector2d(0.5, 0.5);
      float zt, wt;
      target.space.sample(lt, c.x(), c.y(), zt, wt);
      if (wt < 0.9f) continue;
      Eigen::Matrix<double, 5, 1> v;
      v << 1.0, q.x(), q.y(), q.z(), static_cast<double>(zt);
      m += v * v.transpose();
      ++overlap;
    }
  }
  if (overlap < 20) return 0.0;
  // Partial correlation of the two heights given the plane terms (1, x, y).
  const Eigen::Matrix3d xx = m.topLeftCorner<3, 3>();
  const Eigen::Matrix<double, 3, 2> xz = m.topRightCorner<3, 2>();
  const Eigen::Matrix2d resid = m.bottomRightCorner<2, 2>() - xz.transpose() * xx.ldlt().solve(xz);
  if (!(resid(0, 0) > 0.0) || !(resid(1, 1) > 0.0)) return 0.0;
  return resid(0, 1) / std::sqrt(resid(0, 0) * resid(1, 1));
}

}  // namespace waymark::aerial
