// The open-ground rasters (core/aerial/open_ground.hpp): a UAV cloud and a
// street-level map of the same blocks give the same open/closed outline,
// and the agreement check used to accept an alignment fails for a wrong
// placement.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <iostream>
#include <random>

#include "aerial/align_aerial.hpp"
#include "aerial/open_ground.hpp"
#include "trials/aerial_trials.hpp"

namespace waymark::aerial {
namespace {

// Blocks of 40 x 30 m with 15 m streets between them, heights 8-20 m, on a
// gently sloping ground, over 220 x 200 m. Block (i, j) spans
// x in [i*55, i*55+40), y in [j*45, j*45+30).
struct Blocks {
  double ground(double x, double y) const { return 0.02 * x - 0.01 * y; }
  // Roof height above the ground, or 0 in the street.
  double building(double x, double y) const {
    const double bx = std::fmod(x, 55.0), by = std::fmod(y, 45.0);
    if (x < 0 || y < 0 || bx >= 40.0 || by >= 30.0) return 0.0;
    const int i = static_cast<int>(x / 55.0), j = static_cast<int>(y / 45.0);
    return 8.0 + 3.0 * ((i * 7 + j * 3) % 5);
  }
};

// Seen from above: the top surface, 2 points per square metre.
std::vector<Eigen::Vector3d> uav_cloud(const Blocks& b) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> ux(0.0, 220.0), uy(0.0, 200.0);
  std::vector<Eigen::Vector3d> out;
  for (int k = 0; k < 88000; ++k) {
    const double x = ux(rng), y = uy(rng);
    out.emplace_back(x, y, b.ground(x, y) + b.building(x, y));
  }
  return out;
}

// Seen from the street: the ground outside the blocks and the walls up to
// 3 m, nothing of the roofs.
std::vector<Eigen::Vector3d> street_cloud(const Blocks& b) {
  std::mt19937 rng(6);
  std::uniform_real_distribution<double> ux(0.0, 220.0), uy(0.0, 200.0), uz(0.0, 3.0);
  std::vector<Eigen::Vector3d> out;
  for (int k = 0; k < 300000; ++k) {
    const double x = ux(rng), y = uy(rng);
    if (b.building(x, y) > 0.0) {
      // A wall point where the ray from the street meets the block's side.
      const double bx = std::fmod(x, 55.0), by = std::fmod(y, 45.0);
      if (bx > 0.4 && bx < 39.6 && by > 0.4 && by < 29.6) continue;
      out.emplace_back(x, y, b.ground(x, y) + uz(rng));
      continue;
    }
    out.emplace_back(x, y, b.ground(x, y));
  }
  return out;
}

GroundCell at(const GroundRaster& r, double x, double y) {
  const long k = r.cell_at(Eigen::Vector2d(x, y));
  return k < 0 ? GroundCell::kUnknown : r.cells[static_cast<std::size_t>(k)];
}

TEST(AerialOpenGround, UavRasterIsOpenInTheStreetsAndClosedOnTheBlocks) {
  const Blocks b;
  const GroundRaster r = aerial_ground_raster(uav_cloud(b), 1.0);
  EXPECT_EQ(at(r, 47.5, 20.0), GroundCell::kOpen);    // a street between blocks
  EXPECT_EQ(at(r, 20.0, 37.5), GroundCell::kOpen);    // the cross street
  EXPECT_EQ(at(r, 75.0, 60.0), GroundCell::kClosed);  // a roof
  EXPECT_EQ(at(r, 130.0, 60.0), GroundCell::kClosed);
  // (A block in the raster's corner, with no street within the ground
  // window on two sides, is taken for ground: the opening's limit.)
  // The signed distance grows into the street and falls into the block.
  const long street = r.cell_at(Eigen::Vector2d(102.5, 60.0));
  const long roof = r.cell_at(Eigen::Vector2d(75.0, 60.0));
  ASSERT_GE(street, 0);
  ASSERT_GE(roof, 0);
  EXPECT_NEAR(r.distance[static_cast<std::size_t>(street)], 7.0, 1.5);
  EXPECT_LT(r.distance[static_cast<std::size_t>(roof)], -10.0);
}

TEST(AerialOpenGround, StreetRasterClosesTheWallFeetAndLeavesBlocksUnknown) {
  const Blocks b;
  const GroundRaster r = street_ground_raster(street_cloud(b), 1.0);
  EXPECT_EQ(at(r, 47.5, 20.0), GroundCell::kOpen);
  EXPECT_EQ(at(r, 40.0 - 0.3, 20.0), GroundCell::kClosed);  // the wall of block (0, 0)
  EXPECT_EQ(at(r, 20.0, 15.0), GroundCell::kUnknown);       // inside: never seen
}

TEST(AerialOpenGround, AgreementHoldsAtTheTruthAndFailsWhenMisplaced) {
  const Blocks b;
  // The UAV cloud in its own frame: p_uav = s R p_world + t.
  Similarity uav_from_world;
  uav_from_world.scale = 1.3;
  uav_from_world.rotation = Eigen::AngleAxisd(0.7, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  uav_from_world.translation = Eigen::Vector3d(300.0, -120.0, 40.0);
  std::vector<Eigen::Vector3d> uav = uav_cloud(b);
  for (auto& p : uav) p = uav_from_world.apply(p);
  const OpenGroundOptions options;
  const GroundRaster source = aerial_ground_raster(uav, 1.3, options);
  const GroundRaster target = street_ground_raster(street_cloud(b), 1.0, options);
  const Similarity truth = uav_from_world.inverse();

  const OpenAgreement right = open_agreement(source, target, truth);
  EXPECT_GT(right.compared, 10000u);
  EXPECT_GE(right.open, options.min_open_agreement);
  EXPECT_GE(right.open, right.chance + options.min_margin);

  // Half a street off, a quarter turn, a 10 % scale error: each fails.
  Similarity shifted = truth, turned = truth, scaled = truth;
  shifted.translation += Eigen::Vector3d(8.0, 0.0, 0.0);
  // (turned about the middle of the street map, so it still overlaps)
  const Eigen::Matrix3d quarter =
      Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  const Eigen::Vector3d middle(110.0, 100.0, 0.0);
  turned.rotation = quarter * truth.rotation;
  turned.translation = quarter * (truth.translation - middle) + middle;
  scaled.scale *= 1.1;
  for (const Similarity* wrong : {&shifted, &turned, &scaled}) {
    const OpenAgreement a = open_agreement(source, target, *wrong);
    EXPECT_GT(a.compared, 5000u);
    EXPECT_LT(a.open, options.min_open_agreement) << "chance " << a.chance;
    std::cout << "misplaced: open agreement " << a.open << " (chance " << a.chance << ")\n";
  }
  std::cout << "truth: open agreement " << right.open << " (chance " << right.chance << ")\n";
}

TEST(AerialOpenGround, FlatGroundHasNoOutline) {
  std::vector<Eigen::Vector3d> flat;
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(0.0, 100.0);
  for (int k = 0; k < 20000; ++k) flat.emplace_back(u(rng), u(rng), 0.0);
  const GroundRaster r = aerial_ground_raster(flat, 1.0);
  EXPECT_EQ(r.count(GroundCell::kClosed), 0u);
  EXPECT_GT(r.count(GroundCell::kOpen), 5000u);
}

// A street map from every 10th sweep (no deskew), with or without the UAV
// cloud over the route.
Trial street_scene(std::uint64_t seed, bool uav) {
  StreetTrialOptions options;
  options.sweep_step = 10;
  options.deskew = false;
  options.with_uav = uav;
  return simulated_street_trial(seed, options);
}

TEST(AerialOpenGround, SimulatedUavCloudOnAStreetMapAndNotOnAnotherStreet) {
  const Trial trial = street_scene(3, true);
  const AerialResult r = align_aerial(trial.source, trial.target);
  ASSERT_TRUE(r.converged) << r.reason;
  EXPECT_EQ(r.method, "open_ground");
  const TrialErrors e = trial_errors(trial, r.transform);
  EXPECT_LT(e.scale, 0.01);
  EXPECT_LT(e.rotation_deg, 1.0);
  EXPECT_LT(e.translation_m, 1.0);
  std::cout << "simulated: ds " << e.scale << ", " << e.rotation_deg << " deg, " << e.translation_m
            << " m\n";

  // The same UAV cloud against the street map of another town: declined.
  const Trial other = street_scene(11, false);
  const AerialResult wrong = align_aerial(trial.source, other.target);
  EXPECT_FALSE(wrong.converged) << "scale " << wrong.scale;
  std::cout << "another town: " << wrong.reason << "\n";
}

}  // namespace
}  // namespace waymark::aerial

