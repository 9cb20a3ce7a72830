// bench_segment: per-scan segmentation (core/segment) on simulated scans with
// the simulator's per-point truth, beside a PCL RANSAC ground plane in the
// same run. Prints one JSON object.
//
//   bench_segment [--scenes river,urban] [--sensor hdl64] [--tune-seeds 1,2]
//                 [--eval-seeds 3,4,5,6] [--frames 8] [--frame-step 12]
//                 [--first-frame 0] [--length-m 400] [--peer-threshold-m 0.2]
//                 [--repeat 3] [--error-png PREFIX] [--pmf-cell-m 0.5]
//                 [--pmf approximate|exact] [--pmf-max-window-m 16] [--pmf-slope 0.15]
//                 [--pmf-initial-distance-m 0.15]
//                 [--pmf-max-distance-m 0.5] [--peers ransac,pmf] [--diagnose 1]
//
// The thresholds were tuned on the tune seeds only; the eval seeds are what
// the figures are (both are reported, so the gap shows).
//
// Truth classes (from sim/classes.hpp and the exact height of each point, at
// its firing pose, above the scene's ground under it; on the river above the
// water level, the boat's reference for its clearance):
//   ground    terrain, road, sidewalk (kerbs), floor      water  water
//   wall      building, wall (revetments)
//   overhead  any other point higher above the surface than the profile's
//             clearance (bridge decks, branches, lamp heads), on the river
//             only over the channel (where a boat can pass under it)
//   vegetation trunk and vegetation below the clearance   other  the rest
//   ignored   bridge parts below the clearance (piers, abutments: a wall or
//             not, by taste), unlabelled
// Predicted: ground, water, wall, overhead, vegetation; noise and object are
// "other". `surface` is ground and water together.
//
// Peer: pcl::SACSegmentation, a plane perpendicular to z (10 deg), RANSAC
// with --peer-threshold-m and 200 iterations; its inliers are ground (water
// for the boat profile), other points higher above the plane than the
// clearance overhead, the rest other. It has no wall or vegetation class.
// Second peer, same scans: PCL's progressive morphological filter (Zhang et
// al. 2003; by default its grid version, --pmf exact for the original) with --pmf-cell-m,
// --pmf-max-window-m, --pmf-slope,
// --pmf-initial-distance-m and --pmf-max-distance-m; its ground points are
// ground (water), the overhead test uses a least-squares plane through them.
#include <pcl/ModelCoefficients.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/sample_consensus/method_types.h>
#include <pcl/sample_consensus/model_types.h>
#include <pcl/segmentation/approximate_progressive_morphological_filter.h>
#include <pcl/segmentation/progressive_morphological_filter.h>
#include <pcl/segmentation/sac_segmentation.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <iostream>
#include <limits>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "bench_record.hpp"
#include "bench_support.hpp"
#include "common/png.hpp"
#include "segment/segment.hpp"
#include "sim/classes.hpp"
#include "sim/scenes.hpp"
#include "sim/simulator.hpp"

