#pragma once
// Height maps (2.5D rasters) of gravity-aligned clouds: the top surface per
// cell, the cell size chosen from the cloud's own point density so clouds of
// different units and resolutions give comparable rasters, and small holes
// filled from their rims.
#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "aerial/similarity_ransac.hpp"

namespace waymark::aerial {

// Cell state in a HeightMap.
enum class CellState : std::uint8_t { kEmpty = 0, kObserved = 1, kFilled = 2 };

struct HeightMap {
  int width = 0;
  int height = 0;
  double cell = 1.0;                 // side of a cell, cloud units
  Eigen::Vector2d origin{0.0, 0.0};  // xy of the lower corner of cell (0, 0)
  std::vector<float> z;              // row-major, y * width + x
  std::vector<CellState> state;

  bool empty() const { return width == 0 || height == 0; }
  std::size_t index(int x, int y) const {
    return static_cast<std::size_t>(y) * static_cast<std::size_t>(width) +
           static_cast<std::size_t>(x);
  }
  bool contains(int x, int y) const { return x >= 0 && y >= 0 && x < width && y < height; }
  bool valid(int x, int y) const {
    return contains(x, y) && state[index(x, y)] != CellState::kEmpty;
  }
  // Continuous cell coordinates: cell (i, j) spans [i, i+1) x [j, j+1).
  Eigen::Vector2d to_cell(const Eigen::Vector2d& xy) const { return (xy - origin) / cell; }
  Eigen::Vector2d to_xy(const Eigen::Vector2d& c) const { return origin + c * cell; }
  std::size_t observed_cells() const;
  // Height at continuous cell coordinates (bilinear over valid cells); false
  // where no valid cell is near.
  bool sample(const Eigen::Vector2d& c, double& out) const;
};

// Typical distance between neighbouring points in xy where the cloud has
// data: from the median number of points per occupied cell, so gaps,
// irregular outlines and a few very dense spots (a ground scanner's track)
// do not sway it. 0 for fewer than 2 points.
double point_spacing(const std::vector<Eigen::Vector3d>& points);

// Typical distance of points from the plane through their nearest
// neighbours (median over a sample): the measurement noise on smooth
// surfaces, larger where the cloud is too sparse to resolve its surfaces.
double point_noise(const std::vector<Eigen::Vector3d>& points);

struct RasterOptions {
  double cell = 1.0;               // cell side, cloud units
  int fill_radius = 4;             // cells; see fill_holes
  std::size_t max_cells = 800000;  // the cell grows when the extent would need more
};

// The highest point per cell, then holes up to fill_radius filled.
HeightMap rasterize(const std::vector<Eigen::Vector3d>& points, const RasterOptions& options);

// Fills empty cells that have observed cells within `radius` on at least
// three sides (quadrants) by their inverse-distance mean: holes and the gaps
// between sparse points, but not beyond the cloud's outline.
void fill_holes(HeightMap& map, int radius);

// Correlation of the top-surface heights of `source` moved by `model` and
// `target` over the cells both observe, after removing from each the plane
// that best explains it over that overlap: near 1 when the surfaces line
// up, near 0 for a wrong placement or a featureless area (a plain slope
// matches any other slope, so it must not count). `overlap` gets the
// number of cells compared; under 10 gives 0.
double height_correlation(const std::vector<Eigen::Vector3d>& source, const Similarity& model,
                          const HeightMap& target, std::size_t& overlap);

}  // namespace waymark::aerial
