#pragma once
// LinK3D: linear keypoints of a spinning-LiDAR scan (Cui et al., "LinK3D:
// Linear Keypoints Representation for 3D LiDAR Point Cloud").
//
//   1. edge points: along each scan line, the smoothness |sum of the 10
//      neighbours - 10 p|^2 lies in (10, 20000);
//   2. the edges are split into 120 azimuth sectors seen from the sensor and
//      clustered in each sector (a point joins the cluster whose horizontal
//      centroid is within Th_dist); clusters split by a sector border are
//      merged; a cluster with >= Th_np points on >= TH_NS scan lines becomes an
//      aggregated keypoint at its centroid;
//   3. each keypoint gets a 180-bin descriptor: the horizontal plane around it
//      is cut into 2-degree sectors starting at the direction to a nearest
//      keypoint, and a bin holds the distance to the closest keypoint in that
//      sector. Built from the 3 nearest keypoints in turn, a bin keeps the value
//      of the nearest one that fills it (the priority merge);
//   4. two descriptors score the non-zero bins where both agree within 0.2 m;
//      a match needs score >= 3, and a target keypoint keeps its best source;
//   5. matched keypoints pair their edge points on the same scan line.
//
// Extraction works in the levelled sensor frame (scan_lines.hpp), so a tilted
// mount or a rolled/pitched copy of a scan gives the same keypoints; keypoint
// and edge positions are returned in the cloud's own frame.
//
// Where this differs from the authors' code: clustering uses the paper's one
// distance (horizontal, to the cluster centroid) rather than separate radial
// and x/y tests, and only clusters of neighbouring sectors are merged; bins
// keep exact distances (not rounded to 0.1 m); TH_NS scales with the beam
// count; matching scores through an inverted index of the target's non-zero
// bins (0.5 m buckets) instead of comparing all 180 bins of every pair. On
// kitti00 95/94 this gives 143/148 keypoints, 100 matches, 84 % within 0.5 m
// of the GT, and a keypoint pose 1.3 cm / 0.06 degrees off (the original: 253
// keypoints, 164 matches, 63 %, 11-13 cm).
#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "cloud/point_cloud.hpp"
#include "features/scan_lines.hpp"

namespace waymark::features {

inline constexpr int kDescriptorBins = 180;
using Link3dDescriptor = std::array<float, kDescriptorBins>;

struct Link3dOptions {
  ScanLineOptions scan_lines;
  int sectors = 120;                // N_sect
  float cluster_distance_m = 0.4f;  // Th_dist
  int min_cluster_points = 12;      // Th_np
  int min_cluster_rings = 0;        // TH_NS; 0: 10 for 64 beams, 4 for 16 (linear between)
  float min_smoothness = 10.0f;     // edge point window (squared metres)
  float max_smoothness = 20000.0f;
  int neighbour_window = 5;        // points each side on the scan line
  int main_directions = 3;         // nearest keypoints used by the priority merge
  float match_tolerance_m = 0.2f;  // |d1 - d2| < this counts a bin
  int min_match_score = 3;
};

// One edge point kept for a keypoint: the smoothest of its cluster on a ring.
struct RingEdge {
  Eigen::Vector3f position;  // cloud frame
  std::uint16_t ring = 0;
};

struct Link3dFeatures {
  std::vector<Eigen::Vector3f> keypoints;  // cloud frame
  std::vector<Link3dDescriptor> descriptors;
  // Edge points of keypoint k: ring_edges[edge_begin[k] .. edge_begin[k+1]),
  // sorted by ring.
  std::vector<RingEdge> ring_edges;
  std::vector<std::uint32_t> edge_begin;
  std::size_t edge_points = 0;  // edge points found on all scan lines
  ScanLineSource scan_line_source = ScanLineSource::kNone;
  int rings = 0;
  int min_cluster_rings = 0;  // TH_NS actually used
  bool sensor_frame = false;  // the cloud looked like a scan in its own sensor frame
  float tilt_deg = 0.0f;
  std::string problem;  // why no keypoints could be extracted
  double ms = 0.0;
};

// Extracts LinK3D features. The cloud must be a single scan in its sensor
// frame (absolute coordinates, sensor at 0,0,0); anything else yields
// sensor_frame == false (and usually few or no keypoints).
Link3dFeatures extract_link3d(const PointCloud& cloud, const Link3dOptions& options = {});

// Same, from bare points (in the sensor frame) and optional ring ids.
Link3dFeatures extract_link3d(const std::vector<Eigen::Vector3f>& points,
                              const std::vector<std::uint16_t>* rings,
                              const Link3dOptions& options = {});

struct KeypointMatch {
  std::uint32_t source = 0;
  std::uint32_t target = 0;
  int score = 0;
};

// Descriptor matching; each target keypoint appears at most once.
std::vector<KeypointMatch> match_link3d(const Link3dFeatures& source, const Link3dFeatures& target,
                                        const Link3dOptions& options = {});

struct PointPair {
  Eigen::Vector3f source;
  Eigen::Vector3f target;
};

// Edge points of matched keypoints that lie on the same scan line.
std::vector<PointPair> match_ring_edges(const Link3dFeatures& source, const Link3dFeatures& target,
                                        const std::vector<KeypointMatch>& matches);

}  // namespace waymark::features
