#include "trials/aerial_trials.hpp"

#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_types.h>

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <algorithm>
#include <array>
#include <cmath>
#include <random>

#include "cloud/io.hpp"
#include "common/error.hpp"
#include "common/point_fit.hpp"
#include "sim/simulator.hpp"
#include "sim/uav.hpp"

namespace waymark::aerial {

double linear_unit_m(const CloudMeta& meta, double fallback) {
  // The projected CRS's own UNIT is the last one in its WKT.
  const std::size_t at = meta.crs_wkt.rfind("UNIT[");
  if (at != std::string::npos) {
    const std::size_t comma = meta.crs_wkt.find(',', at);
    if (comma != std::string::npos) {
      const double unit = std::atof(meta.crs_wkt.c_str() + comma + 1);
      if (unit > 0.0 && unit < 1e4) return unit;
    }
  }
  const std::string& keys = meta.crs_geokeys;
  const std::size_t key = keys.find("ProjLinearUnitsGeoKey=");
  if (key != std::string::npos) {
    const int code = std::atoi(keys.c_str() + key + 22);
    if (code == 9001) return 1.0;
    if (code == 9002) return 0.3048;
    if (code == 9003) return kUsSurveyFootM;
  }
  return fallback;
}

PointCloud load_airborne_metres(const std::string& path, double* unit_m) {
  const PointCloud raw = io::read_cloud(path).cloud;
  const double unit = linear_unit_m(raw.meta, kUsSurveyFootM);
  if (unit_m) *unit_m = unit;
  PointCloud out;
  out.origin = raw.origin * unit;
  out.xyz.reserve(raw.size());
  for (const auto& p : raw.xyz) out.xyz.push_back(p * static_cast<float>(unit));
  out.meta.source_format = raw.meta.source_format;
  return out;
}

namespace {

class Random {
 public:
  explicit Random(std::uint64_t seed) : rng_(seed * 0x9E3779B97F4A7C15ull + 12345) {}
  double uniform() { return static_cast<double>(rng_() >> 11) * 0x1.0p-53; }
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  int integer(int lo, int hi) {
    return lo + static_cast<int>(rng_() % static_cast<std::uint64_t>(hi - lo + 1));
  }
  double normal() {
    const double u1 = 1.0 - uniform(), u2 = uniform();
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
  }

