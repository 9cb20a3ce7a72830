#pragma once
// The order in which a tile's points are handed to Draco's sequential coder.
// That coder predicts every value from the previous point's and entropy-codes
// the difference, so an order in which consecutive points are close in space
// AND alike in their attributes makes a smaller stream. Any order decodes
// with any standard Draco decoder: the order is the encoder's free choice.
#include <array>
#include <cstdint>
#include <span>
#include <vector>

namespace waymark::tiles {

// A point's position in quantisation steps from the tile's grid corner.
using GridPoint = std::array<std::uint32_t, 3>;

// One stored attribute, as the coder sees it: `components` integers a point.
struct OrderChannel {
  std::span<const std::uint32_t> values;  // point-major, points * components
  int components = 1;
  // Weight of a difference against position differences (bits against bits).
  float weight = 1.0f;
  // Categorical values (labels, session ids) cost `weight` when they change;
  // numeric ones cost weight * log2(1 + |difference|) a component.
  bool categorical = false;
};

// Points sorted along a 3D Hilbert curve (ties keep their index order).
// `bits` is the number of bits of the largest coordinate (at most 30).
std::vector<std::uint32_t> hilbert_order(const std::vector<GridPoint>& points, int bits);

// A greedy chain: from each point, the next is the unvisited one among its
// grid neighbours (cells of about three point spacings) whose differences
// in position and attributes are the cheapest to code; when none is left
// nearby the chain jumps to the next unvisited point along the Hilbert
// curve. Deterministic: ties go to the point first on the curve.
std::vector<std::uint32_t> chain_order(const std::vector<GridPoint>& points, int bits,
                                       const std::vector<OrderChannel>& channels);

}  // namespace waymark::tiles
