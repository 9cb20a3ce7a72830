// Stage 1 of the segmenter: the ground or water surface. A walk up every
// column of the range image marks ground pixels (ring-wise slope test), then
// a robust plane per polar cell gives every point its height above the surface.
#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>

#include "segment/segment_detail.hpp"

namespace waymark::segment::detail {

namespace {

// Pixels of one column, lowest first, with the links between neighbours.
struct ColumnPixels {
  std::vector<std::size_t> pixel;
  std::vector<int> row;
  std::vector<std::uint8_t> flat_above;   // the link to the next one up is flat
  std::vector<std::uint8_t> tight_above;  // ... advances far less than ground would
  std::vector<float> flat_run_ahead;      // horizontal length of the flat run starting here
  std::vector<float> tight_rise_ahead;    // height the run of tight links starting here climbs
};

constexpr int kMaxRowGap = 3;          // rows a link may skip (dropouts, glass, water)
constexpr float kMaxSlopeRun = 10.0f;  // metres of terrain slope trusted without a return

void collect_column(const ScanImage& image, int col, ColumnPixels& column) {
  column.pixel.clear();
  column.row.clear();
  for (int row = 0; row < image.rows; ++row) {
    const std::size_t p = image.at(row, col);
    if (!image.filled(p)) continue;
    column.pixel.push_back(p);
    column.row.push_back(row);
  }
}

// Steep links (inside a vertical stack) go into the pixel flags; flat links
// and the flat run ahead of each pixel into the column.
void classify_links(const SegmentProfile& profile, const Tolerances& tol, ScanImage& image,
                    ColumnPixels& column) {
  const std::size_t n = column.pixel.size();
  column.flat_above.assign(n, 0);
  column.tight_above.assign(n, 0);
  column.flat_run_ahead.assign(n, 0.0f);
  column.tight_rise_ahead.assign(n, 0.0f);
  const auto slope = static_cast<float>(profile.max_terrain_slope);
  for (std::size_t k = 0; k + 1 < n; ++k) {
    if (column.row[k + 1] - column.row[k] > kMaxRowGap) continue;
    const std::size_t a = column.pixel[k];
    const std::size_t b = column.pixel[k + 1];
    const float d_rho = image.rho[b] - image.rho[a];
    const float d_z = image.z[b] - image.z[a];
    // On level ground below the sensor, rows dtheta apart land r^2 dtheta / |z|
    // apart; a link that advances under a third of that is on something upright.
    float d_theta = 0.0f;
    for (int row = column.row[k]; row < column.row[k + 1]; ++row) d_theta += image.row_spacing[row];
    const float r = image.range[a];
    const float ground_step = d_theta * r * r / std::max(-image.z[a], 0.1f);
    if (image.z[a] < 0.0f && d_rho < ground_step / 3.0f && std::fabs(d_z) > tol.link_noise / 3.0f) {
      column.tight_above[k] = 1;
    }
    if (std::fabs(d_rho) <= tol.steep_max_rho && std::fabs(d_z) >= 2.0f * std::fabs(d_rho)) {
      image.flags[a] |= kSteepAbove;
      image.flags[b] |= kSteepBelow;
    } else if (d_rho > 0.0f && std::fabs(d_z) <= slope * d_rho + tol.link_noise) {
      column.flat_above[k] = 1;
    }
  }
  for (std::size_t k = n; k-- > 1;) {
    const std::size_t a = column.pixel[k - 1];
    const std::size_t b = column.pixel[k];
    if (column.flat_above[k - 1]) {
      column.flat_run_ahead[k - 1] = image.rho[b] - image.rho[a] + column.flat_run_ahead[k];
    }
    if (column.tight_above[k - 1]) {
      column.tight_rise_ahead[k - 1] = image.z[b] - image.z[a] + column.tight_rise_ahead[k];
    }
  }
}

// The ring-wise slope test: from the sensor's foot outwards, a pixel is
// ground while its rise over the last ground pixel stays within the terrain
// slope plus the noise of two returns; a step up to max_step is crossed when
// a flat run of step_flat_run follows (a kerb, not a car roof).
void walk_column(const SegmentProfile& profile, const Tolerances& tol, ScanImage& image,
                 const ColumnPixels& column) {
  const auto slope = static_cast<float>(profile.max_terrain_slope);
  const auto max_step = static_cast<float>(profile.max_step_m);
  const auto flat_run = static_cast<float>(profile.step_flat_run_m);
  // The foot's height is a prior (a hand-held sensor is not held at one
  // height): a quarter of it is allowed on top.
  const float foot_slack = 0.25f * static_cast<float>(profile.sensor_height_m);
  float ref_rho = 0.0f;
  float ref_z = -static_cast<float>(profile.sensor_height_m);
  float slack = foot_slack;
  for (std::size_t k = 0; k < column.pixel.size(); ++k) {
    const std::size_t p = column.pixel[k];
    if (image.flags[p] & (kSteepAbove | kSteepBelow)) continue;
    // Inside an upright structure: both column neighbours crowd it.
    if (k > 0 && column.tight_above[k - 1] && column.tight_above[k]) continue;
    // Over water, the lowest return of a face that climbs higher than a
    // step is the face's foot at the waterline (the water itself seldom
    // returns a beam at a grazing angle): a revetment's, not the surface.
    if (profile.water_surface && column.tight_rise_ahead[k] > max_step) continue;
    const float d_rho = image.rho[p] - ref_rho;
    const float d_z = image.z[p] - ref_z;
    bool ground = false;
    if (d_rho > 0.0f) {
      // Across a long occlusion the terrain's slope is no promise: the rise
      // allowed stops growing after kMaxSlopeRun.
      ground = std::fabs(d_z) <= slope * std::min(d_rho, kMaxSlopeRun) + tol.link_noise + slack;
    } else {
      ground = std::fabs(d_z) <= tol.link_noise;
    }
    if (!ground && std::fabs(d_z) <= max_step + tol.link_noise &&
        column.flat_run_ahead[k] >= flat_run) {
      ground = true;
    }
    if (!ground) continue;
    image.flags[p] |= kGroundPixel;
    ref_rho = image.rho[p];
    ref_z = image.z[p];
    slack = 0.0f;
  }
}

}  // namespace

void mark_ground(const SegmentProfile& profile, const Tolerances& tol, ScanImage& image) {
  ColumnPixels column;
  column.pixel.reserve(static_cast<std::size_t>(image.rows));
  for (int col = 0; col < image.cols; ++col) {
    collect_column(image, col, column);
    classify_links(profile, tol, image, column);
    walk_column(profile, tol, image, column);
  }
}

// ------------------------------------------------------------------ planes

namespace {

// Outer edges of the range bands (the last is open).
constexpr std::array<float, SurfaceGrid::kBands - 1> kBandEdges{4, 7, 11, 16, 23, 33, 50};

struct CellPoints {
  std::vector<float> x, y, z;
  void clear() {
    x.clear();
    y.clear();
    z.clear();
  }
};

// The median of v (reordered), over at most ~256 evenly spread values:
// plenty for a robust scale, and a cell can hold thousands of pixels.
float median_of(std::vector<float>& v) {
  if (v.size() > 512) {
    const std::size_t stride = v.size() / 256;
    std::size_t n = 0;
    for (std::size_t k = 0; k < v.size(); k += stride) v[n++] = v[k];
    v.resize(n);
  }
  auto middle = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), middle, v.end());
  return *middle;
}

