// Urban and campus tiles: one street-grid block per tile, the tile owning the
// half-streets along its edges (sidewalks, parking lanes, furniture).
#include <algorithm>
#include <array>
#include <cmath>

#include "sim/scene_builder.hpp"

namespace waymark::sim {

namespace {

constexpr std::uint64_t kUrbanSalt = 0x0B5A1ull, kCampusSalt = 0xCA3905ull;

// One side of a block: the street line at the tile edge, the direction along
// it and the direction into the block.
struct Side {
  Vec2 origin;  // point on the street centreline at along = 0
  Vec2 along;
  Vec2 inward;
  Vec2 at(double u, double offset) const { return origin + u * along + offset * inward; }
};

std::array<Side, 4> block_sides(double x0, double y0, double pitch) {
  return {{
      {{x0, y0}, {1, 0}, {0, 1}},           // south
      {{x0, y0 + pitch}, {1, 0}, {0, -1}},  // north
      {{x0, y0}, {0, 1}, {1, 0}},           // west
      {{x0 + pitch, y0}, {0, 1}, {-1, 0}},  // east
  }};
}

Rect rect_from(const Side& s, double u0, double u1, double n0, double n1) {
  const Vec2 a = s.at(u0, n0), b = s.at(u1, n1);
  return Rect{a.cwiseMin(b), a.cwiseMax(b)};
}

double yaw_of(const Vec2& v) {
  return std::atan2(v.y(), v.x());
}

class StreetTiles : public TileSource {
 public:
  StreetTiles(SceneKind kind, std::uint64_t seed, std::shared_ptr<const GroundModel> ground,
              Clearance clearance, bool repeat)
      : kind_(kind),
        seed_(seed),
        ground_(std::move(ground)),
        clearance_(std::move(clearance)),
        repeat_(repeat) {
    const GroundConfig& g = ground_->config();
    pitch_ = g.pitch;
    kerb_ = g.carriageway_half;
    walk_ = g.carriageway_half + g.sidewalk;
  }

  double tile_size() const override { return pitch_; }
  double cell_size() const override { return 4.0; }

  void generate(int tx, int ty, std::vector<Primitive>* out) const override {
    const bool urban = kind_ == SceneKind::kUrban;
    TileBuilder b(*ground_, clearance_, seed_, urban ? kUrbanSalt : kCampusSalt, repeat_ ? 0 : tx,
                  repeat_ ? 0 : ty, out);
    const double x0 = tx * pitch_, y0 = ty * pitch_;
    const auto sides = block_sides(x0, y0, pitch_);
    if (urban) {
      urban_block(b, sides, x0, y0);
    } else {
      campus_block(b, x0, y0);
    }
    for (const Side& s : sides) {
      sidewalk(b, s, urban);
      parking_lane(b, s, urban ? 0.65 : 0.25);
    }
  }

 private:
  void urban_block(TileBuilder& b, const std::array<Side, 4>& sides, double x0, double y0) const {
    const BuildingStyle style;
    constexpr double kMaxDepth = 24.0, kMaxSetback = 1.5;
    for (int k = 0; k < 4; ++k) {
      const Side& s = sides[static_cast<std::size_t>(k)];
      // South and north rows run the full block; west and east fill between.
      const double reserved = k < 2 ? 0.0 : kMaxDepth + kMaxSetback + 1.0;
      const double end = pitch_ - walk_ - reserved;
      double u = walk_ + reserved;
      while (end - u > 8.0) {
        const double frontage = std::min(b.rng().uniform(12, 28), end - u);
        const double setback = b.rng().uniform(0, kMaxSetback);
        const double depth = b.rng().uniform(12, kMaxDepth);
        if (!b.rng().chance(0.08)) {
          b.building(rect_from(s, u, u + frontage, walk_ + setback, walk_ + setback + depth),
                     style);
        }
        u += frontage + (b.rng().chance(0.12) ? b.rng().uniform(4, 12) : b.rng().uniform(0, 0.6));
      }
    }
    // A courtyard in the middle with a few trees and a bench.
    const double lo = walk_ + kMaxDepth + kMaxSetback + 3, hi = pitch_ - lo;
    const int trees = b.rng().integer(2, 6);
    for (int i = 0; i < trees; ++i) {
      b.tree({x0 + b.rng().uniform(lo, hi), y0 + b.rng().uniform(lo, hi)}, 1.0);
    }
    if (b.rng().chance(0.5)) {
      b.bench({x0 + b.rng().uniform(lo, hi), y0 + b.rng().uniform(lo, hi)},
              b.rng().uniform(0, M_PI));
    }
  }

