#pragma once
// Voxel keys and a flat open-addressing hash table from voxel key to a dense
// index: the store under the odometry's bounded local map (odometry/local_map)
// and its voxel thinning. The odometry touches a voxel table hundreds of
// thousands of times a frame; a flat table with linear probing keeps those
// lookups in one or two cache lines, several times faster than
// std::unordered_map here. The local map on it is mutable and bounded
// (points added every frame, at most max_points_per_voxel a voxel, voxels
// pruned by distance, age and count, the table re-keyed as they go);
// registration's PointGrid (registration/point_grid.hpp) is a build-once,
// read-only neighbour index of one thinned cloud, with lazily cached
// normals, and the aerial KdTree (aerial/kd_tree.hpp) an exact k-nearest
// index of one whole cloud: different jobs, kept apart.
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <optional>
#include <vector>

namespace waymark::odometry {

using VoxelKey = std::uint64_t;

// Voxel coordinates are packed into 21 bits each, so a grid spans +-2^20
// voxels per axis (+-31 km at 3 cm, +-1000 km at 1 m).
inline constexpr std::int64_t kVoxelCoordLimit = (1 << 20) - 1;

inline VoxelKey pack_voxel(std::int64_t x, std::int64_t y, std::int64_t z) {
  constexpr std::int64_t kBias = 1 << 20;
  return (static_cast<VoxelKey>(x + kBias) << 42) | (static_cast<VoxelKey>(y + kBias) << 21) |
         static_cast<VoxelKey>(z + kBias);
}

// The voxel of point p for cells of size 1/inv_size, or nothing when the
// point is not finite or lies outside the grid's range.
inline std::optional<Eigen::Vector3i> voxel_coords(const Eigen::Vector3f& p, float inv_size) {
  const Eigen::Vector3f s = p * inv_size;
  const float limit = static_cast<float>(kVoxelCoordLimit);
  if (!(std::abs(s.x()) < limit && std::abs(s.y()) < limit && std::abs(s.z()) < limit)) {
    return std::nullopt;  // also rejects NaN, which fails every comparison
  }
  // floor without a libm call (baseline x86-64 has no SSE4.1 round): this
  // runs for every point of every scan.
  const auto floor_int = [](float v) {
    const int i = static_cast<int>(v);
    return v < static_cast<float>(i) ? i - 1 : i;
  };
  return Eigen::Vector3i(floor_int(s.x()), floor_int(s.y()), floor_int(s.z()));
}

inline VoxelKey pack_voxel(const Eigen::Vector3i& c) {
  return pack_voxel(c.x(), c.y(), c.z());
}

// Maps voxel keys to int32 values (indices into a caller's dense array).
class VoxelIndexTable {
 public:
  static constexpr std::int32_t kMissing = -1;

  // Drops every entry and sizes the table for `expected` keys. A table
  // that is already large enough is kept (only cleared) unless it is more
  // than 8 times too large, so alternating sizes do not reallocate.
  void reset(std::size_t expected) {
    std::size_t capacity = 64;
    while (capacity < 2 * expected) capacity *= 2;
    if (keys_.size() >= capacity && keys_.size() <= 8 * capacity) capacity = keys_.size();
    if (capacity != keys_.size()) {
      keys_.assign(capacity, kEmpty);
      values_.assign(capacity, kMissing);
    } else {
      std::fill(keys_.begin(), keys_.end(), kEmpty);
    }
    set_capacity(capacity);
  }

  std::size_t size() const { return size_; }

  std::int32_t find(VoxelKey key) const {
    if (keys_.empty()) return kMissing;
    for (std::size_t slot = home(key);; slot = (slot + 1) & mask_) {
      if (keys_[slot] == key) return values_[slot];
      if (keys_[slot] == kEmpty) return kMissing;
    }
  }

  // Returns the value stored for `key`, inserting `value` when the key is
  // new. `inserted` tells which happened.
  std::int32_t find_or_insert(VoxelKey key, std::int32_t value, bool& inserted) {
    if (2 * (size_ + 1) > keys_.size()) grow();
    for (std::size_t slot = home(key);; slot = (slot + 1) & mask_) {
      if (keys_[slot] == key) {
        inserted = false;
        return values_[slot];
      }
      if (keys_[slot] == kEmpty) {
        keys_[slot] = key;
        values_[slot] = value;
        ++size_;
        inserted = true;
        return value;
      }
    }
  }

 private:
  // Packed keys never set the top bit, so all ones marks an empty slot.
  static constexpr VoxelKey kEmpty = ~VoxelKey{0};

  // Fibonacci hashing: the top bits of the product mix all key bits.
  std::size_t home(VoxelKey key) const {
    return static_cast<std::size_t>((key * 0x9E3779B97F4A7C15ull) >> shift_);
  }

  void set_capacity(std::size_t capacity) {
    mask_ = capacity - 1;
    shift_ = 64;
    for (std::size_t c = capacity; c > 1; c >>= 1) --shift_;
    size_ = 0;
  }

  void grow() {
    std::vector<VoxelKey> old_keys = std::move(keys_);
    std::vector<std::int32_t> old_values = std::move(values_);
    const std::size_t capacity = old_keys.empty() ? 64 : 2 * old_keys.size();
    keys_.assign(capacity, kEmpty);
    values_.assign(capacity, kMissing);
    set_capacity(capacity);
    bool inserted = false;
    for (std::size_t i = 0; i < old_keys.size(); ++i) {
      if (old_keys[i] != kEmpty) find_or_insert(old_keys[i], old_values[i], inserted);
    }
  }

  std::vector<VoxelKey> keys_;
  std::vector<std::int32_t> values_;
  std::size_t mask_ = 0;
  int shift_ = 64;
  std::size_t size_ = 0;
};

// Keeps the first point that falls in each voxel of size `voxel_size`,
// returning indices into `points` in input order. Points outside the grid's
// range or not finite are skipped. `table` is scratch space reused across
// calls.
std::vector<std::uint32_t> voxel_downsample(const std::vector<Eigen::Vector3f>& points,
                                            const std::vector<std::uint32_t>& candidates,
                                            float voxel_size, VoxelIndexTable& table);

}  // namespace waymark::odometry