namespace {

using Json = nlohmann::ordered_json;
using waymark::PointCloud;
namespace sim = waymark::sim;
namespace segment = waymark::segment;
using waymark::bench::thread_cpu_ms;

enum EvalClass { kGround, kWater, kWall, kOverhead, kVegetation, kOther, kEvalClasses, kIgnored };
constexpr std::array<const char*, kEvalClasses> kEvalNames{"ground",   "water",      "wall",
                                                           "overhead", "vegetation", "other"};

struct Options {
  std::vector<std::string> scenes{"river", "urban"};
  std::string sensor = "hdl64";
  std::vector<std::uint64_t> tune_seeds{1, 2};
  std::vector<std::uint64_t> eval_seeds{3, 4, 5, 6};
  int frames = 8;
  int frame_step = 12;
  int first_frame = 0;
  double length_m = 400.0;
  double peer_threshold_m = 0.2;
  // The morphological peer: a 0.5 m cell (PCL's 1 m default would not see
  // kerbs) and the slope and thresholds that did best of three settings on
  // tuning seed 1 (PCL's example values, 1 / 0.3 / 3, took cars and walls'
  // feet as ground: surface precision 0.69 on urban).
  // exact: pcl::ProgressiveMorphologicalFilter (a neighbour search per point
  // and window: minutes per 120,000-point scan); else its grid version,
  // pcl::ApproximateProgressiveMorphologicalFilter (same filter, gridded).
  bool pmf_exact = false;
  double pmf_cell_m = 0.5;
  double pmf_max_window_m = 16.0;
  double pmf_slope = 0.15;
  double pmf_initial_distance_m = 0.15;
  double pmf_max_distance_m = 0.5;
  int repeat = 3;  // each scan is segmented this often; its time is the least (load on the machine)
  std::vector<std::string> peers{"ransac", "pmf"};  // which peers run
  bool diagnose = false;                            // --diagnose 1: errors by range band per class
  std::string error_png;  // prefix: a top view of each scene's first tuning scan, errors marked
};

std::vector<std::string> split(const std::string& list) {
  std::vector<std::string> out;
  std::stringstream in(list);
  for (std::string item; std::getline(in, item, ',');)
    if (!item.empty()) out.push_back(item);
  return out;
}

std::vector<std::uint64_t> seeds_of(const std::string& list) {
  std::vector<std::uint64_t> out;
  for (const std::string& s : split(list)) out.push_back(std::stoull(s));
  return out;
}

Options parse(int argc, char** argv) {
  Options o;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string key = argv[i];
    const std::string value = argv[i + 1];
    if (key == "--scenes") {
      o.scenes = split(value);
    } else if (key == "--sensor") {
      o.sensor = value;
    } else if (key == "--tune-seeds") {
      o.tune_seeds = seeds_of(value);
    } else if (key == "--eval-seeds") {
      o.eval_seeds = seeds_of(value);
    } else if (key == "--frames") {
      o.frames = std::stoi(value);
    } else if (key == "--first-frame") {
      o.first_frame = std::stoi(value);
    } else if (key == "--frame-step") {
      o.frame_step = std::stoi(value);
    } else if (key == "--length-m") {
      o.length_m = std::stod(value);
    } else if (key == "--repeat") {
      o.repeat = std::max(1, std::stoi(value));
    } else if (key == "--peers") {
      o.peers = split(value);
    } else if (key == "--diagnose") {
      o.diagnose = value == "1";
    } else if (key == "--error-png") {
      o.error_png = value;
    } else if (key == "--peer-threshold-m") {
      o.peer_threshold_m = std::stod(value);
    } else if (key == "--pmf") {
      o.pmf_exact = value == "exact";
    } else if (key == "--pmf-cell-m") {
      o.pmf_cell_m = std::stod(value);
    } else if (key == "--pmf-max-window-m") {
      o.pmf_max_window_m = std::stod(value);
    } else if (key == "--pmf-slope") {
      o.pmf_slope = std::stod(value);
    } else if (key == "--pmf-initial-distance-m") {
      o.pmf_initial_distance_m = std::stod(value);
    } else if (key == "--pmf-max-distance-m") {
      o.pmf_max_distance_m = std::stod(value);
    } else {
      std::cerr << "bench_segment: unknown option " << key << "\n";
      std::exit(2);
    }
  }
  return o;
}

std::string profile_for_scene(const std::string& scene) {
  if (scene == "river") return "boat";
  if (scene == "indoor") return "handheld";
  return "road";
}

// Per-class confusion tallies.
struct Tally {
  std::array<std::array<std::size_t, kEvalClasses>, kEvalClasses> m{};  // [truth][predicted]
  void add(int truth, int predicted) {
    if (truth == kIgnored) return;
    ++m[static_cast<std::size_t>(truth)][static_cast<std::size_t>(predicted)];
  }
  Json json() const {
    Json j;
    const auto metrics = [&](std::vector<int> classes) {
      std::size_t tp = 0, truth = 0, predicted = 0;
      for (int t = 0; t < kEvalClasses; ++t) {
        for (int p = 0; p < kEvalClasses; ++p) {
          const bool in_t = std::find(classes.begin(), classes.end(), t) != classes.end();
          const bool in_p = std::find(classes.begin(), classes.end(), p) != classes.end();
          const std::size_t n = m[static_cast<std::size_t>(t)][static_cast<std::size_t>(p)];
          if (in_t) truth += n;
          if (in_p) predicted += n;
          if (in_t && in_p) tp += n;
        }
      }
      Json c;
      c["precision"] = predicted ? static_cast<double>(tp) / static_cast<double>(predicted) : 0.0;
      c["recall"] = truth ? static_cast<double>(tp) / static_cast<double>(truth) : 0.0;
      c["truth_points"] = truth;
      c["predicted_points"] = predicted;
      return c;
    };
    j["surface"] = metrics({kGround, kWater});
    Json confusion;  // truth class -> predicted class -> points
    for (int t = 0; t < kEvalClasses; ++t) {
      Json row;
      for (int p = 0; p < kEvalClasses; ++p)
        row[kEvalNames[static_cast<std::size_t>(p)]] =
            m[static_cast<std::size_t>(t)][static_cast<std::size_t>(p)];
      confusion[kEvalNames[static_cast<std::size_t>(t)]] = row;
    }
    j["confusion"] = confusion;
    for (int c = 0; c < kEvalClasses; ++c)
      j[kEvalNames[static_cast<std::size_t>(c)]] = metrics({c});
    return j;
  }
};