 private:
  std::mt19937_64 rng_;
};

struct Window {
  Eigen::Vector2d lo, hi;
  bool contains(const Eigen::Vector3d& p) const {
    return p.x() >= lo.x() && p.y() >= lo.y() && p.x() < hi.x() && p.y() < hi.y();
  }
};

// Two equal windows filling the extent, overlapping by `overlap` of their
// area, split between the axes at random; the target's corner is random.
void make_windows(const Eigen::Vector2d& lo, const Eigen::Vector2d& hi, double overlap, Random& rnd,
                  Window& target, Window& source) {
  const double share = rnd.uniform();
  const double ox = std::pow(overlap, share), oy = std::pow(overlap, 1.0 - share);
  const Eigen::Vector2d size = hi - lo;
  const Eigen::Vector2d w(size.x() / (2.0 - ox), size.y() / (2.0 - oy));
  const Eigen::Vector2d shift((1.0 - ox) * w.x(), (1.0 - oy) * w.y());
  const bool flip_x = rnd.uniform() < 0.5, flip_y = rnd.uniform() < 0.5;
  const Eigen::Vector2d t_lo(lo.x() + (flip_x ? shift.x() : 0.0),
                             lo.y() + (flip_y ? shift.y() : 0.0));
  const Eigen::Vector2d s_lo(lo.x() + (flip_x ? 0.0 : shift.x()),
                             lo.y() + (flip_y ? 0.0 : shift.y()));
  target = {t_lo, t_lo + w};
  source = {s_lo, s_lo + w};
}

// Points whose neighbourhood is a vertical plane.
std::vector<bool> wall_points(const std::vector<Eigen::Vector3d>& points, double max_normal_z) {
  std::vector<bool> wall(points.size(), false);
  if (points.size() < 10) return wall;
  pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
  const Eigen::Vector3d centre = points.front();
  for (const auto& p : points) {
    const Eigen::Vector3f q = (p - centre).cast<float>();
    cloud->push_back(pcl::PointXYZ(q.x(), q.y(), q.z()));
  }
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  tree.setInputCloud(cloud);
  std::vector<int> index;
  std::vector<float> dist;
  for (std::size_t i = 0; i < points.size(); ++i) {
    if (tree.nearestKSearch(static_cast<int>(i), 10, index, dist) < 6) continue;
    const PrincipalAxes<double> axes =
        principal_axes(neighbour_covariance(points, index.data(), static_cast<int>(index.size())));
    const bool planar = axes.values(0) < 0.1 * axes.values.sum();
    wall[i] = planar && std::abs(axes.normal().z()) < max_normal_z;
  }
  return wall;
}

// A smooth random field in [0, 1]: a few plane waves of 30-150 m wavelength.
class KeepField {
 public:
  KeepField(Random& rnd) {
    for (auto& w : waves_) {
      const double angle = rnd.uniform(0.0, 2.0 * M_PI);
      const double wavelength = rnd.uniform(30.0, 150.0);
      w.k = Eigen::Vector2d(std::cos(angle), std::sin(angle)) * (2.0 * M_PI / wavelength);
      w.phase = rnd.uniform(0.0, 2.0 * M_PI);
    }
  }
  double at(const Eigen::Vector2d& xy) const {
    double sum = 0.0;
    for (const auto& w : waves_) sum += std::sin(w.k.dot(xy) + w.phase);
    return 0.5 + 0.5 * sum / static_cast<double>(waves_.size()) * 1.6;
  }

 private:
  struct Wave {
    Eigen::Vector2d k;
    double phase = 0.0;
  };
  std::array<Wave, 3> waves_;
};

struct Building {
  Eigen::Vector2d centre;
  Eigen::Vector2d half;  // half sides, along its own axes
  double cos_yaw = 1.0, sin_yaw = 0.0;
  double height = 10.0;  // eaves above ground
  double ridge = 0.0;    // gable rise (0: flat roof)
};

struct Tree {
  Eigen::Vector2d centre;
  double radius = 4.0, height = 10.0;
};

class SyntheticScene {
 public:
  SyntheticScene(Random& rnd, const SyntheticSceneOptions& o) : o_(o) {
    for (auto& h : hills_) {
      h.k = Eigen::Vector2d(rnd.uniform(-1.0, 1.0), rnd.uniform(-1.0, 1.0)) * (2.0 * M_PI / 120.0);
      h.phase = rnd.uniform(0.0, 2.0 * M_PI);
    }
    slope_dir_ = rnd.uniform(0.0, 2.0 * M_PI);
    for (int b = 0; b < o.buildings; ++b) {
      Building x;
      x.centre = Eigen::Vector2d(rnd.uniform(0.0, o.width), rnd.uniform(0.0, o.depth));
      x.half = Eigen::Vector2d(rnd.uniform(4.0, 16.0), rnd.uniform(4.0, 12.0));
      const double yaw = rnd.uniform(0.0, M_PI);
      x.cos_yaw = std::cos(yaw);
      x.sin_yaw = std::sin(yaw);
      x.height = rnd.uniform(4.0, 18.0);
      x.ridge = rnd.uniform() < 0.5 ? rnd.uniform(1.5, 4.0) : 0.0;
      buildings_.push_back(x);
    }
    for (int t = 0; t < o.trees; ++t)
      trees_.push_back({Eigen::Vector2d(rnd.uniform(0.0, o.width), rnd.uniform(0.0, o.depth)),
                        rnd.uniform(2.5, 6.0), rnd.uniform(5.0, 15.0)});
    // Buckets of objects per grid cell, so a sample only tests its neighbours.
    columns_ = static_cast<int>(o.width / kBucket) + 1;
    rows_ = static_cast<int>(o.depth / kBucket) + 1;
    buckets_.resize(static_cast<std::size_t>(columns_) * static_cast<std::size_t>(rows_));
    for (std::size_t b = 0; b < buildings_.size(); ++b)
      add(buildings_[b].centre, buildings_[b].half.norm(), static_cast<int>(b));
    for (std::size_t t = 0; t < trees_.size(); ++t)
      add(trees_[t].centre, trees_[t].radius, -1 - static_cast<int>(t));
  }