// A plane through the cell's ground pixels, robust to the few that are not
// (a median start, then least squares over the points within three robust
// sigmas of the current plane, twice). Too small or too steep a patch gets
// a level plane at its median height.
SurfacePlane robust_plane(const CellPoints& cell, const SegmentProfile& profile, float noise,
                          std::vector<float>& residual) {
  SurfacePlane plane;
  const std::size_t n = cell.z.size();
  if (n < 5) return plane;
  residual.assign(cell.z.begin(), cell.z.end());
  plane.a = median_of(residual);
  plane.fitted = true;
  float lo_x = cell.x[0], hi_x = cell.x[0], lo_y = cell.y[0], hi_y = cell.y[0];
  for (std::size_t k = 1; k < n; ++k) {
    lo_x = std::min(lo_x, cell.x[k]);
    hi_x = std::max(hi_x, cell.x[k]);
    lo_y = std::min(lo_y, cell.y[k]);
    hi_y = std::max(hi_y, cell.y[k]);
  }
  if (n < 10 || std::max(hi_x - lo_x, hi_y - lo_y) < 1.5f) return plane;
  const float cx = 0.5f * (lo_x + hi_x);
  const float cy = 0.5f * (lo_y + hi_y);
  for (int pass = 0; pass < 2; ++pass) {
    residual.resize(n);
    for (std::size_t k = 0; k < n; ++k) {
      residual[k] = std::fabs(cell.z[k] - plane.height(cell.x[k], cell.y[k]));
    }
    const float limit = std::max(3.0f * 1.4826f * median_of(residual), noise);
    Eigen::Matrix3d normal = Eigen::Matrix3d::Zero();
    Eigen::Vector3d rhs = Eigen::Vector3d::Zero();
    for (std::size_t k = 0; k < n; ++k) {
      if (std::fabs(cell.z[k] - plane.height(cell.x[k], cell.y[k])) > limit) continue;
      const Eigen::Vector3d j(1.0, cell.x[k] - cx, cell.y[k] - cy);
      normal += j * j.transpose();
      rhs += j * static_cast<double>(cell.z[k]);
    }
    if (normal(0, 0) < 10.0 || std::fabs(normal.determinant()) < 1e-6) break;
    const Eigen::Vector3d s = normal.ldlt().solve(rhs);
    if (std::hypot(s.y(), s.z()) > 2.0 * profile.max_terrain_slope) break;
    plane.b = static_cast<float>(s.y());
    plane.c = static_cast<float>(s.z());
    plane.a = static_cast<float>(s.x() - s.y() * static_cast<double>(cx) -
                                 s.z() * static_cast<double>(cy));
  }
  return plane;
}

}  // namespace

