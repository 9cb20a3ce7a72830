#include "odometry/scan_to_map_icp.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

namespace waymark::odometry {

double robust_weight(RobustKernel kernel, double r, double k) {
  const double a = std::abs(r);
  switch (kernel) {
    case RobustKernel::kNone:
      return 1.0;
    case RobustKernel::kHuber:
      return a <= k ? 1.0 : k / a;
    case RobustKernel::kCauchy:
      return 1.0 / (1.0 + (r * r) / (k * k));
    case RobustKernel::kGemanMcClure: {
      const double s = k * k / (k * k + r * r);
      return s * s;
    }
    case RobustKernel::kTukey: {
      if (a >= k) return 0.0;
      const double s = 1.0 - (r * r) / (k * k);
      return s * s;
    }
  }
  return 1.0;
}

namespace {

struct LinearSystem {
  Matrix6d hessian = Matrix6d::Zero();
  Vector6d gradient = Vector6d::Zero();
  double weight = 0.0;
  double squared_residuals = 0.0;
  // Weighted sums of the points, sum w q and sum w q q^T: with the weight
  // they give how far each motion moves the points (see solve_constrained).
  Eigen::Vector3d point_sum = Eigen::Vector3d::Zero();
  Eigen::Matrix3d point_outer = Eigen::Matrix3d::Zero();
  std::size_t count = 0;
};

struct Correspondence {
  std::uint32_t source;     // index of the scan point
  Eigen::Vector3f partner;  // target point it matched
  Eigen::Vector3f query;    // the scan point in the world at the current pose
  Eigen::Vector3f normal;   // of the target plane
  float residual;           // signed point-to-plane distance
};

void associate(const std::vector<Eigen::Vector3f>& source, const PlaneTarget& target,
               const Pose& pose, float max_distance_sq, std::vector<Correspondence>& out) {
  out.clear();
  const Eigen::Matrix3f rotation = pose.linear().cast<float>();
  const Eigen::Vector3f translation = pose.translation().cast<float>();
  Eigen::Vector3f partner;
  Eigen::Vector3f normal;
  for (std::size_t i = 0; i < source.size(); ++i) {
    const Eigen::Vector3f q = rotation * source[i] + translation;
    if (!target.match(q, max_distance_sq, partner, normal)) continue;
    out.push_back({static_cast<std::uint32_t>(i), partner, q, normal, normal.dot(q - partner)});
  }
}

// Moves the scan points of existing correspondences to a new pose.
void reproject(const std::vector<Eigen::Vector3f>& source, const Pose& pose,
               std::vector<Correspondence>& matches) {
  const Eigen::Matrix3f rotation = pose.linear().cast<float>();
  const Eigen::Vector3f translation = pose.translation().cast<float>();
  for (Correspondence& m : matches) {
    m.query = rotation * source[m.source] + translation;
    m.residual = m.normal.dot(m.query - m.partner);
  }
}

// A robust standard deviation of the residuals: 1.4826 * median |r|.
double robust_sigma(const std::vector<Correspondence>& matches, std::vector<float>& scratch) {
  if (matches.empty()) return 0.0;
  scratch.resize(matches.size());
  for (std::size_t i = 0; i < matches.size(); ++i) scratch[i] = std::abs(matches[i].residual);
  const auto middle = scratch.begin() + static_cast<long>(scratch.size() / 2);
  std::nth_element(scratch.begin(), middle, scratch.end());
  return 1.4826 * static_cast<double>(*middle);
}

LinearSystem build_system(const std::vector<Correspondence>& matches, const Pose& pose,
                          double kernel_scale, RobustKernel kernel) {
  LinearSystem system;
  Vector6d jacobian;
  for (const Correspondence& m : matches) {
    const auto residual = static_cast<double>(m.residual);
    const double w = robust_weight(kernel, residual, kernel_scale);
    if (w <= 0.0) continue;
    // d(residual)/d(delta) for a rotation about the sensor position c and a
    // translation, q' = R(w) (q - c) + c + t: translation part n, rotation
    // part (q - c) x n.
    const Eigen::Vector3d n = m.normal.cast<double>();
    const Eigen::Vector3d q = m.query.cast<double>();
    jacobian.head<3>() = n;
    jacobian.tail<3>() = (q - pose.translation()).cross(n);
    system.hessian.noalias() += w * jacobian * jacobian.transpose();
    system.gradient.noalias() += (w * residual) * jacobian;
    system.weight += w;
    system.squared_residuals += residual * residual;
    const Eigen::Vector3d arm = q - pose.translation();
    system.point_sum += w * arm;
    system.point_outer += w * arm * arm.transpose();
    ++system.count;
  }
  return system;
}

struct Step {
  Vector6d delta = Vector6d::Zero();
  Vector6d information = Vector6d::Zero();
  int weak_directions = 0;
  Eigen::Matrix<double, 6, Eigen::Dynamic> weak_basis;  // M-orthonormal columns
};

// How far each motion moves the points: v^T M v = sum w |d_q(v)|^2 (see
// solve_constrained).
Matrix6d displacement_metric(const LinearSystem& system) {
  const double w = system.weight;
  const Eigen::Matrix3d arm_skew = skew(system.point_sum);
  Matrix6d metric;
  metric.topLeftCorner<3, 3>() = w * Eigen::Matrix3d::Identity();
  metric.topRightCorner<3, 3>() = -arm_skew;
  metric.bottomLeftCorner<3, 3>() = arm_skew;
  metric.bottomRightCorner<3, 3>() =
      system.point_outer.trace() * Eigen::Matrix3d::Identity() - system.point_outer;
  // Points on one line cannot fix the rotation about it: keep M invertible.
  metric += (1e-9 * std::max(w, 1.0)) * Matrix6d::Identity();
  return metric;
}

// Solves H delta = -g in the span of the well-constrained directions only.
//
// How well the planes pin down a motion v is the part of the point
// displacement it causes that lies along the normals:
//   sum w (n . d_q)^2 / sum w |d_q|^2,   d_q = v_t + v_r x q,
// a generalised eigenproblem H v = lambda M v with M the displacement
// metric. Each eigenvalue is in [0, 1] and free of units (a corridor's axis
// is near 0, a rotation about it is not, however short its lever arms).
// Without a prior, directions below the threshold keep the initial value.
// With one (prior_information, prior_gradient: the prior's Hessian and
// gradient in the scan's units), the whole fused system is solved and the
// threshold only counts the weak directions.
Step solve_constrained(const LinearSystem& system, double threshold,
                       const Matrix6d* prior_information, const Vector6d* prior_gradient,
                       bool hold_weak = false) {
  Step step;
  const Matrix6d metric = displacement_metric(system);
  Eigen::GeneralizedSelfAdjointEigenSolver<Matrix6d> solver(system.hessian, metric);
  if (solver.info() != Eigen::Success) {
    step.delta.setConstant(std::numeric_limits<double>::quiet_NaN());
    return step;
  }
  const Vector6d& lambda = solver.eigenvalues();  // ascending
  const Matrix6d& basis = solver.eigenvectors();  // M-orthonormal: H^-1 = V diag(1/lambda) V^T
  step.information = lambda;
  const auto is_weak = [&](int i) { return lambda[i] < threshold || !(lambda[i] > 0.0); };
  for (int i = 0; i < 6; ++i) {
    const bool weak = is_weak(i);
    if (weak) ++step.weak_directions;
    if (weak || prior_information) continue;
    step.delta -= (basis.col(i).dot(system.gradient) / lambda[i]) * basis.col(i);
  }
  step.weak_basis.resize(6, step.weak_directions);
  for (int i = 0, j = 0; i < 6; ++i) {
    if (is_weak(i)) step.weak_basis.col(j++) = basis.col(i);
  }
  if (prior_information && hold_weak && step.weak_directions > 0) {
    // The fused system solved in the well-constrained span only: a weak
    // direction is not stepped along, so it stays near where the pose
    // started (the prior), since even a tight prior loses there to the small
    // bias of noisy normals. (The span is found anew each step, so "near".)
    const int strong = 6 - step.weak_directions;
    if (strong == 0) return step;
    Eigen::Matrix<double, 6, Eigen::Dynamic> span(6, strong);
    for (int i = 0, j = 0; i < 6; ++i) {
      if (!is_weak(i)) span.col(j++) = basis.col(i);
    }
    const Eigen::MatrixXd reduced = span.transpose() * (system.hessian + *prior_information) * span;
    const Eigen::VectorXd rhs = span.transpose() * (system.gradient + *prior_gradient);
    step.delta = -span * reduced.ldlt().solve(rhs);
  } else if (prior_information) {
    const Matrix6d fused = system.hessian + *prior_information;
    step.delta = -fused.ldlt().solve(system.gradient + *prior_gradient);
  }
  return step;
}

// The Gauss-Newton step with the pose held at the initial one along the
// weak directions: the offset from the initial pose (`offset`, the step's
// coordinates) along their span is undone, and the step is solved in the
// span's M-orthogonal complement. A weak basis that turns a little from one
// iteration to the next then cannot leak what the strong directions moved
// into the weak ones, as stepping only along each iteration's strong
// eigenvectors does.
Vector6d held_step(const LinearSystem& system, const Eigen::Matrix<double, 6, Eigen::Dynamic>& weak,
                   const Vector6d& offset) {
  const Matrix6d metric = displacement_metric(system);
  const auto m_dot = [&](const Vector6d& a, const Vector6d& b) { return a.dot(metric * b); };
  Vector6d undo = Vector6d::Zero();
  for (int j = 0; j < weak.cols(); ++j) undo -= m_dot(weak.col(j), offset) * weak.col(j);
  // The complement, from the coordinate axes made M-orthogonal to the span
  // and to each other (Gram-Schmidt).
  std::vector<Vector6d> basis;
  basis.reserve(6);
  for (int j = 0; j < weak.cols(); ++j) basis.emplace_back(weak.col(j));
  std::vector<Vector6d> free;
  free.reserve(6);
  for (int a = 0; a < 6 && static_cast<int>(basis.size()) < 6; ++a) {
    Vector6d u = Vector6d::Unit(a);
    const double original = std::sqrt(m_dot(u, u));
    for (const Vector6d& b : basis) u -= m_dot(b, u) * b;
    const double norm = std::sqrt(std::max(m_dot(u, u), 0.0));
    if (!(norm > 1e-6 * original)) continue;
    u /= norm;
    basis.push_back(u);
    free.push_back(u);
  }
  if (free.empty()) return undo;
  Eigen::Matrix<double, 6, Eigen::Dynamic> span(6, static_cast<int>(free.size()));
  for (std::size_t j = 0; j < free.size(); ++j) span.col(static_cast<int>(j)) = free[j];
  const Eigen::MatrixXd reduced = span.transpose() * system.hessian * span;
  const Eigen::VectorXd rhs = span.transpose() * (system.gradient + system.hessian * undo);
  return undo - span * reduced.ldlt().solve(rhs);
}

}  // namespace

Vector6d plane_observability(const std::vector<Eigen::Vector3f>& points,
                             const std::vector<Eigen::Vector3f>& normals,
                             const Eigen::Vector3d& center) {
  std::vector<Correspondence> planes;
  planes.reserve(points.size());
  for (std::size_t i = 0; i < points.size() && i < normals.size(); ++i) {
    if (normals[i].isZero()) continue;
    planes.push_back({static_cast<std::uint32_t>(i), points[i], points[i], normals[i], 0.0f});
  }
  if (planes.empty()) return Vector6d::Zero();
  Pose at = Pose::Identity();
  at.translation() = center;
  const LinearSystem system = build_system(planes, at, 1.0, RobustKernel::kNone);
  return solve_constrained(system, 0.0, nullptr, nullptr).information;
}

namespace {

// The prior as a Hessian and gradient in the units of the ICP system at
// `pose`. The scan's Hessian is its information times the residual
// variance, so the prior's information is scaled by the same variance.
// Its residual is the pose's offset from the prior in the step's own
// coordinates (world translation; world rotation about the sensor), which
// a step delta changes by delta to first order.
void prior_system(const PosePrior& prior, const Pose& pose, double residual_sigma,
                  Matrix6d& information, Vector6d& gradient) {
  Vector6d offset;
  offset.head<3>() = pose.translation() - prior.pose.translation();
  offset.tail<3>() = so3_log(pose.linear() * prior.pose.linear().transpose());
  const double variance = residual_sigma * residual_sigma;
  if (prior.full_covariance) {
    information = variance * prior.covariance.ldlt().solve(Matrix6d::Identity());
    information = 0.5 * (information + information.transpose()).eval();
    gradient = information * offset;
    return;
  }
  Vector6d diagonal;
  diagonal.head<3>().setConstant(variance /
                                 (prior.translation_sigma_m * prior.translation_sigma_m));
  diagonal.tail<3>().setConstant(variance / (prior.rotation_sigma_rad * prior.rotation_sigma_rad));
  information = diagonal.asDiagonal();
  gradient = diagonal.cwiseProduct(offset);
}

}  // namespace

IcpResult align_point_to_plane(const std::vector<Eigen::Vector3f>& source,
                               const PlaneTarget& target, const Pose& initial,
                               double max_distance_m, double kernel_scale_m,
                               const IcpConfig& config, const PosePrior* prior) {
  const bool fuse_prior = prior != nullptr && prior->usable();
  IcpResult result;
  result.pose = initial;
  if (source.empty()) return result;
  const auto max_distance_sq = static_cast<float>(max_distance_m * max_distance_m);
  const double widest_kernel = std::max(kernel_scale_m, 1e-4);
  const std::size_t needed = static_cast<std::size_t>(std::max(config.min_correspondences, 6));
  std::vector<Correspondence> matches;
  matches.reserve(source.size());
  std::vector<float> scratch;
  Pose pose = initial;
  // Two stages: converge with the wide kernel (a tight one would let the
  // many already-fitting points outvote the few that show the error), then
  // refine with a kernel fitted to the residuals.
  bool refining = false;
  // Partners are searched again only once the pose has moved the points by
  // more than reassociate_m since the last search: near convergence the
  // nearest neighbours do not change, and searching is most of the cost.
  Pose associated_at = pose;
  bool associated = false;
  for (int iteration = 0; iteration < std::max(config.max_iterations, 1); ++iteration) {
    const Pose moved = associated_at.inverse() * pose;
    const double displacement =
        translation_norm(moved) + config.reassociate_lever_m * rotation_angle(moved);
    if (!associated || displacement > config.reassociate_m) {
      associate(source, target, pose, max_distance_sq, matches);
      associated_at = pose;
      associated = true;
    } else {
      reproject(source, pose, matches);
    }
    double kernel_scale = widest_kernel;
    if (refining) {
      const double adaptive = config.kernel_mad_factor * robust_sigma(matches, scratch);
      kernel_scale =
          std::clamp(adaptive, std::min(config.min_kernel_scale_m, widest_kernel), widest_kernel);
    }
    const LinearSystem system = build_system(matches, pose, kernel_scale, config.kernel);
    result.iterations = iteration + 1;
    result.correspondences = system.count;
    result.inlier_ratio = static_cast<double>(matches.size()) / static_cast<double>(source.size());
    result.rmse_m = system.count
                        ? std::sqrt(system.squared_residuals / static_cast<double>(system.count))
                        : 0.0;
    if (system.count < needed) {
      result.valid = false;
      return result;
    }
    result.valid = true;
    Matrix6d prior_information;
    Vector6d prior_gradient;
    if (fuse_prior) {
      const double sigma = std::max(config.prior_residual_factor * robust_sigma(matches, scratch),
                                    config.prior_min_residual_sigma_m);
      prior_system(*prior, pose, sigma, prior_information, prior_gradient);
      result.scan_information = system.hessian / (sigma * sigma);
    }
    Step step = solve_constrained(
        system, config.degeneracy_threshold, fuse_prior ? &prior_information : nullptr,
        fuse_prior ? &prior_gradient : nullptr, fuse_prior && prior->hold_weak_directions);
    if (!fuse_prior && step.weak_directions > 0) {
      Vector6d offset;
      offset.head<3>() = pose.translation() - initial.translation();
      offset.tail<3>() = so3_log(pose.linear() * initial.linear().transpose());
      step.delta = held_step(system, step.weak_basis, offset);
    }
    result.information = step.information;
    result.weak_directions = step.weak_directions;
    result.degenerate = step.weak_directions > 0;
    if (!step.delta.allFinite()) {
      result.valid = false;
      return result;
    }
    // The step rotates about the sensor, not the world origin, so rotation
    // and translation stay decoupled however far the session has gone.
    pose.linear() = so3_exp(step.delta.tail<3>()) * pose.linear();
    pose.translation() += step.delta.head<3>();
    pose = normalized(pose);
    result.pose = pose;
    if (step.delta.head<3>().norm() < config.converged_translation_m &&
        step.delta.tail<3>().norm() < config.converged_rotation_rad) {
      if (!refining && config.kernel_mad_factor > 0.0) {
        refining = true;
        continue;
      }
      result.converged = true;
      break;
    }
  }
  return result;
}

}  // namespace waymark::odometry