int eval_of(segment::Label label) {
  switch (label) {
    case segment::Label::kGround:
      return kGround;
    case segment::Label::kWater:
      return kWater;
    case segment::Label::kWall:
      return kWall;
    case segment::Label::kOverhead:
      return kOverhead;
    case segment::Label::kVegetation:
      return kVegetation;
    default:
      return kOther;
  }
}

int truth_of(sim::SimClass c, double height, bool over_navigable, double clearance) {
  using sim::SimClass;
  switch (c) {
    case SimClass::kGround:
    case SimClass::kRoad:
    case SimClass::kSidewalk:
    case SimClass::kFloor:
      return kGround;
    case SimClass::kWater:
      return kWater;
    case SimClass::kBuilding:
    case SimClass::kWall:
      return kWall;
    case SimClass::kUnlabelled:
      return kIgnored;
    default:
      break;
  }
  if (height >= clearance && over_navigable) return kOverhead;
  if (c == SimClass::kBridge) return kIgnored;
  if (c == SimClass::kVegetation || c == SimClass::kTrunk) return kVegetation;
  return kOther;
}

// The surface a height is measured from: on the river the water level
// everywhere (a boat's clearance is its air draft over the water, quays
// included: from the water the quays' own surface cannot be seen), else the
// scene's analytic ground under the point.
double surface_height(sim::Simulation& s, sim::SceneKind kind, double x, double y) {
  if (kind == sim::SceneKind::kRiver) return sim::route_layout(kind).water_z;
  return s.scene().ground().height(x, y);
}

// Heights above the true surface, each point at its own firing pose, and
// whether the point is over where the platform can go: the channel for a
// boat, anywhere for a car.
std::vector<double> truth_heights(sim::Simulation& s, sim::SceneKind kind, const sim::Scan& scan,
                                  std::vector<bool>& over_navigable) {
  const PointCloud& cloud = scan.cloud;
  std::vector<double> h(cloud.size());
  over_navigable.assign(cloud.size(), true);
  const double channel_half = s.scene().ground().config().channel_half;
  double last_time = -1.0;
  Eigen::Isometry3d pose = scan.pose;
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const double t = cloud.has_time() ? cloud.time[i] : 0.0;
    if (t != last_time) {
      pose = s.trajectory().at(scan.time + t);
      last_time = t;
    }
    const Eigen::Vector3d w = pose * cloud.xyz[i].cast<double>();
    h[i] = w.z() - surface_height(s, kind, w.x(), w.y());
    if (kind == sim::SceneKind::kRiver) over_navigable[i] = std::fabs(w.y()) < channel_half;
  }
  return h;
}

