#include "odometry/normals.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <utility>

#include "common/point_fit.hpp"
#include "odometry/voxel_hash.hpp"

namespace waymark::odometry {

Eigen::Vector3f PlaneAccumulator::normal(float max_curvature, float min_weight) const {
  if (weight_ < min_weight || weight_ <= 0.0f) return Eigen::Vector3f::Zero();
  const Eigen::Vector3d mean = (sum_ / weight_).cast<double>();
  Eigen::Matrix3d covariance;
  covariance << xx_, xy_, xz_, xy_, yy_, yz_, xz_, yz_, zz_;
  covariance = covariance / static_cast<double>(weight_) - mean * mean.transpose();
  const PrincipalAxes<double> axes = principal_axes(covariance);
  const Eigen::Vector3d lambda = axes.values;  // ascending
  const double total = lambda.sum();
  if (!(total > 1e-12)) return Eigen::Vector3f::Zero();
  // A line (points along one scan ring) has no defined normal: demand a
  // second direction of spread worth a few percent of the first.
  if (lambda[1] < 0.02 * lambda[2]) return Eigen::Vector3f::Zero();
  if (lambda[0] / total > static_cast<double>(max_curvature)) return Eigen::Vector3f::Zero();
  const Eigen::Vector3d n = axes.normal();
  if (!n.allFinite()) return Eigen::Vector3f::Zero();
  return n.normalized().cast<float>();
}

namespace {

// The 8 image directions as (row, column) steps; direction d's opposite is
// d + 4 (mod 8).
constexpr std::array<std::pair<int, int>, 8> kDirections = {
    {{-1, -1}, {-1, 0}, {-1, 1}, {0, 1}, {1, 1}, {1, 0}, {1, -1}, {0, -1}}};

// tanh by its [3/2] Pade approximant (within 2% of it, exact at 0 and in
// the limits): the link strength is evaluated 16 times per normal.
float soft_tanh(float x) {
  if (x >= 3.0f) return 1.0f;
  if (x <= -3.0f) return -1.0f;
  const float x2 = x * x;
  return x * (27.0f + x2) / (27.0f + 9.0f * x2);
}

float link_strength(float jump, float expected, const RangeNormalConfig& config) {
  const float ratio = jump / expected;
  return 0.5f * (1.0f - soft_tanh((ratio - config.link_centre) / config.link_width));
}

Eigen::Vector3f towards_sensor(const Eigen::Vector3f& n, const Eigen::Vector3f& p) {
  return n.dot(p) > 0.0f ? Eigen::Vector3f(-n) : n;
}

}  // namespace

void range_image_normals(const RangeImage& image, const std::vector<Eigen::Vector3f>& points,
                         const std::vector<std::uint32_t>& queries, const RangeNormalConfig& config,
                         std::vector<Eigen::Vector3f>& normals) {
  normals.assign(queries.size(), Eigen::Vector3f::Zero());
  if (image.rows() == 0) return;
  const int stride = image.column_stride();
  const int steps = std::max(config.steps, 1);
  for (std::size_t q = 0; q < queries.size(); ++q) {
    const std::uint32_t index = queries[q];
    const std::int32_t pixel = image.pixel_of(index);
    if (pixel < 0) continue;
    const int row = pixel / image.cols();
    const int col = pixel % image.cols();
    const Eigen::Vector3f& centre = points[index];
    const float centre_range = centre.norm();
    const float floor = std::max(config.jump_floor * centre_range, 1e-3f);

    // The first step's range jump in every direction: the jump expected on
    // the opposite side when the surface runs smoothly through the centre.
    std::array<float, 8> first_jump;
    for (std::size_t d = 0; d < kDirections.size(); ++d) {
      const int r = row + kDirections[d].first;
      const int c = col + kDirections[d].second * stride;
      first_jump[d] = image.at(r, c) == RangeImage::kEmpty
                          ? -1.0f
                          : std::abs(image.range_at(r, c) - centre_range);
    }

    PlaneAccumulator plane;
    plane.add(Eigen::Vector3f::Zero(), 1.0f);
    float off_row_weight = 0.0f;  // linked weight off the point's own image row
    float off_column_weight = 0.0f;
    for (std::size_t d = 0; d < kDirections.size(); ++d) {
      float chain = 1.0f;
      float previous_range = centre_range;
      float previous_jump = first_jump[(d + 4) % 8];
      for (int k = 1; k <= steps; ++k) {
        const int r = row + k * kDirections[d].first;
        const int c = col + k * kDirections[d].second * stride;
        const std::int32_t neighbour = image.at(r, c);
        if (neighbour == RangeImage::kEmpty || static_cast<std::uint32_t>(neighbour) == index) {
          continue;
        }
        const float range = image.range_at(r, c);
        const float jump = std::abs(range - previous_range);
        chain *= link_strength(jump, std::max(previous_jump, floor), config);
        if (chain < 0.05f) break;
        plane.add(points[static_cast<std::size_t>(neighbour)] - centre, chain);
        if (kDirections[d].first != 0) off_row_weight += chain;
        if (kDirections[d].second != 0) off_column_weight += chain;
        previous_jump = jump;
        previous_range = range;
      }
    }
    if (std::min(off_row_weight, off_column_weight) < config.min_off_line_weight) continue;
    const Eigen::Vector3f n = plane.normal(config.max_curvature, config.min_weight);
    if (!n.isZero()) normals[q] = towards_sensor(n, centre);
  }
}

void knn_normals(const std::vector<Eigen::Vector3f>& points,
                 const std::vector<std::uint32_t>& candidates,
                 const std::vector<std::uint32_t>& queries, const KnnNormalConfig& config,
                 std::vector<Eigen::Vector3f>& normals) {
  normals.assign(queries.size(), Eigen::Vector3f::Zero());
  if (!(config.radius > 0.0f) || candidates.empty()) return;
  const float inv_cell = 1.0f / config.radius;

  // Bucket the candidates by grid cell (a counting sort through the table).
  VoxelIndexTable table;
  table.reset(candidates.size() / 4 + 16);
  std::vector<std::int32_t> cell_of(candidates.size(), -1);
  std::vector<std::uint32_t> bucket_size;
  for (std::size_t k = 0; k < candidates.size(); ++k) {
    const auto cell = voxel_coords(points[candidates[k]], inv_cell);
    if (!cell) continue;
    bool inserted = false;
    const std::int32_t bucket = table.find_or_insert(
        pack_voxel(*cell), static_cast<std::int32_t>(bucket_size.size()), inserted);
    if (inserted) bucket_size.push_back(0);
    ++bucket_size[static_cast<std::size_t>(bucket)];
    cell_of[k] = bucket;
  }
  std::vector<std::uint32_t> bucket_start(bucket_size.size() + 1, 0);
  for (std::size_t b = 0; b < bucket_size.size(); ++b) {
    bucket_start[b + 1] = bucket_start[b] + bucket_size[b];
  }
  std::vector<std::uint32_t> sorted(bucket_start.back());
  std::vector<std::uint32_t> fill(bucket_start.begin(), bucket_start.end() - 1);
  for (std::size_t k = 0; k < candidates.size(); ++k) {
    if (cell_of[k] >= 0) sorted[fill[static_cast<std::size_t>(cell_of[k])]++] = candidates[k];
  }

  const float radius_sq = config.radius * config.radius;
  const std::size_t k_max = static_cast<std::size_t>(std::max(config.neighbours, 3));
  std::vector<std::pair<float, std::uint32_t>> found;
  for (std::size_t q = 0; q < queries.size(); ++q) {
    const Eigen::Vector3f& centre = points[queries[q]];
    const auto cell = voxel_coords(centre, inv_cell);
    if (!cell) continue;
    found.clear();
    for (int dx = -1; dx <= 1; ++dx) {
      for (int dy = -1; dy <= 1; ++dy) {
        for (int dz = -1; dz <= 1; ++dz) {
          const std::int32_t bucket = table.find(pack_voxel(*cell + Eigen::Vector3i(dx, dy, dz)));
          if (bucket < 0) continue;
          const auto b = static_cast<std::size_t>(bucket);
          for (std::uint32_t s = bucket_start[b]; s < bucket_start[b + 1]; ++s) {
            const float d = (points[sorted[s]] - centre).squaredNorm();
            if (d <= radius_sq) found.emplace_back(d, sorted[s]);
          }
        }
      }
    }
    if (found.size() < static_cast<std::size_t>(config.min_neighbours)) continue;
    const std::size_t keep = std::min(found.size(), k_max);
    std::partial_sort(found.begin(), found.begin() + static_cast<long>(keep), found.end());
    PlaneAccumulator plane;
    for (std::size_t j = 0; j < keep; ++j) {
      plane.add(points[found[j].second] - centre, 1.0f);
    }
    const Eigen::Vector3f n =
        plane.normal(config.max_curvature, static_cast<float>(config.min_neighbours));
    if (!n.isZero()) normals[q] = towards_sensor(n, centre);
  }
}

}  // namespace waymark::odometry
