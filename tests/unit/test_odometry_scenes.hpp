#pragma once
// Synthetic scans for the odometry tests: a spinning LiDAR ray-cast against
// axis-aligned boxes (a room or corridor seen from inside, obstacles seen
// from outside), with range noise and per-point time, optionally moving
// during the sweep. Small and exact, so tests know the true poses.
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <random>
#include <vector>

#include "cloud/point_cloud.hpp"
#include "odometry/odometry.hpp"
#include "odometry/se3.hpp"

namespace waymark::test {

struct Box {
  Eigen::Vector3d min;
  Eigen::Vector3d max;
  bool enclosing = false;  // the sensor is inside: rays hit its inner walls
};

struct Scene {
  std::vector<Box> boxes;
};

// A 40 x 30 x 8 m hall with pillars and blocks that pin down all six
// degrees of freedom.
inline Scene hall_scene() {
  Scene s;
  s.boxes.push_back({{-20, -15, -1.5}, {20, 15, 6.5}, true});
  const double pillars[][2] = {{5, 4}, {-6, 7}, {9, -6}, {-10, -5}, {14, 8}, {-3, -9}};
  for (const auto& p : pillars) {
    s.boxes.push_back({{p[0] - 0.4, p[1] - 0.4, -1.5}, {p[0] + 0.4, p[1] + 0.4, 6.5}, false});
  }
  s.boxes.push_back({{2, -4, -1.5}, {4.5, -2.5, 0.2}, false});
  s.boxes.push_back({{-8, 2, -1.5}, {-6.5, 4, 1.0}, false});
  s.boxes.push_back({{11, 1, -1.5}, {12, 3.5, 2.5}, false});
  return s;
}

// A furnished 5 x 4 x 2.6 m room for the hand-held depth-camera profile.
inline Scene room_scene() {
  Scene s;
  s.boxes.push_back({{-2.5, -2.0, -1.2}, {2.5, 2.0, 1.4}, true});
  s.boxes.push_back({{1.2, -1.9, -1.2}, {2.4, -1.0, -0.45}, false});   // a table
  s.boxes.push_back({{-2.4, 0.8, -1.2}, {-1.9, 1.9, 0.8}, false});     // a shelf
  s.boxes.push_back({{0.3, 1.2, -1.2}, {0.8, 1.7, -0.7}, false});      // a box
  s.boxes.push_back({{2.0, 0.2, -0.6}, {2.5, 1.0, 0.3}, false});       // a cabinet on the wall
  s.boxes.push_back({{-1.0, -2.0, -0.2}, {-0.2, -1.85, 0.9}, false});  // a picture frame
  s.boxes.push_back({{1.4, 1.1, -1.2}, {1.9, 1.6, -0.3}, false});      // a chair
  s.boxes.push_back({{0.9, -0.2, -1.2}, {1.1, 0.0, 1.4}, false});      // a pillar
  s.boxes.push_back({{-0.6, 1.85, 0.0}, {0.4, 2.0, 0.7}, false});      // a notice board
  return s;
}

// A long corridor along x, 3 m wide and 3 m high: nothing fixes motion along x.
inline Scene corridor_scene() {
  Scene s;
  s.boxes.push_back({{-400, -1.5, -1.5}, {400, 1.5, 1.5}, true});
  return s;
}

// The same corridor closed at x = -2 m by an end wall: walked away from,
// the wall is all that fixes the axis until it falls out of range.
inline Scene closed_corridor_scene() {
  Scene s;
  s.boxes.push_back({{-2, -1.5, -1.5}, {400, 1.5, 1.5}, true});
  return s;
}

// Distance along the ray to the nearest surface, or infinity.
inline double cast(const Scene& scene, const Eigen::Vector3d& origin, const Eigen::Vector3d& dir) {
  double best = std::numeric_limits<double>::infinity();
  for (const Box& b : scene.boxes) {
    double t_near = -std::numeric_limits<double>::infinity();
    double t_far = std::numeric_limits<double>::infinity();
    bool miss = false;
    for (int a = 0; a < 3; ++a) {
      if (std::abs(dir[a]) < 1e-12) {
        if (origin[a] < b.min[a] || origin[a] > b.max[a]) miss = true;
        continue;
      }
      double t0 = (b.min[a] - origin[a]) / dir[a];
      double t1 = (b.max[a] - origin[a]) / dir[a];
      if (t0 > t1) std::swap(t0, t1);
      t_near = std::max(t_near, t0);
      t_far = std::min(t_far, t1);
    }
    if (miss || t_near > t_far) continue;
    const double t = b.enclosing ? t_far : t_near;
    if (t > 1e-6) best = std::min(best, t);
  }
  return best;
}

struct ScannerModel {
  int rows = 32;
  int cols = 1024;
  double min_elevation_deg = -25.0;
  double max_elevation_deg = 15.0;
  double max_range = 80.0;
  double noise_m = 0.01;
  double sweep_s = 0.1;
  double horizontal_fov_deg = 360.0;  // less: a camera looking along +x
};

// A hand-held depth camera (the solid-state profile's sensor), 160x120 over
// 70 x 54 degrees, 5 m range.
inline ScannerModel depth_camera() {
  ScannerModel cam;
  cam.rows = 120;
  cam.cols = 160;
  cam.min_elevation_deg = -27.0;
  cam.max_elevation_deg = 27.0;
  cam.horizontal_fov_deg = 70.0;
  cam.max_range = 5.0;
  cam.noise_m = 0.003;
  return cam;
}

// One sweep. The sensor pose at sweep fraction s is start * exp(s * twist)
// (world_T_sensor); each point is in the sensor frame at its own firing
// time, with per-point time relative to the sweep start, like a raw driver.
inline PointCloud scan(const Scene& scene, const odometry::Pose& start,
                       const odometry::Vector6d& twist, const ScannerModel& model, unsigned seed,
                       double timestamp) {
  PointCloud cloud;
  cloud.enable(kTime | kRing);
  cloud.timestamp = timestamp;
  std::mt19937 random(seed);
  std::normal_distribution<double> noise(0.0, model.noise_m);
  for (int c = 0; c < model.cols; ++c) {
    const double s = static_cast<double>(c) / model.cols;
    const odometry::Pose pose = start * odometry::se3_exp(s * twist);
    // Clockwise from behind, as the range image expects a sweep to run (or
    // across the camera's field of view).
    const double fov = model.horizontal_fov_deg * std::numbers::pi / 180.0;
    const double azimuth = model.horizontal_fov_deg >= 360.0
                               ? std::numbers::pi - 2.0 * std::numbers::pi * s
                               : fov / 2.0 - fov * s;
    for (int r = 0; r < model.rows; ++r) {
      const double elevation =
          (model.min_elevation_deg +
           (model.max_elevation_deg - model.min_elevation_deg) * r / (model.rows - 1)) *
          std::numbers::pi / 180.0;
      const Eigen::Vector3d dir_sensor(std::cos(elevation) * std::cos(azimuth),
                                       std::cos(elevation) * std::sin(azimuth),
                                       std::sin(elevation));
      const Eigen::Vector3d dir_world = pose.linear() * dir_sensor;
      const double range = cast(scene, pose.translation(), dir_world);
      if (!(range < model.max_range)) continue;
      const double measured = range + noise(random);
      cloud.xyz.push_back((dir_sensor * measured).cast<float>());
      cloud.time.push_back(s * model.sweep_s);
      cloud.ring.push_back(static_cast<std::uint16_t>(r));
    }
  }
  return cloud;
}

// An instantaneous sweep at `pose` (no per-point time: nothing to deskew,
// whatever the sensor did between scans).
inline PointCloud scan_at(const Scene& scene, const odometry::Pose& pose, const ScannerModel& model,
                          unsigned seed, double timestamp = 0.0) {
  PointCloud cloud = scan(scene, pose, odometry::Vector6d::Zero(), model, seed, timestamp);
  cloud.fields &= ~static_cast<std::uint32_t>(kTime);
  cloud.time.clear();
  return cloud;
}

inline odometry::Pose pose_xyz_yaw(double x, double y, double z, double yaw_deg) {
  odometry::Pose p = odometry::Pose::Identity();
  p.linear() = Eigen::AngleAxisd(yaw_deg * std::numbers::pi / 180.0, Eigen::Vector3d::UnitZ())
                   .toRotationMatrix();
  p.translation() = Eigen::Vector3d(x, y, z);
  return p;
}

inline double translation_error(const odometry::Pose& a, const odometry::Pose& b) {
  return (a.inverse() * b).translation().norm();
}

inline double rotation_error_deg(const odometry::Pose& a, const odometry::Pose& b) {
  return odometry::rotation_angle(a.inverse() * b) * 180.0 / std::numbers::pi;
}

// The spinning profile on the synthetic scenes' 32 x 1024 sensor, with a
// 0.5 m map voxel for their small rooms.
inline odometry::OdometryConfig small_spinning_config() {
  odometry::OdometryConfig c = odometry::OdometryConfig::spinning();
  c.voxel_size_m = 0.5;
  c.range_image.rows = 32;
  c.range_image.cols = 1024;
  return c;
}

}  // namespace waymark::test