// The peer: one RANSAC plane, roughly horizontal.
std::vector<int> peer_labels(const PointCloud& cloud, const segment::SegmentProfile& profile,
                             double threshold) {
  pcl::PointCloud<pcl::PointXYZ>::Ptr pc(new pcl::PointCloud<pcl::PointXYZ>);
  pc->reserve(cloud.size());
  for (const auto& p : cloud.xyz) pc->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
  pcl::SACSegmentation<pcl::PointXYZ> sac;
  sac.setOptimizeCoefficients(true);
  sac.setModelType(pcl::SACMODEL_PERPENDICULAR_PLANE);
  sac.setAxis(Eigen::Vector3f::UnitZ());
  sac.setEpsAngle(10.0 * M_PI / 180.0);
  sac.setMethodType(pcl::SAC_RANSAC);
  sac.setDistanceThreshold(threshold);
  sac.setMaxIterations(200);
  sac.setInputCloud(pc);
  pcl::PointIndices inliers;
  pcl::ModelCoefficients coefficients;
  sac.segment(inliers, coefficients);
  std::vector<int> labels(cloud.size(), kOther);
  if (coefficients.values.size() < 4) return labels;
  Eigen::Vector4f plane(coefficients.values[0], coefficients.values[1], coefficients.values[2],
                        coefficients.values[3]);
  if (plane.z() < 0) plane = -plane;  // height above the plane is positive upwards
  const float norm = plane.head<3>().norm();
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const float h = (plane.head<3>().dot(cloud.xyz[i]) + plane.w()) / norm;
    if (h >= static_cast<float>(profile.clearance_m)) labels[i] = kOverhead;
  }
  const int surface = profile.water_surface ? kWater : kGround;
  for (const int i : inliers.indices) labels[static_cast<std::size_t>(i)] = surface;
  return labels;
}

// The second peer: PCL's progressive morphological filter. Its ground is the
// surface; overhead is measured from a least-squares plane through it.
std::vector<int> pmf_labels(const PointCloud& cloud, const segment::SegmentProfile& profile,
                            const Options& o) {
  pcl::PointCloud<pcl::PointXYZ>::Ptr pc(new pcl::PointCloud<pcl::PointXYZ>);
  pc->reserve(cloud.size());
  for (const auto& p : cloud.xyz) pc->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
  std::vector<int> ground;
  const auto run = [&](auto& pmf) {
    pmf.setInputCloud(pc);
    pmf.setCellSize(static_cast<float>(o.pmf_cell_m));
    pmf.setMaxWindowSize(static_cast<int>(std::lround(o.pmf_max_window_m / o.pmf_cell_m)));
    pmf.setSlope(static_cast<float>(o.pmf_slope));
    pmf.setInitialDistance(static_cast<float>(o.pmf_initial_distance_m));
    pmf.setMaxDistance(static_cast<float>(o.pmf_max_distance_m));
    pmf.extract(ground);
  };
  if (o.pmf_exact) {
    pcl::ProgressiveMorphologicalFilter<pcl::PointXYZ> pmf;
    run(pmf);
  } else {
    pcl::ApproximateProgressiveMorphologicalFilter<pcl::PointXYZ> pmf;
    run(pmf);
  }
  std::vector<int> labels(cloud.size(), kOther);
  // z = a + b x + c y through the ground points.
  Eigen::Matrix3d normal = Eigen::Matrix3d::Zero();
  Eigen::Vector3d rhs = Eigen::Vector3d::Zero();
  for (const int i : ground) {
    const Eigen::Vector3d p = cloud.xyz[static_cast<std::size_t>(i)].cast<double>();
    const Eigen::Vector3d j(1.0, p.x(), p.y());
    normal += j * j.transpose();
    rhs += j * p.z();
  }
  if (ground.size() >= 3) {
    const Eigen::Vector3d s = normal.ldlt().solve(rhs);
    for (std::size_t i = 0; i < cloud.size(); ++i) {
      const Eigen::Vector3d p = cloud.xyz[i].cast<double>();
      if (p.z() - (s.x() + s.y() * p.x() + s.z() * p.y()) >= profile.clearance_m)
        labels[i] = kOverhead;
    }
  }
  const int surface = profile.water_surface ? kWater : kGround;
  for (const int i : ground) labels[static_cast<std::size_t>(i)] = surface;
  return labels;
}

// Errors in colour over the correct points in grey: a missed wall red, a
// missed surface yellow, a missed overhead obstacle magenta, other misses
// cyan; 40 m either side of the sensor.
void write_error_png(const std::string& path, const PointCloud& cloud,
                     const std::vector<int>& truth, const std::vector<int>& predicted) {
  constexpr int kSize = 1000;
  constexpr double kHalf = 40.0;
  waymark::RgbImage image(kSize, kSize, 10, 10, 16);
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const int col = static_cast<int>(
        std::floor((kHalf - static_cast<double>(cloud.xyz[i].y())) * kSize / (2 * kHalf)));
    const int row = static_cast<int>(
        std::floor((kHalf - static_cast<double>(cloud.xyz[i].x())) * kSize / (2 * kHalf)));
    if (!image.contains(col, row) || truth[i] == kIgnored) continue;
    std::array<std::uint8_t, 3> c{90, 90, 90};
    if (truth[i] != predicted[i]) {
      if (truth[i] == kWall)
        c = {255, 40, 40};
      else if (truth[i] == kGround || truth[i] == kWater)
        c = {255, 230, 0};
      else if (truth[i] == kOverhead)
        c = {255, 0, 255};
      else
        c = {0, 220, 255};
    }
    image.set(col, row, c[0], c[1], c[2]);
  }
  waymark::write_png(path, image);
}

