#include "aerial/height_map.hpp"

#include "aerial/kd_tree.hpp"
#include "common/point_fit.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <limits>
#include <unordered_map>

namespace waymark::aerial {

std::size_t HeightMap::observed_cells() const {
  return static_cast<std::size_t>(std::count(state.begin(), state.end(), CellState::kObserved));
}

bool HeightMap::sample(const Eigen::Vector2d& c, double& out) const {
  // Cell centres sit at integer + 0.5.
  const double fx = c.x() - 0.5, fy = c.y() - 0.5;
  const int x0 = static_cast<int>(std::floor(fx)), y0 = static_cast<int>(std::floor(fy));
  const double ax = fx - x0, ay = fy - y0;
  double sum = 0.0, weight = 0.0;
  for (int dy = 0; dy <= 1; ++dy) {
    for (int dx = 0; dx <= 1; ++dx) {
      if (!valid(x0 + dx, y0 + dy)) continue;
      const double w = (dx ? ax : 1.0 - ax) * (dy ? ay : 1.0 - ay);
      sum += w * static_cast<double>(z[index(x0 + dx, y0 + dy)]);
      weight += w;
    }
  }
  if (weight < 1e-6) return false;
  out = sum / weight;
  return true;
}

namespace {

struct Extent2 {
  Eigen::Vector2d lo{std::numeric_limits<double>::max(), std::numeric_limits<double>::max()};
  Eigen::Vector2d hi{std::numeric_limits<double>::lowest(), std::numeric_limits<double>::lowest()};
};

Extent2 extent_of(const std::vector<Eigen::Vector3d>& points) {
  Extent2 e;
  for (const auto& p : points) {
    e.lo = e.lo.cwiseMin(p.head<2>());
    e.hi = e.hi.cwiseMax(p.head<2>());
  }
  return e;
}

// Points per occupied cell of side `cell`, median over the cells: the
// typical density where there is data, unmoved by a few very dense spots
// (a ground scanner's track) or by gaps.
double median_cell_count(const std::vector<Eigen::Vector3d>& points, const Extent2& e,
                         double cell) {
  std::unordered_map<std::uint64_t, std::uint32_t> cells;
  cells.reserve(points.size());
  for (const auto& p : points) {
    const auto ix = static_cast<std::uint64_t>((p.x() - e.lo.x()) / cell);
    const auto iy = static_cast<std::uint64_t>((p.y() - e.lo.y()) / cell);
    ++cells[ix * 0x100000000ull + iy];
  }
  std::vector<std::uint32_t> counts;
  counts.reserve(cells.size());
  for (const auto& [key, count] : cells) counts.push_back(count);
  auto mid = counts.begin() + static_cast<std::ptrdiff_t>(counts.size() / 2);
  std::nth_element(counts.begin(), mid, counts.end());
  return static_cast<double>(*mid);
}

}  // namespace

double point_spacing(const std::vector<Eigen::Vector3d>& points) {
  if (points.size() < 2) return 0.0;
  const Extent2 e = extent_of(points);
  const double area = std::max((e.hi - e.lo).prod(), 1e-12);
  double spacing = std::sqrt(area / static_cast<double>(points.size()));
  // Cells of twice the spacing hold about four points; a few rounds settle
  // it (the first guess counts gaps and irregular outlines as area).
  for (int round = 0; round < 3; ++round) {
    const double cell = 2.0 * spacing;
    if (!(cell > 0.0)) return 0.0;
    spacing = cell / std::sqrt(std::max(1.0, median_cell_count(points, e, cell)));
  }
  return spacing;
}

double point_noise(const std::vector<Eigen::Vector3d>& points) {
  if (points.size() < 10) return 0.0;
  const KdTree tree(points);
  const std::size_t samples = std::min<std::size_t>(points.size(), 2000);
  const std::size_t stride = points.size() / samples;
  std::vector<double> spread;
  spread.reserve(samples);
  constexpr int kNeighbours = 8;
  int index[kNeighbours];
  double dist[kNeighbours];
  for (std::size_t s = 0; s < samples; ++s) {
    const int found = tree.knn(points[s * stride], kNeighbours, index, dist);
    if (found < kNeighbours) continue;
    const PrincipalAxes<double> axes = principal_axes(neighbour_covariance(points, index, found));
    spread.push_back(std::sqrt(std::max(0.0, axes.values(0))));
  }
  if (spread.empty()) return 0.0;
  auto mid = spread.begin() + spread.size() / 2;
  std::nth_element(spread.begin(), mid, spread.end());
  return *mid;
}

HeightMap rasterize(const std::vector<Eigen::Vector3d>& points, const RasterOptions& options) {
  HeightMap map;
  if (points.empty() || !(options.cell > 0.0)) return map;
  const Extent2 e = extent_of(points);
  double cell = options.cell;
  const Eigen::Vector2d size = e.hi - e.lo;
  const auto cells_for = [&](double c) {
    return (std::floor(size.x() / c) + 1.0) * (std::floor(size.y() / c) + 1.0);
  };
  while (cells_for(cell) > static_cast<double>(options.max_cells)) cell *= 1.25;

  map.cell = cell;
  map.origin = e.lo;
  map.width = static_cast<int>(std::floor(size.x() / cell)) + 1;
  map.height = static_cast<int>(std::floor(size.y() / cell)) + 1;
  const std::size_t n = static_cast<std::size_t>(map.width) * static_cast<std::size_t>(map.height);
  map.z.assign(n, std::numeric_limits<float>::lowest());
  map.state.assign(n, CellState::kEmpty);
  for (const auto& p : points) {
    const int ix = std::clamp(static_cast<int>((p.x() - e.lo.x()) / cell), 0, map.width - 1);
    const int iy = std::clamp(static_cast<int>((p.y() - e.lo.y()) / cell), 0, map.height - 1);
    const std::size_t k = map.index(ix, iy);
    map.z[k] = std::max(map.z[k], static_cast<float>(p.z()));
    map.state[k] = CellState::kObserved;
  }
  for (std::size_t k = 0; k < n; ++k)
    if (map.state[k] == CellState::kEmpty) map.z[k] = 0.0f;
  fill_holes(map, options.fill_radius);
  return map;
}

void fill_holes(HeightMap& map, int radius) {
  if (radius <= 0 || map.empty()) return;
  const int r = radius;
  std::vector<std::size_t> fill;
  std::vector<float> values;
  for (int y = 0; y < map.height; ++y) {
    for (int x = 0; x < map.width; ++x) {
      if (map.state[map.index(x, y)] != CellState::kEmpty) continue;
      // Observed cells within the radius, by quadrant around this cell.
      unsigned quadrants = 0;
      double sum = 0.0, weight = 0.0;
      for (int dy = -r; dy <= r; ++dy) {
        const int yy = y + dy;
        if (yy < 0 || yy >= map.height) continue;
        for (int dx = -r; dx <= r; ++dx) {
          const int xx = x + dx;
          if (xx < 0 || xx >= map.width || dx * dx + dy * dy > r * r) continue;
          const std::size_t k = map.index(xx, yy);
          if (map.state[k] != CellState::kObserved) continue;
          quadrants |= 1u << ((dx >= 0 ? 1 : 0) + (dy >= 0 ? 2 : 0));
          const double w = 1.0 / (dx * dx + dy * dy);
          sum += w * static_cast<double>(map.z[k]);
          weight += w;
        }
      }
      // Data on at least three sides: inside a hole or between sparse
      // points, not beyond the cloud's outline.
      if (__builtin_popcount(quadrants) < 3) continue;
      fill.push_back(map.index(x, y));
      values.push_back(static_cast<float>(sum / weight));
    }
  }
  for (std::size_t k = 0; k < fill.size(); ++k) {
    map.z[fill[k]] = values[k];
    map.state[fill[k]] = CellState::kFilled;
  }
}

double height_correlation(const std::vector<Eigen::Vector3d>& source, const Similarity& model,
                          const HeightMap& target, std::size_t& overlap) {
  std::vector<float> top(target.z.size(), -std::numeric_limits<float>::max());
  for (const auto& p : source) {
    const Eigen::Vector3d q = model.apply(p);
    const Eigen::Vector2d c = target.to_cell(q.head<2>());
    if (!(c.x() >= 0.0 && c.y() >= 0.0)) continue;
    const int x = static_cast<int>(c.x()), y = static_cast<int>(c.y());
    if (!target.contains(x, y)) continue;
    float& t = top[target.index(x, y)];
    t = std::max(t, static_cast<float>(q.z()));
  }
  // Least squares of [1 x y | a b] over the overlap: the residuals of a and
  // b after regressing both on the plane terms.
  Eigen::Matrix<double, 5, 5> m = Eigen::Matrix<double, 5, 5>::Zero();
  std::size_t n = 0;
  for (int y = 0; y < target.height; ++y)
    for (int x = 0; x < target.width; ++x) {
      const std::size_t k = target.index(x, y);
      if (target.state[k] != CellState::kObserved || top[k] == -std::numeric_limits<float>::max())
        continue;
      Eigen::Matrix<double, 5, 1> v;
      v << 1.0, x, y, static_cast<double>(top[k]), static_cast<double>(target.z[k]);
      m += v * v.transpose();
      ++n;
    }
  overlap = n;
  if (n < 10) return 0.0;
  const Eigen::Matrix3d xx = m.topLeftCorner<3, 3>();
  const Eigen::Matrix<double, 3, 2> xy = m.topRightCorner<3, 2>();
  const Eigen::Matrix2d yy = m.bottomRightCorner<2, 2>();
  const Eigen::Matrix2d resid = yy - xy.transpose() * xx.ldlt().solve(xy);
  if (!(resid(0, 0) > 0.0) || !(resid(1, 1) > 0.0)) return 0.0;
  return resid(0, 1) / std::sqrt(resid(0, 0) * resid(1, 1));
}

}  // namespace waymark::aerial
