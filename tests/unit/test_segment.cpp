// core/segment and `waymark segment`: a synthetic spinning scan of a ground
// plane, a wall and a deck overhead, labelled against what each beam hit;
// the LAS codes through a real LAS file; the CLI's output and its errors.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>

#include "cloud/io.hpp"
#include "mapping/map_builder.hpp"
#include "segment/segment.hpp"
#include "test_support.hpp"

namespace waymark::test {
namespace {

using segment::Label;

// What a synthetic beam hit.
enum class Hit { kNone, kGround, kWall, kDeck };

struct SyntheticScan {
  PointCloud cloud;
  std::vector<Hit> truth;
};

// A 64-beam sensor (-25 to +25 deg, 1024 columns, 1.5 cm range noise)
// `height` above flat ground; a wall across x = 12 m (y within 25 m, 10 m
// tall); a deck 3.5-4 m above the ground over x in [-14, -5], y in [-4, 4].
// Ring-major, each ring in azimuth order, as a KITTI file is.
SyntheticScan synthetic_scan(double height, std::uint32_t seed) {
  SyntheticScan s;
  s.cloud.enable(kRing);
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, 0.015);
  constexpr int kBeams = 64;
  constexpr int kColumns = 1024;
  constexpr double kMaxRange = 60.0;
  const double deck_bottom = 3.5 - height, deck_top = 4.0 - height;
  for (int beam = 0; beam < kBeams; ++beam) {
    const double elevation = (25.0 - 50.0 * beam / (kBeams - 1)) * M_PI / 180.0;
    for (int c = 0; c < kColumns; ++c) {
      const double azimuth = M_PI - 2.0 * M_PI * (c + 0.5) / kColumns;
      const Eigen::Vector3d d(std::cos(elevation) * std::cos(azimuth),
                              std::cos(elevation) * std::sin(azimuth), std::sin(elevation));
      double best = kMaxRange;
      Hit hit = Hit::kNone;
      const auto consider = [&](double t, Hit what) {
        if (t > 0.5 && t < best) {
          best = t;
          hit = what;
        }
      };
      if (d.z() < 0) consider(-height / d.z(), Hit::kGround);
      if (d.x() > 0) {
        const double t = 12.0 / d.x();
        const Eigen::Vector3d p = t * d;
        if (std::abs(p.y()) < 25.0 && p.z() < 10.0 - height) consider(t, Hit::kWall);
      }
      for (const double plane : {deck_bottom, deck_top}) {
        if (d.z() == 0) continue;
        const double t = plane / d.z();
        const Eigen::Vector3d p = t * d;
        if (p.x() > -14.0 && p.x() < -5.0 && std::abs(p.y()) < 4.0) consider(t, Hit::kDeck);
      }
      if (hit == Hit::kNone) continue;
      const Eigen::Vector3d p = (best + noise(rng)) * d;
      s.cloud.xyz.push_back(p.cast<float>());
      s.cloud.ring.push_back(static_cast<std::uint16_t>(beam));
      s.truth.push_back(hit);
    }
  }
  return s;
}

struct Score {
  double precision = 0.0;
  double recall = 0.0;
};

Score score(const SyntheticScan& s, const segment::SegmentResult& r, Hit hit, Label label) {
  std::size_t tp = 0, truth = 0, predicted = 0;
  for (std::size_t i = 0; i < s.truth.size(); ++i) {
    const bool t = s.truth[i] == hit;
    const bool p = r.labels[i] == label;
    truth += t;
    predicted += p;
    tp += t && p;
  }
  return {predicted ? static_cast<double>(tp) / predicted : 0.0,
          truth ? static_cast<double>(tp) / truth : 0.0};
}

segment::SegmentProfile test_profile() {
  segment::SegmentProfile profile = *segment::profile_by_name("road");
  profile.range_sigma_m = 0.015;
  profile.clearance_m = 3.0;  // the deck's underside is 3.5 m up
  return profile;
}

TEST(Segment, PlaneWallAndDeckAreLabelled) {
  const SyntheticScan s = synthetic_scan(1.73, 7);
  segment::Segmenter segmenter(test_profile());
  const segment::SegmentResult& r = segmenter.segment(s.cloud);
  ASSERT_TRUE(r.problem.empty()) << r.problem;
  ASSERT_EQ(r.labels.size(), s.cloud.size());
  EXPECT_EQ(r.rows, 64);
  const Score ground = score(s, r, Hit::kGround, Label::kGround);
  const Score wall = score(s, r, Hit::kWall, Label::kWall);
  const Score deck = score(s, r, Hit::kDeck, Label::kOverhead);
  RecordProperty("scores", std::to_string(ground.precision) + " " + std::to_string(ground.recall) +
                               " " + std::to_string(wall.precision) + " " +
                               std::to_string(wall.recall) + " " + std::to_string(deck.precision) +
                               " " + std::to_string(deck.recall));
  EXPECT_GE(ground.recall, 0.97);
  EXPECT_GE(ground.precision, 0.97);
  EXPECT_GE(wall.recall, 0.9);
  EXPECT_GE(wall.precision, 0.95);
  EXPECT_GE(deck.recall, 0.9);
  EXPECT_GE(deck.precision, 0.95);
  // The heights above the surface are those of the scene.
  for (std::size_t i = 0; i < s.truth.size(); ++i) {
    if (s.truth[i] == Hit::kGround && r.labels[i] == Label::kGround) {
      EXPECT_NEAR(r.height_above_surface[i], 0.0, 0.1) << i;
    }
    if (s.truth[i] == Hit::kDeck && r.labels[i] == Label::kOverhead) {
      EXPECT_NEAR(r.height_above_surface[i], 3.75, 0.35) << i;
    }
  }
}

TEST(Segment, ClearanceDecidesWhatIsOverhead) {
  // The same deck under a truck's 4.5 m clearance is below it: not overhead.
  const SyntheticScan s = synthetic_scan(1.73, 8);
  segment::SegmentProfile profile = test_profile();
  profile.clearance_m = 4.5;
  segment::Segmenter segmenter(profile);
  const segment::SegmentResult& r = segmenter.segment(s.cloud);
  EXPECT_LT(score(s, r, Hit::kDeck, Label::kOverhead).recall, 0.05);
  EXPECT_GE(score(s, r, Hit::kGround, Label::kGround).recall, 0.97);
}

TEST(Segment, WaterProfileCallsTheSurfaceWater) {
  // A boat's sensor 1.5 m above a calm surface: the surface is water.
  const SyntheticScan s = synthetic_scan(1.5, 9);
  segment::Segmenter segmenter(*segment::profile_by_name("boat"));
  const segment::SegmentResult& r = segmenter.segment(s.cloud);
  EXPECT_GE(score(s, r, Hit::kGround, Label::kWater).recall, 0.97);
  EXPECT_EQ(r.counts[static_cast<std::size_t>(Label::kGround)], 0u);
  EXPECT_NEAR(r.water_level_m, -1.5, 0.05);
}

TEST(Segment, CloudWithoutScanLinesIsRefusedNotGuessed) {
  PointCloud cloud;
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(-20.0f, 20.0f);
  for (int i = 0; i < 5000; ++i) cloud.xyz.emplace_back(u(rng), u(rng), u(rng));
  segment::Segmenter segmenter(test_profile());
  const segment::SegmentResult& r = segmenter.segment(cloud);
  EXPECT_FALSE(r.problem.empty());
  EXPECT_EQ(r.counts[static_cast<std::size_t>(Label::kUnlabelled)], cloud.size());
}

TEST(Segment, LasCodesSurviveALasFile) {
  EXPECT_EQ(segment::las_classification(Label::kGround, 0.0f), 2);
  EXPECT_EQ(segment::las_classification(Label::kWater, 0.0f), 9);
  EXPECT_EQ(segment::las_classification(Label::kWall, 5.0f), 6);
  EXPECT_EQ(segment::las_classification(Label::kNoise, -2.0f), 7);
  EXPECT_EQ(segment::las_classification(Label::kOverhead, 5.0f), segment::kLasOverheadObstacle);
  EXPECT_EQ(segment::las_classification(Label::kVegetation, 0.2f), 3);
  EXPECT_EQ(segment::las_classification(Label::kVegetation, 1.0f), 4);
  EXPECT_EQ(segment::las_classification(Label::kVegetation, 6.0f), 5);
  EXPECT_EQ(segment::las_classification(Label::kObject, 1.0f), 1);

  const SyntheticScan s = synthetic_scan(1.73, 10);
  segment::Segmenter segmenter(test_profile());
  const segment::SegmentResult& r = segmenter.segment(s.cloud);
  PointCloud labelled = s.cloud;
  segment::apply_las_labels(r, labelled);
  TempDir dir;
  const std::string path = dir.file("labelled.las");
  io::write_cloud(path, labelled);
  const PointCloud back = io::read_cloud(path).cloud;
  ASSERT_EQ(back.size(), labelled.size());
  ASSERT_TRUE(back.has_label());
  std::size_t overhead = 0;
  for (std::size_t i = 0; i < back.size(); ++i) {
    ASSERT_EQ(back.label[i], labelled.label[i]) << i;
    overhead += back.label[i] == segment::kLasOverheadObstacle;
  }
  EXPECT_GT(overhead, 100u);
}

// ------------------------------------------------------------ mapping

// Labels flow into the map: a session with a segmentation profile stores
// its keyframes' clouds with LAS codes; one without stores none.
TEST(Segment, SessionKeyframesCarryTheLabels) {
  TempDir dir;
  const SyntheticScan s = synthetic_scan(1.73, 12);
  mapping::MapBuilder builder(mapping::store_factory(dir.file("map.db")));
  const map::MapInfo m = builder.open_map("m");
  mapping::SessionOptions labelled_options;
  labelled_options.segment = test_profile();
  for (const bool labelled : {true, false}) {
    auto session = builder.open_session(m.id, labelled ? "labelled" : "plain",
                                        labelled ? labelled_options : mapping::SessionOptions{});
    const mapping::ScanResult r = session->add_scan(s.cloud);
    ASSERT_TRUE(r.durable) << r.frame.error;
    session->close();
  }
  auto store = mapping::store_factory(dir.file("map.db"))();
  std::size_t checked = 0;
  for (const map::KeyframeMeta& meta : store->list_keyframes(m.id)) {
    const map::Keyframe k = store->get_keyframe(meta.id);
    const bool labelled = store->get_session(k.session).name == "labelled";
    ASSERT_EQ(k.cloud.has_label(), labelled);
    if (!labelled) continue;
    std::size_t ground = 0, wall = 0, overhead = 0;
    for (const auto code : k.cloud.label) {
      ground += code == 2;
      wall += code == 6;
      overhead += code == segment::kLasOverheadObstacle;
    }
    EXPECT_GT(ground, k.cloud.size() / 3);
    EXPECT_GT(wall, k.cloud.size() / 20);
    EXPECT_GT(overhead, 50u);
    ++checked;
  }
  EXPECT_EQ(checked, 1u);
}

// ------------------------------------------------------------------ CLI

void write_kitti(const std::string& path, const PointCloud& cloud) {
  std::ofstream out(path, std::ios::binary);
  for (const auto& p : cloud.xyz) {
    const float v[4] = {p.x(), p.y(), p.z(), 0.5f};
    out.write(reinterpret_cast<const char*>(v), sizeof v);
  }
}

TEST(CliSegment, CountsAndLabelledLas) {
  TempDir dir;
  const SyntheticScan s = synthetic_scan(1.73, 11);
  const std::string scan = dir.file("scan.bin");
  write_kitti(scan, s.cloud);
  const std::string las = dir.file("out.las");
  const CommandResult r =
      run_cli("segment --json --clearance-m 3 '" + scan + "' --out '" + las + "'");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(r.out);
  ASSERT_TRUE(j["labels"].is_object());
  std::size_t total = 0;
  for (const auto& [name, count] : j["labels"].items()) total += count.get<std::size_t>();
  EXPECT_EQ(total, s.cloud.size());
  EXPECT_GT(j["labels"]["ground"].get<std::size_t>(), s.cloud.size() / 3);
  EXPECT_GT(j["labels"]["wall"].get<std::size_t>(), 1000u);
  EXPECT_GT(j["labels"]["overhead"].get<std::size_t>(), 100u);
  EXPECT_GT(j["ms"].get<double>(), 0.0);
  EXPECT_EQ(j["scan_lines"], "point-order");  // a KITTI file has no ring field
  const PointCloud back = io::read_cloud(las).cloud;
  ASSERT_EQ(back.size(), s.cloud.size());
  std::size_t ground = 0;
  for (const auto code : back.label) ground += code == 2;
  EXPECT_EQ(ground, j["labels"]["ground"].get<std::size_t>());
}

// One line on stderr naming the problem.
void expect_one_line(const CommandResult& r, int code, const std::string& needle) {
  EXPECT_EQ(r.exit_code, code) << r.err;
  EXPECT_TRUE(r.out.empty()) << r.out;
  ASSERT_FALSE(r.err.empty());
  EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << "more than one line: " << r.err;
  EXPECT_NE(r.err.find(needle), std::string::npos) << r.err;
}

TEST(CliSegment, BadInputAndBadUsage) {
  TempDir dir;
  expect_one_line(run_cli("segment /nonexistent/scan.bin"), 1, "/nonexistent/scan.bin");
  const std::string truncated = dir.file("truncated.bin");
  std::ofstream(truncated, std::ios::binary) << std::string(10, 'x');
  expect_one_line(run_cli("segment '" + truncated + "'"), 1, truncated);
  expect_one_line(run_cli("segment --profile submarine '" + truncated + "'"), 2,
                  "--profile expects one of road, boat, handheld, got 'submarine'");
  expect_one_line(run_cli("segment --clearance-m -1 '" + truncated + "'"), 2, "--clearance-m");
  expect_one_line(run_cli("segment '" + truncated + "' --out labels.txt"), 2, "--out");
  EXPECT_EQ(run_cli("segment").exit_code, 2);
  EXPECT_EQ(run_cli("segment --help").exit_code, 0);

  // A cloud that is no spinning sensor's scan: exit 1, said so, no guess.
  PointCloud random;
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> u(-20.0f, 20.0f);
  for (int i = 0; i < 3000; ++i) random.xyz.emplace_back(u(rng), u(rng), u(rng));
  const std::string shuffled = dir.file("random.bin");
  write_kitti(shuffled, random);
  expect_one_line(run_cli("segment '" + shuffled + "'"), 1, "cannot segment");
}

}  // namespace
}  // namespace waymark::test
