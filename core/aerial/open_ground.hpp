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

#include "aerial/similarity_ransac.hpp"

namespace waymark::aerial {

enum class GroundCell : std::uint8_t { kUnknown = 0, kOpen = 1, kClosed = 2 };

// Lengths are metres, the map's (target's) units. The UAV cloud's units are
// unknown until its scale is: the rasters take them in its own units through
// in_source_units(options, scale) with the scale assumed, then estimated.
struct OpenGroundOptions {
  // Side of the morphological ground estimate (an opening of the lowest
  // heights): wider than a building, narrower than the terrain's bends.
  double ground_window = 40.0;
  double open_height = 1.2;  // a cell is open when this close to the ground
  // Scales (target units per source unit) assumed in turn for the source's
  // thresholds until the street outlines align; the answer's own scale then
  // sets them for the final pass.
  std::vector<double> assumed_scales{1.0, 0.5, 2.0};
  // The distance fields' surface correlation only ranks the hypotheses (a
  // field's ramps agree loosely even when right: trees and parked cars close
  // cells in one cloud and not the other); acceptance is the open-cell
  // agreement below.
  double min_field_correlation = 0.5;
  double min_open_agreement = 0.85;  // street-map open cells on UAV open cells
  double min_margin = 0.25;          // above the UAV's own open fraction (chance)
  // Declined as ambiguous when another placement's net evidence reaches this
  // share of the answer's (see placement_ambiguity): the outline repeats.
  double max_runner_up = 0.9;
  double ambiguity_step = 2.0;  // its search grid, metres
};

// The options' lengths in the units of a cloud whose scale (target units per
// its unit) is `scale`.
OpenGroundOptions in_source_units(const OpenGroundOptions& options, double scale);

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

struct PlacementAmbiguity {
  double best = 0.0;                 // net evidence of the model (see placement_ambiguity)
  double runner_up = 0.0;            // of the best other placement
  Eigen::Vector2d offset{0.0, 0.0};  // of that placement from the model, target units
  int quarter_turns = 0;             // and its turn about the target's open cells' centre
};

// Whether the street outline also fits elsewhere (a repeating grid, or a
// map too small or too straight to place): the net evidence (the target's
// open cells landing on source open cells minus those landing on source
// closed cells, on a `step` grid) of the model against every placement
// shifted by up to `reach` and turned by quarter turns. The runner-up is the
// best local maximum of that evidence away from the model's own peak.
PlacementAmbiguity placement_ambiguity(const GroundRaster& source, const GroundRaster& target,
                                       const Similarity& model, double step, double reach);

// Ground-height pairs under a horizontal model: each source cell with a
// ground estimate, at its ground height, against the target's ground where
// the model puts it. For the 3D fit of the vertical shift and the tilt.
void ground_pairs(const GroundRaster& source, const GroundRaster& target, const Similarity& model,
                  std::vector<Eigen::Vector3d>& source_points,
                  std::vector<Eigen::Vector3d>& target_points);

}  // namespace waymark::aerial
