#pragma once
// Internals of the segmenter shared by its stages (not a public header).
#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <vector>

#include "segment/segment.hpp"

namespace waymark::segment::detail {

// Per-pixel flags.
enum PixelFlag : std::uint8_t {
  kGroundPixel = 1u << 0,
  kSteepBelow = 1u << 1,  // the link to the next filled pixel below is a vertical one
  kSteepAbove = 1u << 2,  // ... to the next filled pixel above
  kWallSeed = 1u << 3,    // a line inlier
  kWallPixel = 1u << 4,   // seed or buffered
  kRough = 1u << 5,
  kIsolated = 1u << 6,
  kTallStack = 1u << 7,  // in a vertical stack as tall as a wall's, or leaving the view upwards
};

// A plane z = a + b x + c y over one polar cell of the surface.
struct SurfacePlane {
  float a = 0.0f, b = 0.0f, c = 0.0f;
  bool fitted = false;
  float height(float x, float y) const { return a + b * x + c * y; }
};

// Polar cells: azimuth sectors by range bands.
struct SurfaceGrid {
  static constexpr int kSectors = 32;
  static constexpr int kBands = 8;
  std::array<SurfacePlane, kSectors * kBands> planes;
  static int band_of(float rho);
  // Sectors follow the image's columns (column 0 looks backwards).
  static int sector_of(int col, int cols) { return col * kSectors / cols; }
  const SurfacePlane& plane_at(int col, int cols, float rho) const {
    return planes[static_cast<std::size_t>(sector_of(col, cols) * kBands + band_of(rho))];
  }
};

// A line in the horizontal plane.
struct Line2 {
  float px = 0.0f, py = 0.0f;  // a point on the line
  float nx = 0.0f, ny = 0.0f;  // unit normal
  float distance(float x, float y) const { return std::fabs((x - px) * nx + (y - py) * ny); }
  // Position along the line (direction (ny, -nx)).
  float along(float x, float y) const { return ny * x - nx * y; }
};

// A wall line whose face stands in the water (a revetment, a quay wall):
// where it was seen along the line, from lo to hi.
struct BankLine {
  Line2 line;
  float lo = 0.0f, hi = 0.0f;
};

// The scan as a range image in the levelled sensor frame. Row 0 is the
// lowest beam; column 0 looks backwards and columns run clockwise.
struct ScanImage {
  int rows = 0;
  int cols = 0;
  float column_angle = 0.0f;           // radians per column
  std::vector<float> row_spacing;      // radians to the next row up (last: the one below)
  std::vector<Eigen::Vector3f> q;      // levelled points, one per point of the scan
  std::vector<std::int32_t> pixel_of;  // per point: its pixel, or -1
  std::vector<std::int32_t> winner;    // per pixel: nearest point, or -1
  std::vector<float> rho;              // per pixel: horizontal range of the winner
  std::vector<float> z;                // per pixel: height of the winner
  std::vector<float> range;            // per pixel: range of the winner
  std::vector<std::uint8_t> flags;
  std::vector<std::uint8_t> foot_at_water;  // water surface only: in a stack standing in the water

  std::size_t at(int row, int col) const {
    return static_cast<std::size_t>(row) * static_cast<std::size_t>(cols) +
           static_cast<std::size_t>(col);
  }
  bool filled(std::size_t p) const { return winner[p] >= 0; }
  int col_of(std::size_t p) const { return static_cast<int>(p % static_cast<std::size_t>(cols)); }
  // Height of pixel p's point above a surface.
  float height_above(std::size_t p, const SurfaceGrid& grid) const;
};

// The water surface in the levelled sensor frame. The scan's levelling makes
// the sensor's spin axis vertical, but the hull's pitch and roll tilt that
// axis against the water: half a degree is 0.9 m at 100 m.
struct WaterPlane {
  float level = 0.0f;    // height under the sensor
  float slope_x = 0.0f;  // rise per metre forward (+x)
  float slope_y = 0.0f;  // ... to the left (+y)
  float height(float x, float y) const { return level + slope_x * x + slope_y * y; }
};

// Noise-derived tolerances, from the profile and the scan's geometry.
struct Tolerances {
  float link_noise = 0.0f;     // 3 sigma of a height difference between two returns
  float steep_max_rho = 0.0f;  // horizontal step still inside a vertical stack (strict)
  float stack_max_rho = 0.0f;  // ... tolerant, for the stack's extent (window recesses)
  float line_sigma = 0.0f;     // robust spread a wall line may have (foliage has more)
};
Tolerances tolerances_for(const SegmentProfile& profile);

// Stage 1: ground pixels by the column walk, then the planes per cell.
void mark_ground(const SegmentProfile& profile, const Tolerances& tol, ScanImage& image);
void fit_surface(const SegmentProfile& profile, const ScanImage& image, SurfaceGrid& grid,
                 std::vector<float>& scratch_a, std::vector<float>& scratch_b);
// The water plane through the surface pixels near the sensor's water level
// (boat profile).
WaterPlane fit_water(const SegmentProfile& profile, const ScanImage& image,
                     std::vector<float>& scratch);
// Stage 2: vertical stacks, line extraction per scan line, buffering.
// water: the boat's, sensor frame (a face hanging above the clearance over
// it is a bridge's, not a wall); ignored without a water surface.
void measure_stacks(const SegmentProfile& profile, const Tolerances& tol, const SurfaceGrid& grid,
                    const WaterPlane& water, ScanImage& image);
// banks: the lines of faces standing in the water (water surface only).
void mark_walls(const SegmentProfile& profile, const Tolerances& tol, ScanImage& image,
                std::vector<BankLine>& banks);
// Stage 4: roughness and isolated pixels.
void mark_texture(const SegmentProfile& profile, const Tolerances& tol, ScanImage& image);

}  // namespace waymark::segment::detail
