#pragma once
// Log-polar descriptors of height-map keypoints, made invariant to rotation
// and scale. Around a keypoint the smoothed height and its gradient
// magnitude are sampled on rings whose radii grow geometrically with the
// keypoint's scale; in that (log radius, angle) grid a rotation of the
// raster is a cyclic shift along the angle and a scale error a shift along
// the radius, and the magnitude of the grid's 2D discrete Fourier transform
// does not change under such shifts (the approach of Persad & Armenakis,
// after Kokkinos' scale-invariant descriptors). Each ring is sampled from the
// scale-space level whose blur matches its sample spacing, so outer rings do
// not alias.
#include <vector>

#include "aerial/keypoints.hpp"

namespace waymark::aerial {

struct DescriptorOptions {
  int rings = 16;
  int angles = 32;
  double inner_radius = 0.6;    // keypoint sigmas
  double outer_radius = 8.0;    // keypoint sigmas
  int radial_frequencies = 6;   // |u| < this
  int angular_frequencies = 9;  // 0 <= v < this
  double max_missing = 0.2;     // fraction of samples outside valid data
};

// Length of every descriptor for these options.
int descriptor_size(const DescriptorOptions& options);

// Appends the descriptor of `kp` to `out` and returns true, or returns false
// (leaving `out` unchanged) when too much of its support lies outside data.
bool describe(const ScaleSpace& space, const Keypoint& kp, const DescriptorOptions& options,
              std::vector<float>& out);

}  // namespace waymark::aerial
