#include "sim/gnss.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "common/enum_names.hpp"
#include "common/error.hpp"
#include "sim/random.hpp"

namespace waymark::sim {

namespace {

constexpr double kSkyRange = 150.0;
constexpr int kAzimuths = 8;
constexpr double kElevationsDeg[] = {20.0, 45.0};
// Satellites low over the horizon are lost behind buildings first and matter
// least; a blocked high sky hurts most.
constexpr double kElevationWeights[] = {0.5, 1.0};

struct ErrorModel {
  Eigen::Vector3d bias_sigma, white_sigma;
  double correlation_s;
};

ErrorModel standard_errors() {
  return {{0.8, 0.8, 1.6}, {0.3, 0.3, 0.6}, 60.0};
}
ErrorModel rtk_fixed_errors() {
  return {{0.004, 0.004, 0.008}, {0.008, 0.008, 0.015}, 30.0};
}
ErrorModel rtk_float_errors() {
  return {{0.25, 0.25, 0.4}, {0.05, 0.05, 0.08}, 20.0};
}

}  // namespace

namespace {

constexpr EnumNames<GnssMode, 3> kGnssModeNames{
    {{{GnssMode::kNone, "none"}, {GnssMode::kStandard, "standard"}, {GnssMode::kRtk, "rtk"}}}};

}  // namespace

GnssMode parse_gnss_mode(const std::string& name) {
  if (const auto mode = kGnssModeNames.from_name(name)) return *mode;
  throw InputError("--gnss", "unknown GNSS mode '" + name + "' (expected " +
                                 kGnssModeNames.list(", ", " or ") + ")");
}

GnssSimulator::GnssSimulator(GnssMode mode, std::uint64_t seed, const geo::GeoFrame& frame)
    : mode_(mode), seed_(seed), frame_(frame) {}

GnssSimulator::Sky GnssSimulator::probe_sky(const Eigen::Vector3d& enu, const Scene& scene) const {
  Sky sky;
  Hit hit;
  const Ray up{enu, Vec3(0, 0, 1)};
  if (scene.cast(up, kSkyRange, 0, &hit)) {
    if (hit.cls == SimClass::kVegetation) {
      sky.obstruction += 0.3;
    } else {
      sky.zenith_blocked = true;
    }
  }
  double blocked = 0.0;
  double total = 0.0;
  for (int e = 0; e < 2; ++e) {
    const double el = kElevationsDeg[e] * M_PI / 180.0;
    for (int k = 0; k < kAzimuths; ++k) {
      const double az = 2 * M_PI * (k + 0.5) / kAzimuths;
      const Ray r{enu,
                  Vec3(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el))};
      if (scene.cast(r, kSkyRange, 0, &hit)) {
        blocked += kElevationWeights[e] * (hit.cls == SimClass::kVegetation ? 0.5 : 1.0);
      }
      total += kElevationWeights[e];
    }
  }
  sky.obstruction = std::min(1.0, sky.obstruction + blocked / total);
  return sky;
}

void GnssSimulator::enable_multipath_bursts(double min_s, double max_s) {
  bursts_ = true;
  burst_min_s_ = std::max(0.0, min_s);
  burst_max_s_ = std::max(burst_min_s_, max_s);
}

