#include "sim/scene.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace waymark::sim {

struct Scene::PrimitiveCells {
  std::vector<Primitive> primitives;  // everything overlapping the tile, owners in fixed order
  std::vector<std::uint32_t> cell_start;
  std::vector<std::uint32_t> cell_items;
  std::vector<double> cell_min_z, cell_max_z;
};

namespace {

int floor_div(int a, int b) {
  return a >= 0 ? a / b : -((-a + b - 1) / b);
}

}  // namespace

StaticTileSource::StaticTileSource(std::vector<Primitive> primitives, double tile_size,
                                   double cell_size)
    : primitives_(std::move(primitives)), tile_size_(tile_size), cell_size_(cell_size) {
  for (std::size_t i = 0; i < primitives_.size(); ++i) {
    if (primitives_[i].uid == 0) primitives_[i].uid = static_cast<std::uint32_t>(i + 1);
  }
}

void StaticTileSource::generate(int tx, int ty, std::vector<Primitive>* out) const {
  for (const Primitive& p : primitives_) {
    if (static_cast<int>(std::floor(p.center.x() / tile_size_)) == tx &&
        static_cast<int>(std::floor(p.center.y() / tile_size_)) == ty) {
      out->push_back(p);
    }
  }
}

Scene::Scene(std::string name, std::shared_ptr<const GroundModel> ground,
             std::shared_ptr<const TileSource> tiles)
    : name_(std::move(name)), ground_(std::move(ground)), tiles_(std::move(tiles)) {
  tile_size_ = tiles_->tile_size();
  cell_size_ = tiles_->cell_size();
  cells_per_tile_ = static_cast<int>(std::lround(tile_size_ / cell_size_));
  if (cells_per_tile_ < 1 || std::abs(cells_per_tile_ * cell_size_ - tile_size_) > 1e-9) {
    throw std::invalid_argument("scene tile size must be a whole number of cells");
  }
}

Scene::~Scene() = default;

const std::vector<Primitive>& Scene::owned(int tx, int ty) {
  const SceneTileKey key{tx, ty};
  auto it = owned_.find(key);
  if (it == owned_.end()) {
    std::vector<Primitive> prims;
    tiles_->generate(tx, ty, &prims);
    it = owned_.emplace(key, std::move(prims)).first;
  }
  return it->second;
}

std::unique_ptr<Scene::PrimitiveCells> Scene::build_grid(int tx, int ty) {
  auto grid = std::make_unique<PrimitiveCells>();
  const double x0 = tx * tile_size_, y0 = ty * tile_size_;
  const double x1 = x0 + tile_size_, y1 = y0 + tile_size_;
  for (int dy = -1; dy <= 1; ++dy) {
    for (int dx = -1; dx <= 1; ++dx) {
      for (const Primitive& p : owned(tx + dx, ty + dy)) {
        const Vec2 lo = p.min_xy(), hi = p.max_xy();
        if (hi.x() < x0 || lo.x() > x1 || hi.y() < y0 || lo.y() > y1) continue;
        grid->primitives.push_back(p);
      }
    }
  }
  const int n = cells_per_tile_;
  const auto cell_range = [&](double lo, double hi, double origin, int* a, int* b) {
    *a = std::clamp(static_cast<int>(std::floor((lo - origin) / cell_size_)), 0, n - 1);
    *b = std::clamp(static_cast<int>(std::floor((hi - origin) / cell_size_)), 0, n - 1);
  };
  std::vector<std::uint32_t> counts(static_cast<std::size_t>(n) * n + 1, 0);
  grid->cell_min_z.assign(static_cast<std::size_t>(n) * n, 1e30);
  grid->cell_max_z.assign(static_cast<std::size_t>(n) * n, -1e30);
  for (int pass = 0; pass < 2; ++pass) {
    for (std::size_t i = 0; i < grid->primitives.size(); ++i) {
      const Primitive& p = grid->primitives[i];
      int ax, bx, ay, by;
      cell_range(p.min_xy().x(), p.max_xy().x(), x0, &ax, &bx);
      cell_range(p.min_xy().y(), p.max_xy().y(), y0, &ay, &by);
      for (int cy = ay; cy <= by; ++cy) {
        for (int cx = ax; cx <= bx; ++cx) {
          const auto c = static_cast<std::size_t>(cy * n + cx);
          if (pass == 0) {
            ++counts[c + 1];
            grid->cell_min_z[c] = std::min(grid->cell_min_z[c], p.min_z());
            grid->cell_max_z[c] = std::max(grid->cell_max_z[c], p.max_z());
          } else {
            grid->cell_items[counts[c]++] = static_cast<std::uint32_t>(i);
          }
        }
      }
    }
    if (pass == 0) {
      for (std::size_t c = 1; c < counts.size(); ++c) counts[c] += counts[c - 1];
      grid->cell_start = counts;
      grid->cell_items.resize(counts.back());
    }
  }
  for (const Primitive& p : grid->primitives) max_z_ = std::max(max_z_, p.max_z());
  return grid;
}