// Where the errors of one class lie: by horizontal range from the sensor,
// truth points, hits, what the misses became, what the false positives
// were, and the segmenter's height error (its surface against the truth).
struct RangeDiagnosis {
  static constexpr std::array<double, 6> kEdges{10, 20, 40, 60, 80, 100};
  struct Band {
    std::size_t truth = 0, hit = 0;
    std::array<std::size_t, kEvalClasses> missed_as{}, false_from{};
    double height_error_sum = 0.0;
    std::size_t height_error_n = 0;
    std::size_t missed_below_clearance =
        0;  // misses the segmenter's height put under the clearance
  };
  std::array<Band, kEdges.size() + 1> bands{};
  static std::size_t band_of(double rho) {
    std::size_t b = 0;
    while (b < kEdges.size() && rho >= kEdges[b]) ++b;
    return b;
  }
  void add(int cls, int truth, int predicted, double rho, double height_error,
           bool below_clearance) {
    if (truth == kIgnored || (truth != cls && predicted != cls)) return;
    Band& band = bands[band_of(rho)];
    if (truth == cls) {
      ++band.truth;
      if (predicted == cls)
        ++band.hit;
      else
        ++band.missed_as[static_cast<std::size_t>(predicted)];
      if (predicted != cls && below_clearance) ++band.missed_below_clearance;
      band.height_error_sum += height_error;
      ++band.height_error_n;
    } else {
      ++band.false_from[static_cast<std::size_t>(truth)];
    }
  }
  Json json() const {
    Json out = Json::array();
    for (std::size_t b = 0; b < bands.size(); ++b) {
      const Band& band = bands[b];
      Json j;
      j["rho_from_m"] = b == 0 ? 0.0 : kEdges[b - 1];
      j["truth"] = band.truth;
      j["hit"] = band.hit;
      Json missed, false_from;
      for (int c = 0; c < kEvalClasses; ++c) {
        if (band.missed_as[static_cast<std::size_t>(c)])
          missed[kEvalNames[static_cast<std::size_t>(c)]] =
              band.missed_as[static_cast<std::size_t>(c)];
        if (band.false_from[static_cast<std::size_t>(c)])
          false_from[kEvalNames[static_cast<std::size_t>(c)]] =
              band.false_from[static_cast<std::size_t>(c)];
      }
      j["missed_as"] = missed;
      j["missed_below_clearance"] = band.missed_below_clearance;
      j["false_positives_from"] = false_from;
      j["mean_height_error_m"] =
          band.height_error_n ? band.height_error_sum / static_cast<double>(band.height_error_n)
                              : 0.0;
      out.push_back(j);
    }
    return out;
  }
};

struct SetResult {
  RangeDiagnosis overhead_by_range, wall_by_range, surface_by_range;
  Tally ours, peer, pmf;
  std::vector<double> ms, peer_ms, pmf_ms;
  std::size_t frames = 0, points = 0;
  std::array<std::size_t, segment::kLabelCount> label_counts{};
  // FNV-1a over every frame's labels (and, apart, its heights above the
  // surface), in order: two runs of the same seeds labelled alike print the
  // same digest (a speed change must leave it alone).
  std::uint64_t label_digest = kFnvOffset, height_digest = kFnvOffset;
  static constexpr std::uint64_t kFnvOffset = 14695981039346656037ull;
  static void mix(std::uint64_t& digest, const void* bytes, std::size_t size) {
    const auto* b = static_cast<const unsigned char*>(bytes);
    for (std::size_t k = 0; k < size; ++k) digest = (digest ^ b[k]) * 1099511628211ull;
  }
};

