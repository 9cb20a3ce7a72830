// The point orders fed to Draco's sequential coder: the chain is a
// permutation, deterministic, keeps alike points together, and makes
// smaller tiles than the Hilbert curve when attributes vary between
// neighbours; the per-attribute byte breakdown adds up.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>

#include "tiles/point_order.hpp"
#include "tiles/tile_codec.hpp"

namespace waymark::tiles {
namespace {

// Points on a jittered ground grid (1 point a square metre-ish, 1 mm steps),
// coloured in two alternating colours point by point: neighbours in space
// differ in colour, so an order that follows space alone changes colour at
// nearly every step.
TilePoints two_colour_ground(std::size_t side, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> jitter(-0.3f, 0.3f);
  TilePoints t;
  t.cloud.enable(kRgb | kIntensity);
  for (std::size_t i = 0; i < side; ++i) {
    for (std::size_t j = 0; j < side; ++j) {
      t.cloud.xyz.emplace_back(static_cast<float>(i) + jitter(rng),
                               static_cast<float>(j) + jitter(rng), 0.05f * jitter(rng));
      const bool red = (i + j) % 2 == 0;
      t.cloud.rgb.push_back(red ? std::array<std::uint16_t, 3>{200, 30, 40}
                                : std::array<std::uint16_t, 3>{20, 180, 60});
      t.cloud.intensity.push_back(red ? 90.0f : 20.0f);
    }
  }
  return t;
}

std::vector<GridPoint> grid_of(const TilePoints& t, double step) {
  std::vector<GridPoint> g;
  for (const auto& p : t.cloud.xyz) {
    g.push_back({static_cast<std::uint32_t>(std::lround((double{p.x()} + 1.0) / step)),
                 static_cast<std::uint32_t>(std::lround((double{p.y()} + 1.0) / step)),
                 static_cast<std::uint32_t>(std::lround((double{p.z()} + 1.0) / step))});
  }
  return g;
}

std::vector<std::uint32_t> colour_values(const TilePoints& t) {
  std::vector<std::uint32_t> v;
  for (const auto& c : t.cloud.rgb) v.insert(v.end(), c.begin(), c.end());
  return v;
}

std::size_t colour_changes(const TilePoints& t, const std::vector<std::uint32_t>& order) {
  std::size_t changes = 0;
  for (std::size_t i = 1; i < order.size(); ++i)
    changes += t.cloud.rgb[order[i]] != t.cloud.rgb[order[i - 1]];
  return changes;
}

TEST(PointOrder, ChainIsADeterministicPermutation) {
  const TilePoints t = two_colour_ground(60, 3);
  const std::vector<GridPoint> grid = grid_of(t, 0.001);
  const std::vector<std::uint32_t> colours = colour_values(t);
  const std::vector<OrderChannel> channels = {{colours, 3, 1.5f, false}};
  const auto order = chain_order(grid, 17, channels);
  ASSERT_EQ(order.size(), t.size());
  std::vector<std::uint32_t> sorted = order;
  std::sort(sorted.begin(), sorted.end());
  std::vector<std::uint32_t> all(t.size());
  std::iota(all.begin(), all.end(), 0u);
  EXPECT_EQ(sorted, all) << "every point exactly once";
  EXPECT_EQ(chain_order(grid, 17, channels), order);

  const auto curve = hilbert_order(grid, 17);
  std::vector<std::uint32_t> curve_sorted = curve;
  std::sort(curve_sorted.begin(), curve_sorted.end());
  EXPECT_EQ(curve_sorted, all);
}

TEST(PointOrder, ChainKeepsAlikePointsTogether) {
  const TilePoints t = two_colour_ground(60, 5);
  const std::vector<GridPoint> grid = grid_of(t, 0.001);
  const std::vector<std::uint32_t> colours = colour_values(t);
  const auto chain = chain_order(grid, 17, {{colours, 3, 1.5f, false}});
  const auto curve = hilbert_order(grid, 17);
  // Along the curve colours alternate; the chain stays within a colour.
  EXPECT_GT(colour_changes(t, curve), t.size() / 3);
  EXPECT_LT(colour_changes(t, chain), colour_changes(t, curve) / 4);
}

TEST(PointOrder, TinyAndDegenerateInputs) {
  EXPECT_TRUE(chain_order({}, 1, {}).empty());
  EXPECT_EQ(chain_order({{5, 5, 5}}, 3, {}).size(), 1u);
  // Every point in one place: still a permutation.
  const std::vector<GridPoint> same(50, GridPoint{7, 7, 7});
  auto order = chain_order(same, 3, {});
  std::sort(order.begin(), order.end());
  for (std::uint32_t i = 0; i < 50; ++i) EXPECT_EQ(order[i], i);
}

TEST(PointOrder, ChainMakesSmallerTilesThanTheCurve) {
  const TilePoints t = two_colour_ground(80, 9);
  TileCodecOptions chain;
  chain.precision_m = 0.001;
  TileCodecOptions curve = chain;
  curve.order = TileOrder::kHilbert;
  const std::string a = encode_tile(t, chain);
  const std::string b = encode_tile(t, curve);
  EXPECT_LT(a.size(), b.size());
  // Whatever the order, every point decodes with its own colour.
  const TilePoints d = decode_tile(a, "chain tile");
  ASSERT_EQ(d.size(), t.size());
  for (std::size_t i = 0; i < d.size(); ++i) {
    const bool red = d.cloud.rgb[i][0] == 200;
    EXPECT_EQ(d.cloud.intensity[i], red ? 90.0f : 20.0f);
  }
}

TEST(PointOrder, ByteBreakdownAddsUpForTheSequentialMethod) {
  TilePoints t = two_colour_ground(50, 11);
  t.cloud.enable(kLabel);
  for (std::size_t i = 0; i < t.size(); ++i) t.cloud.label[i] = static_cast<std::uint16_t>(i % 3);
  t.has_session = true;
  t.session.assign(t.size(), 4);
  TileCodecOptions options;
  options.precision_m = 0.001;
  const TileByteBreakdown b = measure_tile_bytes(t, options);
  EXPECT_EQ(b.total, encode_tile(t, options).size());
  EXPECT_GT(b.position, 0u);
  EXPECT_GT(b.rgb, 0u);
  EXPECT_GT(b.label, 0u);
  const std::size_t parts = b.position + b.rgb + b.intensity + b.label + b.session;
  EXPECT_LE(std::max(parts, b.total) - std::min(parts, b.total), 8u)
      << "attributes are coded independently, so the parts make the whole";
}

}  // namespace
}  // namespace waymark::tiles
