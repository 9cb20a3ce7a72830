#pragma once
// UAV-like alignment trials made from one real airborne cloud, shared by the
// tests and the benchmark.
//
// The file's points are split at random into two halves: the target (the
// "LiDAR map") is a window of one half, the source (the "UAV cloud") a
// window of the other, so the two sample the same surfaces at different
// places as photogrammetry and LiDAR do (a source made of copies of target
// points would let any ICP reach a perfect fit). The source window overlaps
// the target's by 60-80 % of its area; walls and a few disc-shaped regions
// are removed from it, it is thinned irregularly (a smooth random keep
// probability), 2-5 cm of noise is added, and it is moved into its own frame
// by a random similarity: scale 0.5-2, any heading, roll and pitch within
// 3 degrees, translation up to 1 km.
#include <Eigen/Core>
#include <cstdint>
#include <string>

#include "cloud/point_cloud.hpp"

namespace waymark::aerial {

// Metres per unit of the cloud's horizontal CRS (from the WKT or GeoTIFF
// keys), or `fallback` when the file carries no CRS record.
double linear_unit_m(const CloudMeta& meta, double fallback);

inline constexpr double kUsSurveyFootM = 1200.0 / 3937.0;

// Reads an airborne LAS file with positions in metres (the CRS's unit, US
// survey feet when there is no CRS record, as for autzen-thin.las).
PointCloud load_airborne_metres(const std::string& path, double* unit_m = nullptr);

// A synthetic airborne cloud (metres) that needs no data files: gently
// sloping ground with low hills, rectangular buildings with flat or gable
// roofs, and tree crowns, sampled from above at random positions
// (`density` points per square metre over `width` x `depth` metres). Only
// top surfaces are sampled, as an airborne sensor sees them. With
// `buildings` and `trees` 0 it is a featureless field.
struct SyntheticSceneOptions {
  double width = 240.0, depth = 160.0;
  double density = 2.0;
  int buildings = 40;
  int trees = 60;
  double noise_m = 0.03;
  double slope = 0.02;   // ground gradient, m/m
  double hills_m = 1.5;  // amplitude of the low hills
};

PointCloud synthetic_airborne(std::uint64_t seed, const SyntheticSceneOptions& options = {});

struct TrialOptions {
  double overlap_min = 0.6, overlap_max = 0.8;  // fraction of the source window's area
  double scale_min = 0.5, scale_max = 2.0;      // log-uniform
  double max_tilt_deg = 3.0;                    // roll and pitch, each
  double max_translation_m = 1000.0;
  double noise_min_m = 0.02, noise_max_m = 0.05;
  int holes_min = 2, holes_max = 5;
  double hole_radius_min = 0.04, hole_radius_max = 0.10;  // fraction of the window's shorter side
  double keep_min = 0.35, keep_max = 1.0;  // irregular thinning: keep probability range
  double wall_normal_z = 0.4;              // |normal z| below this marks a wall point
};

struct Trial {
  PointCloud source;                                    // UAV-like, in its own frame (xyz only)
  PointCloud target;                                    // LiDAR-like, absolute metres (xyz only)
  Eigen::Matrix4d truth = Eigen::Matrix4d::Identity();  // T_target_source, a similarity
  double truth_scale = 1.0;
  double overlap = 0.0;  // window overlap, fraction of the source window
  double noise_m = 0.0;
  std::size_t walls_removed = 0;
  int holes = 0;
};

// Deterministic for a given cloud, seed and options. The cloud must be in
// metres (see load_airborne_metres) and hold a few thousand points.
Trial make_trial(const PointCloud& cloud_metres, std::uint64_t seed,
                 const TrialOptions& options = {});

struct TrialErrors {
  double scale = 0.0;          // |s / s_true - 1|
  double rotation_deg = 0.0;   // angle of R R_true^T
  double translation_m = 0.0;  // at the source centroid, target frame
  double horizontal_m = 0.0;   // its horizontal part
};

TrialErrors trial_errors(const Trial& trial, const Eigen::Matrix4d& estimate);

struct StreetTrialOptions {
  std::size_t sweep_step = 5;  // every Nth HDL-64 sweep goes into the street map
  bool deskew = true;
  bool with_uav = true;  // false: the street map alone (source stays empty)
};

// The simulator's urban scene seen twice: a LiDAR map from a car-mounted
// HDL-64 driving a 150 m loop (every `sweep_step`th sweep, every 4th point,
// in the world frame) and a UAV photogrammetry cloud over the route (30 m
// margin, 4 points/m^2) in its own frame under the simulator's random
// similarity for `seed`. Deterministic for a seed.
Trial simulated_street_trial(std::uint64_t seed, const StreetTrialOptions& options = {});

}  // namespace waymark::aerial