std::optional<GnssFix> GnssSimulator::fix(double t, const Eigen::Vector3d& enu,
                                          const Scene& scene) {
  Rng rng(hash_key(seed_, 0x6E55ull, count_++));
  const Sky sky = probe_sky(enu, scene);
  if (sky.zenith_blocked) {
    ++outages_;
    // RTK must fix its ambiguities again after losing the sky (quickly: the
    // float solution stays warm through a short outage).
    converged_at_ = std::max(converged_at_, t + rng.uniform(2.0, 8.0));
    return std::nullopt;
  }
  GnssFix f;
  f.time_s = t;
  f.truth_enu = enu;
  const double f_obs = sky.obstruction;
  ErrorModel model = standard_errors();
  int state = 0;
  double outlier_chance = 0.01 + 0.25 * f_obs;
  Eigen::Vector2d outlier_range(5.0, 30.0);
  if (mode_ == GnssMode::kRtk) {
    if (count_ == 1) converged_at_ = t + rng.uniform(10.0, 30.0);
    const bool fixed = t >= converged_at_ && f_obs < 0.65;
    f.quality = fixed ? 4 : 5;
    model = fixed ? rtk_fixed_errors() : rtk_float_errors();
    state = fixed ? 2 : 1;
    outlier_chance = 0.001 + 0.02 * f_obs;
    outlier_range = Eigen::Vector2d(0.3, 3.0);  // a wrong ambiguity fix
  }
  // Gauss-Markov bias plus white noise, inflated by a blocked sky.
  const double dt = state_time_[state] < 0 ? 1e9 : t - state_time_[state];
  state_time_[state] = t;
  const double decay = std::exp(-dt / model.correlation_s);
  const double inflate = 1.0 + 3.0 * f_obs;
  Eigen::Vector3d& bias = bias_[state];
  for (int i = 0; i < 3; ++i) {
    bias[i] = bias[i] * decay + model.bias_sigma[i] * std::sqrt(1 - decay * decay) * rng.normal();
  }
  Eigen::Vector3d error = inflate * bias;
  for (int i = 0; i < 3; ++i) error[i] += inflate * model.white_sigma[i] * rng.normal();
  const double step = last_time_ < 0.0 ? 1.0 : std::max(1e-3, t - last_time_);
  last_time_ = t;
  if (bursts_) {
    const double mean_fixes = std::max(1.0, 0.5 * (burst_min_s_ + burst_max_s_) / step);
    outlier_chance /= mean_fixes;
  }
  if (bursts_ && t < burst_until_) {
    // Inside a burst: the same reflection, drifting a little.
    Rng burst(hash_key(seed_, 0xB0257ull, count_));
    burst_offset_ *= 1.0 + burst.uniform(-0.1, 0.1);
    error += burst_offset_;
    f.truth_outlier = true;
    ++outliers_;
  } else if (rng.chance(outlier_chance)) {
    const double a = rng.uniform(0, 2 * M_PI);
    const double m = rng.uniform(outlier_range.x(), outlier_range.y());
    const Eigen::Vector3d offset(m * std::cos(a), m * std::sin(a), rng.uniform(-0.4, 0.4) * m);
    error += offset;
    f.truth_outlier = true;
    ++outliers_;
    if (bursts_) {
      Rng burst(hash_key(seed_, 0xB0257ull, count_));
      burst_until_ = t + burst.uniform(burst_min_s_, burst_max_s_);
      burst_offset_ = offset;
    }
  }
  f.position = frame_.to_geodetic(enu + error);
  f.sigma_h_m = inflate * std::hypot(model.bias_sigma.x(), model.white_sigma.x());
  f.sigma_v_m = inflate * std::hypot(model.bias_sigma.z(), model.white_sigma.z());
  f.satellites = static_cast<int>(std::lround(18.0 * (1.0 - 0.7 * f_obs))) + rng.integer(-1, 1);
  ++fixes_;
  return f;
}

std::string GnssSimulator::csv_header() {
  return "time_s,lat_deg,lon_deg,height_m,quality,satellites,sigma_h_m,sigma_v_m,"
         "truth_east_m,truth_north_m,truth_up_m,truth_outlier";
}

std::string GnssSimulator::csv_row(const GnssFix& f) {
  char buf[320];
  std::snprintf(buf, sizeof(buf), "%.3f,%.10f,%.10f,%.4f,%d,%d,%.4f,%.4f,%.4f,%.4f,%.4f,%d",
                f.time_s, f.position.lat_deg, f.position.lon_deg, f.position.h_m, f.quality,
                f.satellites, f.sigma_h_m, f.sigma_v_m, f.truth_enu.x(), f.truth_enu.y(),
                f.truth_enu.z(), f.truth_outlier ? 1 : 0);
  return buf;
}

}  // namespace waymark::sim
