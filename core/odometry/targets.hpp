#pragma once
// The two data-association policies for point-to-plane ICP.
//
// MapTarget: nearest neighbour in the voxel-hash local map.
// ProjectiveTarget (depth-image scan matching, Nakagawa et al.): the local
// map is rendered once per frame into a range image seen from the predicted
// pose; a scan point finds its partner by projecting into that image and
// taking the nearest of the few map points in the pixels around it, with no
// nearest-neighbour search.
#include <Eigen/Core>
#include <vector>

#include "odometry/local_map.hpp"
#include "odometry/range_image.hpp"
#include "odometry/scan_to_map_icp.hpp"

namespace waymark::odometry {

class MapTarget final : public PlaneTarget {
 public:
  explicit MapTarget(const LocalMap& map) : map_(map) {}
  bool match(const Eigen::Vector3f& query, float max_distance_sq, Eigen::Vector3f& point,
             Eigen::Vector3f& normal) const override;

 private:
  const LocalMap& map_;
};

class ProjectiveTarget final : public PlaneTarget {
 public:
  // Renders the map points within max_range of the view into the image.
  void build(const LocalMap& map, const Pose& world_from_view, const RangeImageConfig& image,
             float max_range);
  bool match(const Eigen::Vector3f& query, float max_distance_sq, Eigen::Vector3f& point,
             Eigen::Vector3f& normal) const override;
  std::size_t rendered_points() const { return view_points_.size(); }

 private:
  RangeImage image_;
  Eigen::Matrix3f view_rotation_ = Eigen::Matrix3f::Identity();  // view_from_world
  Eigen::Vector3f view_translation_ = Eigen::Vector3f::Zero();
  std::vector<Eigen::Vector3f> view_points_;
  std::vector<Eigen::Vector3f> world_points_;
  std::vector<Eigen::Vector3f> world_normals_;
  int column_reach_ = 1;
};

}  // namespace waymark::odometry