  double ground(const Eigen::Vector2d& p) const {
    double z = o_.slope * (std::cos(slope_dir_) * p.x() + std::sin(slope_dir_) * p.y());
    for (const auto& h : hills_) z += 0.5 * o_.hills_m * std::sin(h.k.dot(p) + h.phase);
    return z;
  }

  // Top surface at p.
  double top(const Eigen::Vector2d& p) const {
    const double g = ground(p);
    double z = g;
    const int cx = std::clamp(static_cast<int>(p.x() / kBucket), 0, columns_ - 1);
    const int cy = std::clamp(static_cast<int>(p.y() / kBucket), 0, rows_ - 1);
    for (const int id : buckets_[static_cast<std::size_t>(cy) * columns_ + cx]) {
      if (id < 0) {
        const Tree& t = trees_[static_cast<std::size_t>(-1 - id)];
        const double r2 = (p - t.centre).squaredNorm();
        if (r2 > t.radius * t.radius) continue;
        z = std::max(z, g + t.height * std::sqrt(1.0 - r2 / (t.radius * t.radius)));
        continue;
      }
      const Building& b = buildings_[static_cast<std::size_t>(id)];
      const Eigen::Vector2d d = p - b.centre;
      const double u = b.cos_yaw * d.x() + b.sin_yaw * d.y();
      const double v = -b.sin_yaw * d.x() + b.cos_yaw * d.y();
      if (std::abs(u) > b.half.x() || std::abs(v) > b.half.y()) continue;
      // Gable along the long (u) axis: the roof rises towards v = 0.
      const double roof = b.height + b.ridge * (1.0 - std::abs(v) / b.half.y());
      z = std::max(z, ground(b.centre) + roof);
    }
    return z;
  }

 private:
  static constexpr double kBucket = 20.0;

  void add(const Eigen::Vector2d& centre, double radius, int id) {
    const int x0 = std::max(0, static_cast<int>((centre.x() - radius) / kBucket));
    const int x1 = std::min(columns_ - 1, static_cast<int>((centre.x() + radius) / kBucket));
    const int y0 = std::max(0, static_cast<int>((centre.y() - radius) / kBucket));
    const int y1 = std::min(rows_ - 1, static_cast<int>((centre.y() + radius) / kBucket));
    for (int y = y0; y <= y1; ++y)
      for (int x = x0; x <= x1; ++x)
        buckets_[static_cast<std::size_t>(y) * columns_ + x].push_back(id);
  }

