// The boat profile's clearance rules on a hand-made scene whose points'
// expected labels follow from segment.hpp's rules:
//   - a boat's clearance is its air draft, counted from the water level (not
//     from the quay a tree or a railing stands on, nor from a surface plane
//     fitted through quay returns beside the channel);
//   - an obstacle is overhead only over the channel, in front of where the
//     way ends (a revetment's face, a railing, anything standing in the
//     clearance envelope above the water);
//   - a return is noise only far below the surface, which over water is
//     the water level too;
//   - a moored boat, in front of a bank seen behind it, is afloat: the way
//     and the deck over it go on behind it;
//   - the water is a plane the hull's pitch and roll tilt in the sensor's
//     frame (each on its own axis).
// A boat's bench (bench_segment, river) checks the same rules on simulated
// scans; this test pins each rule to the points it decides.
// The scene: a channel 30 m wide between a quay 2.2 m above the water (the
// simulator's river) and a landing 0.8 m above it, the sensor 1.5 m above
// the water and 6 m off the landing, two bridges and two moored boats.
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "segment/segment.hpp"

namespace waymark::test {
namespace {

using segment::Label;

constexpr double kWaterZ = -1.5;  // the water level in the sensor frame
// The channel runs along x from y = kSouthEdge to kNorthEdge (30 m, the
// simulator's), the boat 6 m off the southern bank.
constexpr double kSouthEdge = -6.0, kNorthEdge = 24.0;
bool over_channel(double y, double margin) {
  return y > kSouthEdge + margin && y < kNorthEdge - margin;
}
bool over_banks(double y, double margin) {
  return y < kSouthEdge - margin || y > kNorthEdge + margin;
}
constexpr double kClearance = 3.0;  // the boat profile's

// What a beam hit.
enum class Part { kWater, kRevetment, kLandingFace, kLandingTop, kRailing, kDeck, kBoat, kCrown };
constexpr int kParts = 8;
const std::array<const char*, kParts> kPartNames{
    "water", "revetment", "landing face", "landing top", "railing", "deck", "boat", "crown"};

struct Box {
  Eigen::Vector3d lo, hi;
  Part side;  // what a hit on its sides is
  Part top;   // ... on its top face
};

struct BoatScene {
  std::vector<Box> boxes;
};

struct Scan {
  PointCloud cloud;  // the sensor's frame
  std::vector<Part> part;
  std::vector<Eigen::Vector3d> scene_xyz;  // each point in the scene's frame (noise free)
};

// Entry distance of a ray into a box (slab method); which face it entered by.
bool enter(const Box& b, const Eigen::Vector3d& d, double& t_hit, bool& by_top) {
  double t0 = 0.0, t1 = 1e9;
  int axis = -1;
  for (int k = 0; k < 3; ++k) {
    if (std::fabs(d[k]) < 1e-12) {
      if (0.0 < b.lo[k] || 0.0 > b.hi[k]) return false;
      continue;
    }
    double near = b.lo[k] / d[k], far = b.hi[k] / d[k];
    if (near > far) std::swap(near, far);
    if (near > t0) {
      t0 = near;
      axis = k;
    }
    t1 = std::min(t1, far);
    if (t0 > t1) return false;
  }
  if (axis < 0) return false;  // the sensor is inside
  t_hit = t0;
  by_top = axis == 2 && d.z() < 0.0;
  return true;
}

// A 64-beam sensor from -25 to +25 deg, 1800 columns, 1.5 cm range noise,
// 120 m range. The water returns a beam with the simulator's specular model
// (3 % at grazing incidence, nearly always looking straight down; the rest
// is lost in the water), so far
// over the channel there are few water returns and the surface under a
// bridge is not seen.
// `attitude` turns the sensor's frame into the scene's (the hull's pitch and
// roll); the points come out in the sensor's frame.
Scan scan_scene(const BoatScene& scene, std::uint32_t seed,
                const Eigen::Matrix3d& attitude = Eigen::Matrix3d::Identity()) {
  Scan s;
  s.cloud.enable(kRing);
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, 0.015);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  constexpr int kBeams = 64;
  constexpr int kColumns = 1800;
  constexpr double kMaxRange = 120.0;
  for (int beam = 0; beam < kBeams; ++beam) {
    const double elevation = (25.0 - 50.0 * beam / (kBeams - 1)) * M_PI / 180.0;
    for (int c = 0; c < kColumns; ++c) {
      const double azimuth = M_PI - 2.0 * M_PI * (c + 0.5) / kColumns;
      const Eigen::Vector3d sensor_d(std::cos(elevation) * std::cos(azimuth),
                                     std::cos(elevation) * std::sin(azimuth), std::sin(elevation));
      const Eigen::Vector3d d = attitude * sensor_d;
      double best = kMaxRange;
      bool hit = false;
      Part part = Part::kWater;
      for (const Box& b : scene.boxes) {
        double t = 0.0;
        bool by_top = false;
        if (enter(b, d, t, by_top) && t < best) {
          best = t;
          hit = true;
          part = by_top ? b.top : b.side;
        }
      }
      if (d.z() < 0.0) {
        const double t = kWaterZ / d.z();
        const Eigen::Vector3d p = t * d;
        const double cos_incidence = -d.z();
        // A beam into the water comes back from its surface or not at all.
        if (t < best && over_channel(p.y(), 0.0)) {
          if (uniform(rng) >= 0.03 + 0.97 * std::pow(cos_incidence, 16.0)) continue;
          best = t;
          hit = true;
          part = Part::kWater;
        }
      }
      if (!hit) continue;
      const Eigen::Vector3d p = (best + noise(rng)) * sensor_d;
      s.cloud.xyz.emplace_back(p.cast<float>());
      s.cloud.ring.push_back(static_cast<std::uint16_t>(beam));
      s.part.push_back(part);
      s.scene_xyz.emplace_back(best * d);
    }
  }
  return s;
}

constexpr double kHighQuay = 2.2;  // the simulator's quays: the top is above the sensor
constexpr double kLowQuay = 0.8;   // a landing stage's: its top is seen

// North (y > 0): a quay 2.2 m above the water with a railing on its edge,
// 0.3-1.0 m above the quay (its top 0.2 m over the clearance); south: a
// landing 0.8 m above the water.
void add_banks(BoatScene& scene) {
  scene.boxes.push_back({{-120.0, kNorthEdge, kWaterZ - 3.0},
                         {120.0, kNorthEdge + 30.0, kWaterZ + kHighQuay},
                         Part::kRevetment,
                         Part::kRevetment});
  scene.boxes.push_back({{-120.0, kNorthEdge + 0.2, kWaterZ + kHighQuay + 0.3},
                         {120.0, kNorthEdge + 0.3, kWaterZ + kHighQuay + 1.0},
                         Part::kRailing,
                         Part::kRailing});
  scene.boxes.push_back({{-120.0, kSouthEdge - 30.0, kWaterZ - 3.0},
                         {120.0, kSouthEdge, kWaterZ + kLowQuay},
                         Part::kLandingFace,
                         Part::kLandingTop});
}

// Where the moored boats lie (x0 < x1, 0 < y0 < y1: ahead and to the left).
struct Footprint {
  double x0, y0, x1, y1;
};
constexpr std::array<Footprint, 2> kBoats{{{42.0, 8.0, 48.0, 12.0}, {26.0, 8.0, 32.0, 12.0}}};

// The river with a bridge, a boat under it and trees behind both banks.
BoatScene river_scene() {
  BoatScene scene;
  add_banks(scene);
  // A bridge deck across the channel and both banks, 3.4-4.2 m above the
  // water: 0.4 m over the clearance above the water, but only 2.6 m above
  // the landing's top (where a surface fitted through the landing would put
  // it under the clearance).
  // Two of them, a near one and a far one: far along the channel the water
  // returns few beams, so the surface fitted there comes from the landing's
  // top beside the channel, 0.8 m higher.
  for (const double x : {7.0, 40.0}) {
    scene.boxes.push_back({{x, kSouthEdge - 6.0, kWaterZ + 3.4},
                           {x + (x < 20.0 ? 5.0 : 10.0), kNorthEdge + 6.0, kWaterZ + 4.2},
                           Part::kDeck,
                           Part::kDeck});
  }
  // Boats moored under the far bridge and in front of it, 1.5 m freeboard
  // (under the clearance, lower than a wall).
  for (const Footprint& boat : kBoats) {
    scene.boxes.push_back({{boat.x0, boat.y0, kWaterZ - 0.5},
                           {boat.x1, boat.y1, kWaterZ + 1.5},
                           Part::kBoat,
                           Part::kBoat});
  }
  // Crowns 3.5-6.5 m above the water behind each bank (over the landing
  // they reach 5.7 m above its top).
  scene.boxes.push_back({{-20.0, kSouthEdge - 6.0, kWaterZ + 3.5},
                         {-16.0, kSouthEdge - 2.0, kWaterZ + 6.5},
                         Part::kCrown,
                         Part::kCrown});
  scene.boxes.push_back({{-12.0, kNorthEdge + 2.0, kWaterZ + 3.5},
                         {-8.0, kNorthEdge + 6.0, kWaterZ + 6.5},
                         Part::kCrown,
                         Part::kCrown});
  return scene;
}

using Tally = std::array<std::array<std::size_t, segment::kLabelCount>, kParts>;

// Per part, how often each label came out (for failure messages).
std::string describe(const Tally& t) {
  std::string out;
  for (int p = 0; p < kParts; ++p) {
    out += std::string(kPartNames[static_cast<std::size_t>(p)]) + ":";
    for (int l = 0; l < segment::kLabelCount; ++l) {
      const std::size_t n = t[static_cast<std::size_t>(p)][static_cast<std::size_t>(l)];
      if (n)
        out +=
            " " + std::string(segment::label_name(static_cast<Label>(l))) + "=" + std::to_string(n);
    }
    out += "\n";
  }
  return out;
}

double share(const Tally& t, Part part, Label label) {
  const auto& row = t[static_cast<std::size_t>(part)];
  std::size_t total = 0;
  for (const std::size_t n : row) total += n;
  return total ? static_cast<double>(row[static_cast<std::size_t>(label)]) / total : 0.0;
}

// Is a point in a boat's shadow: within the azimuths a boat covers
// (plus the 4 columns of the image a way's end reaches) and further than its
// near side? A boat stands in the clearance envelope over the water, as a
// bank's edge does, but the quay's face is seen behind it: it is
// afloat, and the channel, with the deck over it, goes on behind it.
bool behind_a_boat(const Eigen::Vector3d& p, int columns) {
  const double azimuth = std::atan2(p.y(), p.x());
  const double slack = 4.5 * 2.0 * M_PI / columns;
  return std::ranges::any_of(kBoats, [&](const Footprint& b) {
    return azimuth > std::atan2(b.y0, b.x1) - slack && azimuth < std::atan2(b.y1, b.x0) + slack &&
           std::hypot(p.x(), p.y()) > std::hypot(b.x0, b.y0);
  });
}

// Is the northern quay's face within 100 m along the ray to p? Where it is
// further (at an azimuth under 14 deg) the scan holds little of it: then
// nothing says the boat is afloat rather than the way's end (unasserted).
bool quay_seen_behind(const Eigen::Vector3d& p) {
  const double azimuth = std::atan2(p.y(), p.x());
  return azimuth > 0.0 && kNorthEdge / std::sin(azimuth) < 100.0;
}

// A bank's edge ends the way in its own column and in the 4 next to it on
// either side: along a bank seen at a grazing angle that is a metre or two
// in front of it, so points that near the edge are not asserted.
constexpr double kEdgeMargin = 2.0;

struct Outcome {
  Tally all{};
  // Per bridge (near, far): deck points kEdgeMargin inside the banks, not behind the boat.
  std::array<Tally, 2> deck_over_channel{};
  Tally deck_behind_boat{};  // ... and those behind a moored boat, the quay seen behind it
  Tally deck_over_banks{};   // deck points kEdgeMargin outside them
  Tally landing_inland{};    // landing top points more than 4 m from its edge
  std::size_t railing_over_clearance = 0, railing_over_clearance_overhead = 0;
  std::size_t crown_over_clearance = 0;
};

Outcome segment_river(const BoatScene& scene, std::uint32_t seed,
                      const Eigen::Matrix3d& attitude = Eigen::Matrix3d::Identity()) {
  const Scan s = scan_scene(scene, seed, attitude);
  segment::Segmenter segmenter(*segment::profile_by_name("boat"));
  const segment::SegmentResult& r = segmenter.segment(s.cloud);
  EXPECT_TRUE(r.problem.empty()) << r.problem;
  // The water plane in the sensor's frame: z = level + sx x + sy y where the
  // scene's z is kWaterZ.
  const Eigen::Vector3d up = attitude.transpose() * Eigen::Vector3d::UnitZ();
  EXPECT_NEAR(r.water_level_m, kWaterZ / up.z(), 0.05);
  EXPECT_NEAR(r.water_slope_x, -up.x() / up.z(), 0.002);
  EXPECT_NEAR(r.water_slope_y, -up.y() / up.z(), 0.002);
  Outcome o;
  for (std::size_t i = 0; i < s.part.size(); ++i) {
    const auto part = static_cast<std::size_t>(s.part[i]);
    const auto label = static_cast<std::size_t>(r.labels[i]);
    const Eigen::Vector3d& p = s.scene_xyz[i];
    const bool over_clearance = p.z() - kWaterZ >= kClearance;
    ++o.all[part][label];
    if (s.part[i] == Part::kDeck && over_channel(p.y(), kEdgeMargin)) {
      if (behind_a_boat(p, r.columns)) {
        if (quay_seen_behind(p)) ++o.deck_behind_boat[part][label];
      } else
        ++o.deck_over_channel[p.x() < 20.0 ? 0 : 1][part][label];
    }
    if (s.part[i] == Part::kDeck && over_banks(p.y(), kEdgeMargin))
      ++o.deck_over_banks[part][label];
    if (s.part[i] == Part::kLandingTop && p.y() < kSouthEdge - 4.0) ++o.landing_inland[part][label];
    if (s.part[i] == Part::kRailing && over_clearance) {
      ++o.railing_over_clearance;
      o.railing_over_clearance_overhead += r.labels[i] == Label::kOverhead;
    }
    if (s.part[i] == Part::kCrown && over_clearance) ++o.crown_over_clearance;
  }
  return o;
}

void expect_clearance_rules(const Outcome& o) {
  {
    const std::string what = describe(o.all);
    // The surfaces.
    EXPECT_GE(share(o.all, Part::kWater, Label::kWater), 0.95) << what;
    // (A landing is a step higher than the profile's steps: its top is
    // ground once the slope allowed from the water covers the step.)
    EXPECT_GE(share(o.landing_inland, Part::kLandingTop, Label::kGround), 0.95) << what;
    EXPECT_EQ(share(o.all, Part::kLandingTop, Label::kWater), 0.0) << what;
    EXPECT_GE(share(o.all, Part::kRevetment, Label::kWall), 0.9) << what;
    // The bridge over the channel is overhead: 3.4 m above the water, though
    // only 2.6 m above the landing beside it.
    // (On the far one, where the surface below came from the landing, a
    // clearance counted from that surface missed 29 of its ~310 points.)
    for (const Tally& bridge : o.deck_over_channel) {
      ASSERT_GT(
          bridge[static_cast<std::size_t>(Part::kDeck)][static_cast<std::size_t>(Label::kOverhead)],
          150u)
          << describe(bridge);
      EXPECT_GE(share(bridge, Part::kDeck, Label::kOverhead), 0.97) << describe(bridge);
    }
    // Behind a moored boat too (before, the boat ended the way there).
    ASSERT_GT(o.deck_behind_boat[static_cast<std::size_t>(Part::kDeck)]
                                [static_cast<std::size_t>(Label::kOverhead)],
              20u)
        << describe(o.deck_behind_boat);
    EXPECT_GE(share(o.deck_behind_boat, Part::kDeck, Label::kOverhead), 0.97)
        << describe(o.deck_behind_boat);
    // Over the banks it is not in a boat's way, nor is anything behind a
    // revetment or a landing's edge, however high above the water.
    ASSERT_GT(o.deck_over_banks[static_cast<std::size_t>(Part::kDeck)]
                               [static_cast<std::size_t>(Label::kObject)],
              50u)
        << describe(o.deck_over_banks);
    EXPECT_EQ(share(o.deck_over_banks, Part::kDeck, Label::kOverhead), 0.0)
        << describe(o.deck_over_banks);
    ASSERT_GT(o.railing_over_clearance, 50u);
    EXPECT_EQ(o.railing_over_clearance_overhead, 0u) << what;
    ASSERT_GT(o.crown_over_clearance, 500u);
    EXPECT_EQ(share(o.all, Part::kCrown, Label::kOverhead), 0.0) << what;
    // The boat is under the clearance and lower than a wall: an object.
    EXPECT_GE(share(o.all, Part::kBoat, Label::kObject), 0.9) << what;
    EXPECT_EQ(share(o.all, Part::kBoat, Label::kOverhead), 0.0) << what;
    // A landing's face is above the water, not a return from under the
    // surface, however far below the landing's own top it lies.
    // (At most an isolated return or two: last stop's rule made 9 % noise.)
    EXPECT_LE(share(o.all, Part::kLandingFace, Label::kNoise), 0.001) << what;
    EXPECT_EQ(share(o.all, Part::kLandingFace, Label::kOverhead), 0.0) << what;
  }
}

TEST(SegmentBoat, ClearanceCountsFromTheWaterAndOnlyOverTheChannel) {
  for (const std::uint32_t seed : {3u, 4u}) {
    SCOPED_TRACE("seed " + std::to_string(seed));
    expect_clearance_rules(segment_river(river_scene(), seed));
  }
}

// The hull pitches and rolls: the sensor's spin axis leans, the scan's
// levelling cannot see it (the rings stay round the spin axis), and the
// water is a tilted plane in the sensor's frame. A degree of bow-up pitch
// puts the far deck (40-50 m ahead) 0.7-0.9 m lower than it is above the
// water there: measured from a level water plane, its lower half would be
// under the clearance. The slopes must come out on their own axes (a
// pitch is a slope along x, a roll along y), and with them the rules hold.
Eigen::Matrix3d hull_attitude(double pitch_up_deg, double roll_deg) {
  const double deg = M_PI / 180.0;
  return (Eigen::AngleAxisd(-pitch_up_deg * deg, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(roll_deg * deg, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

TEST(SegmentBoat, TheWaterPlaneFollowsTheHullsPitchAndRoll) {
  const struct {
    double pitch_up_deg, roll_deg;
  } attitudes[] = {{0.5, 0.0}, {1.0, 0.0}, {0.0, 1.0}, {-0.7, 0.8}};
  for (const auto& a : attitudes) {
    SCOPED_TRACE("pitch " + std::to_string(a.pitch_up_deg) + " deg, roll " +
                 std::to_string(a.roll_deg) + " deg");
    expect_clearance_rules(
        segment_river(river_scene(), 5u, hull_attitude(a.pitch_up_deg, a.roll_deg)));
  }
}

}  // namespace
}  // namespace waymark::test
