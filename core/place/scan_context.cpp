#include "place/scan_context.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace waymark::place {

std::size_t ScanContext::occupied_cells() const {
  return static_cast<std::size_t>(
      std::count_if(cells.begin(), cells.end(), [](float v) { return v > 0.0f; }));
}

namespace {

void finish_keys(ScanContext& sc) {
  const int R = sc.rings, S = sc.sectors;
  sc.ring_key.assign(static_cast<std::size_t>(R), 0.0f);
  sc.sector_key.assign(static_cast<std::size_t>(S), 0.0f);
  sc.column_norm.assign(static_cast<std::size_t>(S), 0.0f);
  for (int s = 0; s < S; ++s) {
    double sum = 0.0, square = 0.0;
    for (int r = 0; r < R; ++r) {
      const float v = sc.cells[static_cast<std::size_t>(s * R + r)];
      const double value = v;
      sum += value;
      square += value * value;
      sc.ring_key[static_cast<std::size_t>(r)] += v;
    }
    sc.sector_key[static_cast<std::size_t>(s)] = static_cast<float>(sum / R);
    sc.column_norm[static_cast<std::size_t>(s)] = static_cast<float>(std::sqrt(square));
  }
  for (float& v : sc.ring_key) v /= static_cast<float>(S);
}

void check_options(const ScanContextOptions& o) {
  if (o.rings < 1 || o.sectors < 2 || !(o.max_range_m > o.min_range_m) || !(o.min_range_m >= 0) ||
      !(o.max_height_m > 0)) {
    throw std::invalid_argument("scan context: rings >= 1, sectors >= 2, 0 <= min < max range");
  }
}

}  // namespace

ScanContext make_scan_context(const std::vector<Eigen::Vector3f>& points,
                              const ScanContextOptions& options, const Eigen::Isometry3d& level,
                              const Eigen::Vector2d& shift_xy) {
  check_options(options);
  ScanContext sc;
  sc.rings = options.rings;
  sc.sectors = options.sectors;
  sc.cells.assign(static_cast<std::size_t>(sc.rings * sc.sectors), 0.0f);
  const Eigen::Matrix3f rot = level.linear().cast<float>();
  const Eigen::Vector3f shift(static_cast<float>(level.translation().x() - shift_xy.x()),
                              static_cast<float>(level.translation().y() - shift_xy.y()),
                              static_cast<float>(level.translation().z()));
  const float max_r = static_cast<float>(options.max_range_m);
  const float min_r2 = static_cast<float>(options.min_range_m * options.min_range_m);
  const float ring_scale = static_cast<float>(options.rings) / max_r;
  const float sector_scale = static_cast<float>(options.sectors / (2.0 * M_PI));
  const float offset = static_cast<float>(options.height_offset_m);
  const float cap = static_cast<float>(options.max_height_m);
  for (const Eigen::Vector3f& raw : points) {
    if (!raw.allFinite()) continue;
    const Eigen::Vector3f p = rot * raw + shift;
    const float r2 = p.x() * p.x() + p.y() * p.y();
    if (r2 < min_r2) continue;
    const float r = std::sqrt(r2);
    if (r >= max_r) continue;
    const int ring = std::min(sc.rings - 1, static_cast<int>(r * ring_scale));
    const float azimuth = std::atan2(p.y(), p.x()) + static_cast<float>(M_PI);  // 0 .. 2 pi
    const int sector = std::min(sc.sectors - 1, static_cast<int>(azimuth * sector_scale));
    const float h = std::clamp(p.z() + offset, 0.0f, cap);
    // A point on the ground level still marks its cell as seen.
    const float value = std::max(h, 1e-3f);
    float& cell = sc.cells[static_cast<std::size_t>(sector * sc.rings + ring)];
    cell = std::max(cell, value);
  }
  finish_keys(sc);
  return sc;
}

ScanContext make_scan_context(const PointCloud& cloud, const ScanContextOptions& options,
                              const Eigen::Isometry3d& level, const Eigen::Vector2d& shift_xy) {
  // Fold the cloud's origin into the levelling transform (float offsets stay small).
  Eigen::Isometry3d with_origin = level * Eigen::Translation3d(cloud.origin);
  return make_scan_context(cloud.xyz, options, with_origin, shift_xy);
}

