#include "aerial/refine.hpp"

#include "aerial/gauss_newton.hpp"
#include "common/point_fit.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>

namespace waymark::aerial {

SurfaceIndex::SurfaceIndex(const std::vector<Eigen::Vector3d>& points, int plane_neighbours,
                           double max_curvature)
    : points_(points),
      plane_neighbours_(std::clamp(plane_neighbours, 5, KdTree::kMaxK)),
      max_curvature_(max_curvature),
      tree_(points),
      planes_(points.size()) {}

int SurfaceIndex::nearest(const Eigen::Vector3d& q, double max_distance,
                          double* distance_sq) const {
  return tree_.nearest(q, max_distance, distance_sq);
}

bool SurfaceIndex::plane(std::size_t i, Eigen::Vector3d& centroid, Eigen::Vector3d& normal) const {
  Plane& p = planes_[i];
  if (p.state == 0) {
    p.state = 2;
    int index[KdTree::kMaxK];
    double dist[KdTree::kMaxK];
    const int found = tree_.knn(points_[i], plane_neighbours_, index, dist);
    if (found >= 5) {
      Eigen::Vector3d mean;
      const PrincipalAxes<double> axes =
          principal_axes(neighbour_covariance(points_, index, found, &mean));
      // Planar: thin across, and spread in two directions (not a line).
      if (axes.planar(max_curvature_, 0.05)) {
        p.state = 1;
        p.centroid = mean.cast<float>();
        p.normal = axes.normal().normalized().cast<float>();
      }
    }
  }
  if (p.state != 1) return false;
  centroid = p.centroid.cast<double>();
  normal = p.normal.cast<double>();
  return true;
}

bool SurfaceIndex::surface(const Eigen::Vector3d& q, double max_distance, int blend, double width,
                           Eigen::Vector3d& normal, double& residual) const {
  int index[KdTree::kMaxK];
  double dist[KdTree::kMaxK];
  const int found = tree_.knn(q, std::clamp(blend, 1, KdTree::kMaxK), index, dist);
  const double max_sq = max_distance * max_distance;
  const double inv_width_sq = width > 0.0 ? 1.0 / (width * width) : 0.0;
  Eigen::Vector3d normal_sum = Eigen::Vector3d::Zero();
  double residual_sum = 0.0, weight_sum = 0.0;
  Eigen::Vector3d reference = Eigen::Vector3d::Zero();
  for (int k = 0; k < found; ++k) {
    if (dist[k] > max_sq) break;
    Eigen::Vector3d centroid, n;
    if (!plane(static_cast<std::size_t>(index[k]), centroid, n)) continue;
    if (weight_sum == 0.0) reference = n;
    if (n.dot(reference) < 0.0) n = -n;
    // Gaussian weights make the blended surface move smoothly with q, so
    // the objective does not jump when the nearest point changes.
    const double w = std::exp(-0.5 * dist[k] * inv_width_sq);
    normal_sum += w * n;
    residual_sum += w * n.dot(q - centroid);
    weight_sum += w;
  }
  if (!(weight_sum > 1e-12) || normal_sum.norm() < 1e-9) return false;
  normal = normal_sum.normalized();
  residual = residual_sum / weight_sum;
  return true;
}

namespace {

using gauss_newton::Residual;

std::vector<Eigen::Vector3d> sample_points(const std::vector<Eigen::Vector3d>& source,
                                           std::size_t max_points, std::uint64_t seed) {
  if (source.size() <= max_points) return source;
  std::vector<std::size_t> order(source.size());
  std::iota(order.begin(), order.end(), 0);
  std::mt19937_64 rng(seed);
  // Partial Fisher-Yates: the first max_points entries become a uniform sample.
  for (std::size_t k = 0; k < max_points; ++k) {
    const std::size_t j = k + static_cast<std::size_t>(rng() % (order.size() - k));
    std::swap(order[k], order[j]);
  }
  std::vector<Eigen::Vector3d> out(max_points);
  for (std::size_t k = 0; k < max_points; ++k) out[k] = source[order[k]];
  return out;
}

std::vector<Residual> correspond(const std::vector<Eigen::Vector3d>& points,
                                 const SurfaceIndex& target, const Similarity& model,
                                 double max_distance, const RefineOptions& options) {
  std::vector<Residual> out;
  out.reserve(points.size());
  for (const auto& p : points) {
    Residual r;
    r.moved = model.apply(p);
    if (target.surface(r.moved, max_distance, options.blend_neighbours, options.blend_width,
                       r.gradient, r.value))
      out.push_back(r);
  }
  return out;
}

const char* parameter_name(int k) {
  static const char* names[7] = {"roll", "pitch", "yaw", "x", "y", "z", "scale"};
  return names[k];
}

}  // namespace

RefineResult refine_similarity(const std::vector<Eigen::Vector3d>& source,
                               const SurfaceIndex& target, const Similarity& initial,
                               const RefineOptions& options) {
  namespace gn = gauss_newton;
  RefineResult result;
  result.model = initial;
  const std::vector<Eigen::Vector3d> points =
      sample_points(source, options.max_source_points, options.seed);
  double distance = options.start_distance;
  const double floor_width = 1e-6 * std::max(options.end_distance, 1e-9);
  Similarity model = initial;
  int stage_iterations = 0;
  gn::Vec7 previous = gn::Vec7::Zero();
  double gain = 1.0;
  for (int it = 0; it < options.max_iterations; ++it) {
    result.iterations = it + 1;
    const std::vector<Residual> rs = correspond(points, target, model, distance, options);
    if (rs.size() < options.min_correspondences) {
      result.degenerate = true;
      result.correspondences = rs.size();
      return result;
    }
    const gn::Frame frame = gn::frame_of(rs);
    const double width = std::min(gn::robust_width(rs, floor_width), distance);
    const gn::Vec7 step = gn::solve(gn::accumulate(rs, frame, width));
    if (!step.allFinite()) {
      result.degenerate = true;
      return result;
    }
    const double turn = step.dot(previous) / std::max(step.norm() * previous.norm(), 1e-300);
    gain = turn > 0.9 ? std::min(2.0 * gain, options.max_gain) : 1.0;
    previous = step;
    model = gn::apply_update(model, gain * step, frame);

    ++stage_iterations;
    const bool settled = step.norm() < 1e-4 * options.end_distance;
    if (settled && distance <= options.end_distance) {
      result.converged = true;
      break;
    }
    // Wider stages only need to bring the model into reach of the next one.
    if (distance > options.end_distance && (settled || stage_iterations >= 8)) {
      distance = std::max(options.end_distance, 0.5 * distance);
      stage_iterations = 0;
    }
  }

  // Final statistics at the settled model.
  const std::vector<Residual> rs = correspond(points, target, model, options.end_distance, options);
  result.model = model;
  result.correspondences = rs.size();
  if (rs.size() < options.min_correspondences) {
    result.degenerate = true;
    return result;
  }
  const gn::Frame frame = gn::frame_of(rs);
  const double width = gn::robust_width(rs, floor_width);
  result.residual_scale = width;
  std::size_t fitted = 0;
  double sum_sq = 0.0;
  for (const auto& r : rs)
    if (std::abs(r.value) < 3.0 * width) {
      ++fitted;
      sum_sq += r.value * r.value;
    }
  result.rms = fitted ? std::sqrt(sum_sq / static_cast<double>(fitted)) : 0.0;
  result.fitness = static_cast<double>(fitted) / static_cast<double>(points.size());
  const gn::NormalEquations ne = gn::accumulate(rs, frame, width);
  const Eigen::SelfAdjointEigenSolver<gn::Mat7> eig(ne.H / std::max(ne.weight, 1e-12));
  result.observability = eig.eigenvalues()(0);
  int dominant = 0;
  eig.eigenvectors().col(0).cwiseAbs().maxCoeff(&dominant);
  result.weakest = parameter_name(dominant);
  return result;
}

}  // namespace waymark::aerial
