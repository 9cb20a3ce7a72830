#include "aerial/keypoints.hpp"

#include <algorithm>
#include <cmath>

namespace waymark::aerial {

int ScaleSpace::level_for(double sigma) const {
  int best = 0;
  double best_gap = 1e300;
  for (std::size_t l = 0; l < sigmas.size(); ++l) {
    const double gap = std::abs(std::log(sigmas[l] / std::max(sigma, 1e-9)));
    if (gap < best_gap) {
      best_gap = gap;
      best = static_cast<int>(l);
    }
  }
  return best;
}

void ScaleSpace::sample(int l, double x, double y, float& v, float& s) const {
  v = 0.0f;
  s = 0.0f;
  const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
  if (x0 < 0 || y0 < 0 || x0 + 1 >= width || y0 + 1 >= height) return;
  const float ax = static_cast<float>(x - x0), ay = static_cast<float>(y - y0);
  const std::vector<float>& val = value[static_cast<std::size_t>(l)];
  const std::vector<float>& sup = support[static_cast<std::size_t>(l)];
  const std::size_t k = static_cast<std::size_t>(y0) * width + x0;
  const float w00 = (1 - ax) * (1 - ay), w10 = ax * (1 - ay), w01 = (1 - ax) * ay, w11 = ax * ay;
  v = w00 * val[k] + w10 * val[k + 1] + w01 * val[k + width] + w11 * val[k + width + 1];
  s = w00 * sup[k] + w10 * sup[k + 1] + w01 * sup[k + width] + w11 * sup[k + width + 1];
}

namespace {

std::vector<float> gaussian_kernel(double sigma) {
  const int radius = std::max(1, static_cast<int>(std::ceil(3.0 * sigma)));
  std::vector<float> k(2 * radius + 1);
  double sum = 0.0;
  for (int i = -radius; i <= radius; ++i) {
    const double w = std::exp(-0.5 * i * i / (sigma * sigma));
    k[i + radius] = static_cast<float>(w);
    sum += w;
  }
  for (float& w : k) w = static_cast<float>(static_cast<double>(w) / sum);
  return k;
}

// Separable blur treating everything outside the raster as zero (the
// normalised convolution divides that back out through the support).
void blur(std::vector<float>& image, int width, int height, double sigma) {
  if (!(sigma > 0.0)) return;
  const std::vector<float> k = gaussian_kernel(sigma);
  const int r = static_cast<int>(k.size() / 2);
  std::vector<float> tmp(image.size());
  for (int y = 0; y < height; ++y) {
    const float* row = image.data() + static_cast<std::size_t>(y) * width;
    float* out = tmp.data() + static_cast<std::size_t>(y) * width;
    for (int x = 0; x < width; ++x) {
      float sum = 0.0f;
      const int lo = std::max(0, x - r), hi = std::min(width - 1, x + r);
      for (int i = lo; i <= hi; ++i) sum += k[i - x + r] * row[i];
      out[x] = sum;
    }
  }
  for (int x = 0; x < width; ++x) {
    for (int y = 0; y < height; ++y) {
      float sum = 0.0f;
      const int lo = std::max(0, y - r), hi = std::min(height - 1, y + r);
      for (int i = lo; i <= hi; ++i)
        sum += k[i - y + r] * tmp[static_cast<std::size_t>(i) * width + x];
      image[static_cast<std::size_t>(y) * width + x] = sum;
    }
  }
}

}  // namespace

ScaleSpace build_scale_space(const HeightMap& map, const ScaleSpaceOptions& options) {
  ScaleSpace space;
  space.width = map.width;
  space.height = map.height;
  if (map.empty()) return space;

  const std::size_t n = map.z.size();
  // Heights are smoothed by normalised convolution over the observed cells
  // and, with filled_as_data (see ScaleSpaceOptions), the hole-filled ones;
  // the footprint (observed or hole-filled cells) decides where the result
  // counts as data.
  std::vector<float> weighted(n), weight(n), footprint(n);
  // Heights relative to their mean keep float sums well conditioned.
  double mean = 0.0;
  std::size_t observed = 0;
  for (std::size_t k = 0; k < n; ++k)
    if (map.state[k] == CellState::kObserved) {
      mean += static_cast<double>(map.z[k]);
      ++observed;
    }
  mean = observed ? mean / static_cast<double>(observed) : 0.0;
  for (std::size_t k = 0; k < n; ++k) {
    const bool seen = map.state[k] == CellState::kObserved ||
                      (options.filled_as_data && map.state[k] == CellState::kFilled);
    weight[k] = seen ? 1.0f : 0.0f;
    weighted[k] = seen ? static_cast<float>(static_cast<double>(map.z[k]) - mean) : 0.0f;
    footprint[k] = map.state[k] != CellState::kEmpty ? 1.0f : 0.0f;
  }

  const double limit = std::min(options.max_sigma, std::min(map.width, map.height) / 4.0);
  const double step = std::pow(2.0, 1.0 / std::max(1, options.levels_per_octave));
  double previous = 0.0;
  for (double sigma = options.sigma0; sigma <= limit * 1.0001 || space.sigmas.size() < 3;
       sigma *= step) {
    const double delta = std::sqrt(sigma * sigma - previous * previous);
    blur(weighted, map.width, map.height, delta);
    blur(weight, map.width, map.height, delta);
    blur(footprint, map.width, map.height, delta);
    previous = sigma;
    std::vector<float> value(n);
    const float mean_f = static_cast<float>(mean);
    for (std::size_t k = 0; k < n; ++k)
      value[k] = weight[k] > 1e-4f ? weighted[k] / weight[k] + mean_f : mean_f;
    space.sigmas.push_back(sigma);
    space.value.push_back(std::move(value));
    space.support.push_back(footprint);
    if (space.sigmas.size() >= 40) break;
  }
  return space;
}

namespace {

struct HessianLevel {
  std::vector<float> det;    // sigma^4 det(H)
  std::vector<float> trace;  // sigma^2 trace(H)
};

HessianLevel hessian(const ScaleSpace& space, std::size_t l) {
  const int w = space.width, h = space.height;
  HessianLevel out;
  out.det.assign(space.value[l].size(), 0.0f);
  out.trace.assign(space.value[l].size(), 0.0f);
  const std::vector<float>& v = space.value[l];
  const double s2 = space.sigmas[l] * space.sigmas[l];
  for (int y = 1; y + 1 < h; ++y) {
    for (int x = 1; x + 1 < w; ++x) {
      const std::size_t k = static_cast<std::size_t>(y) * w + x;
      const double c = v[k];
      const double dxx = static_cast<double>(v[k - 1] + v[k + 1]) - 2.0 * c;
      const double dyy = static_cast<double>(v[k - w] + v[k + w]) - 2.0 * c;
      const double dxy =
          0.25 * static_cast<double>(v[k + w + 1] - v[k + w - 1] - v[k - w + 1] + v[k - w - 1]);
      out.det[k] = static_cast<float>(s2 * s2 * (dxx * dyy - dxy * dxy));
      out.trace[k] = static_cast<float>(s2 * (dxx + dyy));
    }
  }
  return out;
}

// Offset of the vertex of a parabola through (-1, a), (0, b), (1, c).
double parabola_peak(double a, double b, double c) {
  const double denom = a - 2.0 * b + c;
  if (std::abs(denom) < 1e-12) return 0.0;
  return std::clamp(0.5 * (a - c) / denom, -0.5, 0.5);
}

}  // namespace

std::vector<Keypoint> detect_keypoints(const ScaleSpace& space, const KeypointOptions& options) {
  std::vector<Keypoint> keypoints;
  const std::size_t levels = space.levels();
  if (levels < 3) return keypoints;
  const int w = space.width, h = space.height;
  std::vector<HessianLevel> hess;
  hess.reserve(levels);
  for (std::size_t l = 0; l < levels; ++l) hess.push_back(hessian(space, l));
  const double min_contrast = options.min_contrast_noise * space.noise;

  for (std::size_t l = 1; l + 1 < levels; ++l) {
    const double sigma = space.sigmas[l];
    const int border = std::max(1, static_cast<int>(std::ceil(options.border_sigmas * sigma)));
    const int wide = space.level_for(2.0 * sigma);
    for (int y = border; y < h - border; ++y) {
      for (int x = border; x < w - border; ++x) {
        const std::size_t k = static_cast<std::size_t>(y) * w + x;
        const float d = hess[l].det[k];
        if (!(d > 0.0f)) continue;
        if (std::abs(static_cast<double>(hess[l].trace[k])) < min_contrast) continue;
        bool peak = true;
        for (std::size_t m = l - 1; m <= l + 1 && peak; ++m)
          for (int dy = -1; dy <= 1 && peak; ++dy)
            for (int dx = -1; dx <= 1; ++dx) {
              if (m == l && dx == 0 && dy == 0) continue;
              if (hess[m].det[k + static_cast<std::ptrdiff_t>(dy) * w + dx] >= d) {
                peak = false;
                break;
              }
            }
        if (!peak) continue;
        if (static_cast<double>(space.support[static_cast<std::size_t>(wide)][k]) <
            options.min_support)
          continue;
        Keypoint kp;
        const std::vector<float>& D = hess[l].det;
        kp.x = x + parabola_peak(D[k - 1], D[k], D[k + 1]);
        kp.y = y + parabola_peak(D[k - w], D[k], D[k + w]);
        const double ds = parabola_peak(hess[l - 1].det[k], d, hess[l + 1].det[k]);
        kp.sigma = sigma * std::pow(space.sigmas[l + 1] / sigma, ds);
        kp.response = d;
        kp.contrast = std::abs(hess[l].trace[k]);
        kp.polarity = hess[l].trace[k] < 0.0f ? 1 : -1;
        kp.level = static_cast<int>(l);
        keypoints.push_back(kp);
      }
    }
  }
  std::sort(keypoints.begin(), keypoints.end(),
            [](const Keypoint& a, const Keypoint& b) { return a.response > b.response; });
  if (keypoints.size() > static_cast<std::size_t>(options.max_keypoints))
    keypoints.resize(static_cast<std::size_t>(options.max_keypoints));
  return keypoints;
}

}  // namespace waymark::aerial