void update_keys(ScanContext& sc) {
  if (sc.rings < 1 || sc.sectors < 1 ||
      sc.cells.size() != static_cast<std::size_t>(sc.rings * sc.sectors))
    throw std::invalid_argument("scan context: cells do not match rings x sectors");
  finish_keys(sc);
}

double ring_key_distance(const ScanContext& a, const ScanContext& b) {
  if (a.ring_key.size() != b.ring_key.size())
    throw std::invalid_argument("ring keys of different sizes");
  double d = 0.0;
  for (std::size_t i = 0; i < a.ring_key.size(); ++i) {
    const double e = a.ring_key[i] - b.ring_key[i];
    d += e * e;
  }
  return d;
}

namespace {

double distance_at_shift(const ScanContext& q, const ScanContext& c, int shift) {
  const int R = q.rings, S = q.sectors;
  double sum = 0.0;
  int columns = 0;
  for (int s = 0; s < S; ++s) {
    const int t = (s + shift) % S;
    const float nq = q.column_norm[static_cast<std::size_t>(s)];
    const float nc = c.column_norm[static_cast<std::size_t>(t)];
    if (nq <= 0.0f || nc <= 0.0f) continue;
    const float* a = &q.cells[static_cast<std::size_t>(s * R)];
    const float* b = &c.cells[static_cast<std::size_t>(t * R)];
    float dot = 0.0f;
    for (int r = 0; r < R; ++r) dot += a[r] * b[r];
    sum += 1.0 - static_cast<double>(dot / (nq * nc));
    ++columns;
  }
  // Too few shared columns say nothing about the place.
  if (columns < std::max(1, S / 4)) return 1.0;
  return sum / columns;
}

}  // namespace

ScanContextMatch compare_scan_contexts(const ScanContext& query, const ScanContext& candidate,
                                       int shift_candidates) {
  if (query.rings != candidate.rings || query.sectors != candidate.sectors ||
      query.cells.size() != candidate.cells.size() || query.empty()) {
    throw std::invalid_argument("scan contexts of different layouts");
  }
  const int S = query.sectors;
  std::vector<int> shifts;
  if (shift_candidates <= 0 || shift_candidates * 3 >= S) {
    for (int k = 0; k < S; ++k) shifts.push_back(k);
  } else {
    // Sector-key L1 distance per shift; keep the best local minima.
    std::vector<std::pair<double, int>> scored(static_cast<std::size_t>(S));
    for (int k = 0; k < S; ++k) {
      double d = 0.0;
      for (int s = 0; s < S; ++s) {
        d += static_cast<double>(
            std::abs(query.sector_key[static_cast<std::size_t>(s)] -
                     candidate.sector_key[static_cast<std::size_t>((s + k) % S)]));
      }
      scored[static_cast<std::size_t>(k)] = {d, k};
    }
    std::vector<std::pair<double, int>> minima;
    for (int k = 0; k < S; ++k) {
      const double d = scored[static_cast<std::size_t>(k)].first;
      if (d <= scored[static_cast<std::size_t>((k + 1) % S)].first &&
          d <= scored[static_cast<std::size_t>((k + S - 1) % S)].first) {
        minima.push_back(scored[static_cast<std::size_t>(k)]);
      }
    }
    std::sort(minima.begin(), minima.end());
    const int keep = std::min<int>(shift_candidates, static_cast<int>(minima.size()));
    for (int i = 0; i < keep; ++i) {
      for (int dk = -1; dk <= 1; ++dk)
        shifts.push_back((minima[static_cast<std::size_t>(i)].second + dk + S) % S);
    }
    std::sort(shifts.begin(), shifts.end());
    shifts.erase(std::unique(shifts.begin(), shifts.end()), shifts.end());
  }
  ScanContextMatch best;
  best.distance = 2.0;
  for (int k : shifts) {
    const double d = distance_at_shift(query, candidate, k);
    if (d < best.distance) {
      best.distance = d;
      best.shift = k;
    }
  }
  best.distance = std::min(best.distance, 1.0);
  // Query sector s at azimuth ~ (s + 0.5) * w - pi looks at candidate sector
  // s + shift, so a query direction turns by shift * w into the candidate frame.
  double yaw = best.shift * 2.0 * M_PI / S;
  if (yaw > M_PI) yaw -= 2.0 * M_PI;
  best.yaw_rad = yaw;
  return best;
}

}  // namespace waymark::place
