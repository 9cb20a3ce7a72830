#pragma once
// Motion compensation of spinning scans. A point measured at sweep fraction
// s (0 = first point, 1 = last) is moved to where it would have been seen at
// the reference instant, assuming the sensor moves at constant velocity with
// the motion of the previous frame. The fraction comes from per-point time
// when the scan has it, or from the azimuth around the sweep where it does not.
#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "cloud/point_cloud.hpp"
#include "odometry/se3.hpp"

namespace waymark::odometry {

enum class DeskewMode {
  kAuto,  // per-point time when present, otherwise none
  kOff,
  kTime,     // per-point time (a scan without it is not deskewed)
  kAzimuth,  // azimuth around the sweep, starting at the first point
};

struct DeskewConfig {
  DeskewMode mode = DeskewMode::kAuto;
  // Sweep duration over the frame interval, used when timestamps cannot tell
  // (1 for a sensor whose sweeps follow each other back to back).
  double sweep_fraction = 1.0;
  bool clockwise = true;  // sweep direction seen from above (Velodyne, Ouster: clockwise)
  // Sweep fraction the deskewed scan (and so its pose) refers to: 0 is the
  // sweep start, the instant per-point times count from and the simulator's
  // ground truth uses.
  double reference = 0.0;
  // Sweep fraction registration deskews to and solves the pose at (< 0: at
  // `reference`); the reported pose is then moved to `reference` along the
  // motion found. Where time runs with elevation (a row-scanned depth
  // camera), a velocity error in deskewing to the first row shifts the whole
  // frame and the next prediction carries the error on: the simulated l515
  // walk's frames were off by up to 6 cm, oscillating with the steps. At
  // mid-sweep the same error only shears the frame about its middle.
  double register_at = -1.0;
};

struct SweepTiming {
  std::vector<float> fractions;  // per index, in [0, 1]; empty: nothing to deskew
  double duration_s = 0.0;       // from per-point time, 0 when unknown
};

// Sweep fraction of cloud point indices[k], by the configured mode.
SweepTiming sweep_timing(const PointCloud& cloud, const std::vector<std::uint32_t>& indices,
                         const DeskewConfig& config);

// Deskews points[k] (sensor frame) measured at fractions[k]; `sweep_motion`
// is the sensor's motion over the whole sweep (previous^-1 * current).
void deskew_points(std::vector<Eigen::Vector3f>& points, const std::vector<float>& fractions,
                   const Pose& sweep_motion, double reference);

}  // namespace waymark::odometry
