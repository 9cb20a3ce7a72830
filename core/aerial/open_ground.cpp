#include "aerial/open_ground.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>

namespace waymark::aerial {

namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
constexpr float kInf = std::numeric_limits<float>::infinity();

// Lowest and highest point per cell over the cloud's extent.
struct MinMaxGrid {
  GroundRaster raster;  // geometry only, filled by the callers
  std::vector<float> low, high;
};

MinMaxGrid min_max_grid(const std::vector<Eigen::Vector3d>& points, double cell) {
  MinMaxGrid g;
  GroundRaster& r = g.raster;
  r.cell = cell;
  if (points.empty() || !(cell > 0.0)) return g;
  Eigen::Vector2d lo = points.front().head<2>(), hi = lo;
  for (const auto& p : points) {
    lo = lo.cwiseMin(p.head<2>());
    hi = hi.cwiseMax(p.head<2>());
  }
  r.origin = lo;
  // Bounded so a stray far point cannot ask for a huge raster.
  r.width = std::clamp(static_cast<int>((hi.x() - lo.x()) / cell) + 1, 1, 4000);
  r.height = std::clamp(static_cast<int>((hi.y() - lo.y()) / cell) + 1, 1, 4000);
  const std::size_t n = static_cast<std::size_t>(r.width) * static_cast<std::size_t>(r.height);
  g.low.assign(n, kInf);
  g.high.assign(n, -kInf);
  for (const auto& p : points) {
    const long k = r.cell_at(p.head<2>());
    if (k < 0) continue;
    const auto i = static_cast<std::size_t>(k);
    g.low[i] = std::min(g.low[i], static_cast<float>(p.z()));
    g.high[i] = std::max(g.high[i], static_cast<float>(p.z()));
  }
  r.cells.assign(n, GroundCell::kUnknown);
  r.ground.assign(n, kNaN);
  r.distance.assign(n, kNaN);
  return g;
}

// One pass of a sliding minimum (or maximum, through `better`) of half-width
// `radius` along rows or columns; `none` marks cells without a value.
template <typename Better>
std::vector<float> slide(const std::vector<float>& in, int width, int height, bool rows, int radius,
                         float none, Better better) {
  std::vector<float> out(in.size(), none);
  const int lines = rows ? height : width, length = rows ? width : height;
  for (int line = 0; line < lines; ++line)
    for (int i = 0; i < length; ++i) {
      float best = none;
      for (int j = std::max(0, i - radius); j <= std::min(length - 1, i + radius); ++j) {
        const int x = rows ? j : line, y = rows ? line : j;
        const float v = in[static_cast<std::size_t>(y) * static_cast<std::size_t>(width) +
                           static_cast<std::size_t>(x)];
        if (better(v, best)) best = v;
      }
      const int x = rows ? i : line, y = rows ? line : i;
      out[static_cast<std::size_t>(y) * static_cast<std::size_t>(width) +
          static_cast<std::size_t>(x)] = best;
    }
  return out;
}

// Morphological opening of the lowest heights (erode, then dilate, square
// window): removes anything narrower than the window (buildings, trees),
// keeps the ground, including a plain slope, which an erosion alone would
// lower by half the window's rise.
std::vector<float> ground_estimate(const std::vector<float>& low, int width, int height,
                                   int radius) {
  const auto less = [](float a, float b) { return a < b; };
  const auto more = [](float a, float b) { return a > b && a < kInf; };
  std::vector<float> eroded = slide(low, width, height, true, radius, kInf, less);
  eroded = slide(eroded, width, height, false, radius, kInf, less);
  for (float& v : eroded)
    if (v == kInf) v = -kInf;  // no ground in reach: none to spread
  std::vector<float> opened = slide(eroded, width, height, true, radius, -kInf, more);
  opened = slide(opened, width, height, false, radius, -kInf, more);
  for (float& v : opened)
    if (!std::isfinite(v)) v = kNaN;
  return opened;
}

// Chamfer distance (cells) from every cell to the nearest cell of class `to`.
std::vector<float> chamfer_to(const GroundRaster& r, GroundCell to) {
  const int w = r.width, h = r.height;
  std::vector<float> d(r.cells.size(), kInf);
  for (std::size_t k = 0; k < d.size(); ++k)
    if (r.cells[k] == to) d[k] = 0.0f;
  const float diag = std::sqrt(2.0f);
  const auto relax = [&](int x, int y, int dx, int dy, float step) {
    const int nx = x + dx, ny = y + dy;
    if (nx < 0 || ny < 0 || nx >= w || ny >= h) return;
    float& here = d[r.index(x, y)];
    here = std::min(here, d[r.index(nx, ny)] + step);
  };
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      relax(x, y, -1, 0, 1.0f);
      relax(x, y, 0, -1, 1.0f);
      relax(x, y, -1, -1, diag);
      relax(x, y, 1, -1, diag);
    }
  for (int y = h - 1; y >= 0; --y)
    for (int x = w - 1; x >= 0; --x) {
      relax(x, y, 1, 0, 1.0f);
      relax(x, y, 0, 1, 1.0f);
      relax(x, y, 1, 1, diag);
      relax(x, y, -1, 1, diag);
    }
  return d;
}

