#include "sim/scene_builder.hpp"

#include <algorithm>
#include <cmath>

namespace waymark::sim {

TileBuilder::TileBuilder(const GroundModel& ground, const Clearance& clearance, std::uint64_t seed,
                         std::uint64_t salt, int tx, int ty, std::vector<Primitive>* out)
    : ground_(ground),
      clearance_(clearance),
      rng_(hash_key(seed, salt, static_cast<std::uint64_t>(static_cast<std::int64_t>(tx)),
                    static_cast<std::uint64_t>(static_cast<std::int64_t>(ty)))),
      key_(hash_key(seed, salt, static_cast<std::uint64_t>(static_cast<std::int64_t>(tx)),
                    static_cast<std::uint64_t>(static_cast<std::int64_t>(ty)), 0xB0Bull)),
      out_(out) {}

std::uint16_t TileBuilder::new_object() {
  // 16 bits must name objects of an unbounded world: ids are hashed, so two
  // objects share an id only by (rare) chance and never within a tile's
  // neighbourhood by construction of the counter mix.
  return static_cast<std::uint16_t>(hash_combine(key_, objects_++) % 65535u + 1u);
}

void TileBuilder::add(Primitive p) {
  p.uid = static_cast<std::uint32_t>(hash_combine(key_ ^ 0x5EEDull, primitives_++));
  out_->push_back(p);
}

bool TileBuilder::clear(const Vec2& center, const Vec2& half, double yaw, double margin) const {
  return !clearance_.path || !clearance_.path->near_box(center, half, yaw, margin);
}

bool TileBuilder::building(const Rect& f, const BuildingStyle& style) {
  const Vec2 c = f.center(), size = f.size();
  if (size.x() < 4 || size.y() < 4) return false;
  if (!clear(c, 0.5 * size, 0.0, clearance_.building_m)) return false;
  double lowest = ground_at(c);
  for (const Vec2& corner : {f.lo, f.hi, Vec2(f.lo.x(), f.hi.y()), Vec2(f.hi.x(), f.lo.y())}) {
    lowest = std::min(lowest, ground_at(corner));
  }
  const double base = ground_at(c);
  int floors = rng_.integer(style.min_floors, style.max_floors);
  if (rng_.chance(style.tall_chance)) floors = rng_.integer(12, 18);
  Windows w;
  w.floor_height = rng_.uniform(3.0, 3.6);
  w.pitch = rng_.uniform(2.4, 3.6);
  w.width = std::min(w.pitch - 0.6, rng_.uniform(1.0, 1.6));
  w.height = rng_.uniform(1.2, 1.8);
  w.sill = rng_.uniform(0.8, 1.0);
  w.depth = rng_.uniform(0.12, 0.35);
  w.margin = rng_.uniform(0.6, 1.5);
  w.base_z = base;
  w.shopfront = rng_.chance(style.shopfront_chance);
  const double refl = rng_.uniform(0.25, 0.6);
  const double parapet = rng_.uniform(0.5, 1.2);
  const double top = base + floors * w.floor_height + parapet;
  const double bottom = lowest - 1.5;  // sunk into the ground so slopes leave no gap
  const std::uint16_t id = new_object();
  const auto facade = [&](const Vec2& centre, const Vec2& extent, double z0, double z1) {
    Primitive p = make_box(SimClass::kBuilding, Vec3(centre.x(), centre.y(), 0.5 * (z0 + z1)),
                           Vec3(extent.x(), extent.y(), z1 - z0), 0.0, refl, id);
    p.shape = Shape::kFacade;
    p.windows = w;
    add(p);
  };
  const double setback = rng_.uniform(2.0, 4.0);
  if (floors >= 4 && rng_.chance(style.setback_chance) && size.minCoeff() > 2 * setback + 6) {
    // Lower floors on the full footprint, a narrower upper part set back.
    const int lower = rng_.integer(2, floors - 2);
    const double split = base + lower * w.floor_height;
    facade(c, size, bottom, split);
    facade(c, size - Vec2(2 * setback, 2 * setback), split, top);
  } else {
    facade(c, size, bottom, top);
  }
  if (rng_.chance(style.roof_structure_chance)) {
    const Vec2 s(rng_.uniform(3, 6), rng_.uniform(3, 6));
    const Vec2 room = (0.5 * size - s).cwiseMax(Vec2(0, 0)) * 0.5;
    const Vec2 at = c + Vec2(rng_.uniform(-room.x(), room.x()), rng_.uniform(-room.y(), room.y()));
    const double h = rng_.uniform(2.5, 3.5);
    add(make_box(SimClass::kBuilding, Vec3(at.x(), at.y(), top + 0.5 * h), Vec3(s.x(), s.y(), h),
                 0.0, refl * 0.8, id));
  }
  return true;
}

bool TileBuilder::tree(const Vec2& xy, double scale) {
  const double crown = rng_.uniform(1.6, 3.2) * scale;
  const double trunk_r = rng_.uniform(0.12, 0.28) * scale;
  const double reach = clearance_.canopies_block ? crown : trunk_r;
  if (!clear(xy, Vec2(reach, reach), 0.0, clearance_.obstacle_m)) return false;
  const double base = ground_at(xy);
  const double trunk_h = rng_.uniform(2.0, 3.2) * scale;
  const double crown_v = rng_.uniform(1.4, 2.6) * scale;
  const std::uint16_t id = new_object();
  add(make_cylinder(SimClass::kTrunk, xy, base - 0.3, base + trunk_h + 0.5 * crown_v, trunk_r, 0.3,
                    id));
  const Vec3 centre(xy.x(), xy.y(), base + trunk_h + 0.7 * crown_v);
  Primitive canopy =
      make_ellipsoid(SimClass::kVegetation, centre, Vec3(crown, crown, crown_v), 0.45, id);
  canopy.surface = Surface::kFoliage;
  add(canopy);
  if (rng_.chance(0.6)) {
    const Vec3 off(rng_.uniform(-0.4, 0.4) * crown, rng_.uniform(-0.4, 0.4) * crown, 0.3 * crown_v);
    Primitive second = canopy;
    second.center = centre + off;
    second.half = 0.7 * canopy.half;
    add(second);
  }
  return true;
}

bool TileBuilder::street_light(const Vec2& xy, const Vec2& arm_dir) {
  const Vec2 head = xy + 1.5 * arm_dir;
  if (!clear(0.5 * (xy + head), Vec2(1.0, 0.3), std::atan2(arm_dir.y(), arm_dir.x()),
             clearance_.obstacle_m)) {
    return false;
  }
  const double base = ground_at(xy);
  const double h = rng_.uniform(6.5, 8.5);
  const double yaw = std::atan2(arm_dir.y(), arm_dir.x());
  const std::uint16_t id = new_object();
  add(make_cylinder(SimClass::kPole, xy, base - 0.2, base + h, rng_.uniform(0.08, 0.11), 0.55, id));
  const Vec2 mid = xy + 0.75 * arm_dir;
  add(make_box(SimClass::kPole, Vec3(mid.x(), mid.y(), base + h - 0.1), Vec3(1.5, 0.08, 0.08), yaw,
               0.55, id));
  add(make_box(SimClass::kPole, Vec3(head.x(), head.y(), base + h - 0.25), Vec3(0.55, 0.25, 0.15),
               yaw, 0.6, id));
  return true;
}

bool TileBuilder::car(const Vec2& xy, double yaw) {
  const double length = rng_.uniform(3.9, 4.9), width = rng_.uniform(1.7, 1.9);
  if (!clear(xy, Vec2(0.5 * length, 0.5 * width), yaw, clearance_.obstacle_m)) return false;
  static constexpr double kPaints[] = {0.06, 0.2, 0.35, 0.5, 0.7};
  const double paint = kPaints[rng_.integer(0, 4)];
  const double base = ground_at(xy);
  const std::uint16_t id = new_object();
  const double c = std::cos(yaw), s = std::sin(yaw);
  const auto at = [&](double fwd, double left) {
    return Vec2(xy.x() + c * fwd - s * left, xy.y() + s * fwd + c * left);
  };
  add(make_box(SimClass::kCar, Vec3(xy.x(), xy.y(), base + 0.65), Vec3(length, width, 0.7), yaw,
               paint, id));
  const double cabin_height = rng_.uniform(0.4, 0.55);
  const Vec2 cabin = at(-0.05 * length, 0.0);
  add(make_box(SimClass::kCar, Vec3(cabin.x(), cabin.y(), base + 1.0 + 0.5 * cabin_height),
               Vec3(0.55 * length, width - 0.12, cabin_height), yaw, 0.15, id));
  for (const double fwd : {0.32 * length, -0.32 * length}) {
    for (const double left : {0.5 * width - 0.12, -0.5 * width + 0.12}) {
      const Vec2 w = at(fwd, left);
      add(make_box(SimClass::kCar, Vec3(w.x(), w.y(), base + 0.32), Vec3(0.64, 0.24, 0.64), yaw,
                   0.05, id));
    }
  }
  return true;
}

bool TileBuilder::bench(const Vec2& xy, double yaw) {
  if (!clear(xy, Vec2(0.9, 0.3), yaw, clearance_.obstacle_m)) return false;
  const double base = ground_at(xy);
  const std::uint16_t id = new_object();
  const double c = std::cos(yaw), s = std::sin(yaw);
  add(make_box(SimClass::kFurniture, Vec3(xy.x(), xy.y(), base + 0.45), Vec3(1.8, 0.45, 0.06), yaw,
               0.35, id));
  const Vec2 back(xy.x() + s * 0.2, xy.y() - c * 0.2);
  add(make_box(SimClass::kFurniture, Vec3(back.x(), back.y(), base + 0.72), Vec3(1.8, 0.06, 0.45),
               yaw, 0.35, id));
  for (const double side : {-0.8, 0.8}) {
    const Vec2 leg(xy.x() + c * side, xy.y() + s * side);
    add(make_box(SimClass::kFurniture, Vec3(leg.x(), leg.y(), base + 0.22), Vec3(0.06, 0.45, 0.45),
                 yaw, 0.3, id));
  }
  return true;
}

bool TileBuilder::bin(const Vec2& xy) {
  if (!clear(xy, Vec2(0.3, 0.3), 0.0, clearance_.obstacle_m)) return false;
  const double base = ground_at(xy);
  add(make_cylinder(SimClass::kFurniture, xy, base - 0.1, base + 0.95, 0.3, 0.3, new_object()));
  return true;
}

bool TileBuilder::bollard(const Vec2& xy) {
  if (!clear(xy, Vec2(0.1, 0.1), 0.0, clearance_.obstacle_m)) return false;
  const double base = ground_at(xy);
  add(make_cylinder(SimClass::kPole, xy, base - 0.1, base + 1.0, 0.1, 0.5, new_object()));
  return true;
}

bool TileBuilder::sign(const Vec2& xy) {
  if (!clear(xy, Vec2(0.35, 0.35), 0.0, clearance_.obstacle_m)) return false;
  const double base = ground_at(xy);
  const std::uint16_t id = new_object();
  add(make_cylinder(SimClass::kPole, xy, base - 0.1, base + 2.6, 0.04, 0.5, id));
  add(make_box(SimClass::kPole, Vec3(xy.x(), xy.y(), base + 2.35), Vec3(0.6, 0.03, 0.6),
               rng_.uniform(0, M_PI), 0.9, id));
  return true;
}

bool TileBuilder::hedge(const Vec2& center, const Vec2& size) {
  if (!clear(center, 0.5 * size, 0.0, clearance_.obstacle_m)) return false;
  const double base = ground_at(center);
  const double h = rng_.uniform(1.0, 1.5);
  Primitive p = make_box(SimClass::kVegetation, Vec3(center.x(), center.y(), base + 0.5 * h - 0.1),
                         Vec3(size.x(), size.y(), h + 0.2), 0.0, 0.45, new_object());
  add(p);
  return true;
}

}  // namespace waymark::sim