void Scene::prepare(const Vec2& lo, const Vec2& hi) {
  const int tx0 = static_cast<int>(std::floor(lo.x() / tile_size_));
  const int ty0 = static_cast<int>(std::floor(lo.y() / tile_size_));
  const int tx1 = static_cast<int>(std::floor(hi.x() / tile_size_));
  const int ty1 = static_cast<int>(std::floor(hi.y() / tile_size_));
  // Forget what is well outside the region first (bounded memory on long drives).
  for (auto it = grids_.begin(); it != grids_.end();) {
    const auto [tx, ty] = it->first;
    const bool far = tx < tx0 - 1 || tx > tx1 + 1 || ty < ty0 - 1 || ty > ty1 + 1;
    it = far ? grids_.erase(it) : std::next(it);
  }
  for (auto it = owned_.begin(); it != owned_.end();) {
    const auto [tx, ty] = it->first;
    const bool far = tx < tx0 - 2 || tx > tx1 + 2 || ty < ty0 - 2 || ty > ty1 + 2;
    it = far ? owned_.erase(it) : std::next(it);
  }
  for (int ty = ty0; ty <= ty1; ++ty) {
    for (int tx = tx0; tx <= tx1; ++tx) {
      const SceneTileKey key{tx, ty};
      if (grids_.count(key) == 0) grids_.emplace(key, build_grid(tx, ty));
    }
  }
}

const Scene::PrimitiveCells* Scene::grid_at(int tx, int ty) const {
  const auto it = grids_.find(SceneTileKey{tx, ty});
  return it == grids_.end() ? nullptr : it->second.get();
}

std::size_t Scene::prepared_tiles() const {
  return grids_.size();
}

const std::vector<Primitive>* Scene::primitives_near(double x, double y) const {
  const PrimitiveCells* g = grid_at(static_cast<int>(std::floor(x / tile_size_)),
                                    static_cast<int>(std::floor(y / tile_size_)));
  return g ? &g->primitives : nullptr;
}

bool Scene::cast(const Ray& ray, double max_range, std::uint64_t ray_key, Hit* hit) const {
  // The ground first: most beams end on it, and it bounds the cell walk.
  Hit best;
  bool found = ground_->intersect(ray, max_range, &best);
  if (!found) best.t = max_range;
  const double inv_cell = 1.0 / cell_size_;
  int cx = static_cast<int>(std::floor(ray.origin.x() * inv_cell));
  int cy = static_cast<int>(std::floor(ray.origin.y() * inv_cell));
  const int step_x = ray.dir.x() > 0 ? 1 : -1;
  const int step_y = ray.dir.y() > 0 ? 1 : -1;
  const double adx = std::abs(ray.dir.x()), ady = std::abs(ray.dir.y());
  const double delta_x = adx > 1e-12 ? cell_size_ / adx : kInf;
  const double delta_y = ady > 1e-12 ? cell_size_ / ady : kInf;
  const double bx = (step_x > 0 ? cx + 1 : cx) * cell_size_;
  const double by = (step_y > 0 ? cy + 1 : cy) * cell_size_;
  double next_x = adx > 1e-12 ? (bx - ray.origin.x()) / ray.dir.x() : kInf;
  double next_y = ady > 1e-12 ? (by - ray.origin.y()) / ray.dir.y() : kInf;
  const int n = cells_per_tile_;
  int cached_tx = 0, cached_ty = 0;
  const PrimitiveCells* grid = nullptr;
  bool have_cached = false;
  double t_enter = 0.0;
  while (t_enter < best.t) {
    const double t_exit = std::min({next_x, next_y, best.t});
    const double z_enter = ray.origin.z() + t_enter * ray.dir.z();
    if (ray.dir.z() > 0 && z_enter > max_z_) break;  // climbing above everything
    const int tx = floor_div(cx, n), ty = floor_div(cy, n);
    if (!have_cached || tx != cached_tx || ty != cached_ty) {
      grid = grid_at(tx, ty);
      cached_tx = tx;
      cached_ty = ty;
      have_cached = true;
    }
    if (grid) {
      const auto c = static_cast<std::size_t>((cy - ty * n) * n + (cx - tx * n));
      const double z_exit = ray.origin.z() + t_exit * ray.dir.z();
      const double z_lo = std::min(z_enter, z_exit), z_hi = std::max(z_enter, z_exit);
      if (z_lo <= grid->cell_max_z[c] && z_hi >= grid->cell_min_z[c]) {
        for (std::uint32_t k = grid->cell_start[c]; k < grid->cell_start[c + 1]; ++k) {
          Hit h;
          if (intersect(grid->primitives[grid->cell_items[k]], ray, best.t, ray_key, &h)) {
            best = h;
            found = true;
          }
        }
      }
    }
    if (found && best.t <= t_exit) break;
    if (next_x == kInf && next_y == kInf) break;  // vertical beam: one column of cells
    if (next_x < next_y) {
      t_enter = next_x;
      next_x += delta_x;
      cx += step_x;
    } else {
      t_enter = next_y;
      next_y += delta_y;
      cy += step_y;
    }
  }
  if (found) *hit = best;
  return found;
}

}  // namespace waymark::sim
