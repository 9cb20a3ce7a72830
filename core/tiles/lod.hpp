#pragma once
// Levels of detail as a voxel pyramid. Level 0 keeps one point per coarse
// voxel; each finer level adds one point for every finer voxel the coarser
// levels left empty; the last level holds the remaining points, thinned to
// one per voxel of the map's resolution (or all of them when it is 0). So
// levels 0..l together approximate a voxel sampling at the size of level l,
// and all levels together are the map at its resolution, each point stored
// once. The resolution is what keeps overlapping keyframes (a surface seen
// from tens of poses) from multiplying the tile points. A level of fewer
// than 256 points joins the next coarser level (finest first): its own tile
// would cost more in stream headers and entropy tables than a viewer saves
// by not fetching it, and a denser coarse level still keeps its error.
#include <cstdint>
#include <string>
#include <vector>

#include "cloud/point_cloud.hpp"

namespace waymark::tiles {

struct LodConfig {
  // Voxel edge of each thinned level, coarsest first, strictly decreasing.
  // The full-density level comes after these, so there are size() + 1 levels.
  std::vector<double> voxel_m{1.0, 0.25};
  // Voxel of the finest level (0: every keyframe point is kept); smaller
  // than the last thinned level.
  double resolution_m = 0.0;

  int levels() const { return static_cast<int>(voxel_m.size()) + 1; }
};

// Marks points the map's resolution leaves out of every level.
constexpr std::uint8_t kDroppedLevel = 0xFF;

// Throws InputError naming `source` unless the voxel sizes are finite,
// positive, strictly decreasing and few enough for kMaxLevels, and the
// resolution is 0 or finite, positive and below the last voxel size.
void check_lod_config(const LodConfig& config, const std::string& source);

// The level of each point of `cloud` (kDroppedLevel: not kept). Voxels are anchored at
// `grid_origin` (a cell corner, so neighbouring tiles thin consistently). Within a voxel the point
// nearest its centre is kept (ties: the lower index), so the result does not depend on the order
// the points were gathered in, except for exact ties.
std::vector<std::uint8_t> assign_levels(const PointCloud& cloud, const LodConfig& config,
                                        const Vec3d& grid_origin);

}  // namespace waymark::tiles
