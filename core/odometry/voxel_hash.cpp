#include "odometry/voxel_hash.hpp"

namespace waymark::odometry {

std::vector<std::uint32_t> voxel_downsample(const std::vector<Eigen::Vector3f>& points,
                                            const std::vector<std::uint32_t>& candidates,
                                            float voxel_size, VoxelIndexTable& table) {
  std::vector<std::uint32_t> kept;
  if (!(voxel_size > 0.0f)) return candidates;
  const float inv_size = 1.0f / voxel_size;
  // A scan keeps a small share of its points (KITTI: 1 in 6 at 0.5 m); a
  // table sized for that stays in cache and grows when a cloud keeps more.
  table.reset(candidates.size() / 8 + 16);
  kept.reserve(candidates.size() / 4 + 16);
  // Scans come in sweep order, so runs of consecutive points share a voxel:
  // a point in the previous point's voxel cannot be the first in it, and
  // skipping the table for it saves most of the lookups.
  VoxelKey previous = ~VoxelKey{0};
  for (const std::uint32_t index : candidates) {
    const auto cell = voxel_coords(points[index], inv_size);
    if (!cell) continue;
    const VoxelKey key = pack_voxel(*cell);
    if (key == previous) continue;
    previous = key;
    bool inserted = false;
    table.find_or_insert(key, static_cast<std::int32_t>(kept.size()), inserted);
    if (inserted) kept.push_back(index);
  }
  return kept;
}

}  // namespace waymark::odometry
