#include "tiles/cloud_tiling.hpp"

#include <time.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <unordered_map>

#include "common/error.hpp"
#include "tiles/tile_key.hpp"

namespace waymark::tiles {

std::vector<TilePoints> split_levels(const TilePoints& points,
                                     const std::vector<std::uint8_t>& levels, int level_count) {
  std::vector<TilePoints> parts(static_cast<std::size_t>(level_count));
  for (TilePoints& part : parts) {
    part.cloud = points.cloud.empty_like();
    part.has_session = points.has_session;
  }
  for (std::size_t i = 0; i < points.size(); ++i) {
    if (levels[i] == kDroppedLevel) continue;
    const std::size_t level = std::min<std::size_t>(levels[i], parts.size() - 1);
    parts[level].cloud.push_back_from(points.cloud, i);
    if (points.has_session) parts[level].session.push_back(points.session[i]);
  }
  return parts;
}

namespace {

// CPU time of this thread: throughput on one core, which other processes
// sharing the machine do not distort the way they distort wall time.
double thread_seconds() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

struct GridIndex {
  std::int64_t x, y, z;
  bool operator==(const GridIndex&) const = default;
};

struct GridHash {
  std::size_t operator()(const GridIndex& g) const {
    const auto u = [](std::int64_t v) { return static_cast<std::uint64_t>(v); };
    return static_cast<std::size_t>(u(g.x) * 73856093ULL ^ u(g.y) * 19349663ULL ^
                                    u(g.z) * 83492791ULL);
  }
};

// The points of one cell, positions relative to its origin.
TilePoints cell_points(const PointCloud& cloud, const std::vector<std::uint32_t>& members,
                       const Vec3d& origin, const CloudTilingOptions& options) {
  TilePoints t;
  t.cloud.origin = origin;
  t.cloud.enable(cloud.fields & (kIntensity | kLabel | kRgb));
  t.cloud.reserve(members.size());
  t.has_session = options.with_session;
  if (t.has_session) t.session.assign(members.size(), options.session);
  for (std::uint32_t i : members) {
    t.cloud.xyz.push_back((cloud.position(i) - origin).cast<float>());
    if (t.cloud.has_intensity()) t.cloud.intensity.push_back(cloud.intensity[i]);
    if (t.cloud.has_label()) t.cloud.label.push_back(cloud.label[i]);
    if (t.cloud.has_rgb()) t.cloud.rgb.push_back(cloud.rgb[i]);
  }
  return t;
}

// The quantisation cell a tile-relative position rounds to.
GridIndex quantum_of(const Vec3d& p, const TileQuantization& q) {
  const Vec3d k = ((p - q.grid_origin) / q.step).array().round();
  return {static_cast<std::int64_t>(k.x()), static_cast<std::int64_t>(k.y()),
          static_cast<std::int64_t>(k.z())};
}

bool same_label(const TilePoints& original, std::uint32_t i, const TilePoints& decoded,
                std::size_t j) {
  return !original.cloud.has_label() || !decoded.cloud.has_label() ||
         original.cloud.label[i] == decoded.cloud.label[j];
}

// Pairs every decoded point with an original and returns the largest
// distance of a pair. The codec reorders points, so pairs are found by
// position: first an unused original that rounds to the same quantum (a
// correct decode sits on its original's quantum, so in a dense scan this
// pairs every point with its own original, where a greedy nearest-neighbour
// match would let one decode take a neighbour's original and leave the
// neighbour a worse one); the few left over (an original on a rounding
// boundary) take the nearest unused original one quantum away.
double matched_error(const TilePoints& original, const TilePoints& decoded,
                     const TileQuantization& q, std::uint64_t& unmatched) {
  std::unordered_map<GridIndex, std::vector<std::uint32_t>, GridHash> quanta;
  for (std::size_t i = 0; i < original.size(); ++i) {
    quanta[quantum_of(original.cloud.xyz[i].cast<double>(), q)].push_back(
        static_cast<std::uint32_t>(i));
  }
  const Vec3d shift = decoded.cloud.origin - original.cloud.origin;
  std::vector<bool> used(original.size(), false);
  std::vector<GridIndex> keys(decoded.size());
  std::vector<std::size_t> left_over;
  double worst = 0.0;
  const auto pair = [&](const Vec3d& p, std::uint32_t i) {
    used[i] = true;
    worst = std::max(worst, (original.cloud.xyz[i].cast<double>() - p).norm());
  };
  for (std::size_t j = 0; j < decoded.size(); ++j) {
    const Vec3d p = shift + decoded.cloud.xyz[j].cast<double>();
    keys[j] = quantum_of(p, q);
    bool paired = false;
    if (const auto it = quanta.find(keys[j]); it != quanta.end()) {
      for (std::uint32_t i : it->second) {
        if (used[i] || !same_label(original, i, decoded, j)) continue;
        pair(p, i);
        paired = true;
        break;
      }
    }
    if (!paired) left_over.push_back(j);
  }
  for (std::size_t j : left_over) {
    const Vec3d p = shift + decoded.cloud.xyz[j].cast<double>();
    double best = std::numeric_limits<double>::infinity();
    std::uint32_t best_index = 0;
    for (std::int64_t dx = -1; dx <= 1; ++dx) {
      for (std::int64_t dy = -1; dy <= 1; ++dy) {
        for (std::int64_t dz = -1; dz <= 1; ++dz) {
          const auto it = quanta.find({keys[j].x + dx, keys[j].y + dy, keys[j].z + dz});
          if (it == quanta.end()) continue;
          for (std::uint32_t i : it->second) {
            if (used[i] || !same_label(original, i, decoded, j)) continue;
            const double d = (original.cloud.xyz[i].cast<double>() - p).norm();
            if (d < best) {
              best = d;
              best_index = i;
            }
          }
        }
      }
    }
    if (!std::isfinite(best)) {
      ++unmatched;
      continue;
    }
    pair(p, best_index);
  }
  return worst;
}

// Cuts the cloud into cells and levels and encodes every tile.
void encode_pass(const PointCloud& cloud, const TileGrid& grid, const CloudTilingOptions& options,
                 std::vector<TilePoints>& originals, std::vector<std::string>& encoded,
                 CloudTilingReport& report) {
  std::map<CellKey, std::vector<std::uint32_t>> cells;
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    cells[grid.cell_of(cloud.position(i))].push_back(static_cast<std::uint32_t>(i));
  }
  for (const auto& [cell, members] : cells) {
    const Vec3d origin = grid.cell_origin(cell);
    TilePoints points = cell_points(cloud, members, origin, options);
    std::vector<TilePoints> parts;
    if (options.levels_of_detail) {
      parts = split_levels(points, assign_levels(points.cloud, options.lod, origin),
                           options.lod.levels());
    } else {
      parts.push_back(std::move(points));
    }
    for (TilePoints& part : parts) {
      if (part.size() == 0) continue;
      encoded.push_back(encode_tile(part, options.codec));
      report.bytes += encoded.back().size();
      report.points += part.size();
      originals.push_back(std::move(part));
    }
  }
}

}  // namespace

