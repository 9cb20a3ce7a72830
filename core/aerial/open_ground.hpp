#pragma once
// The street network as both a UAV cloud and a street-level LiDAR map see
// it: where the ground is open. A map accumulated from a car-mounted
// scanner holds the street corridors (ground, trees, cars, the foot of the
// walls) and nothing of the building blocks, so its height map shares little
// with a UAV's, whose blocks are roofs. Both do show the same outline of
// open ground: the UAV as cells near its local ground, the street map as
// cells where it saw ground, bounded by the wall feet (cells rising sharply).
//
// Each cloud becomes a raster of open / closed cells and then a pseudo-cloud
// whose height is the signed distance to the open/closed boundary (positive
// in the open, in cloud units, so a similarity between the clouds is also
// one between their distance fields). The height-map method aligns those
// (scale and heading from the log-polar descriptors, RANSAC, surface
// correlation), the ground heights then give the vertical part and the tilt,
// and a check that the open cells of the street map land on open cells of the
// UAV raster, well beyond chance, guards the answer.
#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "aerial/similarity.hpp"

namespace waymark::aerial {

enum class GroundCell : std::uint8_t { kUnknown = 0, kOpen = 1, kClosed = 2 };

struct OpenGroundOptions {
  // Side of the morphological ground estimate (an opening of the lowest
  // heights), cloud units: wider than a building, narrower than the terrain's
  // bends. Source units are unknown but within a factor of a few of metres.
  double ground_window = 40.0;
  double open_height = 1.2;  // a cell is open when this close to the ground
  double edge_rise = 2.0;    // street map: a cell rising this much holds a wall foot or a trunk
  double min_open_agreement = 0.85;  // street-map open cells on UAV open cells
  double min_margin = 0.25;          // above the UAV's own open fraction (chance)
};

struct GroundRaster {
  int width = 0, height = 0;
  double cell = 1.0;
  Eigen::Vector2d origin{0.0, 0.0};  // xy of the lower corner of cell (0, 0)
  std::vector<GroundCell> cells;     // row-major
  std::vector<float> ground;         // ground estimate, NaN where none
  std::vector<float> distance;       // signed distance to the boundary, cloud units (NaN: unknown)

  std::size_t index(int x, int y) const {
    return static_cast<std::size_t>(y) * static_cast<std::size_t>(width) +
           static_cast<std::size_t>(x);
  }
  // Cell holding xy, or -1 outside.
  long cell_at(const Eigen::Vector2d& xy) const;
  std::size_t count(GroundCell c) const;
  // Pseudo-cloud: one point per classified cell, (centre x, centre y, distance).
  std::vector<Eigen::Vector3d> distance_points() const;
};

// A cloud seen from above (UAV): open where its top surface is near the ground.
GroundRaster aerial_ground_raster(const std::vector<Eigen::Vector3d>& points, double cell,
                                  const OpenGroundOptions& options = {});

// A cloud seen from the street: open where it saw ground and nothing rising,
// closed where the cell rises (walls, trunks) or only high points were seen.
GroundRaster street_ground_raster(const std::vector<Eigen::Vector3d>& points, double cell,
                                  const OpenGroundOptions& options = {});

struct OpenAgreement {
  double open = 0.0;    // fraction of the target's open cells on source open cells
  double chance = 0.0;  // the source's open fraction over all its classified cells
  std::size_t compared = 0;
};

// Moves the target's classified cells into the source raster by the inverse
// of `model` (source -> target) and counts how many open ones land on open.
OpenAgreement open_agreement(const GroundRaster& source, const GroundRaster& target,
                             const Similarity& model);

// Ground-height pairs under a horizontal model: each source cell with a
// ground estimate, at its ground height, against the target's ground where
// the model puts it. For the 3D fit of the vertical shift and the tilt.
void ground_pairs(const GroundRaster& source, const GroundRaster& target, const Similarity& model,
                  std::vector<Eigen::Vector3d>& source_points,
                  std::vector<Eigen::Vector3d>& target_points);

}  // namespace waymark::aerial
