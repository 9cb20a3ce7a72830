// Triangulated surfaces for sparse airborne clouds (core/aerial/tin.hpp) and
// the refinement against them (tin_refine.hpp).
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <random>

#include "aerial/tin.hpp"
#include "aerial/tin_refine.hpp"

namespace waymark::aerial {
namespace {

std::vector<Eigen::Vector3d> random_xy(std::size_t n, double extent, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0.0, extent);
  std::vector<Eigen::Vector3d> p(n);
  for (auto& x : p) x = Eigen::Vector3d(u(rng), u(rng), 0.0);
  return p;
}

double cross2(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
  return (b.x() - a.x()) * (c.y() - a.y()) - (b.y() - a.y()) * (c.x() - a.x());
}

// Strictly inside the circumcircle of the counter-clockwise (a, b, c), with
// a margin so rounding does not decide.
bool inside_circle(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c,
                   const Eigen::Vector3d& d) {
  const Eigen::Vector2d u = (a - d).head<2>(), v = (b - d).head<2>(), w = (c - d).head<2>();
  const double det = u.squaredNorm() * (v.x() * w.y() - v.y() * w.x()) -
                     v.squaredNorm() * (u.x() * w.y() - u.y() * w.x()) +
                     w.squaredNorm() * (u.x() * v.y() - u.y() * v.x());
  return det > 1e-6;
}

TEST(AerialTin, IsADelaunayTriangulationOfTheConvexHull) {
  const auto points = random_xy(400, 100.0, 3);
  const Tin tin(points, {});
  double area = 0.0;
  for (std::size_t t = 0; t < tin.size(); ++t) {
    const auto& v = tin.triangle(t).vertex;
    const Eigen::Vector3d &a = points[static_cast<std::size_t>(v[0])],
                          &b = points[static_cast<std::size_t>(v[1])],
                          &c = points[static_cast<std::size_t>(v[2])];
    ASSERT_GT(cross2(a, b, c), 0.0) << "triangle " << t << " is not counter-clockwise";
    area += 0.5 * cross2(a, b, c);
    for (std::size_t k = 0; k < points.size(); ++k)
      ASSERT_FALSE(inside_circle(a, b, c, points[k])) << "point " << k << " in triangle " << t;
    // Neighbours share the side opposite each corner.
    for (std::size_t k = 0; k < 3; ++k) {
      const int nb = tin.triangle(t).neighbour[k];
      if (nb < 0) continue;
      int shared = 0;
      for (int x : tin.triangle(static_cast<std::size_t>(nb)).vertex)
        shared += x == v[(k + 1) % 3] || x == v[(k + 2) % 3];
      EXPECT_EQ(shared, 2);
    }
  }
  // Euler: 2n - 2 - h triangles for n points, h of them on the hull; the
  // hull of 400 uniform points holds few, so the count is close to 2n - 2.
  EXPECT_LE(tin.size(), 2 * points.size() - 5);
  EXPECT_GE(tin.size(), 2 * points.size() - 2 - 60);
  EXPECT_GT(area, 0.9 * 100.0 * 100.0);
  EXPECT_LT(area, 100.0 * 100.0);
}

TEST(AerialTin, LocatesTheTriangleUnderAPoint) {
  const auto points = random_xy(300, 50.0, 5);
  const Tin tin(points, {});
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> u(5.0, 45.0);
  for (int q = 0; q < 200; ++q) {
    const Eigen::Vector3d p(u(rng), u(rng), 0.0);
    const int t = tin.locate(p.head<2>());
    ASSERT_GE(t, 0);
    const auto& v = tin.triangle(static_cast<std::size_t>(t)).vertex;
    for (std::size_t k = 0; k < 3; ++k)
      EXPECT_GE(cross2(points[static_cast<std::size_t>(v[k])],
                       points[static_cast<std::size_t>(v[(k + 1) % 3])], p),
                -1e-9);
  }
  EXPECT_EQ(tin.locate(Eigen::Vector2d(-20.0, 25.0)), -1);  // outside the hull
}

// A hip-roofed block: four faces sloping away from a central ridge point,
// on flat ground, so its triangles are either inside one face or bent.
double hip_roof(const Eigen::Vector2d& xy) {
  const Eigen::Vector2d d = (xy - Eigen::Vector2d(50.0, 50.0)).cwiseAbs();
  return std::max(0.0, 20.0 - 0.5 * d.maxCoeff());
}

std::vector<Eigen::Vector3d> sample(double (*surface)(const Eigen::Vector2d&), std::size_t n,
                                    double extent, double noise, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0.0, extent);
  std::normal_distribution<double> e(0.0, noise);
  std::vector<Eigen::Vector3d> p(n);
  for (auto& x : p) {
    const Eigen::Vector2d xy(u(rng), u(rng));
    x = Eigen::Vector3d(xy.x(), xy.y(), surface(xy) + (noise > 0.0 ? e(rng) : 0.0));
  }
  return p;
}

