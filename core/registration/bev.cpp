#include "registration/bev.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>

namespace waymark::registration {

namespace {

using Complex = std::complex<float>;
constexpr int kYawBins = 180;  // one degree, over the 180 degrees a normal's line spans

// Twiddle factors e^{-2 pi i k / n}, k < n/2, for the transform size in use.
struct Twiddles {
  int n = 0;
  std::vector<float> re, im;
  void prepare(int size) {
    if (n == size) return;
    n = size;
    re.resize(n / 2);
    im.resize(n / 2);
    for (int k = 0; k < n / 2; ++k) {
      re[k] = static_cast<float>(std::cos(2.0 * M_PI * k / n));
      im[k] = static_cast<float>(-std::sin(2.0 * M_PI * k / n));
    }
  }
};

// Iterative radix-2 transform. Complex products are written out: std::complex
// multiplication goes through a NaN-safe library call, several times slower.
void fft1(Complex* a, int n, bool inverse, const Twiddles& tw) {
  for (int i = 1, j = 0; i < n; ++i) {  // bit-reversal permutation
    int bit = n >> 1;
    for (; j & bit; bit >>= 1) j ^= bit;
    j ^= bit;
    if (i < j) std::swap(a[i], a[j]);
  }
  float* f = reinterpret_cast<float*>(a);
  const float sign = inverse ? -1.0f : 1.0f;
  for (int len = 2; len <= n; len <<= 1) {
    const int half = len / 2;
    const int stride = n / len;
    for (int start = 0; start < n; start += len) {
      for (int k = 0; k < half; ++k) {
        const float wr = tw.re[k * stride];
        const float wi = sign * tw.im[k * stride];
        float* u = f + 2 * (start + k);
        float* v = f + 2 * (start + k + half);
        const float vr = v[0] * wr - v[1] * wi;
        const float vi = v[0] * wi + v[1] * wr;
        v[0] = u[0] - vr;
        v[1] = u[1] - vi;
        u[0] += vr;
        u[1] += vi;
      }
    }
  }
}

// Horizontal direction of each vertical-surface normal, modulo 180 degrees,
// in one-degree bins, smoothed over +-2 bins (normals scatter by a few degrees).
std::vector<float> yaw_histogram(const PointGrid& grid, const std::vector<std::uint32_t>& samples,
                                 const BevOptions& options) {
  std::vector<float> raw(kYawBins, 0.0f);
  Eigen::Vector3f n;
  for (std::uint32_t i : samples) {
    if (!grid.normal(i, n) || std::fabs(n.z()) > options.vertical_normal_z) continue;
    double a = std::atan2(double{n.y()}, double{n.x()}) * 180.0 / M_PI;
    a = std::fmod(a + 360.0, 180.0);
    raw[static_cast<int>(a) % kYawBins] += 1.0f;
  }
  const float kernel[5] = {1.0f, 2.0f, 3.0f, 2.0f, 1.0f};
  std::vector<float> smooth(kYawBins, 0.0f);
  for (int b = 0; b < kYawBins; ++b) {
    for (int k = -2; k <= 2; ++k) smooth[b] += kernel[k + 2] * raw[(b + k + kYawBins) % kYawBins];
  }
  return smooth;
}

// Yaws (radians, modulo pi) at the highest local maxima of the circular
// correlation of the two histograms, at least 6 degrees apart, refined by a
// parabola through the peak and its neighbours.
std::vector<double> yaw_peaks(const std::vector<float>& source, const std::vector<float>& target,
                              int count) {
  std::vector<double> score(kYawBins, 0.0);
  for (int shift = 0; shift < kYawBins; ++shift) {
    for (int b = 0; b < kYawBins; ++b)
      score[shift] += double{target[(b + shift) % kYawBins]} * double{source[b]};
  }
  std::vector<int> maxima;
  for (int s = 0; s < kYawBins; ++s) {
    const double left = score[(s + kYawBins - 1) % kYawBins];
    const double right = score[(s + 1) % kYawBins];
    if (score[s] > 0.0 && score[s] >= left && score[s] > right) maxima.push_back(s);
  }
  std::sort(maxima.begin(), maxima.end(), [&](int a, int b) { return score[a] > score[b]; });
  std::vector<double> yaws;
  std::vector<int> taken;
  for (int s : maxima) {
    if (static_cast<int>(yaws.size()) >= count) break;
    const bool near_taken = std::any_of(taken.begin(), taken.end(), [&](int t) {
      const int d = std::abs(s - t);
      return std::min(d, kYawBins - d) < 6;
    });
    if (near_taken) continue;
    taken.push_back(s);
    const double l = score[(s + kYawBins - 1) % kYawBins];
    const double c = score[s];
    const double r = score[(s + 1) % kYawBins];
    const double denom = l - 2.0 * c + r;
    const double offset = denom < 0.0 ? std::clamp(0.5 * (l - r) / denom, -0.5, 0.5) : 0.0;
    yaws.push_back((s + offset) * M_PI / 180.0);
  }
  return yaws;
}

// Horizontal centre (coordinate-wise median, robust to far returns) and a
// ground height (the 5th percentile of z within 20 m of it).
struct Frame {
  Eigen::Vector2f centre = Eigen::Vector2f::Zero();
  float ground_z = 0.0f;
};

Frame frame_of(const std::vector<Eigen::Vector3f>& points) {
  Frame f;
  if (points.empty()) return f;
  const std::size_t stride = std::max<std::size_t>(1, points.size() / 4000);
  std::vector<float> xs, ys;
  for (std::size_t i = 0; i < points.size(); i += stride) {
    xs.push_back(points[i].x());
    ys.push_back(points[i].y());
  }
  const auto percentile = [](std::vector<float>& v, double q) {
    auto at = v.begin() + static_cast<std::ptrdiff_t>(q * static_cast<double>(v.size() - 1));
    std::nth_element(v.begin(), at, v.end());
    return *at;
  };
  f.centre = {percentile(xs, 0.5), percentile(ys, 0.5)};
  std::vector<float> zs;
  for (std::size_t i = 0; i < points.size(); i += stride) {
    if ((points[i].head<2>() - f.centre).squaredNorm() < 400.0f) zs.push_back(points[i].z());
  }
  if (!zs.empty()) f.ground_z = percentile(zs, 0.05);
  return f;
}

// Height range (max - min z, capped at 4 m) per cell of the points turned by
// `yaw` about the centre, inside the crop circle; the raster's centre cell
// holds the cloud's centre.
std::vector<float> height_range_raster(const std::vector<Eigen::Vector3f>& points,
                                       const Frame& frame, double yaw, const BevOptions& o) {
  const int n = o.size;
  const float inf = std::numeric_limits<float>::infinity();
  std::vector<float> low(static_cast<std::size_t>(n) * n, inf);
  std::vector<float> high(low.size(), -inf);
  const float c = static_cast<float>(std::cos(yaw));
  const float s = static_cast<float>(std::sin(yaw));
  const float crop_sq = o.crop_m * o.crop_m;
  const float inv = 1.0f / o.cell_m;
  for (const Eigen::Vector3f& p : points) {
    const Eigen::Vector2f d = p.head<2>() - frame.centre;
    if (d.squaredNorm() > crop_sq) continue;
    const float x = c * d.x() - s * d.y();
    const float y = s * d.x() + c * d.y();
    const int col = static_cast<int>(std::floor(x * inv)) + n / 2;
    const int row = static_cast<int>(std::floor(y * inv)) + n / 2;
    if (col < 0 || row < 0 || col >= n || row >= n) continue;
    const std::size_t k = static_cast<std::size_t>(row) * n + col;
    low[k] = std::min(low[k], p.z());
    high[k] = std::max(high[k], p.z());
  }
  for (std::size_t k = 0; k < low.size(); ++k) {
    low[k] = high[k] > low[k] ? std::min(high[k] - low[k], 4.0f) : 0.0f;
  }
  return low;
}

struct Peak {
  double dx_m = 0.0;
  double dy_m = 0.0;
  double sharpness = 0.0;
};

// The highest value of a correlation surface within the shift range, with
// its sharpness (height over the surface's spread) and sub-cell position.
template <typename Value>
Peak find_peak(Value at, const BevOptions& o) {
  const int reach = std::min(o.size / 2 - 2, static_cast<int>(o.max_shift_m / o.cell_m));
  int best_x = 0, best_y = 0;
  float best = -std::numeric_limits<float>::infinity();
  double sum = 0.0, sum_sq = 0.0;
  std::size_t count = 0;
  for (int dy = -reach; dy <= reach; ++dy) {
    for (int dx = -reach; dx <= reach; ++dx) {
      const float v = at(dy, dx);
      sum += double{v};
      sum_sq += double{v} * double{v};
      ++count;
      if (v > best) {
        best = v;
        best_x = dx;
        best_y = dy;
      }
    }
  }
  const double mean = sum / static_cast<double>(count);
  const double spread =
      std::sqrt(std::max(1e-20, sum_sq / static_cast<double>(count) - mean * mean));
  const auto vertex = [](double l, double c, double r) {
    const double denom = l - 2.0 * c + r;
    return denom < 0.0 ? std::clamp(0.5 * (l - r) / denom, -0.5, 0.5) : 0.0;
  };
  const double fx = vertex(at(best_y, best_x - 1), best, at(best_y, best_x + 1));
  const double fy = vertex(at(best_y - 1, best_x), best, at(best_y + 1, best_x));
  Peak peak;
  peak.dx_m = (best_x + fx) * double{o.cell_m};
  peak.dy_m = (best_y + fy) * double{o.cell_m};
  peak.sharpness = (double{best} - mean) / spread;
  return peak;
}

// Unit-magnitude cross-power term t * conj(s) (zero where either vanishes).
Complex phase_of_cross(Complex t, Complex s) {
  const float re = t.real() * s.real() + t.imag() * s.imag();
  const float im = t.imag() * s.real() - t.real() * s.imag();
  const float magnitude = std::sqrt(re * re + im * im);
  return magnitude > 1e-12f ? Complex(re / magnitude, im / magnitude) : Complex(0.0f, 0.0f);
}

// Phase correlation of the target with two real source rasters at once: they
// travel as the real and imaginary parts of one transform, are separated by
// the spectrum's symmetry, and their (real) correlation surfaces come back as
// the real and imaginary parts of one inverse transform. `target_spectrum`
// is fft2 of the target raster. The peaks are where the target sees each
// source raster's structure.
std::pair<Peak, Peak> correlate_pair(const std::vector<Complex>& target_spectrum,
                                     const std::vector<float>& first,
                                     const std::vector<float>& second, const BevOptions& o) {
  const int n = o.size;
  std::vector<Complex> z(first.size());
  for (std::size_t k = 0; k < z.size(); ++k) z[k] = Complex(first[k], second[k]);
  fft2(z, n, false);
  std::vector<Complex> y(z.size());
  for (int ky = 0; ky < n; ++ky) {
    for (int kx = 0; kx < n; ++kx) {
      const std::size_t k = static_cast<std::size_t>(ky) * n + kx;
      const std::size_t mirror = static_cast<std::size_t>((n - ky) % n) * n + (n - kx) % n;
      const Complex zk = z[k];
      const Complex zm = std::conj(z[mirror]);
      const Complex a(0.5f * (zk.real() + zm.real()), 0.5f * (zk.imag() + zm.imag()));
      // (zk - zm) / 2i
      const Complex b(0.5f * (zk.imag() - zm.imag()), -0.5f * (zk.real() - zm.real()));
      const Complex ca = phase_of_cross(target_spectrum[k], a);
      const Complex cb = phase_of_cross(target_spectrum[k], b);
      y[k] = Complex(ca.real() - cb.imag(), ca.imag() + cb.real());  // ca + i cb
    }
  }
  fft2(y, n, true);
  const auto cell = [&](int dy, int dx) {
    return static_cast<std::size_t>((dy + n) % n) * n + (dx + n) % n;
  };
  return {find_peak([&](int dy, int dx) { return y[cell(dy, dx)].real(); }, o),
          find_peak([&](int dy, int dx) { return y[cell(dy, dx)].imag(); }, o)};
}

}  // namespace

void fft2(std::vector<Complex>& data, int n, bool inverse) {
  thread_local Twiddles tw;
  tw.prepare(n);
  for (int r = 0; r < n; ++r) fft1(data.data() + static_cast<std::size_t>(r) * n, n, inverse, tw);
  std::vector<Complex> column(n);
  for (int c = 0; c < n; ++c) {
    for (int r = 0; r < n; ++r) column[r] = data[static_cast<std::size_t>(r) * n + c];
    fft1(column.data(), n, inverse, tw);
    for (int r = 0; r < n; ++r) data[static_cast<std::size_t>(r) * n + c] = column[r];
  }
  if (inverse) {
    const float scale = 1.0f / (static_cast<float>(n) * static_cast<float>(n));
    for (Complex& v : data) v *= scale;
  }
}

std::vector<BevCandidate> bev_candidates(const PointGrid& source,
                                         const std::vector<std::uint32_t>& source_samples,
                                         const PointGrid& target,
                                         const std::vector<std::uint32_t>& target_samples,
                                         const BevOptions& options) {
  std::vector<BevCandidate> out;
  const int n = options.size;
  if (n < 8 || (n & (n - 1)) != 0 || source.empty() || target.empty()) return out;
  const std::vector<float> hs = yaw_histogram(source, source_samples, options);
  const std::vector<float> ht = yaw_histogram(target, target_samples, options);
  const std::vector<double> yaws = yaw_peaks(hs, ht, options.yaw_peaks);
  if (yaws.empty()) return out;

  const Frame fs = frame_of(source.points());
  const Frame ft = frame_of(target.points());
  const std::vector<float> target_raster = height_range_raster(target.points(), ft, 0.0, options);
  std::vector<Complex> target_spectrum(target_raster.begin(), target_raster.end());
  fft2(target_spectrum, n, false);

  const Eigen::Vector3d cs(fs.centre.x(), fs.centre.y(), 0.0);
  const Eigen::Vector3d ct(ft.centre.x(), ft.centre.y(), 0.0);
  const auto candidate_of = [&](double yaw, const Peak& peak) {
    // target = R (source - centre_s) + centre_t + shift, heights by the grounds.
    const Eigen::Matrix3d r = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    BevCandidate candidate;
    candidate.transform.topLeftCorner<3, 3>() = r;
    Eigen::Vector3d t = ct + Eigen::Vector3d(peak.dx_m, peak.dy_m, 0.0) - r * cs;
    t.z() = static_cast<double>(ft.ground_z) - static_cast<double>(fs.ground_z);
    candidate.transform.topRightCorner<3, 1>() = t;
    candidate.sharpness = peak.sharpness;
    candidate.yaw_rad = yaw;
    return candidate;
  };
  for (double yaw : yaws) {
    const auto [ahead, behind] =
        correlate_pair(target_spectrum, height_range_raster(source.points(), fs, yaw, options),
                       height_range_raster(source.points(), fs, yaw + M_PI, options), options);
    out.push_back(candidate_of(yaw, ahead));
    out.push_back(candidate_of(yaw + M_PI, behind));
  }
  std::sort(out.begin(), out.end(),
            [](const BevCandidate& a, const BevCandidate& b) { return a.sharpness > b.sharpness; });
  if (static_cast<int>(out.size()) > options.candidates) out.resize(options.candidates);
  return out;
}

}  // namespace waymark::registration
