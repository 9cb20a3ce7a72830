#include "odometry/global_init.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <random>

#include "common/point_fit.hpp"
#include "odometry/normals.hpp"
#include "odometry/voxel_hash.hpp"

namespace waymark::odometry {

namespace {

using Descriptor = Eigen::Matrix<float, 33, 1>;

// Points bucketed by a grid of cell `radius` for fixed-radius searches.
class RadiusGrid {
 public:
  RadiusGrid(const std::vector<Eigen::Vector3f>& points, float radius)
      : points_(points), inv_cell_(1.0f / radius) {
    table_.reset(points.size() / 2 + 16);
    std::vector<std::int32_t> bucket_of(points.size(), -1);
    std::vector<std::uint32_t> sizes;
    for (std::size_t i = 0; i < points.size(); ++i) {
      const auto cell = voxel_coords(points[i], inv_cell_);
      if (!cell) continue;
      bool inserted = false;
      const std::int32_t b = table_.find_or_insert(
          pack_voxel(*cell), static_cast<std::int32_t>(sizes.size()), inserted);
      if (inserted) sizes.push_back(0);
      ++sizes[static_cast<std::size_t>(b)];
      bucket_of[i] = b;
    }
    start_.assign(sizes.size() + 1, 0);
    for (std::size_t b = 0; b < sizes.size(); ++b) start_[b + 1] = start_[b] + sizes[b];
    order_.resize(start_.back());
    std::vector<std::uint32_t> fill(start_.begin(), start_.end() - 1);
    for (std::size_t i = 0; i < points.size(); ++i) {
      if (bucket_of[i] >= 0)
        order_[fill[static_cast<std::size_t>(bucket_of[i])]++] = static_cast<std::uint32_t>(i);
    }
  }

  // Calls fn(index, distance_sq) for every point within radius of p.
  template <typename Fn>
  void for_each_within(const Eigen::Vector3f& p, float radius, Fn&& fn) const {
    const auto cell = voxel_coords(p, inv_cell_);
    if (!cell) return;
    const float radius_sq = radius * radius;
    for (int dx = -1; dx <= 1; ++dx) {
      for (int dy = -1; dy <= 1; ++dy) {
        for (int dz = -1; dz <= 1; ++dz) {
          const std::int32_t b = table_.find(pack_voxel(*cell + Eigen::Vector3i(dx, dy, dz)));
          if (b < 0) continue;
          for (std::uint32_t s = start_[static_cast<std::size_t>(b)];
               s < start_[static_cast<std::size_t>(b) + 1]; ++s) {
            const float d = (points_[order_[s]] - p).squaredNorm();
            if (d <= radius_sq) fn(order_[s], d);
          }
        }
      }
    }
  }

