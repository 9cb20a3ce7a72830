#pragma once
// An aerial photogrammetry-like cloud of a scene: points where surfaces are
// seen from above (roofs and ground dense, walls sparse, nothing under
// canopies, holes on water and glass), a few centimetres of noise mostly
// along the viewing ray, patchy density as image matching gives, colour per
// class. Written in its own frame under a known similarity
// p_uav = scale * R * p_world + t.
#include <Eigen/Geometry>

#include "cloud/point_cloud.hpp"
#include "common/similarity.hpp"
#include "sim/scene.hpp"

namespace waymark::sim {

using waymark::Similarity;

// A random similarity: scale 0.7..1.4, any heading, a little tilt, offsets
// of hundreds of metres.
Similarity random_similarity(std::uint64_t seed);

struct UavOptions {
  Eigen::Vector2d area_lo{-50, -50}, area_hi{50, 50};  // world xy
  double density_per_m2 = 10.0;
  double altitude_m = 80.0;  // above the ground
  double noise_m = 0.03;
  std::uint64_t seed = 1;
};

// Fields: rgb (8-bit values scaled by 257), label, instance. Prepares the
// scene over the whole area. Positions are in the UAV frame (uav_from_world).
PointCloud simulate_uav(Scene& scene, const UavOptions& options, const Similarity& uav_from_world,
                        int threads = 2);

}  // namespace waymark::sim
