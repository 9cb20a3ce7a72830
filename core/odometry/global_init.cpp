#include "odometry/global_init.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

#include "common/point_fit.hpp"
#include "common/ransac.hpp"
#include "odometry/normals.hpp"
#include "odometry/voxel_hash.hpp"
#include "registration/pcl_methods.hpp"

namespace waymark::odometry {

namespace {

using Descriptor = Eigen::Matrix<float, 33, 1>;

std::vector<Eigen::Vector3f> thin(const std::vector<Eigen::Vector3f>& points, float voxel,
                                  std::vector<std::uint32_t>& kept) {
  std::vector<std::uint32_t> all(points.size());
  for (std::size_t i = 0; i < points.size(); ++i) all[i] = static_cast<std::uint32_t>(i);
  VoxelIndexTable table;
  kept = voxel_downsample(points, all, voxel, table);
  std::vector<Eigen::Vector3f> out;
  out.reserve(kept.size());
  for (const std::uint32_t i : kept) out.push_back(points[i]);
  return out;
}

std::size_t count_inliers(const Pose& t, const std::vector<Eigen::Vector3d>& src,
                          const std::vector<Eigen::Vector3d>& dst, double tolerance_sq,
                          std::vector<std::size_t>* which) {
  std::size_t n = 0;
  if (which) which->clear();
  for (std::size_t k = 0; k < src.size(); ++k) {
    if ((t * src[k] - dst[k]).squaredNorm() < tolerance_sq) {
      ++n;
      if (which) which->push_back(k);
    }
  }
  return n;
}

// 3-pair samples of FPFH matches, solved by Kabsch, scored by inlier count.
struct FpfhRigidProblem {
  struct Score {
    std::size_t inliers = 0;
    bool better_than(const Score& other) const { return inliers > other.inliers; }
  };
  const std::vector<Eigen::Vector3d>& src;
  const std::vector<Eigen::Vector3d>& dst;
  double tolerance_sq;
  double voxel_m;