// Signed distance to the boundary: positive in the open, negative in the
// closed, half a cell at the boundary itself.
void signed_distance(GroundRaster& r) {
  const std::vector<float> to_closed = chamfer_to(r, GroundCell::kClosed);
  const std::vector<float> to_open = chamfer_to(r, GroundCell::kOpen);
  const auto cell = static_cast<float>(r.cell);
  for (std::size_t k = 0; k < r.cells.size(); ++k) {
    if (r.cells[k] == GroundCell::kOpen && std::isfinite(to_closed[k]))
      r.distance[k] = (to_closed[k] - 0.5f) * cell;
    else if (r.cells[k] == GroundCell::kClosed && std::isfinite(to_open[k]))
      r.distance[k] = -(to_open[k] - 0.5f) * cell;
  }
}

int window_radius(const OpenGroundOptions& options, double cell) {
  return std::max(1, static_cast<int>(std::lround(0.5 * options.ground_window / cell)));
}

}  // namespace

OpenGroundOptions in_source_units(const OpenGroundOptions& options, double scale) {
  OpenGroundOptions out = options;
  if (!(scale > 0.0)) return out;
  out.ground_window = options.ground_window / scale;
  out.open_height = options.open_height / scale;
  return out;
}

long GroundRaster::cell_at(const Eigen::Vector2d& xy) const {
  const Eigen::Vector2d c = (xy - origin) / cell;
  if (!(c.x() >= 0.0 && c.y() >= 0.0 && c.x() < width && c.y() < height)) return -1;
  return static_cast<long>(index(static_cast<int>(c.x()), static_cast<int>(c.y())));
}

std::size_t GroundRaster::count(GroundCell c) const {
  return static_cast<std::size_t>(std::count(cells.begin(), cells.end(), c));
}

std::vector<Eigen::Vector3d> GroundRaster::distance_points() const {
  std::vector<Eigen::Vector3d> out;
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x) {
      const float d = distance[index(x, y)];
      if (std::isnan(d)) continue;
      const Eigen::Vector2d xy = origin + cell * Eigen::Vector2d(x + 0.5, y + 0.5);
      out.emplace_back(xy.x(), xy.y(), d);
    }
  return out;
}

namespace {

// Both rasters: lowest and highest point per cell, the ground under them,
// each observed cell classified by `is_open(low, high, ground)` (heights
// above the ground), then the signed distance to the open/closed boundary.
template <typename IsOpen>
GroundRaster classified_raster(const std::vector<Eigen::Vector3d>& points, double cell,
                               const OpenGroundOptions& options, IsOpen is_open) {
  MinMaxGrid g = min_max_grid(points, cell);
  GroundRaster& r = g.raster;
  if (r.cells.empty()) return r;
  r.ground = ground_estimate(g.low, r.width, r.height, window_radius(options, cell));
  for (std::size_t k = 0; k < r.cells.size(); ++k) {
    if (g.low[k] == kInf || std::isnan(r.ground[k])) continue;  // unseen
    const auto low = static_cast<double>(g.low[k] - r.ground[k]);
    const auto high = static_cast<double>(g.high[k] - r.ground[k]);
    r.cells[k] = is_open(low, high) ? GroundCell::kOpen : GroundCell::kClosed;
  }
  signed_distance(r);
  return r;
}

}  // namespace

GroundRaster aerial_ground_raster(const std::vector<Eigen::Vector3d>& points, double cell,
                                  const OpenGroundOptions& options) {
  // From above the top surface is what is seen: a roof or a canopy closes the cell.
  return classified_raster(points, cell, options,
                           [&](double, double high) { return high < options.open_height; });
}

GroundRaster street_ground_raster(const std::vector<Eigen::Vector3d>& points, double cell,
                                  const OpenGroundOptions& options) {
  // Anything standing above the ground (a wall, a trunk, a car, a canopy)
  // closes the cell, as it does seen from above; low points alone are open.
  return classified_raster(points, cell, options, [&](double low, double high) {
    return low < options.open_height && !(high > options.open_height);
  });
}