  struct Wave {
    Eigen::Vector2d k;
    double phase = 0.0;
  };
  SyntheticSceneOptions o_;
  std::array<Wave, 3> hills_;
  double slope_dir_ = 0.0;
  std::vector<Building> buildings_;
  std::vector<Tree> trees_;
  int columns_ = 1, rows_ = 1;
  std::vector<std::vector<int>> buckets_;
};

Eigen::Matrix3d random_rotation(Random& rnd, double max_tilt_rad) {
  const double yaw = rnd.uniform(0.0, 2.0 * M_PI);
  const double roll = rnd.uniform(-max_tilt_rad, max_tilt_rad);
  const double pitch = rnd.uniform(-max_tilt_rad, max_tilt_rad);
  return (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
          Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

Eigen::Vector3d random_translation(Random& rnd, double max_norm) {
  Eigen::Vector3d d(rnd.normal(), rnd.normal(), rnd.normal());
  if (d.norm() < 1e-9) d = Eigen::Vector3d::UnitX();
  return d.normalized() * max_norm * std::cbrt(rnd.uniform());
}

}  // namespace

Trial make_trial(const PointCloud& cloud, std::uint64_t seed, const TrialOptions& options) {
  if (cloud.size() < 100)
    throw InputError("trial", "the cloud has " + std::to_string(cloud.size()) + " points");
  Random rnd(seed);
  Trial trial;

  Eigen::Vector2d lo(1e300, 1e300), hi(-1e300, -1e300);
  std::vector<Eigen::Vector3d> all(cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    all[i] = cloud.position(i);
    lo = lo.cwiseMin(all[i].head<2>());
    hi = hi.cwiseMax(all[i].head<2>());
  }
  trial.overlap = rnd.uniform(options.overlap_min, options.overlap_max);
  Window target_window, source_window;
  make_windows(lo, hi, trial.overlap, rnd, target_window, source_window);

  // The random halves: target from one, source candidates from the other.
  trial.target.origin = cloud.origin;
  std::vector<Eigen::Vector3d> candidates;
  for (const auto& p : all) {
    if (rnd.uniform() < 0.5) {
      if (target_window.contains(p)) trial.target.xyz.push_back((p - cloud.origin).cast<float>());
    } else if (source_window.contains(p)) {
      candidates.push_back(p);
    }
  }

  const std::vector<bool> wall = wall_points(candidates, options.wall_normal_z);
  trial.holes = rnd.integer(options.holes_min, options.holes_max);
  const Eigen::Vector2d wsize = source_window.hi - source_window.lo;
  std::vector<std::pair<Eigen::Vector2d, double>> holes;
  for (int h = 0; h < trial.holes; ++h) {
    const Eigen::Vector2d c(rnd.uniform(source_window.lo.x(), source_window.hi.x()),
                            rnd.uniform(source_window.lo.y(), source_window.hi.y()));
    holes.emplace_back(
        c, wsize.minCoeff() * rnd.uniform(options.hole_radius_min, options.hole_radius_max));
  }
  const KeepField field(rnd);
  trial.noise_m = rnd.uniform(options.noise_min_m, options.noise_max_m);

  const double scale =
      std::exp(rnd.uniform(std::log(options.scale_min), std::log(options.scale_max)));
  const Eigen::Matrix3d rotation = random_rotation(rnd, options.max_tilt_deg * M_PI / 180.0);
  const Eigen::Vector3d translation = random_translation(rnd, options.max_translation_m);
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  centre.head<2>() = 0.5 * (source_window.lo + source_window.hi);
  for (const auto& p : candidates) centre.z() += p.z();
  if (!candidates.empty()) centre.z() /= static_cast<double>(candidates.size());

  // p_source = scale * rotation * (p - centre) + translation.
  trial.source.origin = translation;
  for (std::size_t i = 0; i < candidates.size(); ++i) {
    const Eigen::Vector3d& p = candidates[i];
    if (wall[i]) {
      ++trial.walls_removed;
      continue;
    }
    bool in_hole = false;
    for (const auto& [c, r] : holes) in_hole = in_hole || (p.head<2>() - c).squaredNorm() < r * r;
    if (in_hole) continue;
    const double keep = options.keep_min + (options.keep_max - options.keep_min) *
                                               std::clamp(field.at(p.head<2>()), 0.0, 1.0);
    if (rnd.uniform() >= keep) continue;
    const Eigen::Vector3d noisy =
        p + trial.noise_m * Eigen::Vector3d(rnd.normal(), rnd.normal(), rnd.normal());
    trial.source.xyz.push_back((scale * (rotation * (noisy - centre))).cast<float>());
  }

  // Truth: p = centre + rotation^T (p_source - translation) / scale.
  Eigen::Matrix4d truth = Eigen::Matrix4d::Identity();
  truth.topLeftCorner<3, 3>() = rotation.transpose() / scale;
  truth.topRightCorner<3, 1>() = centre - rotation.transpose() * translation / scale;
  trial.truth = truth;
  trial.truth_scale = 1.0 / scale;
  trial.source.meta.source_format = "trial";
  trial.target.meta.source_format = "trial";
  return trial;
}

PointCloud synthetic_airborne(std::uint64_t seed, const SyntheticSceneOptions& options) {
  Random rnd(seed ^ 0x5CE9E5ull);
  const SyntheticScene scene(rnd, options);
  const auto n =
      static_cast<std::size_t>(std::max(0.0, options.density * options.width * options.depth));
  PointCloud cloud;
  cloud.xyz.reserve(n);
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector2d p(rnd.uniform(0.0, options.width), rnd.uniform(0.0, options.depth));
    const double z = scene.top(p) + options.noise_m * rnd.normal();
    cloud.xyz.emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()),
                           static_cast<float>(z));
  }
  cloud.meta.source_format = "synthetic";
  return cloud;
}

