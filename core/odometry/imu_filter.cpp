#include "odometry/imu_filter.hpp"

#include <algorithm>
#include <cmath>

namespace waymark::odometry {

namespace {

// Indices of the error-state blocks.
constexpr int kRot = 0, kPos = 3, kVel = 6, kGyroBias = 9, kAccelBias = 12, kGravity = 15;

Eigen::Matrix3d orthonormal(const Eigen::Matrix3d& r) {
  Eigen::Quaterniond q(r);
  q.normalize();
  return q.toRotationMatrix();
}

}  // namespace

ImuFilter::ImuFilter(const ImuNoise& noise, const Pose& lidar_from_imu)
    : noise_(noise), lidar_from_imu_(lidar_from_imu), imu_from_lidar_(lidar_from_imu.inverse()) {}

void ImuFilter::start(const ImuState& state, double rotation_sigma, double position_sigma,
                      double velocity_sigma, double gyro_bias_sigma, double accel_bias_sigma,
                      double gravity_sigma_rad) {
  state_ = state;
  ImuStateVector sigmas;
  sigmas << Eigen::Vector3d::Constant(rotation_sigma), Eigen::Vector3d::Constant(position_sigma),
      Eigen::Vector3d::Constant(velocity_sigma), Eigen::Vector3d::Constant(gyro_bias_sigma),
      Eigen::Vector3d::Constant(accel_bias_sigma), Eigen::Vector2d::Constant(gravity_sigma_rad);
  covariance_ = sigmas.cwiseAbs2().asDiagonal();
  started_ = true;
}

// Two unit vectors orthogonal to gravity: its 2-DoF error lives on them
// (g' = Exp(B dg) g, the sphere of fixed magnitude).
Eigen::Matrix<double, 3, 2> ImuFilter::gravity_basis() const {
  const Eigen::Vector3d g = state_.gravity.normalized();
  const Eigen::Vector3d helper =
      std::abs(g.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY();
  Eigen::Matrix<double, 3, 2> basis;
  basis.col(0) = g.cross(helper).normalized();
  basis.col(1) = g.cross(basis.col(0)).normalized();
  return basis;
}

void ImuFilter::step(const Eigen::Vector3d& gyro, const Eigen::Vector3d& accel, double dt) {
  if (!(dt > 0.0)) return;
  const Eigen::Vector3d w = gyro - state_.gyro_bias;
  const Eigen::Vector3d a = accel - state_.accel_bias;
  const Eigen::Matrix3d r = state_.rotation;
  const Eigen::Vector3d world_accel = r * a + state_.gravity;
  const Eigen::Matrix3d dr = so3_exp(w * dt);

  // Error-state transition, first order in dt.
  ImuCovariance f = ImuCovariance::Identity();
  const Eigen::Matrix3d i3 = Eigen::Matrix3d::Identity();
  const Eigen::Matrix<double, 3, 2> dg = -skew(state_.gravity) * gravity_basis();
  f.block<3, 3>(kRot, kRot) = dr.transpose();
  f.block<3, 3>(kRot, kGyroBias) = -i3 * dt;
  f.block<3, 3>(kPos, kVel) = i3 * dt;
  f.block<3, 3>(kPos, kRot) = -0.5 * r * skew(a) * dt * dt;
  f.block<3, 3>(kPos, kAccelBias) = -0.5 * r * dt * dt;
  f.block<3, 2>(kPos, kGravity) = 0.5 * dg * dt * dt;
  f.block<3, 3>(kVel, kRot) = -r * skew(a) * dt;
  f.block<3, 3>(kVel, kAccelBias) = -r * dt;
  f.block<3, 2>(kVel, kGravity) = dg * dt;

  const double k = noise_.inflation * noise_.inflation;
  ImuStateVector q = ImuStateVector::Zero();
  q.segment<3>(kRot).setConstant(k * noise_.gyro_noise_density * noise_.gyro_noise_density * dt);
  q.segment<3>(kVel).setConstant(k * noise_.accel_noise_density * noise_.accel_noise_density * dt);
  q.segment<3>(kGyroBias).setConstant(noise_.gyro_random_walk * noise_.gyro_random_walk * dt);
  q.segment<3>(kAccelBias).setConstant(noise_.accel_random_walk * noise_.accel_random_walk * dt);
  covariance_ = f * covariance_ * f.transpose();
  covariance_.diagonal() += q;

  state_.position += state_.velocity * dt + 0.5 * world_accel * dt * dt;
  state_.velocity += world_accel * dt;
  state_.rotation = orthonormal(r * dr);
  state_.time += dt;
}

void ImuFilter::propagate(const std::vector<io::ImuSample>& samples, double time) {
  if (samples.empty()) return;
  // The first sample also covers the time before it, the last one the time
  // after it up to `time`.
  for (std::size_t k = 0; k < samples.size() && state_.time < time; ++k) {
    const double sample_end = k + 1 < samples.size() ? samples[k + 1].t : time;
    const double until = std::min(sample_end, time);
    if (until > state_.time) step(samples[k].gyro, samples[k].accel, until - state_.time);
  }
}

Pose ImuFilter::lidar_pose() const {
  Pose imu = Pose::Identity();
  imu.linear() = state_.rotation;
  imu.translation() = state_.position;
  return normalized(imu * imu_from_lidar_);
}

// d(lidar pose in ICP coordinates) / d(error state). The LiDAR sits at
// p + R t (t: the LiDAR's origin in the IMU frame) with rotation R R_il:
// a body rotation error dtheta moves its world rotation by R dtheta and its
// position by -R [t]x dtheta.
Eigen::Matrix<double, 6, kImuStates> ImuFilter::lidar_jacobian() const {
  Eigen::Matrix<double, 6, kImuStates> j = Eigen::Matrix<double, 6, kImuStates>::Zero();
  const Eigen::Vector3d t = imu_from_lidar_.translation();
  j.block<3, 3>(0, kRot) = -state_.rotation * skew(t);
  j.block<3, 3>(0, kPos) = Eigen::Matrix3d::Identity();
  j.block<3, 3>(3, kRot) = state_.rotation;
  return j;
}

Matrix6d ImuFilter::lidar_covariance() const {
  const Eigen::Matrix<double, 6, kImuStates> j = lidar_jacobian();
  Matrix6d c = j * covariance_ * j.transpose();
  return 0.5 * (c + c.transpose());
}

void ImuFilter::inject(const ImuStateVector& delta) {
  state_.rotation = orthonormal(state_.rotation * so3_exp(delta.segment<3>(kRot)));
  state_.position += delta.segment<3>(kPos);
  state_.velocity += delta.segment<3>(kVel);
  state_.gyro_bias += delta.segment<3>(kGyroBias);
  state_.accel_bias += delta.segment<3>(kAccelBias);
  const Eigen::Vector3d turn = gravity_basis() * delta.segment<2>(kGravity);
  state_.gravity = so3_exp(turn) * state_.gravity;
}

// The ICP minimised |scan|^2_H + |x - prior|^2_A^-1 (A = J P J^T): its
// result is the posterior mean of the pose block, x - prior = A (A + H^-1)^-1
// (z - prior) for the scan's own (unknown) estimate z. The Kalman update of
// the whole state, K (z - prior) with K = P J^T (A + H^-1)^-1, is therefore
// P J^T A^-1 (x - prior), and its covariance P - P J^T (H A + I)^-1 H J P:
// no inverse of H, which is singular along a corridor's axis.
void ImuFilter::update(const Pose& registered, const Matrix6d& scan_information) {
  const Pose prior = lidar_pose();
  Vector6d offset;
  offset.head<3>() = registered.translation() - prior.translation();
  offset.tail<3>() = so3_log(registered.linear() * prior.linear().transpose());
  const Eigen::Matrix<double, 6, kImuStates> j = lidar_jacobian();
  const Eigen::Matrix<double, kImuStates, 6> pj = covariance_ * j.transpose();
  const Matrix6d a = j * pj;
  const Vector6d whitened = a.ldlt().solve(offset);
  last_chi2_ = offset.dot(whitened);
  const ImuStateVector delta = pj * whitened;
  const Matrix6d s = scan_information * a + Matrix6d::Identity();
  const Eigen::Matrix<double, 6, kImuStates> gain_rhs =
      s.partialPivLu().solve(scan_information * pj.transpose());
  covariance_ -= pj * gain_rhs;
  covariance_ = 0.5 * (covariance_ + covariance_.transpose()).eval();
  inject(delta);
}

void ImuFilter::update_pose(const Pose& registered, double translation_sigma,
                            double rotation_sigma) {
  Vector6d info;
  info << Eigen::Vector3d::Constant(1.0 / (translation_sigma * translation_sigma)),
      Eigen::Vector3d::Constant(1.0 / (rotation_sigma * rotation_sigma));
  // A plain measurement: first the posterior pose from the information
  // form, then the update above.
  const Pose prior = lidar_pose();
  Vector6d z;
  z.head<3>() = registered.translation() - prior.translation();
  z.tail<3>() = so3_log(registered.linear() * prior.linear().transpose());
  const Matrix6d h = info.asDiagonal();
  const Matrix6d a = lidar_covariance();
  const Matrix6d posterior = (a.inverse() + h).inverse();
  const Vector6d x = posterior * h * z;
  Pose fused = prior;
  fused.linear() = so3_exp(x.tail<3>()) * prior.linear();
  fused.translation() += x.head<3>();
  update(fused, h);
}

void ImuFilter::reset_to(const Pose& registered, const Eigen::Vector3d& lidar_velocity,
                         double time) {
  const Pose imu = registered * lidar_from_imu_;
  state_.rotation = orthonormal(imu.linear());
  state_.position = imu.translation();
  state_.velocity = lidar_velocity;
  state_.time = time;
  // Forget the pose and velocity's correlations with the rest; keep the
  // biases' and gravity's own uncertainty.
  covariance_.topRows<9>().setZero();
  covariance_.leftCols<9>().setZero();
  covariance_.diagonal().segment<3>(kRot).setConstant(std::pow(0.002, 2));
  covariance_.diagonal().segment<3>(kPos).setConstant(std::pow(0.005, 2));
  covariance_.diagonal().segment<3>(kVel).setConstant(std::pow(0.1, 2));
}

}  // namespace waymark::odometry
