#pragma once
// Height-map features of one cloud: the raster, its scale space, the
// detected keypoints and their log-polar Fourier descriptors, with the
// raster resolution and the detector's noise floor chosen from the cloud
// itself (its point spacing and noise), so two clouds in different units
// and densities give comparable features.
#include <Eigen/Core>
#include <vector>

#include "aerial/descriptor.hpp"
#include "aerial/height_map.hpp"
#include "aerial/keypoints.hpp"
#include "aerial/matching.hpp"

namespace waymark::aerial {

struct FeatureOptions {
  double cell_spacings = 1.5;     // raster cell, in point spacings
  double min_raster_cells = 120;  // across the cloud's shorter side (sparse clouds get finer cells)
  int fill_radius = 4;            // cells; at least two point spacings
  KeypointOptions keypoints;
  DescriptorOptions descriptor;
};

struct HeightMapFeatures {
  double spacing = 0.0;  // point spacing, cloud units
  HeightMap map;
  ScaleSpace space;
  std::size_t detected = 0;         // keypoints before description
  std::vector<Keypoint> keypoints;  // the described ones, parallel to descriptors
  DescriptorSet descriptors;

  // 3D position of keypoint i: horizontal from the raster, height from the
  // cloud's height map there.
  Eigen::Vector3d position(std::size_t i) const;
  // The keypoint's scale in cloud units.
  double scale(std::size_t i) const { return keypoints[i].sigma * map.cell; }
};

HeightMapFeatures extract_features(const std::vector<Eigen::Vector3d>& points,
                                   const FeatureOptions& options = {});

// The raster and its scale space only (no keypoints): what verification needs.
HeightMapFeatures build_surface(const std::vector<Eigen::Vector3d>& points,
                                const FeatureOptions& options = {});

// How well two clouds' surfaces agree under `model` (source -> target): the
// source's smoothed heights on a grid over its footprint, moved into the
// target and compared with the target's surface smoothed alike (both at
// about two point spacings of the sparser cloud, so independent samplings
// of the same ground look the same), as the correlation left after removing
// the best plane from each (a plain slope matches any slope). Near 1 when
// the surfaces line up, near 0 for a wrong placement or a featureless area.
// `overlap` gets the number of grid samples compared; under 20 gives 0.
double surface_correlation(const HeightMapFeatures& source, const HeightMapFeatures& target,
                           const Similarity& model, std::size_t& overlap);

}  // namespace waymark::aerial
