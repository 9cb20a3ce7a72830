#pragma once
// A hashed voxel grid over a thinned copy of a cloud: nearest-neighbour
// queries for ICP and alignment checks, and surface normals computed on
// demand (only for the points a registration actually touches).
//
// Small on purpose: registration needs it for one pair at a time, built
// once from a whole cloud and then only read. Not the same job as the
// odometry's voxel store (odometry/voxel_hash.hpp under odometry/local_map),
// a bounded, rolling map: points added frame after frame, at most a fixed
// number per voxel, voxels pruned by distance, age and count. Nor the
// aerial kd-tree (aerial/kd_tree.hpp): exact k-nearest over every point of
// an unthinned double-precision cloud, which a hashed grid of thinned
// floats cannot give.
#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <vector>

namespace waymark::registration {

struct PointGridOptions {
  // Thinning: one point (the first) is kept per cube of this side. Hash cells
  // hold 4 x 4 x 4 such voxels.
  float voxel_m = 0.2f;
  float normal_radius_m = 0.6f;
  int min_normal_points = 6;
};

class PointGrid {
 public:
  PointGrid() = default;
  PointGrid(const std::vector<Eigen::Vector3f>& points, const PointGridOptions& options);

  std::size_t size() const { return points_.size(); }
  bool empty() const { return points_.empty(); }
  const Eigen::Vector3f& point(std::size_t i) const { return points_[i]; }
  const std::vector<Eigen::Vector3f>& points() const { return points_; }
  const PointGridOptions& options() const { return options_; }
  float cell_m() const { return cell_; }

  // Index of the nearest kept point within max_distance of q, or -1.
  // (max_distance may exceed cell_m; the search covers the cells it needs.)
  int nearest(const Eigen::Vector3f& q, float max_distance, float* distance_sq = nullptr) const;

  // Unit normal of kept point i from its neighbours within normal_radius_m;
  // false where they do not form a plane. Cached after the first call (so the
  // grid is not safe to share between threads).
  bool normal(std::size_t i, Eigen::Vector3f& n) const;
  // As normal(), but only where the neighbours spread over a surface, not
  // along one line (a sparse scan ring): the normal of a line is unreliable,
  // and ICP drifts on it. (The alignment check keeps normal(): its fitness
  // is calibrated on those.)
  bool surface_normal(std::size_t i, Eigen::Vector3f& n) const;

  // Indices of kept points, one per cube of side `spacing` (a voxel sample).
  std::vector<std::uint32_t> sample(float spacing) const;

 private:
  struct Cell {
    std::uint32_t begin = 0;
    std::uint32_t end = 0;
  };
  std::int64_t slot_of(std::uint64_t key) const;
  std::uint64_t key_of(int x, int y, int z) const;
  template <typename Visit>
  void visit_near(const Eigen::Vector3f& q, float radius, Visit visit) const;

  PointGridOptions options_;
  float cell_ = 0.8f;
  float inv_cell_ = 1.25f;
  std::vector<Eigen::Vector3f> points_;  // grouped by cell
  std::vector<Cell> cells_;
  // Open-addressing hash from cell key to cell index.
  std::vector<std::uint64_t> slot_keys_;
  std::vector<std::uint32_t> slot_cells_;
  std::uint64_t slot_mask_ = 0;
  std::unique_ptr<Eigen::Vector3f[]> normals_;      // valid where normal_state_ is 1 or 3
  mutable std::vector<std::uint8_t> normal_state_;  // 0 unknown, 1 planar, 2 not, 3 along a line
};

}  // namespace waymark::registration
