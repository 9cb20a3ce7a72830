#pragma once
// A simulated scene: an analytic ground plus primitives generated lazily per
// square ground tile from hash(seed, tile), so a drive of any length only
// ever holds the tiles near the sensor. Each prepared tile keeps a 2D grid
// of cells listing the primitives that overlap them; a ray walks the cells
// it crosses (2D DDA) and tests only those primitives.
#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "sim/ground.hpp"
#include "sim/primitives.hpp"

namespace waymark::sim {

// Produces the primitives a tile owns. generate() must depend only on the
// tile index and the source's construction parameters (never on call
// order), and a primitive may reach at most one tile beyond its owner.
class TileSource {
 public:
  virtual ~TileSource() = default;
  virtual double tile_size() const = 0;
  virtual double cell_size() const = 0;  // tile_size() is a whole multiple of it
  virtual void generate(int tx, int ty, std::vector<Primitive>* out) const = 0;
};

// A fixed list of primitives (tests, small hand-made scenes): each goes to
// the tile holding its centre.
class StaticTileSource : public TileSource {
 public:
  StaticTileSource(std::vector<Primitive> primitives, double tile_size = 64.0,
                   double cell_size = 4.0);
  double tile_size() const override { return tile_size_; }
  double cell_size() const override { return cell_size_; }
  void generate(int tx, int ty, std::vector<Primitive>* out) const override;

 private:
  std::vector<Primitive> primitives_;
  double tile_size_, cell_size_;
};

class Scene {
 public:
  Scene(std::string name, std::shared_ptr<const GroundModel> ground,
        std::shared_ptr<const TileSource> tiles);
  ~Scene();

  const std::string& name() const { return name_; }
  const GroundModel& ground() const { return *ground_; }

  // Makes every tile overlapping [lo, hi] ready for cast() and forgets tiles
  // well outside it. Not thread-safe; call between batches of casts.
  void prepare(const Vec2& lo, const Vec2& hi);

  // Nearest surface along the ray within max_range. Thread-safe between
  // prepare() calls; a ray only sees primitives of prepared tiles.
  bool cast(const Ray& ray, double max_range, std::uint64_t ray_key, Hit* hit) const;

  // Primitives of the prepared tile containing (x, y), or null.
  const std::vector<Primitive>* primitives_near(double x, double y) const;
  std::size_t prepared_tiles() const;

 private:
  // The primitives of one prepared scene tile bucketed into cells for ray casts
  // (not tiles::TileGrid, the map's tiling scheme).
  struct PrimitiveCells;
  using SceneTileKey = std::pair<int, int>;
  const std::vector<Primitive>& owned(int tx, int ty);
  std::unique_ptr<PrimitiveCells> build_grid(int tx, int ty);
  const PrimitiveCells* grid_at(int tx, int ty) const;

  std::string name_;
  std::shared_ptr<const GroundModel> ground_;
  std::shared_ptr<const TileSource> tiles_;
  double tile_size_, cell_size_;
  int cells_per_tile_;
  std::map<SceneTileKey, std::vector<Primitive>> owned_;
  std::map<SceneTileKey, std::unique_ptr<PrimitiveCells>> grids_;
  double max_z_ = 0.0;  // top of every prepared primitive
};

}  // namespace waymark::sim
