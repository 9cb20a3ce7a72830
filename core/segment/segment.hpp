#pragma once
// Rule-based segmentation of one spinning-LiDAR scan into point labels:
// ground or water surface, walls (buildings, revetments), overhead clearance
// obstacles, vegetation, noise and other objects.
//
// Everything happens on the scan's range image (rows = scan lines from the
// lowest beam up, columns = azimuth), so a scan costs a few passes over its
// pixels, no neighbour search:
//   1. surface: each column is walked from the lowest beam outwards; a pixel
//      is ground while the slope to the last ground pixel stays within the
//      terrain slope plus the sensor's noise over that run (ring-wise slope
//      test), steps up to the profile's step height are crossed when a flat
//      run follows, and pixels inside a vertical stack are vetoed. A robust
//      plane per polar sector cell then gives every point its height above
//      the surface;
//   2. walls: per scan line, the tall vertical stacks are split into runs and
//      lines are extracted with least median of squares in the horizontal
//      plane; inliers seed the wall label, which is buffered up and down the
//      column by distance to the line (windows, recesses, upper floors);
//   3. overhead: any other point higher above the surface than the profile's
//      clearance (a bridge deck for a boat, branches for a truck);
//   4. vegetation and noise: range-image statistics (second differences of
//      range along the row and column; isolated pixels; points far below the
//      surface).
// Thresholds are derived from the sensor: its range noise (profile) and its
// beam and column spacing (measured on the scan), not from one scene.
#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "cloud/point_cloud.hpp"

namespace waymark::segment {

enum class Label : std::uint8_t {
  kUnlabelled = 0,  // not in the range image (too near, not finite)
  kGround = 1,      // terrain, road, sidewalk, floor
  kWater = 2,       // the water surface (boat profile)
  kWall = 3,        // vertical structures: facades, revetments, indoor walls
  kOverhead = 4,    // higher above the surface than the clearance
  kVegetation = 5,  // rough, porous surfaces below the clearance
  kNoise = 6,       // isolated returns, returns far below the surface
  kObject = 7,      // everything else (cars, poles, furniture...)
};
inline constexpr int kLabelCount = 8;

// "ground", "water", "wall", "overhead", "vegetation", "noise", "object", "unlabelled".
std::string_view label_name(Label label);

// LAS 1.4 classification: ground 2, vegetation 3/4/5 (low below 0.5 m above
// the surface, medium below 2 m, else high), building 6 (walls), low noise 7,
// water 9, unclassified 1 (objects), never classified 0 (unlabelled) and
// kLasOverheadObstacle for overhead clearance obstacles.
std::uint8_t las_classification(Label label, float height_above_surface_m);
// The first user-definable LAS 1.4 class (64-255): overhead clearance
// obstacle. Point formats 6-10 carry it (formats 0-5 stop at 31).
inline constexpr std::uint8_t kLasOverheadObstacle = 64;

// What a platform and its sensor imply. Distances in metres.
struct SegmentProfile {
  std::string name;
  double sensor_height_m = 1.73;    // prior: sensor above the surface it moves on
  double clearance_m = 4.5;         // overhead obstacle above this height over the surface
  bool water_surface = false;       // the surface at the sensor's own level is water
  double water_band_m = 0.4;        // water: within this of the water level
  double range_sigma_m = 0.02;      // the sensor's range noise (1 sigma)
  double max_terrain_slope = 0.15;  // rise over run the surface may have
  double max_step_m = 0.3;          // surface steps crossed (kerbs; quays for a boat)
  double step_flat_run_m = 1.0;     // flat run that must follow a step
  double wall_min_height_m = 1.7;   // a wall's vertical stack reaches higher (vehicles do not)
  double wall_min_length_m = 1.5;   // and its line longer (poles and trunks are not)
  double wall_buffer_m = 0.6;       // facade relief kept in the wall (recesses, sills)
  double min_range_m = 0.8;         // nearer returns are the platform itself
  double noise_depth_m = 0.6;       // further below the surface is a low noise point
};

// "road" (a car; clearance 4.5 m, a truck's), "boat" (clearance 3 m, water
// surface, quays as steps), "handheld" (a walker; clearance 2.2 m).
std::optional<SegmentProfile> profile_by_name(std::string_view name);
// The names above, comma separated, for messages.
std::string profile_list();

struct SegmentResult {
  std::vector<Label> labels;                // one per point of the scan
  std::vector<float> height_above_surface;  // metres, one per point (0 where unlabelled)
  std::array<std::size_t, kLabelCount> counts{};
  int rows = 0;            // scan lines in the range image
  int columns = 0;         // azimuth bins
  std::string scan_lines;  // where the scan lines came from (ring field, point order...)
  std::string problem;     // why nothing was labelled (not a spinning-sensor scan), else ""
  double ms = 0.0;         // wall time of segment()
  // boat: the water level found under the sensor, sensor frame (levelled)
  double water_level_m = 0.0;
  // boat: the water plane's rise per metre forward (+x) and to the left (+y):
  // the hull's pitch and roll.
  double water_slope_x = 0.0, water_slope_y = 0.0;
};

// Segments scans one after another, keeping its working memory between them
// (a stream of scans costs no allocation after the first).
class Segmenter {
 public:
  explicit Segmenter(SegmentProfile profile);
  ~Segmenter();
  Segmenter(const Segmenter&) = delete;
  Segmenter& operator=(const Segmenter&) = delete;

  const SegmentProfile& profile() const { return profile_; }

  // Labels every point of a scan in its sensor frame. A cloud that is not a
  // spinning sensor's scan (no scan lines) comes back all unlabelled, with
  // `problem` saying why.
  const SegmentResult& segment(const PointCloud& scan);

 private:
  struct Work;
  SegmentProfile profile_;
  std::unique_ptr<Work> work_;
  SegmentResult result_;
};

// Writes the labels as LAS classification codes into cloud.label (enabling
// the field); the cloud must be the one segmented.
void apply_las_labels(const SegmentResult& result, PointCloud& cloud);

}  // namespace waymark::segment
