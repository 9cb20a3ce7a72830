#include "registration/point_grid.hpp"

#include <algorithm>
#include <bit>
#include <cmath>

#include "common/point_fit.hpp"

namespace waymark::registration {

namespace {

constexpr std::uint64_t kEmpty = ~std::uint64_t{0};
constexpr int kCoordBits = 21;
constexpr std::int64_t kCoordOffset = std::int64_t{1} << (kCoordBits - 1);
constexpr std::uint64_t kCoordMask = (std::uint64_t{1} << kCoordBits) - 1;
constexpr float kVoxelsPerCell = 4.0f;

std::uint64_t pack(int x, int y, int z) {
  const auto part = [](int v) { return static_cast<std::uint64_t>(v + kCoordOffset) & kCoordMask; };
  return part(x) | (part(y) << kCoordBits) | (part(z) << (2 * kCoordBits));
}

std::uint64_t mix(std::uint64_t key) {
  return key * 0x9E3779B97F4A7C15ull;
}

// Clamped so absurd coordinates cannot overflow the conversion (they only
// share a far cell, and distances stay exact).
int cell_coord(float v, float inv) {
  constexpr float kLimit = 1.0e9f;
  return static_cast<int>(std::clamp(std::floor(v * inv), -kLimit, kLimit));
}

// Insert-or-find over an open-addressing table (keys, values), growing when
// half full. Returns the value stored for key, inserting `fresh` if absent.
class KeyTable {
 public:
  explicit KeyTable(std::size_t expected) {
    const std::size_t capacity = std::bit_ceil(std::max<std::size_t>(1024, 2 * expected));
    keys_.assign(capacity, kEmpty);
    values_.assign(capacity, 0);
    shift_ = 64 - std::countr_zero(capacity);
  }

  std::uint32_t find_or_insert(std::uint64_t key, std::uint32_t fresh, bool& inserted) {
    if (2 * (size_ + 1) > keys_.size()) grow();
    const std::uint64_t mask = keys_.size() - 1;
    for (std::uint64_t s = mix(key) >> shift_;; s = (s + 1) & mask) {
      if (keys_[s] == key) {
        inserted = false;
        return values_[s];
      }
      if (keys_[s] == kEmpty) {
        keys_[s] = key;
        values_[s] = fresh;
        ++size_;
        inserted = true;
        return fresh;
      }
    }
  }

  std::vector<std::uint64_t>& keys() { return keys_; }
  std::vector<std::uint32_t>& values() { return values_; }

 private:
  void grow() {
    std::vector<std::uint64_t> old_keys = std::move(keys_);
    std::vector<std::uint32_t> old_values = std::move(values_);
    keys_.assign(old_keys.size() * 2, kEmpty);
    values_.assign(old_keys.size() * 2, 0);
    --shift_;
    size_ = 0;
    bool inserted = false;
    for (std::size_t s = 0; s < old_keys.size(); ++s) {
      if (old_keys[s] != kEmpty) find_or_insert(old_keys[s], old_values[s], inserted);
    }
  }

