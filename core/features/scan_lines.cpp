#include "features/scan_lines.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include "common/enum_names.hpp"
#include "features/angles.hpp"

namespace waymark::features {

namespace {

constexpr EnumNames<ScanLineSource, 4> kScanLineSourceNames{
    {{{ScanLineSource::kRingField, "ring-field"},
      {ScanLineSource::kPointOrder, "point-order"},
      {ScanLineSource::kElevation, "elevation"},
      {ScanLineSource::kNone, "none"}}}};

}  // namespace

const char* scan_line_source_name(ScanLineSource source) {
  return kScanLineSourceNames.to_name(source, "none").data();
}

namespace {

constexpr float kDeg = kPi / 180.0f;
constexpr int kNoRing = -1;
constexpr float kMinSharpness = 0.8f;      // share of points near an elevation peak
constexpr float kBackJump = 30.0f * kDeg;  // azimuth jump back that ends a ring

// Per-point polar coordinates, computed once.
// (Elevation is computed only where needed: the elevation histogram.)
struct Polar {
  std::vector<float> azimuth;   // radians, (-pi, pi]
  std::vector<float> range_xy;  // horizontal range; < 0 marks an unusable point
};

void polar_coordinates(const std::vector<Eigen::Vector3f>& points, float min_range, Polar& polar) {
  const std::size_t n = points.size();
  polar.azimuth.resize(n);
  polar.range_xy.resize(n);
  const float min_sq = min_range * min_range;
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector3f& p = points[i];
    const float xy_sq = p.x() * p.x() + p.y() * p.y();
    const bool usable = std::isfinite(xy_sq + p.z()) && xy_sq + p.z() * p.z() >= min_sq;
    const float xy = std::sqrt(xy_sq);
    polar.range_xy[i] = usable ? xy : -1.0f;
    polar.azimuth[i] = usable ? fast_atan2(p.y(), p.x()) : 0.0f;
  }
}

// Direction in which the azimuth advances along the point order (+1 or -1).
int spin_direction(const Polar& polar, const std::vector<std::uint32_t>& indices) {
  long forward = 0;
  long backward = 0;
  for (std::size_t k = 1; k < indices.size(); ++k) {
    const float step = wrap_pi(polar.azimuth[indices[k]] - polar.azimuth[indices[k - 1]]);
    if (std::fabs(step) > 0.1f) continue;
    (step > 0.0f ? forward : backward) += 1;
  }
  return forward >= backward ? 1 : -1;
}

void usable_indices(const Polar& polar, std::vector<std::uint32_t>& indices) {
  indices.clear();
  for (std::size_t i = 0; i < polar.range_xy.size(); ++i) {
    if (polar.range_xy[i] >= 0.0f) indices.push_back(static_cast<std::uint32_t>(i));
  }
}

// Ring-major point order (KITTI .bin): each ring is one turn of the sensor,
// starting near a fixed seam azimuth. A ring ends where the azimuth, measured
// from the seam in the spin direction, wraps past a full turn after the ring
// has travelled at least half a turn (so jitter at a ring's start cannot split
// it), or where the azimuth jumps back by more than 30 degrees (rings of a
// cropped scan are arcs). Returns the ring count; `first_azimuths` gets each
// ring's first azimuth.
int split_at_seam(const Polar& polar, const std::vector<std::uint32_t>& indices, float direction,
                  float seam, std::vector<int>& ring, std::vector<float>* first_azimuths,
                  int stop_after_rings) {
  int current = 0;
  float travel = 0.0f;
  float previous_u = wrap_two_pi(direction * (polar.azimuth[indices[0]] - seam));
  ring[indices[0]] = 0;
  if (first_azimuths) first_azimuths->assign(1, polar.azimuth[indices[0]]);
  for (std::size_t k = 1; k < indices.size(); ++k) {
    const float az = polar.azimuth[indices[k]];
    const float u = wrap_two_pi(direction * (az - seam));
    const float step = direction * wrap_pi(az - polar.azimuth[indices[k - 1]]);
    travel += step;
    if ((previous_u - u > kPi && travel > kPi) || step < -kBackJump) {
      if (++current >= stop_after_rings) break;
      travel = 0.0f;
      if (first_azimuths) first_azimuths->push_back(az);
    }
    previous_u = u;
    ring[indices[k]] = current;
  }
  return current + 1;
}

// Two passes: the first (over the first rings only) with the seam at the first
// point, the second with the seam at the median of those rings' starts
// (lasers start a little apart, and the very first point may be a late one).
int rings_from_order(const Polar& polar, const std::vector<std::uint32_t>& indices,
                     std::vector<int>& ring) {
  if (indices.empty()) return 0;
  const float direction = static_cast<float>(spin_direction(polar, indices));
  const float first = polar.azimuth[indices[0]];
  std::vector<float> starts;
  constexpr int kSeamRings = 16;
  split_at_seam(polar, indices, direction, first, ring, &starts, kSeamRings);
  for (float& a : starts) a = wrap_pi(a - first);
  auto middle = starts.begin() + static_cast<std::ptrdiff_t>(starts.size() / 2);
  std::nth_element(starts.begin(), middle, starts.end());
  return split_at_seam(polar, indices, direction, first + *middle, ring, nullptr,
                       std::numeric_limits<int>::max());
}

// Elevation histogram: one sharp peak per laser. Peaks are bins that are the
// maximum of their +-0.2 degree neighbourhood and hold a fair share of the
// points; each point goes to the nearest peak (boundaries halfway between).
// `sharpness` gets the share of points in the central half of their ring's
// band (within a quarter of the spacing to the nearer neighbouring peak): near
// 1 for real lasers, about 0.5 for the broad hump of a cloud not seen from its
// sensor (or lasers closer together than their own spread).
int rings_from_elevation(const std::vector<Eigen::Vector3f>& points, const Polar& polar,
                         const std::vector<std::uint32_t>& indices, std::vector<int>& ring,
                         float& sharpness) {
  constexpr float kBin = 0.1f * kDeg;
  constexpr float kLowest = -90.0f * kDeg;
  constexpr int kBins = 1800;
  constexpr int kPeakHalfWidth = 2;
  std::vector<int> histogram(kBins, 0);
  const auto bin_of = [&](float elevation) {
    return std::clamp(static_cast<int>((elevation - kLowest) / kBin), 0, kBins - 1);
  };
  std::vector<float> elevation(points.size(), 0.0f);
  for (std::uint32_t i : indices) {
    elevation[i] = fast_atan2(points[i].z(), polar.range_xy[i]);
    ++histogram[bin_of(elevation[i])];
  }
  const int min_count = std::max(20, static_cast<int>(indices.size() / 1000));
  std::vector<int> peaks;
  for (int b = 0; b < kBins; ++b) {
    if (histogram[b] < min_count) continue;
    bool is_peak = true;
    for (int d = -kPeakHalfWidth; d <= kPeakHalfWidth && is_peak; ++d) {
      const int o = b + d;
      if (d == 0 || o < 0 || o >= kBins) continue;
      // Ties resolve to the lower bin so a flat-topped peak counts once.
      is_peak = d < 0 ? histogram[o] < histogram[b] : histogram[o] <= histogram[b];
    }
    if (is_peak) peaks.push_back(b);
  }
  if (peaks.empty()) return 0;
  std::vector<int> ring_of_bin(kBins, 0);
  std::size_t p = 0;
  for (int b = 0; b < kBins; ++b) {
    while (p + 1 < peaks.size() && b - peaks[p] > peaks[p + 1] - b) ++p;
    ring_of_bin[b] = static_cast<int>(p);
  }
  std::vector<float> half_band(peaks.size(), 1.0f * kDeg);
  for (std::size_t r = 0; r < peaks.size(); ++r) {
    int gap = kBins;
    if (r > 0) gap = std::min(gap, peaks[r] - peaks[r - 1]);
    if (r + 1 < peaks.size()) gap = std::min(gap, peaks[r + 1] - peaks[r]);
    half_band[r] = std::min(half_band[r], 0.25f * static_cast<float>(gap) * kBin);
  }
  std::size_t sharp = 0;
  for (std::uint32_t i : indices) {
    const int r = ring_of_bin[bin_of(elevation[i])];
    ring[i] = r;
    const float centre = kLowest + (static_cast<float>(peaks[r]) + 0.5f) * kBin;
    sharp += std::fabs(elevation[i] - centre) <= half_band[r];
  }
  sharpness = static_cast<float>(sharp) / static_cast<float>(indices.size());
  return static_cast<int>(peaks.size());
}

// Least-squares tilt from the rings: elevation ~ e_ring + a cos(az) + b sin(az)
// for a sensor tilted by a small angle. Returns the median absolute residual.
struct TiltFit {
  float a = 0.0f;
  float b = 0.0f;
  float spread = std::numeric_limits<float>::infinity();
};

struct TiltSample {
  int ring;
  Eigen::Vector3f direction;  // unit vector of the point as seen from the origin
};

TiltFit fit_tilt(const std::vector<TiltSample>& samples, const Eigen::Matrix3f& rotation,
                 int rings) {
  TiltFit fit;
  std::vector<double> sum_e(rings, 0.0), sum_c(rings, 0.0), sum_s(rings, 0.0);
  std::vector<int> count(rings, 0);
  std::vector<float> e(samples.size()), c(samples.size()), s(samples.size());
  for (std::size_t k = 0; k < samples.size(); ++k) {
    const Eigen::Vector3f d = rotation * samples[k].direction;
    const float xy = std::sqrt(d.x() * d.x() + d.y() * d.y());
    e[k] = fast_atan2(d.z(), xy);
    c[k] = xy > 0.0f ? d.x() / xy : 1.0f;  // cos and sin of the azimuth
    s[k] = xy > 0.0f ? d.y() / xy : 0.0f;
    const int r = samples[k].ring;
    sum_e[r] += static_cast<double>(e[k]);
    sum_c[r] += static_cast<double>(c[k]);
    sum_s[r] += static_cast<double>(s[k]);
    ++count[r];
  }
  Eigen::Matrix2d normal = Eigen::Matrix2d::Zero();
  Eigen::Vector2d rhs = Eigen::Vector2d::Zero();
  std::vector<float> centred_e(samples.size()), centred_c(samples.size()),
      centred_s(samples.size());
  for (std::size_t k = 0; k < samples.size(); ++k) {
    const int r = samples[k].ring;
    const double inv = 1.0 / count[r];
    centred_e[k] = static_cast<float>(static_cast<double>(e[k]) - sum_e[r] * inv);
    centred_c[k] = static_cast<float>(static_cast<double>(c[k]) - sum_c[r] * inv);
    centred_s[k] = static_cast<float>(static_cast<double>(s[k]) - sum_s[r] * inv);
    const Eigen::Vector2d j(centred_c[k], centred_s[k]);
    normal += j * j.transpose();
    rhs += j * centred_e[k];
  }
  if (std::fabs(normal.determinant()) < 1e-9) return fit;
  const Eigen::Vector2d ab = normal.ldlt().solve(rhs);
  fit.a = static_cast<float>(ab.x());
  fit.b = static_cast<float>(ab.y());
  std::vector<float> residual(samples.size());
  for (std::size_t k = 0; k < samples.size(); ++k) {
    residual[k] = std::fabs(centred_e[k] - fit.a * centred_c[k] - fit.b * centred_s[k]);
  }
  auto middle = residual.begin() + static_cast<std::ptrdiff_t>(residual.size() / 2);
  std::nth_element(residual.begin(), middle, residual.end());
  fit.spread = *middle;
  return fit;
}

// Rotation removing a fitted tilt (see fit_tilt): elevation gains
// -theta*cos(az) under a rotation theta about y, +phi*sin(az) about x.
Eigen::Matrix3f leveling_rotation(const TiltFit& fit) {
  return (Eigen::AngleAxisf(fit.a, Eigen::Vector3f::UnitY()) *
          Eigen::AngleAxisf(-fit.b, Eigen::Vector3f::UnitX()))
      .toRotationMatrix();
}

// Points far enough for their elevation to be the laser's (near returns are
// skewed by the lasers' offsets from the sensor centre), on rings that exist.
std::vector<TiltSample> tilt_samples(const std::vector<Eigen::Vector3f>& points, const Polar& polar,
                                     const std::vector<std::uint32_t>& indices,
                                     const std::vector<int>& ring, int rings) {
  constexpr std::size_t kMaxSamples = 6000;  // plenty for two parameters
  constexpr float kMinRange = 3.0f;
  const std::size_t stride = std::max<std::size_t>(1, indices.size() / kMaxSamples);
  std::vector<TiltSample> samples;
  samples.reserve(indices.size() / stride + 1);
  for (std::size_t k = 0; k < indices.size(); k += stride) {
    const std::uint32_t i = indices[k];
    if (polar.range_xy[i] < kMinRange || ring[i] < 0 || ring[i] >= rings) continue;
    samples.push_back({ring[i], points[i].normalized()});
  }
  return samples;
}

struct RingCheck {
  TiltFit fit;
  Eigen::Matrix3f leveling = Eigen::Matrix3f::Identity();
  bool usable = false;
};

// Fits the tilt twice (the second pass on levelled directions removes the
// first-order fit's error at a few degrees of tilt).
RingCheck check_rings(const std::vector<Eigen::Vector3f>& points, const Polar& polar,
                      const std::vector<std::uint32_t>& indices, const std::vector<int>& ring,
                      int rings) {
  RingCheck check;
  const std::vector<TiltSample> samples = tilt_samples(points, polar, indices, ring, rings);
  if (samples.size() < 100) return check;
  for (int pass = 0; pass < 2; ++pass) {
    const TiltFit fit = fit_tilt(samples, check.leveling, rings);
    if (!std::isfinite(fit.spread)) return check;
    check.fit = fit;
    check.leveling = leveling_rotation(fit) * check.leveling;
  }
  check.usable = true;
  return check;
}

// Groups usable points by ring (stable, so each ring keeps the file order) and
// sorts a ring by azimuth when the file order is not its scan order.
void group_by_ring(const Polar& polar, const std::vector<std::uint32_t>& indices,
                   const std::vector<int>& ring, int rings, ScanLines& lines) {
  lines.ring_begin.assign(static_cast<std::size_t>(rings) + 1, 0);
  for (std::uint32_t i : indices) ++lines.ring_begin[ring[i] + 1];
  for (int r = 0; r < rings; ++r) lines.ring_begin[r + 1] += lines.ring_begin[r];
  lines.order.resize(lines.ring_begin[rings]);
  std::vector<std::uint32_t> fill(lines.ring_begin.begin(), lines.ring_begin.end() - 1);
  for (std::uint32_t i : indices) lines.order[fill[ring[i]]++] = i;

  lines.occupied_rings = 0;
  for (int r = 0; r < rings; ++r) {
    const auto begin = lines.order.begin() + lines.ring_begin[r];
    const auto end = lines.order.begin() + lines.ring_begin[r + 1];
    if (end - begin >= 15) ++lines.occupied_rings;
    if (end - begin < 3) continue;
    long forward = 0;
    long backward = 0;
    for (auto it = begin + 1; it != end; ++it) {
      const float step = wrap_pi(polar.azimuth[*it] - polar.azimuth[*(it - 1)]);
      if (step > 0.01f * kDeg) ++forward;
      if (step < -0.01f * kDeg) ++backward;
    }
    const long minority = std::min(forward, backward);
    if (minority * 20 > forward + backward) {
      std::sort(begin, end, [&](std::uint32_t x, std::uint32_t y) {
        return polar.azimuth[x] < polar.azimuth[y];
      });
    }
  }
}

std::string describe_spread(float spread_deg, float limit_deg) {
  char buffer[160];
  std::snprintf(buffer, sizeof(buffer),
                "rings are not a spinning sensor's seen from the origin (elevation spread %.2f "
                "deg > %.2f)",
                static_cast<double>(spread_deg), static_cast<double>(limit_deg));
  return buffer;
}

// Per-point working arrays, kept per thread between calls: a scan is a
// megabyte or two of them, and fresh pages for every scan cost more kernel
// time than the work itself on a loaded machine.
// Clouds beyond a million points (map crops) give their arrays back, so a
// thread keeps at most ~20 MB.
struct Scratch {
  Polar polar;
  std::vector<std::uint32_t> indices;
  std::vector<int> rings[2];
};

constexpr std::size_t kKeptScratchPoints = std::size_t{1} << 20;

struct ReleaseLargeScratch {
  Scratch& scratch;
  ~ReleaseLargeScratch() {
    if (scratch.polar.azimuth.capacity() > kKeptScratchPoints) scratch = Scratch{};
  }
};

Scratch& thread_scratch() {
  thread_local Scratch scratch;
  return scratch;
}

}  // namespace

