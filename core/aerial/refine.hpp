#pragma once
// Scale-aware point-to-plane refinement of a similarity on the full clouds.
//
// Airborne clouds are often gridded (points on a ~1 m lattice) and the two
// clouds sample the same surfaces at different places, so point-to-point
// ICP snaps to a lattice neighbour. Here each source point is pulled onto
// the plane fitted to the target's neighbourhood of its nearest target
// point, with the scale as a seventh unknown: Gauss-Newton in closed form
// (7x7 normal equations) with a Geman-McClure weight whose width follows
// the residuals, and a correspondence distance that shrinks as it settles.
#include <Eigen/Core>
#include <string>
#include <vector>

#include "aerial/kd_tree.hpp"
#include "aerial/similarity_ransac.hpp"

namespace waymark::aerial {

// Nearest-neighbour queries and local planes over a target cloud (points
// relative to a nearby origin). Planes are fitted on first use and cached,
// so an index is not safe to share between threads.
class SurfaceIndex {
 public:
  // A neighbourhood is planar when its smallest eigenvalue is below
  // max_curvature of their sum: strict, because only true planes (roofs,
  // ground, slopes) locate a cloud without bias; edges and vegetation fitted
  // with a plane pull it sideways.
  explicit SurfaceIndex(const std::vector<Eigen::Vector3d>& points, int plane_neighbours = 10,
                        double max_curvature = 0.01);
  SurfaceIndex(const SurfaceIndex&) = delete;
  SurfaceIndex& operator=(const SurfaceIndex&) = delete;

  std::size_t size() const { return points_.size(); }
  const Eigen::Vector3d& point(std::size_t i) const { return points_[i]; }
  // Index of the nearest point within max_distance, or -1.
  int nearest(const Eigen::Vector3d& q, double max_distance, double* distance_sq = nullptr) const;
  // Centroid and unit normal of the neighbourhood of point i; false where
  // the neighbours do not lie on a plane (vegetation, edges, too few).
  bool plane(std::size_t i, Eigen::Vector3d& centroid, Eigen::Vector3d& normal) const;
  // The surface near q: the planes of the `blend` nearest points within
  // max_distance, averaged with Gaussian weights of `width`. Gives the
  // blended normal and q's signed distance along it; false when no planar
  // neighbour is in reach.
  bool surface(const Eigen::Vector3d& q, double max_distance, int blend, double width,
               Eigen::Vector3d& normal, double& residual) const;

 private:
  std::vector<Eigen::Vector3d> points_;
  int plane_neighbours_;
  double max_curvature_;
  KdTree tree_;
  struct Plane {
    Eigen::Vector3f centroid, normal;
    std::uint8_t state = 0;  // 0 unknown, 1 planar, 2 not planar
  };
  mutable std::vector<Plane> planes_;
};

struct RefineOptions {
  double start_distance = 4.0;  // correspondence distance of the first stage, target units
  double end_distance = 1.5;    // of the last stage
  int max_iterations = 60;
  std::size_t max_source_points = 40000;
  std::size_t min_correspondences = 50;
  int blend_neighbours = 4;  // target planes averaged per correspondence
  double blend_width = 1.0;  // their Gaussian weight width, target units
  // Accelerated steps (after Besl and McKay's accelerated ICP): while
  // successive steps point the same way the step is lengthened, doubling up
  // to `max_gain`; a turn resets it. Where a few steep surfaces (a street
  // map's wall feet, a UAV cloud's sparse walls) carry the horizontal
  // position against thousands of level points whose noisy tilts hold it in
  // place, each plain step closes only a few per cent of a horizontal error.
  // 1: plain Gauss-Newton.
  double max_gain = 1.0;
  std::uint64_t seed = 1;
};

struct RefineResult {
  Similarity model;
  bool converged = false;   // the last stage settled within max_iterations
  bool degenerate = false;  // too few correspondences to solve
  int iterations = 0;
  std::size_t correspondences = 0;  // last iteration
  double residual_scale = 0.0;      // robust width of the point-to-plane residuals
  double rms = 0.0;                 // of residuals within 3 widths
  double fitness = 0.0;             // fraction of sampled source points fitted within 3 widths
  // Smallest eigenvalue of the normalised information matrix (rotation and
  // log-scale measured as displacement at the cloud's radius): near 0 when
  // the surfaces leave a direction unconstrained (a flat field).
  double observability = 0.0;
  std::string weakest;  // the parameter dominating that direction
};

RefineResult refine_similarity(const std::vector<Eigen::Vector3d>& source,
                               const SurfaceIndex& target, const Similarity& initial,
                               const RefineOptions& options);

}  // namespace waymark::aerial