void run_frame(sim::Simulation& s, sim::SceneKind kind, std::size_t frame,
               segment::Segmenter& segmenter, const Options& o, const std::string& error_png,
               SetResult& out) {
  const sim::Scan scan = s.frame(frame);
  const PointCloud& cloud = scan.cloud;
  std::vector<bool> over_navigable;
  const std::vector<double> heights = truth_heights(s, kind, scan, over_navigable);
  double least = std::numeric_limits<double>::infinity();
  for (int k = 0; k < o.repeat; ++k) {
    const double start = thread_cpu_ms();
    segmenter.segment(cloud);
    least = std::min(least, thread_cpu_ms() - start);
  }
  const segment::SegmentResult& result = segmenter.segment(cloud);
  const double cpu1 = thread_cpu_ms();
  const auto runs = [&](const char* name) {
    return std::find(o.peers.begin(), o.peers.end(), name) != o.peers.end();
  };
  const std::vector<int> peer = runs("ransac")
                                    ? peer_labels(cloud, segmenter.profile(), o.peer_threshold_m)
                                    : std::vector<int>(cloud.size(), kOther);
  const double cpu2 = thread_cpu_ms();
  const std::vector<int> pmf = runs("pmf") ? pmf_labels(cloud, segmenter.profile(), o)
                                           : std::vector<int>(cloud.size(), kOther);
  const double cpu3 = thread_cpu_ms();
  out.ms.push_back(least);
  out.peer_ms.push_back(cpu2 - cpu1);
  out.pmf_ms.push_back(cpu3 - cpu2);
  ++out.frames;
  out.points += cloud.size();
  const double clearance = segmenter.profile().clearance_m;
  std::vector<int> truth(cloud.size()), predicted(cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    truth[i] = truth_of(static_cast<sim::SimClass>(cloud.label[i]), heights[i], over_navigable[i],
                        clearance);
    predicted[i] = eval_of(result.labels[i]);
    out.ours.add(truth[i], predicted[i]);
    out.peer.add(truth[i], peer[i]);
    out.pmf.add(truth[i], pmf[i]);
    if (o.diagnose) {
      const Eigen::Vector3f& p = cloud.xyz[i];
      const double rho = std::hypot(static_cast<double>(p.x()), static_cast<double>(p.y()));
      const double height_error = static_cast<double>(result.height_above_surface[i]) - heights[i];
      const bool low = result.height_above_surface[i] < static_cast<float>(clearance);
      out.overhead_by_range.add(kOverhead, truth[i], predicted[i], rho, height_error, low);
      out.wall_by_range.add(kWall, truth[i], predicted[i], rho, height_error, low);
      const auto surface = [](int c) { return c == kWater ? kGround : c; };
      out.surface_by_range.add(kGround, surface(truth[i]), surface(predicted[i]), rho, height_error,
                               low);
    }
  }
  if (!error_png.empty()) write_error_png(error_png, cloud, truth, predicted);
  for (int l = 0; l < segment::kLabelCount; ++l) out.label_counts[l] += result.counts[l];
  SetResult::mix(out.label_digest, result.labels.data(),
                 result.labels.size() * sizeof(segment::Label));
  SetResult::mix(out.height_digest, result.height_above_surface.data(),
                 result.height_above_surface.size() * sizeof(float));
}

Json timing(const std::vector<double>& ms) {
  Json j;
  j["median"] = waymark::bench::median(ms);
  j["p90"] = waymark::bench::percentile(ms, 0.9);
  j["max"] = waymark::bench::max_of(ms);
  return j;
}

