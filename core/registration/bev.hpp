#pragma once
// Bird's-eye-view coarse registration for clouds whose gravity is roughly
// known (z up, roll/pitch within a few degrees): ground-vehicle scans metres
// apart, where keypoints seen from two places no longer repeat.
//
// Yaw first, without the translation: the histogram of the horizontal
// directions of vertical-surface normals (walls, poles, parked cars) does not
// change when the sensor moves, only rotates with it, so a circular
// correlation of the two histograms gives yaw candidates (modulo 180 degrees:
// a wall's normal has no sign). Then, for each candidate yaw and its opposite,
// translation by phase correlation of height-range rasters (max - min height
// per cell: walls and poles bright, ground dark). The sharpest correlation
// peaks become 4-DoF poses, to be refined in 3D and judged by the caller.
#include <Eigen/Core>
#include <complex>
#include <cstdint>
#include <vector>

#include "registration/point_grid.hpp"

namespace waymark::registration {

struct BevOptions {
  float cell_m = 0.5f;
  int size = 256;        // raster cells per side (a power of two)
  float crop_m = 48.0f;  // points within this horizontal distance of the centre
  float max_shift_m = 40.0f;
  int yaw_peaks = 4;                // histogram peaks tried (each also turned by 180 degrees)
  int candidates = 3;               // poses returned, sharpest first
  float vertical_normal_z = 0.35f;  // |n_z| below this: a vertical surface
};

struct BevCandidate {
  Eigen::Matrix4d transform = Eigen::Matrix4d::Identity();  // T_target_source
  double sharpness = 0.0;  // correlation peak over the surface's spread
  double yaw_rad = 0.0;
};

// `source_samples` / `target_samples` index points of the grids whose normals
// feed the yaw histogram; every grid point feeds the rasters. Empty when
// either cloud has no vertical structure.
std::vector<BevCandidate> bev_candidates(const PointGrid& source,
                                         const std::vector<std::uint32_t>& source_samples,
                                         const PointGrid& target,
                                         const std::vector<std::uint32_t>& target_samples,
                                         const BevOptions& options = {});

// In-place radix-2 FFT of an n x n row-major array (n a power of two);
// `inverse` applies the 1/n^2 scaling. Exposed for the tests.
void fft2(std::vector<std::complex<float>>& data, int n, bool inverse);

}  // namespace waymark::registration