  std::vector<std::uint64_t> keys_;
  std::vector<std::uint32_t> values_;
  std::size_t size_ = 0;
  int shift_ = 0;
};

// The constructor's per-point working arrays, kept per thread between grids
// (fresh pages for every cloud cost more kernel time than filling them).
struct BuildScratch {
  std::vector<std::uint64_t> occupied;
  std::vector<std::uint32_t> kept_cell;
  std::vector<std::uint32_t> kept_point;
  std::vector<std::uint32_t> begin;
};

// Clouds beyond a million points (maps) give their arrays back afterwards.
constexpr std::size_t kKeptScratchPoints = std::size_t{1} << 20;

struct ReleaseLargeScratch {
  BuildScratch& scratch;
  ~ReleaseLargeScratch() {
    if (scratch.kept_point.capacity() > kKeptScratchPoints) scratch = BuildScratch{};
  }
};

BuildScratch& build_scratch() {
  thread_local BuildScratch scratch;
  return scratch;
}

}  // namespace

std::uint64_t PointGrid::key_of(int x, int y, int z) const {
  return pack(x, y, z);
}

std::int64_t PointGrid::slot_of(std::uint64_t key) const {
  if (slot_keys_.empty()) return -1;
  const int shift = 64 - std::countr_zero(slot_keys_.size());
  for (std::uint64_t s = mix(key) >> shift;; s = (s + 1) & slot_mask_) {
    if (slot_keys_[s] == key) return static_cast<std::int64_t>(s);
    if (slot_keys_[s] == kEmpty) return -1;
  }
}

PointGrid::PointGrid(const std::vector<Eigen::Vector3f>& points, const PointGridOptions& options)
    : options_(options),
      cell_(kVoxelsPerCell * options.voxel_m),
      inv_cell_(1.0f / (kVoxelsPerCell * options.voxel_m)) {
  // One pass: each point finds its cell and its voxel within the cell (a bit
  // of the cell's 64-bit occupancy mask); the first point of a voxel is kept.
  KeyTable table(points.size() / 16);
  BuildScratch& scratch = build_scratch();
  const ReleaseLargeScratch release{scratch};
  std::vector<std::uint64_t>& occupied = scratch.occupied;
  std::vector<std::uint32_t>& kept_cell = scratch.kept_cell;
  std::vector<std::uint32_t>& kept_point = scratch.kept_point;
  occupied.clear();
  kept_cell.clear();
  kept_point.clear();
  const float inv_voxel = 1.0f / options.voxel_m;
  for (std::size_t i = 0; i < points.size(); ++i) {
    const Eigen::Vector3f& p = points[i];
    if (!p.allFinite()) continue;
    const int vx = cell_coord(p.x(), inv_voxel);
    const int vy = cell_coord(p.y(), inv_voxel);
    const int vz = cell_coord(p.z(), inv_voxel);
    // Floor division by 4 (an arithmetic shift also floors negatives).
    const int cx = vx >> 2, cy = vy >> 2, cz = vz >> 2;
    bool inserted = false;
    const std::uint32_t cell = table.find_or_insert(
        pack(cx, cy, cz), static_cast<std::uint32_t>(occupied.size()), inserted);
    if (inserted) occupied.push_back(0);
    const std::uint64_t bit = std::uint64_t{1}
                              << ((vx - 4 * cx) + 4 * (vy - 4 * cy) + 16 * (vz - 4 * cz));
    if (occupied[cell] & bit) continue;
    occupied[cell] |= bit;
    kept_cell.push_back(cell);
    kept_point.push_back(static_cast<std::uint32_t>(i));
  }
  // Group the kept points by cell (counting sort).
  std::vector<std::uint32_t>& begin = scratch.begin;
  begin.assign(occupied.size() + 1, 0);
  for (std::uint32_t c : kept_cell) ++begin[c + 1];
  for (std::size_t c = 0; c < occupied.size(); ++c) begin[c + 1] += begin[c];
  cells_.resize(occupied.size());
  for (std::size_t c = 0; c < occupied.size(); ++c) cells_[c] = {begin[c], begin[c + 1]};
  points_.resize(kept_point.size());
  for (std::size_t k = 0; k < kept_point.size(); ++k) {
    points_[begin[kept_cell[k]]++] = points[kept_point[k]];
  }
  slot_keys_ = std::move(table.keys());
  slot_cells_ = std::move(table.values());
  slot_mask_ = slot_keys_.size() - 1;
  // Left uninitialised: only the normals a registration asks for are written
  // (and their pages touched); normal_state_ says which.
  normals_.reset(new Eigen::Vector3f[points_.size()]);
  normal_state_.assign(points_.size(), 0);
}

namespace {

// Squared distance from v to the cell [c * size, (c + 1) * size) along one axis.
float axis_gap_sq(int c, float v, float size) {
  const float lo = static_cast<float>(c) * size;
  const float d = v < lo ? lo - v : v - (lo + size);
  return d > 0.0f ? d * d : 0.0f;
}

}  // namespace

// Visits the points of every cell whose box comes within `radius` of q.
template <typename Visit>
void PointGrid::visit_near(const Eigen::Vector3f& q, float radius, Visit visit) const {
  if (cells_.empty() || !q.allFinite()) return;
  const float radius_sq = radius * radius;
  const int x0 = cell_coord(q.x() - radius, inv_cell_), x1 = cell_coord(q.x() + radius, inv_cell_);
  const int y0 = cell_coord(q.y() - radius, inv_cell_), y1 = cell_coord(q.y() + radius, inv_cell_);
  const int z0 = cell_coord(q.z() - radius, inv_cell_), z1 = cell_coord(q.z() + radius, inv_cell_);
  for (int x = x0; x <= x1; ++x) {
    const float gx = axis_gap_sq(x, q.x(), cell_);
    for (int y = y0; y <= y1; ++y) {
      const float gxy = gx + axis_gap_sq(y, q.y(), cell_);
      if (gxy > radius_sq) continue;
      for (int z = z0; z <= z1; ++z) {
        if (gxy + axis_gap_sq(z, q.z(), cell_) > radius_sq) continue;
        const std::int64_t slot = slot_of(key_of(x, y, z));
        if (slot < 0) continue;
        const Cell& cell = cells_[slot_cells_[slot]];
        for (std::uint32_t i = cell.begin; i < cell.end; ++i) visit(i);
      }
    }
  }
}

int PointGrid::nearest(const Eigen::Vector3f& q, float max_distance, float* distance_sq) const {
  if (cells_.empty() || !q.allFinite()) return -1;
  int best = -1;
  float best_sq = max_distance * max_distance;
  const auto scan = [&](const Cell& cell) {
    for (std::uint32_t i = cell.begin; i < cell.end; ++i) {
      const float d_sq = (points_[i] - q).squaredNorm();
      if (d_sq < best_sq) {
        best_sq = d_sq;
        best = static_cast<int>(i);
      }
    }
  };
  // The query's own cell first, then only the cells whose box is nearer than
  // the best point so far (usually few of the 8-27 in reach).
  const int qx = cell_coord(q.x(), inv_cell_), qy = cell_coord(q.y(), inv_cell_),
            qz = cell_coord(q.z(), inv_cell_);
  if (const std::int64_t slot = slot_of(key_of(qx, qy, qz)); slot >= 0) {
    scan(cells_[slot_cells_[slot]]);
  }
  const int x0 = cell_coord(q.x() - max_distance, inv_cell_);
  const int x1 = cell_coord(q.x() + max_distance, inv_cell_);
  const int y0 = cell_coord(q.y() - max_distance, inv_cell_);
  const int y1 = cell_coord(q.y() + max_distance, inv_cell_);
  const int z0 = cell_coord(q.z() - max_distance, inv_cell_);
  const int z1 = cell_coord(q.z() + max_distance, inv_cell_);
  const auto gap = [&](int c, float v) { return axis_gap_sq(c, v, cell_); };
  for (int x = x0; x <= x1; ++x) {
    const float gx = gap(x, q.x());
    if (gx >= best_sq) continue;
    for (int y = y0; y <= y1; ++y) {
      const float gxy = gx + gap(y, q.y());
      if (gxy >= best_sq) continue;
      for (int z = z0; z <= z1; ++z) {
        if ((x == qx && y == qy && z == qz) || gxy + gap(z, q.z()) >= best_sq) continue;
        const std::int64_t slot = slot_of(key_of(x, y, z));
        if (slot >= 0) scan(cells_[slot_cells_[slot]]);
      }
    }
  }
  if (distance_sq && best >= 0) *distance_sq = best_sq;
  return best;
}

// A surface patch, not a line: the second axis of the neighbourhood spreads
// at least a quarter as far (in standard deviation) as the first.
constexpr float kMinSurfaceSpread = 0.0625f;

bool PointGrid::normal(std::size_t i, Eigen::Vector3f& n) const {
  if (i >= points_.size()) return false;
  if (normal_state_[i] == 0) {
    const Eigen::Vector3f centre = points_[i];
    const float radius_sq = options_.normal_radius_m * options_.normal_radius_m;
    int count = 0;
    Eigen::Vector3f sum = Eigen::Vector3f::Zero();
    Eigen::Matrix3f outer = Eigen::Matrix3f::Zero();
    visit_near(centre, options_.normal_radius_m, [&](std::uint32_t j) {
      const Eigen::Vector3f d = points_[j] - centre;  // centred: no float cancellation
      if (d.squaredNorm() > radius_sq) return;
      ++count;
      sum += d;
      outer.noalias() += d * d.transpose();
    });
    normal_state_[i] = 2;
    if (count >= options_.min_normal_points) {
      const Eigen::Vector3f mean = sum / static_cast<float>(count);
      const Eigen::Matrix3f covariance =
          outer / static_cast<float>(count) - mean * mean.transpose();
      const PrincipalAxes<float> axes = principal_axes(covariance);
      const Eigen::Vector3f values = axes.values;  // ascending
      // A plane is thin in one direction only; a line or blob is not.
      if (values(0) < 0.25f * values(1)) {
        normals_[i] = axes.normal().normalized();
        // Spread along a line (one scan ring crossing the ground, the usual
        // case for 16 beams): the plane through it turns freely about the
        // line, and range noise along the rays tilts it towards them.
        normal_state_[i] = values(1) >= kMinSurfaceSpread * values(2) ? 1 : 3;
      }
    }
  }
  if (normal_state_[i] != 1 && normal_state_[i] != 3) return false;
  n = normals_[i];
  return true;
}

bool PointGrid::surface_normal(std::size_t i, Eigen::Vector3f& n) const {
  return normal(i, n) && normal_state_[i] == 1;
}

std::vector<std::uint32_t> PointGrid::sample(float spacing) const {
  std::vector<std::uint32_t> picked;
  if (!(spacing > 0.0f)) {
    picked.reserve(points_.size());
    for (std::size_t i = 0; i < points_.size(); ++i)
      picked.push_back(static_cast<std::uint32_t>(i));
    return picked;
  }
  const float inv = 1.0f / spacing;
  KeyTable seen(points_.size() / 4);
  for (std::size_t i = 0; i < points_.size(); ++i) {
    const Eigen::Vector3f& p = points_[i];
    bool inserted = false;
    seen.find_or_insert(
        pack(cell_coord(p.x(), inv), cell_coord(p.y(), inv), cell_coord(p.z(), inv)), 0, inserted);
    if (inserted) picked.push_back(static_cast<std::uint32_t>(i));
  }
  return picked;
}

}  // namespace waymark::registration