ScanLines derive_scan_lines(const std::vector<Eigen::Vector3f>& points,
                            const std::vector<std::uint16_t>* ring_field,
                            const ScanLineOptions& options) {
  ScanLines lines;
  Scratch& scratch = thread_scratch();
  const ReleaseLargeScratch release{scratch};
  polar_coordinates(points, options.min_range_m, scratch.polar);
  usable_indices(scratch.polar, scratch.indices);
  const Polar& polar = scratch.polar;
  const std::vector<std::uint32_t>& indices = scratch.indices;
  if (indices.size() < 100) {
    lines.problem = "too few points for scan lines (" + std::to_string(indices.size()) + ")";
    return lines;
  }
  const float limit = options.max_elevation_spread_deg * kDeg;

  struct Attempt {
    ScanLineSource source = ScanLineSource::kNone;
    int rings = 0;
    std::vector<int>* ring = nullptr;  // one of the scratch buffers
    RingCheck check;
    bool accepted = false;
  };
  const auto attempt = [&](ScanLineSource source, std::vector<int>& buffer, auto&& assign) {
    Attempt a;
    a.source = source;
    a.ring = &buffer;
    a.ring->assign(points.size(), kNoRing);
    a.rings = assign(*a.ring);
    if (a.rings < 4 || a.rings > options.max_rings) return a;
    a.check = check_rings(points, polar, indices, *a.ring, a.rings);
    a.accepted = a.check.usable && a.check.fit.spread <= limit;
    return a;
  };

  // A ring field is the truth even when the check fails (then the cloud is
  // simply not in its sensor frame). Otherwise the point order is tried, then
  // the elevation histogram; when neither is accepted, the point order's rings
  // (and its reason) are kept if they could be checked at all.
  Attempt chosen;
  std::string elevation_problem;
  int max_field_ring = 0;
  if (ring_field && ring_field->size() == points.size()) {
    for (std::uint32_t i : indices)
      max_field_ring = std::max<int>(max_field_ring, (*ring_field)[i]);
  }
  if (ring_field && ring_field->size() == points.size() && max_field_ring < options.max_rings) {
    chosen = attempt(ScanLineSource::kRingField, scratch.rings[0], [&](std::vector<int>& ring) {
      for (std::uint32_t i : indices) ring[i] = (*ring_field)[i];
      return max_field_ring + 1;
    });
  } else {
    chosen = attempt(ScanLineSource::kPointOrder, scratch.rings[0], [&](std::vector<int>& ring) {
      return rings_from_order(polar, indices, ring);
    });
    if (!chosen.accepted) {
      float sharpness = 0.0f;
      Attempt by_elevation =
          attempt(ScanLineSource::kElevation, scratch.rings[1], [&](std::vector<int>& ring) {
            return rings_from_elevation(points, polar, indices, ring, sharpness);
          });
      // Elevation rings fit their own elevations by construction, so the
      // spread says nothing here; the peaks' sharpness does.
      if (by_elevation.accepted && sharpness >= kMinSharpness) {
        chosen = std::move(by_elevation);
      } else if (!chosen.check.usable) {
        chosen = std::move(by_elevation);
        chosen.accepted = false;
        elevation_problem =
            "no ring-major order and no sharp laser peaks in the elevation "
            "histogram (" +
            std::to_string(static_cast<int>(100.0f * sharpness)) + "% of points near a peak)";
      }
    }
  }
  if (!chosen.check.usable) {
    lines.problem = chosen.rings < 4 || chosen.rings > options.max_rings
                        ? "no scan lines found (no ring field, ring-major order or elevation peaks)"
                        : "too few distant points to check the scan lines";
    return lines;
  }
  lines.source = chosen.source;
  lines.rings = chosen.rings;
  lines.leveling = chosen.check.leveling;
  lines.tilt_deg = std::acos(std::clamp(lines.leveling(2, 2), -1.0f, 1.0f)) / kDeg;
  lines.elevation_spread_deg = chosen.check.fit.spread / kDeg;
  lines.sensor_frame = chosen.accepted;
  if (!chosen.accepted) {
    lines.problem = elevation_problem.empty() ? describe_spread(lines.elevation_spread_deg,
                                                                options.max_elevation_spread_deg)
                                              : elevation_problem;
  }
  group_by_ring(polar, indices, *chosen.ring, lines.rings, lines);
  return lines;
}

}  // namespace waymark::features
