#include "aerial/descriptor.hpp"

#include <algorithm>
#include <cmath>
#include <complex>

namespace waymark::aerial {

int descriptor_size(const DescriptorOptions& options) {
  const int u = options.radial_frequencies, v = options.angular_frequencies;
  // v = 0 keeps u = 1..U-1 (conjugate symmetry of a real grid); v > 0 keeps
  // u = -(U-1)..U-1. Two channels.
  return 2 * ((u - 1) + (v - 1) * (2 * u - 1));
}

namespace {

using Complex = std::complex<double>;

// A (rings x angles) grid of samples of one channel, row-major by ring.
struct PolarGrid {
  int rings = 0, angles = 0;
  std::vector<double> values;
  std::vector<bool> valid;
};

// Subtracts the mean of the valid samples, zeroes the rest, and scales to
// unit deviation: descriptors then ignore the height offset and the height
// scale (a similarity scales heights as well as distances).
void normalise(PolarGrid& g) {
  double sum = 0.0;
  int count = 0;
  for (std::size_t k = 0; k < g.values.size(); ++k)
    if (g.valid[k]) {
      sum += g.values[k];
      ++count;
    }
  const double mean = count ? sum / count : 0.0;
  double sq = 0.0;
  for (std::size_t k = 0; k < g.values.size(); ++k) {
    g.values[k] = g.valid[k] ? g.values[k] - mean : 0.0;
    sq += g.values[k] * g.values[k];
  }
  const double scale = sq > 0.0 ? 1.0 / std::sqrt(sq / std::max(count, 1)) : 0.0;
  for (double& v : g.values) v *= scale;
}

// Magnitudes of the low frequencies of the grid's 2D DFT, appended to out
// and normalised to unit length.
void append_spectrum(const PolarGrid& g, const DescriptorOptions& options,
                     std::vector<float>& out) {
  const int R = g.rings, A = g.angles;
  const int U = options.radial_frequencies, V = options.angular_frequencies;
  std::vector<Complex> twiddle_a(static_cast<std::size_t>(A)),
      twiddle_r(static_cast<std::size_t>(R));
  for (int a = 0; a < A; ++a) twiddle_a[a] = std::polar(1.0, -2.0 * M_PI * a / A);
  for (int r = 0; r < R; ++r) twiddle_r[r] = std::polar(1.0, -2.0 * M_PI * r / R);
  // Along the angle first (per ring), then along the radius.
  std::vector<Complex> by_ring(static_cast<std::size_t>(R) * V);
  for (int r = 0; r < R; ++r)
    for (int v = 0; v < V; ++v) {
      Complex sum = 0.0;
      for (int a = 0; a < A; ++a)
        sum += g.values[static_cast<std::size_t>(r) * A + a] * twiddle_a[(v * a) % A];
      by_ring[static_cast<std::size_t>(r) * V + v] = sum;
    }
  const std::size_t start = out.size();
  double norm = 0.0;
  for (int v = 0; v < V; ++v) {
    for (int u = v == 0 ? 1 : -(U - 1); u < U; ++u) {
      Complex sum = 0.0;
      for (int r = 0; r < R; ++r)
        sum += by_ring[static_cast<std::size_t>(r) * V + v] * twiddle_r[((u * r) % R + R) % R];
      // The square root evens out the falling spectrum so mid frequencies count.
      const double m = std::sqrt(std::abs(sum));
      out.push_back(static_cast<float>(m));
      norm += m * m;
    }
  }
  const double inv = norm > 0.0 ? 1.0 / std::sqrt(norm) : 0.0;
  for (std::size_t k = start; k < out.size(); ++k)
    out[k] = static_cast<float>(static_cast<double>(out[k]) * inv);
}

}  // namespace

bool describe(const ScaleSpace& space, const Keypoint& kp, const DescriptorOptions& options,
              std::vector<float>& out) {
  const int R = options.rings, A = options.angles;
  PolarGrid height{R, A, std::vector<double>(static_cast<std::size_t>(R) * A),
                   std::vector<bool>(static_cast<std::size_t>(R) * A)};
  PolarGrid slope = height;
  const double ratio = options.outer_radius / options.inner_radius;
  int missing = 0;
  for (int r = 0; r < R; ++r) {
    const double radius = kp.sigma * options.inner_radius * std::pow(ratio, r / (R - 1.0));
    // Blur matching half the spacing between samples on this ring.
    const int level = space.level_for(std::max(space.sigmas.front(), M_PI * radius / A));
    for (int a = 0; a < A; ++a) {
      const double angle = 2.0 * M_PI * a / A;
      const double x = kp.x + radius * std::cos(angle), y = kp.y + radius * std::sin(angle);
      float v, s, vx0, vx1, vy0, vy1, s2;
      space.sample(level, x, y, v, s);
      space.sample(level, x - 1.0, y, vx0, s2);
      space.sample(level, x + 1.0, y, vx1, s2);
      space.sample(level, x, y - 1.0, vy0, s2);
      space.sample(level, x, y + 1.0, vy1, s2);
      const std::size_t k = static_cast<std::size_t>(r) * A + a;
      const bool ok = s > 0.5f;
      if (!ok) ++missing;
      height.values[k] = double{v};
      slope.values[k] = 0.5 * static_cast<double>(std::hypot(vx1 - vx0, vy1 - vy0));
      height.valid[k] = slope.valid[k] = ok;
    }
  }
  if (missing > options.max_missing * R * A) return false;
  normalise(height);
  normalise(slope);
  append_spectrum(height, options, out);
  append_spectrum(slope, options, out);
  return true;
}

}  // namespace waymark::aerial
