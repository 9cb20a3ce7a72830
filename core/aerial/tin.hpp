#pragma once
// A triangulated irregular network (TIN): the 2D Delaunay triangulation of a
// cloud's xy positions, each triangle carrying the plane through its three
// points. It is the surface a sparse airborne cloud actually pins down: a
// plane is reproduced exactly by any triangle whose corners lie on it, so a
// point of another cloud sampled on the same roof face or terrain slope
// fits it to within the noise wherever it falls, where a nearest neighbour
// 15 m away or a plane fitted across an edge does not.
//
// Triangles longer than `max_edge` (across holes and the concave outline)
// are dropped; a triangle is marked planar when the far corners of its
// edge neighbours lie within `planar_tolerance` of its plane, i.e. it is
// part of a larger plane rather than a guess across a building edge.
#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <vector>

namespace waymark::aerial {

struct TinOptions {
  double max_edge = 0.0;           // longest triangle side kept; <= 0 keeps all
  double planar_tolerance = 0.25;  // target units
  double max_slope_deg = 60.0;     // steeper triangles are walls guessed across edges
};

class Tin {
 public:
  Tin(std::vector<Eigen::Vector3d> points, const TinOptions& options);

  struct Triangle {
    std::array<int, 3> vertex{};
    std::array<int, 3> neighbour{{-1, -1, -1}};  // across the side opposite vertex k
    Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
    Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();  // upward
    bool kept = false;                                  // short enough sides, not too steep
    bool planar = false;                                // kept and its neighbours share its plane
  };

  std::size_t size() const { return triangles_.size(); }
  const Triangle& triangle(std::size_t i) const { return triangles_[i]; }
  const Eigen::Vector3d& point(std::size_t i) const { return points_[i]; }
  std::size_t kept() const;
  std::size_t planar() const;
  // The triangle whose xy footprint holds xy, or -1 (outside the hull, or a
  // dropped triangle). `hint` (a triangle index) speeds up nearby queries.
  int locate(const Eigen::Vector2d& xy, int hint = -1) const;

 private:
  void triangulate();
  void set_planes(const TinOptions& options);
  void build_grid();
  int walk(const Eigen::Vector2d& xy, int start) const;

  std::vector<Eigen::Vector3d> points_;
  std::vector<Triangle> triangles_;
  // A coarse grid over the extent: for each cell a triangle near its centre
  // to start walks from.
  Eigen::Vector2d grid_origin_ = Eigen::Vector2d::Zero();
  double grid_cell_ = 1.0;
  int grid_width_ = 0, grid_height_ = 0;
  std::vector<int> grid_;
};

}  // namespace waymark::aerial
