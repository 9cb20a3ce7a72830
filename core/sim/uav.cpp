#include "sim/uav.hpp"

#include <algorithm>
#include <cmath>
#include <thread>
#include <vector>

#include "sim/random.hpp"

namespace waymark::sim {

namespace {

constexpr double kMaxOffNadir = 35.0 * M_PI / 180.0;
constexpr double kOffNadirSigma = 12.0 * M_PI / 180.0;
// Image matching rarely reconstructs water or glass, and walls only poorly
// from mostly-nadir images.
constexpr double kKeepWater = 0.05, kKeepGlass = 0.1, kKeepWall = 0.4;
// Points are simulated in batches of this many samples (one random stream each).
constexpr std::size_t kBatch = 4096;

struct Sample {
  Eigen::Vector3d p;
  std::array<std::uint16_t, 3> rgb;
  std::uint16_t label, instance;
};

// Patchy reconstruction density: slow waves plus blotches, in [0.3, 1].
double density_field(double x, double y, std::uint64_t seed) {
  Rng rng(hash_key(seed, 0xD3A5ull));
  const double p1 = rng.uniform(0, 6.3), p2 = rng.uniform(0, 6.3);
  const double waves = 0.5 + 0.25 * std::sin(x / 23.0 + p1) * std::sin(y / 17.0 + p2) +
                       0.25 * std::sin((x + y) / 41.0 + p2);
  const auto cx = static_cast<std::int64_t>(std::floor(x / 6.0));
  const auto cy = static_cast<std::int64_t>(std::floor(y / 6.0));
  const double blotch =
      static_cast<double>(
          hash_key(seed, static_cast<std::uint64_t>(cx), static_cast<std::uint64_t>(cy)) >> 11) *
      0x1.0p-53;
  return std::clamp(0.3 + 0.7 * (0.6 * waves + 0.4 * blotch), 0.3, 1.0);
}

bool sample_point(const Scene& scene, const UavOptions& o, Rng& rng, Sample* out) {
  const double x = rng.uniform(o.area_lo.x(), o.area_hi.x());
  const double y = rng.uniform(o.area_lo.y(), o.area_hi.y());
  if (!rng.chance(density_field(x, y, o.seed))) return false;
  const double off = std::min(std::abs(rng.normal(0.0, kOffNadirSigma)), kMaxOffNadir);
  const double az = rng.uniform(0, 2 * M_PI);
  const Vec3 dir(std::sin(off) * std::cos(az), std::sin(off) * std::sin(az), -std::cos(off));
  const double ground = scene.ground().height(x, y);
  const double reach = o.altitude_m / std::cos(off);
  const Ray ray{Vec3(x, y, ground) - dir * reach, dir};
  Hit hit;
  if (!scene.cast(ray, reach + 30.0, rng.next(), &hit)) return false;
  if (hit.surface == Surface::kWater && !rng.chance(kKeepWater)) return false;
  if (hit.surface == Surface::kGlass && !rng.chance(kKeepGlass)) return false;
  if (std::abs(hit.normal.z()) < 0.3 && !rng.chance(kKeepWall)) return false;
  Vec3 p = ray.origin + hit.t * dir;
  p += dir * rng.normal(0.0, 1.5 * o.noise_m);  // depth from matching is the weak axis
  for (int i = 0; i < 3; ++i) p[i] += rng.normal(0.0, 0.5 * o.noise_m);
  const auto base = sim_class_colour(hit.cls);
  const double shade = (0.6 + 0.4 * std::abs(hit.normal.z())) * rng.uniform(0.85, 1.1);
  for (int c = 0; c < 3; ++c) {
    const int v = std::clamp(static_cast<int>(base[static_cast<std::size_t>(c)] * shade), 0, 255);
    out->rgb[static_cast<std::size_t>(c)] = static_cast<std::uint16_t>(v * 257);
  }
  out->p = p;
  out->label = static_cast<std::uint16_t>(hit.cls);
  out->instance = hit.instance;
  return true;
}

}  // namespace

Similarity random_similarity(std::uint64_t seed) {
  Rng rng(hash_key(seed, 0x51A1ull));
  Similarity s;
  s.scale = std::exp(rng.uniform(std::log(0.7), std::log(1.4)));
  const double tilt = 2.0 * M_PI / 180.0;
  s.rotation = (Eigen::AngleAxisd(rng.uniform(-M_PI, M_PI), Eigen::Vector3d::UnitZ()) *
                Eigen::AngleAxisd(rng.normal(0.0, tilt), Eigen::Vector3d::UnitY()) *
                Eigen::AngleAxisd(rng.normal(0.0, tilt), Eigen::Vector3d::UnitX()))
                   .toRotationMatrix();
  s.translation =
      Eigen::Vector3d(rng.uniform(-500, 500), rng.uniform(-500, 500), rng.uniform(-50, 50));
  return s;
}

PointCloud simulate_uav(Scene& scene, const UavOptions& options, const Similarity& uav_from_world,
                        int threads) {
  const Eigen::Vector2d extent =
      (options.area_hi - options.area_lo).cwiseMax(Eigen::Vector2d(0, 0));
  scene.prepare(options.area_lo - Eigen::Vector2d(40, 40),
                options.area_hi + Eigen::Vector2d(40, 40));
  const auto samples =
      static_cast<std::size_t>(extent.x() * extent.y() * std::max(options.density_per_m2, 0.0));
  const std::size_t batches = (samples + kBatch - 1) / kBatch;
  std::vector<std::vector<Sample>> results(batches);
  const auto work = [&](std::size_t first, std::size_t last) {
    for (std::size_t b = first; b < last; ++b) {
      Rng rng(hash_key(options.seed, 0x0A7ull, b));
      const std::size_t n = std::min(kBatch, samples - b * kBatch);
      for (std::size_t i = 0; i < n; ++i) {
        Sample s;
        if (sample_point(scene, options, rng, &s)) results[b].push_back(s);
      }
    }
  };
  threads = std::clamp(threads, 1, 16);
  std::vector<std::thread> pool;
  for (int k = 0; k < threads; ++k) {
    pool.emplace_back(work, batches * k / threads, batches * (k + 1) / threads);
  }
  for (auto& t : pool) t.join();

  PointCloud cloud;
  cloud.meta.source_format = "sim-uav";
  cloud.origin =
      uav_from_world.apply(Eigen::Vector3d(options.area_lo.x(), options.area_lo.y(), 0.0));
  std::size_t total = 0;
  for (const auto& r : results) total += r.size();
  cloud.reserve(total);
  cloud.enable(kRgb | kLabel | kInstance);
  for (const auto& r : results) {
    for (const Sample& s : r) {
      cloud.xyz.push_back((uav_from_world.apply(s.p) - cloud.origin).cast<float>());
      cloud.rgb.push_back(s.rgb);
      cloud.label.push_back(s.label);
      cloud.instance.push_back(s.instance);
    }
  }
  return cloud;
}

}  // namespace waymark::sim
