#include "aerial/surface_refine.hpp"

#include <algorithm>
#include <cmath>

#include "aerial/gauss_newton.hpp"

namespace waymark::aerial {

namespace {

using gauss_newton::Residual;

// One smoothing stage: the levels of both scale spaces that match it.
struct Stage {
  int source_level = 0;
  int target_level = 0;
};

Stage stage_for(const HeightMapFeatures& source, const HeightMapFeatures& target, double scale,
                double smoothing) {
  return {source.space.level_for(smoothing / (scale * source.map.cell)),
          target.space.level_for(smoothing / target.map.cell)};
}

// Height of the target surface and its gradient (target units) at xy.
bool target_surface(const HeightMapFeatures& target, int level, const Eigen::Vector2d& xy,
                    double& z, Eigen::Vector2d& gradient) {
  const Eigen::Vector2d c = target.map.to_cell(xy) - Eigen::Vector2d(0.5, 0.5);
  float v, w, xm, xp, ym, yp, w1, w2, w3, w4;
  target.space.sample(level, c.x(), c.y(), v, w);
  target.space.sample(level, c.x() - 1.0, c.y(), xm, w1);
  target.space.sample(level, c.x() + 1.0, c.y(), xp, w2);
  target.space.sample(level, c.x(), c.y() - 1.0, ym, w3);
  target.space.sample(level, c.x(), c.y() + 1.0, yp, w4);
  if (std::min({w, w1, w2, w3, w4}) < 0.9f) return false;
  z = v;
  const double inv = 0.5 / target.map.cell;
  gradient =
      Eigen::Vector2d(static_cast<double>(xp - xm) * inv, static_cast<double>(yp - ym) * inv);
  return true;
}

std::vector<Residual> residuals(const HeightMapFeatures& source, const HeightMapFeatures& target,
                                const Similarity& model, const Stage& stage, int stride) {
  std::vector<Residual> out;
  for (int y = 0; y < source.map.height; y += stride) {
    for (int x = 0; x < source.map.width; x += stride) {
      float zs, ws;
      source.space.sample(stage.source_level, x, y, zs, ws);
      if (ws < 0.9f) continue;
      const Eigen::Vector2d xy = source.map.to_xy(Eigen::Vector2d(x + 0.5, y + 0.5));
      Residual r;
      r.moved = model.apply(Eigen::Vector3d(xy.x(), xy.y(), zs));
      double zt;
      Eigen::Vector2d g;
      if (!target_surface(target, stage.target_level, r.moved.head<2>(), zt, g)) continue;
      // Residual: height above the target surface.
      r.value = r.moved.z() - zt;
      r.gradient = Eigen::Vector3d(-g.x(), -g.y(), 1.0);
      out.push_back(r);
    }
  }
  return out;
}

}  // namespace

SurfaceRefineResult refine_surfaces(const HeightMapFeatures& source,
                                    const HeightMapFeatures& target, const Similarity& initial,
                                    const SurfaceRefineOptions& options) {
  namespace gn = gauss_newton;
  SurfaceRefineResult result;
  result.model = initial;
  if (source.space.levels() == 0 || target.space.levels() == 0) return result;
  const double cells = static_cast<double>(source.map.width) * source.map.height;
  const int stride =
      std::max(1, static_cast<int>(std::sqrt(cells / static_cast<double>(options.samples))));
  Similarity model = initial;
  const double sparse = std::max(target.spacing, initial.scale * source.spacing);
  for (const double k : options.smoothing_spacings) {
    const Stage stage = stage_for(source, target, model.scale, k * sparse);
    for (int it = 0; it < options.iterations_per_stage; ++it) {
      ++result.iterations;
      const std::vector<Residual> rs = residuals(source, target, model, stage, stride);
      result.samples = rs.size();
      if (rs.size() < 50) return result;
      const gn::Frame frame = gn::frame_of(rs);
      const double width = gn::robust_width(rs, 1e-6 * sparse);
      const gn::Vec7 step = gn::solve(gn::accumulate(rs, frame, width));
      if (!step.allFinite()) return result;
      model = gn::apply_update(model, step, frame);
      result.rms = width / 2.5;
      if (step.norm() < 1e-3 * sparse) break;
    }
  }
  result.model = model;
  result.ok = true;
  return result;
}

}  // namespace waymark::aerial