  void campus_block(TileBuilder& b, double x0, double y0) const {
    BuildingStyle style;
    style.min_floors = 2;
    style.max_floors = 5;
    style.tall_chance = 0.0;
    style.setback_chance = 0.2;
    style.shopfront_chance = 0.1;
    const Rect inner{{x0 + walk_, y0 + walk_}, {x0 + pitch_ - walk_, y0 + pitch_ - walk_}};
    std::vector<Rect> placed;
    const int wanted = b.rng().integer(1, 3);
    for (int attempt = 0; attempt < 16 && static_cast<int>(placed.size()) < wanted; ++attempt) {
      Vec2 size(b.rng().uniform(25, 60), b.rng().uniform(18, 40));
      if (b.rng().chance(0.5)) std::swap(size.x(), size.y());
      constexpr double kSetback = 12.0;
      const Vec2 room = inner.size() - size - Vec2(2 * kSetback, 2 * kSetback);
      if (room.minCoeff() <= 0) continue;
      const Vec2 lo = inner.lo + Vec2(kSetback, kSetback) +
                      Vec2(b.rng().uniform(0, room.x()), b.rng().uniform(0, room.y()));
      const Rect r{lo, lo + size};
      if (std::any_of(placed.begin(), placed.end(),
                      [&](const Rect& o) { return o.overlaps(r, 10); })) {
        continue;
      }
      if (b.building(r, style)) placed.push_back(r);
    }
    const auto free_at = [&](const Vec2& p, double margin) {
      return inner.contains(p, -2.0) &&
             std::none_of(placed.begin(), placed.end(),
                          [&](const Rect& o) { return o.contains(p, margin); });
    };
    const int clusters = b.rng().integer(3, 6);
    for (int c = 0; c < clusters; ++c) {
      const Vec2 centre = inner.lo + Vec2(b.rng().uniform(8, inner.size().x() - 8),
                                          b.rng().uniform(8, inner.size().y() - 8));
      const int n = b.rng().integer(4, 10);
      for (int i = 0; i < n; ++i) {
        const Vec2 p = centre + Vec2(b.rng().normal(0, 6), b.rng().normal(0, 6));
        if (free_at(p, 4)) b.tree(p, b.rng().uniform(0.8, 1.3));
      }
    }
    const int lone = b.rng().integer(6, 14);
    for (int i = 0; i < lone; ++i) {
      const Vec2 p = inner.lo + Vec2(b.rng().uniform(0, inner.size().x()),
                                     b.rng().uniform(0, inner.size().y()));
      if (free_at(p, 4)) b.tree(p, b.rng().uniform(0.8, 1.4));
    }
    const int hedges = b.rng().integer(2, 5);
    for (int i = 0; i < hedges; ++i) {
      Vec2 size(b.rng().uniform(8, 20), b.rng().uniform(0.8, 1.2));
      if (b.rng().chance(0.5)) std::swap(size.x(), size.y());
      const Vec2 p = inner.lo + Vec2(b.rng().uniform(10, inner.size().x() - 10),
                                     b.rng().uniform(10, inner.size().y() - 10));
      const Rect r{p - 0.5 * size, p + 0.5 * size};
      if (std::none_of(placed.begin(), placed.end(),
                       [&](const Rect& o) { return o.overlaps(r, 2); })) {
        b.hedge(p, size);
      }
    }
    if (b.rng().chance(0.35)) {
      // A parking lot: two rows of cars near a corner of the block.
      const Vec2 corner = inner.lo + Vec2(6, 6);
      const int per_row = b.rng().integer(6, 10);
      const Rect lot{corner, corner + Vec2(per_row * 2.6, 12)};
      if (std::none_of(placed.begin(), placed.end(),
                       [&](const Rect& o) { return o.overlaps(lot, 3); })) {
        for (int row = 0; row < 2; ++row) {
          for (int i = 0; i < per_row; ++i) {
            if (b.rng().chance(0.7)) {
              b.car(corner + Vec2(1.3 + i * 2.6, 2.5 + row * 7.0), row == 0 ? M_PI / 2 : -M_PI / 2);
            }
          }
        }
      }
    }
  }

