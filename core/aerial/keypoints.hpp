#pragma once
// Multi-scale keypoints on a height map: a Gaussian scale space built by
// normalised convolution (empty cells carry no weight, so holes and the
// raster border do not bleed in), and blobs found as extrema of the
// scale-normalised determinant of the Hessian over position and scale. The
// detected scale follows the scene, so the same roof or tree crown is found
// at the same physical size in rasters of different resolution and units.
#include <vector>

#include "aerial/height_map.hpp"

namespace waymark::aerial {

struct ScaleSpace {
  int width = 0;
  int height = 0;
  std::vector<double> sigmas;               // blur of each level, cells
  std::vector<std::vector<float>> value;    // smoothed heights per level
  std::vector<std::vector<float>> support;  // smoothed validity (0..1) per level
  double noise = 0.0;  // height noise the detector must beat (set by the caller)

  std::size_t levels() const { return sigmas.size(); }
  // Level whose blur is closest to `sigma` (in log scale).
  int level_for(double sigma) const;
  // Bilinear value and support of level `l` at continuous pixel coordinates
  // (pixel centres at integers). Support 0 outside the raster.
  void sample(int l, double x, double y, float& value, float& support) const;
};

struct ScaleSpaceOptions {
  double sigma0 = 1.0;  // finest blur, cells
  int levels_per_octave = 3;
  double max_sigma = 24.0;  // cells; also limited by the raster size
  // Smooth the hole-filled cells with the observed ones, every cell of the
  // footprint weighted alike. Smoothing the observed cells alone weights the
  // surface by point density: where a cloud is thinned unevenly that shifts
  // its smoothed edges and slopes by about sigma^2 times the density's log
  // gradient, metres at a few point spacings, and biases any alignment of
  // two such surfaces.
  bool filled_as_data = true;
};

ScaleSpace build_scale_space(const HeightMap& map, const ScaleSpaceOptions& options);

struct Keypoint {
  double x = 0.0, y = 0.0;  // pixel coordinates (cell centres at integer + 0.5 in HeightMap terms)
  double sigma = 0.0;       // characteristic scale, cells
  double response = 0.0;    // scale-normalised det(Hessian)
  double contrast = 0.0;    // scale-normalised Laplacian, height units
  int polarity = 0;         // +1 a bump (roof, crown), -1 a pit
  int level = 0;
};

struct KeypointOptions {
  int max_keypoints = 400;
  // A blob must stand out this many noise sigmas (scale-normalised
  // Laplacian against ScaleSpace::noise).
  double min_contrast_noise = 1.0;
  double min_support = 0.9;    // validity around the blob at twice its scale
  double border_sigmas = 2.0;  // keypoints keep this many scales from the raster edge
};

std::vector<Keypoint> detect_keypoints(const ScaleSpace& space, const KeypointOptions& options);

}  // namespace waymark::aerial
