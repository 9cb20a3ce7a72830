#include "tiles/point_order.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdlib>
#include <unordered_map>
#include <utility>

namespace waymark::tiles {

namespace {

constexpr int kCurveBits = 21;  // bits an axis in a 64-bit curve or cell key
constexpr std::uint32_t kCellLimit = 1u << kCurveBits;

// Position along a 3D Hilbert curve of 21-bit coordinates (Skilling's
// transpose-and-untangle construction). Consecutive points on the curve are
// always neighbours, which keeps sequential position deltas small.
std::uint64_t hilbert_key(std::uint32_t x, std::uint32_t y, std::uint32_t z) {
  std::uint32_t v[3] = {x, y, z};
  for (std::uint32_t q = 1u << (kCurveBits - 1); q > 1; q >>= 1) {
    const std::uint32_t p = q - 1;
    for (int i = 0; i < 3; ++i) {
      if (v[i] & q) {
        v[0] ^= p;  // invert the low bits of the first axis
      } else {
        const std::uint32_t t = (v[0] ^ v[i]) & p;  // exchange low bits with the first axis
        v[0] ^= t;
        v[i] ^= t;
      }
    }
  }
  for (int i = 1; i < 3; ++i) v[i] ^= v[i - 1];  // Gray decode
  std::uint32_t t = 0;
  for (std::uint32_t q = 1u << (kCurveBits - 1); q > 1; q >>= 1) {
    if (v[2] & q) t ^= q - 1;
  }
  for (std::uint32_t& c : v) c ^= t;
  std::uint64_t key = 0;
  for (int bit = kCurveBits - 1; bit >= 0; --bit) {
    for (int i = 0; i < 3; ++i) key = (key << 1) | ((v[i] >> bit) & 1u);
  }
  return key;
}

// log2(1 + d): about what the entropy coder pays for a difference d. Exact
// from a table below 1024, above it from the top ten bits (error < 0.002).
class Log2Table {
 public:
  Log2Table() {
    for (std::uint32_t d = 0; d < kSize; ++d) table_[d] = static_cast<float>(std::log2(1.0 + d));
  }
  float operator()(std::uint32_t d) const {
    if (d < kSize) return table_[d];
    const int drop = std::bit_width(d) - kTableBits;
    return table_[d >> drop] + static_cast<float>(drop);
  }

 private:
  static constexpr int kTableBits = 10;
  static constexpr std::uint32_t kSize = 1u << kTableBits;
  float table_[kSize];
};

const Log2Table& log2_1p() {
  static const Log2Table table;
  return table;
}

std::uint32_t distance(std::uint32_t a, std::uint32_t b) {
  return a > b ? a - b : b - a;
}

std::uint32_t chebyshev(const GridPoint& a, const GridPoint& b) {
  return std::max({distance(a[0], b[0]), distance(a[1], b[1]), distance(a[2], b[2])});
}

// A typical distance between neighbouring points: the median gap between
// consecutive points on the Hilbert curve (sampled on large tiles).
std::uint32_t typical_spacing(const std::vector<GridPoint>& points,
                              const std::vector<std::uint32_t>& curve) {
  constexpr std::size_t kSamples = 4096;
  const std::size_t stride = std::max<std::size_t>(1, curve.size() / kSamples);
  std::vector<std::uint32_t> gaps;
  for (std::size_t i = stride; i < curve.size(); i += stride) {
    gaps.push_back(chebyshev(points[curve[i - 1]], points[curve[i]]));
  }
  if (gaps.empty()) return 1;
  std::nth_element(gaps.begin(), gaps.begin() + gaps.size() / 2, gaps.end());
  return std::max<std::uint32_t>(1, gaps[gaps.size() / 2]);
}

// The points bucketed into cubic cells, each cell's unvisited points kept at
// the front of its slice of `members_`.
class CellIndex {
 public:
  CellIndex(const std::vector<GridPoint>& points, const std::vector<std::uint32_t>& curve,
            std::uint32_t cell_edge)
      : edge_(cell_edge), slot_(points.size()), cell_of_(points.size()) {
    std::vector<std::pair<std::uint64_t, std::uint32_t>> keyed(points.size());
    for (std::size_t rank = 0; rank < curve.size(); ++rank) {
      keyed[rank] = {key_of(cell(points[curve[rank]])), curve[rank]};
    }
    std::stable_sort(keyed.begin(), keyed.end(),
                     [](const auto& a, const auto& b) { return a.first < b.first; });
    members_.resize(points.size());
    cells_.reserve(points.size() / 4 + 1);
    for (std::size_t i = 0; i < keyed.size(); ++i) {
      if (i == 0 || keyed[i].first != keyed[i - 1].first) {
        cells_.emplace(keyed[i].first, static_cast<std::uint32_t>(begin_.size()));
        begin_.push_back(static_cast<std::uint32_t>(i));
        live_.push_back(0);
      }
      const std::uint32_t c = static_cast<std::uint32_t>(begin_.size() - 1);
      members_[i] = keyed[i].second;
      slot_[keyed[i].second] = static_cast<std::uint32_t>(i);
      cell_of_[keyed[i].second] = c;
      ++live_[c];
    }
  }