CloudTilingReport encode_cloud_as_tiles(const PointCloud& cloud,
                                        const CloudTilingOptions& options) {
  cloud.check_consistent();
  const TileGrid grid(options.tile_edge);
  if (options.levels_of_detail) check_lod_config(options.lod, "level of detail");
  CloudTilingReport report;
  std::vector<TilePoints> originals;
  std::vector<std::string> encoded;
  if (options.timing_passes < 1) throw InputError("tile encoding", "timing passes must be >= 1");
  // Several encoding passes as well, the fastest counts (see decoding below).
  report.encode_seconds = std::numeric_limits<double>::infinity();
  for (int pass = 0; pass < options.timing_passes; ++pass) {
    originals.clear();
    encoded.clear();
    report.bytes = report.points = 0;
    const double encode_start = thread_seconds();
    encode_pass(cloud, grid, options, originals, encoded, report);
    report.encode_seconds = std::min(report.encode_seconds, thread_seconds() - encode_start);
  }
  report.tiles = encoded.size();

  // Several decoding passes, the fastest counts: the first also pays for the
  // allocator's first touch of fresh memory, which a serving process has
  // not, and the others show what the machine's other load leaves us.
  std::vector<TilePoints> decoded(encoded.size());
  report.decode_seconds = std::numeric_limits<double>::infinity();
  for (int pass = 0; pass < options.timing_passes; ++pass) {
    const double decode_start = thread_seconds();
    for (std::size_t t = 0; t < encoded.size(); ++t) decoded[t] = decode_tile(encoded[t], "tile");
    report.decode_seconds = std::min(report.decode_seconds, thread_seconds() - decode_start);
  }

  if (options.measure_attributes) {
    for (const TilePoints& tile : originals) {
      const TileByteBreakdown b = measure_tile_bytes(tile, options.codec);
      report.breakdown.total += b.total;
      report.breakdown.position += b.position;
      report.breakdown.rgb += b.rgb;
      report.breakdown.intensity += b.intensity;
      report.breakdown.label += b.label;
      report.breakdown.session += b.session;
    }
  }
  for (std::size_t t = 0; t < originals.size(); ++t) {
    const TileQuantization q = plan_quantization(originals[t].cloud, options.codec);
    report.error_bound = std::max(report.error_bound, q.error_bound);
    report.max_error =
        std::max(report.max_error, matched_error(originals[t], decoded[t], q, report.unmatched));
    if (decoded[t].size() != originals[t].size()) {
      report.unmatched += originals[t].size() > decoded[t].size()
                              ? originals[t].size() - decoded[t].size()
                              : decoded[t].size() - originals[t].size();
    }
  }
  return report;
}

}  // namespace waymark::tiles