OpenAgreement open_agreement(const GroundRaster& source, const GroundRaster& target,
                             const Similarity& model) {
  OpenAgreement a;
  const Similarity back = model.inverse();
  std::size_t open_on_open = 0, target_open = 0;
  for (int y = 0; y < target.height; ++y)
    for (int x = 0; x < target.width; ++x) {
      const GroundCell t = target.cells[target.index(x, y)];
      if (t == GroundCell::kUnknown) continue;
      const Eigen::Vector2d xy = target.origin + target.cell * Eigen::Vector2d(x + 0.5, y + 0.5);
      const auto z = static_cast<double>(target.ground[target.index(x, y)]);
      const Eigen::Vector3d p = back.apply(Eigen::Vector3d(xy.x(), xy.y(), std::isnan(z) ? 0 : z));
      const long k = source.cell_at(p.head<2>());
      if (k < 0) continue;
      const GroundCell s = source.cells[static_cast<std::size_t>(k)];
      if (s == GroundCell::kUnknown) continue;
      ++a.compared;
      if (t != GroundCell::kOpen) continue;
      ++target_open;
      open_on_open += s == GroundCell::kOpen;
    }
  if (a.compared == 0 || target_open == 0) return a;
  a.open = static_cast<double>(open_on_open) / static_cast<double>(target_open);
  // Chance: the source's open share over all its classified cells. (Not
  // over the cells compared: where the street map lies, the right answer
  // makes those mostly open.)
  const std::size_t open = source.count(GroundCell::kOpen);
  a.chance = static_cast<double>(open) / static_cast<double>(std::max<std::size_t>(
                                             1, open + source.count(GroundCell::kClosed)));
  return a;
}

namespace {

// The source raster's classes resampled onto a `step` grid in the target's
// frame: +1 open, -1 closed, 0 unknown or outside.
struct EvidenceGrid {
  Eigen::Vector2d origin{0.0, 0.0};
  double step = 1.0;
  int width = 0, height = 0;
  std::vector<std::int8_t> value;
  int at(int x, int y) const {
    if (x < 0 || y < 0 || x >= width || y >= height) return 0;
    return value[static_cast<std::size_t>(y) * static_cast<std::size_t>(width) +
                 static_cast<std::size_t>(x)];
  }
};

EvidenceGrid evidence_grid(const GroundRaster& source, const Similarity& model, double step) {
  EvidenceGrid g;
  g.step = step;
  Eigen::Vector2d lo(1e300, 1e300), hi(-1e300, -1e300);
  for (const double fx : {0.0, 1.0})
    for (const double fy : {0.0, 1.0}) {
      const Eigen::Vector2d corner =
          source.origin + source.cell * Eigen::Vector2d(fx * source.width, fy * source.height);
      const Eigen::Vector2d xy =
          model.apply(Eigen::Vector3d(corner.x(), corner.y(), 0.0)).head<2>();
      lo = lo.cwiseMin(xy);
      hi = hi.cwiseMax(xy);
    }
  g.origin = lo;
  g.width = std::clamp(static_cast<int>((hi.x() - lo.x()) / step) + 1, 1, 2000);
  g.height = std::clamp(static_cast<int>((hi.y() - lo.y()) / step) + 1, 1, 2000);
  g.value.assign(static_cast<std::size_t>(g.width) * static_cast<std::size_t>(g.height), 0);
  const Similarity back = model.inverse();
  for (int y = 0; y < g.height; ++y)
    for (int x = 0; x < g.width; ++x) {
      const Eigen::Vector2d xy = lo + step * Eigen::Vector2d(x + 0.5, y + 0.5);
      const long k = source.cell_at(back.apply(Eigen::Vector3d(xy.x(), xy.y(), 0.0)).head<2>());
      if (k < 0) continue;
      const GroundCell c = source.cells[static_cast<std::size_t>(k)];
      g.value[static_cast<std::size_t>(y) * static_cast<std::size_t>(g.width) +
              static_cast<std::size_t>(x)] = c == GroundCell::kOpen     ? 1
                                             : c == GroundCell::kClosed ? -1
                                                                        : 0;
    }
  return g;
}

}  // namespace