  std::array<std::uint32_t, 3> cell(const GridPoint& p) const {
    return {p[0] / edge_, p[1] / edge_, p[2] / edge_};
  }

  // The index of cell c, or -1 when it lies outside the grid or holds no points.
  std::int64_t find(const std::array<std::int64_t, 3>& c) const {
    for (std::int64_t v : c) {
      if (v < 0 || v >= kCellLimit) return -1;
    }
    const auto it =
        cells_.find(key_of({static_cast<std::uint32_t>(c[0]), static_cast<std::uint32_t>(c[1]),
                            static_cast<std::uint32_t>(c[2])}));
    return it == cells_.end() ? std::int64_t{-1} : std::int64_t{it->second};
  }

  // Calls visit(point) for every unvisited point of cell `index`.
  template <typename Visit>
  void for_each_live(std::uint32_t index, Visit&& visit) const {
    const std::uint32_t begin = begin_[index];
    for (std::uint32_t i = begin; i < begin + live_[index]; ++i) visit(members_[i]);
  }

  void remove(std::uint32_t point) {
    const std::uint32_t c = cell_of_[point];
    const std::uint32_t last = begin_[c] + live_[c] - 1;
    const std::uint32_t moved = members_[last];
    std::swap(members_[slot_[point]], members_[last]);
    slot_[moved] = slot_[point];
    slot_[point] = last;
    --live_[c];
  }

 private:
  static std::uint64_t key_of(const std::array<std::uint32_t, 3>& c) {
    return (std::uint64_t{c[0]} << (2 * kCurveBits)) | (std::uint64_t{c[1]} << kCurveBits) | c[2];
  }

  std::uint32_t edge_;
  std::vector<std::uint32_t> members_;
  std::vector<std::uint32_t> slot_;     // where each point sits in members_
  std::vector<std::uint32_t> cell_of_;  // each point's cell
  std::vector<std::uint32_t> begin_;    // each cell's slice of members_
  std::vector<std::uint32_t> live_;     // unvisited points at the slice's front
  std::unordered_map<std::uint64_t, std::uint32_t> cells_;
};

// What coding point `b` right after point `a` costs, in rough bits.
class StepCost {
 public:
  StepCost(const std::vector<GridPoint>& points, const std::vector<OrderChannel>& channels)
      : points_(points), channels_(channels), log2_(log2_1p()) {}

  float operator()(std::uint32_t a, std::uint32_t b) const {
    const GridPoint& p = points_[a];
    const GridPoint& q = points_[b];
    float cost =
        log2_(distance(p[0], q[0])) + log2_(distance(p[1], q[1])) + log2_(distance(p[2], q[2]));
    for (const OrderChannel& ch : channels_) {
      const std::uint32_t* u = ch.values.data() + static_cast<std::size_t>(a) * ch.components;
      const std::uint32_t* v = ch.values.data() + static_cast<std::size_t>(b) * ch.components;
      if (ch.categorical) {
        bool same = true;
        for (int c = 0; c < ch.components; ++c) same = same && u[c] == v[c];
        cost += same ? 0.0f : ch.weight;
        continue;
      }
      float bits = 0.0f;
      for (int c = 0; c < ch.components; ++c) bits += log2_(distance(u[c], v[c]));
      cost += ch.weight * bits;
    }
    return cost;
  }

