#include "eval/cloud_distance.hpp"

#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>

#include "common/error.hpp"
#include "common/png.hpp"
#include "registration/register.hpp"

namespace waymark::eval {

namespace {

double quantile(const std::vector<float>& sorted, double q) {
  if (sorted.empty()) return 0.0;
  const double pos = q * static_cast<double>(sorted.size() - 1);
  const auto lo = static_cast<std::size_t>(std::floor(pos));
  const std::size_t hi = std::min(sorted.size() - 1, lo + 1);
  const double f = pos - static_cast<double>(lo);
  return static_cast<double>(sorted[lo]) * (1.0 - f) + static_cast<double>(sorted[hi]) * f;
}

}  // namespace

CloudDistanceResult cloud_distance(const PointCloud& reference, const PointCloud& cloud,
                                   const CloudDistanceOptions& options) {
  const auto start = std::chrono::steady_clock::now();
  if (reference.empty()) throw InputError("reference", "no points to compare against");
  if (cloud.empty()) throw InputError("cloud", "no points to compare");
  if (!(options.max_distance_m > 0.0))
    throw InputError("--max-distance", "must be a positive number of metres");
  if (options.histogram_bins < 1) throw InputError("histogram", "needs at least one bin");
  CloudDistanceResult out;
  if (options.align) {
    registration::RegisterOptions reg;
    reg.method = registration::Method::kAuto;
    reg.initial = Eigen::Matrix4d::Identity();
    reg.voxel_m = options.voxel_m;
    const registration::RegisterResult r = registration::register_clouds(cloud, reference, reg);
    out.aligned = true;
    out.align_converged = r.converged;
    out.align_method = r.method;
    out.align_reason = r.reason;
    out.align_fitness = r.fitness;
    out.transform = r.transform;
  }
  // Everything relative to the reference's origin, in float (as clouds are).
  pcl::PointCloud<pcl::PointXYZ>::Ptr target(new pcl::PointCloud<pcl::PointXYZ>);
  target->reserve(reference.size());
  for (const auto& p : reference.xyz) target->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  tree.setInputCloud(target);
  Eigen::Isometry3d t(out.transform);
  std::vector<int> index(1);
  std::vector<float> squared(1);
  out.distances.reserve(cloud.size());
  double sum = 0.0, square = 0.0;
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const Eigen::Vector3d q = t * cloud.position(i) - reference.origin;
    const pcl::PointXYZ query(static_cast<float>(q.x()), static_cast<float>(q.y()),
                              static_cast<float>(q.z()));
    if (tree.nearestKSearch(query, 1, index, squared) < 1) continue;
    const double d = std::sqrt(static_cast<double>(squared[0]));
    if (d > options.max_distance_m) {
      ++out.outside;
      continue;
    }
    out.distances.push_back(static_cast<float>(d));
    sum += d;
    square += d * d;
  }
  out.points = out.distances.size();
  if (out.points > 0) {
    const double n = static_cast<double>(out.points);
    out.mean_m = sum / n;
    out.std_m = std::sqrt(std::max(0.0, square / n - out.mean_m * out.mean_m));
    std::vector<float> sorted = out.distances;
    std::sort(sorted.begin(), sorted.end());
    out.median_m = quantile(sorted, 0.5);
    out.p95_m = quantile(sorted, 0.95);
    out.q1_m = quantile(sorted, 0.25);
    out.q3_m = quantile(sorted, 0.75);
    out.max_m = sorted.back();
  }
  // Bins from 0 to max_distance (when finite) or the maximum.
  const double top =
      std::isfinite(options.max_distance_m) ? options.max_distance_m : std::max(out.max_m, 1e-6);
  const int bins = options.histogram_bins;
  out.histogram_edges.resize(static_cast<std::size_t>(bins + 1));
  for (int b = 0; b <= bins; ++b) out.histogram_edges[static_cast<std::size_t>(b)] = top * b / bins;
  out.histogram_counts.assign(static_cast<std::size_t>(bins), 0);
  for (float d : out.distances) {
    const int b = std::min(bins - 1, static_cast<int>(static_cast<double>(d) / top * bins));
    ++out.histogram_counts[static_cast<std::size_t>(std::max(0, b))];
  }
  out.ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  return out;
}

void write_distance_plot(const CloudDistanceResult& r, const std::string& png_path) {
  constexpr int kW = 800, kH = 400, kMargin = 30, kSplit = 560;
  RgbImage img(kW, kH, 255, 255, 255);
  const auto fill = [&](int x0, int y0, int x1, int y1, std::uint8_t cr, std::uint8_t cg,
                        std::uint8_t cb) {
    for (int y = std::max(0, std::min(y0, y1)); y <= std::min(kH - 1, std::max(y0, y1)); ++y)
      for (int x = std::max(0, std::min(x0, x1)); x <= std::min(kW - 1, std::max(x0, x1)); ++x)
        img.set(x, y, cr, cg, cb);
  };
  const int base = kH - kMargin, top = kMargin;
  // Axes.
  fill(kMargin, top, kMargin, base, 0, 0, 0);
  fill(kMargin, base, kSplit - kMargin, base, 0, 0, 0);
  // Histogram: distance along x, count up.
  std::size_t peak = 1;
  for (auto c : r.histogram_counts) peak = std::max(peak, c);
  const int bins = static_cast<int>(r.histogram_counts.size());
  const int width = kSplit - 2 * kMargin;
  for (int b = 0; b < bins; ++b) {
    const int x0 = kMargin + 1 + b * width / std::max(1, bins);
    const int x1 = kMargin + (b + 1) * width / std::max(1, bins) - 1;
    const int h =
        static_cast<int>(static_cast<double>(r.histogram_counts[static_cast<std::size_t>(b)]) /
                         static_cast<double>(peak) * (base - top));
    if (h > 0) fill(x0, base - 1, x1, base - h, 70, 110, 190);
  }
  // Box plot on the right: distance up, on the histogram's scale.
  const double range =
      r.histogram_edges.empty() ? std::max(r.max_m, 1e-6) : r.histogram_edges.back();
  const auto y_of = [&](double d) {
    return base - static_cast<int>(std::min(d, range) / range * (base - top));
  };
  const int cx = (kSplit + kW) / 2, half = 50;
  fill(kSplit, top, kSplit, base, 0, 0, 0);
  fill(cx, y_of(r.q3_m), cx, y_of(r.p95_m), 0, 0, 0);  // upper whisker
  fill(cx, y_of(0.0), cx, y_of(r.q1_m), 0, 0, 0);      // lower whisker
  fill(cx - half / 2, y_of(r.p95_m), cx + half / 2, y_of(r.p95_m), 0, 0, 0);
  fill(cx - half, y_of(r.q3_m), cx + half, y_of(r.q1_m), 200, 215, 240);  // box
  fill(cx - half, y_of(r.q3_m), cx + half, y_of(r.q3_m), 0, 0, 0);
  fill(cx - half, y_of(r.q1_m), cx + half, y_of(r.q1_m), 0, 0, 0);
  fill(cx - half, y_of(r.q3_m), cx - half, y_of(r.q1_m), 0, 0, 0);
  fill(cx + half, y_of(r.q3_m), cx + half, y_of(r.q1_m), 0, 0, 0);
  fill(cx - half, y_of(r.median_m) - 1, cx + half, y_of(r.median_m) + 1, 200, 40, 40);  // median
  fill(cx - 3, y_of(r.max_m) - 3, cx + 3, y_of(r.max_m) + 3, 40, 40, 40);               // max
  write_png(png_path, img);
}

}  // namespace waymark::eval
