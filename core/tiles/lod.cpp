#include "tiles/lod.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>

#include "common/error.hpp"
#include "tiles/tile_key.hpp"

namespace waymark::tiles {

namespace {

constexpr int kAxisBits = 21;
constexpr std::int64_t kAxisMax = (std::int64_t{1} << kAxisBits) - 1;
// Below this a level's tile costs more in Draco stream headers, metadata
// and entropy tables (a few hundred bytes a tile) than it holds in points.
constexpr std::size_t kMinLevelPoints = 256;

// Clamped so that a far-away point cannot overflow the integer conversion.
std::int64_t voxel_index(double coordinate, double voxel) {
  constexpr double kLimit = 4.0e18;
  const double index = std::floor(coordinate / voxel);
  if (!(index > -kLimit)) return static_cast<std::int64_t>(-kLimit);
  if (!(index < kLimit)) return static_cast<std::int64_t>(kLimit);
  return static_cast<std::int64_t>(index);
}

// Runs one thinning level: points still at `unassigned` compete for the voxels
// of size `voxel` that no coarser point occupies. Voxels are found by sorting
// packed voxel keys, which is much cheaper than a node-based hash map.
void thin_level(const std::vector<Vec3d>& relative, double voxel, std::uint8_t level,
                std::uint8_t unassigned, std::vector<std::uint8_t>& levels) {
  const std::size_t n = relative.size();
  std::vector<std::array<std::int64_t, 3>> index(n);
  std::array<std::int64_t, 3> lowest{INT64_MAX, INT64_MAX, INT64_MAX};
  for (std::size_t i = 0; i < n; ++i) {
    for (int a = 0; a < 3; ++a) {
      index[i][a] = voxel_index(relative[i][a], voxel);
      lowest[a] = std::min(lowest[a], index[i][a]);
    }
  }
  // Keys relative to the lowest voxel; an extent beyond 2^21 voxels an axis
  // (not a tile) merges the far voxels, which only coarsens the thinning.
  std::vector<std::pair<std::uint64_t, std::uint32_t>> keyed(n);
  for (std::size_t i = 0; i < n; ++i) {
    std::uint64_t key = 0;
    for (int a = 0; a < 3; ++a) {
      const std::int64_t offset = index[i][a] - lowest[a];
      key = (key << kAxisBits) | static_cast<std::uint64_t>(std::min(offset, kAxisMax));
    }
    keyed[i] = {key, static_cast<std::uint32_t>(i)};
  }
  std::sort(keyed.begin(), keyed.end());
  for (std::size_t begin = 0; begin < n;) {
    std::size_t end = begin;
    bool occupied = false;
    std::size_t best = n;
    double best_d2 = std::numeric_limits<double>::infinity();
    const auto& v = index[keyed[begin].second];
    const Vec3d centre((static_cast<double>(v[0]) + 0.5) * voxel,
                       (static_cast<double>(v[1]) + 0.5) * voxel,
                       (static_cast<double>(v[2]) + 0.5) * voxel);
    for (; end < n && keyed[end].first == keyed[begin].first; ++end) {
      const std::uint32_t i = keyed[end].second;
      if (levels[i] != unassigned) {
        occupied = true;
        continue;
      }
      const double d2 = (relative[i] - centre).squaredNorm();
      if (d2 < best_d2) {  // the sort keeps equal keys by index: ties go to the lower one
        best_d2 = d2;
        best = i;
      }
    }
    if (!occupied && best < n) levels[best] = level;
    begin = end;
  }
}

// A level of fewer than kMinLevelPoints points joins the next coarser level
// (finest first, so a chain of small levels ends up in one): its own tile
// would cost more in per-stream headers and entropy tables than a viewer
// saves by not fetching it, and the coarser level only gets denser, so its
// geometric error still holds.
void fold_small_levels(std::vector<std::uint8_t>& levels, int level_count) {
  std::vector<std::size_t> count(static_cast<std::size_t>(level_count), 0);
  for (std::uint8_t l : levels) {
    if (l != kDroppedLevel) ++count[l];
  }
  for (int l = level_count - 1; l > 0; --l) {
    const auto fine = static_cast<std::uint8_t>(l);
    if (count[fine] == 0 || count[fine] >= kMinLevelPoints) continue;
    for (std::uint8_t& level : levels) {
      if (level == fine) level = static_cast<std::uint8_t>(fine - 1);
    }
    count[fine - 1] += count[fine];
  }
}

}  // namespace

void check_lod_config(const LodConfig& config, const std::string& source) {
  if (config.levels() > kMaxLevels) {
    throw InputError(source, "at most " + std::to_string(kMaxLevels - 1) +
                                 " thinned levels of detail, got " +
                                 std::to_string(config.voxel_m.size()));
  }
  double previous = std::numeric_limits<double>::infinity();
  for (double v : config.voxel_m) {
    if (!std::isfinite(v) || v <= 0.0 || v >= previous) {
      throw InputError(source,
                       "level-of-detail voxel sizes must be positive and strictly decreasing");
    }
    previous = v;
  }
  const double r = config.resolution_m;
  if (!std::isfinite(r) || r < 0.0 || (r > 0.0 && r >= previous)) {
    throw InputError(source,
                     "map resolution must be 0 or positive and below the finest "
                     "level-of-detail voxel");
  }
}

std::vector<std::uint8_t> assign_levels(const PointCloud& cloud, const LodConfig& config,
                                        const Vec3d& grid_origin) {
  check_lod_config(config, "level of detail");
  const auto finest = static_cast<std::uint8_t>(config.levels() - 1);
  const bool thinned_finest = config.resolution_m > 0.0;
  // With a resolution, points start dropped and the finest level competes
  // for its voxels like the coarser ones; without, the rest is the finest.
  const std::uint8_t unassigned = thinned_finest ? kDroppedLevel : finest;
  std::vector<std::uint8_t> levels(cloud.size(), unassigned);
  if ((config.voxel_m.empty() && !thinned_finest) || cloud.empty()) return levels;
  std::vector<Vec3d> relative(cloud.size());
  const Vec3d shift = cloud.origin - grid_origin;
  for (std::size_t i = 0; i < cloud.size(); ++i) relative[i] = shift + cloud.xyz[i].cast<double>();
  for (std::size_t l = 0; l < config.voxel_m.size(); ++l) {
    thin_level(relative, config.voxel_m[l], static_cast<std::uint8_t>(l), unassigned, levels);
  }
  if (thinned_finest) thin_level(relative, config.resolution_m, finest, unassigned, levels);
  fold_small_levels(levels, config.levels());
  return levels;
}

}  // namespace waymark::tiles