PlacementAmbiguity placement_ambiguity(const GroundRaster& source, const GroundRaster& target,
                                       const Similarity& model, double step, double reach) {
  PlacementAmbiguity a;
  if (!(step > 0.0) || target.cells.empty() || source.cells.empty()) return a;
  const EvidenceGrid grid = evidence_grid(source, model, step);
  // The target's open cells, one per grid step (weighted by how many).
  std::vector<Eigen::Vector2d> open;
  Eigen::Vector2d centre = Eigen::Vector2d::Zero();
  for (int y = 0; y < target.height; ++y)
    for (int x = 0; x < target.width; ++x)
      if (target.cells[target.index(x, y)] == GroundCell::kOpen) {
        open.emplace_back(target.origin + target.cell * Eigen::Vector2d(x + 0.5, y + 0.5));
        centre += open.back();
      }
  if (open.empty()) return a;
  centre /= static_cast<double>(open.size());
  const int r = std::max(1, static_cast<int>(reach / step));
  const int side = 2 * r + 1;
  for (int quarter = 0; quarter < 4; ++quarter) {
    const Eigen::Matrix2d turn = Eigen::Rotation2Dd(0.5 * M_PI * quarter).toRotationMatrix();
    // Cells of the turned target on the grid, with their multiplicity.
    std::vector<std::pair<int, int>> keyed;  // (y, x)
    keyed.reserve(open.size());
    for (const auto& xy : open) {
      const Eigen::Vector2d p = centre + turn * (xy - centre) - grid.origin;
      keyed.emplace_back(static_cast<int>(std::floor(p.y() / step)),
                         static_cast<int>(std::floor(p.x() / step)));
    }
    std::sort(keyed.begin(), keyed.end());
    std::vector<std::pair<int, int>> cells;  // (x, y)
    std::vector<int> count;
    for (std::size_t i = 0; i < keyed.size(); ++i) {
      if (i > 0 && keyed[i] == keyed[i - 1]) {
        ++count.back();
        continue;
      }
      cells.emplace_back(keyed[i].second, keyed[i].first);
      count.push_back(1);
    }
    std::vector<double> score(static_cast<std::size_t>(side) * static_cast<std::size_t>(side));
    for (int dy = -r; dy <= r; ++dy)
      for (int dx = -r; dx <= r; ++dx) {
        long sum = 0;
        for (std::size_t i = 0; i < cells.size(); ++i)
          sum += static_cast<long>(count[i]) * grid.at(cells[i].first + dx, cells[i].second + dy);
        score[static_cast<std::size_t>(dy + r) * static_cast<std::size_t>(side) +
              static_cast<std::size_t>(dx + r)] = static_cast<double>(sum);
      }
    const auto at = [&](int dx, int dy) {
      return score[static_cast<std::size_t>(dy + r) * static_cast<std::size_t>(side) +
                   static_cast<std::size_t>(dx + r)];
    };
    // The model's own peak may sit a grid cell off.
    if (quarter == 0)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) a.best = std::max(a.best, at(dx, dy));
    for (int dy = -r; dy <= r; ++dy)
      for (int dx = -r; dx <= r; ++dx) {
        // The model's own peak: its cell and the ring around it.
        if (quarter == 0 && std::abs(dx) <= 1 && std::abs(dy) <= 1) continue;
        const double v = at(dx, dy);
        if (v <= a.runner_up) continue;
        bool peak = true;
        for (int ny = std::max(-r, dy - 1); ny <= std::min(r, dy + 1) && peak; ++ny)
          for (int nx = std::max(-r, dx - 1); nx <= std::min(r, dx + 1); ++nx)
            if (at(nx, ny) > v) peak = false;
        if (!peak) continue;
        a.runner_up = v;
        a.offset = step * Eigen::Vector2d(dx, dy);
        a.quarter_turns = quarter;
      }
  }
  return a;
}

void ground_pairs(const GroundRaster& source, const GroundRaster& target, const Similarity& model,
                  std::vector<Eigen::Vector3d>& source_points,
                  std::vector<Eigen::Vector3d>& target_points) {
  for (int y = 0; y < source.height; ++y)
    for (int x = 0; x < source.width; ++x) {
      const std::size_t i = source.index(x, y);
      if (source.cells[i] != GroundCell::kOpen || std::isnan(source.ground[i])) continue;
      const Eigen::Vector2d xy = source.origin + source.cell * Eigen::Vector2d(x + 0.5, y + 0.5);
      const Eigen::Vector3d p(xy.x(), xy.y(), static_cast<double>(source.ground[i]));
      const Eigen::Vector3d q = model.apply(p);
      const long k = target.cell_at(q.head<2>());
      if (k < 0) continue;
      const auto j = static_cast<std::size_t>(k);
      if (target.cells[j] != GroundCell::kOpen || std::isnan(target.ground[j])) continue;
      source_points.push_back(p);
      target_points.emplace_back(q.x(), q.y(), target.ground[j]);
    }
}

}  // namespace waymark::aerial