Json run_set(const std::string& scene, const std::vector<std::uint64_t>& seeds, const Options& o,
             const segment::SegmentProfile& profile, bool tuning) {
  SetResult r;
  segment::Segmenter segmenter(profile);
  const sim::SceneKind kind = sim::parse_scene_kind(scene);
  for (const std::uint64_t seed : seeds) {
    sim::SimConfig config;
    config.scene = scene;
    config.sensor = o.sensor;
    config.trajectory = "loop";
    config.length_m = o.length_m;
    config.seed = seed;
    config.threads = 1;
    sim::Simulation s(config);
    for (int k = 0; k < o.frames; ++k) {
      const auto frame = static_cast<std::size_t>(o.first_frame + k * o.frame_step);
      if (frame >= s.frame_count()) break;
      const bool picture = tuning && !o.error_png.empty() && r.frames == 0;
      run_frame(s, kind, frame, segmenter, o, picture ? o.error_png + scene + ".png" : "", r);
    }
  }
  Json j;
  Json seed_list = Json::array();
  for (const auto seed : seeds) seed_list.push_back(seed);
  j["seeds"] = seed_list;
  j["frames"] = r.frames;
  j["points_per_frame"] = r.frames ? r.points / r.frames : 0;
  j["ours"] = r.ours.json();
  j["peer"] = r.peer.json();
  j["peer_pmf"] = r.pmf.json();
  j["ms_cpu"] = timing(r.ms);
  j["peer_ms_cpu"] = timing(r.peer_ms);
  j["peer_pmf_ms_cpu"] = timing(r.pmf_ms);
  Json counts;
  for (int l = 0; l < segment::kLabelCount; ++l) {
    counts[std::string(segment::label_name(static_cast<segment::Label>(l)))] = r.label_counts[l];
  }
  j["label_counts"] = counts;
  const auto hex = [](std::uint64_t v) {
    std::ostringstream text;
    text << std::hex << v;
    return text.str();
  };
  j["labels_digest"] = hex(r.label_digest);
  j["heights_digest"] = hex(r.height_digest);
  if (o.diagnose) {
    Json d;
    d["overhead"] = r.overhead_by_range.json();
    d["wall"] = r.wall_by_range.json();
    d["surface"] = r.surface_by_range.json();
    j["by_range"] = d;
  }
  return j;
}

Json profile_json(const segment::SegmentProfile& p) {
  Json j;
  j["name"] = p.name;
  j["sensor_height_m"] = p.sensor_height_m;
  j["clearance_m"] = p.clearance_m;
  j["water_surface"] = p.water_surface;
  j["range_sigma_m"] = p.range_sigma_m;
  j["max_terrain_slope"] = p.max_terrain_slope;
  j["max_step_m"] = p.max_step_m;
  j["step_flat_run_m"] = p.step_flat_run_m;
  j["wall_min_height_m"] = p.wall_min_height_m;
  j["wall_min_length_m"] = p.wall_min_length_m;
  j["wall_buffer_m"] = p.wall_buffer_m;
  j["min_range_m"] = p.min_range_m;
  j["noise_depth_m"] = p.noise_depth_m;
  return j;
}

}  // namespace

int main(int argc, char** argv) {
  const Options o = parse(argc, argv);
  Json out;
  out["bench"] = "segment";
  out["invocation"] = waymark::bench::invocation<Json>(argc, argv);
  Json settings;
  settings["sensor"] = o.sensor;
  settings["trajectory"] = "loop";
  settings["length_m"] = o.length_m;
  settings["frames_per_seed"] = o.frames;
  settings["frame_step"] = o.frame_step;
  settings["first_frame"] = o.first_frame;
  settings["peer"] = "pcl::SACSegmentation perpendicular plane (z, 10 deg), RANSAC, 200 iterations";
  settings["peer_threshold_m"] = o.peer_threshold_m;
  Json peers = Json::array();
  for (const auto& p : o.peers) peers.push_back(p);
  settings["peers_run"] = peers;
  settings["peer_pmf"] =
      o.pmf_exact ? "pcl::ProgressiveMorphologicalFilter, exponential windows"
                  : "pcl::ApproximateProgressiveMorphologicalFilter, exponential windows";
  settings["pmf_cell_m"] = o.pmf_cell_m;
  settings["pmf_max_window_m"] = o.pmf_max_window_m;
  settings["pmf_slope"] = o.pmf_slope;
  settings["pmf_initial_distance_m"] = o.pmf_initial_distance_m;
  settings["pmf_max_distance_m"] = o.pmf_max_distance_m;
  settings["timing"] = "thread CPU time, one thread, per scan: the least of `repeat` runs";
  settings["repeat"] = o.repeat;
  out["settings"] = settings;
  out["load_before"] = waymark::bench::load_average();
  Json scenes = Json::array();
  for (const std::string& scene : o.scenes) {
    const auto profile = segment::profile_by_name(profile_for_scene(scene));
    Json j;
    j["scene"] = scene;
    j["profile"] = profile_json(*profile);
    j["tune"] = run_set(scene, o.tune_seeds, o, *profile, true);
    j["eval"] = run_set(scene, o.eval_seeds, o, *profile, false);
    scenes.push_back(j);
  }
  out["scenes"] = scenes;
  out["load_after"] = waymark::bench::load_average();
  std::cout << out.dump(2) << std::endl;
  return 0;
}
