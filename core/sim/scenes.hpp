#pragma once
// The procedural scenes: urban, campus, indoor and river. Each is a ground
// model plus a TileSource whose tiles are a pure function of (seed, tile,
// path to keep clear), generated only when the sensor comes near.
//
// urban:  a street grid (96 m pitch): 10 m carriageways with dashed centre
//         lines and parking lanes, 4 m sidewalks behind 15 cm kerbs, gentle
//         terrain slopes; blocks lined with buildings (recessed windows,
//         shopfronts, upper-floor setbacks, roof structures), street lights,
//         trees, parked cars, benches, bins, bollards, signs; courtyards with trees.
// campus: a sparse grid (160 m): few large low buildings set back on lawns,
//         tree clusters, hedges, paths' lamps and benches, a parking lot.
// indoor: 6 m rooms on a grid with corridors, walls with doors (and doors
//         cut wherever the walk crosses a wall), ceiling, desks, chairs,
//         shelves, cabinets, sofas, round tables, plants, pillars.
// river:  a 30 m channel along x between revetment walls, water 2.2 m below
//         the quays, railings, promenades with trees and lights, quay roads
//         with parked cars, buildings facing the river, bridges overhead.
#include <memory>
#include <string>

#include "sim/path_index.hpp"
#include "sim/scene.hpp"
#include "sim/trajectory.hpp"

namespace waymark::sim {

enum class SceneKind { kUrban, kCampus, kIndoor, kRiver };

// "urban", "campus", "indoor", "river"; throws InputError otherwise.
SceneKind parse_scene_kind(const std::string& name);
const char* scene_kind_name(SceneKind kind);

// The street / room / channel geometry trajectories follow.
RouteLayout route_layout(SceneKind kind);

// How far generated objects keep from the planned path.
struct Clearance {
  std::shared_ptr<const PathIndex> path;  // null: nothing to keep clear
  double obstacle_m = 1.2;                // cars, poles, trunks, furniture
  double building_m = 3.5;
  bool canopies_block = true;   // a car's sensor would touch low canopies; a walker passes under
  double doorway_half_m = 0.7;  // indoor: doorway cut where the path crosses a wall
};
Clearance clearance_for(Platform platform, std::shared_ptr<const PathIndex> path);

struct SceneRequest {
  SceneKind kind = SceneKind::kUrban;
  std::uint64_t seed = 1;
  Clearance clearance;
  // A real route (kitti:): the terrain follows it, the grid loses its kerbs
  // and the ground along the path is road.
  std::shared_ptr<const HeightRaster> route_terrain;
  // urban / campus: every block built from one random stream (tile 0,0's)
  // on flat terrain, so the blocks are identical (up to the path clearance):
  // perceptual aliasing for place recognition tests.
  bool repeat_blocks = false;
};

std::unique_ptr<Scene> make_scene(const SceneRequest& request);

}  // namespace waymark::sim
