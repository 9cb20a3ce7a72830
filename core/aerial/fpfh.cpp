#include "aerial/fpfh.hpp"

#include <pcl/features/fpfh.h>
#include <pcl/features/normal_3d.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>

#include <cmath>

namespace waymark::aerial {

namespace {

using Cloud = pcl::PointCloud<pcl::PointXYZ>;
using Features = pcl::PointCloud<pcl::FPFHSignature33>;

struct Described {
  Cloud::Ptr points{new Cloud};
  Features::Ptr features{new Features};
};

Described describe_cloud(const std::vector<Eigen::Vector3d>& input, double voxel,
                         const FpfhOptions& options) {
  Cloud::Ptr raw(new Cloud);
  raw->resize(input.size());
  for (std::size_t i = 0; i < input.size(); ++i) {
    const Eigen::Vector3f p = input[i].cast<float>();
    (*raw)[i] = pcl::PointXYZ(p.x(), p.y(), p.z());
  }
  Described d;
  pcl::VoxelGrid<pcl::PointXYZ> grid;
  grid.setInputCloud(raw);
  grid.setLeafSize(static_cast<float>(voxel), static_cast<float>(voxel), static_cast<float>(voxel));
  grid.filter(*d.points);

  pcl::search::KdTree<pcl::PointXYZ>::Ptr tree(new pcl::search::KdTree<pcl::PointXYZ>);
  pcl::PointCloud<pcl::Normal>::Ptr normals(new pcl::PointCloud<pcl::Normal>);
  pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal> ne;
  ne.setInputCloud(d.points);
  ne.setSearchMethod(tree);
  ne.setRadiusSearch(options.normal_voxels * voxel);
  // Airborne clouds are seen from above: orient normals upwards.
  ne.setViewPoint(0.0f, 0.0f, 1e7f);
  ne.compute(*normals);

  pcl::FPFHEstimation<pcl::PointXYZ, pcl::Normal, pcl::FPFHSignature33> fpfh;
  fpfh.setInputCloud(d.points);
  fpfh.setInputNormals(normals);
  fpfh.setSearchMethod(tree);
  fpfh.setRadiusSearch(options.feature_voxels * voxel);
  fpfh.compute(*d.features);
  return d;
}

bool finite_feature(const pcl::FPFHSignature33& f) {
  for (float v : f.histogram)
    if (!std::isfinite(v)) return false;
  return true;
}

// Nearest feature of `query` among `tree`'s features; -1 when none.
int nearest_feature(const pcl::KdTreeFLANN<pcl::FPFHSignature33>& tree,
                    const pcl::FPFHSignature33& query) {
  std::vector<int> index(1);
  std::vector<float> dist(1);
  if (tree.nearestKSearch(query, 1, index, dist) < 1) return -1;
  return index[0];
}

// Keeps points whose feature is finite (normals fail on isolated points).
void drop_invalid(Described& d) {
  Cloud::Ptr points(new Cloud);
  Features::Ptr features(new Features);
  for (std::size_t i = 0; i < d.features->size(); ++i) {
    if (!finite_feature((*d.features)[i])) continue;
    points->push_back((*d.points)[i]);
    features->push_back((*d.features)[i]);
  }
  d.points = points;
  d.features = features;
}

}  // namespace

PointMatches fpfh_matches(const std::vector<Eigen::Vector3d>& source, double source_spacing,
                          const std::vector<Eigen::Vector3d>& target, double target_spacing,
                          const FpfhOptions& options) {
  PointMatches out;
  out.source_voxel = options.voxel_spacings * source_spacing;
  out.target_voxel = options.voxel_spacings * target_spacing;
  if (!(out.source_voxel > 0.0) || !(out.target_voxel > 0.0)) return out;
  Described s = describe_cloud(source, out.source_voxel, options);
  Described t = describe_cloud(target, out.target_voxel, options);
  drop_invalid(s);
  drop_invalid(t);
  out.source_keypoints = s.points->size();
  out.target_keypoints = t.points->size();
  if (s.points->empty() || t.points->empty()) return out;

  pcl::KdTreeFLANN<pcl::FPFHSignature33> source_tree, target_tree;
  source_tree.setInputCloud(s.features);
  target_tree.setInputCloud(t.features);
  for (std::size_t i = 0; i < s.features->size(); ++i) {
    const int j = nearest_feature(target_tree, (*s.features)[i]);
    if (j < 0) continue;
    if (nearest_feature(source_tree, (*t.features)[static_cast<std::size_t>(j)]) !=
        static_cast<int>(i))
      continue;
    const pcl::PointXYZ& ps = (*s.points)[i];
    const pcl::PointXYZ& pt = (*t.points)[static_cast<std::size_t>(j)];
    out.source.emplace_back(ps.x, ps.y, ps.z);
    out.target.emplace_back(pt.x, pt.y, pt.z);
  }
  return out;
}

}  // namespace waymark::aerial
