#pragma once
// A rotation-invariant global descriptor of a scan's structure, after the
// published Scan Context idea (Kim & Kim, IROS 2018): the horizontal plane
// around the sensor is cut into rings (range bins) and sectors (azimuth
// bins); a cell holds the highest point above the ground level that falls in
// it. A yaw of the sensor only rolls the sector axis, so two scans of one
// place compare by the best circular shift of their sector columns (the
// shift is the relative yaw).
//
// Two small keys come with it:
//   ring key    the mean height of each ring: unchanged by any yaw, so a
//               vector distance over it is the fast pre-filter of a search;
//   sector key  the mean height of each sector: its circular correlation
//               proposes the few shifts the full comparison tries.
//
// Written from the paper's description; what differs: the cell value is
// max(z + height_offset, 0) capped at max_height_m (the paper's max height);
// the column distance skips columns empty in either scan (as the paper), and
// the shift search tries only the best sector-key shifts (+-1 sector), not all.
#include <Eigen/Geometry>
#include <cstdint>
#include <vector>

#include "cloud/point_cloud.hpp"

namespace waymark::place {

struct ScanContextOptions {
  int rings = 20;
  int sectors = 60;
  double max_range_m = 80.0;
  double min_range_m = 1.0;      // nearer points (the vehicle itself) are ignored
  double height_offset_m = 2.0;  // added to z: the sensor height above the ground, roughly
  double max_height_m = 30.0;    // cell values are capped here
};

struct ScanContext {
  int rings = 0;
  int sectors = 0;
  // cells[s * rings + r]: sector-major, so a sector column is contiguous.
  std::vector<float> cells;
  std::vector<float> ring_key;     // rings values
  std::vector<float> sector_key;   // sectors values
  std::vector<float> column_norm;  // |column s|, 0 for an empty column

  bool empty() const { return cells.empty(); }
  std::size_t occupied_cells() const;
};

// The descriptor of `points` (a scan in its sensor frame). `level` turns
// points into the frame the descriptor is built in (a gravity-aligned one,
// when the caller knows the tilt; the identity otherwise). `shift_xy` moves
// the virtual sensor by that much in that frame (query augmentation: a
// revisit on the other lane). Non-finite points are skipped.
ScanContext make_scan_context(const std::vector<Eigen::Vector3f>& points,
                              const ScanContextOptions& options = {},
                              const Eigen::Isometry3d& level = Eigen::Isometry3d::Identity(),
                              const Eigen::Vector2d& shift_xy = Eigen::Vector2d::Zero());
ScanContext make_scan_context(const PointCloud& cloud, const ScanContextOptions& options = {},
                              const Eigen::Isometry3d& level = Eigen::Isometry3d::Identity(),
                              const Eigen::Vector2d& shift_xy = Eigen::Vector2d::Zero());

struct ScanContextMatch {
  double distance = 1.0;  // 0 identical .. 1 nothing in common (mean column cosine distance)
  int shift = 0;          // query sector s matches candidate sector (s + shift) mod sectors
  // Yaw of T_candidate_query (a query direction at azimuth a points at
  // a + yaw in the candidate's frame), to one sector.
  double yaw_rad = 0.0;
};

// Compares two descriptors of the same layout. `shift_candidates` sector-key
// shifts are refined (each +-1 sector); 0 tries every shift. Throws
// std::invalid_argument for descriptors of different layouts.
ScanContextMatch compare_scan_contexts(const ScanContext& query, const ScanContext& candidate,
                                       int shift_candidates = 3);

// Recomputes ring key, sector key and column norms from `cells` (after the
// caller edited them, e.g. to synthesise entries for a benchmark).
void update_keys(ScanContext& sc);

// Squared Euclidean distance of two ring keys.
double ring_key_distance(const ScanContext& a, const ScanContext& b);

}  // namespace waymark::place