 private:
  const std::vector<Eigen::Vector3f>& points_;
  float inv_cell_;
  VoxelIndexTable table_;
  std::vector<std::uint32_t> start_;
  std::vector<std::uint32_t> order_;
};

// Simplified point feature histogram of one point: the Darboux-frame angles
// (alpha, phi, theta) to each neighbour, 11 bins each.
Descriptor spfh(const OrientedPoints& cloud, std::uint32_t i,
                const std::vector<std::uint32_t>& neighbours) {
  Descriptor h = Descriptor::Zero();
  const Eigen::Vector3f& p = cloud.points[i];
  const Eigen::Vector3f& np = cloud.normals[i];
  int counted = 0;
  for (const std::uint32_t j : neighbours) {
    const Eigen::Vector3f& nq = cloud.normals[j];
    if (j == i || nq.isZero()) continue;
    Eigen::Vector3f d = cloud.points[j] - p;
    const float dist = d.norm();
    if (dist < 1e-6f) continue;
    d /= dist;
    // The frame sits on the point whose normal makes the smaller angle with
    // the line between them, which makes the features symmetric.
    Eigen::Vector3f u = np;
    Eigen::Vector3f n2 = nq;
    if (std::acos(std::clamp(np.dot(d), -1.0f, 1.0f)) >
        std::acos(std::clamp(-nq.dot(d), -1.0f, 1.0f))) {
      u = nq;
      n2 = np;
      d = -d;
    }
    const Eigen::Vector3f v = d.cross(u);
    const float v_norm = v.norm();
    if (v_norm < 1e-6f) continue;
    const Eigen::Vector3f vn = v / v_norm;
    const Eigen::Vector3f w = u.cross(vn);
    const float alpha = vn.dot(n2);
    const float phi = u.dot(d);
    const float theta = std::atan2(w.dot(n2), u.dot(n2));
    auto bin = [](float value, float lo, float hi) {
      const int b = static_cast<int>(std::floor((value - lo) / (hi - lo) * 11.0f));
      return std::clamp(b, 0, 10);
    };
    h[bin(alpha, -1.0f, 1.0f)] += 1.0f;
    h[11 + bin(phi, -1.0f, 1.0f)] += 1.0f;
    h[22 + bin(theta, -std::numbers::pi_v<float>, std::numbers::pi_v<float>)] += 1.0f;
    ++counted;
  }
  if (counted > 0) h *= 100.0f / static_cast<float>(counted);  // each sub-histogram sums to 100
  return h;
}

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

std::vector<Descriptor> fpfh_descriptors(const OrientedPoints& cloud, float radius) {
  const std::size_t n = cloud.points.size();
  std::vector<Descriptor> out(n, Descriptor::Zero());
  if (n == 0 || !(radius > 0.0f)) return out;
  const RadiusGrid grid(cloud.points, radius);
  std::vector<std::vector<std::uint32_t>> neighbours(n);
  std::vector<std::vector<float>> distances(n);
  std::vector<Descriptor> simple(n);
  for (std::size_t i = 0; i < n; ++i) {
    grid.for_each_within(cloud.points[i], radius, [&](std::uint32_t j, float d) {
      if (j == i) return;
      neighbours[i].push_back(j);
      distances[i].push_back(std::sqrt(d));
    });
    simple[i] = cloud.normals[i].isZero()
                    ? Descriptor::Zero()
                    : spfh(cloud, static_cast<std::uint32_t>(i), neighbours[i]);
  }
  for (std::size_t i = 0; i < n; ++i) {
    if (cloud.normals[i].isZero() || neighbours[i].empty()) continue;
    Descriptor f = simple[i];
    Descriptor spread = Descriptor::Zero();
    for (std::size_t k = 0; k < neighbours[i].size(); ++k) {
      spread += simple[neighbours[i][k]] / std::max(distances[i][k], 1e-6f);
    }
    f += spread / static_cast<float>(neighbours[i].size());
    // Renormalise each sub-histogram to 100 so clouds of different density compare.
    for (int part = 0; part < 3; ++part) {
      const float sum = f.segment<11>(11 * part).sum();
      if (sum > 0.0f) f.segment<11>(11 * part) *= 100.0f / sum;
    }
    out[i] = f;
  }
  return out;
}

std::optional<GlobalMatch> match_fpfh(const OrientedPoints& source, const OrientedPoints& target,
                                      const GlobalInitConfig& config) {
  const auto voxel = static_cast<float>(config.voxel_m);
  const float feature_radius = voxel * static_cast<float>(config.feature_radius_factor);
  const std::vector<Descriptor> fs = fpfh_descriptors(source, feature_radius);
  const std::vector<Descriptor> ft = fpfh_descriptors(target, feature_radius);

  // Nearest descriptor in the target for every described source point, and
  // back, keeping mutual pairs when there are enough of them.
  auto nearest = [](const Descriptor& d, const std::vector<Descriptor>& set) {
    float best = std::numeric_limits<float>::max();
    std::size_t which = set.size();
    for (std::size_t k = 0; k < set.size(); ++k) {
      if (set[k].isZero()) continue;
      const float dist = (set[k] - d).squaredNorm();
      if (dist < best) {
        best = dist;
        which = k;
      }
    }
    return which;
  };
  std::vector<std::pair<std::size_t, std::size_t>> one_way;
  std::vector<std::pair<std::size_t, std::size_t>> mutual;
  std::vector<std::size_t> back(ft.size(), ft.size());
  for (std::size_t i = 0; i < fs.size(); ++i) {
    if (fs[i].isZero()) continue;
    const std::size_t j = nearest(fs[i], ft);
    if (j == ft.size()) continue;
    one_way.emplace_back(i, j);
    if (back[j] == ft.size()) back[j] = nearest(ft[j], fs);
    if (back[j] == i) mutual.emplace_back(i, j);
  }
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
  std::mt19937 random(config.seed);
  std::uniform_int_distribution<std::size_t> pick(0, pairs.size() - 1);
  Pose best_pose = Pose::Identity();
  std::size_t best_inliers = 0;
  std::vector<Eigen::Vector3d> sample_src(3);
  std::vector<Eigen::Vector3d> sample_dst(3);
  for (int iteration = 0; iteration < config.ransac_iterations; ++iteration) {
    const std::size_t a = pick(random);
    const std::size_t b = pick(random);
    const std::size_t c = pick(random);
    if (a == b || b == c || a == c) continue;
    // Rigid motions keep distances: drop samples whose edges disagree, or
    // are too short to fix a rotation.
    bool consistent = true;
    for (const auto& [u, v] : {std::pair{a, b}, std::pair{b, c}, std::pair{a, c}}) {
      const double ls = (src[u] - src[v]).norm();
      const double lt = (dst[u] - dst[v]).norm();
      if (ls < 2.0 * config.voxel_m || std::min(ls, lt) < 0.9 * std::max(ls, lt))
        consistent = false;
    }
    if (!consistent) continue;
    sample_src = {src[a], src[b], src[c]};
    sample_dst = {dst[a], dst[b], dst[c]};
    const Pose candidate = fit_rigid(sample_src, sample_dst);
    const std::size_t inliers = count_inliers(candidate, src, dst, tolerance_sq, nullptr);
    if (inliers > best_inliers) {
      best_inliers = inliers;
      best_pose = candidate;
    }
  }
  if (best_inliers < config.min_inliers) return std::nullopt;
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