  void sidewalk(TileBuilder& b, const Side& s, bool urban) const {
    const double start = walk_ + 3.0, end = pitch_ - walk_ - 3.0;
    std::vector<double> lamps;
    for (double u = start + b.rng().uniform(0, 8); u < end;
         u += urban ? b.rng().uniform(24, 30) : b.rng().uniform(32, 40)) {
      if (b.street_light(s.at(u, kerb_ + 0.5), -s.inward)) lamps.push_back(u);
    }
    const auto near_lamp = [&](double u) {
      return std::any_of(lamps.begin(), lamps.end(),
                         [&](double l) { return std::abs(l - u) < 2.5; });
    };
    const double tree_chance = urban ? 0.65 : 0.8;
    for (double u = start + b.rng().uniform(0, 5); u < end;
         u += urban ? b.rng().uniform(9, 14) : b.rng().uniform(14, 18)) {
      if (!near_lamp(u) && b.rng().chance(tree_chance))
        b.tree(s.at(u, kerb_ + (urban ? 2.0 : 1.5)), 1.0);
    }
    for (double u = start + 6; u < end; u += 20) {
      if (b.rng().chance(0.3))
        b.bench(s.at(u + b.rng().uniform(-4, 4), walk_ - 0.5), yaw_of(s.along));
      if (urban && b.rng().chance(0.3)) b.bin(s.at(u + b.rng().uniform(-8, 8), kerb_ + 0.6));
    }
    if (urban && b.rng().chance(0.15)) {
      const double u0 = b.rng().uniform(start, end - 12);
      const int n = b.rng().integer(4, 8);
      for (int i = 0; i < n; ++i) b.bollard(s.at(u0 + 1.5 * i, kerb_ + 0.3));
    }
    if (b.rng().chance(0.5)) b.sign(s.at(start - 1.0, kerb_ + 0.4));
    if (b.rng().chance(0.5)) b.sign(s.at(end + 1.0, kerb_ + 0.4));
  }

  void parking_lane(TileBuilder& b, const Side& s, double occupancy) const {
    const double lane = kerb_ - 1.1;
    const double end = pitch_ - walk_ - 4.0;
    for (double u = walk_ + 4.0; u < end;) {
      const double slot = b.rng().uniform(5.4, 7.0);
      if (u + slot > end) break;
      if (b.rng().chance(occupancy)) {
        b.car(s.at(u + 0.5 * slot, lane), yaw_of(s.along) + (b.rng().chance(0.5) ? 0.0 : M_PI));
      }
      u += slot;
    }
  }

  SceneKind kind_;
  std::uint64_t seed_;
  std::shared_ptr<const GroundModel> ground_;
  Clearance clearance_;
  bool repeat_ = false;
  double pitch_, kerb_, walk_;
};

}  // namespace

std::shared_ptr<const TileSource> make_street_tiles(SceneKind kind, std::uint64_t seed,
                                                    std::shared_ptr<const GroundModel> ground,
                                                    Clearance clearance, bool repeat) {
  return std::make_shared<StreetTiles>(kind, seed, std::move(ground), std::move(clearance), repeat);
}

}  // namespace waymark::sim
