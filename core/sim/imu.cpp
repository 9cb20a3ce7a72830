#include "sim/imu.hpp"

#include <algorithm>
#include <cmath>

#include "sim/random.hpp"

namespace waymark::sim {

namespace {

Eigen::Vector3d rotation_log(const Eigen::Matrix3d& r) {
  const Eigen::AngleAxisd aa(r);
  return aa.angle() * aa.axis();
}

Eigen::Vector3d normal3(Rng& rng, double sigma) {
  return {rng.normal(0.0, sigma), rng.normal(0.0, sigma), rng.normal(0.0, sigma)};
}

// Clips every axis to +-range; counts a sample once when any axis clipped.
bool saturate(Eigen::Vector3d& v, double range) {
  if (!(range > 0.0)) return false;
  const Eigen::Vector3d clipped = v.cwiseMax(-range).cwiseMin(range);
  const bool changed = clipped != v;
  v = clipped;
  return changed;
}

}  // namespace

io::ImuCalib imu_calib(const ImuModel& m) {
  io::ImuCalib c;
  c.lidar_from_imu.linear() =
      Eigen::AngleAxisd(m.misalignment_rad.norm(), m.misalignment_rad.norm() > 0
                                                       ? m.misalignment_rad.normalized()
                                                       : Eigen::Vector3d::UnitX())
          .toRotationMatrix();
  c.lidar_from_imu.translation() = m.lever_arm_m;
  c.time_offset_s = m.time_offset_s;
  c.rate_hz = m.rate_hz;
  c.accel_noise_density = m.accel_noise_density;
  c.gyro_noise_density = m.gyro_noise_density;
  c.accel_random_walk = m.accel_random_walk;
  c.gyro_random_walk = m.gyro_random_walk;
  c.accel_range_mps2 = m.accel_range_mps2;
  c.gyro_range_radps = m.gyro_range_radps;
  return c;
}

std::vector<io::ImuSample> simulate_imu(const Trajectory& trajectory, const ImuModel& model,
                                        std::uint64_t seed, ImuTruth* truth) {
  std::vector<io::ImuSample> samples;
  if (trajectory.empty() || !(model.rate_hz > 0.0)) return samples;
  const io::ImuCalib calib = imu_calib(model);
  const Eigen::Isometry3d lidar_from_imu = calib.lidar_from_imu;
  const double dt = 1.0 / model.rate_hz;
  const auto imu_pose = [&](double t) -> Eigen::Isometry3d {
    return trajectory.at(t) * lidar_from_imu;
  };
  const Eigen::Vector3d gravity(0.0, 0.0, -kGravity);

  Rng rng(hash_key(seed, 0x1A0ull));
  ImuTruth local;
  Eigen::Vector3d accel_bias = normal3(rng, model.noise ? model.accel_bias_sigma : 0.0);
  Eigen::Vector3d gyro_bias = normal3(rng, model.noise ? model.gyro_bias_sigma : 0.0);
  local.accel_bias_start = accel_bias;
  local.gyro_bias_start = gyro_bias;
  // Discrete white noise of a density: sigma = density * sqrt(rate).
  const double accel_sigma = model.accel_noise_density * std::sqrt(model.rate_hz);
  const double gyro_sigma = model.gyro_noise_density * std::sqrt(model.rate_hz);
  const double accel_walk = model.accel_random_walk * std::sqrt(dt);
  const double gyro_walk = model.gyro_random_walk * std::sqrt(dt);

  const double t_start = trajectory.start_time();
  // The trajectory holds still beyond its ends: the last sample is the one
  // whose stencil still lies inside, and the first one's "before" is
  // extrapolated (no jolt from a standstill that never happened).
  const auto count = static_cast<std::size_t>(
      std::max(0.0, std::floor(trajectory.duration() * model.rate_hz) - 1.0));
  samples.reserve(count);
  // Poses at t_k-1, t_k, t_k+1, t_k+2 (the one before the start extrapolated).
  Eigen::Isometry3d now = imu_pose(t_start);
  Eigen::Isometry3d after = imu_pose(t_start + dt);
  Eigen::Isometry3d before = now;
  before.translation() = 2.0 * now.translation() - after.translation();
  for (std::size_t k = 0; k < count; ++k) {
    const double t = t_start + static_cast<double>(k) * dt;
    const Eigen::Isometry3d later = imu_pose(t + 2.0 * dt);
    // The mean acceleration over [t_k, t_k+1]: the change of the central
    // velocities at its ends, so the integrated velocity is the truth's at
    // every sample time.
    const Eigen::Vector3d acceleration =
        (later.translation() - after.translation() - now.translation() + before.translation()) /
        (2.0 * dt * dt);
    io::ImuSample s;
    s.t = t + model.time_offset_s;
    s.accel = now.linear().transpose() * (acceleration - gravity);
    s.gyro = rotation_log(now.linear().transpose() * after.linear()) / dt;
    if (model.noise) {
      s.accel += accel_bias + normal3(rng, accel_sigma);
      s.gyro += gyro_bias + normal3(rng, gyro_sigma);
      accel_bias += normal3(rng, accel_walk);
      gyro_bias += normal3(rng, gyro_walk);
    }
    const bool clipped_a = saturate(s.accel, model.accel_range_mps2);
    const bool clipped_g = saturate(s.gyro, model.gyro_range_radps);
    if (clipped_a || clipped_g) ++local.saturated;
    samples.push_back(s);
    before = now;
    now = after;
    after = later;
  }
  local.accel_bias_end = accel_bias;
  local.gyro_bias_end = gyro_bias;
  if (truth) *truth = local;
  return samples;
}

}  // namespace waymark::sim
