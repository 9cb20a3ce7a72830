#pragma once
// Cloud-to-cloud absolute distance (`waymark compare`): for every point of
// CLOUD the distance to its nearest REFERENCE point, optionally after a
// rigid alignment of CLOUD onto REFERENCE with the registration of
// core/registration (auto from the identity: point-to-plane ICP, the global
// chain when that is refused). Statistics, a histogram and a PNG plot.
#include <Eigen/Core>
#include <limits>
#include <string>
#include <vector>

#include "cloud/point_cloud.hpp"

namespace waymark::eval {

struct CloudDistanceOptions {
  bool align = false;
  // Points of CLOUD farther than this from REFERENCE are left out of the
  // statistics and counted in `outside` (infinite: every point counts).
  double max_distance_m = std::numeric_limits<double>::infinity();
  int histogram_bins = 20;
  double voxel_m = 0.0;  // registration working voxel (0: from the clouds)
};

struct CloudDistanceResult {
  std::size_t points = 0;   // points measured
  std::size_t outside = 0;  // farther than max_distance_m
  double mean_m = 0.0, std_m = 0.0, median_m = 0.0, p95_m = 0.0, max_m = 0.0;
  double q1_m = 0.0, q3_m = 0.0;        // quartiles (box plot)
  std::vector<double> histogram_edges;  // bins + 1 edges, metres
  std::vector<std::size_t> histogram_counts;
  bool aligned = false;
  Eigen::Matrix4d transform = Eigen::Matrix4d::Identity();  // T_reference_cloud applied
  bool align_converged = false;
  std::string align_method;
  std::string align_reason;
  double align_fitness = 0.0;
  std::vector<float> distances;  // per measured point, CLOUD order (outside points left out)
  double ms = 0.0;
};

// Throws InputError naming the cloud when either is empty or max_distance_m
// / histogram_bins are not positive.
CloudDistanceResult cloud_distance(const PointCloud& reference, const PointCloud& cloud,
                                   const CloudDistanceOptions& options = {});

// A PNG: the histogram (left, bars) and a box plot (right: whiskers at the
// minimum and p95, box q1-q3, median line, max as a dot), on one distance
// axis. Throws InputError naming the path when it cannot be written.
void write_distance_plot(const CloudDistanceResult& result, const std::string& png_path);

}  // namespace waymark::eval
