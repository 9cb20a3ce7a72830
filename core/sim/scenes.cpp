#include "sim/scenes.hpp"

#include <cmath>

#include "common/enum_names.hpp"
#include "common/error.hpp"
#include "sim/random.hpp"
#include "sim/scene_builder.hpp"

namespace waymark::sim {

namespace {

// Long, gentle plane waves: slopes of a few percent, as city streets have.
// `base_z` receives the offset that puts the terrain at height 0 at the origin.
std::vector<TerrainWave> terrain_waves(std::uint64_t seed, double scale, double* base_z) {
  Rng rng(hash_key(seed, 0x7E44A1Eull));
  struct Band {
    double amplitude, wavelength;
  };
  const Band bands[] = {{2.0, 500.0}, {1.0, 230.0}, {0.4, 90.0}};
  std::vector<TerrainWave> waves;
  for (const Band& b : bands) {
    const double dir = rng.uniform(0, 2 * M_PI);
    const double k = 2 * M_PI / b.wavelength;
    waves.push_back(
        {scale * b.amplitude, k * std::cos(dir), k * std::sin(dir), rng.uniform(0, 2 * M_PI)});
  }
  // Keep the origin at height 0 so frame 0 starts near z = mount height.
  double at_origin = 0.0;
  for (const auto& w : waves) at_origin += w.amplitude * std::sin(w.phase);
  *base_z = -at_origin;
  return waves;
}

}  // namespace

namespace {

constexpr EnumNames<SceneKind, 4> kSceneKindNames{{{{SceneKind::kUrban, "urban"},
                                                    {SceneKind::kCampus, "campus"},
                                                    {SceneKind::kIndoor, "indoor"},
                                                    {SceneKind::kRiver, "river"}}}};

}  // namespace

SceneKind parse_scene_kind(const std::string& name) {
  if (const auto kind = kSceneKindNames.from_name(name)) return *kind;
  throw InputError("--scene", "unknown scene '" + name + "' (expected " +
                                  kSceneKindNames.list(", ", " or ") + ")");
}

const char* scene_kind_name(SceneKind kind) {
  return kSceneKindNames.to_name(kind, "urban").data();
}

RouteLayout route_layout(SceneKind kind) {
  RouteLayout r;
  switch (kind) {
    case SceneKind::kUrban:
      break;
    case SceneKind::kCampus:
      r.pitch = 160.0;
      r.lane_offset = 1.5;
      r.walk_offset = 6.2;
      r.corner_radius = 7.0;
      break;
    case SceneKind::kIndoor:
      r.kind = RouteLayout::Kind::kRooms;
      r.pitch = 6.0;
      r.lane_offset = 0.4;
      r.walk_offset = 0.0;
      r.corner_radius = 1.0;
      break;
    case SceneKind::kRiver:
      r.kind = RouteLayout::Kind::kChannel;
      r.pitch = 96.0;
      r.lane_offset = 2.5;
      r.corner_radius = 5.0;
      break;
  }
  return r;
}

Clearance clearance_for(Platform platform, std::shared_ptr<const PathIndex> path) {
  Clearance c;
  c.path = std::move(path);
  switch (platform) {
    case Platform::kVehicle:
      c.obstacle_m = 1.2;
      c.building_m = 3.5;
      break;
    case Platform::kBoat:
      c.obstacle_m = 1.5;
      c.building_m = 3.0;
      c.canopies_block = false;
      break;
    case Platform::kWalker:
      c.obstacle_m = 0.5;
      c.building_m = 0.8;
      c.doorway_half_m = 0.7;
      c.canopies_block = false;
      break;
  }
  return c;
}

std::unique_ptr<Scene> make_scene(const SceneRequest& request) {
  GroundConfig g;
  const bool real_route = request.route_terrain != nullptr;
  switch (request.kind) {
    case SceneKind::kUrban:
      g.layout = GroundLayout::kBlocks;
      g.pitch = 96.0;
      g.carriageway_half = 5.0;
      g.sidewalk = 4.0;
      g.waves = terrain_waves(request.seed, 1.0, &g.base_z);
      break;
    case SceneKind::kCampus:
      g.layout = GroundLayout::kBlocks;
      g.pitch = 160.0;
      g.carriageway_half = 4.0;
      g.sidewalk = 3.0;
      g.waves = terrain_waves(request.seed, 1.4, &g.base_z);
      break;
    case SceneKind::kIndoor:
      g.layout = GroundLayout::kIndoor;
      break;
    case SceneKind::kRiver:
      g.layout = GroundLayout::kChannel;
      g.channel_half = 15.0;
      g.channel_depth = 5.0;
      g.waves = terrain_waves(request.seed, 0.15, &g.base_z);
      break;
  }
  if (request.repeat_blocks &&
      (request.kind == SceneKind::kUrban || request.kind == SceneKind::kCampus)) {
    g.waves.clear();  // flat: every block the same, also in height
    g.base_z = 0.0;
  }
  if (real_route && request.kind != SceneKind::kIndoor) {
    g.raster = request.route_terrain;
    g.kerbs = false;
    g.road_path = request.clearance.path;
    g.road_half = 4.5;
  }
  auto ground = std::make_shared<const GroundModel>(g);
  std::shared_ptr<const TileSource> tiles;
  switch (request.kind) {
    case SceneKind::kUrban:
    case SceneKind::kCampus:
      tiles = make_street_tiles(request.kind, request.seed, ground, request.clearance,
                                request.repeat_blocks);
      break;
    case SceneKind::kIndoor:
      tiles = make_indoor_tiles(request.seed, ground, request.clearance);
      break;
    case SceneKind::kRiver:
      tiles = make_river_tiles(request.seed, ground, request.clearance);
      break;
  }
  return std::make_unique<Scene>(scene_kind_name(request.kind), ground, tiles);
}

}  // namespace waymark::sim
