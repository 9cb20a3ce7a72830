#pragma once
// Refinement of a similarity by aligning the two smoothed surfaces (height
// maps) rather than points: the source's smoothed heights on a grid are
// moved into the target and pulled onto the target's surface smoothed
// alike, with the surface gradient giving the horizontal pull. Edges and
// slopes of the smoothed surfaces locate the clouds horizontally where the
// raw points are too sparse for local planes (a point every 15 m), and the
// same smoothing on both sides keeps it unbiased. Runs coarse to fine over
// the smoothing; a point-to-plane stage (refine.hpp) may follow for dense
// clouds.
#include <string>

#include "aerial/height_map_features.hpp"
#include "aerial/similarity_ransac.hpp"

namespace waymark::aerial {

struct SurfaceRefineOptions {
  // Smoothing stages, in point spacings of the sparser cloud, coarse first.
  std::vector<double> smoothing_spacings = {4.0, 2.0, 1.0};
  int iterations_per_stage = 12;
  std::size_t samples = 20000;  // grid samples over the source footprint
};

struct SurfaceRefineResult {
  Similarity model;
  bool ok = false;  // every stage had enough samples to solve
  int iterations = 0;
  std::size_t samples = 0;  // used in the last iteration
  double rms = 0.0;         // height residual of the last stage, target units
};

SurfaceRefineResult refine_surfaces(const HeightMapFeatures& source,
                                    const HeightMapFeatures& target, const Similarity& initial,
                                    const SurfaceRefineOptions& options = {});

}  // namespace waymark::aerial