int SurfaceGrid::band_of(float rho) {
  int band = 0;
  while (band < kBands - 1 && rho >= kBandEdges[static_cast<std::size_t>(band)]) ++band;
  return band;
}

float ScanImage::height_above(std::size_t p, const SurfaceGrid& grid) const {
  const Eigen::Vector3f& v = q[static_cast<std::size_t>(winner[p])];
  return v.z() - grid.plane_at(col_of(p), cols, rho[p]).height(v.x(), v.y());
}

void fit_surface(const SegmentProfile& profile, const ScanImage& image, SurfaceGrid& grid,
                 std::vector<float>& scratch_a, std::vector<float>& scratch_b) {
  static thread_local std::vector<CellPoints> cells(SurfaceGrid::kSectors * SurfaceGrid::kBands);
  for (CellPoints& c : cells) c.clear();
  // Every ground pixel counts towards its cell, but a cell keeps at most
  // about kCellSample of them, evenly spread (the near cells hold
  // thousands; a plane needs a few hundred).
  constexpr std::size_t kCellSample = 160;
  static thread_local std::vector<std::uint32_t> seen(SurfaceGrid::kSectors * SurfaceGrid::kBands);
  // The ground pixels and their cells, found once for both passes.
  static thread_local std::vector<std::pair<std::uint32_t, std::uint16_t>> ground;
  std::fill(seen.begin(), seen.end(), 0u);
  ground.clear();
  for (int row = 0; row < image.rows; ++row) {
    for (int col = 0; col < image.cols; ++col) {
      const std::size_t p = image.at(row, col);
      if (!(image.flags[p] & kGroundPixel)) continue;
      const auto cell_index =
          static_cast<std::uint16_t>(SurfaceGrid::sector_of(col, image.cols) * SurfaceGrid::kBands +
                                     SurfaceGrid::band_of(image.rho[p]));
      ++seen[cell_index];
      ground.emplace_back(static_cast<std::uint32_t>(p), cell_index);
    }
  }
  static thread_local std::vector<std::uint32_t> stride(seen.size());
  static thread_local std::vector<std::uint32_t> counter(seen.size());
  for (std::size_t c = 0; c < seen.size(); ++c) {
    stride[c] = static_cast<std::uint32_t>(std::max<std::size_t>(1, seen[c] / kCellSample));
    counter[c] = 0;
  }
  for (const auto& [p, cell_index] : ground) {
    if (counter[cell_index]++ % stride[cell_index] != 0) continue;
    const Eigen::Vector3f& q = image.q[static_cast<std::size_t>(image.winner[p])];
    CellPoints& c = cells[cell_index];
    c.x.push_back(q.x());
    c.y.push_back(q.y());
    c.z.push_back(q.z());
  }
  const float noise = 3.0f * static_cast<float>(profile.range_sigma_m);
  for (std::size_t cell = 0; cell < cells.size(); ++cell) {
    grid.planes[cell] = robust_plane(cells[cell], profile, noise, scratch_a);
  }
  scratch_b.clear();
  // Cells without ground (behind a car, under a bridge, across a channel)
  // take the plane of the nearest fitted band of their sector, inner first;
  // sectors with none, the sensor's prior surface.
  SurfacePlane prior;
  prior.a = -static_cast<float>(profile.sensor_height_m);
  prior.fitted = true;
  for (int s = 0; s < SurfaceGrid::kSectors; ++s) {
    SurfacePlane* row = &grid.planes[static_cast<std::size_t>(s * SurfaceGrid::kBands)];
    int first = -1;
    for (int b = 0; b < SurfaceGrid::kBands && first < 0; ++b)
      if (row[b].fitted) first = b;
    if (first < 0) {
      for (int b = 0; b < SurfaceGrid::kBands; ++b) row[b] = prior;
      continue;
    }
    for (int b = 0; b < first; ++b) row[b] = row[first];
    for (int b = first + 1; b < SurfaceGrid::kBands; ++b)
      if (!row[b].fitted) row[b] = row[b - 1];
  }
}

}  // namespace waymark::segment::detail

