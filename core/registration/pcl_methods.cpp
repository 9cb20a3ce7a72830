#include "registration/pcl_methods.hpp"

#include <pcl/features/fpfh_omp.h>
#include <pcl/features/normal_3d_omp.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/registration/gicp.h>
#include <pcl/registration/icp.h>
#include <pcl/registration/sample_consensus_prerejective.h>
#include <pcl/search/kdtree.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>

namespace waymark::registration {

namespace {

using Cloud = pcl::PointCloud<pcl::PointXYZ>;

Cloud::Ptr downsampled(const std::vector<Eigen::Vector3f>& points, double voxel) {
  Cloud::Ptr raw(new Cloud);
  raw->reserve(points.size());
  for (const Eigen::Vector3f& p : points) {
    if (p.allFinite()) raw->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
  }
  if (!(voxel > 0.0)) return raw;
  Cloud::Ptr out(new Cloud);
  pcl::VoxelGrid<pcl::PointXYZ> grid;
  grid.setInputCloud(raw);
  const float leaf = static_cast<float>(voxel);
  grid.setLeafSize(leaf, leaf, leaf);
  grid.filter(*out);
  return out;
}

using Features = pcl::PointCloud<pcl::FPFHSignature33>;
using Tree = pcl::search::KdTree<pcl::PointXYZ>;

struct Described {
  Cloud::Ptr points;
  Features::Ptr features;
};

// The one FPFH computation: PCL's estimator on `points` with `normals`.
Features::Ptr estimate_fpfh(const Cloud::Ptr& points,
                            const pcl::PointCloud<pcl::Normal>::Ptr& normals, const Tree::Ptr& tree,
                            double radius, int threads) {
  Features::Ptr features(new Features);
  pcl::FPFHEstimationOMP<pcl::PointXYZ, pcl::Normal, pcl::FPFHSignature33> fpfh(threads);
  fpfh.setInputCloud(points);
  fpfh.setInputNormals(normals);
  fpfh.setSearchMethod(tree);
  fpfh.setRadiusSearch(radius);
  fpfh.compute(*features);
  return features;
}

Described describe(const std::vector<Eigen::Vector3f>& input, const FpfhSettings& settings) {
  Described d;
  d.points = downsampled(input, settings.voxel);
  pcl::PointCloud<pcl::Normal>::Ptr normals(new pcl::PointCloud<pcl::Normal>);
  Tree::Ptr tree(new Tree);
  pcl::NormalEstimationOMP<pcl::PointXYZ, pcl::Normal> normal_estimation(settings.threads);
  normal_estimation.setInputCloud(d.points);
  normal_estimation.setSearchMethod(tree);
  normal_estimation.setRadiusSearch(settings.normal_radius);
  normal_estimation.setViewPoint(settings.viewpoint.x(), settings.viewpoint.y(),
                                 settings.viewpoint.z());
  normal_estimation.compute(*normals);
  d.features = estimate_fpfh(d.points, normals, tree, settings.feature_radius, settings.threads);
  return d;
}

FpfhSettings settings_of(const FpfhOptions& options) {
  FpfhSettings s;
  s.voxel = options.voxel_m;
  s.normal_radius = 2.0 * options.voxel_m;
  s.feature_radius = 5.0 * options.voxel_m;
  s.threads = options.threads;
  return s;
}

FpfhDescriptor descriptor_of(const pcl::FPFHSignature33& f) {
  return Eigen::Map<const FpfhDescriptor>(f.histogram);
}

bool finite(const FpfhDescriptor& d) {
  return d.allFinite();
}

// The finite descriptors of `set` as a PCL cloud, with their indices in `set`.
Features::Ptr finite_features(const std::vector<FpfhDescriptor>& set,
                              std::vector<std::uint32_t>& index) {
  Features::Ptr out(new Features);
  index.clear();
  for (std::size_t i = 0; i < set.size(); ++i) {
    if (!finite(set[i])) continue;
    pcl::FPFHSignature33 f;
    Eigen::Map<FpfhDescriptor>(f.histogram) = set[i];
    out->push_back(f);
    index.push_back(static_cast<std::uint32_t>(i));
  }
  return out;
}

// For every feature of `from`, the index of its nearest in `to` (-1: none).
std::vector<int> nearest_features(const Features& from, const Features::Ptr& to) {
  pcl::KdTreeFLANN<pcl::FPFHSignature33> tree;
  tree.setInputCloud(to);
  std::vector<int> nearest(from.size(), -1);
  pcl::Indices index(1);
  std::vector<float> distance(1);
  for (std::size_t i = 0; i < from.size(); ++i) {
    if (tree.nearestKSearch(from[i], 1, index, distance) == 1) nearest[i] = index[0];
  }
  return nearest;
}

}  // namespace

std::size_t FpfhCloud::described() const {
  return static_cast<std::size_t>(std::count_if(descriptors.begin(), descriptors.end(), finite));
}

FpfhCloud fpfh_features(const std::vector<Eigen::Vector3f>& points, const FpfhSettings& settings) {
  const Described d = describe(points, settings);
  FpfhCloud out;
  out.points.reserve(d.points->size());
  out.descriptors.reserve(d.points->size());
  for (std::size_t i = 0; i < d.points->size(); ++i) {
    const pcl::PointXYZ& p = (*d.points)[i];
    out.points.emplace_back(p.x, p.y, p.z);
    out.descriptors.push_back(descriptor_of((*d.features)[i]));
  }
  return out;
}

std::vector<FpfhDescriptor> fpfh_features(const std::vector<Eigen::Vector3f>& points,
                                          const std::vector<Eigen::Vector3f>& normals,
                                          float feature_radius, int threads) {
  std::vector<FpfhDescriptor> out(points.size(), FpfhDescriptor::Zero());
  if (!(feature_radius > 0.0f)) return out;
  Cloud::Ptr cloud(new Cloud);
  pcl::PointCloud<pcl::Normal>::Ptr cloud_normals(new pcl::PointCloud<pcl::Normal>);
  std::vector<std::uint32_t> index;
  for (std::size_t i = 0; i < std::min(points.size(), normals.size()); ++i) {
    const Eigen::Vector3f& p = points[i];
    const Eigen::Vector3f& n = normals[i];
    if (!p.allFinite() || !n.allFinite() || n.isZero()) continue;
    cloud->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
    cloud_normals->push_back(pcl::Normal(n.x(), n.y(), n.z()));
    index.push_back(static_cast<std::uint32_t>(i));
  }
  if (cloud->empty()) return out;
  const Features::Ptr features =
      estimate_fpfh(cloud, cloud_normals, Tree::Ptr(new Tree), feature_radius, threads);
  for (std::size_t k = 0; k < features->size(); ++k) {
    const FpfhDescriptor d = descriptor_of((*features)[k]);
    if (finite(d)) out[index[k]] = d;
  }
  return out;
}

DescriptorMatches match_descriptors(const std::vector<FpfhDescriptor>& source,
                                    const std::vector<FpfhDescriptor>& target) {
  DescriptorMatches matches;
  std::vector<std::uint32_t> source_index, target_index;
  const Features::Ptr s = finite_features(source, source_index);
  const Features::Ptr t = finite_features(target, target_index);
  if (s->empty() || t->empty()) return matches;
  const std::vector<int> forward = nearest_features(*s, t);
  const std::vector<int> backward = nearest_features(*t, s);
  for (std::size_t i = 0; i < forward.size(); ++i) {
    const int j = forward[i];
    if (j < 0) continue;
    const std::pair<std::uint32_t, std::uint32_t> pair{source_index[i],
                                                       target_index[static_cast<std::size_t>(j)]};
    matches.one_way.push_back(pair);
    if (backward[static_cast<std::size_t>(j)] == static_cast<int>(i))
      matches.mutual.push_back(pair);
  }
  return matches;
}

PclOutcome pcl_fpfh_prerejective(const std::vector<Eigen::Vector3f>& source,
                                 const std::vector<Eigen::Vector3f>& target,
                                 const FpfhOptions& options) {
  PclOutcome outcome;
  const Described s = describe(source, settings_of(options));
  const Described t = describe(target, settings_of(options));
  if (s.points->size() < 10 || t.points->size() < 10) {
    outcome.problem = "too few points after FPFH downsampling";
    return outcome;
  }
  pcl::SampleConsensusPrerejective<pcl::PointXYZ, pcl::PointXYZ, pcl::FPFHSignature33> ransac;
  ransac.setInputSource(s.points);
  ransac.setSourceFeatures(s.features);
  ransac.setInputTarget(t.points);
  ransac.setTargetFeatures(t.features);
  ransac.setMaximumIterations(options.iterations);
  ransac.setNumberOfSamples(3);
  ransac.setCorrespondenceRandomness(3);
  ransac.setSimilarityThreshold(0.9f);
  ransac.setMaxCorrespondenceDistance(1.5 * options.voxel_m);
  ransac.setInlierFraction(0.1f);
  // PCL draws its samples with rand(); seeding it keeps runs repeatable.
  std::srand(options.seed);
  Cloud aligned;
  ransac.align(aligned);
  outcome.correspondences = ransac.getInliers().size();
  if (!ransac.hasConverged()) {
    outcome.problem = "FPFH RANSAC found no consistent sample";
    return outcome;
  }
  outcome.transform = ransac.getFinalTransformation().cast<double>();
  outcome.ok = true;
  return outcome;
}

FeatureMatches pcl_fpfh_matches(const std::vector<Eigen::Vector3f>& source,
                                const std::vector<Eigen::Vector3f>& target,
                                const FpfhOptions& options) {
  FeatureMatches matches;
  const FpfhCloud s = fpfh_features(source, settings_of(options));
  const FpfhCloud t = fpfh_features(target, settings_of(options));
  matches.source_points = s.points.size();
  matches.target_points = t.points.size();
  if (s.points.size() < 3 || t.points.size() < 3) return matches;
  const DescriptorMatches found = match_descriptors(s.descriptors, t.descriptors);
  constexpr std::size_t kMinMutual = 30;
  const auto& pairs = found.mutual.size() >= kMinMutual ? found.mutual : found.one_way;
  for (const auto& [i, j] : pairs) {
    matches.source.push_back(s.points[i]);
    matches.target.push_back(t.points[j]);
  }
  return matches;
}

PclOutcome pcl_icp(const std::vector<Eigen::Vector3f>& source,
                   const std::vector<Eigen::Vector3f>& target, const Eigen::Matrix4d& initial,
                   const PclIcpOptions& options) {
  PclOutcome outcome;
  const Cloud::Ptr s = downsampled(source, options.voxel_m);
  const Cloud::Ptr t = downsampled(target, options.voxel_m);
  if (s->size() < 10 || t->size() < 10) {
    outcome.problem = "too few points after ICP downsampling";
    return outcome;
  }
  Cloud aligned;
  const Eigen::Matrix4f guess = initial.cast<float>();
  const auto run = [&](auto& icp) {
    icp.setInputSource(s);
    icp.setInputTarget(t);
    icp.setMaxCorrespondenceDistance(options.max_correspondence_m);
    icp.setMaximumIterations(options.iterations);
    icp.setTransformationEpsilon(1e-9);
    icp.setEuclideanFitnessEpsilon(1e-9);
    icp.align(aligned, guess);
    outcome.ok = icp.hasConverged();
    outcome.transform = icp.getFinalTransformation().template cast<double>();
  };
  if (options.generalized) {
    pcl::GeneralizedIterativeClosestPoint<pcl::PointXYZ, pcl::PointXYZ> gicp;
    run(gicp);
  } else {
    pcl::IterativeClosestPoint<pcl::PointXYZ, pcl::PointXYZ> icp;
    run(icp);
  }
  if (!outcome.ok) outcome.problem = "PCL ICP did not converge";
  return outcome;
}

}  // namespace waymark::registration
