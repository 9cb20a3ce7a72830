#pragma once
// Point-to-plane ICP solved by Gauss-Newton with a robust kernel.
//
// The solver is split by policy, as in small_gicp: a PlaneTarget finds a
// scan point's partner (nearest neighbour in the voxel map, or projective
// association through a range image), the kernel weighs residuals, and the
// solver owns the iteration, convergence and degeneracy handling.
//
// Degeneracy: at every step the 6x6 Gauss-Newton Hessian is compared with
// how far each motion moves the points (a generalised eigenproblem), giving
// per direction the fraction of its point motion the planes can see, in
// [0, 1]. A direction below `degeneracy_threshold` (a corridor's axis, an
// open field's yaw) is flagged. Without a PosePrior it is not updated: the
// pose keeps the initial value there instead of sliding along it, across
// the iterations (the total offset from the initial pose along the weak
// directions is undone at every step, so a weak basis that turns a little
// from one iteration to the next cannot leak the strong steps into it). With one,
// the prior is fused into every step as a Gaussian, so each direction is
// weighted by how well the planes fix it against how well the prior does.
#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "odometry/se3.hpp"

namespace waymark::odometry {

// Finds the plane a world-frame point should lie on.
class PlaneTarget {
 public:
  virtual ~PlaneTarget() = default;
  // On success fills the partner point and its unit normal (world frame).
  virtual bool match(const Eigen::Vector3f& query, float max_distance_sq, Eigen::Vector3f& point,
                     Eigen::Vector3f& normal) const = 0;
};

enum class RobustKernel { kNone, kHuber, kCauchy, kGemanMcClure, kTukey };

// Weight of a residual r under `kernel` with scale k (iteratively reweighted
// least squares).
double robust_weight(RobustKernel kernel, double r, double k);

struct IcpConfig {
  int max_iterations = 30;
  double converged_translation_m = 5e-4;  // step sizes below which ICP has converged
  double converged_rotation_rad = 5e-5;
  RobustKernel kernel = RobustKernel::kGemanMcClure;
  // The kernel scale starts at the caller's (from the adaptive threshold)
  // and, when kernel_mad_factor > 0, shrinks to that many robust standard
  // deviations (1.4826 * median |residual|) of the current residuals, but
  // not below min_kernel_scale_m: wide while far off, tight near the end.
  double kernel_mad_factor = 3.0;
  double min_kernel_scale_m = 0.02;
  int min_correspondences = 20;
  // Correspondences are searched again once the pose moved points at
  // reassociate_lever_m from the sensor by more than reassociate_m.
  double reassociate_m = 0.05;
  double reassociate_lever_m = 20.0;
  // Observed fraction of a motion's point displacement below which the
  // direction is degenerate.
  double degeneracy_threshold = 0.01;
  // The residual sigma the prior's information is scaled by (the ICP
  // Hessian is the scan's information times the residual variance): the
  // robust sigma of the residuals (1.4826 median |r|) times this factor,
  // but not below prior_min_residual_sigma_m. A factor above 1 says the
  // residuals are not independent (neighbouring points share map and
  // normal errors), so the scan knows less than its point count suggests.
  double prior_residual_factor = 1.0;
  double prior_min_residual_sigma_m = 1e-3;
};

// A Gaussian belief about the pose from outside the scan (the motion
// model's prediction), isotropic per part, in the step's own coordinates:
// a world-frame translation of the sensor and a world-frame rotation about
// it.
struct PosePrior {
  Pose pose = Pose::Identity();  // world_T_sensor
  double translation_sigma_m = 0.0;
  double rotation_sigma_rad = 0.0;
  // Directions below IcpConfig::degeneracy_threshold are not stepped along
  // (they stay near this pose) instead of moving to the fused optimum (an outside source such as
  // GNSS/INS: the scan has nothing to say there). Off for the motion prior, which is weighed
  // everywhere.
  bool hold_weak_directions = false;
  // Set: `covariance` (translation then rotation, the step's coordinates
  // above; positive definite) is the prior's belief instead of the two
  // sigmas. The inertial odometry predicts a full one (imu_odometry.hpp).
  bool full_covariance = false;
  Matrix6d covariance = Matrix6d::Identity();
  bool usable() const {
    return full_covariance || (translation_sigma_m > 0.0 && rotation_sigma_rad > 0.0);
  }
};

struct IcpResult {
  Pose pose = Pose::Identity();
  bool valid = false;  // enough correspondences to solve
  bool converged = false;
  int iterations = 0;
  std::size_t correspondences = 0;
  double inlier_ratio = 0.0;  // correspondences over source points, last iteration
  double rmse_m = 0.0;        // point-to-plane residual RMS over correspondences
  bool degenerate = false;
  int weak_directions = 0;
  Vector6d information = Vector6d::Zero();  // observability per direction in [0, 1], ascending
  // With a fused prior: the last step's Gauss-Newton Hessian of the scan
  // alone over the residual variance the prior was weighed with, i.e. the
  // scan's information about the pose in the prior's coordinates (zero
  // without a prior). The inertial filter's update takes it.
  Matrix6d scan_information = Matrix6d::Zero();
};

// How well these planes (world points with unit normals; zero normals are
// skipped) would pin down a motion of a sensor at `center`: the six
// normalised eigenvalues of IcpResult::information, ascending, before any
// registration. Zero when there are no planes.
Vector6d plane_observability(const std::vector<Eigen::Vector3f>& points,
                             const std::vector<Eigen::Vector3f>& normals,
                             const Eigen::Vector3d& center);

// Aligns `source` (sensor frame) to `target`, starting from `initial`
// (world_T_sensor). Correspondences farther than max_distance_m are
// ignored; kernel_scale_m scales the robust kernel. `prior`, when given and
// usable, is fused into every step (see the top of this header).
IcpResult align_point_to_plane(const std::vector<Eigen::Vector3f>& source,
                               const PlaneTarget& target, const Pose& initial,
                               double max_distance_m, double kernel_scale_m,
                               const IcpConfig& config, const PosePrior* prior = nullptr);

}  // namespace waymark::odometry