// ------------------------------------------------------------------ water

namespace waymark::segment::detail {

namespace {

// Least squares z = level + sx x + sy y over the surface pixels within `gate`
// of `plane` (and nearer than `max_rho`). The slopes are pulled to zero by a
// prior as strong as kSlopePriorPixels pixels 1 m from the sensor: water seen
// in a narrow wedge (beside a quay) must not tilt the plane across it.
bool refit_water(const ScanImage& image, float max_rho, float gate, WaterPlane& plane) {
  constexpr double kSlopePriorPixels = 20.0;
  constexpr double kMaxSlope = 0.1;  // ~6 deg: more is not a hull's pitch or roll
  Eigen::Matrix3d normal = Eigen::Matrix3d::Zero();
  normal(1, 1) = normal(2, 2) = kSlopePriorPixels;
  Eigen::Vector3d rhs = Eigen::Vector3d::Zero();
  int used = 0;
  for (std::size_t p = 0; p < image.flags.size(); ++p) {
    if (!(image.flags[p] & kGroundPixel) || image.rho[p] > max_rho) continue;
    const Eigen::Vector3f& q = image.q[static_cast<std::size_t>(image.winner[p])];
    if (std::fabs(q.z() - plane.height(q.x(), q.y())) > gate) continue;
    const Eigen::Vector3d j(1.0, static_cast<double>(q.x()), static_cast<double>(q.y()));
    normal += j * j.transpose();
    rhs += j * static_cast<double>(q.z());
    ++used;
  }
  if (used < 10) return false;
  const Eigen::Vector3d s = normal.ldlt().solve(rhs);
  if (!s.allFinite() || std::hypot(s.y(), s.z()) > kMaxSlope) return false;
  plane.level = static_cast<float>(s.x());
  plane.slope_x = static_cast<float>(s.y());
  plane.slope_y = static_cast<float>(s.z());
  return true;
}

}  // namespace

// From a level plane at the median height near the sensor's water level,
// outwards: near pixels first (a tilt moves far water furthest from a level
// guess), then all, each time within a tighter gate of the last plane.
WaterPlane fit_water(const SegmentProfile& profile, const ScanImage& image,
                     std::vector<float>& scratch) {
  WaterPlane plane;
  plane.level = -static_cast<float>(profile.sensor_height_m);
  scratch.clear();
  for (std::size_t p = 0; p < image.flags.size(); ++p) {
    if ((image.flags[p] & kGroundPixel) && std::fabs(image.z[p] - plane.level) < 1.0f)
      scratch.push_back(image.z[p]);
  }
  if (scratch.empty()) return plane;
  auto middle = scratch.begin() + static_cast<std::ptrdiff_t>(scratch.size() / 2);
  std::nth_element(scratch.begin(), middle, scratch.end());
  plane.level = *middle;
  const auto band = static_cast<float>(profile.water_band_m);
  const float noise = 3.0f * static_cast<float>(profile.range_sigma_m);
  constexpr float kInf = std::numeric_limits<float>::infinity();
  const struct {
    float max_rho, gate;
  } passes[] = {{12.0f, band}, {kInf, band}, {kInf, std::max(0.5f * band, 2.0f * noise)}};
  for (const auto& pass : passes) {
    WaterPlane next = plane;
    if (refit_water(image, pass.max_rho, pass.gate, next)) plane = next;
  }
  return plane;
}

}  // namespace waymark::segment::detail
