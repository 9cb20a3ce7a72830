#pragma once
// Surface normals for the points the odometry puts in its map.
//
// Range-image normals (Vlaminck et al., online mobile mapping): a point's
// neighbours are the pixels around it in the scan's range image, walked
// outwards along the 8 image directions. Each step along a direction gets an
// edge-aware link strength, a soft tanh threshold on the ratio of its range
// jump to the jump expected there (the opposite neighbour's, or the previous
// step's); strengths multiply along a walk, so nothing behind a depth edge
// blurs the normal. A weighted PCA of the neighbourhood gives the normal.
//
// Nearest-neighbour PCA normals are the classic alternative (k nearest within
// a radius); they are here to compare against.
#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "odometry/range_image.hpp"

namespace waymark::odometry {

struct RangeNormalConfig {
  int steps = 3;             // pixels walked out along each of the 8 directions
  float jump_floor = 0.02f;  // range jumps below this fraction of the range count as smooth
  float link_centre = 2.5f;  // jump / expected jump where the link strength is one half
  float link_width = 0.6f;   // softness of the tanh threshold
  float min_weight = 4.0f;   // total neighbourhood weight (the centre counts 1)
  // Smallest eigenvalue over their sum: flatter than this. 0.06 let through
  // the normals of points at plane junctions; at 0.03 the worst tenth of
  // the normals agree across viewpoints within 21 degrees instead of 34 on
  // the real KITTI pair (bench_odometry, repeatability_across_scans).
  float max_curvature = 0.03f;
  // Linked weight the neighbourhood needs both off the point's own image
  // row and off its own column (0: off). One image line alone is a curve,
  // and where it bends over a crease (floor into wall, seen near the crop
  // edge at a grazing angle, where the neighbours across the line are too
  // far in range to link) the plane through it is the plane of the bend,
  // facing along the crease: a normal telling of a motion the surfaces
  // cannot see. At 1.5 the closed corridor's axis is flagged and held, but
  // the hand-held Ouster runs lose accuracy (docs/odometry-real-data.md),
  // so it is off by default for now.
  float min_off_line_weight = 0.0f;
};

// Unit normals, oriented towards the sensor, for points[i] with i in
// `queries` (sensor frame). A point without a trustworthy plane (too few
// linked neighbours, a line, a corner) gets a zero normal.
void range_image_normals(const RangeImage& image, const std::vector<Eigen::Vector3f>& points,
                         const std::vector<std::uint32_t>& queries, const RangeNormalConfig& config,
                         std::vector<Eigen::Vector3f>& normals);

struct KnnNormalConfig {
  float radius = 1.0f;
  int neighbours = 15;
  int min_neighbours = 5;
  float max_curvature = 0.06f;
};

// PCA normals over the k nearest of points[candidates] within a radius of
// each query point (sensor frame, oriented towards the sensor; zero when no
// plane fits).
void knn_normals(const std::vector<Eigen::Vector3f>& points,
                 const std::vector<std::uint32_t>& candidates,
                 const std::vector<std::uint32_t>& queries, const KnnNormalConfig& config,
                 std::vector<Eigen::Vector3f>& normals);

// Weighted scatter of a small neighbourhood and the plane through it.
// Callers add offsets from a point near the set, so float sums stay precise.
class PlaneAccumulator {
 public:
  void add(const Eigen::Vector3f& offset, float weight) {
    weight_ += weight;
    sum_ += weight * offset;
    xx_ += weight * offset.x() * offset.x();
    xy_ += weight * offset.x() * offset.y();
    xz_ += weight * offset.x() * offset.z();
    yy_ += weight * offset.y() * offset.y();
    yz_ += weight * offset.y() * offset.z();
    zz_ += weight * offset.z() * offset.z();
  }
  float weight() const { return weight_; }
  // The unit normal of the best plane, or zero when the set is not planar
  // (smallest eigenvalue over their sum above max_curvature) or degenerate
  // (a line or a single point) or lighter than min_weight.
  Eigen::Vector3f normal(float max_curvature, float min_weight) const;

 private:
  float weight_ = 0.0f;
  Eigen::Vector3f sum_ = Eigen::Vector3f::Zero();
  float xx_ = 0.0f, xy_ = 0.0f, xz_ = 0.0f, yy_ = 0.0f, yz_ = 0.0f, zz_ = 0.0f;
};

}  // namespace waymark::odometry