TEST(AerialTin, TrianglesAcrossTheRidgeAreNotPlanar) {
  const auto points = sample(hip_roof, 1500, 100.0, 0.0, 4);
  TinOptions o;
  o.planar_tolerance = 0.05;
  const Tin tin(points, o);
  std::size_t planar = 0, planar_off = 0, bent = 0, bent_off = 0;
  for (std::size_t t = 0; t < tin.size(); ++t) {
    const Tin::Triangle& tri = tin.triangle(t);
    // A triangle inside one face reproduces the surface at its centroid.
    const bool off = std::abs(tri.centroid.z() - hip_roof(tri.centroid.head<2>())) > 1e-6;
    if (tri.planar) {
      ++planar;
      planar_off += off;
    } else {
      ++bent;
      bent_off += off;
    }
  }
  EXPECT_GT(planar, tin.size() / 2);
  // A triangle with a corner just across a crease can pass the neighbour
  // test; it is rare, and most triangles across the creases are caught.
  EXPECT_LT(static_cast<double>(planar_off), 0.01 * static_cast<double>(planar));
  EXPECT_GT(bent_off, 10 * planar_off);
  EXPECT_GT(bent, 0u);
}

// Pyramids of several sizes on a tilted plane: faces sloping every way, so
// every parameter is pinned down by planar triangles.
double pyramids(const Eigen::Vector2d& xy) {
  double z = 0.01 * xy.x() + 0.02 * xy.y();
  const Eigen::Vector2d centres[] = {{60, 60}, {200, 80}, {120, 210}, {250, 240}, {70, 260}};
  const double sizes[] = {40, 55, 35, 50, 45};
  for (int k = 0; k < 5; ++k) {
    const Eigen::Vector2d d = (xy - centres[k]).cwiseAbs();
    z += std::max(0.0, 0.6 * (sizes[k] - d.maxCoeff()));
  }
  return z;
}

TEST(AerialTinRefine, IndependentSparseSamplingsConvergeToTheTruth) {
  // Two samplings of the same surface at different places, a point every
  // ~8 m, 3 cm noise; the source in its own frame.
  const auto surface_a = sample(pyramids, 1400, 300.0, 0.03, 11);
  const auto surface_b = sample(pyramids, 1400, 300.0, 0.03, 12);
  Similarity truth;
  truth.scale = 1.4;
  truth.rotation = Eigen::AngleAxisd(0.7, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  truth.translation = Eigen::Vector3d(30.0, -12.0, 4.0);
  const Similarity to_source = truth.inverse();
  std::vector<Eigen::Vector3d> source;
  for (const auto& p : surface_a) source.push_back(to_source.apply(p));
  // Start 1.5 m, 0.3 deg and 0.5 % off.
  Similarity start = truth;
  start.scale *= 1.005;
  start.rotation =
      Eigen::AngleAxisd(0.005, Eigen::Vector3d(0.3, 0.2, 1.0).normalized()) * start.rotation;
  start.translation += Eigen::Vector3d(1.2, -0.9, 0.3);
  TinRefineOptions o;
  o.planar_tolerance = 0.2;
  const TinRefineResult r = refine_on_tins(source, surface_b, start, o);
  ASSERT_TRUE(r.ok);
  EXPECT_GT(r.source_planar, 100u);
  EXPECT_GT(r.target_planar, 100u);
  const Eigen::Vector3d centroid = to_source.apply(Eigen::Vector3d(150.0, 150.0, 10.0));
  EXPECT_LT((r.model.apply(centroid) - truth.apply(centroid)).norm(), 0.1);
  EXPECT_NEAR(r.model.scale / truth.scale, 1.0, 0.001);
  EXPECT_LT(Eigen::AngleAxisd(r.model.rotation * truth.rotation.transpose()).angle(), 0.001);
  EXPECT_LT(r.rms, 0.1);
}

TEST(AerialTinRefine, TooFewPointsAreNotOk) {
  const std::vector<Eigen::Vector3d> two = {{0, 0, 0}, {1, 0, 0}};
  const TinRefineResult r = refine_on_tins(two, two, Similarity{});
  EXPECT_FALSE(r.ok);
  const auto few = random_xy(20, 10.0, 2);
  EXPECT_FALSE(refine_on_tins(few, few, Similarity{}).ok);  // fewer residuals than needed
}

}  // namespace
}  // namespace waymark::aerial

namespace waymark::aerial {
namespace {

// Outside clouds can be degenerate in plan: every point on one line (a
// transect), all at one position, or a strip much longer than wide, far from
// the origin. The triangulation must stay small and finite and `locate` must
// answer, not hang or allocate without bound.
TEST(AerialTin, DegenerateLayoutsGiveAFiniteSurface) {
  std::vector<std::vector<Eigen::Vector3d>> layouts;
  std::vector<Eigen::Vector3d> line, same, strip;
  for (int i = 0; i < 500; ++i) {
    line.emplace_back(5e5 + 2.0 * i, 4e6 + 1.0 * i, 0.1 * i);
    same.emplace_back(10.0, 20.0, 30.0);
    strip.emplace_back(5e5 + 3.0 * i, 4e6 + 1e-6 * (i % 7), 0.0);
  }
  layouts = {line, same, strip};
  for (const auto& points : layouts) {
    const Tin tin(points, {});
    EXPECT_LE(tin.size(), 2 * points.size());
    for (std::size_t t = 0; t < tin.size(); ++t) {
      EXPECT_TRUE(tin.triangle(t).normal.allFinite()) << t;
    }
    EXPECT_GE(tin.locate(points.front().head<2>() + Eigen::Vector2d(0.5, 0.5)), -1);
    EXPECT_EQ(tin.locate(Eigen::Vector2d(-1e9, 1e9)), -1);
  }
}

}  // namespace
}  // namespace waymark::aerial
