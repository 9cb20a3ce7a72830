#pragma once
// The inertial state of a LiDAR-inertial session: an error-state Kalman
// filter over the IMU's pose, velocity, gyro and accelerometer biases and
// the gravity direction, propagated by the IMU samples between scans
// (integration on SO(3) x R^3, the error on the tangent space) and updated
// by each scan's registration.
//
// Why an error-state filter updated through the ICP, not a sliding-window
// graph: the odometry's point-to-plane ICP already iterates a Gauss-Newton
// solve with a Gaussian prior fused into every step (scan_to_map_icp.hpp).
// Giving it the filter's predicted pose and its full 6x6 covariance makes
// each ICP iteration exactly the iterated update of FAST-LIO2's IEKF
// restricted to the pose block; the rest of the state (velocity, biases,
// gravity) then follows in closed form through the cross-covariance (update
// below). One linear solve of 17 states a frame costs microseconds, while a
// window of a few frames in Ceres would re-linearise every IMU factor each
// frame and add milliseconds to a 33 ms budget for little gain on a smooth
// hand-held walk; the filter also keeps the existing pipeline untouched.
//
// Conventions: world = the odometry's world (the first scan's LiDAR frame),
// so gravity there is unknown in direction (estimated; its magnitude is
// fixed). Rotation errors are right-multiplied (body frame); the pose block
// handed to ICP is the LiDAR pose in the ICP's coordinates (world
// translation, world rotation about the sensor).
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <vector>

#include "cloud/imu_file.hpp"
#include "odometry/se3.hpp"

namespace waymark::odometry {

constexpr int kImuStates =
    17;  // rotation 3, position 3, velocity 3, gyro bias 3, accel bias 3, gravity 2
using ImuStateVector = Eigen::Matrix<double, kImuStates, 1>;
using ImuCovariance = Eigen::Matrix<double, kImuStates, kImuStates>;

struct ImuNoise {
  double accel_noise_density = 1.5e-3;  // m/s^2/sqrt(Hz)
  double gyro_noise_density = 2.5e-4;   // rad/s/sqrt(Hz)
  double accel_random_walk = 4e-4;      // m/s^3/sqrt(Hz)
  double gyro_random_walk = 3e-5;       // rad/s^2/sqrt(Hz)
  // The densities are multiplied by this: the model ignores vibration,
  // scale factors and the trajectory's own sampling.
  double inflation = 2.0;
};

struct ImuState {
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();  // world_R_imu
  Eigen::Vector3d position = Eigen::Vector3d::Zero();      // of the IMU, world
  Eigen::Vector3d velocity = Eigen::Vector3d::Zero();
  Eigen::Vector3d gyro_bias = Eigen::Vector3d::Zero();
  Eigen::Vector3d accel_bias = Eigen::Vector3d::Zero();
  Eigen::Vector3d gravity{0.0, 0.0, -9.80665};
  double time = 0.0;  // LiDAR clock
};

class ImuFilter {
 public:
  ImuFilter(const ImuNoise& noise, const Pose& lidar_from_imu);

  // Starts the filter at `state` with these standard deviations.
  void start(const ImuState& state, double rotation_sigma, double position_sigma,
             double velocity_sigma, double gyro_bias_sigma, double accel_bias_sigma,
             double gravity_sigma_rad);
  bool started() const { return started_; }

  // Integrates the samples (times on the LiDAR clock, increasing; sample k
  // held over [t_k, t_k+1)) from the state's time to `time`; the last sample
  // is held to `time`.
  void propagate(const std::vector<io::ImuSample>& samples, double time);

  // The LiDAR's pose (world_T_lidar) and its 6x6 covariance in the ICP's
  // coordinates (translation, then world rotation about the sensor).
  Pose lidar_pose() const;
  Matrix6d lidar_covariance() const;

  // Update by a registration that fused lidar_pose()/lidar_covariance()
  // (scaled by prior_scale) as its prior and found `registered` with the
  // scan's own information `scan_information` (scaled likewise). With a
  // zero information, the registration counts as a pose measurement with
  // the given sigmas.
  void update(const Pose& registered, const Matrix6d& scan_information);
  void update_pose(const Pose& registered, double translation_sigma, double rotation_sigma);
  // After a frame the IMU could not serve: the pose becomes `registered`,
  // the velocity the LiDAR's over `dt`, their uncertainty grows.
  void reset_to(const Pose& registered, const Eigen::Vector3d& lidar_velocity, double time);

  // How far the last update moved the predicted LiDAR pose, in the
  // prediction's own sigmas (d^T A^-1 d, 6 degrees of freedom): a residual
  // that grows when the model is wrong (a lever arm off, a clock offset).
  double last_prediction_chi2() const { return last_chi2_; }

  const ImuState& state() const { return state_; }
  const ImuCovariance& covariance() const { return covariance_; }

 private:
  void step(const Eigen::Vector3d& gyro, const Eigen::Vector3d& accel, double dt);
  Eigen::Matrix<double, 3, 2> gravity_basis() const;
  Eigen::Matrix<double, 6, kImuStates> lidar_jacobian() const;
  void inject(const ImuStateVector& delta);

  ImuNoise noise_;
  Pose lidar_from_imu_;
  Pose imu_from_lidar_;
  ImuState state_;
  ImuCovariance covariance_ = ImuCovariance::Identity();
  bool started_ = false;
  double last_chi2_ = 0.0;
};

}  // namespace waymark::odometry