TrialErrors trial_errors(const Trial& trial, const Eigen::Matrix4d& estimate) {
  TrialErrors e;
  const Eigen::Matrix3d a = estimate.topLeftCorner<3, 3>(), b = trial.truth.topLeftCorner<3, 3>();
  const double sa = std::cbrt(a.determinant()), sb = std::cbrt(b.determinant());
  e.scale = std::abs(sa / sb - 1.0);
  const Eigen::Matrix3d r = (a / sa) * (b / sb).transpose();
  e.rotation_deg = std::acos(std::clamp(0.5 * (r.trace() - 1.0), -1.0, 1.0)) * 180.0 / M_PI;
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (std::size_t i = 0; i < trial.source.size(); ++i) centroid += trial.source.position(i);
  if (trial.source.size()) centroid /= static_cast<double>(trial.source.size());
  const Eigen::Vector4d c(centroid.x(), centroid.y(), centroid.z(), 1.0);
  const Eigen::Vector3d d = (estimate * c - trial.truth * c).head<3>();
  e.translation_m = d.norm();
  e.horizontal_m = d.head<2>().norm();
  return e;
}

Trial simulated_street_trial(std::uint64_t seed, const StreetTrialOptions& options) {
  sim::SimConfig c;
  c.scene = "urban";
  c.sensor = "hdl64";
  c.trajectory = "loop";
  c.length_m = 150.0;
  c.seed = seed;
  c.deskew = options.deskew;
  c.threads = 1;
  sim::Simulation simulation(c);
  Trial trial;
  for (std::size_t i = 0; i < simulation.frame_count(); i += options.sweep_step) {
    const sim::Scan scan = simulation.frame(i);
    for (std::size_t k = 0; k < scan.cloud.size(); k += 4)
      trial.target.xyz.push_back((scan.pose * scan.cloud.position(k)).cast<float>());
  }
  if (!options.with_uav) return trial;
  Eigen::Vector2d lo = simulation.trajectory().positions().front().head<2>(), hi = lo;
  for (const auto& p : simulation.trajectory().positions()) {
    lo = lo.cwiseMin(p.head<2>());
    hi = hi.cwiseMax(p.head<2>());
  }
  sim::UavOptions o;
  o.area_lo = lo - Eigen::Vector2d(30.0, 30.0);
  o.area_hi = hi + Eigen::Vector2d(30.0, 30.0);
  o.density_per_m2 = 4.0;
  o.seed = seed + 1000;
  const sim::Similarity uav_from_world = sim::random_similarity(seed);
  trial.source = sim::simulate_uav(simulation.scene(), o, uav_from_world, 1);
  trial.truth = uav_from_world.inverse().matrix();
  trial.truth_scale = 1.0 / uav_from_world.scale;
  return trial;
}

}  // namespace waymark::aerial
