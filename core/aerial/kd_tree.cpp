#include "aerial/kd_tree.hpp"

#include <algorithm>
#include <numeric>

namespace waymark::aerial {

namespace {
constexpr std::uint32_t kLeafSize = 8;
}

KdTree::KdTree(const std::vector<Eigen::Vector3d>& points) : points_(points) {
  if (points.empty()) return;
  order_.assign(points.size(), 0u);
  std::iota(order_.begin(), order_.end(), 0u);
  nodes_.reserve(2 * points.size() / kLeafSize + 2);
  build(0, static_cast<std::uint32_t>(points.size()));
  // Store points in tree order so leaves are contiguous in memory.
  std::vector<Eigen::Vector3d> sorted(points.size());
  for (std::size_t i = 0; i < order_.size(); ++i) sorted[i] = points[order_[i]];
  points_.swap(sorted);
}

int KdTree::build(std::uint32_t begin, std::uint32_t end) {
  const int id = static_cast<int>(nodes_.size());
  nodes_.push_back({begin, end, -1, -1, -1, 0.0});
  if (end - begin <= kLeafSize) return id;
  Eigen::Vector3d lo = points_[order_[begin]], hi = lo;
  for (std::uint32_t i = begin; i < end; ++i) {
    lo = lo.cwiseMin(points_[order_[i]]);
    hi = hi.cwiseMax(points_[order_[i]]);
  }
  int axis = 0;
  (hi - lo).maxCoeff(&axis);
  if (!(hi(axis) > lo(axis))) return id;  // all coincident: one leaf
  const std::uint32_t mid = begin + (end - begin) / 2;
  std::nth_element(
      order_.begin() + begin, order_.begin() + mid, order_.begin() + end,
      [&](std::uint32_t a, std::uint32_t b) { return points_[a](axis) < points_[b](axis); });
  const double split = points_[order_[mid]](axis);
  const int left = build(begin, mid);
  const int right = build(mid, end);
  Node& node = nodes_[static_cast<std::size_t>(id)];
  node.axis = axis;
  node.split = split;
  node.left = left;
  node.right = right;
  return id;
}

int KdTree::nearest(const Eigen::Vector3d& q, double max_distance, double* distance_sq) const {
  int index = -1;
  double best = max_distance * max_distance;
  if (nodes_.empty()) return -1;
  // Explicit stack of (node, squared distance to its region along the split).
  std::pair<int, double> stack[64];
  int top = 0;
  stack[top++] = {0, 0.0};
  while (top > 0) {
    const auto [id, bound] = stack[--top];
    if (bound >= best) continue;
    const Node& node = nodes_[static_cast<std::size_t>(id)];
    if (node.axis < 0) {
      for (std::uint32_t i = node.begin; i < node.end; ++i) {
        const double d = (points_[i] - q).squaredNorm();
        if (d < best) {
          best = d;
          index = static_cast<int>(order_[i]);
        }
      }
      continue;
    }
    const double diff = q(node.axis) - node.split;
    const int near = diff < 0.0 ? node.left : node.right;
    const int far = diff < 0.0 ? node.right : node.left;
    if (top + 2 > 64) continue;  // depth is logarithmic; never reached in practice
    stack[top++] = {far, std::max(bound, diff * diff)};
    stack[top++] = {near, bound};
  }
  if (index >= 0 && distance_sq) *distance_sq = best;
  return index;
}

int KdTree::knn(const Eigen::Vector3d& q, int k, int* indices, double* distances_sq) const {
  k = std::clamp(k, 0, kMaxK);
  if (nodes_.empty() || k == 0) return 0;
  int found = 0;
  const auto worst = [&]() { return found < k ? 1e300 : distances_sq[found - 1]; };
  std::pair<int, double> stack[64];
  int top = 0;
  stack[top++] = {0, 0.0};
  while (top > 0) {
    const auto [id, bound] = stack[--top];
    if (bound >= worst()) continue;
    const Node& node = nodes_[static_cast<std::size_t>(id)];
    if (node.axis < 0) {
      for (std::uint32_t i = node.begin; i < node.end; ++i) {
        const double d = (points_[i] - q).squaredNorm();
        if (d >= worst()) continue;
        // Insertion into the sorted list of the best k.
        int slot = found < k ? found++ : k - 1;
        while (slot > 0 && distances_sq[slot - 1] > d) {
          distances_sq[slot] = distances_sq[slot - 1];
          indices[slot] = indices[slot - 1];
          --slot;
        }
        distances_sq[slot] = d;
        indices[slot] = static_cast<int>(order_[i]);
      }
      continue;
    }
    const double diff = q(node.axis) - node.split;
    const int near = diff < 0.0 ? node.left : node.right;
    const int far = diff < 0.0 ? node.right : node.left;
    if (top + 2 > 64) continue;
    stack[top++] = {far, std::max(bound, diff * diff)};
    stack[top++] = {near, bound};
  }
  return found;
}

}  // namespace waymark::aerial