  // Rigid motions keep distances: drop samples whose edges disagree, or are
  // too short to fix a rotation.
  bool consistent(const std::size_t* sample, int k) const {
    for (int a = 0; a < k; ++a) {
      const std::size_t u = sample[a], v = sample[(a + 1) % k];
      const double ls = (src[u] - src[v]).norm();
      const double lt = (dst[u] - dst[v]).norm();
      if (ls < 2.0 * voxel_m || std::min(ls, lt) < 0.9 * std::max(ls, lt)) return false;
    }
    return true;
  }
  bool solve(const std::size_t* sample, int k, Pose& model) const;
  Score score(const Pose& model) const {
    return {count_inliers(model, src, dst, tolerance_sq, nullptr)};
  }
  bool improve(Pose&, Score&, const Score&) const { return true; }
};

}  // namespace

Pose fit_rigid(const std::vector<Eigen::Vector3d>& src, const std::vector<Eigen::Vector3d>& dst) {
  PointFit fit;
  for (std::size_t i = 0; i < std::min(src.size(), dst.size()); ++i) fit.add(src[i], dst[i]);
  Eigen::Matrix3d rotation;
  Eigen::Vector3d translation;
  Pose t = Pose::Identity();
  if (fit.rigid(rotation, translation)) {
    t.linear() = rotation;
    t.translation() = translation;
  }
  return t;
}

namespace {

bool FpfhRigidProblem::solve(const std::size_t* sample, int k, Pose& model) const {
  std::vector<Eigen::Vector3d> sample_src, sample_dst;
  for (int j = 0; j < k; ++j) {
    sample_src.push_back(src[sample[j]]);
    sample_dst.push_back(dst[sample[j]]);
  }
  model = fit_rigid(sample_src, sample_dst);
  return true;
}

}  // namespace

std::vector<Descriptor> fpfh_descriptors(const OrientedPoints& cloud, float radius) {
  return registration::fpfh_features(cloud.points, cloud.normals, radius);
}

std::optional<GlobalMatch> match_fpfh(const OrientedPoints& source, const OrientedPoints& target,
                                      const GlobalInitConfig& config) {
  const auto voxel = static_cast<float>(config.voxel_m);
  const float feature_radius = voxel * static_cast<float>(config.feature_radius_factor);
  const std::vector<Descriptor> fs = fpfh_descriptors(source, feature_radius);
  const std::vector<Descriptor> ft = fpfh_descriptors(target, feature_radius);

  // Nearest descriptor in the target for every described source point, and
  // back, keeping mutual pairs when there are enough of them. Zero
  // descriptors (no normal) take no part.
  const auto described = [](std::vector<Descriptor> set) {
    for (Descriptor& d : set)
      if (d.isZero()) d.setConstant(std::numeric_limits<float>::quiet_NaN());
    return set;
  };
  const registration::DescriptorMatches found =
      registration::match_descriptors(described(fs), described(ft));
  const auto& mutual = found.mutual;
  const auto& one_way = found.one_way;
  const auto& pairs = mutual.size() >= 30 ? mutual : one_way;
  if (pairs.size() < config.min_inliers) return std::nullopt;

  std::vector<Eigen::Vector3d> src;
  std::vector<Eigen::Vector3d> dst;
  for (const auto& [i, j] : pairs) {
    src.push_back(source.points[i].cast<double>());
    dst.push_back(target.points[j].cast<double>());
  }
  const double tolerance = config.voxel_m * config.inlier_factor;
  const double tolerance_sq = tolerance * tolerance;
  // The shared RANSAC loop (common/ransac.hpp), every iteration run (no
  // early stop): the most inliers wins.
  FpfhRigidProblem problem{src, dst, tolerance_sq, config.voxel_m};
  ransac::UniformSampler<std::mt19937, std::size_t> sampler(pairs.size(), config.seed);
  ransac::Termination termination;
  termination.max_iterations = config.ransac_iterations;
  termination.confidence = 1.0;
  termination.sample_size = 3;
  const auto consensus =
      ransac::run<Pose, FpfhRigidProblem::Score, decltype(sampler), FpfhRigidProblem, std::size_t>(
          sampler, problem, termination, pairs.size());
  Pose best_pose = consensus.found ? consensus.model : Pose::Identity();
  if (consensus.score.inliers < config.min_inliers) return std::nullopt;
  // Refit on the inliers, twice, as the inlier set settles.
  std::vector<std::size_t> which;
  for (int round = 0; round < 2; ++round) {
    count_inliers(best_pose, src, dst, tolerance_sq, &which);
    std::vector<Eigen::Vector3d> in_src;
    std::vector<Eigen::Vector3d> in_dst;
    for (const std::size_t k : which) {
      in_src.push_back(src[k]);
      in_dst.push_back(dst[k]);
    }
    if (in_src.size() < 3) break;
    best_pose = fit_rigid(in_src, in_dst);
  }
  GlobalMatch match;
  match.target_from_source = best_pose;
  match.inliers = count_inliers(best_pose, src, dst, tolerance_sq, nullptr);
  match.matches = pairs.size();
  if (match.inliers < config.min_inliers) return std::nullopt;
  return match;
}

namespace {

// Thins points on the finest of voxel, 1.25 voxel, ... that leaves at most
// max_points: descriptors need an even density, which striding through the
// points would not keep. Returns the voxel used.
double thin_to(const std::vector<Eigen::Vector3f>& points, double voxel, std::size_t max_points,
               OrientedPoints& out) {
  std::vector<std::uint32_t> kept;
  for (int attempt = 0; attempt < 12; ++attempt) {
    out.points = thin(points, static_cast<float>(voxel), kept);
    if (out.points.size() <= max_points || max_points == 0) break;
    voxel *= 1.25;
  }
  return voxel;
}

}  // namespace

std::optional<Pose> global_initial_pose(const std::vector<Eigen::Vector3f>& scan,
                                        const LocalMap& map, const Pose& initial,
                                        const GlobalInitConfig& config) {
  // Target: the map, expressed in the frame of the initial pose so both
  // clouds sit near the origin (the transform found is then a correction).
  const Pose view = initial.inverse();
  const Eigen::Matrix3f rotation = view.linear().cast<float>();
  const Eigen::Vector3f translation = view.translation().cast<float>();
  std::vector<Eigen::Vector3f> map_points;
  map.for_each_point([&](const Eigen::Vector3f& p, const Eigen::Vector3f&) {
    map_points.push_back(rotation * p + translation);
  });
  OrientedPoints target;
  const double voxel = thin_to(map_points, config.voxel_m, config.max_points, target);
  OrientedPoints source;
  thin_to(scan, voxel, 0, source);
  // Both sides get normals the same way (scale, orientation towards the
  // origin): FPFH compares normal angles, so any difference in how the
  // normals were made would show up as a descriptor difference.
  KnnNormalConfig normal_config;
  normal_config.radius = static_cast<float>(voxel * config.normal_radius_factor);
  normal_config.neighbours = 20;
  normal_config.max_curvature = 0.15f;
  for (OrientedPoints* cloud : {&source, &target}) {
    std::vector<std::uint32_t> all(cloud->points.size());
    for (std::size_t i = 0; i < all.size(); ++i) all[i] = static_cast<std::uint32_t>(i);
    knn_normals(cloud->points, all, all, normal_config, cloud->normals);
  }

  GlobalInitConfig scaled = config;
  scaled.voxel_m = voxel;
  const std::optional<GlobalMatch> match = match_fpfh(source, target, scaled);
  if (!match) return std::nullopt;
  return normalized(initial * match->target_from_source);
}

}  // namespace waymark::odometry
