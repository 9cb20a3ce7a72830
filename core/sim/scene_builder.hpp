#pragma once
// Internal to the scene generators: places composite objects (buildings,
// trees, lights, cars, furniture) into one tile's primitive list, with
// deterministic randomness and the path clearance applied.
#include <vector>

#include "sim/random.hpp"
#include "sim/scenes.hpp"

namespace waymark::sim {

struct Rect {
  Vec2 lo, hi;
  Vec2 center() const { return 0.5 * (lo + hi); }
  Vec2 size() const { return hi - lo; }
  bool overlaps(const Rect& o, double gap) const {
    return lo.x() < o.hi.x() + gap && o.lo.x() < hi.x() + gap && lo.y() < o.hi.y() + gap &&
           o.lo.y() < hi.y() + gap;
  }
  bool contains(const Vec2& p, double margin) const {
    return p.x() > lo.x() - margin && p.x() < hi.x() + margin && p.y() > lo.y() - margin &&
           p.y() < hi.y() + margin;
  }
};

struct BuildingStyle {
  int min_floors = 3, max_floors = 9;
  double tall_chance = 0.05;  // towers of 12-18 floors
  double setback_chance = 0.35;
  double shopfront_chance = 0.4;
  double roof_structure_chance = 0.5;
};

class TileBuilder {
 public:
  // Randomness comes from (seed, salt, key_tx, key_ty); objects are placed by
  // the caller (key_tx/key_ty = tx/ty except for repeated blocks).
  TileBuilder(const GroundModel& ground, const Clearance& clearance, std::uint64_t seed,
              std::uint64_t salt, int key_tx, int key_ty, std::vector<Primitive>* out);

  Rng& rng() { return rng_; }
  const GroundModel& ground() const { return ground_; }
  double ground_at(const Vec2& p) const { return ground_.height(p.x(), p.y()); }

  std::uint16_t new_object();
  void add(Primitive p);
  // True when the footprint keeps `margin` metres from the path.
  bool clear(const Vec2& center, const Vec2& half, double yaw, double margin) const;
  const Clearance& clearance() const { return clearance_; }

  // Composite objects; each returns false (and adds nothing) when it would
  // stand too close to the path.
  bool building(const Rect& footprint, const BuildingStyle& style);
  bool tree(const Vec2& xy, double scale);
  bool street_light(const Vec2& xy, const Vec2& arm_dir);
  bool car(const Vec2& xy, double yaw);
  bool bench(const Vec2& xy, double yaw);
  bool bin(const Vec2& xy);
  bool bollard(const Vec2& xy);
  bool sign(const Vec2& xy);
  bool hedge(const Vec2& center, const Vec2& size);

 private:
  const GroundModel& ground_;
  const Clearance& clearance_;
  Rng rng_;
  std::uint64_t key_;
  std::uint32_t objects_ = 0, primitives_ = 0;
  std::vector<Primitive>* out_;
};

// Tile sources behind make_scene().
std::shared_ptr<const TileSource> make_street_tiles(SceneKind kind, std::uint64_t seed,
                                                    std::shared_ptr<const GroundModel> ground,
                                                    Clearance clearance, bool repeat = false);
std::shared_ptr<const TileSource> make_indoor_tiles(std::uint64_t seed,
                                                    std::shared_ptr<const GroundModel> ground,
                                                    Clearance clearance);
std::shared_ptr<const TileSource> make_river_tiles(std::uint64_t seed,
                                                   std::shared_ptr<const GroundModel> ground,
                                                   Clearance clearance);

}  // namespace waymark::sim
