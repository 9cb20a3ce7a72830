#include "aerial/tin_refine.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <cmath>

#include "aerial/gauss_newton.hpp"
#include "aerial/height_map.hpp"

namespace waymark::aerial {

namespace {

using gauss_newton::Residual;

bool usable(const Tin& tin, int t, const TinRefineOptions& options) {
  if (t < 0) return false;
  return !options.planar_only || tin.triangle(static_cast<std::size_t>(t)).planar;
}

// The residual of q against the plane (n, c), both in target coordinates;
// `surface_moves`: the plane moves with the model (the source's TIN), so the
// derivative is that of moving q the other way.
Residual plane_residual(const Eigen::Vector3d& q, const Eigen::Vector3d& n,
                        const Eigen::Vector3d& c, bool vertical, bool surface_moves) {
  Residual r;
  r.moved = q;
  const double along = vertical ? 1.0 / n.z() : 1.0;
  r.value = n.dot(q - c) * along;
  r.gradient = (surface_moves ? -along : along) * n;
  return r;
}

std::vector<Residual> residuals(const std::vector<Eigen::Vector3d>& source, const Tin& source_tin,
                                const std::vector<Eigen::Vector3d>& target, const Tin& target_tin,
                                const Similarity& model, const TinRefineOptions& options) {
  std::vector<Residual> out;
  out.reserve(source.size() + (options.symmetric ? target.size() : 0));
  for (const auto& p : source) {
    const Eigen::Vector3d q = model.apply(p);
    const int t = target_tin.locate(q.head<2>());
    if (!usable(target_tin, t, options)) continue;
    const Tin::Triangle& tri = target_tin.triangle(static_cast<std::size_t>(t));
    out.push_back(plane_residual(q, tri.normal, tri.centroid, options.vertical, false));
  }
  if (!options.symmetric) return out;
  const Similarity inverse = model.inverse();
  for (const auto& q : target) {
    const Eigen::Vector3d in_source = inverse.apply(q);
    const int t = source_tin.locate(in_source.head<2>());
    if (!usable(source_tin, t, options)) continue;
    const Tin::Triangle& tri = source_tin.triangle(static_cast<std::size_t>(t));
    const Eigen::Vector3d n = model.rotation * tri.normal;
    out.push_back(plane_residual(q, n, model.apply(tri.centroid), options.vertical, true));
  }
  return out;
}

TinOptions tin_options(const std::vector<Eigen::Vector3d>& points, const TinRefineOptions& options,
                       double units_per_target_unit) {
  TinOptions to;
  to.max_edge = options.max_edge_spacings * point_spacing(points);
  to.planar_tolerance = options.planar_tolerance * units_per_target_unit;
  to.max_slope_deg = options.max_slope_deg;
  return to;
}

double horizontal_sigma(const std::vector<Residual>& rs, const gauss_newton::Frame& frame,
                        double width, const gauss_newton::NormalEquations& ne) {
  double weighted_sq = 0.0;
  double weight = 0.0;
  for (const auto& r : rs) {
    const double u = r.value / width;
    const double w = 1.0 / ((1.0 + u * u) * (1.0 + u * u));
    weighted_sq += w * r.value * r.value;
    weight += w;
  }
  (void)frame;
  const double variance = weighted_sq / std::max(weight - 7.0, 1.0);
  const gauss_newton::Mat7 cov = variance * ne.H.inverse();
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(cov.block<2, 2>(3, 3));
  return std::sqrt(std::max(eig.eigenvalues()(1), 0.0));
}

const char* parameter_name(int k) {
  static const char* names[7] = {"roll", "pitch", "yaw", "x", "y", "z", "scale"};
  return names[k];
}

}  // namespace

TinRefineResult refine_on_tins(const std::vector<Eigen::Vector3d>& source,
                               const std::vector<Eigen::Vector3d>& target,
                               const Similarity& initial, const TinRefineOptions& options) {
  namespace gn = gauss_newton;
  TinRefineResult result;
  result.model = initial;
  if (source.size() < 3 || target.size() < 3 || !(initial.scale > 0.0)) return result;
  const Tin source_tin(source, tin_options(source, options, 1.0 / initial.scale));
  const Tin target_tin(target, tin_options(target, options, 1.0));
  result.source_planar = source_tin.planar();
  result.target_planar = target_tin.planar();
  const double spacing = std::max(point_spacing(target), 1e-9);
  const double floor_width = 1e-6 * spacing;
  Similarity model = initial;
  std::vector<Residual> rs;
  for (int it = 0; it < options.max_iterations; ++it) {
    result.iterations = it + 1;
    rs = residuals(source, source_tin, target, target_tin, model, options);
    result.residuals = rs.size();
    if (rs.size() < options.min_residuals) return result;
    const gn::Frame frame = gn::frame_of(rs);
    const double width = gn::robust_width(rs, floor_width);
    const gn::Vec7 step = gn::solve(gn::accumulate(rs, frame, width));
    if (!step.allFinite()) return result;
    model = gn::apply_update(model, step, frame);
    if (step.norm() < 1e-5 * spacing) break;
  }
  rs = residuals(source, source_tin, target, target_tin, model, options);
  result.residuals = rs.size();
  if (rs.size() < options.min_residuals) return result;
  const double width = gn::robust_width(rs, floor_width);
  double sum_sq = 0.0;
  std::size_t fitted = 0;
  for (const auto& r : rs)
    if (std::abs(r.value) < 3.0 * width) {
      sum_sq += r.value * r.value;
      ++fitted;
    }
  result.rms = fitted ? std::sqrt(sum_sq / static_cast<double>(fitted)) : 0.0;
  const gn::NormalEquations ne = gn::accumulate(rs, gn::frame_of(rs), width);
  const Eigen::SelfAdjointEigenSolver<gn::Mat7> eig(ne.H / std::max(ne.weight, 1e-12));
  result.observability = eig.eigenvalues()(0);
  result.horizontal_sigma = horizontal_sigma(rs, gn::frame_of(rs), width, ne);
  int dominant = 0;
  eig.eigenvectors().col(0).cwiseAbs().maxCoeff(&dominant);
  result.weakest = parameter_name(dominant);
  result.model = model;
  result.ok = true;
  return result;
}

}  // namespace waymark::aerial