 private:
  const std::vector<GridPoint>& points_;
  const std::vector<OrderChannel>& channels_;
  const Log2Table& log2_;
};

}  // namespace

std::vector<std::uint32_t> hilbert_order(const std::vector<GridPoint>& points, int bits) {
  const int shift = std::max(0, bits - kCurveBits);
  std::vector<std::pair<std::uint64_t, std::uint32_t>> keyed(points.size());
  for (std::size_t i = 0; i < points.size(); ++i) {
    const GridPoint& p = points[i];
    keyed[i] = {hilbert_key(p[0] >> shift, p[1] >> shift, p[2] >> shift),
                static_cast<std::uint32_t>(i)};
  }
  std::sort(keyed.begin(), keyed.end());  // equal keys: by index
  std::vector<std::uint32_t> order(points.size());
  for (std::size_t i = 0; i < keyed.size(); ++i) order[i] = keyed[i].second;
  return order;
}

std::vector<std::uint32_t> chain_order(const std::vector<GridPoint>& points, int bits,
                                       const std::vector<OrderChannel>& channels) {
  std::vector<std::uint32_t> curve = hilbert_order(points, bits);
  if (points.size() <= 2) return curve;
  // Cells of about three spacings hold a handful of candidates each; the
  // edge also keeps cell coordinates within 21 bits.
  constexpr std::uint32_t kSpacingsPerCell = 3;
  const std::uint64_t wanted = std::uint64_t{kSpacingsPerCell} * typical_spacing(points, curve);
  const std::uint64_t smallest = std::uint64_t{1} << std::max(0, bits - kCurveBits);
  const auto edge = static_cast<std::uint32_t>(
      std::min<std::uint64_t>(std::max(wanted, smallest), std::uint64_t{1} << 31));
  CellIndex cells(points, curve, edge);
  const StepCost cost(points, channels);
  std::vector<std::uint32_t> rank(points.size());
  for (std::size_t i = 0; i < curve.size(); ++i) rank[curve[i]] = static_cast<std::uint32_t>(i);

  std::vector<bool> visited(points.size(), false);
  std::vector<std::uint32_t> order;
  order.reserve(points.size());
  std::size_t next_on_curve = 0;
  std::uint32_t current = curve[0];
  std::array<std::uint32_t, 3> near_home{};
  std::vector<std::uint32_t> near;  // occupied cells around near_home
  for (;;) {
    visited[current] = true;
    cells.remove(current);
    order.push_back(current);
    if (order.size() == points.size()) break;

    const auto home = cells.cell(points[current]);
    float best_cost = 0.0f;
    std::uint32_t best = 0;
    bool found = false;
    const auto consider = [&](std::uint32_t candidate) {
      const float c = cost(current, candidate);
      if (!found || c < best_cost || (c == best_cost && rank[candidate] < rank[best])) {
        best_cost = c;
        best = candidate;
        found = true;
      }
    };
    // The 27 cells around the point first (looked up once for each home
    // cell: the chain stays in one for several steps); the next shell only
    // when those are spent.
    if (home != near_home || near.empty()) {
      near.clear();
      near_home = home;
      for (int dx = -1; dx <= 1; ++dx) {
        for (int dy = -1; dy <= 1; ++dy) {
          for (int dz = -1; dz <= 1; ++dz) {
            const std::int64_t c =
                cells.find({std::int64_t{home[0]} + dx, std::int64_t{home[1]} + dy,
                            std::int64_t{home[2]} + dz});
            if (c >= 0) near.push_back(static_cast<std::uint32_t>(c));
          }
        }
      }
    }
    for (std::uint32_t c : near) cells.for_each_live(c, consider);
    const bool search_shell = !found;
    for (int dx = -2; dx <= 2 && search_shell; ++dx) {
      for (int dy = -2; dy <= 2; ++dy) {
        for (int dz = -2; dz <= 2; ++dz) {
          if (std::max({std::abs(dx), std::abs(dy), std::abs(dz)}) < 2) continue;
          const std::int64_t c = cells.find(
              {std::int64_t{home[0]} + dx, std::int64_t{home[1]} + dy, std::int64_t{home[2]} + dz});
          if (c >= 0) cells.for_each_live(static_cast<std::uint32_t>(c), consider);
        }
      }
    }
    if (!found) {
      while (visited[curve[next_on_curve]]) ++next_on_curve;
      best = curve[next_on_curve];
    }
    current = best;
  }
  return order;
}

}  // namespace waymark::tiles