namespace waymark::aerial {
namespace {

// Blocks of unequal sizes between streets of unequal widths (no two alike),
// on a gentle slope: a street outline that fits in one place only. Block
// sides along x and y, then the street after it, in metres; 10 m of street
// before the first block.
struct IrregularBlocks {
  std::vector<double> x_blocks{30, 22, 26, 18, 28}, x_streets{12, 16, 10, 14, 10};
  std::vector<double> y_blocks{24, 30, 20, 26}, y_streets{14, 10, 16, 10};
  double width() const { return 10.0 + sum(x_blocks) + sum(x_streets); }
  double depth() const { return 10.0 + sum(y_blocks) + sum(y_streets); }
  double ground(double x, double y) const { return 0.015 * x + 0.01 * y; }
  double building(double x, double y) const {
    const int i = index(x, x_blocks, x_streets), j = index(y, y_blocks, y_streets);
    return i < 0 || j < 0 ? 0.0 : 7.0 + 2.5 * ((i * 5 + j * 3) % 6);
  }

 private:
  static double sum(const std::vector<double>& v) {
    double s = 0.0;
    for (double x : v) s += x;
    return s;
  }
  // Which block a coordinate falls in, or -1 in a street.
  static int index(double u, const std::vector<double>& blocks,
                   const std::vector<double>& streets) {
    double at = 10.0;
    for (std::size_t k = 0; k < blocks.size(); ++k) {
      if (u >= at && u < at + blocks[k]) return static_cast<int>(k);
      at += blocks[k] + streets[k];
    }
    return -1;
  }
};

template <typename Layout>
std::vector<Eigen::Vector3d> top_surface(const Layout& b, double width, double depth, int n) {
  std::mt19937 rng(15);
  std::uniform_real_distribution<double> ux(0.0, width), uy(0.0, depth);
  std::vector<Eigen::Vector3d> out;
  for (int k = 0; k < n; ++k) {
    const double x = ux(rng), y = uy(rng);
    out.emplace_back(x, y, b.ground(x, y) + b.building(x, y));
  }
  return out;
}

// From the street: the ground between the blocks and their walls up to 3 m
// (points within 0.4 m of a block's side), over the window [lo, hi).
template <typename Layout>
std::vector<Eigen::Vector3d> street_level(const Layout& b, const Eigen::Vector2d& lo,
                                          const Eigen::Vector2d& hi, int n) {
  std::mt19937 rng(16);
  std::uniform_real_distribution<double> ux(lo.x(), hi.x()), uy(lo.y(), hi.y()), uz(0.0, 3.0);
  std::vector<Eigen::Vector3d> out;
  for (int k = 0; k < n; ++k) {
    const double x = ux(rng), y = uy(rng);
    if (b.building(x, y) <= 0.0) {
      out.emplace_back(x, y, b.ground(x, y));
      continue;
    }
    const bool near_side = b.building(x - 0.4, y) <= 0.0 || b.building(x + 0.4, y) <= 0.0 ||
                           b.building(x, y - 0.4) <= 0.0 || b.building(x, y + 0.4) <= 0.0;
    if (near_side) out.emplace_back(x, y, b.ground(x, y) + uz(rng));
  }
  return out;
}

PointCloud to_cloud(const std::vector<Eigen::Vector3d>& points, const Similarity& move) {
  PointCloud c;
  for (const auto& p : points) c.xyz.push_back(move.apply(p).cast<float>());
  return c;
}

Similarity uav_frame(double scale) {
  Similarity s;
  s.scale = scale;
  s.rotation = Eigen::AngleAxisd(2.1, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  s.translation = Eigen::Vector3d(-250.0, 410.0, 35.0);
  return s;
}

TrialErrors errors_of(const PointCloud& source, const Similarity& truth,
                      const Eigen::Matrix4d& estimate) {
  Trial t;
  t.source = source;
  t.truth = truth.matrix();
  return trial_errors(t, estimate);
}

// The UAV frame 2.5 units to the metre: at the thresholds' face value (a
// 40-unit ground window is 16 m) the 18-30 m blocks pass for ground; in the
// frame's units (in_source_units) the roofs are closed and the streets open.
TEST(AerialOpenGround, ThresholdsFollowTheUavFramesScale) {
  const IrregularBlocks b;
  const Similarity uav_from_world = uav_frame(2.5);
  std::vector<Eigen::Vector3d> uav =
      top_surface(b, b.width(), b.depth(), 2 * static_cast<int>(b.width() * b.depth()));
  for (auto& p : uav) p = uav_from_world.apply(p);
  const double cell = 2.5;  // 1 m
  const GroundRaster face_value = aerial_ground_raster(uav, cell, OpenGroundOptions());
  const GroundRaster in_units =
      aerial_ground_raster(uav, cell, in_source_units(OpenGroundOptions(), 1.0 / 2.5));
  std::size_t roofs = 0, roofs_closed_face = 0, roofs_closed_units = 0, streets = 0,
              streets_open_units = 0;
  for (double x = 2.0; x < b.width() - 2.0; x += 3.0)
    for (double y = 2.0; y < b.depth() - 2.0; y += 3.0) {
      const Eigen::Vector3d p = uav_from_world.apply(Eigen::Vector3d(x, y, 0.0));
      const GroundCell f = at(face_value, p.x(), p.y()), u = at(in_units, p.x(), p.y());
      if (b.building(x, y) > 0.0) {
        ++roofs;
        roofs_closed_face += f == GroundCell::kClosed;
        roofs_closed_units += u == GroundCell::kClosed;
      } else {
        ++streets;
        streets_open_units += u == GroundCell::kOpen;
      }
    }
  ASSERT_GT(roofs, 500u);
  EXPECT_GT(static_cast<double>(roofs_closed_units), 0.8 * static_cast<double>(roofs));
  EXPECT_GT(static_cast<double>(streets_open_units), 0.8 * static_cast<double>(streets));
  EXPECT_LT(static_cast<double>(roofs_closed_face), 0.65 * static_cast<double>(roofs));
  std::cout << "roofs closed: " << roofs_closed_units << " of " << roofs
            << " in the frame's units, " << roofs_closed_face << " at face value\n";
}

// A street map of 2 x 2 identical blocks inside a UAV cloud of 4 x 4 of the
// same grid fits elsewhere as well as at the truth: the ambiguity measure
// finds another placement as good, and the path declines rather than guess
// among the copies.
TEST(AerialOpenGround, RepeatingGridIsDeclinedAsAmbiguous) {
  const Blocks b;
  const Similarity uav_from_world = uav_frame(1.2);
  const PointCloud uav = to_cloud(uav_cloud(b), uav_from_world);
  const PointCloud map =
      to_cloud(street_level(b, {55.0, 45.0}, {165.0, 155.0}, 150000), Similarity());
  std::vector<Eigen::Vector3d> uav_points, map_points;
  for (std::size_t i = 0; i < uav.size(); ++i) uav_points.push_back(uav.position(i));
  for (std::size_t i = 0; i < map.size(); ++i) map_points.push_back(map.position(i));
  const GroundRaster rs = aerial_ground_raster(uav_points, 1.2, in_source_units({}, 1.0 / 1.2));
  const GroundRaster rt = street_ground_raster(map_points, 1.0);
  const PlacementAmbiguity p = placement_ambiguity(rs, rt, uav_from_world.inverse(), 2.0, 80.0);
  EXPECT_GT(p.runner_up, OpenGroundOptions().max_runner_up * p.best)
      << "offset " << p.offset.transpose();
  std::cout << "repeating grid: runner-up " << p.runner_up / p.best << " at "
            << p.offset.transpose() << ", " << 90 * p.quarter_turns << " deg\n";

  AerialOptions options;
  options.method = AerialMethod::kOpenGround;
  const AerialResult r = align_aerial(uav, map, options);
  EXPECT_FALSE(r.converged) << "error "
                            << errors_of(uav, uav_from_world.inverse(), r.transform).translation_m
                            << " m";
  std::cout << "repeating grid: " << r.reason << "\n";
}

}  // namespace
}  // namespace waymark::aerial
